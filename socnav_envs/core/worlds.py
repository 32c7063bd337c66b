"""Many worlds stepped at once, for the native vector env.

:func:`simulate_worlds` is the batched twin of ``World.simulate`` for one command per world
(bit for bit the same outcomes), and :func:`pair_distances_over_step` its pair-distance kernel
over a leading world axis.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from socnav_envs.core.checks import all_finite
from socnav_envs.core.metrics import closest_approach
from socnav_envs.core.world import StepOutcome, World


def pair_distances_over_step(
    positions: np.ndarray, velocities: np.ndarray, dt: float
) -> np.ndarray:
    """Minimum centre distance of every pair of bodies over a step at constant velocity,
    (..., m, m) for positions and velocities (..., m, 2): ``min_distance_over_step(p[..., :,
    None], v[..., :, None], p[..., None, :], v[..., None, :], dt)`` bit for bit (the same
    operations on each element, in the same order), computed on the x and y components apart,
    which spares the (..., m, m, 2) temporaries and strided reads that dominate on a batch of
    worlds."""
    px, py = positions[..., 0], positions[..., 1]
    vx, vy = velocities[..., 0], velocities[..., 1]
    dx = px[..., None, :] - px[..., :, None]
    dy = py[..., None, :] - py[..., :, None]
    ux = vx[..., None, :] - vx[..., :, None]
    uy = vy[..., None, :] - vy[..., :, None]
    return closest_approach(dx, dy, ux, uy, dt)


def _free_flight(
    pos: np.ndarray, v: np.ndarray, offset: np.ndarray, dt: float, R: int, margin: float,
    exact_all: bool = False,
):  # fmt: skip
    """The pair gaps ``pair_distances_over_step(pos, v, dt) + offset`` (G, m, m) and whether each
    world's are all exact (G,), their world minima (G,) (exact where below ``margin``), the
    robots' nearest-human and nearest-robot gaps (G, R) and the free-flight positions
    ``pos + v * dt``, in one compiled call (:func:`socnav_envs.core.worlds_jit.free_flight`:
    the same operations, the same bytes; human pairs clearly farther than ``margin`` apart are
    left out unless ``exact_all``)."""
    from socnav_envs.core import worlds_jit  # imports numba

    G, m = pos.shape[:2]
    full = np.empty((G, m, m))
    exact = np.empty(G, dtype=bool)
    lowest = np.empty(G)
    min_h = np.empty((G, R))
    min_r = np.empty((G, R))
    moved = np.empty((G, m, 2))
    worlds_jit.free_flight(
        pos, v, offset, float(dt), R, float(margin), exact_all, full, exact, lowest, min_h,
        min_r, moved,
    )  # fmt: skip
    return full, exact, lowest, min_h, min_r, moved


def simulate_worlds(
    worlds: Sequence[World],
    robot_velocities: np.ndarray,
    human_velocities: Sequence[np.ndarray],
    robot_headings: np.ndarray,
) -> list[StepOutcome]:
    """One step of one command per world, for many worlds at once, without side effects.

    ``simulate_worlds(ws, rv, hv, h)[e]`` is ``ws[e].simulate(rv[e][None], hv[e], h[e][None])[0]``
    bit for bit: worlds of one shape (bodies, robots, time step and margin) get their pair
    checks and free flight in one compiled call (:func:`simulate_group`;
    :mod:`socnav_envs.core.worlds_jit`, the same float64 operations in the same order as the
    NumPy ones of ``World.simulate``'s candidate batches), and a world with a possible contact
    its own pymunk step.

    Args:
        worlds: E worlds.
        robot_velocities: (E, R, 2) desired robot velocities.
        human_velocities: E arrays (n_e, 2) of desired human velocities.
        robot_headings: (E, R) robot headings after the step.
    """
    groups: dict[tuple, list[int]] = {}
    for e, w in enumerate(worlds):
        key = (len(w.radii), w.num_robots, w.config.time_step_s, w.config.contact_margin_m)
        groups.setdefault(key, []).append(e)
    outcomes: list[StepOutcome | None] = [None] * len(worlds)
    for (m, R, _dt, _margin), members in groups.items():
        G, n = len(members), m - R
        rv = np.asarray(robot_velocities, dtype=np.float64)[members].reshape(G, R, 2)
        # (np.array of a list of equal-shape arrays: np.stack's array at a third of its cost
        # for many small ones; it refuses unequal shapes as np.stack does)
        hv = np.array([np.asarray(human_velocities[e], dtype=np.float64) for e in members])
        if not all_finite(rv, hv):
            raise ValueError("desired velocities must be finite (got NaN or inf)")
        headings = np.asarray(robot_headings, dtype=np.float64)[members].reshape(G, -1)
        group = simulate_group([worlds[e] for e in members], rv, hv.reshape(G, n, 2), headings)
        for e, outcome in zip(members, group):
            outcomes[e] = outcome
    return outcomes


def simulate_group(
    worlds: Sequence[World],
    robot_velocities: np.ndarray,
    human_velocities: np.ndarray,
    robot_headings: np.ndarray,
) -> list[StepOutcome]:
    """:func:`simulate_worlds` of G worlds of one shape (bodies, robots, time step, margin):
    their pair checks and free flight in one compiled call, a world with a possible contact
    its own pymunk step. ``World.simulate`` of one command is this with G = 1.

    Args:
        worlds: G worlds of one shape.
        robot_velocities: (G, R, 2) float64 desired robot velocities.
        human_velocities: (G, n, 2) float64 desired human velocities.
        robot_headings: (G, R) float64 robot headings after the step.

    The velocities must be finite (the callers check them).
    """
    rv, hv, headings = robot_velocities, human_velocities, robot_headings
    first = worlds[0]
    R, n = first.num_robots, first.num_humans
    dt, margin = first.config.time_step_s, first.config.contact_margin_m
    if len(worlds) == 1:  # (views, no copies)
        pos, offset = first.positions[None], first._gap_offset[None]
    else:
        pos = np.array([w.positions for w in worlds])
        offset = np.array([w._gap_offset for w in worlds])
    v = np.concatenate([rv, hv], axis=1)
    full, exact, lowest, min_h, min_r, moved = _free_flight(pos, v, offset, dt, R, margin)
    lowest = lowest.tolist()
    min_h = min_h if n else None
    min_r = min_r if R > 1 else None
    outcomes = []
    for g, w in enumerate(worlds):
        if lowest[g] < margin or (w._segments and w._near_wall(pos[g], v[g], w.radii)):
            gaps = full[g]
            if not exact[g]:  # the contact step reads every pair's exact gap
                gaps = _free_flight(
                    pos[g : g + 1], v[g : g + 1], offset[g : g + 1], dt, R, margin, True
                )[0][0]
            outcomes.append(w._physics_step(v[g], headings[g], gaps))
            continue
        outcomes.append(
            StepOutcome(
                positions=moved[g],
                velocities=v[g],
                robot_headings=headings[g].copy(),
                min_human_distance=w._no_distance if min_h is None else min_h[g],
                min_robot_distance=w._no_distance if min_r is None else min_r[g],
                collided=w._no_contact,
                collided_with_robot=w._no_contact,
                physics=False,
            )
        )
    return outcomes
