"""Context shift: the crowd changes model, speed or awareness of the robot at route goals."""

from __future__ import annotations

import json
import pickle

import gymnasium as gym
import numpy as np
import pytest

import socnav_envs  # noqa: F401
from socnav_envs.core.config import ConfigError, ContextPhase, EnvConfig

SHIFT = (
    {"from_goal": 1, "human_policy": "social_force"},
    {"from_goal": 2, "human_v_pref_mps": 1.5, "robot_visible": False},
)


def make(**kwargs) -> gym.Env:
    return gym.make(
        "socnav_envs:LongMultiGoal-v0",
        num_humans=4,
        human_policy="orca",
        context_shift=SHIFT,
        time_limit_per_goal_s=40.0,
        **kwargs,
    )


def towards_goal(obs) -> int:
    """The fastest of the 80 holonomic actions whose heading is closest to the goal."""
    r = obs["robot"]
    angle = np.arctan2(r[6] - r[1], r[5] - r[0])
    return 4 * 16 + int(np.round(angle / (2 * np.pi / 16))) % 16


def run_to_goal_three(env):
    """Step towards the goals until the robot heads for goal 3 (or the episode ends);
    records (goal_index, context_phase, policies, v_pref, robot_visible) after every step."""
    obs, info = env.reset(seed=2)
    u = env.unwrapped.episode
    seen = [
        (0, info["context_phase"], tuple(u.human_policy_names), u.human_v_pref[0], u.robot_visible)
    ]
    while True:
        obs, _, terminated, truncated, info = env.step(towards_goal(obs))
        seen.append(
            (
                info["goal_index"],
                info["context_phase"],
                tuple(u.human_policy_names),
                u.human_v_pref[0],
                u.robot_visible,
            )
        )
        if terminated or truncated or info["goal_index"] >= 3:
            return seen


def test_phases_start_when_the_robot_heads_for_their_goal():
    seen = run_to_goal_three(make())
    contexts = {goal: (phase, pol, v, vis) for goal, phase, pol, v, vis in seen}
    assert set(contexts) >= {0, 1, 2, 3}, "the robot should reach three goals"
    orca, sf = ("orca",) * 4, ("social_force",) * 4
    assert contexts[0] == (-1, orca, 1.0, True)  # before the first phase: the env's own
    assert contexts[1] == (0, sf, 1.0, True)
    assert contexts[2] == (1, sf, 1.5, False)  # cumulative: the model carries over
    assert contexts[3] == contexts[2]
    # one switch per phase, on the step that reaches the goal before it
    changes = [i for i in range(1, len(seen)) if seen[i][1] != seen[i - 1][1]]
    assert len(changes) == 2 and [seen[i][0] for i in changes] == [1, 2]


def test_shift_is_deterministic_and_peek_matches_step_across_a_switch():
    a, b = run_to_goal_three(make()), run_to_goal_three(make())
    assert a == b
    env = make().unwrapped
    obs, _ = env.reset(seed=2)
    positions = []
    while True:
        action = towards_goal(obs)
        o1, r1, t1, u1, _ = env.peek([action])
        before = env.episode.context_phase
        obs, r2, t2, u2, info = env.step(action)
        assert all(np.array_equal(o1[k][0], obs[k]) for k in obs) and r1[0] == r2
        positions.append(env.world.positions.copy())
        if env.episode.context_phase != before:  # the step after a switch runs the new model
            copy = pickle.loads(pickle.dumps(env))
            o3, *_ = copy.step(towards_goal(obs))
            o4, *_ = env.step(towards_goal(obs))
            assert all(np.array_equal(o3[k], o4[k]) for k in o4)
        if t2 or u2 or env.episode.context_phase == 1:
            break
    assert env.episode.context_phase == 1


def test_no_shift_leaves_the_context_fixed_and_info_unchanged():
    env = gym.make("socnav_envs:LongMultiGoal-v0", num_humans=3)
    _, info = env.reset(seed=0)
    assert "context_phase" not in info
    _, _, _, _, info = env.step(0)
    assert "context_phase" not in info
    assert EnvConfig().context_at(5) == (None, 1.0, True)


@pytest.mark.parametrize(
    ("shift", "message"),
    [
        ([{"from_goal": 1}], "changes nothing"),
        ([{"from_goal": -1, "robot_visible": False}], "from_goal=-1 must be >= 0"),
        ([{"from_goal": 1.5, "robot_visible": False}], "from_goal=1.5 must be an int"),
        ([{"goal": 1, "robot_visible": False}], r"unknown ContextPhase key\(s\) \['goal'\]"),
        ([{"from_goal": 2, "robot_visible": 1}], "robot_visible=1 must be True, False or None"),
        ([{"from_goal": 2, "human_v_pref_mps": 0.0}], "human_v_pref_mps=0.0 must be > 0"),
        (
            [{"from_goal": 2, "robot_visible": False}, {"from_goal": 2, "robot_visible": True}],
            r"strictly increasing goals, got from_goal=\[2, 2\]",
        ),
        ({"from_goal": 2}, "must be a sequence of ContextPhase"),
        (["orca"], "entry 'orca' must be a ContextPhase or a dict"),
    ],
)
def test_bad_phases_are_rejected_with_the_value(shift, message):
    with pytest.raises(ConfigError, match=message):
        EnvConfig(context_shift=shift)


def test_phases_are_checked_against_the_route_and_the_models():
    with pytest.raises(ValueError, match=r"from_goal=7 is past the route's last goal .* 0\.\.6"):
        gym.make(
            "socnav_envs:LongMultiGoal-v0", context_shift=[{"from_goal": 7, "robot_visible": False}]
        )
    with pytest.raises(ValueError, match="'walker'"):
        gym.make(
            "socnav_envs:LongMultiGoal-v0",
            context_shift=[{"from_goal": 1, "human_policy": "walker"}],
        )


def test_benchmark_shift_scenarios_are_frozen_and_json_able():
    from socnav_agents.benchmark.suite import SCENARIO_GROUPS, SCENARIOS

    names = SCENARIO_GROUPS["shift"]
    assert names == ("route68-shift-model-v0", "route68-shift-speed-v0", "route68-shift-blind-v0")
    assert len(SCENARIO_GROUPS["protocol"]) == 12 and not set(names) & set(
        SCENARIO_GROUPS["protocol"]
    )
    speed = SCENARIOS["route68-shift-speed-v0"]
    assert speed.kwargs["context_shift"][0] == ContextPhase(0, human_v_pref_mps=0.5)
    d = json.loads(json.dumps(speed.to_dict()))
    assert d["env_kwargs"]["context_shift"][2] == {
        "from_goal": 8,
        "human_policy": None,
        "human_v_pref_mps": 1.5,
        "robot_visible": None,
    }
    assert len({SCENARIOS[n].fingerprint for n in names}) == 3
    hash(speed)  # frozen and hashable
    env = speed.make_env()
    env.reset(seed=speed.base_seed)
    assert env.unwrapped.episode.human_v_pref[0] == 0.5
    assert env.unwrapped.episode.context_phase == 0


def test_multi_robot_env_refuses_a_shift():
    from socnav_envs import multi_robot_v0

    with pytest.raises(ValueError, match="context_shift is a single-robot option"):
        multi_robot_v0.parallel_env(context_shift=[{"from_goal": 1, "robot_visible": False}])
