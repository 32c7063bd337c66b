"""The episode-end computations give what their plain formulations give, bit for bit: the
group-intrusion box filter, the heading fill, the step goals, the shared track differences and
the record's stacks (each against a reference written the plain way, on hand-built and seeded
random inputs, and the episodes' metrics against the ones stacked from the agents' paths)."""

from __future__ import annotations

import numpy as np
import pytest

from socnav_envs import multi_robot_v0
from socnav_envs.core.metrics import mean_jerk, path_irregularity, path_length
from socnav_envs.core.progress import RouteProgress
from socnav_envs.core.social_metrics import (
    GROUP_BOX_MARGIN_M,
    agent_crowd_metrics,
    convex_hull,
    group_intrusions,
    hull_distance,
    human_headings,
)
from socnav_envs.envs.socnav_env import SocNavEnv


def _bits(x) -> tuple:
    if isinstance(x, float) or x is None:
        return (type(x), np.float64(np.nan if x is None else x).tobytes())
    x = np.asarray(x)
    return (x.dtype, x.shape, x.tobytes())


# ---------------------------------------------------------------------------------- groups
def reference_group_intrusions(robot, robot_radius, humans, present, group_ids) -> int:
    """The hull test at every state of every group (the formulation before the box filter)."""
    count = 0
    ids = np.asarray(group_ids)
    for g in np.unique(ids[ids >= 0]).tolist():
        members = np.flatnonzero(ids == g)
        if len(members) < 2:
            continue
        inside_before = False
        for k in range(len(robot)):
            here = members[present[k, members]]
            inside = len(here) >= 2 and (
                hull_distance(robot[k], convex_hull(humans[k, here])) <= robot_radius
            )
            count += inside and not inside_before
            inside_before = inside
    return count


def test_a_disc_in_the_box_but_off_the_hull_is_no_intrusion():
    """A triangle group (0,0), (4,0), (0,4): the robot walks down x = y = 3.5 ... inside the
    bounding box's empty corner, 1.06 m from the hull; then through the hull itself."""
    K = 10
    tri = np.broadcast_to(np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]), (K + 1, 3, 2))
    present = np.ones((K + 1, 3), dtype=bool)
    ids = np.array([7, 7, 7])
    corner = np.stack([np.linspace(3.9, 3.1, K + 1)] * 2, axis=1)  # in the box, off the hull
    assert hull_distance(corner[-1], convex_hull(tri[0])) == pytest.approx(
        (3.1 + 3.1 - 4.0) / np.sqrt(2)
    )
    assert group_intrusions(corner, 0.3, tri, present, ids) == 0
    into = np.stack([np.linspace(3.9, 1.0, K + 1)] * 2, axis=1)  # reaches the hypotenuse
    assert group_intrusions(into, 0.3, tri, present, ids) == 1
    assert reference_group_intrusions(into, 0.3, tri, present, ids) == 1


def test_the_box_filter_keeps_every_state_within_the_margin():
    """A robot exactly one radius from a pair's segment touches it (<= radius), and one just
    beyond does not, whichever side of the box's edge the margin falls."""
    pair = np.array([[[0.0, 0.0], [2.0, 0.0]]])
    present = np.ones((1, 2), dtype=bool)
    ids = np.array([0, 0])
    for y, want in ((0.3, 1), (0.3 + 1e-12, 0), (0.3 + GROUP_BOX_MARGIN_M / 2, 0), (0.29, 1)):
        robot = np.array([[1.0, y]])
        assert group_intrusions(robot, 0.3, pair, present, ids) == want
        assert reference_group_intrusions(robot, 0.3, pair, present, ids) == want


def test_group_intrusions_equal_the_state_by_state_test_on_random_tracks():
    rng = np.random.default_rng(11)
    entered = 0
    for trial in range(400):
        K, n = int(rng.integers(0, 40)), int(rng.integers(1, 8))
        robot = np.cumsum(rng.normal(size=(K, 2)) * 0.4, axis=0) + rng.normal(size=2)
        spread = rng.choice([0.3, 1.0, 2.0])
        humans = rng.normal(size=(K, n, 2)) * spread + rng.normal(size=(1, n, 2)) * 0.5
        if trial % 4 == 0 and n > 1:
            humans[:, 1] = humans[:, 0]  # two members on one spot
        if trial % 6 == 0 and n > 2:
            humans[:, 2] = (humans[:, 0] + humans[:, 1]) / 2  # three in a line
        present = rng.random((K, n)) < rng.choice([0.6, 1.1])
        ids = rng.integers(-1, 3, n)
        radius = float(rng.choice([0.3, 0.6]))
        want = reference_group_intrusions(robot, radius, humans, present, ids)
        got = group_intrusions(robot, radius, humans, present, ids)
        assert type(got) is int and got == want, trial
        entered += want > 0
    assert entered > 50  # the tracks do cut through groups


# ---------------------------------------------------------------------------------- headings
def reference_human_headings(velocities, initial, standing_mps=1e-3):
    """A forward fill written as a loop over the states."""
    K, n = velocities.shape[:2]
    out = np.empty((K, n))
    last = np.broadcast_to(np.asarray(initial, dtype=np.float64), (n,)).copy()
    for k in range(K):
        for i in range(n):
            vx, vy = velocities[k, i]
            if np.hypot(vx, vy) >= standing_mps:
                last[i] = np.arctan2(vy, vx)
            out[k, i] = last[i]
    return out


@pytest.mark.parametrize("standing", ["none", "reset", "middle", "all", "float32"])
def test_human_headings_equal_the_loop(standing):
    rng = np.random.default_rng(5)
    v = rng.normal(size=(30, 4, 2))
    if standing in ("reset", "middle", "float32"):
        v[0] = 0.0  # at rest at reset: the fill from the initial headings
    if standing == "middle":
        v[5:9, 2] = 0.0
        v[3:, 0] = 1e-4  # below the standing speed from state 3 on
    if standing == "all":
        v[:] = 0.0
    if standing == "float32":
        v = v.astype(np.float32)
    initial = rng.normal(size=4)
    got = human_headings(v, initial)
    want = reference_human_headings(v, initial)
    assert got.dtype == np.float64 and got.tobytes() == want.tobytes()
    assert human_headings(v, 0.25).tobytes() == reference_human_headings(v, 0.25).tobytes()


# ---------------------------------------------------------------------------------- track
def test_step_goals_equal_the_sorted_search():
    rng = np.random.default_rng(2)
    for _ in range(300):
        num_goals, K = int(rng.integers(1, 6)), int(rng.integers(0, 30))
        p = RouteProgress(np.zeros(2), rng.normal(size=(num_goals, 2)), 10.0)
        p.path = [np.zeros(2)] * (K + 1)
        reached = int(rng.integers(0, min(num_goals, K) + 1))
        p.reach_steps = sorted(rng.choice(np.arange(1, K + 1), reached, replace=False).tolist())
        index = np.searchsorted(np.array(p.reach_steps, dtype=np.int64), np.arange(1, K + 1))
        want = p.route_goals[np.minimum(index, num_goals - 1)].reshape(-1, 2)
        got = p.step_goals()
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()


def test_track_metrics_equal_their_numpy_formulas():
    rng = np.random.default_rng(4)
    for K in (0, 1, 2, 3, 4, 9, 17, 64, 257):
        path = np.cumsum(rng.normal(size=(K + 1, 2)), axis=0)
        goals = rng.normal(size=(K, 2)) * 3
        if K > 2:
            path[2] = path[1]  # a step without motion is left out
        length = 0.0 if K == 0 else float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        assert _bits(path_length(path)) == _bits(length)
        jerk = None
        if K >= 3:
            j = np.diff(path, n=3, axis=0) / 0.25**3
            jerk = float(np.mean(np.hypot(j[:, 0], j[:, 1])))
        assert _bits(mean_jerk(path, 0.25)) == _bits(jerk)
        step, to_goal = np.diff(path, axis=0), goals - path[:-1]
        ok = (np.hypot(*step.T) > 0) & (np.hypot(*to_goal.T) > 0)
        irregular = None
        if ok.any():
            s, g = step[ok], to_goal[ok]
            angle = np.arctan2(s[:, 0] * g[:, 1] - s[:, 1] * g[:, 0], np.einsum("ij,ij->i", s, g))
            irregular = float(np.mean(np.abs(angle)))
        assert _bits(path_irregularity(path, goals)) == _bits(irregular)


# ---------------------------------------------------------------------------------- episodes
def _path_metrics(ep, agent):
    """The metrics with the agent's track stacked from its own path (and the record's
    presence stacked entry by entry)."""
    progress = ep.progress[agent]
    steps = len(progress.path) - 1
    pos, vel, _ = ep.record.arrays(steps + 1)
    present = np.concatenate(ep.record.present[: steps + 1]).reshape(steps + 1, -1)
    crowd = agent_crowd_metrics(ep, agent, steps, (pos, vel, present))
    return progress.metrics(ep.config, crowd)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_humans": 5},
        {"scenario": "long_multi_goal", "num_humans": 3, "time_limit_per_goal_s": 3.0},
        {"scenario": "group_crossing"},
        {"scenario": "replay", "num_humans": 20, "replay": {"recording": "crowds_zara01"}},
    ],
)
def test_episode_metrics_read_the_track_from_the_record(kwargs):
    env = SocNavEnv(**kwargs)
    rng = np.random.default_rng(0)
    ended = 0
    for seed in range(3):
        env.reset(seed=seed)
        ep = env.episode
        assert (ep.record._fixed_present is None) == (ep.replay is not None)
        for _ in range(400):
            *_, terminated, truncated, info = env.step(int(rng.integers(0, 80)))
            if terminated or truncated:
                break
        track = ep.record.arrays(len(ep.record))[0][:, 0]
        assert track.tobytes() == np.array(env.progress.path).tobytes()
        assert repr(env.episode_metrics()) == repr(_path_metrics(ep, 0))
        ended += terminated or truncated
    assert ended


def test_every_agents_metrics_read_the_track_from_the_record():
    env = multi_robot_v0.parallel_env(num_robots=2, num_humans=4, learnable_humans=2)
    env.reset(seed=3)
    ep = env.unwrapped.episode
    rng = np.random.default_rng(1)
    for _ in range(40):
        if not env.agents:
            break
        env.step({a: int(rng.integers(0, 80)) for a in env.agents})
    for agent in range(ep.num_tracked):
        assert repr(ep.metrics(agent)) == repr(_path_metrics(ep, agent))
