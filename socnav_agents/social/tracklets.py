"""Tracklets: the input of the social module S (SOCSARL-OL spec, section 3).

A *tracklet* is 16 consecutive points ``(x, y, v_x, v_y)`` sampled every ``Δt = 0.25 s`` (4 s),
in metres and metres per second. This module is pure numpy (no torch) so the environments,
the offline data-set builder and the online wrapper can all share one definition.

Velocity convention (used everywhere in this package):
    The velocity of point ``k`` is the **backward** finite difference
    ``v_k = (p_k - p_{k-1}) / Δt``, i.e. the velocity with which point ``k`` was *reached*.
    This is exactly how a holonomic robot moves in the simulator (``p_k = p_{k-1} + v_k Δt``), so
    observed robot states and the predicted points of a candidate action (whose velocity is the
    candidate velocity itself) follow the same convention. The first point of a track has no
    predecessor: it copies the velocity of the second point (``v_0 = v_1``). A track of a
    single point has velocity zero. Tracklets are cut from a whole track *after* velocities are
    computed, so only the very first tracklet of a track is affected by the ``v_0`` convention.

Normalisation:
    Every tracklet is translated so that its own first point is at the origin (per tracklet;
    the reference code subtracts one offset shared by a whole batch, which is a bug). Velocities
    are left unchanged. Normalisation is idempotent, so normalising twice is harmless.
"""

from __future__ import annotations

import numpy as np

TRACKLET_LENGTH = 16
"""Points per tracklet (4 s at 0.25 s)."""
OBSERVED_POINTS = 11
"""Observed robot states at the start of a candidate tracklet (t-10 ... t)."""
PREDICTED_POINTS = 5
"""Predicted points at the end of a candidate tracklet (t+1 ... t+5)."""
TIME_STEP_S = 0.25
"""Tracklet sampling period Δt in seconds."""
SOCIAL_RHO_THRESHOLD = 0.9
"""A tracklet with extra-distance ratio ρ ≥ 0.9 is labelled social (spec, online step 3)."""
STATIONARY_PATH_M = 1e-6
"""Path length (m) at or below which a tracklet counts as stationary (ρ := 1, see below)."""

assert OBSERVED_POINTS + PREDICTED_POINTS == TRACKLET_LENGTH


def _check_finite(array: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))
        raise ValueError(
            f"{name} contains {len(bad)} non-finite value(s) (NaN or inf), first at index "
            f"{tuple(int(i) for i in bad[0])}; clean or split the trajectory before use"
        )


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    return dt


def finite_difference_velocities(positions: np.ndarray, dt: float = TIME_STEP_S) -> np.ndarray:
    """Backward-difference velocities of a position track (see the module docstring).

    Args:
        positions: ``(T, 2)`` positions in metres, sampled every ``dt`` seconds.
        dt: sampling period in seconds.

    Returns:
        ``(T, 2)`` velocities in m/s; ``v_0 = v_1`` and a single-point track has velocity 0.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ValueError(f"positions must have shape (T, 2), got {positions.shape}")
    dt = _check_dt(dt)
    velocities = np.zeros_like(positions)
    if len(positions) >= 2:
        velocities[1:] = np.diff(positions, axis=0) / dt
        velocities[0] = velocities[1]
    return velocities


def cut_tracklets(
    positions: np.ndarray,
    dt: float = TIME_STEP_S,
    length: int = TRACKLET_LENGTH,
    stride: int | None = None,
) -> np.ndarray:
    """Cut a position track into ``(x, y, v_x, v_y)`` tracklets, non-overlapping by default.

    Velocities are backward differences over the *whole* track (module docstring), then the
    track is cut from its first point into consecutive blocks of ``length`` points; a trailing
    remainder shorter than ``length`` is dropped. With ``stride < length`` a tracklet starts
    every ``stride`` points, so consecutive tracklets overlap (``stride == length``: the
    non-overlapping blocks of the paper, the same result as ``stride=None``).

    Args:
        positions: ``(T, 2)`` positions in metres, sampled every ``dt`` seconds.
        dt: sampling period in seconds (0.25 s for the social module).
        length: points per tracklet (16).
        stride: points between the starts of consecutive tracklets, ``1 ≤ stride ≤ length``;
            ``None`` = ``length``.

    Returns:
        ``(n, length, 4)`` float64 tracklets, **not** normalised (world frame), with
        ``n = (T - length) // stride + 1`` (``T // length`` without a stride; 0 if ``T <
        length``).

    Raises:
        ValueError: wrong shape, non-finite values, a non-positive ``dt`` or a stride outside
            ``[1, length]``.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ValueError(f"positions must have shape (T, 2), got {positions.shape}")
    if length < 2:
        raise ValueError(f"length must be at least 2, got {length}")
    _check_finite(positions, "positions")
    if stride is not None and (
        isinstance(stride, bool)
        or not isinstance(stride, (int, np.integer))
        or not 1 <= stride <= length
    ):
        raise ValueError(f"stride must be an integer in [1, {length}], got {stride!r}")
    states = np.concatenate([positions, finite_difference_velocities(positions, dt)], axis=1)
    starts = np.arange(0, len(states) - length + 1, length if stride is None else stride)
    return states[starts[:, None] + np.arange(length)[None, :]]


def heading_rotation(observed: np.ndarray, first: int = 0, last: int = OBSERVED_POINTS - 1):
    """Cosine and sine of the rotation that turns each tracklet's observed heading onto +x.

    The heading is the direction from point ``first`` to point ``last`` (the observed part of a
    robot candidate tracklet, so every candidate of one state shares it); a displacement under
    ``STATIONARY_PATH_M`` keeps the world frame.

    Args:
        observed: ``(..., L, >=2)`` points.

    Returns:
        ``(cos, sin)`` arrays of shape ``(...)`` to apply with :func:`rotate_tracklets`.
    """
    d = np.asarray(observed)[..., last, 0:2] - np.asarray(observed)[..., first, 0:2]
    norm = np.hypot(d[..., 0], d[..., 1])
    moving = norm > STATIONARY_PATH_M
    safe = np.where(moving, norm, 1.0)
    return np.where(moving, d[..., 0] / safe, 1.0), np.where(moving, -d[..., 1] / safe, 0.0)


def rotate_tracklets(tracklets: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Rotate positions and velocities of ``(..., L, 4)`` tracklets by the angle (cos, sin)."""
    t = np.asarray(tracklets)
    c, s = np.asarray(cos)[..., None], np.asarray(sin)[..., None]
    out = np.empty_like(t)
    for k in (0, 2):
        out[..., k] = c * t[..., k] - s * t[..., k + 1]
        out[..., k + 1] = s * t[..., k] + c * t[..., k + 1]
    return out


def normalize(tracklets: np.ndarray) -> np.ndarray:
    """Translate every tracklet so that its own first point is at the origin.

    Args:
        tracklets: ``(..., L, 4)`` tracklets ``(x, y, v_x, v_y)``.

    Returns:
        A new array of the same shape and dtype (float arrays) with
        ``out[..., j, :2] = tracklets[..., j, :2] - tracklets[..., 0, :2]``; velocities unchanged.
    """
    tracklets = np.asarray(tracklets)
    if tracklets.ndim < 2 or tracklets.shape[-1] != 4:
        raise ValueError(f"tracklets must have shape (..., L, 4), got {tracklets.shape}")
    if not np.issubdtype(tracklets.dtype, np.floating):
        tracklets = tracklets.astype(np.float64)
    out = tracklets.copy()
    out[..., :2] -= tracklets[..., :1, :2]
    return out


def candidate_tracklets(
    history: np.ndarray, candidate_velocities: np.ndarray, dt: float = TIME_STEP_S
) -> np.ndarray:
    """Candidate tracklets of the robot for every candidate action, batched.

    The tracklet of candidate ``a`` is the last 11 observed robot states (t-10 ... t) followed by
    5 predicted points: ``p_{t+k} = p_t + k Δt v_a`` for ``k = 1..5``, each with velocity
    ``v_a`` (the backward-difference convention: the first predicted point is the point reached
    by the action, the next 4 extrapolate it at the same velocity).

    Args:
        history: ``(H, 4)`` observed robot states ``(x, y, v_x, v_y)``, oldest first, ``H ≥ 11``
            (only the last 11 are used). Velocities should follow the module's convention.
        candidate_velocities: ``(A, 2)`` candidate velocities in m/s (world frame).
        dt: step in seconds.

    Returns:
        ``(A, 16, 4)`` float64 tracklets in the world frame (not normalised).

    Raises:
        ValueError: fewer than 11 observed states (the caller then sets the social term to 0),
            wrong shapes or non-finite values.
    """
    history = np.asarray(history, dtype=np.float64)
    velocities = np.asarray(candidate_velocities, dtype=np.float64)
    if history.ndim != 2 or history.shape[1] != 4:
        raise ValueError(f"history must have shape (H, 4) of (x, y, vx, vy), got {history.shape}")
    if len(history) < OBSERVED_POINTS:
        raise ValueError(
            f"history has {len(history)} observed state(s) but a candidate tracklet needs "
            f"{OBSERVED_POINTS}; the social term is 0 until {OBSERVED_POINTS} states exist"
        )
    if velocities.ndim != 2 or velocities.shape[1] != 2:
        raise ValueError(f"candidate_velocities must have shape (A, 2), got {velocities.shape}")
    dt = _check_dt(dt)
    observed = history[-OBSERVED_POINTS:]
    _check_finite(observed, "history")
    _check_finite(velocities, "candidate_velocities")

    n_candidates = len(velocities)
    out = np.empty((n_candidates, TRACKLET_LENGTH, 4), dtype=np.float64)
    out[:, :OBSERVED_POINTS] = observed
    steps = np.arange(1, PREDICTED_POINTS + 1, dtype=np.float64) * dt  # (5,)
    out[:, OBSERVED_POINTS:, :2] = observed[-1, :2] + steps[None, :, None] * velocities[:, None]
    out[:, OBSERVED_POINTS:, 2:] = velocities[:, None, :]
    return out


def extra_distance_ratio(
    points: np.ndarray, stationary_path_m: float = STATIONARY_PATH_M
) -> np.ndarray:
    """Extra-distance ratio ρ = ‖p_last − p_first‖ / Σ_j ‖p_{j+1} − p_j‖, vectorised.

    ρ ∈ [0, 1]: 1 for a straight path, smaller for detours and turning back.

    Degenerate case — a stationary path (total length ≤ ``stationary_path_m``): ρ := 1. A person
    standing still (waiting, talking, letting someone pass) takes no detour, so the ratio's
    notion of "distance wasted" does not apply; labelling them non-social would teach S that
    stopping is anti-social, which is the opposite of what courteous pedestrians do. The
    tolerance absorbs rounding noise only; jitter above it goes through the formula.

    Args:
        points: ``(..., n, D)`` with ``n ≥ 2`` points; only the first two columns (x, y) are used,
            so tracklets ``(..., 16, 4)`` can be passed directly.
        stationary_path_m: path length in metres at or below which ρ is defined as 1.

    Returns:
        ``(...)`` float64 array of ratios.

    Raises:
        ValueError: fewer than 2 points, fewer than 2 columns, or NaN/inf input.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim < 2 or points.shape[-2] < 2 or points.shape[-1] < 2:
        raise ValueError(
            f"points must have shape (..., n, D) with n >= 2 points and D >= 2, got {points.shape}"
        )
    xy = points[..., :2]
    _check_finite(xy, "points")
    path = np.linalg.norm(np.diff(xy, axis=-2), axis=-1).sum(axis=-1)
    straight = np.linalg.norm(xy[..., -1, :] - xy[..., 0, :], axis=-1)
    stationary = path <= stationary_path_m
    ratio = np.divide(straight, path, out=np.ones_like(path), where=~stationary)
    return np.minimum(ratio, 1.0)  # guards against rounding above 1 on straight paths


def segment_extra_distance_ratio(
    path: np.ndarray,
    segment_ends: np.ndarray,
    stationary_path_m: float = STATIONARY_PATH_M,
) -> np.ndarray:
    """ρ of each goal segment of a multi-goal route.

    Segment ``i`` runs from point ``segment_ends[i-1]`` (or point 0 for the first segment) to
    point ``segment_ends[i]`` inclusive, so consecutive segments share their boundary point
    (the goal that was reached).

    Args:
        path: ``(T, D)`` points, ``D ≥ 2`` (x, y first).
        segment_ends: increasing indices into ``path`` where each goal was reached.
        stationary_path_m: see :func:`extra_distance_ratio`.

    Returns:
        ``(len(segment_ends),)`` ratios.

    Raises:
        ValueError: indices not strictly increasing, out of range, or a segment of one point.
    """
    path = np.asarray(path, dtype=np.float64)
    ends = np.asarray(segment_ends)
    if path.ndim != 2 or path.shape[1] < 2:
        raise ValueError(f"path must have shape (T, D) with D >= 2, got {path.shape}")
    if ends.ndim != 1 or len(ends) == 0 or not np.issubdtype(ends.dtype, np.integer):
        raise ValueError("segment_ends must be a non-empty 1-D array of integer indices")
    starts = np.concatenate([[0], ends[:-1]])
    if np.any(ends <= starts) or ends[-1] >= len(path):
        raise ValueError(
            f"segment_ends must be strictly increasing indices in (0, {len(path) - 1}], "
            f"got {ends.tolist()}"
        )
    _check_finite(path[:, :2], "path")
    steps = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(steps)])
    lengths = cumulative[ends] - cumulative[starts]
    straight = np.linalg.norm(path[ends, :2] - path[starts, :2], axis=1)
    stationary = lengths <= stationary_path_m
    ratio = np.divide(straight, lengths, out=np.ones_like(lengths), where=~stationary)
    return np.minimum(ratio, 1.0)


def social_labels(
    tracklets: np.ndarray,
    threshold: float = SOCIAL_RHO_THRESHOLD,
    stationary_path_m: float = STATIONARY_PATH_M,
) -> np.ndarray:
    """ρ-labels of tracklets: 1 (social) where ρ ≥ ``threshold``, else 0 (non-social).

    Args:
        tracklets: ``(..., L, D)`` tracklets or point sequences (x, y first).
        threshold: ρ threshold (0.9 in the paper).
        stationary_path_m: see :func:`extra_distance_ratio` (stationary ⇒ ρ = 1 ⇒ social).

    Returns:
        ``(...)`` int64 array of 0/1 labels.
    """
    rho = extra_distance_ratio(tracklets, stationary_path_m=stationary_path_m)
    return (rho >= threshold).astype(np.int64)
