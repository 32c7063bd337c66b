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
        groups.setdefault(w.shape_key, []).append(e)
    rv_all = np.asarray(robot_velocities, dtype=np.float64)
    headings_all = np.asarray(robot_headings, dtype=np.float64)
    if len(groups) == 1:  # (every world of one shape: no gather, no scatter)
        ((m, R, _dt, _margin),) = groups
        return simulate_group(
            worlds, rv_all.reshape(-1, R, 2), _stacked(human_velocities, m - R),
            headings_all.reshape(len(worlds), -1),
        )  # fmt: skip
    outcomes: list[StepOutcome | None] = [None] * len(worlds)
    for (m, R, _dt, _margin), members in groups.items():
        G = len(members)
        group = simulate_group(
            [worlds[e] for e in members], rv_all[members].reshape(G, R, 2),
            _stacked([human_velocities[e] for e in members], m - R),
            headings_all[members].reshape(G, -1),
        )  # fmt: skip
        for e, outcome in zip(members, group):
            outcomes[e] = outcome
    return outcomes


def _stacked(rows: Sequence[np.ndarray], n: int) -> np.ndarray:
    """The (G, n, 2) float64 stack of G worlds' (n, 2) human velocities (``np.concatenate``
    and a reshape: the array ``np.stack`` gives, at a fraction of its cost for many small
    ones), or ``ValueError`` naming a row of another shape."""
    stack = np.concatenate(rows, dtype=np.float64)
    if stack.shape != (len(rows) * n, 2) or any(len(r) != n for r in rows):
        shapes = sorted({np.shape(r) for r in rows})
        raise ValueError(
            f"human_velocities of shapes {shapes} are not valid: expected ({n}, 2) per world"
        )
    return stack.reshape(len(rows), n, 2)
