"""Social-navigation metrics: hand-built tracks and episodes whose values are known."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import socnav_envs  # noqa: F401
from socnav_envs import multi_robot_v0
from socnav_envs.core.config import ConfigError, EnvConfig
from socnav_envs.core.metrics import EpisodeMetrics
from socnav_envs.core.social_metrics import (
    INTRUSION_DISTANCE_M,
    convex_hull,
    counterfactual_costs,
    crowd_metrics,
    first_goal_costs,
    group_intrusions,
    hull_distance,
    human_headings,
    mean_jerk,
    path_irregularity,
    personal_space_cost,
    time_to_collision,
)

NEW_FIELDS = (
    "personal_space_cost",
    "intrusion_frequency",
    "min_time_to_collision_s",
    "mean_jerk_mps3",
    "path_irregularity_rad",
    "mean_speed_mps",
    "group_intrusions",
    "human_delay_s",
    "human_extra_path_m",
)
DT = 0.25


def kirby(rx, ry, hx, hy, heading, speed):
    """Kirby's asymmetric Gaussian written out by hand, one point, one human."""
    dx, dy = rx - hx, ry - hy
    along = dx * math.cos(heading) + dy * math.sin(heading)
    side = -dx * math.sin(heading) + dy * math.cos(heading)
    front = max(2.0 * speed, 0.5)
    sx = front if along >= 0 else front / 2
    ss = 2.0 / 3.0 * front
    return math.exp(-(along**2 / (2 * sx**2) + side**2 / (2 * ss**2)))


# ------------------------------------------------------------------------- pure functions
def test_personal_space_cost_at_one_sigma_front_rear_and_side():
    e = math.exp(-0.5)
    heading = np.zeros(4)
    standing = np.zeros(4)
    points = np.array([[0.5, 0.0], [-0.25, 0.0], [0.0, 1.0 / 3.0], [0.0, 0.0]])
    cost = personal_space_cost(points, heading, standing)
    np.testing.assert_allclose(cost, [e, e, e, 1.0], rtol=0, atol=1e-12)
    # walking at 1.5 m/s: σ_front = 3 m; heading +y rotates the ellipse
    points = np.array([[0.0, 3.0], [0.0, -1.5], [-2.0, 0.0]])
    cost = personal_space_cost(points, np.full(3, np.pi / 2), np.full(3, 1.5))
    np.testing.assert_allclose(cost, [e, e, e], rtol=0, atol=1e-12)


def test_standing_human_keeps_its_last_heading_else_the_initial_one():
    v = np.array([[[0.0, 0.0]], [[0.0, 1.0]], [[0.0, 0.0]], [[-1.0, 0.0]]])
    np.testing.assert_allclose(
        human_headings(v, np.array([0.3]))[:, 0], [0.3, np.pi / 2, np.pi / 2, np.pi]
    )


def test_time_to_collision_of_two_discs():
    # head-on, 5 m apart, closing at 2 m/s, radii summing to 0.6 m: (5 - 0.6) / 2
    d, u = np.array([5.0, 0.0]), np.array([-2.0, 0.0])
    assert time_to_collision(d, u, 0.6) == pytest.approx(2.2, abs=1e-12)
    # an offset course: |d + u t| = 0.6 with d = (5, 0.36), u = (-2, 0): t = (5 - 0.48) / 2
    assert time_to_collision(np.array([5.0, 0.36]), u, 0.6) == pytest.approx(2.26, abs=1e-12)
    assert time_to_collision(np.array([5.0, 0.6000001]), u, 0.6) == np.inf  # passes clear
    assert time_to_collision(d, -u, 0.6) == np.inf  # moving apart
    assert time_to_collision(d, np.zeros(2), 0.6) == np.inf  # no relative motion
    assert time_to_collision(np.array([0.5, 0.0]), -u, 0.6) == 0.0  # overlapping already


def test_jerk_of_known_polynomials():
    t = np.arange(12) * DT
    cubic = np.stack([0.4 * t**3, -0.1 * t**3], axis=1)
    assert mean_jerk(cubic, DT) == pytest.approx(6 * math.hypot(0.4, 0.1), abs=1e-9)
    quadratic = np.stack([t**2, 3 * t], axis=1)
    assert mean_jerk(quadratic, DT) == pytest.approx(0.0, abs=1e-9)
    assert mean_jerk(cubic[:3], DT) is None


def test_path_irregularity_is_the_mean_angle_to_the_goal():
    goal = np.array([[0.0, 10.0]] * 3)
    straight = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0], [0.0, 3.0]])
    assert path_irregularity(straight, goal) == pytest.approx(0.0, abs=1e-12)
    # right, then straight, then back (pi/2, 0, pi): mean pi/2
    zigzag = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 0.0]])
    goals = np.array([[0.0, 10.0], [1.0, 10.0], [1.0, 10.0]])
    assert path_irregularity(zigzag, goals) == pytest.approx(np.pi / 2, abs=1e-12)
    assert path_irregularity(np.zeros((3, 2)), goal[:2]) is None  # never moved


def test_convex_hull_and_distance():
    hull = convex_hull(np.array([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2], [1, 1]]))
    assert len(hull) == 4
    assert hull_distance(np.array([1.0, 1.0]), hull) == 0.0
    assert hull_distance(np.array([3.0, 1.0]), hull) == pytest.approx(1.0)
    seg = convex_hull(np.array([[-1.0, 0.0], [1.0, 0.0]]))
    assert hull_distance(np.array([0.0, 0.4]), seg) == pytest.approx(0.4)
    assert hull_distance(np.array([2.0, 0.0]), seg) == pytest.approx(1.0)


def walk(x: float, y0: float, y1: float, steps: int) -> np.ndarray:
    return np.stack([np.full(steps + 1, x), np.linspace(y0, y1, steps + 1)], axis=1)


def test_group_intrusion_crossing_vs_passing_by():
    K = 24
    pair = np.broadcast_to(np.array([[-0.7, 0.0], [0.7, 0.0], [5.0, 5.0]]), (K + 1, 3, 2))
    present = np.ones((K + 1, 3), dtype=bool)
    groups = np.array([0, 0, -1])
    through = walk(0.0, -3.0, 3.0, K)  # between the two members
    assert group_intrusions(through, 0.3, pair, present, groups) == 1
    there_and_back = np.vstack([through, through[::-1]])
    pair2 = np.broadcast_to(pair[0], (2 * K + 2, 3, 2))
    present2 = np.ones((2 * K + 2, 3), dtype=bool)
    assert group_intrusions(there_and_back, 0.3, pair2, present2, groups) == 2
    beside = walk(1.5, -3.0, 3.0, K)  # outside the pair, 0.8 m from the nearer member
    assert group_intrusions(beside, 0.3, pair, present, groups) == 0
    assert group_intrusions(through, 0.3, pair, present, np.array([-1, -1, -1])) == 0
    absent = present.copy()
    absent[:, 1] = False  # one member not in the scene: no group to cut through
    assert group_intrusions(through, 0.3, pair, absent, groups) == 0
    # three members: the triangle's inside counts, once per entry
    tri = np.broadcast_to(np.array([[-1.0, -1.0], [1.0, -1.0], [0.0, 1.5]]), (K + 1, 3, 2))
    assert group_intrusions(through, 0.3, tri, present, np.array([4, 4, 4])) == 1


def test_crowd_metrics_exclude_absent_humans():
    K = 8
    robot = walk(0.0, -2.0, 0.0, K)
    rv = np.tile([0.0, 1.0], (K + 1, 1))
    humans = np.broadcast_to(np.array([[0.0, 0.5], [3.0, 0.0]]), (K + 1, 2, 2))
    hv = np.zeros((K + 1, 2, 2))
    present = np.ones((K + 1, 2), dtype=bool)
    args = (0.3, humans, hv, np.full(2, 0.3))
    seen = crowd_metrics(robot, rv, *args, present, np.full(2, -1), np.zeros(2))
    present[:, 0] = False  # the human on the path is not in the scene
    hidden = crowd_metrics(robot, rv, *args, present, np.full(2, -1), np.zeros(2))
    assert seen.intrusion_frequency > 0 and seen.min_time_to_collision_s < np.inf
    assert hidden.intrusion_frequency == 0.0 and hidden.min_time_to_collision_s == np.inf
    far = [kirby(0.0, y, 3.0, 0.0, 0.0, 0.0) for y in robot[1:, 1]]
    assert hidden.personal_space_cost == pytest.approx(np.mean(far), abs=1e-12)


def test_first_goal_costs_arrival_and_shortfall():
    # human 0 walks 0.25 m a step towards a goal 1 m away: within 0.3 m after step 3
    p = np.zeros((6, 2, 2))
    p[:, 0, 0] = np.minimum(np.arange(6) * 0.25, 1.0)
    p[:, 1, 0] = 10.0  # human 1 stands 2 m short of its goal
    goals = np.array([[1.0, 0.0], [12.0, 0.0]])
    present = np.ones((6, 2), dtype=bool)
    times, paths, counted = first_goal_costs(p, present, goals, np.full(2, 0.3), np.ones(2), DT)
    np.testing.assert_allclose(times, [0.75, 5 * DT + 2.0])
    np.testing.assert_allclose(paths, [0.75, 2.0])
    assert counted.all()
    delay, extra = counterfactual_costs((times, paths), (times - [0.5, 0.0], paths), counted)
    assert delay == pytest.approx(0.25) and extra == 0.0


# ------------------------------------------------------------------------- env episodes
def continuous_env(**kwargs) -> gym.Env:
    kwargs.setdefault("num_humans", 1)
    return gym.make("socnav_envs:CircleCrossing-v0", action_type="continuous", **kwargs)


def drive(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    for a in actions:
        obs, _, terminated, truncated, info = env.step(np.asarray(a, dtype=np.float64))
        assert not (terminated or truncated)
    return env.unwrapped.episode_metrics()


def test_robot_passing_a_standing_human_at_a_known_offset():
    """Seed 1 puts the static human at (-3.5385, -0.6527); the robot drives left to 0.8 m
    beside it (11 steps), then up past it at 1 m/s: every metric by hand."""
    env = continuous_env(human_policy="static")
    env.reset(seed=1)
    ep = env.unwrapped.episode
    hx, hy = ep.world.positions[1]
    gx, gy = ep.human_goals[0]
    heading = math.atan2(gy - hy, gx - hx)  # a standing human faces its goal
    vx = (hx + 0.8) / (11 * DT)
    assert -1.0 < vx < 0.0
    actions = [(vx, 0.0)] * 11 + [(0.0, 1.0)] * 25
    m = drive(env, actions, seed=1)
    path = np.array(env.unwrapped.progress.path)
    plan = [(0.0, -4.0)]
    for a in actions:
        plan.append((plan[-1][0] + a[0] * DT, plan[-1][1] + a[1] * DT))
    np.testing.assert_allclose(path, plan, rtol=0, atol=1e-12)
    states = path[1:]
    gaps = np.hypot(states[:, 0] - hx, states[:, 1] - hy) - 0.6
    assert m["intrusion_frequency"] == pytest.approx(np.mean(gaps < INTRUSION_DISTANCE_M))
    assert 0 < m["intrusion_frequency"] < 1
    costs = [kirby(x, y, hx, hy, heading, 0.0) for x, y in states]
    assert m["personal_space_cost"] == pytest.approx(np.mean(costs), abs=1e-9)
    assert m["min_time_to_collision_s"] == np.inf  # 0.8 m offset > 0.6 m of radii
    assert m["mean_speed_mps"] == pytest.approx((11 * abs(vx) * DT + 25 * DT) / (36 * DT), abs=1e-9)
    # third differences: non-zero only around the corner (velocity (vx,0) -> (0,1))
    corner = np.array([0.0 - vx, 1.0]) / DT**2  # the jump in acceleration
    jerks = [np.hypot(*corner), np.hypot(*corner)]  # + then - : two third differences
    assert m["mean_jerk_mps3"] == pytest.approx(sum(jerks) / (36 - 2), abs=1e-9)
    goal_dirs = np.array([0.0, 4.0]) - path[:-1]
    motion = np.diff(path, axis=0)
    angles = [abs(math.atan2(s[0] * g[1] - s[1] * g[0], s @ g)) for s, g in zip(motion, goal_dirs)]
    assert m["path_irregularity_rad"] == pytest.approx(np.mean(angles), abs=1e-9)
    assert m["group_intrusions"] == 0
    assert m["human_delay_s"] is None and m["human_extra_path_m"] is None
    # the existing metric is the exact minimum within the steps: 0.8 m - 0.6 m of radii
    assert m["min_distance_m"] == pytest.approx(0.2, abs=1e-9)
    assert gaps.min() > 0.2 + 1e-3  # between two sampled states


def test_time_to_collision_of_a_robot_heading_at_a_standing_human():
    """Seed 1's human; the robot lines up on it below, then drives at it at 0.5 m/s and stops
    1.1 m (centre to centre) short: TTC at the last moving state is (1.1 - 0.6) / 0.5."""
    env = continuous_env(human_policy="static")
    env.reset(seed=1)
    hx, hy = env.unwrapped.episode.world.positions[1]
    start_y = hy - 1.1 - 0.5 * DT * 10  # 10 steps at 0.5 m/s end 1.1 m short
    actions = [(hx / (16 * DT), 0.0)] * 16 + [(0.0, (start_y + 4.0) / (4 * DT))] * 4
    actions += [(0.0, 0.5)] * 10
    actions += [(0.0, 0.0)] * 3
    m = drive(env, actions, seed=1)
    assert m["min_time_to_collision_s"] == pytest.approx(0.5 / 0.5, abs=1e-9)
    assert m["collision"] is False


def test_group_intrusion_in_an_episode_with_hand_set_group_ids():
    """Seed 1's two static humans stand 7 m apart on either side of the robot's way; the robot
    drives through their midpoint: one intrusion when they are one group, none otherwise."""
    from socnav_envs.core.kinematics import disc_to_square

    def run(ids, direction_sign):
        env = continuous_env(num_humans=2, human_policy="static")
        env.reset(seed=1)
        ep = env.unwrapped.episode
        ep.human_group_ids[:] = ids
        mid = ep.world.positions[1:3].mean(axis=0)
        d = direction_sign * (mid - np.array([0.0, -4.0]))
        action = disc_to_square(d / np.linalg.norm(d))
        for _ in range(20):
            env.step(action)
        return env.unwrapped.episode_metrics()

    m = run([0, 0], 1.0)
    assert m["group_intrusions"] == 1 and not m["collision"]
    assert run([0, 1], 1.0)["group_intrusions"] == 0  # two groups of one
    assert run([-1, -1], 1.0)["group_intrusions"] == 0
    assert run([0, 0], -1.0)["group_intrusions"] == 0  # away from the pair


def test_counterfactual_is_zero_when_the_unseen_robot_never_comes_near():
    env = continuous_env(num_humans=5, robot_visible=False, counterfactual_metrics=True)
    m = drive(env, [(0.0, -1.0)] * 60, seed=3)  # straight away from the crowd
    assert m["min_distance_m"] > 1.0
    assert m["human_delay_s"] == 0.0 and m["human_extra_path_m"] == 0.0


def test_counterfactual_delay_where_the_robot_blocks_the_crowd():
    env = continuous_env(num_humans=5, counterfactual_metrics=True)
    m = drive(env, [(0.0, 1.0)] * 16 + [(0.0, 0.0)] * 60, seed=4)  # stand at the centre
    assert m["collision"] is False
    assert m["human_delay_s"] > 0.5 and m["human_extra_path_m"] > 0.1


def test_counterfactual_is_deterministic_and_leaves_the_episode_alone():
    actions = [(0.0, 1.0)] * 16 + [(0.0, 0.0)] * 30

    def run(counterfactual):
        env = continuous_env(num_humans=5, counterfactual_metrics=counterfactual)
        obs, _ = env.reset(seed=7)
        trace = []
        for a in actions:
            obs, r, *_ = env.step(np.array(a))
            env.unwrapped.episode_metrics()  # the replay runs (and grows) between steps
            trace.append((obs["humans"].copy(), r))
        state = env.unwrapped.np_random.bit_generator.state
        return env.unwrapped.episode_metrics(), trace, state

    on, on_trace, on_state = run(True)
    again, _, _ = run(True)
    off, off_trace, off_state = run(False)
    assert on == again
    assert on_state == off_state
    assert all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(on_trace, off_trace))
    assert {k: v for k, v in on.items() if not k.startswith("human_")} == {
        k: v for k, v in off.items() if not k.startswith("human_")
    }
    assert on["human_delay_s"] is not None and off["human_delay_s"] is None


COUNTERFACTUAL_RUN = """
import gymnasium as gym, numpy as np
env = gym.make("socnav_envs:CircleCrossing-v0", action_type="continuous", num_humans=5,
               counterfactual_metrics=True)
env.reset(seed=4)
for a in [(0.0, 1.0)] * 16 + [(0.0, 0.0)] * 60:
    env.step(np.array(a))
m = env.unwrapped.episode_metrics()
print(repr((float(m["human_delay_s"]).hex(), float(m["human_extra_path_m"]).hex())))
"""


def test_counterfactual_is_the_same_across_processes():
    import subprocess
    import sys

    runs = [
        subprocess.run(
            [sys.executable, "-c", COUNTERFACTUAL_RUN], capture_output=True, text=True, check=True
        ).stdout
        for _ in range(2)
    ]
    here = {}
    exec(COUNTERFACTUAL_RUN.replace("print(", "here['out'] = ("), {"here": here})
    assert runs[0] == runs[1] == here["out"] + "\n"
    assert float.fromhex(eval(runs[0])[1]) != 0.0  # the robot does cost the crowd something


def test_counterfactual_switches_context_phases_at_the_real_steps():
    env = gym.make(
        "socnav_envs:LongMultiGoal-v0",
        num_humans=4,
        context_shift=({"from_goal": 1, "human_policy": "social_force"},),
        counterfactual_metrics=True,
        time_limit_per_goal_s=40.0,
    )
    obs, _ = env.reset(seed=2)
    ep = env.unwrapped.episode
    while not ep.context_switches:
        r = obs["robot"]
        angle = np.arctan2(r[6] - r[1], r[5] - r[0])
        obs, _, terminated, truncated, _ = env.step(4 * 16 + int(round(angle / (np.pi / 8))) % 16)
        assert not (terminated or truncated)
    step = ep.context_switches[0][0]
    replay = ep.counterfactual.run(step - 1)
    assert replay.context_phase == -1
    replay = ep.counterfactual.run(step)
    assert replay.context_phase == 0 and replay.human_policy_names == ep.human_policy_names
    assert not replay.robot_visible and ep.robot_visible
    assert env.unwrapped.episode_metrics()["human_delay_s"] is not None


def test_metrics_in_multi_robot_and_vector_env_infos():
    env = multi_robot_v0.parallel_env(num_robots=2, num_humans=3, counterfactual_metrics=True)
    env.reset(seed=0)
    infos = {}
    while env.agents:
        _, _, _, _, step_infos = env.step({a: 0 for a in env.agents})
        infos.update({a: i["metrics"] for a, i in step_infos.items() if "metrics" in i})
    assert set(infos) == {"robot_0", "robot_1"}
    for agent, m in infos.items():
        assert set(NEW_FIELDS) <= set(m)
        assert m["human_delay_s"] is not None
        assert env.episode_metrics()[agent] == m
    learn = multi_robot_v0.parallel_env(
        num_robots=1, num_humans=2, learnable_humans=1, counterfactual_metrics=True
    )
    learn.reset(seed=0)
    metrics = learn.episode_metrics()
    assert metrics["robot_0"]["human_delay_s"] is None  # no replay of learnable humans
    assert set(NEW_FIELDS) <= set(metrics["human_0"])

    vec = gym.make_vec(
        "socnav_envs:CircleCrossing-v0", num_envs=2, vectorization_mode="vector_entry_point"
    )
    vec.reset(seed=0)
    ended = None
    for _ in range(200):
        _, _, term, trunc, info = vec.step(np.zeros(2, dtype=np.int64))
        if (term | trunc).any():
            ended = info
            break
    assert ended is not None
    world = int(np.flatnonzero(ended["_metrics"])[0])
    for key in NEW_FIELDS:
        assert key in ended["metrics"]
    assert ended["metrics"]["mean_speed_mps"][world] > 0


def test_metric_fields_and_the_config_flag():
    names = [f for f in EpisodeMetrics.__dataclass_fields__]
    assert names[:10] == [
        "success",
        "collision",
        "timeout",
        "time_s",
        "path_length_m",
        "extra_distance_ratio",
        "discomfort_frequency",
        "min_distance_m",
        "goals_reached",
        "num_goals",
    ]
    assert tuple(names[10:]) == NEW_FIELDS
    with pytest.raises(ConfigError, match="counterfactual_metrics='yes' must be True or False"):
        EnvConfig(counterfactual_metrics="yes")
