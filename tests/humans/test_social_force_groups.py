"""Tests of the social-force group terms (coherence, repulsion, gaze), against pysocialforce."""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pytest

from socnav_envs.core.config import ConfigError
from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.social_force import SocialForceConfig, SocialForcePolicy

# Same tolerance and reasoning as tests/humans/test_social_force.py: the two implementations
# differ by the order of a few sums only (measured max |dp| over 40 steps: 1.4e-12 m at 1 s
# steps, 9e-16 m at 0.25 s steps), while switching the group terms off moves these crowds by
# 0.5-4.8 m.
AGREEMENT_TOL_M = 1e-6
FAR_AWAY_M = np.array([1e3, 1e3])
STRICT_FLOATS = {"divide": "raise", "invalid": "raise", "over": "raise"}
#: pysocialforce's exact variants: raw interaction angle, coherence softening at distance 0.
PYSF = SocialForceConfig(
    max_speed_multiplier=1.0, wrap_interaction_angle=False, soften_coherence_by_distance=False
)


def make_state(positions, velocities, goals, group_ids=(), *, v_pref=1.0, time_step_s=0.25,
               obstacles=(), radius_m=0.35) -> CrowdState:  # fmt: skip
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    n = len(positions)
    return CrowdState(
        positions=positions,
        velocities=np.asarray(velocities, dtype=np.float64).reshape(n, 2),
        goals=np.asarray(goals, dtype=np.float64).reshape(n, 2),
        radii=np.full(n, radius_m),
        v_pref=np.broadcast_to(np.asarray(v_pref, dtype=np.float64), (n,)).copy(),
        robot_position=FAR_AWAY_M,
        robot_velocity=np.zeros(2),
        robot_radius=0.3,
        robot_visible=False,
        obstacles=tuple(np.asarray(o, dtype=np.float64) for o in obstacles),
        time_step_s=time_step_s,
        group_ids=np.asarray(group_ids, dtype=np.int64),
    )


def make_policy(state: CrowdState, config: SocialForceConfig | None = None, indices=None):
    policy = SocialForcePolicy(config)
    indices = np.arange(state.num_humans) if indices is None else np.asarray(indices)
    policy.reset(state, indices, np.random.default_rng(0))
    return policy


def rollout(state: CrowdState, config: SocialForceConfig, steps: int) -> np.ndarray:
    """Positions (steps + 1, n, 2) with pysocialforce's update ``p += v * dt``."""
    policy = make_policy(state, config)
    positions, velocities = state.positions.copy(), state.velocities.copy()
    trajectory = [positions.copy()]
    for _ in range(steps):
        current = dataclasses.replace(state, positions=positions, velocities=velocities)
        velocities = policy.velocities(current)
        positions = positions + velocities * state.time_step_s
        trajectory.append(positions.copy())
    return np.stack(trajectory)


@pytest.fixture
def pysocialforce_sandbox(tmp_path, monkeypatch):
    """Contain pysocialforce's import side effects: ``file.log`` and a DEBUG root logger."""
    monkeypatch.chdir(tmp_path)
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    yield
    for handler in [h for h in root.handlers if h not in handlers]:
        root.removeHandler(handler)
        handler.close()
    root.setLevel(level)


# --- agreement with pysocialforce ------------------------------------------------------------

# A pair walking right, a triple walking left towards it (slightly fanned out), and one person
# alone crossing upwards, as pysocialforce's rows (px, py, vx, vy, gx, gy).
SCENE = np.array(
    [
        [-4.0, 0.0, 1.0, 0.0, 4.0, 0.3],
        [-4.0, 0.7, 1.0, 0.05, 4.0, 1.0],
        [4.0, 0.2, -0.9, 0.0, -4.0, 0.0],
        [4.2, 0.9, -0.9, 0.0, -4.0, 0.8],
        [4.1, -0.5, -0.95, 0.0, -4.0, -0.6],
        [0.5, -4.0, 0.0, 1.0, 0.3, 4.0],
    ]
)
GROUPS = [[0, 1], [2, 3, 4]]
GROUP_IDS = [0, 0, 1, 1, 1, -1]
# A pair 0.5 m apart (inside the 0.55 m repulsion threshold) and a tight triple under a wall:
# every term is active. Members' velocities differ a little: for two bodies at one velocity
# the interaction angle theta of the neighbour force is rounding noise (in both
# implementations), and its sideways term -sign(theta) exp(...) flips with it.
CLOSE_SCENE = np.array(
    [
        [-3.0, -1.0, 0.8, 0.02, 3.0, -1.0],
        [-3.0, -0.5, 0.78, -0.03, 3.0, -0.5],
        [3.0, 0.5, -0.9, 0.01, -3.0, 0.5],
        [3.3, 1.0, -0.88, -0.02, -3.0, 1.1],
        [3.0, 1.45, -0.92, 0.03, -3.0, 1.5],
    ]
)
CLOSE_GROUPS = [[0, 1], [2, 3, 4]]
WALL = np.array([[-3.0, 2.0], [3.0, 2.0]])


@pytest.mark.parametrize("scene", ["crossing", "close+wall"])
@pytest.mark.parametrize("step_width_s", [1.0, 0.25], ids=["pysf-dt1", "env-dt0.25"])
def test_group_forces_match_pysocialforce(pysocialforce_sandbox, scene, step_width_s):
    pysocialforce = pytest.importorskip("pysocialforce")  # test-only; see the sandbox fixture
    logging.getLogger().setLevel(logging.WARNING)

    rows, groups = (SCENE, GROUPS) if scene == "crossing" else (CLOSE_SCENE, CLOSE_GROUPS)
    obstacles = () if scene == "crossing" else (WALL,)
    lines = [(WALL[0, 0], WALL[1, 0], WALL[0, 1], WALL[1, 1])] if obstacles else None
    steps = 40
    sim = pysocialforce.Simulator(rows.copy(), groups=[list(g) for g in groups], obstacles=lines)
    sim.peds.step_width = step_width_s
    reference = sim.step(steps).get_states()[0][:, :, :2]
    ungrouped = pysocialforce.Simulator(rows.copy(), obstacles=lines)
    ungrouped.peds.step_width = step_width_s
    without_groups = ungrouped.step(steps).get_states()[0][:, :, :2]

    ids = np.full(len(rows), -1)
    for g, members in enumerate(groups):
        ids[members] = g
    speeds = np.linalg.norm(rows[:, 2:4], axis=1)
    state = make_state(rows[:, 0:2], rows[:, 2:4], rows[:, 4:6], ids, v_pref=1.3 * speeds,
                       time_step_s=step_width_s, obstacles=obstacles)  # fmt: skip
    ours = rollout(state, PYSF, steps)

    np.testing.assert_allclose(ours, reference, rtol=0.0, atol=AGREEMENT_TOL_M)
    # The group terms matter here: without them pysocialforce's crowd ends elsewhere.
    assert np.abs(without_groups - reference).max() > 0.1


# --- hand-computed values --------------------------------------------------------------------


def _forces(state: CrowdState, config: SocialForceConfig | None = None, indices=None):
    policy = make_policy(state, config, indices)
    own = policy.indices
    direction = state.goals[own] - state.positions[own]
    goal_dist = np.linalg.norm(direction, axis=1)
    direction = direction / goal_dist[:, None]
    return policy.group_forces(
        state.positions, state.positions[own], direction, goal_dist, state.group_ids
    )


def test_pair_abreast_coherence_and_repulsion_by_hand():
    # Two members 0.4 m apart, side by side, walking along +x.
    state = make_state([[0, 0], [0, 0.4]], [[1, 0], [1, 0]], [[10, 0], [10, 0.4]], [0, 0])
    coherence, repulsion, gaze = _forces(state)
    # Centre of mass 0.2 m away, threshold (2 - 1) / 2 = 0.5 m.
    soft = (math.tanh(0.2 - 0.5) + 1) / 2
    np.testing.assert_allclose(coherence, [[0, 0.2 * soft], [0, -0.2 * soft]], atol=1e-15)
    # Closer than 0.55 m: each is pushed away from the other by the full offset.
    np.testing.assert_allclose(repulsion, [[0, -0.4], [0, 0.4]], atol=1e-15)
    # The other member is exactly abreast: no gaze correction.
    np.testing.assert_allclose(gaze, np.zeros((2, 2)), atol=1e-15)
    # pysocialforce's softening ignores the distance: (1 - tanh(0.5)) / 2.
    coherence_pysf, _, _ = _forces(state, PYSF)
    np.testing.assert_allclose(coherence_pysf[0], [0, 0.2 * (1 - math.tanh(0.5)) / 2], atol=1e-15)


def test_gaze_pulls_forward_towards_a_member_ahead_by_hand():
    # The other member walks 1 m ahead; the first's goal is 10 m away along +x.
    state = make_state([[0, 0], [1, 0]], [[1, 0], [1, 0]], [[10, 0], [11, 0]], [3, 3])
    _, repulsion, gaze = _forces(state)
    # ((c' - p) . e) / |g - p| * e = 1 / 10 * (1, 0) for the one behind; -1/10 for the one ahead.
    np.testing.assert_allclose(gaze, [[0.1, 0.0], [-0.1, 0.0]], atol=1e-15)
    np.testing.assert_allclose(repulsion, np.zeros((2, 2)), atol=1e-15)  # 1 m > 0.55 m
    scaled = SocialForceConfig(group_gaze_strength_mps2=4.0, group_repulsion_factor_per_s2=0.0)
    np.testing.assert_allclose(_forces(state, scaled)[2], 4.0 * gaze, atol=1e-15)


def test_triple_centre_of_mass_by_hand():
    # An L of three: (0, 0), (1.2, 0), (0, 0.9); threshold (3 - 1) / 2 = 1 m.
    positions = [[0, 0], [1.2, 0], [0, 0.9]]
    state = make_state(positions, np.zeros((3, 2)), [[5, 0], [5, 0], [5, 0.9]], [7, 7, 7])
    coherence, repulsion, _ = _forces(state)
    com = np.mean(positions, axis=0)
    for i, p in enumerate(np.asarray(positions, dtype=float)):
        d = np.linalg.norm(com - p)
        np.testing.assert_allclose(coherence[i], (com - p) * (math.tanh(d - 1.0) + 1) / 2)
    np.testing.assert_allclose(repulsion, np.zeros((3, 2)), atol=1e-15)  # all > 0.55 m apart


def test_groups_are_separate_and_singles_feel_nothing():
    state = make_state(
        [[0, 0], [0, 0.4], [3, 0], [3, 0.3], [1.5, 0.2]],
        np.zeros((5, 2)),
        [[9, 0], [9, 0.4], [9, 0], [9, 0.3], [9, 0.2]],
        [0, 0, 1, 1, -1],
    )
    coherence, repulsion, gaze = _forces(state)
    pair = make_state(state.positions[:2], np.zeros((2, 2)), state.goals[:2], [0, 0])
    for got, want in zip((coherence, repulsion, gaze), _forces(pair), strict=True):
        np.testing.assert_array_equal(got[:2], want)
        np.testing.assert_array_equal(got[4], [0.0, 0.0])
    assert np.abs(repulsion[2:4]).max() > 0.25  # the second pair (0.3 m apart) repels


def test_group_of_driven_human_includes_members_of_other_models():
    # Humans 0 and 2 are social force, human 1 (their group mate) is driven by someone else.
    state = make_state([[0, 0], [0, 0.4], [0.5, -0.3]], np.zeros((3, 2)),
                       [[9, 0], [9, 0.4], [9, -0.3]], [0, 0, 0])  # fmt: skip
    everyone = make_policy(state).velocities(state)
    subset = make_policy(state, indices=[0, 2]).velocities(state)
    np.testing.assert_array_equal(subset, everyone[[0, 2]])


def test_all_alone_equals_no_groups():
    rows = SCENE
    base = make_state(rows[:, 0:2], rows[:, 2:4], rows[:, 4:6])
    alone = dataclasses.replace(base, group_ids=np.full(len(rows), -1, dtype=np.int64))
    grouped = dataclasses.replace(base, group_ids=np.asarray(GROUP_IDS, dtype=np.int64))
    policy = make_policy(base)
    np.testing.assert_array_equal(policy.velocities(alone), policy.velocities(base))
    assert np.abs(policy.velocities(grouped) - policy.velocities(base)).max() > 1e-3


def test_degenerate_groups_are_finite():
    # A member on its goal, two members on one spot, a member at rest on another's position.
    state = make_state([[1, 1], [1, 1], [2, 2], [2, 2]], [[0, 0], [0.5, 0], [0, 0], [0, 0]],
                       [[1, 1], [5, 1], [2, 2], [2, 2]], [0, 0, 1, 1])  # fmt: skip
    for config in (SocialForceConfig(), PYSF, SocialForceConfig(stop_distance_m=0.0)):
        with np.errstate(**STRICT_FLOATS):
            velocities = make_policy(state, config).velocities(state)
            forces = _forces(dataclasses.replace(state, goals=state.goals + 1.0), config)
        assert np.isfinite(velocities).all()
        assert all(np.isfinite(f).all() for f in forces)


# --- batching ----------------------------------------------------------------------------------


def _random_states(rng, count: int, n: int, grouped: bool) -> list[CrowdState]:
    states = []
    for _ in range(count):
        ids = rng.integers(-1, 3, n) if grouped else np.zeros(0, dtype=np.int64)
        states.append(
            make_state(
                rng.uniform(-3, 3, (n, 2)),
                rng.normal(0, 0.6, (n, 2)),
                rng.uniform(-3, 3, (n, 2)),
                ids,
                obstacles=(WALL,),
            )  # fmt: skip
        )
    return states


@pytest.mark.parametrize("indices", [None, [4, 0, 2]], ids=["everyone", "subset"])
def test_batched_equals_one_by_one_with_groups(indices):
    rng = np.random.default_rng(11)
    states = _random_states(rng, 6, 6, grouped=True)
    assert len({s.group_ids.tobytes() for s in states}) == 6  # different groupings
    policies = [make_policy(s, indices=indices) for s in states]
    assert SocialForcePolicy.can_batch(policies, states)
    batch = SocialForcePolicy.batch_velocities(policies, states)
    for g, (policy, state) in enumerate(zip(policies, states, strict=True)):
        assert batch[g].tobytes() == policy.velocities(state).tobytes()  # bit for bit


def test_batch_refuses_to_mix_grouped_and_ungrouped_crowds():
    rng = np.random.default_rng(12)
    states = _random_states(rng, 2, 5, grouped=True) + _random_states(rng, 2, 5, grouped=False)
    policies = [make_policy(s) for s in states]
    assert not SocialForcePolicy.can_batch(policies, states)
    assert SocialForcePolicy.can_batch(policies[2:], states[2:])
    batch = SocialForcePolicy.batch_velocities(policies[2:], states[2:])
    for g in (2, 3):
        assert batch[g - 2].tobytes() == policies[g].velocities(states[g]).tobytes()


# --- config --------------------------------------------------------------------------------------


def test_config_defaults_are_pysocialforce_applied_values():
    cfg = SocialForceConfig()
    assert cfg.group_coherence_factor_per_s2 == 1.0
    assert cfg.group_repulsion_factor_per_s2 == 1.0
    assert cfg.group_repulsion_threshold_m == 0.55
    assert cfg.group_gaze_strength_mps2 == 1.0
    assert cfg.soften_coherence_by_distance is True


@pytest.mark.parametrize(
    "bad",
    [
        {"group_coherence_factor_per_s2": -1.0},
        {"group_repulsion_factor_per_s2": float("inf")},
        {"group_repulsion_threshold_m": float("nan")},
        {"group_gaze_strength_mps2": "4"},
        {"soften_coherence_by_distance": 0},
    ],
)
def test_group_config_rejects_bad_values(bad):
    name = next(iter(bad))
    with pytest.raises(ConfigError, match=name):
        SocialForceConfig(**bad)
