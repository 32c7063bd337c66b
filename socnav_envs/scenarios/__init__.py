"""Scenario registry: ``SCENARIOS[name]`` builds a scenario from an :class:`EnvConfig`."""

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


def make_scenario(cfg: EnvConfig) -> Scenario:
    """Build the scenario named by ``cfg.scenario``; unknown names list the valid ones."""
    try:
        factory = SCENARIOS[cfg.scenario]
    except KeyError:
        raise ValueError(
            f"scenario={cfg.scenario!r} is not valid; allowed: {', '.join(sorted(SCENARIOS))}"
        ) from None
    return factory(cfg)


__all__ = ["SCENARIOS", "Scenario", "make_scenario"]
