"""Stable-Baselines3 adapter of the native vector env: N worlds in one process as an SB3
``VecEnv``.

``make_vec_env("CircleCrossing-v0", n_envs=8, seed=0, num_humans=10, observation="flat")``
returns a :class:`SocNavSB3VecEnv` that SB3's algorithms, ``VecMonitor`` and ``VecNormalize``
take like a ``DummyVecEnv`` of single envs, with the same episodes (world i is seeded
``seed + i``, as SB3's own ``make_vec_env`` seeds its envs) but stepped together
(:class:`~socnav_envs.envs.vector.SocNavVectorEnv`).

Importing this module needs ``stable_baselines3`` (the ``agents`` extra); nothing else in
``socnav_envs`` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from socnav_envs.envs.vector import SocNavVectorEnv


class SocNavSB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a :class:`~socnav_envs.envs.vector.SocNavVectorEnv`.

    SB3's conventions: ``step`` returns ``(obs, rewards, dones, infos)`` with ``dones =
    terminated | truncated``, float32 rewards and one info dict per world; a world that ends
    is reset at once, its last observation in ``info["terminal_observation"]`` and
    ``info["TimeLimit.truncated"]`` set when it ran out of time without terminating (the
    per-step keys, ``metrics`` and ``is_success`` are the single env's). ``seed(s)`` seeds the
    next ``reset`` (world i: ``s + i``), ``set_options`` its options.

    Args:
        venv: the native vector env (its ``autoreset_mode`` must be ``SAME_STEP``).
    """

    def __init__(self, venv: SocNavVectorEnv) -> None:
        if venv.autoreset_mode is not AutoresetMode.SAME_STEP:
            raise ValueError(
                f"venv.autoreset_mode={venv.autoreset_mode} is not valid: SB3 resets a world in "
                "the step that ends it, so the vector env needs AutoresetMode.SAME_STEP"
            )
        self.venv = venv
        self.render_mode = venv.render_mode
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self):
        seeds = self._seeds
        seed = None if all(s is None for s in seeds) else seeds
        options = self._options[0] if self._options and self._options[0] else None
        if any(o != self._options[0] for o in self._options):
            raise ValueError(
                f"set_options gave the worlds different options {self._options}: the native "
                "vector env resets every world with the same options"
            )
        obs, _ = self.venv.reset(seed=seed, options=options)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, _ = self.venv.step(self._actions)
        infos = self.venv.world_infos()
        dones = terminated | truncated
        for i in np.flatnonzero(dones).tolist():
            info = infos[i]
            info["terminal_observation"] = info.pop("final_obs")
        for info, term, trunc in zip(infos, terminated.tolist(), truncated.tolist()):
            info["TimeLimit.truncated"] = trunc and not term
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())

    def _worlds(self, indices: VecEnvIndices) -> list[gym.Env]:
        return [self.venv.envs[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._worlds(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in self._worlds(indices):
            setattr(env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        return [
            getattr(env, method_name)(*method_args, **method_kwargs)
            for env in self._worlds(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        # The worlds are bare envs (no wrappers), as gymnasium's vector entry point requires.
        return [isinstance(env, wrapper_class) for env in self._worlds(indices)]


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    render_mode: str | None = None,
    **kwargs: Any,
) -> SocNavSB3VecEnv:
    """N worlds of a registered id as one SB3 ``VecEnv``, stepped together in one process.

    Args:
        env_id: a registered id (``"CircleCrossing-v0"``, or with the ``socnav_envs:`` prefix).
        n_envs: number of worlds.
        seed: world i's first reset uses ``seed + i`` (``None``: unseeded).
        render_mode: ``"rgb_array"`` or ``None``.
        **kwargs: the env's arguments (every ``EnvConfig`` field, or ``config=...``).

    Raises:
        ValueError: ``env_id`` is not one of ``socnav_envs.ENV_IDS`` (the native vector env
            runs the socnav worlds only; wrap other envs in SB3's own ``make_vec_env``).
    """
    from socnav_envs import ENV_IDS

    bare = env_id.removeprefix("socnav_envs:") if isinstance(env_id, str) else env_id
    if bare not in ENV_IDS:
        raise ValueError(
            f"{env_id!r} is not a socnav_envs id; allowed: {', '.join(ENV_IDS)} (optionally "
            "with the 'socnav_envs:' prefix); for other envs use "
            "stable_baselines3.common.env_util.make_vec_env"
        )
    name = f"socnav_envs:{bare}"
    venv = gym.make_vec(
        name,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        render_mode=render_mode,
        **kwargs,
    )
    vec = SocNavSB3VecEnv(venv)
    if seed is not None:
        vec.seed(seed)
    return vec
