"""The named interaction scenarios: registration and defaults, placement clear of walls and of
each other, each scenario's geometry, ORCA and social-force episodes to the end, feasibility.

(``check_env``, seeded rollouts, pickling and the vector env's bit-identity run for these ids
too: tests/envs/test_envs.py and test_vector_env.py parametrize over ``ENV_IDS``.)
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from socnav_envs import ENV_IDS
from socnav_envs.core.config import EnvConfig
from socnav_envs.core.episode import Episode
from socnav_envs.scenarios import SCENARIOS, scenario_defaults
from socnav_envs.scenarios.interactions import (
    INTERACTION_SCENARIOS,
    WALL_CLEARANCE_M,
    segment_distance,
)

IDS = {
    "FrontalApproach-v0": "frontal_approach",
    "Overtaking-v0": "overtaking",
    "Intersection-v0": "intersection",
    "NarrowCorridor-v0": "narrow_corridor",
    "Doorway-v0": "doorway",
    "BlindCorner-v0": "blind_corner",
    "ParallelTraffic-v0": "parallel_traffic",
}
RADIUS_M = 0.3  # human and robot radius (WorldConfig defaults)
MIN_GAP_M = 2 * RADIUS_M + 0.2  # 2r + d_c between starts (and between goals)


def make(env_id: str, **kwargs) -> gym.Env:
    return gym.make(f"socnav_envs:{env_id}", **kwargs)


def point_segment(p, a, b) -> float:
    """Distance from p to segment a-b, written out independently of the module under test."""
    (px, py), (ax, ay), (bx, by) = p, a, b
    dx, dy = bx - ax, by - ay
    t = max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(ax + t * dx - px, ay + t * dy - py)


def placements(name: str, seeds=range(25), num_humans: int = 6):
    """(scenario, starts, goals, speeds) of ``num_humans`` humans per seed."""
    cfg = EnvConfig(scenario=name, num_humans=num_humans)
    ep = Episode(cfg)
    for seed in seeds:
        ep.reset(np.random.default_rng(seed))
        yield ep.scenario, ep.human_starts.copy(), ep.human_goals.copy(), ep.human_v_pref.copy()


# ------------------------------------------------------------------------ registry
def test_every_scenario_is_registered_with_its_id():
    assert set(IDS) <= set(ENV_IDS)  # so the registry-wide contract tests cover them
    assert set(IDS.values()) == set(INTERACTION_SCENARIOS) <= set(SCENARIOS)
    for env_id, name in IDS.items():
        env = make(env_id)
        assert env.unwrapped.config.scenario == name
        assert env.unwrapped.scenario.name == name
        env.close()


def test_scenario_defaults_apply_unless_given():
    env = make("Doorway-v0")
    cfg = env.unwrapped.config
    assert (cfg.num_humans, cfg.humans_return, cfg.time_limit_per_goal_s) == (4, True, 30.0)
    assert cfg.social_force == {"obstacle_sigma_m": 0.1}
    env = make("Doorway-v0", num_humans=2, time_limit_per_goal_s=12.0, social_force={})
    cfg = env.unwrapped.config
    assert (cfg.num_humans, cfg.time_limit_per_goal_s, cfg.social_force) == (2, 12.0, {})
    # The generic env takes them from the scenario name as well; other scenarios have none.
    from socnav_envs import SocNavEnv

    assert SocNavEnv(scenario="overtaking").config.num_humans == 2
    assert scenario_defaults("circle") == {} and scenario_defaults(3) == {}
    assert make("CircleCrossing-v0").unwrapped.config.time_limit_per_goal_s == 25.0


def test_blind_corner_defaults_to_the_occluding_sensor():
    env = make("BlindCorner-v0")
    assert env.unwrapped.config.sensor.occlusion is True
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        # Every human starts in the hidden arm: the inner wall hides all of them.
        assert info["num_visible"] == 0 and not obs["mask"].any()
        assert info["num_humans"] == 3
    assert make("BlindCorner-v0", sensor=None).unwrapped.config.sensor is None


def test_walls_join_the_config_obstacles():
    extra = ((5.0, -5.0), (5.0, -4.0))
    env = make("NarrowCorridor-v0", obstacles=(extra,))
    obstacles = env.unwrapped.world.obstacles
    assert len(obstacles) == 3
    np.testing.assert_array_equal(obstacles[0], np.array(extra))
    np.testing.assert_array_equal(obstacles[1], [[-1.1, -6.0], [-1.1, 6.0]])
    np.testing.assert_array_equal(obstacles[2], [[1.1, -6.0], [1.1, 6.0]])
    # Open scenarios have no walls of their own.
    assert make("CircleCrossing-v0").unwrapped.world.obstacles == ()
    assert make("Intersection-v0").unwrapped.world.obstacles == ()


def test_walled_scenarios_refuse_several_robots():
    cfg = EnvConfig(scenario="doorway")
    with pytest.raises(ValueError, match="num_robots=2 is not supported"):
        Episode(cfg, num_robots=2)
    assert len(Episode(EnvConfig(scenario="intersection"), num_robots=2).routes) == 2


def test_bad_human_speeds_raise(monkeypatch):
    from socnav_envs.scenarios.interactions import OvertakingScenario

    monkeypatch.setattr(OvertakingScenario, "human_speeds", lambda self, n, rng: np.full(n, -1.0))
    ep = Episode(EnvConfig(scenario="overtaking", num_humans=2))
    with pytest.raises(ValueError, match="human_speeds must be 2 finite speeds > 0"):
        ep.reset(np.random.default_rng(0))


# ------------------------------------------------------------------------ placement
@pytest.mark.parametrize("name", sorted(IDS.values()))
def test_humans_placed_clear_of_walls_and_each_other(name):
    for scenario, starts, goals, _ in placements(name):
        walls = scenario.obstacles()
        robot_start, robot_goals = scenario.robot_route()
        for points in (starts, goals):
            gaps = np.hypot(*(points[:, None] - points[None]).transpose(2, 0, 1))
            np.fill_diagonal(gaps, np.inf)
            assert gaps.min() >= MIN_GAP_M
        assert np.hypot(*(starts - robot_start).T).min() >= MIN_GAP_M
        assert np.hypot(*(goals - robot_goals[0]).T).min() >= MIN_GAP_M
        for p in (*starts, *goals):
            for a, b in walls:
                assert point_segment(p, a, b) >= RADIUS_M + WALL_CLEARANCE_M - 1e-12


@pytest.mark.parametrize("name", sorted(IDS.values()))
def test_robot_route_is_clear_of_the_walls(name):
    scenario = SCENARIOS[name](EnvConfig(scenario=name))
    start, goals = scenario.robot_route()
    legs = np.vstack([start[None], goals])
    for p, q in zip(legs[:-1], legs[1:]):
        for a, b in scenario.obstacles():
            assert segment_distance(p, q, a, b) >= RADIUS_M + 0.2  # the robot passes with room


def test_segment_distance_hand_cases():
    z = np.array
    assert segment_distance(z([0, -1]), z([0, 1]), z([-1, 0]), z([1, 0])) == 0.0  # crossing
    assert segment_distance(z([0, 0]), z([1, 0]), z([0, 2]), z([1, 2])) == 2.0  # parallel
    assert segment_distance(z([0, 0]), z([1, 0]), z([4, 4]), z([4, 9])) == 5.0  # end to end


def test_placement_is_seeded():
    a = list(placements("overtaking", seeds=[3, 3, 4], num_humans=3))
    for x, y in zip(a[0][1:], a[1][1:]):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0][1], a[2][1])


# ------------------------------------------------------------------------ geometry
def test_frontal_approach_goals_lie_behind_the_robot():
    for _, starts, goals, _ in placements("frontal_approach"):
        assert (np.abs(starts[:, 0]) <= 0.5).all() and (starts[:, 1] >= 0.0).all()
        assert (goals[:, 1] < -4.0 - 2 * RADIUS_M).all()  # behind the robot's start
        np.testing.assert_array_equal(goals[:, 0], starts[:, 0])  # straight down its path


def test_overtaking_humans_are_slower_and_walk_the_robot_way():
    for _, starts, goals, speeds in placements("overtaking"):
        assert ((speeds >= 0.3) & (speeds <= 0.5)).all()
        assert (starts[:, 1] > -4.0).all() and (goals[:, 1] > 4.0).all()
        np.testing.assert_array_equal(goals[:, 0], starts[:, 0])
    # The humans walk at their own speeds; a context phase's speed overrides them.
    env = make("Overtaking-v0", human_policy="linear")
    env.reset(seed=1)
    speeds = env.unwrapped.episode.human_v_pref.copy()
    env.step(0)
    np.testing.assert_allclose(np.hypot(*env.unwrapped.world.velocities[1:].T), speeds)
    env = make("Overtaking-v0", context_shift=[{"from_goal": 0, "human_v_pref_mps": 0.8}])
    env.reset(seed=1)
    np.testing.assert_array_equal(env.unwrapped.episode.human_v_pref, [0.8, 0.8])


def test_intersection_flow_crosses_the_middle_perpendicularly():
    sides = set()
    for _, starts, goals, _ in placements("intersection"):
        np.testing.assert_array_equal(goals[:, 1], starts[:, 1])  # along x
        assert (np.abs(starts[:, 1]) <= 1.0).all()
        assert (np.sign(starts[:, 0]) == -np.sign(goals[:, 0])).all()  # crosses x = 0
        assert (np.abs(starts[:, 0]) >= 2.0).all()
        sides |= set(np.sign(starts[:, 0]).tolist())
    assert sides == {-1.0, 1.0}


def test_narrow_corridor_traffic_both_ways_inside_the_walls():
    directions = set()
    for scenario, starts, goals, _ in placements("narrow_corridor"):
        (a0, _), (b0, _) = scenario.obstacles()
        assert abs(b0[0] - a0[0]) == 2.2  # the corridor's width
        assert (np.abs(starts[:, 0]) <= 0.55).all()
        np.testing.assert_array_equal(goals[:, 0], starts[:, 0])
        directions |= set(np.sign(goals[:, 1] - starts[:, 1]).tolist())
    assert directions == {-1.0, 1.0}
    assert make("NarrowCorridor-v0").unwrapped.config.humans_return is True


def test_doorway_every_route_passes_the_gap():
    directions = set()
    for scenario, starts, goals, _ in placements("doorway"):
        (_, post_left), (post_right, _) = scenario.obstacles()
        assert post_right[0] - post_left[0] == pytest.approx(1.1)  # the door's width
        assert (np.sign(starts[:, 1]) == -np.sign(goals[:, 1])).all()  # opposite sides
        t = starts[:, 1] / (starts[:, 1] - goals[:, 1])
        x_at_wall = starts[:, 0] + t * (goals[:, 0] - starts[:, 0])
        assert (np.abs(x_at_wall) <= 0.55 - RADIUS_M).all()  # through the gap
        directions |= set(np.sign(goals[:, 1]).tolist())
    assert directions == {-1.0, 1.0}


def test_doorway_way_point_for_a_human_pushed_off_its_line():
    scenario = SCENARIOS["doorway"](EnvConfig(scenario="doorway"))
    positions = np.array([[2.0, -1.0], [0.1, -2.0], [3.0, 2.0]])
    goals = np.array([[0.1, 3.0], [0.0, 3.0], [4.0, 4.0]])
    targets = scenario.human_targets(positions, goals)
    # Blocked by the wall -> the door's middle 0.5 m past it; through the gap or on the same
    # side -> its goal.
    np.testing.assert_array_equal(targets, [[0.0, 0.5], [0.0, 3.0], [4.0, 4.0]])


def test_blind_corner_humans_start_hidden_and_turn_at_the_corner():
    for scenario, starts, goals, _ in placements("blind_corner"):  # noqa: B007 (used below)
        assert (starts[:, 0] >= 2.5).all()  # in the hidden arm
        assert ((starts[:, 1] > 0.9 + RADIUS_M) & (starts[:, 1] < 3.1 - RADIUS_M)).all()
        assert (np.abs(goals[:, 0]) <= 0.55).all() and (goals[:, 1] <= -4.5).all()
    positions = np.array([[4.0, 2.0], [0.3, 1.9], [0.0, -5.0], [0.2, 1.8]])
    goals = np.array([[0.0, -6.0], [0.0, -6.0], [4.0, 2.0], [4.0, 2.0]])
    np.testing.assert_array_equal(
        scenario.human_targets(positions, goals),
        [[0.0, 2.0], [0.0, -6.0], [0.0, 2.0], [4.0, 2.0]],
    )
    start, route = scenario.robot_route()
    np.testing.assert_array_equal(route, [[0.0, 2.0], [4.5, 2.0]])


def test_parallel_traffic_lanes_and_directions():
    for _, starts, goals, _ in placements("parallel_traffic", num_humans=8):
        lanes = np.array([-2.2, -1.1, 1.1, 2.2])
        assert (np.abs(starts[:, :1] - lanes).min(axis=1) <= 0.15).all()
        np.testing.assert_array_equal(goals[:, 0], starts[:, 0])
        step = goals[:, 1] - starts[:, 1]
        np.testing.assert_allclose(step, np.where(starts[:, 0] < 0, 14.0, -14.0), atol=1e-12)


# ------------------------------------------------------------------------ episodes
@pytest.mark.parametrize("env_id", sorted(IDS))
@pytest.mark.parametrize("policy", ["orca", "social_force"])
def test_episode_runs_to_the_end(env_id, policy):
    env = make(env_id, human_policy=policy)
    env.action_space.seed(0)
    env.reset(seed=0)
    cfg = env.unwrapped.config
    assert env.unwrapped.progress.time_limit_s == cfg.time_limit_per_goal_s * len(
        env.unwrapped.progress.route_goals
    )
    for _ in range(1000):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and np.isfinite(obs["humans"]).all()
        if terminated or truncated:
            break
    assert terminated or truncated
    assert info["metrics"]["time_s"] <= env.unwrapped.progress.time_limit_s
    positions = env.unwrapped.world.positions
    for p in positions:  # nobody inside a wall (pymunk keeps them out)
        for a, b in env.unwrapped.world.obstacles:
            assert point_segment(p, a, b) >= RADIUS_M - 0.05


def _go_straight(env, seed: int) -> dict:
    """Drive the robot straight at its current goal at full speed until the episode ends."""
    obs, _ = env.reset(seed=seed)
    for _ in range(1000):
        d = obs["robot"][5:7] - obs["robot"][:2]
        action = (d / max(float(np.hypot(*d)), 1e-9)).astype(np.float32)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info["metrics"]
    raise AssertionError("episode did not end")


@pytest.mark.parametrize("env_id", sorted(IDS))
def test_straight_to_goal_succeeds_without_humans(env_id):
    env = make(env_id, num_humans=0, action_type="continuous")
    metrics = _go_straight(env, 0)
    assert metrics["success"] and not metrics["collision"]


@pytest.mark.parametrize("env_id", ["Intersection-v0", "ParallelTraffic-v0"])
def test_straight_to_goal_succeeds_past_static_humans_off_its_path(env_id):
    env = make(env_id, human_policy="static", action_type="continuous")
    for seed in range(5):
        metrics = _go_straight(env, seed)
        assert metrics["success"] and not metrics["collision"]


@pytest.mark.parametrize("env_id", ["Doorway-v0", "BlindCorner-v0", "Overtaking-v0"])
def test_pickle_round_trip_mid_episode(env_id):
    import pickle

    env = make(env_id, human_policy="social_force").unwrapped
    env.reset(seed=2)
    for _ in range(5):
        env.step(76)  # full speed, heading -y (away from the humans and the walls)
    copy = pickle.loads(pickle.dumps(env))
    for action in (72, 64, 76, 76):
        a, b = env.step(action), copy.step(action)
        assert a[0]["humans"].tobytes() == b[0]["humans"].tobytes() and a[1:4] == b[1:4]
