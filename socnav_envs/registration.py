"""Every ``gymnasium.register`` call of the family, with string entry points."""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = ("CircleCrossing-v0", "SquareCrossing-v0", "LongMultiGoal-v0")

_ENTRY_POINTS = {
    "CircleCrossing-v0": "socnav_envs.envs.scenarios:CircleCrossingEnv",
    "SquareCrossing-v0": "socnav_envs.envs.scenarios:SquareCrossingEnv",
    "LongMultiGoal-v0": "socnav_envs.envs.scenarios:LongMultiGoalEnv",
}


def register_envs() -> None:
    """Register the family (idempotent). Time limits are enforced by the envs themselves."""
    for env_id, entry_point in _ENTRY_POINTS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, disable_env_checker=False)
