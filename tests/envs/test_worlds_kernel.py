"""The compiled free-flight pair check of ``simulate_worlds`` (core/worlds_jit.py): the same bytes
as the NumPy computation it replaces and as each world's own ``World.simulate``."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from socnav_envs.core.config import EnvConfig
from socnav_envs.core.episode import Episode
from socnav_envs.core.metrics import min_distance_over_step
from socnav_envs.core.world import _MIN, _free_flight
from socnav_envs.core.worlds import pair_distances_over_step, simulate_worlds


def _worlds(rng: np.random.Generator, count: int, num_robots: int, **values) -> list:
    cfg = EnvConfig.from_dict({"num_humans": 8, **values})
    worlds = []
    for _ in range(count):
        ep = Episode(cfg, num_robots=num_robots)
        ep.reset(np.random.default_rng(int(rng.integers(1 << 30))))
        worlds.append(ep.world)
    return worlds


@pytest.mark.parametrize("scale", [0.05, 0.5, 1.0, 3.0])
def test_kernel_equals_numpy_pair_distances(scale):
    """Random crowds from packed (overlapping, every pair near) to sparse, with bodies at rest
    relative to each other: every exact entry, the minima and the moved positions are the
    NumPy ones byte for byte; the filtered entries are >= margin; the filter never changes
    whether a world is below the margin."""
    rng = np.random.default_rng(3)
    G, m, R, dt, margin = 40, 11, 2, 0.25, 0.001
    pos = rng.normal(size=(G, m, 2)) * scale * 3
    vel = rng.normal(size=(G, m, 2))
    vel[:, 3:6] = vel[:, 3:4]  # three bodies moving alike
    radii = np.full(m, 0.3)
    offset = np.broadcast_to(-(radii[:, None] + radii[None]), (G, m, m)).copy()
    for g in range(G):
        np.fill_diagonal(offset[g], np.inf)
    offset[::3, 7:9, 7:9] = np.inf  # kinematic pairs
    ref = pair_distances_over_step(pos, vel, dt)
    ref += offset
    full, exact, lowest, min_h, min_r, moved = _free_flight(pos, vel, offset, dt, R, margin)
    every = _free_flight(pos, vel, offset, dt, R, margin, exact_all=True)
    assert every[0].tobytes() == ref.tobytes() and every[1].all()
    kept = np.isfinite(full) | np.isinf(ref)
    assert np.array_equal(full[kept], ref[kept])
    assert np.all(ref[~kept] >= margin)
    assert np.array_equal(exact, kept.reshape(G, -1).all(axis=1))
    true_low = _MIN(ref.reshape(G, -1), axis=1)
    assert np.array_equal(lowest < margin, true_low < margin)
    assert np.array_equal(lowest[true_low < margin], true_low[true_low < margin])
    assert min_h.tobytes() == _MIN(ref[:, :R, R:], axis=2).tobytes()
    assert min_r.tobytes() == _MIN(ref[:, :R, :R], axis=2).tobytes()
    assert moved.tobytes() == (pos + vel * dt).tobytes()
    if scale == 0.05:
        assert (lowest < margin).all()
    if scale == 3.0:
        assert not exact.all()


@pytest.mark.parametrize(
    ("num_robots", "values"),
    [
        (1, {}),
        (3, {}),
        (1, {"obstacles": (((-1.0, -0.5), (1.0, -0.5), (1.0, 0.5), (-1.0, 0.5)),)}),
        (2, {"scenario": "square_crossing", "num_humans": 12}),
    ],
)
def test_simulate_worlds_equals_each_world(num_robots, values):
    """Many worlds (some in contact, some near a wall) stepped together: each outcome is the
    world's own ``simulate`` byte for byte."""
    rng = np.random.default_rng(num_robots)
    worlds = _worlds(rng, 24, num_robots, **values)
    physics = 0
    for _ in range(6):
        rv = rng.normal(size=(len(worlds), num_robots, 2))
        hv = [rng.normal(size=(w.num_humans, 2)) for w in worlds]
        heads = rng.normal(size=(len(worlds), num_robots))
        together = simulate_worlds(worlds, rv, hv, heads)
        for w, out, r, h, hd in zip(worlds, together, rv, hv, heads):
            own = w.simulate(r[None], h, hd[None])[0]
            assert pickle.dumps(own) == pickle.dumps(out)
            physics += out.physics
            w.commit(out)
    assert physics > 0


def _numpy_step(w, rv, hv, heading):
    """The NumPy one-command step ``World.simulate`` made before it called the kernel (the
    reference): every pair's gap at once, a contact step below the margin or near a wall."""
    R, dt, margin = w.num_robots, w.config.time_step_s, w.config.contact_margin_m
    pos = w.positions
    v = np.concatenate([rv, hv])
    full = min_distance_over_step(pos[:, None], v[:, None], pos[None], v[None], dt)
    full += w._gap_offset
    if _MIN(full, axis=None) < margin or (w._segments and w._near_wall(pos, v, w.radii)):
        return w._physics_step(v, heading, full)
    return w._free_flight(v, heading, full[:R])


@pytest.mark.parametrize(
    ("num_robots", "values"),
    [
        (1, {}),
        (3, {}),
        (1, {"obstacles": (((-1.0, -0.5), (1.0, -0.5), (1.0, 0.5), (-1.0, 0.5)),)}),
        (1, {"num_humans": 0}),
    ],
)
def test_one_world_step_equals_numpy(num_robots, values):
    """``World.simulate`` of one command (the compiled pair check and free flight, the single
    env's step) gives the bytes of the NumPy computation, contact steps and walls included."""
    rng = np.random.default_rng(10 + num_robots)
    worlds = _worlds(rng, 12, num_robots, **values)
    physics = 0
    for _ in range(6):
        for w in worlds:
            r = rng.normal(size=(num_robots, 2))
            h = rng.normal(size=(w.num_humans, 2))
            hd = rng.normal(size=num_robots)
            ref = _numpy_step(w, r, h, hd)
            (own,) = w.simulate(r[None], h, hd[None])
            assert w.compiled and pickle.dumps(own) == pickle.dumps(ref)
            w.compiled = False  # (the NumPy one-command step, orca={"backend": "pyrvo"}'s)
            (plain,) = w.simulate(r[None], h, hd[None])
            w.compiled = True
            assert pickle.dumps(plain) == pickle.dumps(ref)
            physics += own.physics
            w.commit(own)
    if values.get("num_humans") != 0:
        assert physics > 0


def test_worlds_of_several_shapes_equal_the_numpy_step():
    """Worlds of three shapes (crowd sizes, robots) interleaved in one ``simulate_worlds``
    call: one group each, every outcome in its world's place and the bytes of the NumPy
    one-command step; the outcomes' arrays are each world's own (rows of the group's arrays,
    not shared between worlds)."""
    rng = np.random.default_rng(21)
    worlds = []
    for k in range(12):
        worlds += _worlds(rng, 1, 1 + k % 2, num_humans=(4, 7, 7)[k % 3])
    physics = 0
    for _ in range(6):
        rv = rng.normal(size=(len(worlds), 2, 2))  # (a 1-robot world reads its first row)
        rv = [r[: w.num_robots] for r, w in zip(rv, worlds)]
        hv = [rng.normal(size=(w.num_humans, 2)) for w in worlds]
        heads = [rng.normal(size=w.num_robots) for w in worlds]
        refs = [_numpy_step(w, r, h, hd) for w, r, h, hd in zip(worlds, rv, hv, heads)]
        outs = []
        for R in (1, 2):  # (simulate_worlds takes (E, R, 2) commands: one call per robot count)
            idx = [e for e, w in enumerate(worlds) if w.num_robots == R]
            got = simulate_worlds(
                [worlds[e] for e in idx], np.array([rv[e] for e in idx]), [hv[e] for e in idx],
                np.array([heads[e] for e in idx]),
            )  # fmt: skip
            outs += list(zip(idx, got))
        for e, out in outs:
            assert pickle.dumps(out) == pickle.dumps(refs[e])
            physics += out.physics
        positions = [out.positions for _, out in outs]
        assert len({id(p) for p in positions}) == len(positions)
        for e, out in outs:
            worlds[e].commit(out)
    assert physics > 0


def test_simulate_worlds_names_a_crowd_of_another_size():
    rng = np.random.default_rng(5)
    worlds = _worlds(rng, 3, 1)
    hv = [np.zeros((8, 2)), np.zeros((9, 2)), np.zeros((7, 2))]  # (the sizes sum right)
    with pytest.raises(ValueError, match=r"shapes \[\(7, 2\), \(8, 2\), \(9, 2\)\] .* \(8, 2\)"):
        simulate_worlds(worlds, np.zeros((3, 1, 2)), hv, np.zeros((3, 1)))


def test_free_flight_step_hand_case():
    """One robot and two humans: the step's velocities are the commands side by side, the
    robot's nearest-human gap is known by hand, and a NaN command is flagged."""
    from socnav_envs.core import worlds_jit

    pos = np.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 5.0]]])
    rv = np.array([[[1.0, 0.0]]])
    hv = np.array([[[-1.0, 0.0], [0.0, 0.0]]])
    radii = np.array([0.3, 0.3, 0.3])
    offset = -(radii[:, None] + radii[None])[None].copy()
    np.fill_diagonal(offset[0], np.inf)
    out = [np.empty((1, 3, 2)), np.empty((1, 3, 3)), np.empty(1, dtype=bool), np.empty(1),
           np.empty((1, 1)), np.empty((1, 1)), np.empty((1, 3, 2))]  # fmt: skip
    assert worlds_jit.free_flight_step(pos, rv, hv, offset, 0.25, 1, 0.001, *out)
    vel, full, exact, lowest, min_h, min_r, moved = out
    assert vel.tolist() == [[[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]]]
    # Robot and human 1 close at 2 m/s from 3 m apart: 2.5 m after 0.25 s, minus 0.6 m.
    assert min_h[0, 0] == 2.5 - 0.6 and min_r[0, 0] == np.inf
    assert moved.tolist() == [[[0.25, 0.0], [2.75, 0.0], [0.0, 5.0]]]
    assert lowest[0] == min_h[0, 0]
    hv[0, 1, 0] = np.nan
    assert not worlds_jit.free_flight_step(pos, rv, hv, offset, 0.25, 1, 0.001, *out)


@pytest.mark.parametrize("compiled", [True, False])
def test_non_finite_commands_raise_on_every_face(compiled):
    """A NaN or inf command stops ``World.simulate`` (one command, compiled or not; a batch)
    and ``simulate_worlds`` with the same error; with no headings given the robots keep
    theirs."""
    rng = np.random.default_rng(4)
    worlds = _worlds(rng, 3, 1)
    w = worlds[0]
    w.compiled = compiled
    r = np.zeros((1, 1, 2))
    h = np.zeros((w.num_humans, 2))
    (out,) = w.simulate(r, h)
    assert out.robot_headings.tobytes() == w.robot_headings.tobytes()
    assert out.robot_headings is not w.robot_headings
    for bad in (np.nan, np.inf):
        hb = h.copy()
        hb[2, 1] = bad
        with pytest.raises(ValueError, match="desired velocities must be finite"):
            w.simulate(r, hb)
        with pytest.raises(ValueError, match="desired velocities must be finite"):
            w.simulate(np.zeros((3, 1, 2)), hb)
        rb = r.copy()
        rb[0, 0, 0] = bad
        with pytest.raises(ValueError, match="desired velocities must be finite"):
            w.simulate(rb, h)
        with pytest.raises(ValueError, match="desired velocities must be finite"):
            simulate_worlds(worlds, np.zeros((3, 1, 2)), [h, h, hb], np.zeros((3, 1)))


def test_one_world_step_refuses_bodies_of_another_size_than_the_reset():
    """The compiled one-world step writes into buffers sized at the reset: a world whose
    positions were replaced by more bodies is refused with a clear error (never written past
    them); after a reset of that size it steps."""
    from socnav_envs.core.config import WorldConfig
    from socnav_envs.core.world import World

    w = World(WorldConfig())
    w.reset([[0.0, 0.0]], [0.0], [[1.0, 0.0], [3.0, 0.0]])
    (out,) = w.simulate(np.zeros((1, 1, 2)), np.zeros((2, 2)))
    assert out.positions.tolist() == [[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]
    w.positions = np.zeros((4, 2))
    with pytest.raises(ValueError, match="holds 4 bodies but was reset with 3"):
        w.simulate(np.zeros((1, 1, 2)), np.zeros((3, 2)))
    w.reset([[0.0, 0.0]], [0.0], [[1.0, 0.0], [3.0, 0.0], [5.0, 0.0]])
    (out,) = w.simulate(np.zeros((1, 1, 2)), np.full((3, 2), 0.5))
    assert out.positions[1:].tolist() == [[1.125, 0.125], [3.125, 0.125], [5.125, 0.125]]
