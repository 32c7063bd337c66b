"""Observation checks and env introspection shared by every agent.

Agents accept the env's ``Dict`` observation or its ``"flat"`` vector, single or batched
(leading batch axis, as a ``VecEnv`` returns them), with any number of human slots: the SARL
value network is permutation invariant and size agnostic.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from socnav_envs.core.checks import all_finite
from socnav_envs.core.config import EnvConfig
from socnav_envs.observations import HUMAN_DIM, ROBOT_DIM, as_dict_obs


def parse_observation(obs: Any) -> tuple[dict[str, np.ndarray], bool]:
    """Validate an observation and return it as a batched Dict observation.

    Args:
        obs: a Dict observation (``robot`` (9,), ``humans`` (N, 5), ``mask`` (N,)) or a flat
            vector (9 + 6 N,), either optionally with one leading batch axis.

    Returns:
        ``(batch, single)``: float64 ``robot`` (B, 9), ``humans`` (B, N, 5) and bool ``mask``
        (B, N); ``single`` is True when the input had no batch axis.

    Raises:
        ValueError: naming the bad shape and what is expected, or the first NaN/inf (its key,
            its index in the observation as given, its value).
    """
    if isinstance(obs, Mapping):
        robot = np.asarray(obs.get("robot")) if "robot" in obs else None
        single = robot is not None and robot.ndim == 1
        if robot is not None and robot.ndim not in (1, 2):
            raise ValueError(
                f"observation['robot'] has shape {robot.shape}: expected (9,) or (batch, 9)"
            )
    else:
        arr = np.asarray(obs)
        if arr.ndim not in (1, 2) or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(
                f"observation of shape {arr.shape} (dtype {arr.dtype}) is not valid: expected a "
                f"Dict observation or a flat vector (9 + 6 N,) or (batch, 9 + 6 N)"
            )
        single = arr.ndim == 1
        obs = arr
    d = as_dict_obs(obs)  # raises ValueError with the expected layout
    robot = np.asarray(d["robot"], dtype=np.float64)
    humans = np.asarray(d["humans"], dtype=np.float64)
    if robot.shape[-1] != ROBOT_DIM or humans.shape[-1] != HUMAN_DIM:
        raise ValueError(
            f"observation shapes robot={robot.shape}, humans={humans.shape} are not valid: "
            "expected robot (9,), humans (N, 5)"
        )
    raw_mask = np.asarray(d["mask"])
    if not all_finite(robot, humans) or (
        np.issubdtype(raw_mask.dtype, np.floating) and not all_finite(raw_mask)
    ):
        _raise_non_finite({"robot": robot, "humans": humans, "mask": raw_mask})
    mask = raw_mask.astype(bool)
    if single:
        robot, humans, mask = robot[None], humans[None], mask[None]
    return {"robot": robot, "humans": humans, "mask": mask}, single


def _raise_non_finite(parts: dict[str, np.ndarray]) -> None:
    """Raise the ValueError naming the first non-finite entry (key, index as given, value)."""
    for key, values in parts.items():
        bad = ~np.isfinite(np.asarray(values, dtype=np.float64))
        if bad.any():
            where = np.argwhere(bad)[0].tolist()
            raise ValueError(
                f"the observation has a non-finite value in {key!r} at {where} "
                f"({values[tuple(where)]}); the policies need finite observations"
            )


def env_config(env: Any) -> EnvConfig | None:
    """The :class:`EnvConfig` of a socnav env, wrapped env or ``VecEnv`` (``None`` if not one)."""
    if env is None:
        return None
    if hasattr(env, "get_attr") and hasattr(env, "num_envs"):
        try:
            cfg = env.get_attr("config", indices=[0])[0]
        except Exception:  # any failure (a worker's AttributeError, ...) means "not a socnav env"
            return None
        return cfg if isinstance(cfg, EnvConfig) else None
    cfg = getattr(getattr(env, "unwrapped", env), "config", None)
    return cfg if isinstance(cfg, EnvConfig) else None
