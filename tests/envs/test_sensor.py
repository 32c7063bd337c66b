"""Partial observability (``sensor=``): the geometry on hand-built scenes, the noise and
drop-out statistics, determinism, and the sensor in every env face (single, multi-robot,
vector) and in the rendering."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from socnav_envs.core.config import ConfigError, EnvConfig
from socnav_envs.core.sensor import Sensor, SensorConfig, wall_segments
from socnav_envs.envs.parallel import MultiRobotEnv
from socnav_envs.envs.socnav_env import SocNavEnv
from tests.envs.test_vector_env import assert_same, run_both

R = 0.3  # every body's radius in these scenes
NOISY = {
    "range_m": 6.0,
    "fov_rad": 1.5 * math.pi,
    "occlusion": True,
    "position_noise_m": 0.1,
    "velocity_noise_mps": 0.05,
    "dropout_prob": 0.2,
}


def seen(config: SensorConfig, positions, heading=0.0, obstacles=(), present=None, origin=(0, 0)):
    """The geometric visibility of bodies at ``positions`` (radius R) from ``origin``."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    present = np.ones(len(positions), bool) if present is None else np.asarray(present)
    sensor = Sensor(config, obstacles)
    return sensor.geometric(
        np.asarray(origin, float), heading, positions, np.full(len(positions), R), present
    ).tolist()


# ---------------------------------------------------------------------------------- geometry
def test_human_behind_a_wall_is_hidden_beside_it_visible():
    wall = [((1.0, -1.0), (1.0, 1.0))]
    occluding = SensorConfig(occlusion=True)
    # (2, 0) straight behind; (2, 3) crosses x = 1 at y = 1.5, past the wall's end; (0.5, 0)
    # in front of it; (2, 2) crosses exactly at the wall's end point (touching blocks).
    humans = [(2.0, 0.0), (2.0, 3.0), (0.5, 0.0), (2.0, 2.0)]
    assert seen(occluding, humans, obstacles=wall) == [False, True, True, False]
    assert seen(SensorConfig(), humans, obstacles=wall) == [True] * 4  # occlusion off
    # A polygon hides what lies behind it through any edge, the closing edge included.
    box = [((1.0, -0.5), (1.0, 0.5), (1.5, 0.5), (1.5, -0.5))]
    assert seen(occluding, [(3.0, 0.0), (3.0, 3.0), (-3.0, 0.0)], obstacles=box) == [
        False, True, True,
    ]  # fmt: skip
    # From (1.25, -3) straight up, the sight line meets only the box's bottom edge
    # (1.5, -0.5) -> (1.0, -0.5), which closes the polygon.
    assert seen(occluding, [(1.25, 3.0)], obstacles=box, origin=(1.25, -3.0)) == [False]
    # A wall seen edge-on (parallel to the sight line) has no thickness: it does not block.
    assert seen(occluding, [(3.0, 0.0)], obstacles=[((1.0, 0.0), (2.0, 0.0))]) == [True]


def test_wall_segments_are_the_worlds():
    segs = wall_segments([((0, 0), (1, 0)), ((0, 0), (1, 0), (1, 1))])
    assert segs.shape == (4, 2, 2)
    assert segs[0].tolist() == [[0, 0], [1, 0]]
    assert segs[3].tolist() == [[1, 1], [0, 0]]  # the triangle's closing edge
    assert wall_segments(()).shape == (0, 2, 2)


def test_range_is_inclusive_and_on_centres():
    near = SensorConfig(range_m=3.0)
    assert seen(near, [(2.9, 0.0), (3.0, 0.0), (0.0, -3.1), (2.1, 2.1)]) == [
        True,
        True,
        False,
        True,
    ]  # fmt: skip  (2.1 √2 = 2.97 m)
    assert seen(SensorConfig(), [(1e3, 0.0)]) == [True]  # inf: unlimited


def test_field_of_view_is_centred_on_the_heading():
    quarter = SensorConfig(fov_rad=math.pi / 2)  # ±45° about the heading
    up = math.pi / 2
    at = [(math.cos(up + a), math.sin(up + a)) for a in np.deg2rad([0, 40, -44, 46, -50, 180])]
    assert seen(quarter, at, heading=up) == [True, True, True, False, False, False]
    # Wrap-around: heading just below π, a human just past −π is 2° off.
    h = math.pi - np.deg2rad(1)
    p = [(math.cos(-math.pi + np.deg2rad(1)), math.sin(-math.pi + np.deg2rad(1)))]
    assert seen(SensorConfig(fov_rad=np.deg2rad(4.2)), p, heading=h) == [True]
    assert seen(SensorConfig(fov_rad=np.deg2rad(3.8)), p, heading=h) == [False]
    assert seen(SensorConfig(fov_rad=np.deg2rad(4.2)), [(-1, -0.1)], heading=h) == [False]


def test_human_occluded_by_a_nearer_human():
    cfg = SensorConfig(occlusion=True)
    # h0 at 2 m in front; h1 straight behind it; h2's sight line passes 0.345 m from h0's
    # centre (> r), h3's 0.248 m (< r); h4 is nearer than h0 and beside it.
    humans = [(2.0, 0.0), (4.0, 0.0), (4.0, 0.7), (4.0, -0.5), (1.0, 0.8)]
    assert seen(cfg, humans) == [True, False, True, False, True]
    # A tangent sight line does not block: h0 at distance exactly r from the line y = 0.
    assert seen(cfg, [(2.0, R), (4.0, 0.0)]) == [True, True]
    # An absent human hides nobody and is never seen.
    assert seen(cfg, humans[:2], present=[False, True]) == [False, True]
    # A farther human never hides a nearer one, even on the same line.
    assert seen(cfg, [(4.0, 0.0), (2.0, 0.0)]) == [False, True]


# ---------------------------------------------------------------------------------- noise
def _many_detections(cfg: SensorConfig, steps: int, m: int = 50):
    sensor = Sensor(cfg)
    pos = np.column_stack([np.linspace(1, 5, m), np.zeros(m)])
    vel = np.tile([0.5, -0.25], (m, 1))
    out = [
        sensor.detect(123, t, 0, np.zeros(2), 0.0, pos, vel, np.full(m, 0.05), np.ones(m, bool))
        for t in range(steps)
    ]
    return pos, vel, out


def test_noise_is_zero_mean_with_the_configured_sigma():
    cfg = SensorConfig(position_noise_m=0.2, velocity_noise_mps=0.05)
    pos, vel, out = _many_detections(cfg, 400)  # 20 000 bodies, 40 000 coordinates each
    dp = np.stack([d.positions for d in out]) - pos
    dv = np.stack([d.velocities for d in out]) - vel
    assert all(d.visible.all() for d in out)  # no drop-out configured
    n = dp.size
    assert abs(dp.mean()) < 4 * 0.2 / math.sqrt(n)
    assert abs(dv.mean()) < 4 * 0.05 / math.sqrt(n)
    assert dp.std() == pytest.approx(0.2, rel=0.02)
    assert dv.std() == pytest.approx(0.05, rel=0.02)
    # x and y are independent draws.
    assert abs(np.corrcoef(dp[..., 0].ravel(), dp[..., 1].ravel())[0, 1]) < 0.03


def test_dropout_rate():
    pos, _, out = _many_detections(SensorConfig(dropout_prob=0.3), 400)
    missed = 1.0 - np.mean([d.visible for d in out])
    assert missed == pytest.approx(0.3, abs=4 * math.sqrt(0.3 * 0.7 / 20_000))
    # Without noise the reported states are the true ones, bit for bit.
    assert all(np.array_equal(d.positions, pos) for d in out)


def test_detections_are_a_function_of_seed_step_and_agent():
    cfg = SensorConfig(position_noise_m=0.1, dropout_prob=0.5)
    sensor = Sensor(cfg)
    pos, vel = np.array([[1.0, 0.0], [2.0, 1.0]]), np.zeros((2, 2))
    args = (np.zeros(2), 0.0, pos, vel, np.full(2, R), np.ones(2, bool))
    a = sensor.detect(7, 3, 0, *args)
    assert_same(a._asdict(), Sensor(cfg).detect(7, 3, 0, *args)._asdict())
    for other in ((8, 3, 0), (7, 4, 0), (7, 3, 1)):
        assert not np.array_equal(a.positions, sensor.detect(*other, *args).positions)
    # Changing σ leaves the drop-outs alike (uniforms are drawn first, whatever the config).
    drop = [Sensor(SensorConfig(dropout_prob=0.5, position_noise_m=s)) for s in (0.0, 0.3)]
    for t in range(20):
        v0, v1 = (d.detect(7, t, 0, *args).visible for d in drop)
        assert np.array_equal(v0, v1)


def test_episode_seed_does_not_advance_the_generator():
    rng = np.random.default_rng(5)
    twin = np.random.default_rng(5)
    seed = Sensor.episode_seed(rng)
    assert seed == Sensor.episode_seed(rng)
    assert rng.integers(1 << 62) == twin.integers(1 << 62)


def test_episode_seed_is_a_copys_next_raw_draw():
    # The PCG64 step in Python integers == random_raw() of a deep copy, over many states
    # (fresh seeds, advanced streams, buffered 32-bit halves, jumped streams, states whose
    # rotation is 0 and 63); another bit generator still goes through the copy.
    import copy

    def by_copy(rng):
        return int(copy.deepcopy(rng.bit_generator).random_raw())

    rng = np.random.default_rng(0)
    for k in range(3000):
        g = np.random.default_rng(k * 7919 + 1)
        g.random(k % 13)
        if k % 3 == 0:
            g.integers(0, 2**31, dtype=np.uint32)  # leaves a buffered uint32 half
        if k % 50 == 0:
            g = np.random.Generator(g.bit_generator.jumped())
        assert Sensor.episode_seed(g) == by_copy(g)
    rotations = set()
    while len(rotations) < 2:  # states whose next output rotates by 0 and by 63
        g = np.random.default_rng(int(rng.integers(1 << 62)))
        st = g.bit_generator.state["state"]
        nxt = (st["state"] * 0x2360ED051FC65DA44385DF649FCCF645 + st["inc"]) % (1 << 128)
        if (nxt >> 122) in (0, 63):
            rotations.add(nxt >> 122)
            assert Sensor.episode_seed(g) == by_copy(g)
    other = np.random.Generator(np.random.MT19937(4))
    assert Sensor.episode_seed(other) == by_copy(other)
    assert other.integers(1 << 62) == np.random.Generator(np.random.MT19937(4)).integers(1 << 62)


# ---------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "values, message",
    [
        ({"range_m": 0.0}, "range_m=0.0 must be in (0, inf]"),
        ({"range_m": -1}, "range_m=-1.0"),
        ({"fov_rad": 7.0}, "fov_rad=7.0 must be in (0, 6.28319]"),
        ({"fov_rad": 0}, "fov_rad=0.0"),
        ({"occlusion": 1}, "occlusion=1 must be True or False"),
        ({"position_noise_m": -0.1}, "position_noise_m=-0.1"),
        ({"velocity_noise_mps": float("nan")}, "velocity_noise_mps=nan"),
        ({"position_noise_m": 11}, "position_noise_m=11.0 must be in [0, 10]"),
        ({"dropout_prob": 1.0}, "dropout_prob=1.0 must be < 1"),
        ({"dropout_prob": 1.5}, "dropout_prob=1.5 must be in [0, 1]"),
        ({"range": 3.0}, "unknown SensorConfig key(s) ['range']"),
    ],
)
def test_bad_sensor_config_raises(values, message):
    with pytest.raises(ConfigError) as err:
        EnvConfig(sensor=values)
    assert message in str(err.value)
    with pytest.raises(ValueError, match="sensor="):
        EnvConfig(sensor=3.0)


def test_sensor_field_takes_a_config_a_dict_or_none():
    assert EnvConfig().sensor is None
    assert EnvConfig(sensor={"range_m": 4}).sensor == SensorConfig(range_m=4.0)
    cfg = SensorConfig(fov_rad=2.0)
    assert EnvConfig(sensor=cfg).sensor is cfg
    env = gym.make("socnav_envs:CircleCrossing-v0", sensor={"occlusion": True})
    assert env.unwrapped.config.sensor == SensorConfig(occlusion=True)


# ---------------------------------------------------------------------------------- envs
def _rollout(env, seed: int, steps: int, actions_seed: int = 0):
    """Observations, rewards and infos of ``steps`` steps (resets when an episode ends)."""
    rng = np.random.default_rng(actions_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(80)))
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            out.append(env.reset())
    return out


def test_sensor_off_is_todays_observation_exactly():
    """``sensor=None`` observes every human exactly (rows = the world's state); a sensor that
    limits nothing gives the same observation bit for bit, with ``num_visible`` added."""
    off = SocNavEnv(num_humans=6)
    unlimited = SocNavEnv(num_humans=6, sensor={})
    for a, b in zip(_rollout(off, 4, 40), _rollout(unlimited, 4, 40)):
        assert_same(a[0], b[0])
        info = dict(b[-1])
        assert info.pop("num_visible") == 6
        assert_same(a[-1], info)
    obs, _ = off.reset(seed=9)
    w = off.world
    assert np.array_equal(obs["humans"][:, :2], w.positions[1:].astype(np.float32))
    assert np.array_equal(obs["humans"][:, 2:4], w.velocities[1:].astype(np.float32))
    assert obs["mask"].tolist() == [1] * 6


def test_crowd_identical_with_the_sensor_on_or_off():
    """The sensor draws nothing from the env's generator: same crowd, same episodes (also
    after unseeded resets), only the observation differs."""
    off = SocNavEnv(num_humans=5)
    on = SocNavEnv(num_humans=5, sensor=NOISY)
    rng = np.random.default_rng(1)
    for episode in range(3):
        seed = 3 if episode == 0 else None
        off.reset(seed=seed)
        on.reset(seed=seed)
        for _ in range(30):
            a = int(rng.integers(80))
            _, r0, t0, u0, _ = off.step(a)
            _, r1, t1, u1, _ = on.step(a)
            assert off.world.positions.tobytes() == on.world.positions.tobytes()
            assert (r0, t0, u0) == (r1, t1, u1)
            if t0 or u0:
                break


def test_walls_hide_every_human_at_reset():
    """A box of walls around the robot's start hides the whole crowd (occlusion on)."""
    h = 0.7
    x0, y0 = 0.0, -4.0
    corners = [(x0 - h, y0 - h), (x0 + h, y0 - h), (x0 + h, y0 + h), (x0 - h, y0 + h)]
    walls = [(corners[k], corners[(k + 1) % 4]) for k in range(4)]
    env = SocNavEnv(num_humans=6, obstacles=walls, sensor={"occlusion": True})
    obs, info = env.reset(seed=0)
    humans = env.world.positions[1:]
    assert (np.abs(humans - (x0, y0)).max(axis=1) > h).all()  # all outside the box
    assert obs["mask"].tolist() == [0] * 6 and not obs["humans"].any()
    assert info["num_visible"] == 0
    obs, info = SocNavEnv(num_humans=6, obstacles=walls, sensor={}).reset(seed=0)
    assert obs["mask"].tolist() == [1] * 6 and info["num_visible"] == 6


def test_observation_is_the_sensors_view_of_the_state():
    """Mask = the sensor's geometry from the robot's centre and heading; the rows of the seen
    humans are the true state (no noise), the others zero; ``num_visible`` counts them."""
    cfg = SensorConfig(range_m=4.0, fov_rad=math.pi, occlusion=True)
    env = SocNavEnv(num_humans=8, sensor=cfg, obstacles=[((-1.0, 0.0), (1.0, 0.0))])
    obs, info = env.reset(seed=2)
    counts = []
    rng = np.random.default_rng(0)
    for _ in range(40):
        w = env.world
        want = Sensor(cfg, env.config.obstacles).geometric(
            w.positions[0], w.robot_headings[0], w.positions[1:], w.radii[1:], np.ones(8, bool)
        )
        assert obs["mask"].astype(bool).tolist() == want.tolist()
        assert obs["robot"][8] == np.float32(w.robot_headings[0])
        rows = obs["humans"]
        assert np.array_equal(rows[want, :2], w.positions[1:][want].astype(np.float32))
        assert not rows[~want].any()
        assert info["num_visible"] == want.sum()
        counts.append(int(want.sum()))
        obs, _, terminated, truncated, info = env.step(int(rng.integers(80)))
        if terminated or truncated:
            break
    assert 0 < min(counts) or max(counts) > min(counts)  # the view changes over the run


def test_noise_and_dropout_only_on_seen_rows():
    env = SocNavEnv(num_humans=6, sensor={"position_noise_m": 0.05, "dropout_prob": 0.4})
    obs, _ = env.reset(seed=1)
    missed = 0
    for _ in range(30):
        w = env.world
        m = obs["mask"].astype(bool)
        missed += int((~m).sum())
        assert not obs["humans"][~m].any()
        err = obs["humans"][m, :2] - w.positions[1:][m]
        assert 0 < np.abs(err).max() < 0.05 * 6
        assert np.array_equal(obs["humans"][m, 4], w.radii[1:][m].astype(np.float32))
        obs, *_ = env.step(0)
    assert 0.2 < missed / (30 * 6) < 0.6


def test_determinism_per_seed_and_across_two_envs():
    a = _rollout(SocNavEnv(num_humans=6, sensor=NOISY), 11, 60)
    b = _rollout(SocNavEnv(num_humans=6, sensor=NOISY), 11, 60)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            assert_same(u, v)
    c = _rollout(SocNavEnv(num_humans=6, sensor=NOISY), 12, 60)
    assert not np.array_equal(a[0][0]["humans"], c[0][0]["humans"])
    # Two episodes of one env differ in their noise (a new sensor seed per episode).
    env = SocNavEnv(num_humans=6, sensor={"position_noise_m": 0.1}, human_policy="static")
    first, _ = env.reset(seed=0)
    again, _ = env.reset(seed=0)
    other, _ = env.reset()
    assert_same(first, again)
    assert not np.array_equal(first["humans"], other["humans"])


def test_peek_equals_step_with_noise_and_changes_nothing():
    kwargs = {"num_humans": 6, "sensor": NOISY}
    env, twin = SocNavEnv(**kwargs), SocNavEnv(**kwargs)
    env.reset(seed=5)
    twin.reset(seed=5)
    rng = np.random.default_rng(3)
    for _ in range(25):
        a = int(rng.integers(80))
        p_obs, p_rew, p_term, p_trunc, p_info = env.unwrapped.peek([a, (a + 7) % 80, a])
        before = env.visible_humans.copy()
        obs, reward, terminated, truncated, info = env.step(a)
        t_obs, *_ = twin.step(a)  # the same step with no peek before it
        assert_same(obs, t_obs)
        for k in obs:
            assert p_obs[k][0].tobytes() == obs[k].tobytes()
            assert p_obs[k][2].tobytes() == obs[k].tobytes()
        assert before.shape == (6,)
        assert (p_rew[0], p_term[0], p_trunc[0]) == (reward, terminated, truncated)
        assert p_info[0]["num_visible"] == info["num_visible"]
        if terminated or truncated:
            break


@pytest.mark.parametrize("observation", ["dict", "flat"])
def test_check_env_passes_with_the_sensor_on(observation):
    env = gym.make("socnav_envs:CircleCrossing-v0", observation=observation, sensor=NOISY)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


def test_flat_observation_is_the_dict_one_flattened():
    from socnav_envs.observations import flatten

    d = _rollout(SocNavEnv(num_humans=5, sensor=NOISY), 8, 20)
    f = _rollout(SocNavEnv(num_humans=5, sensor=NOISY, observation="flat"), 8, 20)
    for x, y in zip(d, f, strict=True):
        assert flatten(x[0]).tobytes() == y[0].tobytes()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_equals_single_envs_with_the_sensor_on(mode):
    seen = run_both(
        "CircleCrossing-v0", 3, 90, seed=4, autoreset_mode=mode, num_humans=5,
        human_policy="social_force", sensor=NOISY,
    )  # fmt: skip
    assert seen["ends"] > 0
    vec = gym.make_vec(
        "socnav_envs:CircleCrossing-v0", num_envs=2, vectorization_mode="vector_entry_point",
        num_humans=5, sensor=NOISY,
    )  # fmt: skip
    obs, info = vec.reset(seed=0)
    assert info["num_visible"].tolist() == obs["mask"].sum(axis=1).tolist()
    obs, _, _, _, info = vec.step(np.zeros(2, dtype=int))
    assert info["num_visible"].tolist() == obs["mask"].sum(axis=1).tolist()
    assert [w["num_visible"] for w in vec.unwrapped.world_infos()] == info["num_visible"].tolist()


# ---------------------------------------------------------------------------------- replay
def test_absent_humans_are_masked_with_the_sensor_off_and_on():
    """``Episode.human_present`` False (a replayed pedestrian off-stage) hides that human in
    the observation, sensor or not, and an absent human hides nobody behind it."""
    for sensor in (None, {"occlusion": True}):
        env = SocNavEnv(num_humans=5, sensor=sensor)
        env.reset(seed=0)
        env.episode.human_present[[1, 3]] = False
        obs, *_ = env.step(0)
        assert obs["mask"].tolist() == [1, 0, 1, 0, 1]
        assert not obs["humans"][[1, 3]].any()
        assert obs["humans"][[0, 2, 4], 4].tolist() == [np.float32(R)] * 3
    multi = MultiRobotEnv(num_robots=2, num_humans=4)
    multi.reset(seed=0)
    multi.episode.human_present[2] = False
    obs, *_ = multi.step({a: 0 for a in multi.agents})
    # robot_0 sees robot_1, then humans 0..3; robot_1 sees robot_0, then the humans.
    assert obs["robot_0"]["mask"].tolist() == [1, 1, 1, 0, 1]
    assert obs["robot_1"]["mask"].tolist() == [1, 1, 1, 0, 1]
    assert obs["robot_0"]["is_robot"].tolist() == [1, 0, 0, 0, 0]


# ---------------------------------------------------------------------------------- multi
def test_multi_robot_with_one_robot_sees_as_the_single_env():
    single = SocNavEnv(num_humans=5, sensor=NOISY)
    multi = MultiRobotEnv(num_robots=1, num_humans=5, sensor=NOISY)
    obs, info = single.reset(seed=6)
    mobs, minfo = multi.reset(seed=6)
    rng = np.random.default_rng(0)
    for _ in range(30):
        for k in ("robot", "humans", "mask"):
            assert obs[k].tobytes() == mobs["robot_0"][k].tobytes()
        assert info["num_visible"] == minfo["robot_0"]["num_visible"]
        a = int(rng.integers(80))
        obs, _, terminated, truncated, info = single.step(a)
        mobs, _, _, _, minfo = multi.step({"robot_0": a})
        if terminated or truncated:
            break


def test_multi_robot_each_agent_has_its_own_view():
    cfg = SensorConfig(range_m=4.5, fov_rad=math.pi, occlusion=True)
    env = MultiRobotEnv(num_robots=3, num_humans=6, learnable_humans=2, sensor=cfg)
    obs, infos = env.reset(seed=1)
    sensor = Sensor(cfg)
    w = env.world
    views = set()
    for b, agent in enumerate(env.agents):  # (robots, then learnable humans: bodies 0..)
        others = np.delete(np.arange(len(w.positions)), b)
        want = sensor.geometric(
            w.positions[b], w.robot_headings[b], w.positions[others], w.radii[others],
            np.ones(len(others), bool),
        )  # fmt: skip
        assert obs[agent]["mask"][: len(others)].astype(bool).tolist() == want.tolist()
        assert infos[agent]["num_visible"] == want.sum()
        assert not obs[agent]["is_robot"][~obs[agent]["mask"].astype(bool)].any()
        views.add(tuple(want.tolist()))
    assert len(views) > 1


def test_multi_robot_parallel_api_with_the_sensor_on():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(MultiRobotEnv(num_robots=2, num_humans=4, sensor=NOISY), num_cycles=30)


# ---------------------------------------------------------------------------------- render
def test_render_draws_the_field_of_view_and_hollow_undetected_humans():
    cfg = {"range_m": 8.0, "fov_rad": math.pi / 2}
    env = SocNavEnv(num_humans=6, sensor=cfg, render_mode="rgb_array")
    env.reset(seed=2)
    frame = env.render()
    from socnav_envs.rendering.renderer import Renderer

    renderer = Renderer()  # the layout every env's renderer has
    half = env.scenario.arena_half_size_m
    state = env.render_state()
    assert state.human_detected.tolist() == env.visible_humans.tolist()
    detected = env.visible_humans
    assert detected.any() and not detected.all()
    white = np.array([255, 255, 255])
    for j, pos in enumerate(env.world.positions[1:]):
        x, y = renderer.to_pixels(pos, half)
        centre = frame[y, x]
        # Undetected: hollow (the background inside); detected: filled with its colour.
        assert np.array_equal(centre, white) == (not detected[j]), j
    # Inside the wedge (1.5 m ahead of the robot, along its heading) the arena is tinted;
    # 1.5 m behind it, and ahead beyond the range, it is white (points 0.1 m beside the
    # route's line).
    p, h = env.world.positions[0], env.world.robot_headings[0]
    ahead = np.array([math.cos(h), math.sin(h)])
    side = np.array([-ahead[1], ahead[0]])
    for offset, tinted in ((1.5 * ahead - 0.1 * side, True), (-1.5 * ahead - 0.1 * side, False),
                           (8.5 * ahead - 0.1 * side, False)):  # fmt: skip
        x, y = renderer.to_pixels(p + offset, half)
        pixel = frame[y, x]
        assert (not np.array_equal(pixel, white)) == tinted, (offset, pixel)
    off = SocNavEnv(num_humans=6, render_mode="rgb_array")
    off.reset(seed=2)
    x, y = renderer.to_pixels(p + 1.5 * ahead - 0.1 * side, half)
    assert np.array_equal(off.render()[y, x], white)  # no sensor, no wedge


# ---------------------------------------------------------------------------------- the rest
_PROBE = """
import hashlib, numpy as np
from socnav_envs.envs.socnav_env import SocNavEnv
env = SocNavEnv(num_humans=6, sensor={sensor!r})
obs, _ = env.reset(seed=21)
h = hashlib.sha256(obs["humans"].tobytes() + obs["mask"].tobytes())
for t in range(15):
    obs, *_ = env.step(t * 5 % 80)
    h.update(obs["humans"].tobytes() + obs["mask"].tobytes())
print(h.hexdigest())
"""


def test_same_observations_across_processes():
    import subprocess
    import sys

    code = _PROBE.format(sensor=NOISY)
    here = {}
    exec(compile(code.replace("print(h.hexdigest())", "out = h.hexdigest()"), "probe", "exec"),
         here)  # fmt: skip
    there = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert there == here["out"]


def test_pickle_round_trip_mid_episode_keeps_the_sensor_stream():
    import pickle

    env = SocNavEnv(num_humans=5, sensor=NOISY)
    env.reset(seed=4)
    for a in (3, 19, 40):
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in (7, 66, 12, 0):
        out, clone_out = env.step(a), clone.step(a)
        assert_same(out[0], clone_out[0])
        assert out[4]["num_visible"] == clone_out[4]["num_visible"]


def test_a_crowd_free_env_with_a_sensor():
    env = SocNavEnv(num_humans=0, sensor=NOISY)
    obs, info = env.reset(seed=0)
    assert info["num_visible"] == 0 and obs["mask"].tolist() == [0]
    obs, *_, info = env.step(0)
    assert info["num_visible"] == 0
