"""Compiled element-wise steps of the value network's NumPy forward pass
(:meth:`~socnav_agents.sarl.value_policy.ValueNetwork.numpy_forward`).

A hidden layer of the forward is ``relu(h @ W + b)``. The matrix product stays NumPy's (its
BLAS); the bias and the ReLU, two passes over ``h`` in NumPy (``h += b`` then
``np.maximum(h, 0, out=h)``), are one pass here, with the same float32 operations: one IEEE
single-precision addition per entry, then NumPy's ``maximum(v, 0)`` — ``v`` if ``v > 0`` or
``v`` is NaN, else ``+0.0`` (so ``-0.0`` gives ``+0.0``, as NumPy's does). The results are
bit-identical to the NumPy passes (a test checks it, signed zeros, NaN and infinities
included). ``@njit(cache=True)`` without ``fastmath``; ``numba`` is a dependency of the envs
(their ORCA kernel) and is imported only when this module is.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_ZERO = np.float32(0.0)


@njit(cache=True)
def bias_relu(h, bias):  # pragma: no cover - compiled (the tests call it)
    """In place: ``h[i, j] = maximum(h[i, j] + bias[j], 0)`` for float32 ``h`` (rows, k) and
    ``bias`` (k,)."""
    rows, k = h.shape
    for i in range(rows):
        for j in range(k):
            v = h[i, j] + bias[j]
            h[i, j] = v if (v > _ZERO or v != v) else _ZERO


@njit(cache=True)
def add_rows_relu(h, row):  # pragma: no cover - compiled (the tests call it)
    """In place: ``h[i, j, l] = maximum(h[i, j, l] + row[i, l], 0)`` for float32 ``h``
    (b, n, k) and ``row`` (b, k): one row per batch entry, added to each of its n rows."""
    b, n, k = h.shape
    for i in range(b):
        for j in range(n):
            for m in range(k):
                v = h[i, j, m] + row[i, m]
                h[i, j, m] = v if (v > _ZERO or v != v) else _ZERO


def warm_up() -> None:
    """Compile (or load from the disk cache) both kernels for float32 C arrays."""
    bias_relu(np.zeros((1, 1), np.float32), np.zeros(1, np.float32))
    add_rows_relu(np.zeros((1, 1, 1), np.float32), np.zeros((1, 1), np.float32))
