"""Scenario registry: ``SCENARIOS[name]`` builds a scenario from an :class:`EnvConfig`.

``ALIASES`` are the short names (``"circle"``, ``"square"``) that every env also accepts
(:func:`scenario_name` resolves them); ``config.scenario`` always holds the registry name.
"""

from __future__ import annotations

from collections.abc import Callable

from socnav_envs.core.config import EnvConfig
from socnav_envs.scenarios.base import Scenario
from socnav_envs.scenarios.crossing import (
    CircleCrossingScenario,
    LongMultiGoalScenario,
    SquareCrossingScenario,
)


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


SCENARIOS: dict[str, Callable[[EnvConfig], Scenario]] = {
    "circle_crossing": _circle,
    "square_crossing": _square,
    "long_multi_goal": _long,
}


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


def make_scenario(cfg: EnvConfig) -> Scenario:
    """Build the scenario named by ``cfg.scenario`` (a registry name or an alias)."""
    return SCENARIOS[scenario_name(cfg.scenario)](cfg)


__all__ = ["ALIASES", "SCENARIOS", "Scenario", "make_scenario", "scenario_name"]
