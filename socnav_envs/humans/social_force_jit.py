"""The social-force model compiled with Numba: the ``"numba"`` backend of the social-force humans.

One scalar loop per driven human computes what
:meth:`~socnav_envs.humans.social_force.SocialForcePolicy._desired` computes with NumPy
broadcasting — the goal relaxation, Moussaïd's velocity-dependent repulsion from every other
human and every visible agent, the exponential repulsion of the points sampled along the
obstacle edges (:func:`~socnav_envs.humans.social_force.obstacle_points`), the three group terms
(coherence, repulsion, gaze) when the crowd walks in groups, the Euler step, the speed cap and
the stop rule — for B crowds of any sizes in one call (:func:`batch_velocities`), each crowd its
own computation (so one crowd gives the same bytes alone or in a batch).

It is compiled ``@njit(cache=True, error_model="numpy")`` without ``fastmath``: no operation is
fused (no FMA contraction) or reordered, sums run over the neighbours in index order, and no
loop is vectorised across elements in a way that changes a result, so its results do not depend
on the CPU's SIMD level (the test compiles it for a generic x86-64 CPU and for the host and
compares bytes). They are not bit-identical to the NumPy backend, whose transcendental functions
(``exp``, ``arctan2``, ``tanh``) and reductions NumPy dispatches to SIMD kernels that differ
between CPU families and from the C library's scalar ones the kernel calls; the measured
difference is stated in ``docs/humans_social_force.md``. Importing this module imports
``numba``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.social_force import (
    MIN_INTERACTION_RANGE_M,
    SocialForceConfig,
    obstacle_points,
)

__all__ = ["batch_velocities", "config_params", "crowd_velocities", "desired_velocities"]

_TWO_PI = 2.0 * math.pi

# Rows of the parameter vector (config_params).
_TAU, _GOAL_THR, _STOP, _AGENT_K, _LAMBDA, _GAMMA, _N, _N_PRIME = range(8)
_OBST_K, _SIGMA, _OBST_THR, _MAX_MULT, _COH_K, _REP_K, _REP_THR, _GAZE_K = range(8, 16)
_WRAP, _SOFTEN = 16, 17
_NUM_PARAMS = 18


def config_params(config: SocialForceConfig) -> np.ndarray:
    """The kernel's (18,) float64 parameter vector of a config (flags as 1.0 / 0.0)."""
    c = config
    return np.array(
        [
            c.relaxation_time_s, c.goal_threshold_m, c.stop_distance_m, c.agent_strength_mps2,
            c.interaction_lambda_s_per_m, c.interaction_gamma_m, c.interaction_n_per_m,
            c.interaction_n_prime_per_m, c.obstacle_strength_mps2, c.obstacle_sigma_m,
            c.obstacle_threshold_m, c.max_speed_multiplier, c.group_coherence_factor_per_s2,
            c.group_repulsion_factor_per_s2, c.group_repulsion_threshold_m,
            c.group_gaze_strength_mps2, float(c.wrap_interaction_angle),
            float(c.soften_coherence_by_distance),
        ],
        dtype=np.float64,
    )  # fmt: skip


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
def _crowd(
    pos, vel, goals, v_pref, radii, group_ids, grouped, agent_pos, agent_vel, points, dt,
    targets, prm, out,
):  # fmt: skip
    """One crowd: the desired velocities of the humans ``targets`` into ``out`` (k, 2)."""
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
            decay = -1.0 * d_len / max(b, MIN_INTERACTION_RANGE_M)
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
        _crowd(
            pos[h0:h1], vel[h0:h1], goals[h0:h1], v_pref[h0:h1], radii[h0:h1],
            group_ids[h0:h1], grouped[w], agent_pos[a0:a1], agent_vel[a0:a1], points[p0:p1],
            dt[w], targets[t0:t1], prm, out[t0:t1],
        )  # fmt: skip
    return out


# ----------------------------------------------------------------------------- checked entries

_NO_IDS = np.zeros(0, dtype=np.int64)


def _points(policy, obstacles: tuple) -> np.ndarray:
    """The policy's obstacle points, computed once per obstacle set (kept on the policy)."""
    cached = getattr(policy, "_jit_points", None)
    if cached is None or cached[0] is not obstacles:
        points = obstacle_points(obstacles, policy.config.obstacle_resolution_per_m)
        cached = policy._jit_points = (obstacles, np.ascontiguousarray(points, np.float64))
    return cached[1]


def _f64(name: str, value, shape: tuple) -> np.ndarray:
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != len(shape) or any(s is not None and s != d for s, d in
                                        zip(shape, array.shape)):  # fmt: skip
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    return array


def desired_velocities(
    config: SocialForceConfig,
    positions,
    velocities,
    goals,
    v_pref,
    radii,
    targets,
    agent_positions=None,
    agent_velocities=None,
    points=None,
    time_step_s: float = 0.25,
    group_ids=None,
) -> np.ndarray:
    """The desired velocities of the humans ``targets`` of one crowd (checked entry).

    Args:
        config: the model's parameters.
        positions: (n, 2) every human's centre.
        velocities: (n, 2) every human's velocity.
        goals: (n, 2) every human's goal (or way point).
        v_pref: (n,) every human's preferred speed.
        radii: (n,) every human's radius.
        targets: (k,) the driven humans (indices into the crowd).
        agent_positions: (a, 2) the visible agents' centres (default none).
        agent_velocities: (a, 2) their velocities.
        points: (p, 2) the obstacle points (default none).
        time_step_s: the step (> 0).
        group_ids: (n,) int group of each human (-1: alone), or None: no group terms.

    Returns:
        (k, 2) float64 desired velocities.

    Raises:
        ValueError: an array of the wrong shape, a target out of range, a non-finite input or a
            time step that is not > 0.
    """
    pos = _f64("positions", positions, (None, 2))
    n = len(pos)
    vel, gl = _f64("velocities", velocities, (n, 2)), _f64("goals", goals, (n, 2))
    vp, rd = _f64("v_pref", v_pref, (n,)), _f64("radii", radii, (n,))
    ap = _f64("agent_positions", np.zeros((0, 2)) if agent_positions is None
              else agent_positions, (None, 2))  # fmt: skip
    av = _f64("agent_velocities", np.zeros((0, 2)) if agent_velocities is None
              else agent_velocities, (len(ap), 2))  # fmt: skip
    pts = _f64("points", np.zeros((0, 2)) if points is None else points, (None, 2))
    tg = np.asarray(targets)
    if tg.ndim != 1 or not (tg.size == 0 or np.issubdtype(tg.dtype, np.integer)):
        raise ValueError(f"targets must be a 1-D integer array, got {tg!r}")
    tg = tg.astype(np.int64)
    bad = tg[(tg < 0) | (tg >= n)]
    if bad.size:
        raise ValueError(f"targets {bad.tolist()} out of range for {n} humans")
    if not (isinstance(time_step_s, (int, float)) and math.isfinite(time_step_s)
            and time_step_s > 0):  # fmt: skip
        raise ValueError(f"time_step_s={time_step_s!r} must be finite and > 0")
    for name, array in (("positions", pos), ("velocities", vel), ("goals", gl),
                        ("v_pref", vp), ("radii", rd), ("agent_positions", ap),
                        ("agent_velocities", av), ("points", pts)):  # fmt: skip
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} must be finite (got NaN or inf)")
    grouped = group_ids is not None
    ids = _NO_IDS
    if grouped:
        ids = np.asarray(group_ids)
        if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"group_ids must be an integer array of shape ({n},), got {ids!r}")
        ids = ids.astype(np.int64)
    out = np.empty((len(tg), 2))
    _crowd(pos, vel, gl, vp, rd, ids, grouped, ap, av, pts, float(time_step_s), tg,
           config_params(config), out)  # fmt: skip
    return out


def crowd_velocities(policy, state: CrowdState) -> np.ndarray:
    """``policy.velocities(state)`` with the compiled kernel (the policy's one-crowd path)."""
    agent_pos, agent_vel, _ = state.visible_agents()
    params = getattr(policy, "_jit_params", None)
    if params is None:
        params = policy._jit_params = config_params(policy.config)
    idx = np.asarray(policy.indices, dtype=np.int64)
    out = np.empty((len(idx), 2))
    grouped = state.group_ids.size > 0
    _crowd(
        state.positions, state.velocities, state.goals, state.v_pref, state.radii,
        state.group_ids.astype(np.int64, copy=False) if grouped else _NO_IDS, grouped,
        agent_pos.reshape(-1, 2), agent_vel.reshape(-1, 2), _points(policy, state.obstacles),
        float(state.time_step_s), idx, params, out,
    )  # fmt: skip
    return out


def batch_velocities(policies: Sequence, states: Sequence[CrowdState]) -> list[np.ndarray]:
    """``[p.velocities(s) for p, s in zip(policies, states)]`` bit for bit, for social-force
    policies of one config (any crowd sizes, agents, obstacles, steps and groups) in one call
    of the compiled kernel."""
    agent_pos: list[np.ndarray] = []  # the visible agents, as CrowdState.visible_agents
    agent_vel: list[np.ndarray] = []
    agent_count = [0]
    for s in states:
        if s.robot_visible:
            agent_pos.append(s.robot_position[None])
            agent_vel.append(s.robot_velocity[None])
        agent_pos.append(s.extra_agents_positions)
        agent_vel.append(s.extra_agents_velocities)
        agent_count.append(int(s.robot_visible) + len(s.extra_agents_radii))
    points = [_points(p, s.obstacles) for p, s in zip(policies, states)]
    idx = [p.indices for p in policies]
    counts = np.cumsum
    grouped = np.array([s.group_ids.size > 0 for s in states])
    total = sum(s.num_humans for s in states)
    if grouped.all():
        ids = np.concatenate([s.group_ids for s in states]).astype(np.int64, copy=False)
    elif not grouped.any():  # never read
        ids = np.full(total, -1, dtype=np.int64)
    else:
        ids = np.concatenate(
            [s.group_ids if g else np.full(s.num_humans, -1) for s, g in zip(states, grouped)]
        ).astype(np.int64, copy=False)
    out = batch_kernel(
        np.concatenate([s.positions for s in states]),
        np.concatenate([s.velocities for s in states]),
        np.concatenate([s.goals for s in states]),
        np.concatenate([s.v_pref for s in states]),
        np.concatenate([s.radii for s in states]),
        ids,
        grouped,
        counts([0, *(s.num_humans for s in states)], dtype=np.int64),
        np.concatenate(agent_pos).reshape(-1, 2),
        np.concatenate(agent_vel).reshape(-1, 2),
        counts(agent_count, dtype=np.int64),
        np.concatenate(points),
        counts([0, *map(len, points)], dtype=np.int64),
        np.array([s.time_step_s for s in states], dtype=np.float64),
        np.concatenate(idx).astype(np.int64),
        counts([0, *map(len, idx)], dtype=np.int64),
        config_params(policies[0].config),
    )
    bounds = counts([0, *map(len, idx)]).tolist()
    return [out[t0:t1] for t0, t1 in zip(bounds[:-1], bounds[1:])]
