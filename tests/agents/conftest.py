"""Shared fixtures of the agent tests: tiny envs and a tiny, quickly trained SARL."""

import gymnasium as gym
import pytest
import torch

import socnav_envs  # noqa: F401

#: A small value network, for tests that only check plumbing (not learning).
TINY_NET = {
    "mlp1_dims": (32, 16),
    "mlp2_dims": (16, 8),
    "attention_dims": (16, 1),
    "mlp3_dims": (32, 1),
}


def tiny_sarl_kwargs(**overrides):
    kwargs = dict(
        il_episodes=16,
        il_epochs=20,
        il_learning_rate=0.01,
        batch_size=32,
        buffer_size=5_000,
        exploration_episodes=10,
        target_update_episodes=5,
        seed=0,
    )
    kwargs.update(overrides)
    return kwargs


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture
def one_human_env():
    return gym.make("CircleCrossing-v0", num_humans=1)


@pytest.fixture(scope="session")
def trained_tiny_sarl():
    from stable_baselines3.common.env_util import make_vec_env

    from socnav_agents.sarl import SARL

    torch.set_num_threads(1)
    venv = make_vec_env("CircleCrossing-v0", n_envs=2, seed=0, env_kwargs={"num_humans": 1})
    model = SARL("SarlPolicy", venv, **tiny_sarl_kwargs())
    model.learn(600)
    return model
