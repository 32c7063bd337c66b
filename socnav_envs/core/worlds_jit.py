"""The free-flight pair check of :func:`socnav_envs.core.worlds.simulate_worlds`, compiled with
Numba (``@njit(cache=True, error_model="numpy")``, no ``fastmath``).

For G worlds of m bodies it computes, in one call, what ``pair_distances_over_step`` followed by
``+= gap offset``, the world minima, the robots' nearest-human and nearest-robot gaps and the
free-flight positions compute with NumPy, with the same float64 operations in the same order
(:func:`socnav_envs.core.metrics.closest_approach`: ``uu = ux*ux; uu += uy*uy; t = dx*ux;
t += dy*uy; t /= -uu (or 1); t = min(max(t, 0), dt); hypot(dx + ux*t, dy + uy*t)``), so the
outcomes are the same bytes. ``hypot`` is the C library's, as NumPy's ``np.hypot`` (which has no
SIMD kernel) calls it; every other operation is a correctly rounded IEEE one, so the results do
not depend on the CPU's SIMD level. Importing this module imports ``numba``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _min(a, b):
    """``np.minimum``: NaN wins."""
    if a != a or a < b:
        return a
    if b != b:
        return b
    return b if b < a else a


@njit(cache=True, error_model="numpy")
def _gap(pos, vel, g, i, j, dt):
    """``closest_approach`` of pair (i, j) of world g before its ``hypot``: the relative
    position at the time of closest approach (x, y)."""
    dx = pos[g, j, 0] - pos[g, i, 0]
    dy = pos[g, j, 1] - pos[g, i, 1]
    ux = vel[g, j, 0] - vel[g, i, 0]
    uy = vel[g, j, 1] - vel[g, i, 1]
    uu = ux * ux
    uu += uy * uy
    t = dx * ux
    t += dy * uy
    t /= -uu if uu > 0 else 1.0
    if t < 0.0:  # np.maximum(t, 0) (NaN stays)
        t = 0.0
    if t > dt:  # np.minimum(t, dt)
        t = dt
    return dx + ux * t, dy + uy * t


@njit(cache=True, error_model="numpy")
def _clearly_above(x, y, off, margin):
    """Whether ``hypot(x, y) + off >= margin`` for certain, judged from the plain
    ``sqrt(x*x + y*y)`` (within a few ulp of ``hypot`` where it neither overflows nor
    underflows; the slack of 1e-9 relative is a million times wider). False when unsure (NaN,
    underflow to 0, or near the margin): then the caller computes the exact value."""
    d = math.sqrt(x * x + y * y)
    return d + off > margin + 1e-9 * (1.0 + d + abs(off) + abs(margin))


@njit(cache=True, error_model="numpy")
def free_flight(pos, vel, offset, dt, num_robots, margin, exact_all, full, exact, lowest, min_h,
                min_r, moved):  # fmt: skip
    """Pair gaps over the step of G worlds, unchecked.

    Every entry of a robot's row (and column) of ``full`` is exact; a human-human entry is
    computed exactly (``hypot``) unless the pair is clearly farther than ``margin`` apart, when
    it is only known to be >= margin (``exact[g]`` False: the world's ``full`` is not complete,
    which only a world that needs contact resolution reads). ``lowest[g] < margin`` is exactly
    the test of the full minimum, and ``lowest[g]`` that minimum when it is below ``margin``.

    Args:
        pos: (G, m, 2) positions (robots first).
        vel: (G, m, 2) velocities.
        offset: (G, m, m) each world's gap offset (minus the radius sums, inf on the diagonal;
            symmetric).
        dt: the step.
        num_robots: R, the first R bodies.
        margin: the contact margin.
        exact_all: compute every entry exactly.
        full: (G, m, m) out: ``min_distance_over_step`` of every pair plus the offset.
        exact: (G,) bool out: whether every entry of the world's ``full`` is exact.
        lowest: (G,) out: each world's smallest entry of ``full`` (see above).
        min_h: (G, R) out: each robot's smallest gap to a human (inf without humans).
        min_r: (G, R) out: each robot's smallest gap to another robot (inf without one).
        moved: (G, m, 2) out: ``pos + vel * dt``.
    """
    G, m = pos.shape[0], pos.shape[1]
    R = num_robots
    for g in range(G):
        low = np.inf
        complete = True
        for i in range(m):
            for j in range(m):
                if i >= R and j >= R and j < i:
                    continue  # the human pair's mirror: computed with (j, i) below
                x, y = _gap(pos, vel, g, i, j, dt)
                if i >= R and j >= R and not exact_all:
                    if _clearly_above(x, y, offset[g, i, j], margin) and _clearly_above(
                        x, y, offset[g, j, i], margin
                    ):
                        complete = False
                        full[g, i, j] = full[g, j, i] = np.inf
                        continue
                d = math.hypot(x, y)
                full[g, i, j] = d + offset[g, i, j]
                low = _min(low, full[g, i, j])
                if i >= R and j >= R:  # (j, i): the negated inputs give the same hypot
                    full[g, j, i] = d + offset[g, j, i]
                    low = _min(low, full[g, j, i])
        exact[g] = complete
        lowest[g] = low
        for r in range(R):
            h = np.inf
            for j in range(R, m):
                h = _min(h, full[g, r, j])
            min_h[g, r] = h
            o = np.inf
            for j in range(R):
                o = _min(o, full[g, r, j])
            min_r[g, r] = o
        for i in range(m):
            moved[g, i, 0] = pos[g, i, 0] + vel[g, i, 0] * dt
            moved[g, i, 1] = pos[g, i, 1] + vel[g, i, 1] * dt


@njit(cache=True, error_model="numpy")
def free_flight_step(pos, robot_vel, human_vel, offset, dt, num_robots, margin, vel, full, exact,
                     lowest, min_h, min_r, moved):  # fmt: skip
    """:func:`free_flight` of the commanded velocities: the robots' ``robot_vel`` (G, R, 2) and
    the humans' ``human_vel`` (G, n, 2) are first written into ``vel`` (G, R + n, 2), as
    ``np.concatenate([robot_vel, human_vel], axis=1)`` (the step's velocities), then the pair
    check of :func:`free_flight` (``exact_all`` off) runs on them, unchecked.

    Returns:
        Whether every commanded velocity is finite (the caller raises if not; the outputs are
        then meaningless).
    """
    G = pos.shape[0]
    R = num_robots
    n = human_vel.shape[1]
    finite = True
    for g in range(G):
        for i in range(R):
            for c in range(2):
                x = robot_vel[g, i, c]
                vel[g, i, c] = x
                if not math.isfinite(x):
                    finite = False
        for i in range(n):
            for c in range(2):
                x = human_vel[g, i, c]
                vel[g, R + i, c] = x
                if not math.isfinite(x):
                    finite = False
    free_flight(pos, vel, offset, dt, R, margin, False, full, exact, lowest, min_h, min_r, moved)
    return finite


@njit(cache=True, error_model="numpy")
def _max(a, b):
    """``np.maximum``: NaN wins."""
    if a != a or a > b:
        return a
    if b != b:
        return b
    return b if b > a else a


@njit(cache=True, error_model="numpy")
def contact_plan(pos, vel, touch_gap, radius_sums, bound, dt, margin, active, touching):
    """:meth:`~socnav_envs.core.contacts.ContactSolver.plan` of a world without walls (all
    its m bodies), the same float64 operations: ``closing = hypot(v_i - v_j)``; the largest
    ``closing / bound`` over the pairs below ``margin`` (``initial=0``); a body is touching
    when one of its pairs is; then every body within ``closing * dt + push + margin`` of a
    touching one is active too, ``push`` the largest touching speed ``hypot(v) * dt``.

    Args:
        pos: (m, 2) positions.
        vel: (m, 2) desired velocities.
        touch_gap: (m, m) free-flight edge gaps (+inf on the diagonal).
        radius_sums: (m, m) the pairs' radius sums.
        bound: (m, m) the pairs' largest closing per sub-step.
        dt: the step.
        margin: the contact margin.
        active: (m,) bool out: the bodies pymunk simulates.
        touching: (m,) bool out: those that touch a body in free flight.

    Returns:
        (the largest closing rate over the sub-step bound, push).
    """
    m = pos.shape[0]
    max_rate = 0.0
    for i in range(m):
        touch = False
        for j in range(m):
            if touch_gap[i, j] < margin:
                touch = True
                rate = math.hypot(vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1]) / bound[i, j]
                max_rate = _max(max_rate, rate)
        active[i] = touch
        touching[i] = touch
    fastest = 0.0
    found = False
    for i in range(m):
        if touching[i]:
            speed = math.hypot(vel[i, 0], vel[i, 1])
            fastest = _max(fastest, speed) if found else speed
            found = True
    if not found:
        return max_rate, 0.0
    push = fastest * dt
    for i in range(m):
        for k in range(m):
            if not touching[k]:
                continue
            gap = math.hypot(pos[i, 0] - pos[k, 0], pos[i, 1] - pos[k, 1]) - radius_sums[i, k]
            closing = math.hypot(vel[i, 0] - vel[k, 0], vel[i, 1] - vel[k, 1])
            if gap < closing * dt + push + margin:
                active[i] = True
                break
    return max_rate, push


@njit(cache=True, error_model="numpy")
def substep_gaps(tracks, h, radius_sums, num_robots, out):
    """The robots' smallest edge gaps over a contact step's sub-steps, as
    :meth:`~socnav_envs.core.contacts.ContactSolver` computes them with NumPy: per sub-step
    the velocity ``(p[s + 1] - p[s]) / h`` and the exact closest approach of each robot to
    every body (:func:`_gap`, ``hypot``), their minimum over the sub-steps (NaN wins) minus the
    radius sum, +inf for a robot and itself.

    Args:
        tracks: (B, S + 1, m, 2) positions at the sub-step bounds (robots first).
        h: the sub-step.
        radius_sums: (m, m).
        num_robots: R.
        out: (B, R, m) out.
    """
    B, m = tracks.shape[0], tracks.shape[2]
    S = tracks.shape[1] - 1
    seg = np.empty((S, m, 2))
    for b in range(B):
        track = tracks[b]
        for s in range(S):
            for i in range(m):
                seg[s, i, 0] = (track[s + 1, i, 0] - track[s, i, 0]) / h
                seg[s, i, 1] = (track[s + 1, i, 1] - track[s, i, 1]) / h
        for r in range(num_robots):
            for j in range(m):
                if j == r:
                    out[b, r, j] = np.inf
                    continue
                low = np.inf
                for s in range(S):
                    x, y = _gap(track, seg, s, r, j, h)
                    low = _min(low, math.hypot(x, y))
                out[b, r, j] = low - radius_sums[r, j]
