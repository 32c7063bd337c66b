"""``multi_robot_v0``: several robots (and optionally learnable humans) in one crowd, PettingZoo.

PettingZoo's module convention::

    from socnav_envs import multi_robot_v0

    env = multi_robot_v0.parallel_env(num_robots=3, num_humans=10)  # ParallelEnv
    aec = multi_robot_v0.env(num_robots=3)  # AEC, through PettingZoo's conversion
    raw = multi_robot_v0.raw_env(num_robots=3)  # AEC without the order-enforcing wrapper

Importing this module also registers ``socnav/multi_robot_v0`` in PettingZoo's registry
(``pettingzoo.make("parallel", "socnav/multi_robot_v0")``) where the installed PettingZoo has
one. Spec: :class:`socnav_envs.envs.parallel.MultiRobotEnv`. Needs the ``multiagent`` extra.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from socnav_envs.envs.parallel import MultiRobotEnv, record_episode
from socnav_envs.registration import register_pettingzoo


def parallel_env(**kwargs: Any) -> MultiRobotEnv:
    """The parallel env; keywords as :class:`~socnav_envs.envs.parallel.MultiRobotEnv`."""
    return MultiRobotEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC env (PettingZoo's parallel-to-AEC conversion of :func:`parallel_env`)."""
    return parallel_to_aec_wrapper(parallel_env(**kwargs))


def env(**kwargs: Any) -> AECEnv:
    """The AEC env with PettingZoo's order-enforcing wrapper (``reset`` before ``step``)."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))


register_pettingzoo()

__all__ = ["MultiRobotEnv", "env", "parallel_env", "raw_env", "record_episode"]
