"""The bookkeeping half of a step on its fast paths: observation rows, the flat layout written
in place, the metrics dict and the route progress, each against the plain formulation it
replaces (hand-built cases with known answers, and equality bit for bit)."""

import dataclasses
import math

import numpy as np
import pytest

from socnav_envs.core.config import EnvConfig
from socnav_envs.core.metrics import EpisodeMetrics
from socnav_envs.core.progress import RouteProgress
from socnav_envs.observations import crowd_rows, flatten, robot_observation, self_row
from socnav_envs.rewards import StepEvents, step_reward


def _reference_crowd_rows(num_slots, positions, velocities, radii, visible=None):
    """crowd_rows as it was written before the fast path (zeros, then the rows)."""
    n = len(positions)
    rows = np.zeros((num_slots, 5), dtype=np.float32)
    rows[:n, 0:2] = positions
    rows[:n, 2:4] = velocities
    rows[:n, 4] = radii
    mask = np.zeros(num_slots, dtype=np.int8)
    mask[:n] = 1
    if visible is not None:
        hidden = np.flatnonzero(~np.asarray(visible, dtype=bool))
        rows[hidden] = 0.0
        mask[hidden] = 0
    return rows, mask


def test_crowd_rows_hand_built():
    pos = np.array([[1.0, 2.0], [-3.0, 0.5]])
    vel = np.array([[0.1, -0.2], [0.0, 1.0]])
    radii = np.array([0.3, 0.25])
    rows, mask = crowd_rows(3, pos, vel, radii, np.array([True, False]))
    assert rows.dtype == np.float32 and mask.dtype == np.int8
    want = np.array(
        [[1.0, 2.0, 0.1, -0.2, 0.3], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]], dtype=np.float32
    )
    assert np.array_equal(rows, want)
    assert mask.tolist() == [1, 0, 0]
    full, full_mask = crowd_rows(2, pos, vel, radii)  # every slot taken: no padding
    assert full_mask.tolist() == [1, 1]
    assert full[1].tolist() == [-3.0, 0.5, 0.0, 1.0, np.float32(0.25)]


@pytest.mark.parametrize("n", [0, 1, 4, 6])
@pytest.mark.parametrize("hide", [False, True])
def test_observations_equal_the_reference_bytes(n, hide):
    """Random states of 0..6 humans in 6 slots, with and without hidden humans (the signed
    zeros and sub-float32 values included): the dict layout equals the reference rows, and the
    flat layout written in place equals ``flatten`` of the dict, byte for byte."""
    rng = np.random.default_rng(n + 10 * hide)
    for _ in range(50):
        m = n + 1
        pos = rng.normal(scale=4.0, size=(m, 2))
        vel = rng.normal(size=(m, 2))
        pos[rng.random((m, 2)) < 0.1] = -0.0
        vel[rng.random((m, 2)) < 0.1] = 1e-50  # rounds to float32 zero
        radii = rng.uniform(0.2, 0.4, m)
        goal = rng.normal(size=2)
        visible = (rng.random(n) < 0.6) if hide else None
        theta = float(rng.uniform(-np.pi, np.pi))
        args = (pos, vel, radii, goal, 1.0, theta, visible)
        obs = robot_observation("dict", 6, *args)
        rows, mask = _reference_crowd_rows(6, pos[1:], vel[1:], radii[1:], visible)
        robot = self_row(pos[0], vel[0], radii[0], goal, 1.0, theta)
        assert obs["humans"].tobytes() == rows.tobytes()
        assert obs["mask"].tobytes() == mask.tobytes()
        assert obs["robot"].tobytes() == robot.tobytes()
        flat = robot_observation("flat", 6, *args)
        want = flatten({"robot": robot, "humans": rows, "mask": mask})
        assert flat.dtype == np.float32 and flat.shape == (9 + 6 * 6,)
        assert flat.tobytes() == want.tobytes()
        # the compiled writer (observations_jit): the same arrays, byte for byte
        jit = robot_observation("dict", 6, *args, compiled=True)
        assert list(jit) == ["robot", "humans", "mask"]
        for key in obs:
            assert jit[key].dtype == obs[key].dtype and jit[key].shape == obs[key].shape
            assert jit[key].tobytes() == obs[key].tobytes()
        jit_flat = robot_observation("flat", 6, *args, compiled=True)
        assert jit_flat.dtype == np.float32 and jit_flat.tobytes() == want.tobytes()


def test_metrics_dict_equals_asdict():
    m = EpisodeMetrics(
        True, False, False, 7.5, 8.25, 0.97, 0.0, 0.31, 1, 1, 0.12, 0.0, float("inf"), None,
        0.2, 1.1, 0, None, None,
    )  # fmt: skip
    assert m.as_dict() == dataclasses.asdict(m)
    assert list(m.as_dict()) == [f.name for f in dataclasses.fields(EpisodeMetrics)]


def _reference_advance(progress, cfg, before, after, radius, collision, d_min, time_s):
    """RouteProgress.advance as written before the fast path (StepEvents, step_reward)."""
    b, a = before.tolist(), after.tolist()
    seg_len = progress.segment_length + math.hypot(a[0] - b[0], a[1] - b[1])
    g = progress.route_goals[progress.goal_index].tolist()
    reached = math.hypot(a[0] - g[0], a[1] - g[1]) < radius
    ratio, goal_index = 1.0, progress.goal_index
    if reached:
        s = progress.segment_start.tolist()
        straight = math.hypot(a[0] - s[0], a[1] - s[1])
        ratio = min(1.0, straight / seg_len) if seg_len > 0 else 1.0
        goal_index += 1
        seg_len = 0.0
    ev = StepEvents(collision, reached, d_min, ratio, cfg.discomfort_dist_m, cfg.world.time_step_s)
    reward, terms = step_reward(cfg.reward, ev)
    if cfg.progress_reward:
        goal = progress.route_goals[progress.goal_index].tolist()
        gain = cfg.progress_reward * (
            math.hypot(b[0] - goal[0], b[1] - goal[1]) - math.hypot(a[0] - goal[0], a[1] - goal[1])
        )
        terms["progress"] = gain
        reward += gain
    return goal_index, seg_len, reached, reward, terms


@pytest.mark.parametrize(("reward", "shaping"), [("paper", 0.0), ("crowdnav", 0.0), ("paper", 0.3)])
def test_route_progress_equals_the_reference(reward, shaping):
    """A random walk along a 3-goal route (goals reached, collisions, discomfort): every
    step's goal index, segment length, reward and terms equal the reference formulation."""
    cfg = EnvConfig(reward=reward, progress_reward=shaping)
    rng = np.random.default_rng(3)
    goals = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    progress = RouteProgress(np.zeros(2), goals, 100.0)
    pos = np.zeros(2)
    reached_any = 0
    for k in range(400):
        target = progress.goal()
        step = np.clip(target - pos, -0.2, 0.2) + rng.normal(scale=0.05, size=2)
        after = pos + step
        collision = bool(rng.random() < 0.05)
        d_min = float(rng.uniform(-0.1, 0.5))
        want = _reference_advance(progress, cfg, pos, after, 0.3, collision, d_min, 0.25 * k)
        got = progress.advance(cfg, pos, after, 0.3, collision, d_min, 0.25 * k)
        # the centres as Python floats (the episode's call): the very same step
        floats = progress.advance(
            cfg, pos.tolist(), after.tolist(), 0.3, collision, d_min, 0.25 * k
        )
        assert floats.segment_start.dtype == got.segment_start.dtype == np.float64
        assert floats.segment_start.tobytes() == got.segment_start.tobytes()
        assert floats._replace(segment_start=None) == got._replace(segment_start=None)
        if got.reached_goal:  # the new segment starts where the agent is
            assert got.segment_start.tobytes() == after.tobytes()
        assert (got.goal_index, got.reached_goal) == (want[0], want[2])
        assert got.segment_length.hex() == want[1].hex()
        assert got.reward.hex() == want[3].hex()
        assert list(got.reward_terms) == list(want[4])
        assert [v.hex() for v in got.reward_terms.values()] == [v.hex() for v in want[4].values()]
        reached_any += got.reached_goal
        if got.terminated:
            progress = RouteProgress(np.zeros(2), goals, 100.0)
            pos = np.zeros(2)
            continue
        progress.commit(got, after)
        pos = after
    assert reached_any >= 3  # the walk did reach goals (the ratio branch ran)


def test_compiled_walk_back_equals_numpy():
    """The compiled arrival test (walk_back_jit.arrived) gives arrived_humans' mask bit for bit
    on random crowds, many of them placed within a few ulp of the arrival radius (where a
    plain sqrt(x*x + y*y) would disagree), and walk_back the same turned crowd."""
    from socnav_envs.core.episode import arrived_humans, walk_back
    from socnav_envs.core.walk_back_jit import arrived

    rng = np.random.default_rng(7)
    total = boundary = turned = 0
    for _ in range(300):
        n = int(rng.integers(1, 15))
        goals = rng.normal(scale=4.0, size=(n, 2))
        radii = rng.uniform(0.2, 0.4, n)
        angle = rng.uniform(0, 2 * np.pi, n)
        # on the radius up to a few ulp either way, or anywhere nearby
        dist = radii * (1.0 + rng.integers(-4, 5, n) * np.finfo(float).eps)
        far = rng.random(n) < 0.3
        dist[far] = rng.uniform(0.0, 1.0, far.sum())
        pos = goals + dist[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        want = arrived_humans(pos, goals, radii)
        got = np.empty(n, dtype=bool)
        count = arrived(pos, goals, radii, got)
        assert got.tolist() == want.tolist() and count == want.sum()
        total += n
        boundary += int(np.count_nonzero(want & ~far))
        starts = rng.normal(size=(n, 2))
        a = walk_back(True, pos, starts, goals, radii)
        b = walk_back(True, pos, starts, goals, radii, compiled=True)
        scratch = np.ones(n, dtype=bool)  # (a stale mask in the buffer changes nothing)
        c = walk_back(True, pos, starts, goals, radii, True, scratch)
        for got in (b, c):
            assert a[0].tobytes() == got[0].tobytes() and a[1].tobytes() == got[1].tobytes()
            # nobody turned: the inputs themselves; else new arrays, the inputs untouched
            assert (got[0] is starts) == (not want.any()) == (got[1] is goals)
        assert scratch.tolist() == want.tolist()
        turned += int(want.any())
    assert total > 1000 and 0 < boundary < total  # both sides of the radius were hit
    assert 0 < turned < 300


def test_compiled_swap_hand_built():
    """walk_back_jit.swap exchanges exactly the arrived rows, in place."""
    from socnav_envs.core.walk_back_jit import swap

    starts = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])
    goals = np.array([[-0.0, -1.0], [-2.0, -3.0], [-4.0, -5.0]])
    swap(np.array([True, False, True]), starts, goals)
    assert starts.tolist() == [[-0.0, -1.0], [2.0, 3.0], [-4.0, -5.0]]
    assert goals.tolist() == [[0.0, 1.0], [-2.0, -3.0], [4.0, 5.0]]
    assert np.signbit(starts[0, 0])  # the values themselves, signed zero included


def test_compiled_observation_hand_built_and_too_many_humans():
    """Known entries (a hidden human zeroed, a padded slot), and a crowd larger than the slots
    is refused on the compiled path as on the NumPy one."""
    pos = np.array([[0.0, -4.0], [1.0, 2.0], [-3.0, 0.5]])
    vel = np.array([[0.5, 0.5], [0.1, -0.2], [0.0, 1.0]])
    radii = np.array([0.3, 0.3, 0.25])
    obs = robot_observation(
        "dict", 3, pos, vel, radii, np.array([0.0, 4.0]), 1.0, 0.25, np.array([False, True]),
        compiled=True,
    )  # fmt: skip
    want_robot = np.array([0.0, -4.0, 0.5, 0.5, 0.3, 0.0, 4.0, 1.0, 0.25], dtype=np.float32)
    assert obs["robot"].tobytes() == want_robot.tobytes()
    assert obs["humans"].tolist() == [[0.0] * 5, [-3.0, 0.5, 0.0, 1.0, 0.25], [0.0] * 5]
    assert obs["mask"].tolist() == [0, 1, 0]
    with pytest.raises(ValueError):
        robot_observation("dict", 1, pos, vel, radii, np.zeros(2), 1.0, 0.0, compiled=True)


@pytest.mark.parametrize("kwargs", [{"num_humans": 4}, {"num_humans": 0}])
def test_record_arrays_equal_numpy_stacks(kwargs):
    """CrowdRecord.arrays and the metrics' path stack give np.array's stacks: same dtype,
    shape, C order and bytes (crowds with and without humans)."""
    from socnav_envs.envs.socnav_env import SocNavEnv

    env = SocNavEnv(**kwargs)
    env.reset(seed=3)
    for _ in range(6):
        env.step(1)
    rec = env.episode.record
    for states in (1, 4, len(rec)):
        got = rec.arrays(states)
        want = (
            np.array(rec.positions[:states]),
            np.array(rec.velocities[:states]),
            np.array(rec.present[:states]).reshape(states, -1),
        )
        for a, b in zip(got, want):
            assert a.dtype == b.dtype and a.shape == b.shape and a.flags.c_contiguous
            assert a.tobytes() == b.tobytes()
    path = env.progress.path
    assert np.concatenate(path).reshape(-1, 2).tobytes() == np.array(path).tobytes()


def _transition_bytes(tr):
    """Every value of a Transition as bytes (arrays) or reprs (floats, flags, terms)."""
    out = [np.asarray(a).tobytes() for a in tr.outcome[:7]] + [tr.outcome.physics]
    out += [tr.human_starts.tobytes(), tr.human_goals.tobytes(), tr.time_s.hex()]
    out.append(None if tr.human_present is None else tr.human_present.tobytes())
    for step in tr.agents:
        fields = step._asdict()
        fields["segment_start"] = step.segment_start.tobytes()
        fields["reward_terms"] = [(k, v.hex()) for k, v in step.reward_terms.items()]
        out.append([(k, v.hex() if isinstance(v, float) else v) for k, v in fields.items()])
    return out


def test_simulate_episodes_equals_each_episode_alone():
    """The vector step's transitions (simulate_episodes: the plain episodes' progress and
    walk-back computed together per shape) equal each episode's own simulate, bit for bit,
    over a mix of shapes and paths: compiled and NumPy worlds, humans_return off, two robots,
    a learnable human (its own transitions), crowds of 3 and 6, 60 committed steps with resets
    and the walk-back turning crowds (the humans are sent at their goals)."""
    from socnav_envs.core.episode import Episode, simulate_episodes

    specs = [
        ({"num_humans": 6}, {}),
        ({"num_humans": 6}, {}),
        ({"num_humans": 3}, {}),
        ({"num_humans": 6, "orca": {"backend": "pyrvo"}}, {}),
        ({"num_humans": 6, "orca": {"backend": "pyrvo"}}, {}),
        ({"num_humans": 6, "humans_return": False}, {}),
        ({"num_humans": 6, "human_policy": "linear"}, {"num_robots": 2}),
        ({"num_humans": 4, "human_policy": "linear"}, {"max_learnable": 1}),
    ]
    rng = np.random.default_rng(11)
    episodes = [Episode(EnvConfig.from_dict(c), **kw) for c, kw in specs]
    for k, ep in enumerate(episodes):
        ep.reset(np.random.default_rng(k))
    turned = plain = 0
    for _ in range(60):
        # (one call per number of tracked agents: simulate_episodes takes (E, T, 2) commands)
        for batch in (episodes[:6], episodes[6:]):
            T = batch[0].num_tracked
            v = rng.uniform(-1.0, 1.0, (len(batch), T, 2))
            h = rng.uniform(-np.pi, np.pi, (len(batch), T))
            together = simulate_episodes(batch, v, h)
            for i, (ep, tr) in enumerate(zip(batch, together)):
                alone = ep.simulate(v[i][None], h[i][None])[0]
                assert _transition_bytes(tr) == _transition_bytes(alone)
                turned += tr.human_starts is not ep.human_starts
                plain += ep.num_learnable == 0
                ep.commit(tr)
                if any(s is not None and (s.terminated or s.truncated) for s in tr.agents):
                    ep.reset(np.random.default_rng(int(rng.integers(1 << 30))))
    assert turned > 5 and plain > 300  # crowds did turn back; the batched path ran
