"""Scenario registry: ``SCENARIOS[name]`` builds a scenario from an :class:`EnvConfig`.

``ALIASES`` are the short names (``"circle"``, ``"square"``) that every env also accepts
(:func:`scenario_name` resolves them); ``config.scenario`` always holds the registry name.
A scenario may carry its own config defaults (``SCENARIO_DEFAULTS``, :func:`scenario_defaults`):
the single-robot envs use them for the fields their caller leaves out.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from socnav_envs.core.config import EnvConfig
from socnav_envs.scenarios.base import Scenario
from socnav_envs.scenarios.crossing import (
    CircleCrossingScenario,
    LongMultiGoalScenario,
    SquareCrossingScenario,
)
from socnav_envs.scenarios.groups import GroupCrossingScenario
from socnav_envs.scenarios.interactions import INTERACTION_SCENARIOS


def _common(cfg: EnvConfig) -> dict:
    return {
        "human_radius_m": cfg.world.human_radius_m,
        "robot_radius_m": cfg.world.robot_radius_m,
        "discomfort_dist_m": cfg.discomfort_dist_m,
    }


def _circle(cfg: EnvConfig) -> Scenario:
    return CircleCrossingScenario(
        circle_radius_m=cfg.circle_radius_m, start_noise_m=cfg.start_noise_m, **_common(cfg)
    )


def _square(cfg: EnvConfig) -> Scenario:
    return SquareCrossingScenario(square_width_m=cfg.square_width_m, **_common(cfg))


CROWDS: dict[str, Callable[[EnvConfig], Scenario]] = {"circle": _circle, "square": _square}


def _long(cfg: EnvConfig) -> Scenario:
    return LongMultiGoalScenario(route=cfg.route, crowd=CROWDS[cfg.crowd](cfg), **_common(cfg))


def _replay(cfg: EnvConfig) -> Scenario:
    from socnav_envs.replay.crowd import ReplayScenario  # (the recording reader on demand)

    return ReplayScenario(cfg)


SCENARIOS: dict[str, Callable[[EnvConfig], Scenario]] = {
    "circle_crossing": _circle,
    "square_crossing": _square,
    "long_multi_goal": _long,
    "replay": _replay,  # humans replayed from a recording (socnav_envs/replay)
    # The named interaction scenarios (scenarios/interactions.py), each its own geometry.
    **{
        name: (lambda cfg, cls=cls: cls(**_common(cfg)))
        for name, cls in INTERACTION_SCENARIOS.items()
    },
    # Groups of social-force humans cross the robot's path (scenarios/groups.py).
    "group_crossing": lambda cfg: GroupCrossingScenario(**_common(cfg)),
}

#: The EnvConfig defaults of the scenarios that carry their own (crowd size, time limit, ...).
SCENARIO_DEFAULTS: dict[str, Mapping[str, Any]] = {
    name: cls.config_defaults for name, cls in INTERACTION_SCENARIOS.items()
} | {"group_crossing": GroupCrossingScenario.config_defaults}


#: Short scenario names -> registry names.
ALIASES = {"circle": "circle_crossing", "square": "square_crossing"}


def scenario_name(name: str) -> str:
    """The registry name of ``name`` (a registry name or an alias); unknown names list the
    valid ones."""
    name = ALIASES.get(name, name) if isinstance(name, str) else name
    if name not in SCENARIOS:
        allowed = ", ".join([*sorted(SCENARIOS), *ALIASES])
        raise ValueError(f"scenario={name!r} is not valid; allowed: {allowed}")
    return name


def scenario_defaults(name: Any) -> dict[str, Any]:
    """The :class:`EnvConfig` values that scenario ``name`` (a registry name or an alias) uses
    unless the caller sets them; ``{}`` for a scenario without its own (or an unknown name,
    which the config rejects later)."""
    if not isinstance(name, str):
        return {}
    return dict(SCENARIO_DEFAULTS.get(ALIASES.get(name, name), {}))


def make_scenario(cfg: EnvConfig) -> Scenario:
    """Build the scenario named by ``cfg.scenario`` (a registry name or an alias)."""
    return SCENARIOS[scenario_name(cfg.scenario)](cfg)


def static_obstacles(cfg: EnvConfig, scenario: Scenario | None = None) -> tuple[np.ndarray, ...]:
    """Every static obstacle of an env, as the world holds them: the config's ``obstacles``,
    then the scenario's own walls (``scenario``: the env's, if already built), each a (k, 2)
    float64 vertex array. Robot policies that plan around walls (the ORCA and social-force
    baselines) read the map from here."""
    scenario = make_scenario(cfg) if scenario is None else scenario
    return tuple(np.asarray(p, dtype=np.float64) for p in (*cfg.obstacles, *scenario.obstacles()))


__all__ = [
    "ALIASES",
    "SCENARIOS",
    "SCENARIO_DEFAULTS",
    "Scenario",
    "make_scenario",
    "scenario_defaults",
    "scenario_name",
    "static_obstacles",
]
