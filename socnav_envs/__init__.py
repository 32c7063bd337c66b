"""socnav_envs: Gymnasium envs for socially compliant robot navigation among crowds.

``gymnasium.make("socnav_envs:CircleCrossing-v0")`` imports this package, which registers
``CircleCrossing-v0``, ``SquareCrossing-v0`` and ``LongMultiGoal-v0``.
"""

from socnav_envs.core.config import EnvConfig, OrcaConfig, WorldConfig
from socnav_envs.envs import CircleCrossingEnv, LongMultiGoalEnv, SocNavEnv, SquareCrossingEnv
from socnav_envs.observations import joint_state
from socnav_envs.registration import ENV_IDS, register_envs

register_envs()

__version__ = "0.1.0"

__all__ = [
    "ENV_IDS",
    "CircleCrossingEnv",
    "EnvConfig",
    "LongMultiGoalEnv",
    "OrcaConfig",
    "SocNavEnv",
    "SquareCrossingEnv",
    "WorldConfig",
    "joint_state",
    "register_envs",
]
