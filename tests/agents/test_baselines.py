"""Baseline robot policies: the SB3 predict API in both action spaces, and sane behaviour."""

import gymnasium as gym
import numpy as np
import pytest

from socnav_agents.baselines import (
    BASELINES,
    GoalSeekingPolicy,
    ORCAPolicy,
    SocialForceRobotPolicy,
)
from socnav_agents.common.evaluation import evaluate_policy_metrics
from socnav_envs.observations import flatten


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
@pytest.mark.parametrize("cls", [ORCAPolicy, SocialForceRobotPolicy, GoalSeekingPolicy])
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
    assert set(BASELINES) == {"orca", "social_force", "goal_seeking"}


def test_social_force_robot_first_step_by_hand():
    # At rest at (0, -4), goal (0, 4), no humans: F = (v_pref·(0, 1) − 0) / τ = (0, 2) m/s²
    # (τ = 0.5 s), one step of Δt = 0.25 s gives (0, 0.5) m/s.
    env = gym.make("CircleCrossing-v0", num_humans=0, action_type="continuous")
    obs, _ = env.reset(seed=0)
    policy = SocialForceRobotPolicy(env)
    np.testing.assert_allclose(
        policy.desired_velocity(obs["robot"], obs["humans"], obs["mask"].astype(bool)),
        [0.0, 0.5],
        atol=1e-7,
    )
    # A human standing just ahead pushes the robot back and, off-axis, to the side.
    humans = obs["humans"].copy()
    humans[0] = [0.2, -3.0, 0.0, 0.0, 0.3]
    vel = policy.desired_velocity(obs["robot"], humans, np.array([True]))
    assert vel[1] < 0.5 and vel[0] < 0.0


def test_social_force_robot_reaches_goal():
    env = gym.make("CircleCrossing-v0", num_humans=0, action_type="continuous")
    m = evaluate_policy_metrics(SocialForceRobotPolicy(env), env, 2, seed=0)
    assert m["success"] == 1.0 and m["time_s"] < 10.0


def test_predict_rejects_bad_observation():
    with pytest.raises(ValueError, match="expected"):
        ORCAPolicy().predict(np.zeros(7))


@pytest.mark.parametrize("cls", [ORCAPolicy, SocialForceRobotPolicy])
def test_baselines_plan_around_the_scenario_walls(cls):
    # The doorway's wall (y = 0, a door at |x| < 0.55) comes from the scenario, not from the
    # config's obstacles: the baselines read it from the env's static map.
    env = gym.make("socnav_envs:Doorway-v0", num_humans=0, action_type="continuous")
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.config.obstacles == ()
    policy = cls(env)
    robot = obs["robot"].copy()
    robot[0:4] = [0.85, -0.5, 0.0, 1.0]  # below the wall, beside the door, walking up
    vel = policy.desired_velocity(robot, obs["humans"], np.zeros(1, dtype=bool))
    # Heading for the goal (0, 4) straight up would hit the wall; both keep clear of it.
    assert vel[1] < 0.9
