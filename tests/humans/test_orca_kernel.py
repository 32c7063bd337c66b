"""The Numba ORCA kernel against pyrvo (RVO2's C++): bit-identical agent updates and episodes.

The shipped pyrvo computes in single precision without fused multiply-add, so the port is held
to exact equality (``np.array_equal`` on the float32 results): no tolerance.
"""

from __future__ import annotations

import dataclasses
import hashlib
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pyrvo
import pytest

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_envs import multi_robot_v0
from socnav_envs.core.config import ConfigError, EnvConfig, OrcaConfig
from socnav_envs.humans import orca_jit, orca_kernel
from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.orca import OrcaPolicy
from socnav_envs.humans.orca_kernel import build_obstacles, orca_velocities

# A room of four walls, a convex pillar (counter-clockwise) and a wall crossing the pillar's
# line, so that RVO2's obstacle tree splits edges.
WALLS = (
    np.array([[-4.0, -4.0], [4.0, -4.0]]),
    np.array([[4.0, -4.0], [4.0, 4.0]]),
    np.array([[4.0, 4.0], [-4.0, 4.0]]),
    np.array([[-4.0, 4.0], [-4.0, -4.0]]),
    np.array([[1.0, 0.5], [3.0, 0.5], [3.0, 0.8], [1.0, 0.8]]),
    np.array([[-2.0, -3.0], [-2.0, 1.5]]),
    np.array([[-3.5, -1.0], [0.5, -1.0]]),
)
PARAMS = np.array([10.0, 5.0, 5.0, 0.25], dtype=np.float32)  # CrowdNav's ORCA, dt = 0.25 s


def _pyrvo_sim(radii, max_speeds, polygons, max_neighbors=10) -> pyrvo.RVOSimulator:
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(float(PARAMS[3]))
    sim.set_agent_defaults(10.0, max_neighbors, 5.0, 5.0, 0.3, 1.0)
    for r, v in zip(radii, max_speeds):
        sim.add_agent((0.0, 0.0), 10.0, max_neighbors, 5.0, 5.0, float(r), float(v))
    for poly in polygons:
        sim.add_obstacle([(float(x), float(y)) for x, y in poly])
    if polygons:
        sim.process_obstacles()
    return sim


def _pyrvo_step(sim, pos, vel, pref) -> np.ndarray:
    for i, (p, v, pv) in enumerate(zip(pos.tolist(), vel.tolist(), pref.tolist())):
        sim.set_agent_position(i, p)
        sim.set_agent_velocity(i, v)
        sim.set_agent_pref_velocity(i, pv)
    sim.do_step()
    rows = [sim.get_agent_velocity(i).to_tuple() for i in range(len(pos))]
    return np.array(rows, dtype=np.float32).reshape(-1, 2)


def _kernel_step(pos, vel, pref, radii, max_speeds, order, obstacles, max_neighbors=10):
    f32 = np.float32
    return orca_velocities(
        pos.astype(f32), vel.astype(f32), pref.astype(f32), radii.astype(f32),
        max_speeds.astype(f32), order, np.arange(len(pos)), PARAMS, max_neighbors, obstacles,
    )  # fmt: skip


# ----------------------------------------------------------------------------- hand-built cases


def test_lone_agent_takes_its_preferred_velocity_clipped_to_its_speed():
    empty = build_obstacles(())
    pos = np.zeros((1, 2))
    for pref, expected in (([0.3, 0.4], [0.3, 0.4]), ([2.0, 0.0], [1.0, 0.0])):
        out = _kernel_step(pos, pos, np.array([pref]), np.array([0.3]), np.array([1.0]),
                           np.arange(1), empty)  # fmt: skip
        assert out.dtype == np.float32
        np.testing.assert_array_equal(out, np.array([expected], dtype=np.float32))


def _fma_sensitive_prefs(count: int) -> list[tuple[np.float32, np.float32]]:
    """Preferred velocities (|v| > 1) whose clipping to speed 1 in RVO2's float arithmetic,
    ``v * (1 / sqrt(x*x + y*y))``, gives another result when either product is fused into the
    sum (``fma(x, x, y*y)`` or ``fma(y, y, x*x)``, emulated exactly in float64)."""
    f32, f64 = np.float32, np.float64
    rng = np.random.default_rng(0)
    found = []
    while len(found) < count:
        x, y = f32(rng.uniform(1, 3)), f32(rng.uniform(1, 3))

        def clipped(norm_sq, x=x, y=y):
            inv = f32(1) / np.sqrt(norm_sq)
            return x * inv, y * inv

        plain = clipped(x * x + y * y)
        fused = [clipped(f32(f64(a) * f64(a) + f64(b * b))) for a, b in ((x, y), (y, x))]
        if all(f != plain for f in fused):
            found.append((x, y))
    return found


def test_pyrvo_rounds_every_operation_on_its_own():
    """The premise of exactness, checked on crafted inputs: the shipped pyrvo gives the unfused
    result where a fused multiply-add would change it, and so does the kernel."""
    empty = build_obstacles(())
    for x, y in _fma_sensitive_prefs(5):
        sim = _pyrvo_sim([0.3], [1.0], ())
        ref = _pyrvo_step(sim, np.zeros((1, 2)), np.zeros((1, 2)), np.array([[x, y]], float))
        inv = np.float32(1) / np.sqrt(x * x + y * y)
        np.testing.assert_array_equal(ref, [[x * inv, y * inv]])
        out = _kernel_step(np.zeros((1, 2)), np.zeros((1, 2)), np.array([[x, y]], float),
                           np.array([0.3]), np.array([1.0]), np.arange(1), empty)  # fmt: skip
        np.testing.assert_array_equal(out, ref)


def test_head_on_pair_swerves_symmetrically_and_slows():
    """Two agents walking at each other: each gives way half (ORCA's reciprocity), mirrored."""
    pos = np.array([[-1.0, 0.0], [1.0, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    out = _kernel_step(pos, vel, vel, np.full(2, 0.3), np.ones(2), np.arange(2),
                       build_obstacles(()))  # fmt: skip
    np.testing.assert_array_equal(out[0], -out[1])
    assert out[0, 0] < 1.0 and out[0, 1] != 0.0


def test_obstacle_build_matches_rvo2_vertices_links_and_splits():
    """Crossing walls: a wall is two edges (there and back); RVO2's tree splits both edges of
    the crossed wall at the crossing, adding two vertices at (0, 0)."""
    crossing = (np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([[0.0, -1.0], [0.0, 1.0]]))
    built = build_obstacles(crossing)
    assert len(built.vertices) == 6
    np.testing.assert_array_equal(built.vertices[4:, :2], np.zeros((2, 2)))
    for polygons in (crossing, WALLS):
        built = build_obstacles(polygons)
        sim = _pyrvo_sim([], [], polygons)
        m = sim.get_num_obstacle_vertices()
        assert len(built.vertices) == m
        points = np.array([sim.get_obstacle_vertex(i).to_tuple() for i in range(m)])
        np.testing.assert_array_equal(built.vertices[:, :2], points.astype(np.float32))
        nxt = [sim.get_next_obstacle_vertex(i) for i in range(m)]
        prv = [sim.get_prev_obstacle_vertex(i) for i in range(m)]
        np.testing.assert_array_equal(built.links[:, 0], nxt)
        np.testing.assert_array_equal(built.links[:, 1], prv)
    square = build_obstacles((np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),))
    np.testing.assert_array_equal(square.links[:, 2], [1, 1, 1, 1])  # all convex
    np.testing.assert_array_equal(square.vertices[:, 2:], [[1, 0], [0, 1], [-1, 0], [0, -1]])


def test_kernel_compiles_without_fastmath_and_with_ieee_division():
    """Exactness needs every operation rounded on its own: no fastmath (which would allow
    fused multiply-adds and reordering) and IEEE division by zero (inf/nan as RVO2's C++)."""
    kernels = [f for f in vars(orca_jit).values() if hasattr(f, "targetoptions")]
    assert len(kernels) == 18
    for f in kernels:
        assert not f.targetoptions.get("fastmath"), f.__name__
        assert f.targetoptions.get("error_model") == "numpy", f.__name__
        assert type(f._cache).__name__ == "FunctionCache", f.__name__  # cache=True: on disk


def _valid_world(n: int = 4):
    f32 = np.float32
    rng = np.random.default_rng(0)
    return dict(
        pos=rng.uniform(-2, 2, (n, 2)).astype(f32), vel=np.zeros((n, 2), f32),
        pref=np.ones((n, 2), f32), radii=np.full(n, 0.3, f32), max_speeds=np.ones(n, f32),
        order=np.arange(n), targets=np.arange(n), params=PARAMS.copy(), max_neighbors=10,
        obstacles=build_obstacles(WALLS[4:5]),
    )  # fmt: skip


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("pos", np.zeros((4, 2)), r"pos must be a float32 array of shape \(n, 2\), got float64"),
        ("vel", np.zeros((3, 2), np.float32), r"vel must be .* shape \(4, 2\)"),
        ("radii", np.zeros((4, 1), np.float32), r"radii must be .* shape \(4,\)"),
        ("order", np.array([0, 1, 1, 3]), r"order must be a permutation of 0..3, got \[0, 1, 1"),
        ("order", np.arange(4, dtype=np.int32), "order must be a int64 array"),
        ("targets", np.array([0, 4]), r"targets \[4\] out of range for 4 agents"),
        ("params", np.array([10, 5, 0, 0.25], np.float32), r"params=\[10.0, 5.0, 0.0, 0.25\]"),
        ("max_neighbors", 0, "max_neighbors=0 must be >= 1"),
        ("max_neighbors", 2.0, "max_neighbors=2.0 must be an int"),
        (
            "obstacles",
            orca_kernel.ObstacleArrays(
                np.zeros((2, 4)), np.zeros((2, 3), np.int64), np.zeros((0, 3), np.int64), -1
            ),
            "obstacles.vertices must be a float32",
        ),
    ],
)
def test_checked_entry_rejects_bad_arguments(key, value, message):
    args = _valid_world()
    orca_kernel.orca_velocities(**args)  # the valid world passes
    with pytest.raises(ValueError, match=message):
        orca_kernel.orca_velocities(**{**args, key: value})


def test_checked_batch_rejects_bad_offsets():
    w = _valid_world()
    packed = orca_kernel.pack_obstacles([w["obstacles"], build_obstacles(())])
    both = {k: np.concatenate([v, v]) for k, v in w.items() if k in ("pos", "vel", "pref",
            "radii", "max_speeds", "order", "targets")}  # fmt: skip
    args = dict(both, agent_start=np.array([0, 4, 8]), target_start=np.array([0, 4, 8]),
                params=PARAMS, max_neighbors=10, obstacles=packed)  # fmt: skip
    out = orca_kernel.orca_velocities_batch(**args)
    assert out.shape == (8, 2) and np.isfinite(out).all()
    with pytest.raises(ValueError, match=r"agent_start=\[0, 9, 8\] must rise from 0 to 8"):
        orca_kernel.orca_velocities_batch(**{**args, "agent_start": np.array([0, 9, 8])})
    with pytest.raises(ValueError, match=r"target_start=\[0, 8\] must rise .* in 3 entries"):
        orca_kernel.orca_velocities_batch(**{**args, "target_start": np.array([0, 8])})
    with pytest.raises(ValueError, match=r"world 1: targets \[4\] out of range for 4 agents"):
        targets = np.array([0, 1, 2, 3, 0, 1, 2, 4])
        orca_kernel.orca_velocities_batch(**{**args, "targets": targets})


def test_backend_is_validated():
    with pytest.raises(ConfigError, match=r"backend='cuda'.*'pyrvo', 'numba'"):
        OrcaConfig(backend="cuda")
    with pytest.raises(ConfigError, match="backend"):
        EnvConfig(orca={"backend": 1})
    assert OrcaConfig().backend == "numba"  # exact and faster (docs/benchmarks/orca_kernel.md)


# ------------------------------------------------------------------- fidelity: random crowds


# (humans, half-width of the square they stand in, m): 0.05 to 1.6 humans per m², the densest
# with overlapping discs (RVO2's collision branch) and infeasible programs (linearProgram3).
DENSITIES = ((6, 4.0), (15, 2.5), (25, 2.0), (40, 2.5))


@pytest.mark.parametrize("with_walls", [False, True])
def test_random_crowds_bit_identical_to_pyrvo(with_walls):
    """Random crowds at four densities, moved by RVO2's own velocities for 25 steps each."""
    polygons = WALLS if with_walls else ()
    obstacles = build_obstacles(polygons)
    updates = 0
    for seed in range(3):
        for n, half in DENSITIES:
            rng = np.random.default_rng(1000 * seed + n)
            radii = rng.uniform(0.2, 0.4, n)
            max_speeds = rng.uniform(0.5, 1.5, n)
            sim = _pyrvo_sim(radii, max_speeds, polygons)
            order = np.arange(n, dtype=np.int64)
            pos = rng.uniform(-half, half, (n, 2))
            vel = rng.uniform(-1.0, 1.0, (n, 2))
            goals = rng.uniform(-half, half, (n, 2))
            for _ in range(25):
                pref = goals - pos
                pref /= np.maximum(np.linalg.norm(pref, axis=1, keepdims=True), 1.0)
                ref = _pyrvo_step(sim, pos, vel, pref)
                out = _kernel_step(pos, vel, pref, radii, max_speeds, order, obstacles)
                bad = np.flatnonzero((out != ref).any(axis=1))
                assert bad.size == 0, f"seed {seed}, n {n}: agents {bad}: {out[bad]} != {ref[bad]}"
                updates += n
                vel = ref.astype(np.float64) + rng.normal(0.0, 0.05, (n, 2))
                pos = pos + 0.25 * ref + rng.normal(0.0, 0.01, (n, 2))
    assert updates == 3 * 25 * sum(n for n, _ in DENSITIES)  # 6 450 per parametrisation


def test_kd_tree_order_is_carried_as_rvo2_carries_it():
    """Humans on a grid tie on distances; with more than 10 agents RVO2 breaks ties by its k-d
    tree's agent order, which it permutes in place each step. Carrying ``order`` reproduces it;
    a fresh order each step does not (the test would notice a kernel that dropped it)."""
    rng = np.random.default_rng(1)
    n = 30
    radii, max_speeds = np.full(n, 0.31), np.ones(n)
    sim = _pyrvo_sim(radii, max_speeds, ())
    empty = build_obstacles(())
    order = np.arange(n, dtype=np.int64)
    fresh_differs = 0
    grid = np.stack(np.meshgrid(np.arange(7), np.arange(7)), -1).reshape(-1, 2) * 0.7
    for _ in range(40):
        pos = grid[rng.permutation(len(grid))[:n]].astype(np.float64)
        vel = rng.uniform(-1.0, 1.0, (n, 2))
        pref = rng.uniform(-1.0, 1.0, (n, 2))
        ref = _pyrvo_step(sim, pos, vel, pref)
        np.testing.assert_array_equal(
            _kernel_step(pos, vel, pref, radii, max_speeds, order, empty), ref
        )
        fresh = _kernel_step(pos, vel, pref, radii, max_speeds, np.arange(n), empty)
        fresh_differs += int((fresh != ref).any(axis=1).sum())
    assert fresh_differs > 0
    assert not np.array_equal(order, np.arange(n))


def test_batch_of_worlds_equals_one_simulator_per_world():
    """Eight worlds of different sizes and obstacles (none, the walls, a pillar; one world
    empty) in one call: each equals its own pyrvo simulator, step after step, and each world's
    tree order is carried in its own rows."""
    rng = np.random.default_rng(7)
    sizes = [6, 15, 0, 25, 11, 3, 40, 12]
    polygon_sets = [(), WALLS, (), WALLS[4:5], WALLS, (), WALLS[:4], WALLS[4:]]
    worlds = []
    for n, polygons in zip(sizes, polygon_sets):
        radii = rng.uniform(0.2, 0.4, n)
        max_speeds = rng.uniform(0.5, 1.5, n)
        worlds.append((radii, max_speeds, _pyrvo_sim(radii, max_speeds, polygons), polygons))
    agent_start = np.cumsum([0] + sizes, dtype=np.int64)
    packed = orca_kernel.pack_obstacles(build_obstacles(w[3]) for w in worlds)
    radii = np.concatenate([w[0] for w in worlds]).astype(np.float32)
    max_speeds = np.concatenate([w[1] for w in worlds]).astype(np.float32)
    order = np.concatenate([np.arange(n) for n in sizes]).astype(np.int64)
    # Every other agent is a target (ORCA driving part of each crowd).
    targets = [np.arange(0, n, 2) for n in sizes]
    target_start = np.cumsum([0] + [len(t) for t in targets], dtype=np.int64)
    for _ in range(10):
        pos = rng.uniform(-3.5, 3.5, (agent_start[-1], 2))
        vel = rng.uniform(-1.0, 1.0, pos.shape)
        pref = rng.uniform(-1.2, 1.2, pos.shape)
        f32 = np.float32
        out = orca_kernel.orca_velocities_batch(
            pos.astype(f32), vel.astype(f32), pref.astype(f32), radii, max_speeds, order,
            agent_start, np.concatenate(targets), target_start, PARAMS, 10, packed,
        )  # fmt: skip
        assert out.shape == (target_start[-1], 2)
        for w, (_, _, sim, _) in enumerate(worlds):
            if sizes[w] == 0:
                continue
            rows = slice(agent_start[w], agent_start[w + 1])
            ref = _pyrvo_step(sim, pos[rows], vel[rows], pref[rows])
            np.testing.assert_array_equal(out[target_start[w] : target_start[w + 1]],
                                          ref[targets[w]])  # fmt: skip


# ---------------------------------------------------------- fidelity: recorded episode states


def _record(monkeypatch, run) -> list[list[tuple[CrowdState, np.ndarray]]]:
    """Every (state, indices) each OrcaPolicy of the episodes ``run()`` plays was asked about,
    per policy instance, in call order (the states copied: buffers may be reused)."""
    calls: dict[int, list] = {}
    original = OrcaPolicy.velocities

    def recording(self, state):
        copy = dataclasses.replace(
            state,
            **{
                f.name: np.array(getattr(state, f.name))
                for f in dataclasses.fields(state)
                if isinstance(getattr(state, f.name), np.ndarray)
            },
        )
        calls.setdefault(id(self), (self, []))[1].append((copy, self.indices.copy()))
        return original(self, state)

    def checked(self, state):  # (the episode's call: through the recorded velocities)
        vel = recording(self, state)
        return vel, bool(np.isfinite(vel).all())

    monkeypatch.setattr(OrcaPolicy, "velocities", recording)
    monkeypatch.setattr(OrcaPolicy, "checked_velocities", checked)
    # (the episode offers the world's arrays first: declined, so every call sees a state)
    monkeypatch.setattr(OrcaPolicy, "checked_crowd_velocities", lambda self, crowd: None)
    run()
    monkeypatch.undo()
    return [sequence for _, sequence in calls.values()]


def _play_episodes(env_id: str, episodes: int, **kwargs) -> None:
    env = gym.make(env_id, **kwargs)
    for seed in range(episodes):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        done = False
        while not done:
            *_, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated
    env.close()


def test_recorded_episode_states_bit_identical(monkeypatch):
    """States recorded from pyrvo episodes (walls, a visible robot, mixed crowds where ORCA
    drives a subset), replayed through both backends in the same call order."""
    runs = [
        lambda: _play_episodes("socnav_envs:CircleCrossing-v0", 4, num_humans=20),
        lambda: _play_episodes(
            "socnav_envs:SquareCrossing-v0",
            4,
            num_humans=12,
            obstacles=tuple(tuple(map(tuple, w)) for w in WALLS[4:]),
            human_policy={"orca": 0.6, "social_force": 0.4},
        ),  # fmt: skip
        lambda: _play_episodes("socnav_envs:LongMultiGoal-v0", 2, num_humans=10),
    ]
    updates = 0
    subset_seen = False
    for run in runs:
        for sequence in _record(monkeypatch, run):
            ref = OrcaPolicy(OrcaConfig())
            port = OrcaPolicy(OrcaConfig(backend="numba"))
            first, indices = sequence[0]
            ref.reset(first, indices, np.random.default_rng(0))
            port.reset(first, indices, np.random.default_rng(0))
            for state, idx in sequence:
                expected = ref.velocities(state)
                got = port.velocities(state)
                assert got.dtype == np.float64 and got.shape == (len(idx), 2)
                np.testing.assert_array_equal(got, expected)
                updates += len(idx)
                subset_seen |= len(idx) < state.num_humans
    assert subset_seen
    assert updates > 4_000, updates


# --------------------------------------------------------------------------- whole episodes


def _trajectory_hash(make, episodes: int) -> str:
    h = hashlib.sha256()
    env = make()
    for seed in range(episodes):
        h.update(pickle.dumps(env.reset(seed=seed)))
        env.action_space.seed(seed)
        done = False
        while not done:
            out = env.step(env.action_space.sample())
            h.update(pickle.dumps(out))
            done = out[2] or out[3]
    env.close()
    return h.hexdigest()


EPISODE_CONFIGS = {
    "circle-10": ("socnav_envs:CircleCrossing-v0", {"num_humans": 10}),
    "circle-invisible-robot": (
        "socnav_envs:CircleCrossing-v0",
        {"num_humans": 15, "robot_visible": False},
    ),
    "square-walls-mixed": (
        "socnav_envs:SquareCrossing-v0",
        {
            "num_humans": 8,
            "obstacles": (((1.0, 0.5), (3.0, 0.5), (3.0, 0.8), (1.0, 0.8)),),
            "human_policy": {"orca": 0.5, "linear": 0.5},
        },
    ),
}


@pytest.mark.parametrize("name", sorted(EPISODE_CONFIGS))
def test_whole_episodes_identical(name):
    env_id, kwargs = EPISODE_CONFIGS[name]
    pyrvo_run, numba_run = (
        _trajectory_hash(lambda b=b: gym.make(env_id, orca={"backend": b}, **kwargs), 3)
        for b in ("pyrvo", "numba")
    )
    assert pyrvo_run == numba_run


def test_multi_robot_episodes_identical():
    """Three robots: the extra visible agents of the multi-robot env."""

    def run(backend: str) -> list:
        env = multi_robot_v0.parallel_env(num_robots=3, num_humans=5, orca={"backend": backend})
        steps = []
        for seed in range(2):
            obs, _ = env.reset(seed=seed)
            for k, agent in enumerate(env.possible_agents):
                env.action_space(agent).seed(seed * 10 + k)
            while env.agents:
                out = env.step({a: env.action_space(a).sample() for a in env.agents})
                steps.append(pickle.dumps(out[:4]))
        return steps

    assert run("pyrvo") == run("numba")


def test_native_vector_env_identical():
    """The native vector env (one ORCA policy per world) steps the same with either backend."""

    def run(backend: str) -> list:
        env = gym.make_vec(
            "socnav_envs:CircleCrossing-v0", num_envs=3, vectorization_mode="vector_entry_point",
            num_humans=8, orca={"backend": backend},
        )  # fmt: skip
        env.reset(seed=0)
        env.action_space.seed(0)
        steps = [pickle.dumps(env.step(env.action_space.sample())[:4]) for _ in range(60)]
        env.close()
        return steps

    assert run("pyrvo") == run("numba")


# ----------------------------------------------------------------------------- the policy shell


def test_numba_policy_pickles_and_rebuilds_like_pyrvo():
    """Pickling drops the simulator (and with it RVO2's tree order) for both backends."""
    rng = np.random.default_rng(3)
    n = 14
    state = CrowdState(
        positions=rng.uniform(-2, 2, (n, 2)),
        velocities=rng.uniform(-1, 1, (n, 2)),
        goals=rng.uniform(-2, 2, (n, 2)),
        radii=np.full(n, 0.3),
        v_pref=np.ones(n),
        robot_position=np.array([0.0, 0.0]),
        robot_velocity=np.array([0.5, 0.0]),
        robot_radius=0.3,
        robot_visible=True,
        obstacles=WALLS[4:5],
    )
    policies = [OrcaPolicy(OrcaConfig(backend=b)) for b in ("pyrvo", "numba")]
    for p in policies:
        p.reset(state, np.arange(n), np.random.default_rng(0))
        p.velocities(state)
    clones = [pickle.loads(pickle.dumps(p)) for p in policies]
    assert all(c.sim is None for c in clones)
    np.testing.assert_array_equal(clones[0].velocities(state), clones[1].velocities(state))
    bigger = dataclasses.replace(state, extra_agents_positions=np.zeros((1, 2)),
                                 extra_agents_velocities=np.zeros((1, 2)),
                                 extra_agents_radii=np.array([0.3]))  # fmt: skip
    with pytest.raises(ValueError, match="crowd changed size"):
        policies[1].velocities(bigger)


def test_import_and_pyrvo_backend_do_not_import_numba():
    code = (
        "import sys, gymnasium as gym, socnav_envs\n"
        "assert 'numba' not in sys.modules, 'numba imported by import socnav_envs'\n"
        "env = gym.make('socnav_envs:CircleCrossing-v0', num_humans=3,"
        " orca={'backend': 'pyrvo'})\n"
        "env.reset(seed=0); env.step(env.action_space.sample())\n"
        "assert 'numba' not in sys.modules, 'numba imported'\n"
        "assert 'socnav_envs.humans.orca_kernel' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ------------------------------------------------------------- many policies in one kernel call


def _moving_crowd(rng: np.random.Generator, n: int, k: int) -> CrowdState:
    """A crowd of ``n`` humans among the walls ``WALLS[k % 3 ...]``, the robot visible every
    other crowd, an extra agent every third."""
    extra = int(k % 3 == 0)
    return CrowdState(
        positions=rng.uniform(-3.5, 3.5, (n, 2)),
        velocities=rng.uniform(-1, 1, (n, 2)),
        goals=rng.uniform(-3.5, 3.5, (n, 2)),
        radii=np.full(n, 0.3),
        v_pref=rng.uniform(0.5, 1.5, n),
        robot_position=rng.uniform(-3.5, 3.5, 2),
        robot_velocity=rng.uniform(-1, 1, 2),
        robot_radius=0.3,
        robot_visible=bool(k % 2),
        obstacles=(WALLS, (), WALLS[4:5])[k % 3],
        extra_agents_positions=rng.uniform(-3.5, 3.5, (extra, 2)),
        extra_agents_velocities=rng.uniform(-1, 1, (extra, 2)),
        extra_agents_radii=np.full(extra, 0.3),
    )


def test_policy_batch_equals_each_policy_alone():
    """OrcaPolicy.batch over 9 crowds (sizes 1-20, walls or not, robot visible or not, an extra
    agent, ORCA driving a subset) equals each policy stepping alone, byte for byte, step after
    step — also when a step in between is taken one policy at a time (the tree orders are the
    policies' own) and when the batch changes (a new policy in a slot); pyrvo entries are
    None."""
    rng = np.random.default_rng(11)
    sizes = [1, 6, 20, 9, 13, 4, 17, 10, 8]
    first = [_moving_crowd(rng, n, k) for k, n in enumerate(sizes)]
    subsets = [np.arange(n) if k % 4 else np.arange(0, n, 2) for k, n in enumerate(sizes)]

    def policies(backend):
        made = []
        for state, idx in zip(first, subsets):
            p = OrcaPolicy(OrcaConfig(backend=backend))
            p.reset(state, idx, np.random.default_rng(0))
            made.append(p)
        return made

    batched, alone, reference = policies("numba"), policies("numba"), policies("pyrvo")
    assert OrcaPolicy.batch(reference, first) == [None] * len(sizes)
    for step in range(8):
        states = [
            dataclasses.replace(s, positions=s.positions + 0.1 * step * s.velocities) for s in first
        ]
        if step == 5:  # slot 2 starts a new episode: a new policy, a new batch
            batched[2], alone[2] = policies("numba")[2], policies("numba")[2]
        if step == 3:
            got = [p.velocities(s) for p, s in zip(batched, states)]
        else:
            got = OrcaPolicy.batch(batched, states)
        for g, p, q, s in zip(got, alone, reference, states):
            own = p.velocities(s)
            assert g.dtype == np.float64 and g.tobytes() == own.tobytes()
            if step < 5:
                np.testing.assert_array_equal(own, q.velocities(s))
        for p, q in zip(batched, alone):
            assert np.array_equal(p.sim.order, q.sim.order)


def test_policy_batch_refuses_unreset_policies_and_resized_crowds():
    rng = np.random.default_rng(2)
    states = [_moving_crowd(rng, 5, 1), _moving_crowd(rng, 5, 1)]
    fresh = [OrcaPolicy(OrcaConfig(backend="numba")) for _ in states]
    with pytest.raises(RuntimeError, match="before reset"):
        OrcaPolicy.batch(fresh, states)
    for p, s in zip(fresh, states):
        p.reset(s, np.arange(5), np.random.default_rng(0))
    hidden = dataclasses.replace(states[1], robot_visible=False)
    with pytest.raises(ValueError, match="crowd changed size since reset: 5 agents, expected 6"):
        OrcaPolicy.batch(fresh, [states[0], hidden])


def test_batched_non_finite_velocity_raises_and_fills_no_cache(monkeypatch):
    """A NaN from the batch (RVO2 gives NaN for agents on one spot) stops the vector step with
    FloatingPointError, as the one-episode path does, and leaves no episode's cache filled."""
    from socnav_envs.core.episode import Episode, simulate_episodes

    cfg = EnvConfig.from_dict({"num_humans": 4})
    episodes = [Episode(cfg) for _ in range(3)]
    for k, ep in enumerate(episodes):
        ep.reset(np.random.default_rng(k))
    real = orca_jit.crowd_velocities_batch

    def poisoned(*args):  # (the second world's third human: NaN, and the kernel's flag says so)
        out, _ = real(*args)
        out[4 + 2, 0] = np.nan
        return out, bool(np.isfinite(out).all())

    monkeypatch.setattr(orca_jit, "crowd_velocities_batch", poisoned)
    with pytest.raises(FloatingPointError, match="non-finite velocity"):
        simulate_episodes(episodes, np.zeros((3, 1, 2)), np.zeros((3, 1)))
    assert all(ep._human_velocities is None for ep in episodes)
    monkeypatch.undo()
    out = simulate_episodes(episodes, np.zeros((3, 1, 2)), np.zeros((3, 1)))
    assert len(out) == 3


def test_cached_obstacles_are_build_obstacles_once_per_set_of_walls():
    from socnav_envs.humans import orca_kernel

    walls = [np.array([[-2.0, 1.0], [2.0, 1.0]]), np.array([[0.5, -1.0], [0.5, -3.0], [1.5, -2.0]])]
    first = orca_kernel.cached_obstacles(walls)
    fresh = orca_kernel.build_obstacles(walls)
    for got, want in zip(
        (first.vertices, first.links, first.tree), (fresh.vertices, fresh.links, fresh.tree)
    ):
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
    assert first.root == fresh.root
    # Equal vertices (other arrays, float32 or lists) share the entry; other walls do not.
    assert orca_kernel.cached_obstacles([w.copy() for w in walls]) is first
    assert orca_kernel.cached_obstacles([w.astype(np.float32) for w in walls]) is first
    assert orca_kernel.cached_obstacles([w.tolist() for w in walls]) is first
    moved = [walls[0] + np.array([0.0, 1e-12]), walls[1]]
    other = orca_kernel.cached_obstacles(moved)
    assert other is not first
    assert other.vertices.tobytes() == orca_kernel.build_obstacles(moved).vertices.tobytes()
    assert orca_kernel.cached_obstacles(walls[::-1]) is not first  # order matters (RVO2's ids)
    assert orca_kernel.cached_obstacles(()).root == -1


def test_cached_obstacles_forgets_the_oldest_beyond_its_size():
    from socnav_envs.humans import orca_kernel

    def wall(k):
        return [np.array([[1000.0 + k, 0.0], [1000.0 + k, 1.0]])]

    oldest = orca_kernel.cached_obstacles(wall(0))
    for k in range(1, orca_kernel.OBSTACLE_CACHE_SIZE):
        orca_kernel.cached_obstacles(wall(k))
    assert orca_kernel.cached_obstacles(wall(0)) is oldest  # still held: SIZE entries
    newest = orca_kernel.cached_obstacles(wall(orca_kernel.OBSTACLE_CACHE_SIZE))
    assert orca_kernel.cached_obstacles(wall(0)) is not oldest  # the oldest went
    assert orca_kernel.cached_obstacles(wall(orca_kernel.OBSTACLE_CACHE_SIZE)) is newest
