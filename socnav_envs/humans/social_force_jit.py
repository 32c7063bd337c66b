"""The social-force model compiled with Numba: the ``"numba"`` backend of the social-force humans.

One scalar loop per driven human computes what
:meth:`~socnav_envs.humans.social_force.SocialForcePolicy._desired` computes with NumPy
broadcasting — the goal relaxation, Moussaïd's velocity-dependent repulsion from every other
human and every visible agent, the exponential repulsion of the points sampled along the
obstacle edges (:func:`~socnav_envs.humans.social_force.obstacle_points`), the three group terms
(coherence, repulsion, gaze) when the crowd walks in groups, the Euler step, the speed cap and
the stop rule — for B crowds of any sizes in one call (:func:`batch_kernel`), each crowd its
own computation (so one crowd gives the same bytes alone or in a batch).

It is compiled ``@njit(cache=True, error_model="numpy")`` without ``fastmath``: no operation is
fused (no FMA contraction) or reordered, sums run over the neighbours in index order, and no
loop is vectorised across elements in a way that changes a result, so its results do not depend
on the CPU's SIMD level (the test compiles it for a generic x86-64 CPU and for the host and
compares bytes). They are not bit-identical to the NumPy backend, whose transcendental functions
(``exp``, ``arctan2``, ``tanh``) and reductions NumPy dispatches to SIMD kernels that differ
between CPU families and from the C library's scalar ones the kernel calls; the measured
difference is stated in ``docs/humans_social_force.md``. Importing this module imports
``numba``. It holds the compiled code only; the checked entry and the policies' calls are in
:mod:`socnav_envs.humans.social_force` (``kernel_velocities``, ``SocialForcePolicy.batch``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["PARAM_FIELDS", "batch_kernel", "crowd_kernel"]

_TWO_PI = 2.0 * math.pi

#: The kernel's parameter vector, row by row: ``SocialForceConfig`` fields (the two flags as 1.0
#: or 0.0), then the floor on the interaction range (``MIN_INTERACTION_RANGE_M``).
PARAM_FIELDS = (
    "relaxation_time_s", "goal_threshold_m", "stop_distance_m", "agent_strength_mps2",
    "interaction_lambda_s_per_m", "interaction_gamma_m", "interaction_n_per_m",
    "interaction_n_prime_per_m", "obstacle_strength_mps2", "obstacle_sigma_m",
    "obstacle_threshold_m", "max_speed_multiplier", "group_coherence_factor_per_s2",
    "group_repulsion_factor_per_s2", "group_repulsion_threshold_m", "group_gaze_strength_mps2",
    "wrap_interaction_angle", "soften_coherence_by_distance", "min_interaction_range_m",
)  # fmt: skip
_TAU, _GOAL_THR, _STOP, _AGENT_K, _LAMBDA, _GAMMA, _N, _N_PRIME = range(8)
_OBST_K, _SIGMA, _OBST_THR, _MAX_MULT, _COH_K, _REP_K, _REP_THR, _GAZE_K = range(8, 16)
_WRAP, _SOFTEN, _MIN_RANGE = 16, 17, 18


@njit(cache=True, error_model="numpy")
def _mod(a, b):
    """NumPy's floating ``np.mod`` (``npy_divmod``'s remainder: the sign of ``b``)."""
    m = np.fmod(a, b)
    if m != 0.0:
        if (b < 0.0) != (m < 0.0):
            m += b
    else:
        m = math.copysign(0.0, b)
    return m


@njit(cache=True, error_model="numpy")
def _sign(x):
    """``np.sign``: -1, 0 or 1 (NaN stays NaN)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x * 0.0 if x != x else 0.0


@njit(cache=True, error_model="numpy")
def crowd_kernel(
    pos, vel, goals, v_pref, radii, group_ids, grouped, agent_pos, agent_vel, points, dt,
    targets, prm, out,
):  # fmt: skip
    """One crowd, unchecked: the desired velocities of the humans ``targets`` into ``out``
    (k, 2); ``prm`` the (19,) parameters in :data:`PARAM_FIELDS` order."""
    n = pos.shape[0]
    a = agent_pos.shape[0]
    tau = prm[_TAU]
    for q in range(targets.shape[0]):
        r = targets[q]
        px = pos[r, 0]
        py = pos[r, 1]
        vx = vel[r, 0]
        vy = vel[r, 1]
        # goal: relaxation towards v_pref * unit(goal - p), braking near the goal
        gx = goals[r, 0] - px
        gy = goals[r, 1] - py
        goal_dist = math.sqrt(gx * gx + gy * gy)
        ex = gx / goal_dist if goal_dist > 0.0 else 0.0
        ey = gy / goal_dist if goal_dist > 0.0 else 0.0
        tx = ex * v_pref[r] if goal_dist > prm[_GOAL_THR] else 0.0
        ty = ey * v_pref[r] if goal_dist > prm[_GOAL_THR] else 0.0
        fx = (tx - vx) / tau
        fy = (ty - vy) / tau
        # neighbours: every other human, then the visible agents
        sx = 0.0
        sy = 0.0
        for j in range(n + a):
            if j == r:
                continue
            if j < n:
                ox, oy, ovx, ovy = pos[j, 0], pos[j, 1], vel[j, 0], vel[j, 1]
            else:
                k = j - n
                ox, oy = agent_pos[k, 0], agent_pos[k, 1]
                ovx, ovy = agent_vel[k, 0], agent_vel[k, 1]
            dx = px - ox
            dy = py - oy
            d_len = math.sqrt(dx * dx + dy * dy)
            ux = dx / d_len if d_len > 0.0 else 0.0
            uy = dy / d_len if d_len > 0.0 else 0.0
            ix = prm[_LAMBDA] * (ovx - vx) + ux
            iy = prm[_LAMBDA] * (ovy - vy) + uy
            i_len = math.sqrt(ix * ix + iy * iy)
            itx = ix / i_len if i_len > 0.0 else 0.0
            ity = iy / i_len if i_len > 0.0 else 0.0
            theta = math.atan2(ity, itx) - math.atan2(uy, ux)
            if prm[_WRAP] != 0.0:
                theta = math.pi - _mod(math.pi - theta, _TWO_PI)
            b = prm[_GAMMA] * i_len
            decay = -1.0 * d_len / max(b, prm[_MIN_RANGE])
            s_along = prm[_N_PRIME] * b * theta
            s_side = prm[_N] * b * theta
            along = math.exp(decay - s_along * s_along)
            sideways = -_sign(theta) * math.exp(decay - s_side * s_side)
            sx += along * itx + sideways * -ity
            sy += along * ity + sideways * itx
        fx += sx * prm[_AGENT_K]
        fy += sy * prm[_AGENT_K]
        # obstacles: the points sampled along the edges
        if points.shape[0]:
            ox = 0.0
            oy = 0.0
            for j in range(points.shape[0]):
                dx = px - points[j, 0]
                dy = py - points[j, 1]
                d_len = math.sqrt(dx * dx + dy * dy)
                ux = dx / d_len if d_len > 0.0 else 0.0
                uy = dy / d_len if d_len > 0.0 else 0.0
                dist = d_len - radii[r]
                if dist < prm[_OBST_THR] + radii[r]:
                    w = math.exp(-dist / prm[_SIGMA])
                    ox += ux * w
                    oy += uy * w
            fx += ox * prm[_OBST_K]
            fy += oy * prm[_OBST_K]
        if grouped:
            own_id = group_ids[r]
            size = 0
            mx = my = cx = cy = rx = ry = 0.0
            if own_id >= 0:
                for j in range(n):
                    if group_ids[j] != own_id:
                        continue
                    size += 1
                    mx += pos[j, 0]
                    my += pos[j, 1]
                    if j == r:
                        continue
                    cx += pos[j, 0]
                    cy += pos[j, 1]
                    dx = px - pos[j, 0]
                    dy = py - pos[j, 1]
                    if not (math.sqrt(dx * dx + dy * dy) > prm[_REP_THR]):
                        rx += dx
                        ry += dy
            if size >= 1:  # coherence: a softened pull to the centre of mass
                tcx = mx / size - px
                tcy = my / size - py
                dist = math.sqrt(tcx * tcx + tcy * tcy) if prm[_SOFTEN] != 0.0 else 0.0
                soft = (math.tanh(dist - (size - 1) / 2) + 1) / 2
                fx += tcx * soft * prm[_COH_K]
                fy += tcy * soft * prm[_COH_K]
            fx += rx * prm[_REP_K]
            fy += ry * prm[_REP_K]
            if size >= 2 and goal_dist > 0.0:  # gaze: abreast of the others' centre of mass
                ocx = cx / (size - 1) - px
                ocy = cy / (size - 1) - py
                com_dist = math.sqrt(ocx * ocx + ocy * ocy)
                cosine = 0.0
                if com_dist > 0.0:
                    cosine = ex * (ocx / com_dist) + ey * (ocy / com_dist)
                amount = com_dist * cosine / goal_dist
                fx += amount * ex * prm[_GAZE_K]
                fy += amount * ey * prm[_GAZE_K]
        # Euler step, speed cap, stop rule
        wx = vx + dt * fx
        wy = vy + dt * fy
        max_speed = prm[_MAX_MULT] * v_pref[r]
        speed = math.sqrt(wx * wx + wy * wy)
        factor = min(1.0, max_speed / speed) if speed > 0.0 else 0.0
        if goal_dist < prm[_STOP]:
            out[q, 0] = 0.0
            out[q, 1] = 0.0
        else:
            out[q, 0] = wx * factor
            out[q, 1] = wy * factor


@njit(cache=True, error_model="numpy")
def batch_kernel(
    pos, vel, goals, v_pref, radii, group_ids, grouped, human_start, agent_pos, agent_vel,
    agent_start, points, point_start, dt, targets, target_start, prm,
):  # fmt: skip
    """B crowds in one call, unchecked: crowd ``w`` holds the human rows
    ``human_start[w]:human_start[w + 1]`` (and of ``group_ids``), the visible agents
    ``agent_start[w]:...``, the obstacle points ``point_start[w]:...``, the step ``dt[w]``,
    groups when ``grouped[w]``, and the targets ``targets[target_start[w]:...]`` (indices local
    to the crowd); returns the (len(targets), 2) desired velocities, crowd after crowd."""
    out = np.empty((targets.shape[0], 2), dtype=np.float64)
    for w in range(human_start.shape[0] - 1):
        h0, h1 = human_start[w], human_start[w + 1]
        a0, a1 = agent_start[w], agent_start[w + 1]
        p0, p1 = point_start[w], point_start[w + 1]
        t0, t1 = target_start[w], target_start[w + 1]
        crowd_kernel(
            pos[h0:h1], vel[h0:h1], goals[h0:h1], v_pref[h0:h1], radii[h0:h1],
            group_ids[h0:h1], grouped[w], agent_pos[a0:a1], agent_vel[a0:a1], points[p0:p1],
            dt[w], targets[t0:t1], prm, out[t0:t1],
        )  # fmt: skip
    return out
