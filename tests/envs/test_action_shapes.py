"""One action means one action: a batch of one ((1, 2), [3]) is refused where one is expected."""

import numpy as np
import pytest

from socnav_envs.core.config import ConfigError
from socnav_envs.core.kinematics import RobotKinematics

pytest.importorskip("pettingzoo")
from socnav_envs.envs.parallel import MultiRobotEnv  # noqa: E402


def _continuous() -> RobotKinematics:
    return RobotKinematics("holonomic", "continuous", 1.0, 0.25)


def _discrete() -> RobotKinematics:
    return RobotKinematics("holonomic", "discrete", 1.0, 0.25)


@pytest.mark.parametrize(
    "action", [np.zeros((1, 2)), np.zeros((1, 1, 2)), np.zeros(3), [[0.1, 0.2]]]
)
def test_single_continuous_action_must_have_shape_2(action):
    with pytest.raises(ValueError, match=r"expected one action, shape \(2,\)"):
        _continuous().validate(action, single=True)


def test_batch_of_one_is_named_as_such():
    with pytest.raises(ValueError, match=r"shape \(1, 2\).*a batch of one is not one action"):
        _continuous().action_velocities(np.zeros((1, 2)), 0.0, single=True)


@pytest.mark.parametrize("action", [np.array([0.5, -0.5]), [0.5, -0.5], (0.0, 0.0)])
def test_single_continuous_action_of_shape_2_passes(action):
    assert _continuous().validate(action, single=True).shape == (1, 2)


@pytest.mark.parametrize("action", [[3], np.array([3]), np.array([[3]])])
def test_single_discrete_action_must_be_a_scalar(action):
    with pytest.raises(ValueError, match=r"expected one action, an int"):
        _discrete().validate(action, single=True)


@pytest.mark.parametrize("action", [3, np.int64(3), np.array(3)])
def test_single_discrete_scalars_pass(action):
    assert _discrete().validate(action, single=True).tolist() == [3]


def test_single_keeps_the_value_checks():
    with pytest.raises(ValueError, match="outside"):
        _discrete().validate(80, single=True)
    with pytest.raises(ValueError, match="outside the action space"):
        _continuous().validate(np.array([1.5, 0.0]), single=True)


def test_batches_are_unchanged():
    # peek() takes batches: a batch of one continuous candidate is still a batch.
    assert _continuous().validate(np.zeros((1, 2))).shape == (1, 2)
    assert _discrete().validate([3]).tolist() == [3]


@pytest.mark.parametrize(
    ("kwargs", "action", "message"),
    [
        ({"action_type": "continuous"}, np.zeros((1, 2)), r"robot_0: action of shape \(1, 2\)"),
        ({"action_type": "continuous"}, np.zeros(3), r"robot_0: action of shape \(3,\)"),
        ({}, [3], r"robot_0: action of shape \(1,\)"),
    ],
)
def test_multi_robot_env_refuses_batches_of_one(kwargs, action, message):
    env = MultiRobotEnv(num_robots=2, num_humans=2, **kwargs)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step({agent: action for agent in env.agents})


def test_multi_robot_env_takes_single_actions():
    env = MultiRobotEnv(num_robots=2, num_humans=2, action_type="continuous")
    env.reset(seed=0)
    _, rewards, *_ = env.step({agent: np.array([0.3, 0.1]) for agent in env.agents})
    assert set(rewards) == {"robot_0", "robot_1"}


def test_multi_robot_unknown_keyword_lists_its_own_keywords():
    with pytest.raises(ConfigError) as info:
        MultiRobotEnv(num_robot=2)
    message = str(info.value)
    assert "['num_robot']" in message
    for key in ("num_robots", "learnable_humans", "num_humans", "human_policy"):
        assert key in message


def test_single_robot_env_refuses_a_batch_of_one():
    from socnav_envs.envs.socnav_env import SocNavEnv

    env = SocNavEnv(action_type="continuous")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(1, 2\)"):
        env.step(np.zeros((1, 2)))
