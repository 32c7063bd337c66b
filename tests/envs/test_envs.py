"""Contract tests over the registry: API, determinism, pickling, errors, physics, lookahead."""

from __future__ import annotations

import hashlib
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import socnav_envs
from socnav_envs import ENV_IDS
from socnav_envs.core.config import ConfigError

FAST = {"num_humans": 5}
#: Ids whose recording fixes the crowd size: they take no ``num_humans`` (docs/replay.md).
RECORDED_CROWDS = ("ReplayCrowd-v0",)
#: Ids whose humans walk in groups by default: ORCA humans cannot (docs/humans_social_force.md),
#: so a test that asks for ORCA humans there drops the groups, as a user must.
GROUPED_CROWDS = ("GroupCrossing-v0",)


def make(env_id: str, **kwargs) -> gym.Env:
    kwargs = {**FAST, **kwargs}
    if env_id in RECORDED_CROWDS:
        del kwargs["num_humans"]
    if env_id in GROUPED_CROWDS and "orca" in str(kwargs.get("human_policy", "")):
        kwargs.setdefault("groups", None)
    return gym.make(f"socnav_envs:{env_id}", **kwargs)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"observation": "flat"},
        {"action_type": "continuous"},
        {"world": {"kinematics": "unicycle"}},
        {"human_policy": "social_force", "num_humans": (2, 4)},
    ],
)
def test_check_env_no_warnings(env_id, kwargs):
    env = make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_make_without_import_in_subprocess():
    code = (
        "import gymnasium as gym; "
        "e = gym.make('socnav_envs:CircleCrossing-v0', num_humans=10, "
        "human_policy='social_force'); o, _ = e.reset(seed=0); print(o['humans'].shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(10, 5)"


def _rollout_digest(env_id: str, seed: int, steps: int = 200, **kwargs) -> str:
    env = make(env_id, **kwargs)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    h = hashlib.sha256()
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        h.update(obs["robot"].tobytes() + obs["humans"].tobytes() + np.float64(reward).tobytes())
        if terminated or truncated:
            obs, _ = env.reset()
    return h.hexdigest()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_determinism_in_process(env_id):
    kwargs = {"human_policy": {"orca": 0.5, "social_force": 0.5}, "num_humans": (3, 6)}
    assert _rollout_digest(env_id, 3, **kwargs) == _rollout_digest(env_id, 3, **kwargs)
    assert _rollout_digest(env_id, 3, **kwargs) != _rollout_digest(env_id, 4, **kwargs)


def test_seeded_determinism_across_processes():
    code = (
        "from tests.envs.test_envs import _rollout_digest; "
        "print(_rollout_digest('CircleCrossing-v0', 7, human_policy='orca'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == _rollout_digest("CircleCrossing-v0", 7, human_policy="orca")


def test_two_envs_same_seed_bit_identical_episodes():
    a, b = make("SquareCrossing-v0"), make("SquareCrossing-v0")
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    for k in range(200):
        action = k % 80
        ra = a.step(action)
        rb = b.step(action)
        for x, y in zip(ra[0].values(), rb[0].values()):
            assert np.array_equal(x, y)
        assert ra[1:4] == rb[1:4]
        if ra[2] or ra[3]:
            a.reset(seed=k)
            b.reset(seed=k)


def test_pickle_round_trip_mid_episode():
    env = make("CircleCrossing-v0")
    env.reset(seed=5)
    for _ in range(10):
        env.step(70)
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        a = env.step(66)
        b = clone.step(66)
        assert np.array_equal(a[0]["humans"], b[0]["humans"])
        assert a[1] == b[1]
        if a[2] or a[3]:
            break


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_humanz": 5}, "unknown EnvConfig key"),
        ({"human_policy": "orcaa"}, "allowed"),
        ({"human_policy": {"orca": 0.7, "linear": 0.7}}, "sum to 1"),
        ({"num_humans": (5, 2)}, "low <= high"),
        ({"observation": "image"}, "observation='image'"),
        ({"world": {"radius": 1}}, "unknown WorldConfig key"),
        ({"world": {"kinematics": "diff"}}, "kinematics"),
        ({"orca": {"time_horizon_s": -1}}, "time_horizon_s"),
        ({"social_force": {"relaxation_s": 1}}, "relaxation_s"),
        ({"route": "square"}, "route"),
        ({"human_policy": ("orca", "linear"), "num_humans": 3}, "per-human list"),
        ({"progress_reward": -1.0}, "progress_reward=-1.0 must be >= 0"),
        ({"progress_reward": float("nan")}, "progress_reward=nan must be a finite number"),
    ],
)
def test_bad_config_raises_at_make(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make("LongMultiGoal-v0", **kwargs)


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "action"),
    [
        ({}, 80),
        ({}, -1),
        ({}, 2.5),
        ({}, "3"),
        ({"world": {"kinematics": "unicycle"}}, 81),
        ({"action_type": "continuous"}, np.array([1.5, 0.0])),
        ({"action_type": "continuous"}, np.array([np.nan, 0.0])),
        ({"action_type": "continuous"}, np.array([0.1, 0.2, 0.3])),
    ],
)
def test_bad_actions_raise(kwargs, action):
    env = make("CircleCrossing-v0", **kwargs)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_action_spaces_sizes():
    assert make("CircleCrossing-v0").action_space == gym.spaces.Discrete(80)
    uni = make("CircleCrossing-v0", world={"kinematics": "unicycle"})
    assert uni.action_space == gym.spaces.Discrete(81)


def test_range_of_humans_keeps_spaces_fixed():
    env = make("CircleCrossing-v0", num_humans=(5, 10))
    counts = set()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        assert obs["humans"].shape == (10, 5)
        assert int(obs["mask"].sum()) == info["num_humans"]
        counts.add(info["num_humans"])
    assert len(counts) > 2 and min(counts) >= 5 and max(counts) <= 10


def test_mixture_assigns_half_orca():
    env = make("CircleCrossing-v0", num_humans=10, human_policy={"orca": 0.5, "linear": 0.5})
    _, info = env.reset(seed=0)
    assert sorted(info["human_policies"]).count("orca") == 5


def test_step_info_and_end_metrics():
    env = make("CircleCrossing-v0", num_humans=0)
    env.reset(seed=0)
    # Straight up at full speed: heading index 4 (pi/2) at the top speed.
    action = 4 * 16 + 4
    total = 0.0
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        assert {"min_distance_m", "collision", "goal_index", "rewards"} <= set(info)
        if terminated or truncated:
            break
    assert terminated and not truncated
    m = info["metrics"]
    assert info["is_success"] and m["success"] and not m["collision"] and not m["timeout"]
    assert m["time_s"] == pytest.approx(7.75)
    assert 0.99 < m["extra_distance_ratio"] <= 1.0
    assert m["path_length_m"] == pytest.approx(7.75)
    assert info["rewards"]["goal"] == pytest.approx(reward)


def _transition(env, action):
    """The transition of ``action`` from ``env``'s current state, through public names."""
    heading = env.world.robot_headings[0]
    vel, heading = env.kinematics.action_velocities(action, heading, single=True)
    (tr,) = env.episode.simulate(vel[:, None], heading[:, None])
    return tr


def test_commit_step_is_step_and_an_ended_episode_needs_reset():
    env = make("CircleCrossing-v0", num_humans=0).unwrapped
    twin = make("CircleCrossing-v0", num_humans=0).unwrapped
    assert env.needs_reset
    env.reset(seed=0)
    twin.reset(seed=0)
    assert not env.needs_reset
    up = 4 * 16 + 4  # straight at the goal, 4 m away at 1 m/s: reached on step 31
    for _ in range(100):
        tr = _transition(env, up)
        got, want = env.commit_step(tr), twin.step(up)
        assert pickle.dumps(got) == pickle.dumps(want)
        if got[2] or got[3]:
            break
        with pytest.raises(ValueError, match="not one of the current state"):
            env.commit_step(tr)  # already committed
    assert env.episode.steps == 31 and got[2] and got[4]["is_success"]
    assert env.last_reward == got[1]
    assert env.needs_reset and twin.needs_reset
    for call in (lambda: env.step(up), lambda: env.peek([up]), lambda: env.commit_step(tr)):
        with pytest.raises(RuntimeError, match="reset"):
            call()
    # The final state stays readable (a vector env looks at a world that waits for its reset).
    assert env.query_state()["robot"][1] == pytest.approx(3.75)
    env.reset(seed=1)
    assert not env.needs_reset
    env.commit_step(_transition(env, up))


def test_timeout_is_truncation():
    env = make("CircleCrossing-v0", num_humans=0, time_limit_per_goal_s=2.0)
    env.reset(seed=0)
    for _ in range(8):
        obs, reward, terminated, truncated, info = env.step(0 * 16 + 12)  # slow, away from goal
    assert truncated and not terminated
    assert info["metrics"]["timeout"] and not info["metrics"]["success"]


def test_orca_humans_head_on_avoid_each_other():
    env = make("CircleCrossing-v0", num_humans=2, humans_return=False).unwrapped
    env.reset(seed=0)
    # Two humans head-on (5 cm off a perfect mirror image, where ORCA's symmetric solution
    # stalls), far from the robot.
    starts = np.array([[-3.0, 2.0], [3.0, 2.05]])
    env.episode.human_starts, env.episode.human_goals = starts.copy(), starts[::-1].copy()
    env.world.reset([[0.0, -8.0]], [0.0], starts)
    closest = np.inf
    for _ in range(40):
        env.step(0)  # slowest speed, heading 0
        gap = np.linalg.norm(env.world.positions[1] - env.world.positions[2]) - 0.6
        closest = min(closest, gap)
    assert closest > 0.0  # they passed without touching
    assert env.world.positions[1, 0] > 2.0 and env.world.positions[2, 0] < -2.0  # and crossed
    assert closest < 0.5  # ... close enough that avoiding was needed


def test_robot_driven_into_human_never_overlaps_more_than_1cm():
    env = make("CircleCrossing-v0", num_humans=1, human_policy="static").unwrapped
    env.reset(seed=0)
    env.world.reset([[0.0, -4.0]], [np.pi / 2], [[0.0, -2.0]])
    full_up = 4 * 16 + 4
    collided = False
    for _ in range(12):
        _, reward, terminated, _, info = env.step(full_up)
        gap = np.linalg.norm(env.world.positions[0] - env.world.positions[1]) - 0.6
        assert gap > -0.01, f"overlap {-gap:.4f} m"
        assert info["min_distance_m"] > -0.01
        if terminated:
            collided = info["collision"]
            break
    assert collided and reward == pytest.approx(-0.25)
    assert info["metrics"]["collision"]


def test_pooled_pymunk_bodies_carry_nothing_from_one_contact_step_to_the_next():
    # The world re-adds its pymunk bodies to each contact step's fresh space. A pickled copy
    # starts without any, so every step must match the copy made just before it, bit for bit.
    env = make("CircleCrossing-v0", num_humans=20, human_policy="orca").unwrapped
    env.reset(seed=3)
    contact_steps = 0
    for t in range(80):
        fresh = pickle.loads(pickle.dumps(env))
        assert fresh.world.contacts.pooled_bodies == 0
        ran = fresh.world.contacts.integrations
        a, b = env.step(t % 80), fresh.step(t % 80)
        assert np.array_equal(env.world.positions, fresh.world.positions)
        assert np.array_equal(env.world.velocities, fresh.world.velocities)
        assert a[1] == b[1] and a[4]["collision"] == b[4]["collision"]
        if fresh.world.contacts.integrations > ran:  # a contact step: bodies were pooled
            assert fresh.world.contacts.pooled_bodies > 0
            contact_steps += 1
        if a[2] or a[3]:
            env.reset(seed=100 + t)
    assert contact_steps >= 5


def test_peek_has_no_side_effects_and_matches_step():
    env = make("CircleCrossing-v0", num_humans=6).unwrapped
    env.reset(seed=2)
    for _ in range(5):
        env.step(66)
    before = pickle.dumps((env.world.positions, env.world.velocities, env.episode.human_goals))
    obs, rewards, term, trunc, infos = env.peek(np.arange(80))
    assert obs["humans"].shape == (80, 6, 5) and rewards.shape == (80,)
    after = (env.world.positions, env.world.velocities, env.episode.human_goals)
    assert pickle.dumps(after) == before
    for a in (0, 37, 68, 79):
        o1, r1, t1, u1, _ = env.peek([a])
        o2, r2, t2, u2, _ = env.step(a)
        assert all(np.array_equal(o1[k][0], o2[k]) for k in o2)
        assert r1[0] == r2 and t1[0] == t2 and u1[0] == u2
        assert np.array_equal(obs["robot"][a], o2["robot"]) or a != 0  # first candidate batch
        obs, *_ = env.peek(np.arange(80))


def test_peek_matches_step_through_contacts():
    env = make("CircleCrossing-v0", num_humans=1, human_policy="static").unwrapped
    env.reset(seed=0)
    env.world.reset([[0.0, -4.0]], [np.pi / 2], [[0.05, -3.3]])
    o1, r1, *_ = env.peek([68, 68, 4])
    o2, r2, *_ = env.step(68)
    assert np.array_equal(o1["robot"][0], o2["robot"]) and r1[0] == r2
    assert np.array_equal(o1["robot"][1], o2["robot"])


def _same_outcome(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_humans": 10, "human_policy": "social_force"},
        {
            "num_humans": 10,
            "human_policy": "social_force",
            "obstacles": [[[-1.0, 1.0], [1.0, 1.5]]],
        },
    ],
    ids=["crowd", "wall"],
)
def test_candidates_among_touching_humans_equal_their_own_steps(kwargs):
    """Where humans touch each other every candidate needs contact resolution; the candidates
    whose robot stays clear share one integration of the crowd (ContactSolver.crowd_step,
    counted in ``shared_candidates``). Each candidate of the batch must equal that candidate
    simulated alone, bit for bit."""
    env = make("CircleCrossing-v0", **kwargs).unwrapped
    checked = 0
    served = []
    for seed in range(3):
        env.reset(seed=seed)
        for t in range(40):
            world = env.world
            hv = env.episode.human_velocities()
            vel, heads = env.kinematics.action_velocities(np.arange(80), world.robot_headings[0])
            rv, heads = vel[:, None], heads[:, None]
            before = world.contacts.integrations, world.contacts.shared_candidates
            batch = world.simulate(rv, hv, heads)
            ran = world.contacts.integrations - before[0]
            shared = world.contacts.shared_candidates - before[1]
            physics = sum(out.physics for out in batch)
            # A shared integration serves several candidates: fewer integrations than steps.
            assert shared <= physics and ran == physics - shared + (shared > 0)
            served += [shared] if shared else []
            for b in range(0, 80, 7):
                alone = world.simulate(rv[b : b + 1], hv, heads[b : b + 1])[0]
                assert _same_outcome(batch[b], alone)
                checked += 1
            _, _, term, trunc, _ = env.step(int(np.random.default_rng(t).integers(0, 16)))
            if term or trunc:
                break
    # The crowd touched itself in several states, and shared integrations served candidates.
    assert len(served) >= 3 and sum(served) > 100 and checked > 100


def test_joint_state_rotation():
    obs = {
        "robot": np.array([0, 0, 0, 1, 0.3, 0, 4, 1, 0], dtype=np.float32),
        "humans": np.array([[1.0, 0.0, -1.0, 0.0, 0.3], [0, 0, 0, 0, 0]], dtype=np.float32),
        "mask": np.array([1, 0], dtype=np.int8),
    }
    js, mask = socnav_envs.joint_state(obs)
    assert js.shape == (2, 13) and mask.tolist() == [True, False]
    # Goal straight up: the frame's x axis is world y; the human at world (1, 0) is at y' = -1.
    np.testing.assert_allclose(js[0], [4, 1, 0, 0.3, 1, 0, 0, -1, 0, 1, 0.3, 1, 0.6], atol=1e-6)
    np.testing.assert_allclose(js[1, 6:], 0)
    batch, _ = socnav_envs.joint_state({k: np.stack([v, v]) for k, v in obs.items()})
    assert batch.shape == (2, 2, 13)


def test_long_multi_goal_routes():
    for route, goals, length in (("center", 7, 40.0), ("circle", 12, 68.0)):
        env = make("LongMultiGoal-v0", route=route).unwrapped
        env.reset(seed=0)
        assert len(env.progress.route_goals) == goals
        assert env.progress.time_limit_s == 25.0 * goals
        seg = np.diff(np.vstack([env.progress.route_start, env.progress.route_goals]), axis=0)
        assert np.linalg.norm(seg, axis=1).sum() == pytest.approx(length, abs=0.2)


def test_walk_back():
    env = make("CircleCrossing-v0", num_humans=1, human_policy="linear").unwrapped
    env.reset(seed=0)
    start = env.episode.human_starts[0].copy()
    goal = env.episode.human_goals[0].copy()
    for _ in range(60):
        env.step(0)
        if np.array_equal(env.episode.human_goals[0], start):
            break
    assert np.array_equal(env.episode.human_goals[0], start)
    assert np.array_equal(env.episode.human_starts[0], goal)


def test_progress_reward_term_is_the_goal_distance_gain():
    k = 2.0
    plain = make("CircleCrossing-v0", num_humans=0)
    shaped = make("CircleCrossing-v0", num_humans=0, progress_reward=k)
    for env in (plain, shaped):
        env.reset(seed=3)
    goal = np.asarray(shaped.unwrapped.progress.route_goals[0], dtype=np.float64)
    for action in (4, 20, 77, 4, 4):  # toward, sideways and away from the goal
        before = np.asarray(shaped.unwrapped.world.positions[0]).copy()
        _, r_plain, *_, info_plain = plain.step(action)
        _, r_shaped, *_, info = shaped.step(action)
        after = shaped.unwrapped.world.positions[0]
        gain = np.linalg.norm(before - goal) - np.linalg.norm(after - goal)
        assert info["rewards"]["progress"] == pytest.approx(k * gain, abs=1e-12)
        assert "progress" not in info_plain["rewards"]  # off by default: the paper's terms only
        assert r_shaped == pytest.approx(r_plain + k * gain, abs=1e-12)


def test_all_finite_is_exact_also_when_the_quick_sum_overflows():
    from socnav_envs.core.checks import all_finite

    assert all_finite(np.ones((3, 2)), np.zeros(0))
    assert all_finite(np.array([1e308, 1e308]))  # the sum overflows; the values are finite
    assert not all_finite(np.ones(2), np.array([0.0, np.nan]))
    assert not all_finite(np.array([np.inf, -np.inf]))


def test_episode_metrics_is_pure():
    env = make("LongMultiGoal-v0").unwrapped
    env.reset(seed=3)
    for _ in range(7):
        env.step(66)
    before = pickle.dumps(env.progress.__dict__)
    first, again = env.episode_metrics(), env.episode_metrics()
    assert first == again and pickle.dumps(env.progress.__dict__) == before
    assert first["time_s"] == env.episode.time_s == 7 * 0.25 and first["timeout"] is False


def test_progress_before_reset_is_a_clear_error():
    env = gym.make("socnav_envs:CircleCrossing-v0").unwrapped
    with pytest.raises(RuntimeError, match="call reset"):
        _ = env.progress
    env.reset(seed=0)
    assert env.progress is env.episode.progress[0]
