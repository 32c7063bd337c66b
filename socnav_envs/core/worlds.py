"""Many worlds stepped at once, for the native vector env.

:func:`simulate_worlds` is the batched twin of ``World.simulate`` for one command per world
(bit for bit the same outcomes), and :func:`pair_distances_over_step` its pair-distance kernel
over a leading world axis.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from socnav_envs.core.metrics import closest_approach
from socnav_envs.core.world import StepOutcome, World, simulate_group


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


def simulate_worlds(
    worlds: Sequence[World],
    robot_velocities: np.ndarray,
    human_velocities: Sequence[np.ndarray],
    robot_headings: np.ndarray,
) -> list[StepOutcome]:
    """One step of one command per world, for many worlds at once, without side effects.

    ``simulate_worlds(ws, rv, hv, h)[e]`` is ``ws[e].simulate(rv[e][None], hv[e], h[e][None])[0]``
    bit for bit: worlds of one shape (bodies, robots, time step and margin) get their pair
    checks and free flight in one compiled call (:func:`~socnav_envs.core.world.simulate_group`;
    :mod:`socnav_envs.core.worlds_jit`, the same float64 operations in the same order as the
    NumPy ones of ``World.simulate``'s candidate batches), and a world with a possible contact
    its own pymunk step.

    Raises:
        ValueError: a desired velocity that is not finite.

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
        headings = np.asarray(robot_headings, dtype=np.float64)[members].reshape(G, -1)
        group = simulate_group([worlds[e] for e in members], rv, hv.reshape(G, n, 2), headings)
        for e, outcome in zip(members, group):
            outcomes[e] = outcome
    return outcomes
