"""Every ``gymnasium.register`` call of the family (and the PettingZoo one), string entry points."""

from __future__ import annotations

import sys

import gymnasium as gym

ENV_IDS = (
    "CircleCrossing-v0",
    "SquareCrossing-v0",
    "LongMultiGoal-v0",
    # The named interaction scenarios (socnav_envs/scenarios/interactions.py).
    "FrontalApproach-v0",
    "Overtaking-v0",
    "Intersection-v0",
    "NarrowCorridor-v0",
    "Doorway-v0",
    "BlindCorner-v0",
    "ParallelTraffic-v0",
    # Groups of social-force humans (socnav_envs/scenarios/groups.py).
    "GroupCrossing-v0",
    # Real recorded pedestrians replayed (socnav_envs/replay).
    "ReplayCrowd-v0",
)

_ENTRY_POINTS = {
    "CircleCrossing-v0": "socnav_envs.envs.registered:CircleCrossingEnv",
    "SquareCrossing-v0": "socnav_envs.envs.registered:SquareCrossingEnv",
    "LongMultiGoal-v0": "socnav_envs.envs.registered:LongMultiGoalEnv",
    "FrontalApproach-v0": "socnav_envs.envs.registered:FrontalApproachEnv",
    "Overtaking-v0": "socnav_envs.envs.registered:OvertakingEnv",
    "Intersection-v0": "socnav_envs.envs.registered:IntersectionEnv",
    "NarrowCorridor-v0": "socnav_envs.envs.registered:NarrowCorridorEnv",
    "Doorway-v0": "socnav_envs.envs.registered:DoorwayEnv",
    "BlindCorner-v0": "socnav_envs.envs.registered:BlindCornerEnv",
    "ParallelTraffic-v0": "socnav_envs.envs.registered:ParallelTrafficEnv",
    "GroupCrossing-v0": "socnav_envs.envs.registered:GroupCrossingEnv",
    "ReplayCrowd-v0": "socnav_envs.envs.registered:ReplayCrowdEnv",
}

#: ``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``: the native
#: vector env (:class:`~socnav_envs.envs.vector.SocNavVectorEnv`), N worlds in one process.
_VECTOR_ENTRY_POINTS = {
    "CircleCrossing-v0": "socnav_envs.envs.vector:CircleCrossingVectorEnv",
    "SquareCrossing-v0": "socnav_envs.envs.vector:SquareCrossingVectorEnv",
    "LongMultiGoal-v0": "socnav_envs.envs.vector:LongMultiGoalVectorEnv",
    "FrontalApproach-v0": "socnav_envs.envs.vector:FrontalApproachVectorEnv",
    "Overtaking-v0": "socnav_envs.envs.vector:OvertakingVectorEnv",
    "Intersection-v0": "socnav_envs.envs.vector:IntersectionVectorEnv",
    "NarrowCorridor-v0": "socnav_envs.envs.vector:NarrowCorridorVectorEnv",
    "Doorway-v0": "socnav_envs.envs.vector:DoorwayVectorEnv",
    "BlindCorner-v0": "socnav_envs.envs.vector:BlindCornerVectorEnv",
    "ParallelTraffic-v0": "socnav_envs.envs.vector:ParallelTrafficVectorEnv",
    "GroupCrossing-v0": "socnav_envs.envs.vector:GroupCrossingVectorEnv",
    "ReplayCrowd-v0": "socnav_envs.envs.vector:ReplayCrowdVectorEnv",
}

#: PettingZoo ids -> module whose ``env`` (AEC) and ``parallel_env`` entry points they name.
PETTINGZOO_IDS = {"socnav/multi_robot_v0": "socnav_envs.multi_robot_v0"}


def register_envs() -> None:
    """Register the family (idempotent). Time limits are enforced by the envs themselves.

    Each id has a ``vector_entry_point``: ``gymnasium.make_vec(id, num_envs=N,
    vectorization_mode="vector_entry_point")`` gives the native vector env.

    The PettingZoo ids are registered too when PettingZoo is already imported (importing it
    only for this would double the package's import time); importing
    :mod:`socnav_envs.multi_robot_v0` always registers them.
    """
    for env_id, entry_point in _ENTRY_POINTS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                vector_entry_point=_VECTOR_ENTRY_POINTS[env_id],
                disable_env_checker=False,
            )
    if "pettingzoo" in sys.modules:
        register_pettingzoo()


def register_pettingzoo() -> bool:
    """Register the multi-robot env in PettingZoo's registry (idempotent).

    Returns ``False`` when the installed PettingZoo has no registry (before 1.28).
    """
    try:
        from pettingzoo.env_registry.registration import (
            aec_registry,
            parallel_registry,
            register,
        )
        from pettingzoo.env_registry.spec import EnvSpec
    except ImportError:
        return False
    for env_id, module in PETTINGZOO_IDS.items():
        key = EnvSpec(id=env_id).id  # the registry's normalised id (multi_robot-v0)
        if key not in aec_registry:
            register("aec", env_id, entry_point=f"{module}:env")
        if key not in parallel_registry:
            register("parallel", env_id, entry_point=f"{module}:parallel_env")
    return True
