"""Baseline robot policies: the SB3 predict API in both action spaces, and sane behaviour."""

import gymnasium as gym
import numpy as np
import pytest

from socnav_agents.baselines import BASELINES, GoalSeekingPolicy, ORCAPolicy
from socnav_agents.common.evaluation import evaluate_policy_metrics
from socnav_envs.observations import flatten


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
@pytest.mark.parametrize("cls", [ORCAPolicy, GoalSeekingPolicy])
def test_predict_api(cls, action_type):
    env = gym.make("CircleCrossing-v0", action_type=action_type)
    policy = cls(env)
    obs, _ = env.reset(seed=0)
    action, state = policy.predict(obs)
    assert state is None
    assert env.action_space.contains(action)
    batch = {k: np.stack([v, v, v]) for k, v in obs.items()}
    actions, _ = policy.predict(batch)
    assert len(actions) == 3
    np.testing.assert_array_equal(policy.predict(flatten(obs))[0], action)


def test_goal_seeking_heads_to_goal():
    env = gym.make("CircleCrossing-v0", num_humans=0, action_type="continuous")
    obs, _ = env.reset(seed=0)
    action, _ = GoalSeekingPolicy(env).predict(obs)
    np.testing.assert_allclose(action, [0.0, 1.0], atol=1e-6)  # (0,-4) -> (0,4) at v_pref


def test_orca_reaches_goal_among_humans():
    env = gym.make("CircleCrossing-v0", num_humans=5, action_type="continuous")
    m = evaluate_policy_metrics(ORCAPolicy(env), env, 8, seed=0)
    assert m["success"] >= 0.75
    assert set(BASELINES) == {"orca", "goal_seeking"}


def test_predict_rejects_bad_observation():
    with pytest.raises(ValueError, match="expected"):
        ORCAPolicy().predict(np.zeros(7))
