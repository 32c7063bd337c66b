"""The joint states of the lookahead's candidate next states, compiled where that is exact.

SARL's lookahead scores B observations x A candidate actions: the next state of candidate
``(b, a)`` is the robot at ``next_pos[b, a]`` moving at ``vel[b, a]`` (heading
``heading[b, a]``, the rest of its row from observation ``b``) and observation ``b``'s humans
moved on. Its joint state is :func:`socnav_envs.observations.joint_state` of those rows, which
the plain code gets by stacking the B x A robot rows and broadcasting every observation's
humans over its A candidates first. :func:`candidate_joint_states` computes the same float32
array without building those rows:

* the transcendental functions (``arctan2``, ``cos``, ``sin``, ``hypot``) stay NumPy's ufuncs,
  called on arrays of the same values, shape and layout as in ``joint_state`` (contiguous
  (B·A,) and (B·A, N) float64), so they return the same bits whatever SIMD path NumPy takes;
* the subtractions, products and sums around them, the float32 stores and the zeroed padded
  slots are two small ``@njit(cache=True)`` loops (no ``fastmath``: each ``x * c + y * s`` is
  two IEEE products and a sum in float64, never fused, then rounded to float32 as NumPy's
  assignment rounds it).

A test compares it with ``joint_state`` of the stacked rows, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from socnav_envs.observations import JOINT_DIM


@njit(cache=True)
def _offsets(robot, next_pos, humans, dx, dy, hx, hy):
    """Goal and human offsets of each candidate's robot (flat index k = b * A + a)."""
    b_count, a_count = next_pos.shape[0], next_pos.shape[1]
    n = humans.shape[1]
    for b in range(b_count):
        for a in range(a_count):
            k = b * a_count + a
            px = next_pos[b, a, 0]
            py = next_pos[b, a, 1]
            dx[k] = robot[b, 5] - px
            dy[k] = robot[b, 6] - py
            for j in range(n):
                hx[k, j] = humans[b, j, 0] - px
                hy[k, j] = humans[b, j, 1] - py


@njit(cache=True)
def _fill(robot, vel, heading, humans, mask, holonomic, rot, cos, sin, dist, hx, hy, hyp, out):
    """``joint_state``'s 13 columns of every candidate and slot (see the module docstring)."""
    b_count, a_count = heading.shape
    n = humans.shape[1]
    zero = np.float32(0.0)
    for b in range(b_count):
        v_pref = np.float32(robot[b, 7])
        r = robot[b, 4]
        r32 = np.float32(r)
        for a in range(a_count):
            k = b * a_count + a
            c = cos[k]
            s = sin[k]
            vx = vel[b, a, 0]
            vy = vel[b, a, 1]
            d = np.float32(dist[k])
            theta = zero if holonomic else np.float32(heading[b, a] - rot[k])
            along = np.float32(vx * c + vy * s)
            across = np.float32(vy * c - vx * s)
            for j in range(n):
                out[k, j, 0] = d
                out[k, j, 1] = v_pref
                out[k, j, 2] = theta
                out[k, j, 3] = r32
                out[k, j, 4] = along
                out[k, j, 5] = across
                if mask[b, j]:
                    x = hx[k, j]
                    y = hy[k, j]
                    hvx = humans[b, j, 2]
                    hvy = humans[b, j, 3]
                    hr = humans[b, j, 4]
                    out[k, j, 6] = np.float32(x * c + y * s)
                    out[k, j, 7] = np.float32(y * c - x * s)
                    out[k, j, 8] = np.float32(hvx * c + hvy * s)
                    out[k, j, 9] = np.float32(hvy * c - hvx * s)
                    out[k, j, 10] = np.float32(hr)
                    out[k, j, 11] = np.float32(hyp[k, j])
                    out[k, j, 12] = np.float32(r + hr)
                else:
                    for m in range(6, 13):
                        out[k, j, m] = zero


def candidate_joint_states(
    robot: np.ndarray,
    next_pos: np.ndarray,
    vel: np.ndarray,
    heading: np.ndarray,
    humans: np.ndarray,
    mask: np.ndarray,
    holonomic: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """``joint_state`` of every candidate next state, as (B·A, N, 13) float32 and (B·A, N) bool.

    Args:
        robot: (B, 9) float64 observed robot rows (radius, goal and v_pref are kept).
        next_pos: (B, A, 2) float64 the robot's position after each candidate.
        vel: (B, A, 2) float64 its velocity; heading: (B, A) float64 its heading.
        humans: (B, N, 5) float64 the humans' next rows (px, py, vx, vy, radius).
        mask: (B, N) bool, the real humans.
        holonomic: as ``joint_state``'s (θ is 0 for a holonomic robot).

    Returns:
        Exactly ``joint_state({"robot": rows, "humans": h, "mask": m}, holonomic)`` for the
        stacked rows ``rows[b * A + a]`` and each observation's ``humans`` and ``mask``
        repeated over its A candidates.
    """
    b, a = heading.shape
    n = humans.shape[1]
    dx = np.empty(b * a)
    dy = np.empty(b * a)
    hx = np.empty((b * a, n))
    hy = np.empty((b * a, n))
    _offsets(robot, next_pos, humans, dx, dy, hx, hy)
    rot = np.arctan2(dy, dx)
    cos, sin = np.cos(rot), np.sin(rot)
    dist = np.hypot(dx, dy)
    hyp = np.hypot(hx, hy)
    out = np.empty((b * a, n, JOINT_DIM), np.float32)
    _fill(robot, vel, heading, humans, mask, holonomic, rot, cos, sin, dist, hx, hy, hyp, out)
    return out, np.repeat(mask, a, axis=0)


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernels for the lookahead's arrays: C float64
    rows, and the broadcast (stride 0) candidate velocities of a batch of observations."""
    robot = np.zeros((2, 9))
    humans = np.zeros((2, 1, 5))
    mask = np.ones((2, 1), bool)
    vel = np.broadcast_to(np.zeros((1, 2)), (2, 1, 2))
    heading = np.broadcast_to(np.zeros(1), (2, 1))
    for v, h in ((vel, heading), (np.zeros((2, 1, 2)), np.zeros((2, 1)))):
        candidate_joint_states(robot, np.zeros((2, 1, 2)), v, h, humans, mask, True)
