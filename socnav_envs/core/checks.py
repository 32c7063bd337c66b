"""Input checks cheap enough for the step's hot path."""

from __future__ import annotations

import math

import numpy as np

_SUM = np.add.reduce


def all_finite(*arrays: np.ndarray) -> bool:
    """Whether every element of every array is finite (no NaN, no ±inf).

    One sum per array first: NaN or inf anywhere makes the total non-finite, and for the small
    arrays of a step that costs far less than element-wise checks. Only a non-finite total
    (which an overflow of huge finite values could also give) falls back to the exact check.
    """
    total = 0.0
    for a in arrays:
        total += float(_SUM(a, axis=None))  # the ufunc itself: no np.sum dispatch layers
    if math.isfinite(total):
        return True
    return all(bool(np.all(np.isfinite(a))) for a in arrays)
