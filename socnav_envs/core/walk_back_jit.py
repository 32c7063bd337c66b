"""The walk-back of one crowd in compiled calls (Numba, ``@njit(cache=True,
error_model="numpy")``, no ``fastmath``).

:func:`~socnav_envs.core.episode.arrived_humans` computes ``np.hypot(*(positions - goals).T) <
radii`` with four NumPy calls; :func:`arrived` computes the same test element by element with
the same float64 operations: the IEEE subtraction, then the C library's ``hypot`` (Numba's
``math.hypot`` is the C library's, the one ``np.hypot`` calls:
``tests/humans/test_orca_fused.py``), then the comparison. So the mask is the same, bit for bit,
and does not depend on the CPU's SIMD level. :func:`swap` then exchanges the arrived humans'
start and goal rows in place (copies of the values, as
:func:`~socnav_envs.core.episode.turn_back`'s fancy indexing writes them). Importing this
module imports ``numba``; the episode imports it only when its world runs compiled (the
``numba`` ORCA backend, the default).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def arrived(positions, goals, radii, out):
    """``out[i] = hypot(positions[i] - goals[i]) < radii[i]`` for the n humans of a crowd
    (positions, goals (n, 2) float64, radii (n,) float64, out (n,) bool); returns how many
    arrived."""
    count = 0
    for i in range(positions.shape[0]):
        dx = positions[i, 0] - goals[i, 0]
        dy = positions[i, 1] - goals[i, 1]
        hit = math.hypot(dx, dy) < radii[i]
        out[i] = hit
        count += hit
    return count


@njit(cache=True, error_model="numpy")
def swap(arrived, starts, goals):
    """``starts[i], goals[i] = goals[i], starts[i]`` in place for every ``arrived[i]`` (starts,
    goals (n, 2) float64, arrived (n,) bool)."""
    for i in range(arrived.shape[0]):
        if arrived[i]:
            for k in range(2):
                s = starts[i, k]
                starts[i, k] = goals[i, k]
                goals[i, k] = s
