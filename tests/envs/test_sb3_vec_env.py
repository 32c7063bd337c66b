"""The SB3 adapter of the native vector env: the same steps as SB3's DummyVecEnv of single envs,
and SB3's wrappers and PPO on top of it."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    DummyVecEnv,
    VecCheckNan,
    VecMonitor,
    VecNormalize,
)

from socnav_envs.sb3 import SocNavSB3VecEnv, make_vec_env  # noqa: E402
from tests.envs.test_vector_env import assert_same  # noqa: E402

KW = {"num_humans": 4, "observation": "flat", "human_policy": {"orca": 0.5, "social_force": 0.5}}


def dummy(env_id: str, n: int, seed: int, **kwargs) -> DummyVecEnv:
    return sb3_make_vec_env(f"socnav_envs:{env_id}", n_envs=n, seed=seed, env_kwargs=kwargs)


@pytest.mark.parametrize("env_id", ["CircleCrossing-v0", "LongMultiGoal-v0"])
def test_same_as_dummy_vec_env(env_id):
    """Every step of every world equals DummyVecEnv's, terminal observations included."""
    vec = make_vec_env(env_id, 3, seed=4, **KW)
    ref = dummy(env_id, 3, 4, **KW)
    assert vec.observation_space == ref.observation_space
    assert vec.action_space == ref.action_space
    assert_same(vec.reset(), ref.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for t in range(150):
        actions = rng.integers(0, 80, 3)
        out, ref_out = vec.step(actions), ref.step(actions)
        for a, b in zip(out[:3], ref_out[:3]):
            assert_same(a, b, f"step {t}")
        for info, ref_info in zip(out[3], ref_out[3]):
            ref_info = {k: v for k, v in ref_info.items() if k != "episode"}  # Monitor's
            assert_same(info, ref_info, f"step {t} info")
        ends += int(out[2].sum())
    assert ends > 0
    vec.close()


def test_sb3_wrappers_and_env_methods():
    vec = VecCheckNan(VecNormalize(VecMonitor(make_vec_env("CircleCrossing-v0", 2, seed=0, **KW))))
    vec.reset()
    episodes = 0
    for _ in range(120):
        _, rewards, dones, infos = vec.step(np.array([68, 60]))
        assert rewards.dtype == np.float32
        episodes += sum("episode" in info for info in infos)
    assert episodes > 0
    inner = vec.unwrapped
    assert isinstance(inner, SocNavSB3VecEnv)
    assert inner.get_attr("num_slots") == [4, 4]
    assert len(inner.env_method("episode_metrics", indices=[1])) == 1
    assert inner.env_is_wrapped(VecMonitor) == [False, False]
    inner.set_options({"num_humans": 4})
    inner.reset()
    inner.set_options([{"num_humans": 4}, {}])
    with pytest.raises(ValueError, match="same options"):
        inner.reset()
    vec.close()


def test_adapter_needs_same_step_autoreset():
    import gymnasium as gym

    venv = gym.make_vec("socnav_envs:CircleCrossing-v0", 2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="SAME_STEP"):
        SocNavSB3VecEnv(venv)


def test_ppo_learns_on_adapter():
    vec = VecNormalize(VecMonitor(make_vec_env("CircleCrossing-v0", 4, seed=0, **KW)))
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=1024)
    assert model.num_timesteps >= 1024
    action, _ = model.predict(vec.reset(), deterministic=True)
    assert action.shape == (4,)
