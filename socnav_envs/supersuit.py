"""SuperSuit support for the multi-robot env: one vector-env slot per agent (parameter sharing).

SuperSuit's ``pettingzoo_env_to_vec_env_v1`` needs a fixed set of agents, but robots leave the
multi-robot env when they reach their goal or collide. The usual recipe then fails:
``MarkovVectorEnv`` refuses an env whose agents change, and SuperSuit 3.11's ``black_death_v3``
ends an episode only when every agent is both terminated *and* truncated, so it steps an env that
has ended ("call reset() before step()"). :class:`PadLeftAgents` keeps every agent present until
all have left (zero observation and reward once gone), and :func:`vec_env` builds the whole
pipeline::

    from socnav_envs.supersuit import vec_env
    from stable_baselines3 import PPO

    env = vec_env(num_envs=4, num_robots=3, num_humans=3, observation="flat")
    model = PPO("MlpPolicy", env).learn(100_000)  # one policy drives every robot

``base_class="stable_baselines3"`` gives an SB3 ``VecEnv`` (SuperSuit's wrapper plus ``seed()``,
so ``PPO(..., seed=0)`` works); ``base_class="gymnasium"`` a Gymnasium 1.x
``VectorEnv`` (:class:`GymnasiumVecEnv`: batched spaces, dict infos, same-step autoreset).

Needs the ``multiagent`` extra (PettingZoo, SuperSuit); ``examples/multi_robot_ppo_sb3.py``
trains with it.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from pettingzoo.utils.wrappers import BaseParallelWrapper

from socnav_envs.envs.parallel import MultiRobotEnv

#: Vector-env classes :func:`vec_env` can return (SuperSuit's ``base_class``).
BASE_CLASSES = ("stable_baselines3", "gymnasium")


class PadLeftAgents(BaseParallelWrapper):
    """Keep every agent present until the episode ends (zero obs / reward once it has left).

    ``agents`` stays ``possible_agents`` until the wrapped env's agents have all left; an agent
    that has left gets a zero observation, reward 0 and an empty info, and actions for it are
    dropped. When the last agent leaves, every agent is reported terminated (or truncated,
    as it really ended) on the same step, which is what a vector env of fixed slots needs.
    """

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.possible_agents)
        return obs, infos

    def step(self, actions: dict[str, Any]):
        live = list(self.env.agents)
        obs, rew, term, trunc, infos = self.env.step({a: actions[a] for a in live})
        done = not self.env.agents
        for a in self.agents:
            if a not in obs:
                obs[a] = np.zeros(self.observation_space(a).shape, np.float32)
                rew[a], infos[a] = 0.0, {}
            term[a] = done and term.get(a, True)
            trunc[a] = done and trunc.get(a, False)
        if done:
            self.agents = []
        return obs, rew, term, trunc, infos


class GymnasiumVecEnv(gymnasium.vector.VectorEnv):
    """SuperSuit's concatenated vector env as a Gymnasium 1.x ``VectorEnv``.

    SuperSuit's own (``concat_vec_envs_v1(..., base_class="gymnasium")``) keeps the single
    agent's spaces as ``action_space`` / ``observation_space`` and returns one info dict per
    slot, so ``step(action_space.sample())`` and Gymnasium's vector wrappers fail. Here:

    * ``single_observation_space`` / ``single_action_space`` are one agent's, and
      ``observation_space`` / ``action_space`` are batched over the ``num_envs`` slots
      (``MultiDiscrete([80] * num_envs)`` for the discrete actions);
    * ``step`` and ``reset`` return Gymnasium's dict of arrays with ``_key`` masks;
    * a copy whose episode ends is reset in the same step (``metadata["autoreset_mode"] is
      AutoresetMode.SAME_STEP``): its slots return the new episode's first observation, the
      last one in ``info["final_obs"]`` and that step's info in ``info["final_info"]`` (masks
      ``_final_obs``, ``_final_info``), as ``SyncVectorEnv`` does, so the vector
      ``RecordEpisodeStatistics`` works. The top-level keys of an ended slot are SuperSuit's,
      the last step's info merged with the reset's.

    ``reset(seed=s)`` seeds copy i with ``s + i`` (its slots are one world's agents).

    Args:
        venv: what ``supersuit.concat_vec_envs_v1(..., base_class="gymnasium")`` returns.
    """

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        self.num_envs = venv.num_envs
        self.single_observation_space = venv.observation_space
        self.single_action_space = venv.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**venv.metadata, "autoreset_mode": AutoresetMode.SAME_STEP}
        self.render_mode = venv.render_mode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = self.venv.reset(seed=seed, options=options)
        out: dict[str, Any] = {}
        for i, info in enumerate(_slot_infos(self.venv, infos)):
            out = self._add_info(out, info, i)
        return obs, out

    def step(self, actions: Any):
        obs, rewards, terms, truncs, infos = self.venv.step(np.asarray(actions))
        terms, truncs = np.asarray(terms, dtype=bool), np.asarray(truncs, dtype=bool)
        out: dict[str, Any] = {}
        for i, info in enumerate(infos):
            info = dict(info)
            final = info.pop("terminal_observation", None)
            if terms[i] or truncs[i]:
                out = self._add_info(out, {"final_obs": final, "final_info": dict(info)}, i)
            out = self._add_info(out, info, i)
        return obs, np.asarray(rewards, dtype=np.float32), terms, truncs, out

    def render(self):
        return self.venv.render()

    def close_extras(self, **kwargs: Any) -> None:
        self.venv.close()


def _slot_infos(venv: Any, infos: list) -> list[dict]:
    """One reset info dict per slot: SuperSuit's multi-process vector env (``num_cpus > 0``)
    returns each process's compressed ``[(slot, info), ...]`` list from ``reset`` instead."""
    starts = getattr(venv, "idx_starts", None)
    if starts is None:
        return list(infos)
    from supersuit.vector.multiproc_vec import decompress_info

    return decompress_info(venv.num_envs, starts, infos)


@functools.cache
def _seeded_sb3_class() -> type:
    """SuperSuit's ``SB3VecEnvWrapper`` with SB3's ``seed`` (defined on first use: it needs
    stable_baselines3, which the ``gymnasium`` base class does not)."""
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    class SeededSB3VecEnv(SB3VecEnvWrapper):
        """SuperSuit's SB3 ``VecEnv`` plus ``seed(seed)``: the next ``reset`` seeds copy i with
        ``seed + i`` (SuperSuit's wrapper forwards ``seed`` to a vector env that has no such
        method, so ``PPO(..., seed=0)`` raised ``AttributeError``)."""

        def __init__(self, venv: Any, slots_per_copy: int) -> None:
            super().__init__(venv)
            self.slots_per_copy = slots_per_copy
            self._next_seed: int | None = None

        def seed(self, seed: int | None = None) -> list[int | None]:
            self._next_seed = None if seed is None else int(seed)
            if seed is None:
                return [None] * self.num_envs
            return [int(seed) + i // self.slots_per_copy for i in range(self.num_envs)]

        def reset(self):
            seed, self._next_seed = self._next_seed, None
            observations, infos = self.venv.reset(seed=seed)
            self.reset_infos = _slot_infos(self.venv, infos)
            return observations

    return SeededSB3VecEnv


def vec_env(
    num_envs: int = 1,
    *,
    num_cpus: int = 0,
    base_class: str = "stable_baselines3",
    **env_kwargs: Any,
) -> Any:
    """The multi-robot env as a SuperSuit vector env: ``num_envs`` copies x one slot per agent.

    Args:
        num_envs: copies of the env (each gives ``len(possible_agents)`` slots).
        num_cpus: processes for the copies (0: all in this process).
        base_class: ``"stable_baselines3"`` (an SB3 ``VecEnv``: SuperSuit's wrapper with
            ``seed``) or
            ``"gymnasium"`` (a Gymnasium 1.x ``VectorEnv``, :class:`GymnasiumVecEnv`).
        **env_kwargs: :class:`~socnav_envs.envs.parallel.MultiRobotEnv` keywords; parameter
            sharing needs one observation and action space for all agents (robots and
            learnable humans share them at the default speeds).

    Raises:
        ValueError: an unknown ``base_class``, or agents with different spaces.
    """
    import supersuit as ss

    if base_class not in BASE_CLASSES:
        raise ValueError(f"base_class={base_class!r} is not valid; allowed: {list(BASE_CLASSES)}")
    env = PadLeftAgents(MultiRobotEnv(**env_kwargs))
    first = env.possible_agents[0]
    for agent in env.possible_agents[1:]:
        if env.observation_space(agent) != env.observation_space(first) or env.action_space(
            agent
        ) != env.action_space(first):
            raise ValueError(
                f"agents {first} and {agent} have different spaces; one shared policy needs one "
                "observation and action space (give learnable humans the robots' speed)"
            )
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    raw = ss.concat_vec_envs_v1(vec, num_envs, num_cpus=num_cpus, base_class="gymnasium")
    if base_class == "gymnasium":
        return GymnasiumVecEnv(raw)
    return _seeded_sb3_class()(raw, len(env.possible_agents))


__all__ = ["BASE_CLASSES", "GymnasiumVecEnv", "PadLeftAgents", "vec_env"]
