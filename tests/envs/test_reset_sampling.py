"""The scenarios' scalar draws (``Scenario._sample_pair``) and the rejection loop of
``Scenario.sample_humans`` give the starts and goals of the array formulation bit for bit, and
leave the generator where it left it (the same calls, the same shapes, the same order)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from socnav_envs.core.config import EnvConfig
from socnav_envs.scenarios import SCENARIO_DEFAULTS, SCENARIOS, make_scenario
from socnav_envs.scenarios.base import MAX_SAMPLE_TRIES, Scenario
from socnav_envs.scenarios.interactions import (
    INTERACTION_SCENARIOS,
    WALL_CLEARANCE_M,
    BlindCornerScenario,
    InteractionScenario,
)

#: Every registered family but the replay (its crowd comes from a recording, not a sampler),
#: with the config that builds it (the long routes through both crowds).
FAMILIES = [
    ("circle_crossing", {}),
    ("circle_crossing", {"start_noise_m": 0.0, "circle_radius_m": 6}),
    ("square_crossing", {}),
    ("square_crossing", {"square_width_m": 7}),
    ("long_multi_goal", {"route": "center", "crowd": "circle"}),
    ("long_multi_goal", {"route": "circle", "crowd": "square"}),
    *[(name, {}) for name in SCENARIO_DEFAULTS],
]


def test_every_sampling_family_is_covered():
    assert {name for name, _ in FAMILIES} == set(SCENARIOS) - {"replay"}


def reference_sample_humans(scenario, num_humans, rng, avoid_starts, avoid_goals):
    """``Scenario.sample_humans`` as it was (array draws, ``all`` over generators)."""
    sc = scenario
    min_gap = 2 * max(sc.human_radius_m, sc.robot_radius_m) + sc.discomfort_dist_m
    start_xy = [(float(x), float(y)) for x, y in np.reshape(avoid_starts, (-1, 2))]
    goal_xy = [(float(x), float(y)) for x, y in np.reshape(avoid_goals, (-1, 2))]
    n_fixed_s, n_fixed_g = len(start_xy), len(goal_xy)
    for _ in range(num_humans):
        for _ in range(MAX_SAMPLE_TRIES):
            start = sc._sample_start(rng)
            goal = sc._sample_goal(start, rng)
            s_xy, g_xy = (float(start[0]), float(start[1])), (float(goal[0]), float(goal[1]))
            if (
                all(math.dist(s_xy, s) >= min_gap for s in start_xy)
                and all(math.dist(g_xy, g) >= min_gap for g in goal_xy)
                and reference_feasible(sc, start, goal)
            ):
                break
        else:
            raise RuntimeError("no room")
        start_xy.append(s_xy)
        goal_xy.append(g_xy)
    return (
        np.array(start_xy[n_fixed_s:], dtype=np.float64).reshape(-1, 2),
        np.array(goal_xy[n_fixed_g:], dtype=np.float64).reshape(-1, 2),
    )


def reference_feasible(sc, start, goal) -> bool:
    """The scenarios' ``_feasible`` as it was (NumPy distances for the walled ones)."""
    if not isinstance(sc, InteractionScenario) or not sc.walls:
        return sc._feasible(start, goal)
    clear = sc.human_radius_m + WALL_CLEARANCE_M
    if isinstance(sc, BlindCornerScenario):
        corner = np.array([0.0, sc.CORNER_Y_M])
        return (
            sc.route_wall_distance(start, corner) >= clear
            and sc.route_wall_distance(corner, goal) >= clear
        )
    return sc.route_wall_distance(start, goal) >= clear


def _bits(values) -> bytes:
    return np.asarray(values, dtype=np.float64).tobytes()


@pytest.mark.parametrize(("name", "extra"), FAMILIES)
def test_scalar_pair_is_the_array_draw(name, extra):
    scenario = make_scenario(EnvConfig(scenario=name, **extra))
    for seed in range(300):
        new, old = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(8):
            pair = scenario._sample_pair(new)
            assert all(type(v) is float for v in pair)
            start = scenario._sample_start(old)
            goal = scenario._sample_goal(start, old)
            assert _bits(pair) == _bits([*start, *goal])
        assert new.bit_generator.state == old.bit_generator.state


@pytest.mark.parametrize(("name", "extra"), FAMILIES)
def test_sample_humans_equals_the_reference_loop(name, extra):
    cfg = EnvConfig(scenario=name, **extra)
    scenario = make_scenario(cfg)
    start, goals = scenario.robot_route()
    sizes = (1, 2, cfg.num_humans_range[1]) if name in SCENARIO_DEFAULTS else (1, 5, 10, 14)
    for seed in range(60):
        for n in sizes:
            new, old = np.random.default_rng([seed, n]), np.random.default_rng([seed, n])
            got = scenario.sample_humans(n, new, start[None], goals[:1])
            want = reference_sample_humans(scenario, n, old, start[None], goals[:1])
            for g, w in zip(got, want, strict=True):
                assert g.dtype == w.dtype == np.float64 and g.shape == w.shape == (n, 2)
                assert g.tobytes() == w.tobytes()
            assert new.bit_generator.state == old.bit_generator.state


class _Grid(Scenario):
    """Hand-built draws: start (k, 0), goal (0, k) for k = 0, 1, 2, ... (one draw per call),
    feasible only for even k >= 2 (the loop must skip k = 0 for the robot's spacing, odd k)."""

    name = "grid"

    def __init__(self):
        super().__init__(human_radius_m=0.3, robot_radius_m=0.3, discomfort_dist_m=0.2)
        self.k = -1.0

    def _sample_start(self, rng):
        self.k += 1.0
        return np.array([self.k, 0.0])

    def _sample_goal(self, start, rng):
        return np.array([0.0, start[0]])

    def _feasible(self, start, goal):
        assert isinstance(start, np.ndarray) and isinstance(goal, np.ndarray)
        return start[0] % 2 == 0


def test_rejection_loop_by_hand():
    # min gap 2 * 0.3 + 0.2 = 0.8: the robot at (0.5, 0) / goal (0, 9) rejects k = 0 and 1
    # by its start; odd k fail _feasible; the accepted starts are k = 2, 4, 6 (2 m apart).
    starts, goals = _Grid().sample_humans(
        3, np.random.default_rng(0), np.array([[0.5, 0.0]]), np.array([[0.0, 9.0]])
    )
    np.testing.assert_array_equal(starts, [[2.0, 0.0], [4.0, 0.0], [6.0, 0.0]])
    np.testing.assert_array_equal(goals, [[0.0, 2.0], [0.0, 4.0], [0.0, 6.0]])


def test_goal_spacing_rejects_and_nan_rejects():
    class NaNFirst(_Grid):
        def _sample_start(self, rng):
            self.k += 1.0
            return np.array([math.nan if self.k == 0 else self.k * 10, 0.0])

        def _feasible(self, start, goal):
            return True

    # The NaN start's distance compares false: rejected, as ``d >= min_gap`` in the old loop.
    starts, _ = NaNFirst().sample_humans(
        1, np.random.default_rng(0), np.array([[-100.0, 0.0]]), np.zeros((0, 2))
    )
    np.testing.assert_array_equal(starts, [[10.0, 0.0]])
    # A goal too near an avoided goal rejects the pair (k = 2's goal (0, 2) vs (0, 2.5)).
    starts, goals = _Grid().sample_humans(
        1, np.random.default_rng(0), np.zeros((0, 2)), np.array([[0.0, 2.5], [0.0, 0.0]])
    )
    np.testing.assert_array_equal(starts, [[4.0, 0.0]])
    np.testing.assert_array_equal(goals, [[0.0, 4.0]])


def test_no_room_still_raises():
    class Stuck(_Grid):
        def _sample_start(self, rng):
            return np.array([0.0, 0.0])

    with pytest.raises(RuntimeError, match="could not place human 0 of 1"):
        Stuck().sample_humans(1, np.random.default_rng(0), np.zeros((1, 2)), np.zeros((0, 2)))


# ------------------------------------------------------------------------- Episode.reset/commit
def test_route_arrays_once_per_routes_and_read_only():
    from socnav_envs.core.episode import Episode

    ep = Episode(EnvConfig(num_humans=4), num_robots=3)
    ep.reset(np.random.default_rng(0))
    starts, first_goals, headings = ep._route_arrays()
    ep.reset(np.random.default_rng(1))
    again = ep._route_arrays()
    assert again[0] is starts and again[1] is first_goals and again[2] is headings
    assert not starts.flags.writeable and not first_goals.flags.writeable
    want = np.array([s for s, _ in ep.routes])
    assert starts.tobytes() == want.tobytes()
    assert first_goals.tobytes() == np.array([g[0] for _, g in ep.routes]).tobytes()
    # Robot 0 heads up the y axis; the world got float64 copies of the starts and headings.
    assert headings[0] == math.pi / 2 and len(headings) == 3
    w = ep.world
    assert w.positions[:3].tobytes() == want.tobytes()
    assert w.robot_headings.dtype == np.float64
    assert w.robot_headings.tolist() == [float(np.arctan2(*(g[0] - s)[::-1])) for s, g in ep.routes]
    assert not np.shares_memory(w.positions, starts)
    ep.routes = [(s.copy(), g.copy()) for s, g in ep.routes]  # a new routes list: new arrays
    assert ep._route_arrays()[0] is not starts


def test_paths_are_views_of_the_trail_rows():
    import gymnasium as gym

    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=3)
    env.reset(seed=2)
    ep = env.unwrapped.episode
    for k in range(5):
        env.step(k % 80)
    path = ep.progress[0].path
    assert len(path) == len(ep.record) == 6
    for k in range(1, 6):  # each step's entry: row 0 of the record's (= trail's) row, no copy
        assert path[k].base is ep.record.positions[k]
        assert path[k].tolist() == ep.record.positions[k][0].tolist()
    assert path[0].base is None  # (the start: the route's copy)
    assert list(ep.trail)[-1] is ep.record.positions[-1]


def test_a_subclass_that_replaces_a_draw_is_not_shadowed_by_the_inherited_pair():
    from socnav_envs.scenarios.crossing import CircleCrossingScenario

    class Fixed(CircleCrossingScenario):
        def _sample_start(self, rng):
            return np.array([rng.uniform(-9.0, 9.0), 7.0])

    kw = {"human_radius_m": 0.3, "robot_radius_m": 0.3, "discomfort_dist_m": 0.2}
    scenario = Fixed(circle_radius_m=4.0, start_noise_m=0.5, **kw)
    starts, goals = scenario.sample_humans(4, np.random.default_rng(3), np.zeros((0, 2)),
                                           np.zeros((0, 2)))  # fmt: skip
    assert (starts[:, 1] == 7.0).all() and (goals == -starts).all()
    want = reference_sample_humans(scenario, 4, np.random.default_rng(3), np.zeros((0, 2)),
                                   np.zeros((0, 2)))  # fmt: skip
    assert starts.tobytes() == want[0].tobytes() and goals.tobytes() == want[1].tobytes()
    # The built-in classes use their own pairs (the long route's through its crowd's).
    for name, extra in FAMILIES:
        sc = make_scenario(EnvConfig(scenario=name, **extra))
        assert sc._pair_draw().__name__ == "_sample_pair"


WALLED = [name for name, cls in INTERACTION_SCENARIOS.items() if cls.walls]


@pytest.mark.parametrize("name", WALLED)
def test_route_clear_is_the_numpy_decision(name, monkeypatch):
    scenario = make_scenario(EnvConfig(scenario=name))
    clear = scenario.human_radius_m + WALL_CLEARANCE_M
    rng = np.random.default_rng(5)
    half = scenario.arena_half_size_m + 1.0
    pairs = [tuple(rng.uniform(-half, half, (2, 2))) for _ in range(3000)]
    # Routes that end within a few ulp of the clearance from a wall (along the wall's normal
    # through its middle, and on its end points' far side): the decision is left to NumPy.
    for a, b in scenario.walls:
        mid, d = (a + b) / 2, b - a
        normal = np.array([-d[1], d[0]]) / np.hypot(*d)
        for k in range(-6, 7):
            for gap in (np.nextafter(clear, np.inf * k) if k else clear,
                        clear + k * 1e-12, clear + k * 1e-10):  # fmt: skip
                p = mid + gap * normal
                pairs.append((p, p + 3.0 * d / np.hypot(*d)))
                pairs.append((b + gap * d / np.hypot(*d), b + (gap + 2.0) * d / np.hypot(*d)))
    calls = []
    original = type(scenario).route_wall_distance
    monkeypatch.setattr(type(scenario), "route_wall_distance",
                        lambda self, p, q: calls.append(1) or original(self, p, q))  # fmt: skip
    for p, q in pairs:
        want = original(scenario, p, q) >= clear
        assert scenario.route_clear(p, q, clear) == want
    fallbacks = len(calls)
    assert 0 < fallbacks < len(pairs) // 10  # the boundary cases only


def test_route_clear_by_hand():
    scenario = make_scenario(EnvConfig(scenario="narrow_corridor"))  # walls x = +-1.1
    clear = 0.4
    # A route along x = 0.7 is 0.4 m from the right wall (exactly, in floats: 1.1 - 0.7).
    assert (1.1 - 0.7) >= clear and scenario.route_clear(
        np.array([0.7, -2.0]), np.array([0.7, 2.0]), clear
    ) == (scenario.route_wall_distance(np.array([0.7, -2.0]), np.array([0.7, 2.0])) >= clear)
    assert scenario.route_clear(np.array([0.0, -2.0]), np.array([0.0, 2.0]), clear)
    assert not scenario.route_clear(np.array([0.9, -2.0]), np.array([0.0, 2.0]), clear)
    assert not scenario.route_clear(np.array([-2.0, 0.0]), np.array([2.0, 0.0]), clear)  # crosses
