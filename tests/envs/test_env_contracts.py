"""Client contracts of the envs: bounded sizes, numpy ints, clear errors, quiet headless runs,
and the SuperSuit vector envs as correct SB3 / Gymnasium 1.x vector envs."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import socnav_envs  # noqa: F401 (registers the ids)
from socnav_envs.core.config import MAX_HUMANS, ConfigError, EnvConfig

KWARGS = {"num_robots": 3, "num_humans": 3, "observation": "flat", "time_limit_per_goal_s": 10.0}


def test_crowd_size_is_bounded_with_a_reason():
    with pytest.raises(ConfigError, match=rf"num_humans=1000000000 exceeds {MAX_HUMANS}"):
        gym.make("socnav_envs:CircleCrossing-v0", num_humans=10**9)
    with pytest.raises(ConfigError, match=rf"num_humans=\(1, {MAX_HUMANS + 1}\) exceeds"):
        EnvConfig(num_humans=(1, MAX_HUMANS + 1))
    assert EnvConfig(num_humans=MAX_HUMANS).max_humans == MAX_HUMANS


def test_robot_count_is_bounded_with_a_reason():
    from socnav_envs import multi_robot_v0
    from socnav_envs.envs.parallel import MAX_ROBOTS

    with pytest.raises(ValueError, match=rf"num_robots=1000000 exceeds {MAX_ROBOTS}"):
        multi_robot_v0.parallel_env(num_robots=10**6)
    env = multi_robot_v0.parallel_env(num_robots=np.int64(2), num_humans=np.int32(1))
    assert env.num_robots == 2 and type(env.num_robots) is int
    with pytest.raises(ValueError, match=r"num_robots=True must be an int"):
        multi_robot_v0.parallel_env(num_robots=True)


def test_numpy_integers_are_ints():
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=np.int64(7))
    obs, _ = env.reset(seed=0)
    assert obs["mask"].shape == (7,) and obs["mask"].all()
    cfg = env.unwrapped.config
    assert cfg.num_humans == 7 and type(cfg.num_humans) is int
    plain = gym.make("socnav_envs:CircleCrossing-v0", num_humans=7)
    assert plain.unwrapped.config == cfg
    ranged = EnvConfig(num_humans=(np.int8(2), np.uint16(4)))
    assert ranged.num_humans == (2, 4) and all(type(v) is int for v in ranged.num_humans)
    for bad in (np.float64(7.0), np.bool_(True), 7.0):
        with pytest.raises(ConfigError, match="num_humans"):
            EnvConfig(num_humans=bad)


def test_peek_refuses_an_empty_batch():
    env = gym.make("socnav_envs:CircleCrossing-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"peek needs at least one candidate action"):
        env.peek([])
    with pytest.raises(ValueError, match=r"peek needs at least one candidate action"):
        env.peek(np.zeros(0, dtype=np.int64))
    obs, *_ = env.peek([0, 3])
    assert obs["robot"].shape[0] == 2


def test_sb3_make_vec_env_refuses_foreign_ids():
    pytest.importorskip("stable_baselines3")
    from socnav_envs.sb3 import make_vec_env

    with pytest.raises(
        ValueError, match=r"'CartPole-v1' is not a socnav_envs id.*CircleCrossing-v0"
    ):
        make_vec_env("CartPole-v1")
    with pytest.raises(ValueError, match=r"'socnav_envs:Nope-v0' is not a socnav_envs id"):
        make_vec_env("socnav_envs:Nope-v0")
    vec = make_vec_env("socnav_envs:CircleCrossing-v0", n_envs=2, seed=0)
    assert vec.reset().keys() == {"robot", "humans", "mask"}
    vec.close()


_HEADLESS = """
import os, sys
import gymnasium as gym
import socnav_envs
from gymnasium.utils.env_checker import check_env
env = gym.make("socnav_envs:CircleCrossing-v0", render_mode="rgb_array")
check_env(env.unwrapped)  # also opens a render_mode="human" env
print("driver", os.environ.get("SDL_VIDEODRIVER"))
"""


@pytest.mark.parametrize("driver", [None, "offscreen"])
def test_check_env_is_quiet_headless_and_keeps_a_users_driver(driver):
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("SDL_VIDEODRIVER", "SDL_AUDIODRIVER", "DISPLAY", "WAYLAND_DISPLAY")
        and k != "XDG_RUNTIME_DIR"
    }
    if driver is not None:
        env["SDL_VIDEODRIVER"] = driver
    out = subprocess.run(
        [sys.executable, "-c", _HEADLESS], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "XDG_RUNTIME_DIR" not in out.stderr and "error" not in out.stderr.lower()
    assert f"driver {driver or 'dummy'}" in out.stdout


# ------------------------------------------------------------------ SuperSuit vector envs


def test_supersuit_sb3_vec_env_takes_a_seed():
    pytest.importorskip("supersuit")
    sb3 = pytest.importorskip("stable_baselines3")
    from socnav_envs.supersuit import vec_env

    env = vec_env(1, **KWARGS)
    model = sb3.PPO("MlpPolicy", env, seed=0, n_steps=8, batch_size=24, n_epochs=1, device="cpu")
    model.learn(24)
    assert model.num_timesteps >= 24
    env.close()
    # seed() seeds the next reset: the same seed, the same episode
    a, b = vec_env(2, **KWARGS), vec_env(2, **KWARGS)
    a.seed(5)
    b.seed(5)
    first = a.reset()
    assert np.array_equal(first, b.reset())
    actions = np.zeros(6, dtype=np.int64)
    assert np.array_equal(a.step(actions)[0], b.step(actions)[0])
    a.seed(6)
    assert not np.array_equal(a.reset(), first)
    a.close()
    b.close()


def test_supersuit_gymnasium_vec_env_is_a_gymnasium_vector_env():
    pytest.importorskip("supersuit")
    from gymnasium.spaces import Box, MultiDiscrete
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    from socnav_envs.supersuit import vec_env

    env = vec_env(2, base_class="gymnasium", **KWARGS)
    assert isinstance(env, VectorEnv) and env.num_envs == 6
    assert env.single_action_space == gym.spaces.Discrete(80)
    assert env.action_space == MultiDiscrete([80] * 6)
    assert isinstance(env.observation_space, Box) and env.observation_space.shape == (6, 44)
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    rec = RecordEpisodeStatistics(env)
    obs, info = rec.reset(seed=0)
    assert obs.shape == (6, 44) and isinstance(info, dict)
    env.action_space.seed(0)
    ended = 0
    for _ in range(60):  # episodes of <= 40 steps
        obs, rew, term, trunc, info = rec.step(env.action_space.sample())
        assert isinstance(info, dict) and rew.shape == (6,) and term.dtype == bool
        done = term | trunc
        if done.any():
            ended += 1
            assert info["_episode"].tolist() == done.tolist()
            assert (info["episode"]["l"][done] > 0).all()
            assert info["_final_obs"].tolist() == done.tolist()
            assert info["final_obs"][np.flatnonzero(done)[0]].shape == (44,)
    assert ended >= 1
    env.close()
    # seeded resets are reproducible
    a, b = (
        vec_env(1, base_class="gymnasium", **KWARGS),
        vec_env(1, base_class="gymnasium", **KWARGS),
    )
    assert np.array_equal(a.reset(seed=3)[0], b.reset(seed=3)[0])
    act = np.arange(3)
    assert np.array_equal(a.step(act)[0], b.step(act)[0])
    a.close()
    b.close()


def test_supersuit_vec_envs_across_processes():
    pytest.importorskip("supersuit")
    from socnav_envs.supersuit import vec_env

    kwargs = {**KWARGS, "num_robots": 2}
    env = vec_env(2, num_cpus=2, base_class="gymnasium", **kwargs)
    obs, info = env.reset(seed=0)  # SuperSuit's processes send compressed reset infos
    assert obs.shape == (4, 37) and isinstance(info, dict)
    obs, _, _, _, info = env.step(np.zeros(4, dtype=np.int64))
    assert obs.shape == (4, 37) and isinstance(info, dict)
    env.close()
    sb3_env = vec_env(2, num_cpus=2, **kwargs)
    sb3_env.seed(0)
    assert sb3_env.reset().shape == (4, 37)
    assert len(sb3_env.reset_infos) == 4 and all(isinstance(i, dict) for i in sb3_env.reset_infos)
    sb3_env.close()
