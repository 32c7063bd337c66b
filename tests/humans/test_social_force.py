"""Tests of the vectorised social-force human model, including agreement with pysocialforce."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from socnav_envs.core.config import ConfigError
from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.social_force import (
    SocialForceConfig,
    SocialForcePolicy,
    obstacle_points,
)

# Agreement tolerance on positions, in metres. The model performs the same floating-point
# operations as pysocialforce 1.1.2 except for the order of a few sums, so trajectories differ
# only by rounding: the measured max |dp| over the 40 steps of the four scenes below is 4e-12 m
# (2e-15 m at 0.25 s steps without obstacles), and up to 6e-10 m on 30 random 4-6-person
# crossings at 1 s steps (chaotic amplification of rounding). 1e-6 m leaves three orders of
# margin for other platforms and numpy versions while staying far below any modelling
# difference: wrapping the interaction angle (the one knob that departs from pysocialforce)
# moves these crowds by 4.5e-3 m after a single 0.25 s step and by 0.28-7.6 m over 40 steps.
AGREEMENT_TOL_M = 1e-6
FAR_AWAY_M = np.array([1e3, 1e3])

# Degenerate scenes must not even produce a warning on the way to a finite answer.
STRICT_FLOATS = {"divide": "raise", "invalid": "raise", "over": "raise"}


def make_state(
    positions,
    velocities,
    goals,
    *,
    radius_m: float = 0.3,
    v_pref=1.0,
    obstacles=(),
    time_step_s: float = 0.25,
    robot_position=FAR_AWAY_M,
    robot_velocity=(0.0, 0.0),
    robot_visible: bool = False,
    extra_positions=None,
    extra_velocities=None,
) -> CrowdState:
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    n = len(positions)
    extra_positions = np.zeros((0, 2)) if extra_positions is None else extra_positions
    extra_velocities = np.zeros((0, 2)) if extra_velocities is None else extra_velocities
    return CrowdState(
        positions=positions,
        velocities=np.asarray(velocities, dtype=np.float64).reshape(n, 2),
        goals=np.asarray(goals, dtype=np.float64).reshape(n, 2),
        radii=np.full(n, radius_m),
        v_pref=np.broadcast_to(np.asarray(v_pref, dtype=np.float64), (n,)).copy(),
        robot_position=np.asarray(robot_position, dtype=np.float64),
        robot_velocity=np.asarray(robot_velocity, dtype=np.float64),
        robot_radius=0.3,
        robot_visible=robot_visible,
        obstacles=tuple(np.asarray(o, dtype=np.float64) for o in obstacles),
        time_step_s=time_step_s,
        extra_agents_positions=np.asarray(extra_positions, dtype=np.float64).reshape(-1, 2),
        extra_agents_velocities=np.asarray(extra_velocities, dtype=np.float64).reshape(-1, 2),
        extra_agents_radii=np.full(len(extra_positions), 0.3),
    )


def make_policy(state: CrowdState, config: SocialForceConfig | None = None, indices=None):
    policy = SocialForcePolicy(config)
    indices = np.arange(state.num_humans) if indices is None else indices
    policy.reset(state, indices, np.random.default_rng(0))
    return policy


def rollout(state: CrowdState, config: SocialForceConfig, steps: int) -> np.ndarray:
    """Positions (steps + 1, n, 2) with pysocialforce's position update ``p += v * dt``."""
    policy = make_policy(state, config)
    positions, velocities = state.positions.copy(), state.velocities.copy()
    trajectory = [positions.copy()]
    for _ in range(steps):
        current = make_state(
            positions,
            velocities,
            state.goals,
            radius_m=float(state.radii[0]),
            v_pref=state.v_pref,
            obstacles=state.obstacles,
            time_step_s=state.time_step_s,
        )
        velocities = policy.velocities(current)
        positions = positions + velocities * state.time_step_s
        trajectory.append(positions.copy())
    return np.stack(trajectory)


# --- agreement with pysocialforce ------------------------------------------------------------

# Six pedestrians crossing a 4 m circle (slightly perturbed so that nobody meets head-on exactly),
# as pysocialforce's state rows (px, py, vx, vy, gx, gy); they start at 0.8-1.0 m/s towards
# their goals.
_ANGLES = np.deg2rad([0.0, 58.0, 125.0, 180.0, 236.0, 301.0])
_STARTS = 4.0 * np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=1)
_GOALS = -_STARTS + np.array([[0.0, 0.3], [0.2, 0.0], [0.0, -0.2], [0.1, 0.4], [-0.3, 0.0], [0, 0]])
_SPEEDS = np.array([1.0, 0.9, 0.8, 1.0, 0.95, 0.85])
_VELOCITIES = (_GOALS - _STARTS) / np.linalg.norm(_GOALS - _STARTS, axis=1)[:, None]
CROSSING = np.hstack([_STARTS, _VELOCITIES * _SPEEDS[:, None], _GOALS])

# A wall across the upper half and a closed square near the middle; pysocialforce takes lines as
# (x_start, x_end, y_start, y_end), so the square is given to it as its four edges.
WALL = np.array([[-3.0, 1.6], [3.0, 1.6]])
SQUARE = np.array([[0.6, -1.2], [1.4, -1.2], [1.4, -0.4], [0.6, -0.4]])


def _as_pysocialforce_lines(obstacles) -> list[tuple[float, float, float, float]]:
    lines = []
    for vertices in obstacles:
        ends = np.roll(vertices, -1, axis=0)
        count = 1 if len(vertices) == 2 else len(vertices)
        for (x0, y0), (x1, y1) in zip(vertices[:count], ends[:count], strict=True):
            lines.append((x0, x1, y0, y1))
    return lines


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


@pytest.mark.parametrize("with_obstacles", [False, True], ids=["open", "wall+square"])
@pytest.mark.parametrize("step_width_s", [1.0, 0.25], ids=["pysf-dt1", "env-dt0.25"])
def test_matches_pysocialforce(pysocialforce_sandbox, with_obstacles, step_width_s):
    pysocialforce = pytest.importorskip("pysocialforce")  # test-only; see the sandbox fixture
    logging.getLogger().setLevel(logging.WARNING)  # silence its and numba's DEBUG logging

    obstacles = (WALL, SQUARE) if with_obstacles else ()
    steps = 40
    sim = pysocialforce.Simulator(
        CROSSING.copy(), obstacles=_as_pysocialforce_lines(obstacles) or None
    )
    sim.peds.step_width = step_width_s  # pysocialforce's scene.step_width (default 1.0 s)
    reference = sim.step(steps).get_states()[0][:, :, :2]

    # pysocialforce drives each pedestrian at, and caps it to, 1.3 x its initial speed; here that
    # speed is v_pref and the cap multiplier 1 (agent_radius 0.35 is pysocialforce's default).
    state = make_state(
        CROSSING[:, 0:2],
        CROSSING[:, 2:4],
        CROSSING[:, 4:6],
        radius_m=0.35,
        v_pref=1.3 * _SPEEDS,
        obstacles=obstacles,
        time_step_s=step_width_s,
    )
    # pysocialforce's unwrapped interaction angle (see SocialForceConfig) for a bit-level match.
    pysf = SocialForceConfig(max_speed_multiplier=1.0, wrap_interaction_angle=False)
    ours = rollout(state, pysf, steps)

    assert ours.shape == reference.shape
    np.testing.assert_allclose(ours, reference, rtol=0.0, atol=AGREEMENT_TOL_M)
    # The scene is not trivial: people are deflected well off their start-goal lines.
    along = CROSSING[:, 4:6] - CROSSING[:, 0:2]
    along /= np.linalg.norm(along, axis=1)[:, None]
    offset = ours - CROSSING[:, 0:2]
    lateral = offset[..., 0] * along[:, 1] - offset[..., 1] * along[:, 0]
    assert np.abs(lateral).max() > 0.3


# --- degenerate cases ------------------------------------------------------------------------

CONFIGS = [
    SocialForceConfig(),
    SocialForceConfig(wrap_interaction_angle=False, stop_distance_m=0.0, goal_threshold_m=0.0),
]
DEGENERATE = {
    "coincident-same-velocity": make_state([[0, 0], [0, 0]], [[0.5, 0], [0.5, 0]], [[5, 0]] * 2),
    "coincident-opposite-velocity": make_state(
        [[1, 1], [1, 1], [2, 1]], [[1, 0], [-1, 0], [0, 0]], [[5, 1], [-5, 1], [2, 5]]
    ),
    "all-at-rest": make_state([[0, 0], [1, 0], [0, 1]], np.zeros((3, 2)), [[5, 5]] * 3),
    "at-goal": make_state([[2, 3], [0, 0]], [[0, 0], [0.3, 0]], [[2, 3], [0, 0]]),
    "zero-v-pref": make_state([[0, 0], [1, 1]], [[0.2, 0], [0, 0]], [[5, 0], [0, 5]], v_pref=0),
    "on-obstacle-vertex": make_state(
        [[1, 1], [3, 3]],
        [[0, 0], [-1, 0]],
        [[5, 5], [-5, 3]],
        obstacles=[[[1, 1], [1, 1], [3, 1]], [[3, 3], [3, 3]], [[3.0, 1.0]]],
    ),
    "robot-on-human": make_state(
        [[1, 0]], [[0, 0]], [[5, 0]], robot_position=[1, 0], robot_visible=True
    ),
    "extra-agent-on-human-same-velocity": make_state(
        [[1, 0]], [[0.4, 0]], [[5, 0]], extra_positions=[[1, 0]], extra_velocities=[[0.4, 0]]
    ),
}


@pytest.mark.parametrize("config", CONFIGS, ids=["default", "wrapped-no-stop"])
@pytest.mark.parametrize("name", list(DEGENERATE))
def test_degenerate_scenes_are_finite(name, config):
    state = DEGENERATE[name]
    policy = make_policy(state, config)
    with np.errstate(**STRICT_FLOATS):
        velocities = policy.velocities(state)
    assert velocities.shape == (state.num_humans, 2)
    assert np.isfinite(velocities).all()
    assert (np.linalg.norm(velocities, axis=1) <= 1.3 * state.v_pref + 1e-12).all()


def test_coincident_pair_with_equal_velocities_feels_no_mutual_force():
    state = DEGENERATE["coincident-same-velocity"]
    # Equal bodies: the neighbour term vanishes, only the goal term acts (same for both).
    velocities = make_policy(state).velocities(state)
    alone = make_policy(state, indices=[0]).velocities(make_state([[0, 0]], [[0.5, 0]], [[5, 0]]))
    np.testing.assert_allclose(velocities, np.repeat(alone, 2, axis=0), atol=1e-12)


def test_human_at_goal_stops_or_brakes():
    state = DEGENERATE["at-goal"]
    assert np.array_equal(make_policy(state).velocities(state), np.zeros((2, 2)))
    no_stop = SocialForceConfig(stop_distance_m=0.0)
    velocities = make_policy(state, no_stop, indices=[1]).velocities(state)
    # Braking: v + dt * (-v / tau) plus a little push from the neighbour at (2, 3).
    np.testing.assert_allclose(velocities[0], [0.3 * (1 - 0.25 / 0.5), 0.0], atol=0.01)


def test_zero_v_pref_means_standing_still():
    state = DEGENERATE["zero-v-pref"]
    assert np.array_equal(make_policy(state).velocities(state), np.zeros((2, 2)))


def test_no_driven_humans():
    state = DEGENERATE["all-at-rest"]
    assert make_policy(state, indices=np.zeros(0, dtype=np.int64)).velocities(state).shape == (0, 2)


# --- behaviour -------------------------------------------------------------------------------


def test_speed_never_exceeds_cap():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 12))
        state = make_state(
            rng.uniform(-3, 3, (n, 2)),
            rng.normal(0.0, 2.0, (n, 2)),  # some start well above the cap
            rng.uniform(-3, 3, (n, 2)),
            v_pref=rng.uniform(0.0, 1.5, n),
            obstacles=[WALL, SQUARE],
            robot_position=rng.uniform(-3, 3, 2),
            robot_velocity=rng.normal(0.0, 1.0, 2),
            robot_visible=True,
            time_step_s=float(rng.choice([0.1, 0.25, 1.0])),
        )
        for config in CONFIGS:
            speeds = np.linalg.norm(make_policy(state, config).velocities(state), axis=1)
            assert (speeds <= config.max_speed_multiplier * state.v_pref * (1 + 1e-12)).all()


def _head_on_min_distance(offset_m: float, steps: int = 120) -> float:
    state = make_state([[-4, offset_m], [4, -offset_m]], np.zeros((2, 2)), [[4, 0], [-4, 0]])
    trajectory = rollout(state, SocialForceConfig(), steps)
    return float(np.linalg.norm(trajectory[:, 0] - trajectory[:, 1], axis=1).min())


def test_head_on_humans_do_not_walk_through_each_other():
    # Exactly head-on the model (like pysocialforce) ignores radii and the pair stalls with its
    # centres 0.184 m apart (measured, 0.25 s steps, radius 0.3 m): pymunk resolves that contact.
    assert _head_on_min_distance(0.0) > 0.15
    # With a 5 cm lateral offset they swerve and pass 0.597 m apart (measured).
    assert _head_on_min_distance(0.05) > 0.5


def test_obstacle_repels():
    wall = np.array([[-5.0, 0.0], [5.0, 0.0]])
    state = make_state([[0, 0.5]], [[1, 0]], [[5, 0.5]], obstacles=[wall])
    velocity = make_policy(state).velocities(state)[0]
    open_velocity = make_policy(state).velocities(make_state([[0, 0.5]], [[1, 0]], [[5, 0.5]]))[0]
    assert velocity[1] > 0.1
    assert open_velocity[1] == pytest.approx(0.0)


def test_obstacle_points_close_polygons_but_not_segments():
    segment = obstacle_points((np.array([[0.0, 0.0], [1.0, 0.0]]),), 10.0)
    assert segment.shape == (10, 2)
    assert np.allclose(segment[[0, -1]], [[0, 0], [1, 0]])
    triangle = obstacle_points((np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),), 10.0)
    assert triangle.shape == (10 + 14 + 10, 2)  # the hypotenuse is sampled, and the closing edge
    assert obstacle_points((), 10.0).shape == (0, 2)


def test_visible_robot_and_extra_agents_repel_like_pedestrians():
    human = ([[0.0, 0.0]], [[1.0, 0.0]], [[5.0, 0.0]])
    other_pos, other_vel = np.array([1.5, 0.2]), np.array([-1.0, 0.0])
    as_human = make_state(
        [human[0][0], other_pos], [human[1][0], other_vel], [human[2][0], [-5.0, 0.0]]
    )
    expected = make_policy(as_human, indices=[0]).velocities(as_human)
    as_robot = make_state(
        *human, robot_position=other_pos, robot_velocity=other_vel, robot_visible=True
    )
    as_extra = make_state(*human, extra_positions=[other_pos], extra_velocities=[other_vel])
    hidden = make_state(*human, robot_position=other_pos, robot_velocity=other_vel)
    np.testing.assert_allclose(make_policy(as_robot).velocities(as_robot), expected, atol=1e-15)
    np.testing.assert_allclose(make_policy(as_extra).velocities(as_extra), expected, atol=1e-15)
    alone = make_policy(hidden).velocities(hidden)
    assert np.abs(alone - expected).max() > 0.05


def test_all_humans_are_neighbours_of_a_subset():
    rng = np.random.default_rng(5)
    state = make_state(rng.uniform(-2, 2, (7, 2)), rng.normal(0, 0.5, (7, 2)), np.zeros((7, 2)))
    everyone = make_policy(state).velocities(state)
    subset = np.array([5, 1, 3])
    np.testing.assert_array_equal(
        make_policy(state, indices=subset).velocities(state), everyone[subset]
    )


@pytest.mark.parametrize("config", CONFIGS, ids=["default", "wrapped-no-stop"])
def test_velocities_is_pure(config):
    rng = np.random.default_rng(7)
    state = make_state(
        rng.uniform(-2, 2, (6, 2)),
        rng.normal(0, 0.5, (6, 2)),
        rng.uniform(-2, 2, (6, 2)),
        obstacles=[WALL, SQUARE],
        robot_position=[0.0, 0.0],
        robot_visible=True,
    )
    before = {name: np.copy(getattr(state, name)) for name in ("positions", "velocities", "goals")}
    policy = make_policy(state, config)
    first = policy.velocities(state)
    second = policy.velocities(state)
    assert first is not second
    np.testing.assert_array_equal(first, second)
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(state, name), value)


def test_wrapped_angle_changes_the_model():
    state = make_state(CROSSING[:, 0:2], CROSSING[:, 2:4], CROSSING[:, 4:6])
    raw = make_policy(state, SocialForceConfig(wrap_interaction_angle=False)).velocities(state)
    wrapped = make_policy(state).velocities(state)
    assert np.abs(raw - wrapped).max() > 1e-3


@pytest.mark.parametrize(
    "bad",
    [
        {"relaxation_time_s": 0.0},
        {"agent_strength_mps2": -1.0},
        {"obstacle_sigma_m": float("nan")},
        {"max_speed_multiplier": "1.3"},
        {"wrap_interaction_angle": 1},
    ],
)
def test_config_rejects_bad_values(bad):
    name = next(iter(bad))
    with pytest.raises(ConfigError, match=name):
        SocialForceConfig(**bad)


def test_config_from_dict_rejects_unknown_keys():
    assert SocialForceConfig.from_dict({"relaxation_time_s": 0.4}).relaxation_time_s == 0.4
    with pytest.raises(ConfigError, match="relaxation_time"):
        SocialForceConfig.from_dict({"relaxation_time": 0.4})


def test_policy_rejects_non_config():
    with pytest.raises(TypeError, match="SocialForceConfig"):
        SocialForcePolicy({"relaxation_time_s": 0.5})  # type: ignore[arg-type]
