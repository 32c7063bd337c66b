"""Gymnasium envs of the family."""

from socnav_envs.envs.scenarios import CircleCrossingEnv, LongMultiGoalEnv, SquareCrossingEnv
from socnav_envs.envs.socnav_env import SocNavEnv

__all__ = ["CircleCrossingEnv", "LongMultiGoalEnv", "SocNavEnv", "SquareCrossingEnv"]
