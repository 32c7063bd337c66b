"""RLlib smoke test: examples/rllib_single_robot.py's PPO on the native vector env.

Runs only in a venv with ``ray[rllib]`` (``.ci/run`` makes ``.venv-rllib`` and runs
``python -m pytest tests/rllib``); the default suite does not collect this folder (pytest's
``norecursedirs`` in pyproject.toml), since ``ray[rllib]`` pins its own Gymnasium.

It checks that RLlib's env runners step our :class:`SocNavVectorEnv` (locally and on a Ray
worker), that the episodes RLlib records are our env's (every sampled episode replayed action
by action in a single ``gymnasium.make`` env gives the same observations and rewards, bit for
bit), that the seeding is deterministic under RLlib (world i of env runner w starts with
``reset(seed=(seed + w) * num_envs + i)``, the example's DistinctWorldSeeds; two builds with
one seed sample the same episodes), and that a few PPO iterations run on a Ray worker with
finite returns and losses and change the weights.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

try:
    import ray
    import torch
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode
except ImportError as error:  # pragma: no cover - the wrong venv
    raise ImportError(
        f"tests/rllib needs ray[rllib] ({error}); run it in its own venv: see docs/rllib.md"
    ) from error

from socnav_envs.envs.vector import SocNavVectorEnv

ROOT = Path(__file__).resolve().parents[2]
NUM_ENVS = 4
SEED = 7


def _load_example():
    path = ROOT / "examples" / "rllib_single_robot.py"
    spec = importlib.util.spec_from_file_location("rllib_single_robot", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["rllib_single_robot"] = module
    spec.loader.exec_module(module)
    return module


example = _load_example()
# Ray's workers unpickle the env creator: by value, as examples/ is not importable there.
ray.cloudpickle.register_pickle_by_value(example)


def _world_seeds(runner_index: int) -> list[int]:
    """The seeds of runner ``runner_index``'s worlds at their first reset."""
    return [(SEED + runner_index) * NUM_ENVS + i for i in range(NUM_ENVS)]


def _args(**overrides) -> argparse.Namespace:
    values = {
        "batch": 256,
        "num_envs": NUM_ENVS,
        "env_runners": 0,
        "vectorize": "native",
        "progress_reward": 1.0,
        "seed": SEED,
        "tiny": True,
    }
    return argparse.Namespace(**{**values, **overrides})


@pytest.fixture(scope="module", autouse=True)
def ray_session():
    torch.set_num_threads(1)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _single_env() -> gym.Env:
    return gym.make(example.ENV_ID, **example.ENV_KWARGS, progress_reward=1.0)


def _replay(episodes: list[SingleAgentEpisode], seeds: list[int]) -> int:
    """Replay every episode of one env runner's first ``sample`` in single envs, world by
    world: world i starts with ``reset(seed=seeds[i])`` and continues with unseeded
    resets, as the vector env's autoreset does. Asserts each episode's observations and
    rewards equal the single env's bit for bit; returns how many episodes were matched."""
    pool = list(episodes)
    matched = 0
    for world in range(NUM_ENVS):
        env = _single_env()
        env.action_space.seed(0)
        obs, _ = env.reset(seed=seeds[world])
        while True:
            starts = [e for e in pool if np.array_equal(e.get_observations(0), obs)]
            if not starts:
                break
            (episode,) = starts  # one episode starts at each of the world's resets
            pool.remove(episode)
            observations = episode.get_observations()
            rewards = episode.get_rewards()
            for t, action in enumerate(episode.get_actions()):
                obs, reward, terminated, truncated, _ = env.step(int(action))
                assert np.array_equal(obs, observations[t + 1]), (world, t)
                assert reward == rewards[t] and math.isfinite(reward), (world, t)
            matched += 1
            if not episode.is_done:
                break  # the sample ended mid-episode
            assert (terminated, truncated) == (episode.is_terminated, episode.is_truncated)
            obs, _ = env.reset()
        assert matched, f"no sampled episode starts at world {world}'s seeded reset"
    assert not pool, f"{len(pool)} sampled episodes match no world's replay"
    return matched


def _fingerprint(episodes: list[SingleAgentEpisode]) -> list:
    return [
        (
            np.asarray(e.get_observations()).tobytes(),
            np.asarray(e.get_actions()).tolist(),
            np.asarray(e.get_rewards()).tolist(),
        )
        for e in episodes
    ]


def test_env_runner_steps_the_native_vector_env_and_records_our_episodes():
    algo = example.make_config(_args()).build_algo()
    try:
        runner = algo.env_runner
        assert isinstance(runner.env.unwrapped, SocNavVectorEnv)
        assert runner.env.unwrapped.num_envs == NUM_ENVS
        episodes = runner.sample(num_timesteps=240, explore=True)
        assert sum(len(e) for e in episodes) >= 240
        assert sum(e.is_done for e in episodes) >= 1  # at least one episode ended
        # The local runner (worker index 0) seeds its first reset with the config's seed.
        matched = _replay(episodes, _world_seeds(0))
        assert matched == len(episodes)
    finally:
        algo.stop()


def test_same_seed_same_episodes_under_rllib():
    runs = []
    for seed in (SEED, SEED, SEED + 1):
        algo = example.make_config(_args(seed=seed)).build_algo()
        try:
            runs.append(_fingerprint(algo.env_runner.sample(num_timesteps=120, explore=True)))
        finally:
            algo.stop()
    assert runs[0] == runs[1]
    assert runs[0][0][0] != runs[2][0][0]  # another seed, another first observation


def test_ppo_iterations_on_a_ray_worker():
    algo = example.make_config(_args(env_runners=1)).build_algo()
    try:
        group = algo.env_runner_group
        kinds = group.foreach_env_runner(
            lambda r: (
                isinstance(r.env.unwrapped, SocNavVectorEnv),
                r.env.unwrapped.num_envs,
                r.worker_index,
            ),
            local_env_runner=False,
        )
        assert kinds == [(True, NUM_ENVS, 1)]  # CircleCrossingVectorEnv, a SocNavVectorEnv
        # The worker (index 1) seeds its first reset with seed + 1: world i starts at
        # reset(seed=(seed + 1) * num_envs + i); its episodes are our env's.
        (episodes,) = group.foreach_env_runner(
            lambda r: r.sample(num_timesteps=120, explore=True), local_env_runner=False
        )
        assert _replay(episodes, _world_seeds(1)) == len(episodes)
        weights = {k: v.clone() for k, v in algo.get_module().state_dict().items()}
        results = [algo.train() for _ in range(2)]
        runners = results[-1]["env_runners"]
        assert runners["num_env_steps_sampled_lifetime"] >= 2 * 256
        assert runners["num_episodes_lifetime"] >= 1
        assert math.isfinite(runners["episode_return_mean"])
        # The paper's reward plus the progress term: an episode's return is bounded by the
        # goal reward (1) plus the progress term (at most the start-goal distance, 8 m).
        assert -10.0 < runners["episode_return_mean"] < 10.0
        loss = results[-1]["learners"]["default_policy"]["total_loss"]
        assert math.isfinite(loss)
        after = algo.get_module().state_dict()
        assert any(not torch.equal(weights[k], after[k]) for k in weights)
    finally:
        algo.stop()
