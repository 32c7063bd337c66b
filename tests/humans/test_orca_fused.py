"""The crowd half of a step in one compiled call: goal velocities inside the ORCA kernel
(``orca_jit.goal_velocity`` / ``crowd_velocities_batch``), the policy's finiteness flag, and the
crowd state's constant fields built once (``CrowdState.constant_parts`` / ``assemble``)."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

import socnav_envs  # noqa: F401
from socnav_envs.core.config import OrcaConfig
from socnav_envs.core.episode import _NO_IDS, _NO_RADII, _NO_XY, desired_velocities
from socnav_envs.humans import orca_jit, orca_kernel
from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.orca import OrcaPolicy
from socnav_envs.humans.simple import goal_velocity

WALL = (np.array([[-1.0, 2.0], [1.0, 2.0], [1.0, 2.4], [-1.0, 2.4]]),)


@njit(cache=False, error_model="numpy")
def _numba_hypot(x, y, out):
    for i in range(x.shape[0]):
        out[i] = math.hypot(x[i], y[i])


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_numba_hypot_is_numpys_bit_for_bit(scale):
    """The goal velocity's exactness rests on this: Numba's ``math.hypot`` is the C library's
    ``hypot``, the one ``np.hypot`` calls (1.5 million random pairs per scale; a plain
    ``sqrt(x*x + y*y)`` differs on about a third of them, so the comparison can fail)."""
    rng = np.random.default_rng(int(scale * 1000))
    x, y = rng.normal(size=(2, 1_500_000)) * scale
    got = np.empty_like(x)
    _numba_hypot(x, y, got)
    assert got.tobytes() == np.hypot(x, y).tobytes()
    assert np.count_nonzero(np.sqrt(x * x + y * y) != got) > 100_000


def test_goal_velocity_hand_cases():
    """At full speed towards a far goal, slowed to land on a near one in one step, zero on it."""
    positions = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, -1.0]])
    goals = np.array([[3.0, 4.0], [1.1, 1.0], [2.0, -1.0]])
    v_pref = np.array([1.0, 1.0, 1.0])
    got = orca_jit.goal_velocities(positions, goals, v_pref, 0.25)
    np.testing.assert_allclose(got, [[0.6, 0.8], [0.4, 0.0], [0.0, 0.0]], rtol=0, atol=1e-12)
    assert got.tobytes() == goal_velocity(positions, goals, v_pref, 0.25).tobytes()


def test_goal_velocities_equal_numpy_on_a_million_rows():
    """Far, near (within one step), on-goal, tiny and huge offsets: the NumPy function's bytes."""
    rng = np.random.default_rng(5)
    n = 1_000_000
    positions = rng.normal(size=(n, 2)) * 5
    offsets = rng.normal(size=(n, 2)) * rng.choice([1e-9, 0.01, 0.2, 3.0, 1e6], size=(n, 1))
    offsets[::97] = 0.0  # on the goal
    goals = positions + offsets
    v_pref = rng.uniform(0.5, 1.5, n)
    for dt in (0.25, 0.1):
        got = orca_jit.goal_velocities(positions, goals, v_pref, dt)
        assert got.tobytes() == goal_velocity(positions, goals, v_pref, dt).tobytes()


def _world(rng, n: int, m: int, obstacles, driven_share: float, density: float):
    """A random crowd of n humans and m other agents, as the kernel's and the old path's
    inputs."""
    size = math.sqrt(n + m) / density
    return {
        "positions": rng.uniform(-size, size, (n, 2)),
        "velocities": rng.normal(size=(n, 2)) * 0.5,
        "goals": rng.uniform(-size, size, (n, 2)),
        "v_pref": rng.uniform(0.8, 1.2, n),
        "driven": rng.random(n) < driven_share,
        "agent_pos": rng.uniform(-size, size, (m, 2)),
        "agent_vel": rng.normal(size=(m, 2)) * 0.5,
        "radii": rng.uniform(0.2, 0.4, n + m).astype(np.float32),
        "max_speeds": np.concatenate([rng.uniform(0.8, 1.2, n), np.full(m, 10.0)]).astype(
            np.float32
        ),
        "obstacles": orca_kernel.build_obstacles(obstacles),
    }


def _old_path(worlds, targets, order, params, dt):
    """What the ORCA policy computed before: NumPy goal velocities, ``np.where`` for the
    humans it does not drive, float32 by ``astype``, then the checked batch kernel (``order``:
    the pack's, permuted in place)."""
    pos, vel, pref = [], [], []
    for w in worlds:
        gv = goal_velocity(w["positions"], w["goals"], w["v_pref"], dt)
        pv = np.where(w["driven"][:, None], gv, w["velocities"])
        pos.append(np.concatenate([w["positions"], w["agent_pos"]]))
        vel.append(np.concatenate([w["velocities"], w["agent_vel"]]))
        pref.append(np.concatenate([pv, w["agent_vel"]]))
    f32 = np.float32
    agent_start = np.cumsum([0] + [len(p) for p in pos], dtype=np.int64)
    target_start = np.cumsum([0] + [len(t) for t in targets], dtype=np.int64)
    out = orca_kernel.orca_velocities_batch(
        np.concatenate(pos).astype(f32), np.concatenate(vel).astype(f32),
        np.concatenate(pref).astype(f32), np.concatenate([w["radii"] for w in worlds]),
        np.concatenate([w["max_speeds"] for w in worlds]), order, agent_start,
        np.concatenate(targets), target_start, params, 10,
        orca_kernel.pack_obstacles(w["obstacles"] for w in worlds),
    )  # fmt: skip
    return out.astype(np.float64)


def _fused(worlds, targets, order, params, dt, picked=None):
    """The fused kernel on the pack of ``worlds`` (``order``: the pack's, permuted in place),
    stepping the worlds ``picked`` (default all, in order)."""
    cat = np.concatenate
    packed = orca_kernel.pack_obstacles(w["obstacles"] for w in worlds)
    sizes = [len(w["positions"]) + len(w["agent_pos"]) for w in worlds]
    picked = list(range(len(worlds))) if picked is None else picked
    humans = [len(worlds[k]["positions"]) for k in picked]
    agents = [len(worlds[k]["agent_pos"]) for k in picked]
    return orca_jit.crowd_velocities_batch(
        cat([worlds[k]["positions"] for k in picked]),
        cat([worlds[k]["velocities"] for k in picked]),
        cat([worlds[k]["goals"] for k in picked]), cat([worlds[k]["v_pref"] for k in picked]),
        cat([worlds[k]["agent_pos"] for k in picked]).reshape(-1, 2),
        cat([worlds[k]["agent_vel"] for k in picked]).reshape(-1, 2),
        np.cumsum([0] + humans[:-1], dtype=np.int64), np.cumsum([0] + agents[:-1], dtype=np.int64),
        dt,
        np.array(picked, dtype=np.int64), cat([w["driven"] for w in worlds]),
        np.cumsum([0] + [len(w["positions"]) for w in worlds], dtype=np.int64),
        cat([w["radii"] for w in worlds]), cat([w["max_speeds"] for w in worlds]), order,
        np.cumsum([0] + sizes, dtype=np.int64), cat(targets),
        np.cumsum([0] + [len(t) for t in targets], dtype=np.int64), params, 10,
        packed.vertices, packed.links, packed.tree, packed.roots, packed.vertex_start,
        packed.node_start,
    )  # fmt: skip


@pytest.mark.parametrize("density", [0.3, 1.0, 2.5])
def test_fused_kernel_equals_the_old_path(density):
    """Worlds of different sizes, with and without walls and other agents, ORCA driving all or
    some of the humans, over several steps (the k-d tree order carried in place by both): the
    same bytes as NumPy goal velocities + float32 + ``orca_velocities_batch``; each world alone
    (B = 1), and any subset of the pack's worlds in any order, give the same rows."""
    rng = np.random.default_rng(int(density * 10))
    dt = 0.25
    params = np.array([10.0, 5.0, 5.0, dt], dtype=np.float32)
    worlds = [
        _world(rng, int(rng.integers(1, 24)), int(rng.integers(0, 3)),
               WALL if k % 3 == 0 else (), 1.0 if k % 2 else 0.6, density)
        for k in range(12)
    ]  # fmt: skip
    targets = [
        np.flatnonzero(np.concatenate([w["driven"], np.zeros(len(w["agent_pos"]), bool)]))
        for w in worlds
    ]
    sizes = [len(w["radii"]) for w in worlds]
    starts = np.cumsum([0] + sizes)
    old_order = np.concatenate([np.arange(m, dtype=np.int64) for m in sizes])
    new_order = old_order.copy()
    compared = 0
    for _ in range(4):
        expected = _old_path(worlds, targets, old_order, params, dt)
        before = new_order.copy()
        got, finite = _fused(worlds, targets, new_order, params, dt)
        assert finite and got.dtype == np.float64
        assert got.tobytes() == expected.tobytes()
        assert new_order.tobytes() == old_order.tobytes()  # the same permutation carried
        compared += len(got)
        rows = []
        for k, (w, t) in enumerate(zip(worlds, targets)):  # each world alone (B = 1)
            alone, ok = _fused([w], [t], before[starts[k] : starts[k + 1]].copy(), params, dt)
            assert ok
            rows.append(alone)
        assert np.concatenate(rows).tobytes() == expected.tobytes()
        picked = [int(k) for k in rng.permutation(len(worlds))[:5]]
        some, ok = _fused(worlds, targets, before.copy(), params, dt, picked)
        assert ok and some.tobytes() == np.concatenate([rows[k] for k in picked]).tobytes()
        for w in worlds:  # the crowds move on
            w["positions"] = w["positions"] + w["velocities"] * dt
    assert compared > 200


def test_fused_kernel_hand_cases_and_finite_flag():
    """A human alone goes straight to its goal at its preferred speed (0, 0.5); one ORCA does
    not drive keeps its velocity; a NaN goal gives a NaN velocity, and the flag says so."""
    f32 = np.float32
    positions = np.array([[0.0, 0.0], [50.0, 0.0]])
    velocities = np.array([[0.0, 0.0], [0.25, -0.5]])
    goals = np.array([[0.0, 3.0], [0.0, 0.0]])
    v_pref = np.array([0.5, 1.0])
    params = np.array([10.0, 5.0, 5.0, 0.25], dtype=f32)
    none = np.zeros((0, 2))
    empty_i = np.zeros((0, 3), dtype=np.int64)

    def call(pos, vel, driven, targets):
        n = len(pos)
        return orca_jit.crowd_velocities_batch(
            pos, vel, goals[:n], v_pref[:n], none, none, np.array([0]), np.array([0]), 0.25,
            np.array([0]), driven,
            np.array([0, n]), np.full(n, 0.3, dtype=f32), v_pref[:n].astype(f32), np.arange(n),
            np.array([0, n]), targets, np.array([0, len(targets)]), params, 10,
            np.zeros((0, 4), f32), empty_i, empty_i, np.array([-1]), np.array([0, 0]),
            np.array([0, 0]),
        )  # fmt: skip

    out, finite = call(positions, velocities, np.array([True, False]), np.array([0, 1]))
    assert finite
    np.testing.assert_array_equal(out, [[0.0, 0.5], [0.25, -0.5]])
    goals[1] = np.nan  # (a goal velocity of NaN: ORCA's result is NaN)
    out, finite = call(positions, velocities, np.array([True, True]), np.array([0, 1]))
    assert not finite and np.isnan(out[1]).all()


def _state(n: int = 6, seed: int = 0, **values) -> CrowdState:
    rng = np.random.default_rng(seed)
    fields = {
        "positions": rng.uniform(-3, 3, (n, 2)),
        "velocities": rng.normal(size=(n, 2)) * 0.3,
        "goals": rng.uniform(-3, 3, (n, 2)),
        "radii": np.full(n, 0.3),
        "v_pref": np.full(n, 1.0),
        "robot_position": np.array([0.0, -4.0]),
        "robot_velocity": np.array([0.0, 0.5]),
        "robot_radius": 0.3,
        "robot_visible": True,
        "obstacles": WALL,
    }
    return CrowdState(**{**fields, **values})


@pytest.mark.parametrize("share", ["all", "some"])
def test_policy_checked_velocities_equal_velocities_and_pyrvo(share):
    """The numba policy's ``checked_velocities`` (the episode's call) is its ``velocities`` and
    RVO2's, with the kernel's finiteness flag; the base class's default agrees."""
    indices = np.arange(6) if share == "all" else np.array([0, 2, 5])
    numba_policy = OrcaPolicy(OrcaConfig(backend="numba"))
    twin = OrcaPolicy(OrcaConfig(backend="numba"))
    pyrvo_policy = OrcaPolicy(OrcaConfig(backend="pyrvo"))
    state = _state()
    for p in (numba_policy, twin, pyrvo_policy):
        p.reset(state, indices, np.random.default_rng(0))
    for step in range(5):
        state = _state(seed=step)
        got, finite = numba_policy.checked_velocities(state)
        assert finite and got.dtype == np.float64 and got.shape == (len(indices), 2)
        assert got.tobytes() == twin.velocities(state).tobytes()
        ref, ref_finite = pyrvo_policy.checked_velocities(state)
        assert ref_finite and got.tobytes() == ref.tobytes()


def test_non_finite_policy_velocities_raise():
    """A NaN goal: the NaN velocity reaches the episode's check through the kernel's flag."""
    state = _state(n=3)
    state = dataclasses.replace(state, goals=np.array([[1.0, 1.0], [np.nan, 0.0], [2.0, 0.0]]))
    policy = OrcaPolicy(OrcaConfig(backend="numba"))
    policy.reset(state, np.arange(3), np.random.default_rng(0))
    vel, finite = policy.checked_velocities(state)
    assert not finite and np.isnan(vel).any()
    with pytest.raises(FloatingPointError, match="non-finite velocity"):
        desired_velocities([policy], state)


def test_crowd_state_assemble_equals_the_constructor():
    state = _state()
    moving = ("positions", "velocities", "goals", "robot_position", "robot_velocity",
              "extra_agents_positions", "extra_agents_velocities")  # fmt: skip
    constant = CrowdState.constant_parts(
        **{f.name: getattr(state, f.name) for f in dataclasses.fields(state)
           if f.name not in moving}
    )  # fmt: skip
    built = CrowdState.assemble(constant, *(getattr(state, name) for name in moving))
    assert type(built) is CrowdState
    for f in dataclasses.fields(state):
        assert getattr(built, f.name) is getattr(state, f.name), f.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.positions = None
    with pytest.raises(TypeError, match=r"missing fields \['time_step_s'\], unknown fields "
                       r"\['positions'\]"):  # fmt: skip
        CrowdState.constant_parts(
            **{k: v for k, v in constant.items() if k != "time_step_s"}, positions=None
        )


def _reference_state(ep) -> CrowdState:
    """``Episode.crowd_state`` as it was built before (every field from scratch)."""
    w = ep.world
    R = ep.num_robots
    others = ep.robot_visible and R > 1
    return CrowdState(
        positions=w.positions[R:],
        velocities=w.velocities[R:],
        goals=ep.scenario.human_targets(w.positions[R:], ep.human_goals),
        radii=w.radii[R:],
        v_pref=ep.human_v_pref,
        robot_position=w.positions[0],
        robot_velocity=w.velocities[0],
        robot_radius=float(w.radii[0]),
        robot_visible=ep.robot_visible,
        obstacles=w.obstacles,
        time_step_s=ep.config.world.time_step_s,
        extra_agents_positions=w.positions[1:R] if others else _NO_XY,
        extra_agents_velocities=w.velocities[1:R] if others else _NO_XY,
        extra_agents_radii=w.radii[1:R] if others else _NO_RADII,
        group_ids=ep.human_group_ids if ep.config.groups is not None else _NO_IDS,
    )


def _assert_same_state(a: CrowdState, b: CrowdState) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        elif f.name == "obstacles":
            assert len(x) == len(y) and all(p.tobytes() == q.tobytes() for p, q in zip(x, y))
        else:
            assert x == y and type(x) is type(y), f.name


def test_episode_crowd_state_follows_context_phases_and_resets():
    """Through a context shift (a new speed, then an invisible robot) and a new episode with
    another crowd size, every step's crowd state equals the one built from scratch: the kept
    constant fields are rebuilt whenever their source changes."""
    env = gym.make(
        "socnav_envs:LongMultiGoal-v0", num_humans=(3, 6), human_policy="orca",
        context_shift=({"from_goal": 1, "human_v_pref_mps": 1.5},
                       {"from_goal": 2, "robot_visible": False}),
        time_limit_per_goal_s=40.0,
    )  # fmt: skip
    seen = set()
    for seed, n in ((2, 6), (3, 3)):
        obs, _ = env.reset(seed=seed, options={"num_humans": n})
        ep = env.unwrapped.episode
        for _ in range(400):
            _assert_same_state(ep.crowd_state(), _reference_state(ep))
            seen.add((ep.num_humans, float(ep.human_v_pref[0]), ep.robot_visible))
            r = obs["robot"]
            angle = np.arctan2(r[6] - r[1], r[5] - r[0])
            obs, _, terminated, truncated, _ = env.step(
                64 + int(np.round(angle / (np.pi / 8))) % 16
            )
            if terminated or truncated:
                break
    env.close()
    speeds = {s for _, s, _ in seen}
    assert {1.5} < speeds and (False in {v for *_, v in seen}), seen
    assert len({n for n, *_ in seen}) == 2, seen


def test_batch_pack_updates_replaced_worlds_in_place():
    """The vector env's worlds start new episodes at different steps, and a world that resets
    is not stepped: a batch of some of the pack's policies, in any order, or partly of new ones
    (of the same crowd shape: put in the place of one not stepped; of another shape: a new pack)
    still gives each policy the velocities it gives alone, step after step, and a replaced
    policy keeps its own k-d tree order."""
    from socnav_envs.humans import orca

    def make(seed: int, n: int, obstacles):  # (each world its own radii and speed limits)
        state = _state(n=n, seed=seed, obstacles=obstacles, radii=np.full(n, 0.2 + seed / 100),
                       v_pref=np.full(n, 0.5 + seed / 40))  # fmt: skip
        idx = np.arange(n) if seed % 2 else np.arange(0, n, 2)
        pair = [OrcaPolicy(OrcaConfig(backend="numba")) for _ in range(2)]
        for p in pair:
            p.reset(state, idx, np.random.default_rng(0))
        return pair  # (batched, alone)

    shapes = [(12, WALL), (14, ()), (12, ()), (16, WALL)]  # (> 10 agents: the order moves)
    worlds = [make(k, n, obs) for k, (n, obs) in enumerate(shapes)]
    pack_ids = []
    for step in range(6):
        if step == 2:  # same shapes: updated in place
            old = worlds[1][0].sim
            kept_order = old.order.copy()
            worlds[1] = make(11, 14, ())
            worlds[3] = make(13, 16, WALL)
        if step == 4:  # another crowd size: a new pack
            worlds[2] = make(15, 13, ())
        states = [
            _state(n=b.sim.num_humans, seed=100 * step + k, obstacles=shapes[k][1])
            for k, (b, _) in enumerate(worlds)
        ]
        active = [3, 0, 2] if step in (1, 3) else [0, 1, 2, 3]  # (a world resetting: not stepped)
        got = OrcaPolicy.batch([worlds[k][0] for k in active], [states[k] for k in active])
        pack_ids.append(id(orca._LAST_PACK[0]))
        for k, rows in zip(active, got):
            assert rows.tobytes() == worlds[k][1].velocities(states[k]).tobytes()
        if step >= 2:
            assert old.order.tobytes() == kept_order.tobytes()
            assert not np.array_equal(kept_order, np.arange(len(kept_order)))
    assert pack_ids[0] == pack_ids[3] and pack_ids[4] != pack_ids[3]


@pytest.mark.parametrize("mixed", [False, True])
def test_unchecked_batched_rows_are_still_checked(monkeypatch, mixed):
    """A model whose batch does not say whether its rows are finite (social force) still has
    them checked: a NaN stops the vector step and fills no episode's cache, alone or in a crowd
    mixed with ORCA (whose rows the kernel's flag vouches for)."""
    from socnav_envs.core.config import EnvConfig
    from socnav_envs.core.episode import Episode, simulate_episodes
    from socnav_envs.humans.social_force import SocialForcePolicy

    policy = {"orca": 0.5, "social_force": 0.5} if mixed else "social_force"
    values = {"num_humans": 6, "human_policy": policy}
    if mixed:  # (the NumPy model batches whole crowds only; its numba backend any share)
        values["social_force"] = {"backend": "numba"}
    cfg = EnvConfig.from_dict(values)
    episodes = [Episode(cfg) for _ in range(3)]
    for k, ep in enumerate(episodes):
        ep.reset(np.random.default_rng(k))
    real = SocialForcePolicy.batch

    def poisoned(policies, states):
        rows = real(policies, states)
        assert rows[1] is not None
        rows[1] = np.array(rows[1], dtype=np.float64)
        rows[1][0, 1] = np.nan
        return rows

    monkeypatch.setattr(SocialForcePolicy, "batch", staticmethod(poisoned))
    with pytest.raises(FloatingPointError, match="non-finite velocity"):
        simulate_episodes(episodes, np.zeros((3, 1, 2)), np.zeros((3, 1)))
    assert all(ep._human_velocities is None for ep in episodes)
    monkeypatch.undo()
    assert len(simulate_episodes(episodes, np.zeros((3, 1, 2)), np.zeros((3, 1)))) == 3


def test_two_batches_in_alternation_each_get_their_own_velocities():
    """Two vector envs in one process step their ORCA crowds in turn: each batch (mostly new
    simulators to the pack the other left) gets its policies' own velocities every step (each
    world its own speed limits, so a world's constants in another's place would show)."""
    batches = []
    for offset in (0, 50):
        pairs = []
        for k in range(6):
            state = _state(n=5, seed=offset + k, v_pref=np.full(5, 0.6 + 0.1 * k + offset / 100))
            pair = [OrcaPolicy(OrcaConfig(backend="numba")) for _ in range(2)]
            for p in pair:
                p.reset(state, np.arange(5), np.random.default_rng(0))
            pairs.append(pair)
        batches.append((offset, pairs))
    for step in range(4):
        for offset, pairs in batches:
            states = [
                _state(n=5, seed=1000 * step + offset + k,
                       v_pref=np.full(5, 0.6 + 0.1 * k + offset / 100))
                for k in range(len(pairs))
            ]  # fmt: skip
            got = OrcaPolicy.batch([b for b, _ in pairs], states)
            for (_, alone), state, rows in zip(pairs, states, got):
                assert rows.tobytes() == alone.velocities(state).tobytes()
