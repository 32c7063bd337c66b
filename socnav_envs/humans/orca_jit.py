# This file is a port to Python/Numba of the 2-D agent update of the RVO2 Library
# (Agent.cc, KdTree.cc, RVOSimulator.cc, Vector2.cc, version 2.0.3):
#
#   RVO2 Library
#
#   SPDX-FileCopyrightText: 2008 University of North Carolina at Chapel Hill
#   SPDX-License-Identifier: Apache-2.0
#
#   Licensed under the Apache License, Version 2.0 (the "License");
#   you may not use this file except in compliance with the License.
#   You may obtain a copy of the License at
#
#       https://www.apache.org/licenses/LICENSE-2.0
#
#   Unless required by applicable law or agreed to in writing, software
#   distributed under the License is distributed on an "AS IS" BASIS,
#   WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
#   See the License for the specific language governing permissions and
#   limitations under the License.
#
#   The authors may be contacted via:
#
#   Jur van den Berg, Stephen J. Guy, Jamie Snape, Ming C. Lin, Dinesh Manocha
#   Dept. of Computer Science
#   201 S. Columbia St.
#   Frederick P. Brooks, Jr. Computer Science Bldg.
#   Chapel Hill, N.C. 27599-3175
#   United States of America
#
#   <https://gamma.cs.unc.edu/RVO2/>
#
# Changes from the original: the C++ classes became flat arrays; recursion became explicit
# stacks that visit in the same order; only the agents asked for compute a new velocity.
"""The compiled part of :mod:`socnav_envs.humans.orca_kernel`: RVO2's per-step agent update
(agent k-d tree build and query, obstacle tree query, ORCA lines, linear programs 1-3) in
float32, ``@njit(cache=True, error_model="numpy")`` without ``fastmath``.

Not validated here (out-of-range indices are not checked by compiled code): call it through
:func:`socnav_envs.humans.orca_kernel.orca_velocities` and ``orca_velocities_batch``, which check
their arguments, or as the ORCA policy does with arrays it built itself.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_F32 = np.float32
F0 = _F32(0.0)
F1 = _F32(1.0)
HALF = _F32(0.5)
EPS = _F32(0.00001)  # RVO_EPSILON
NEG_EPS = _F32(-0.00001)
INF = _F32(np.inf)
#: RVO_MAX_LEAF_SIZE: the agent k-d tree's largest leaf.
MAX_LEAF_SIZE = 10


@njit(cache=True, error_model="numpy")
def _build_agent_tree(pos, order, nodes, boxes):
    """RVO2's ``buildAgentTree``: nodes (begin, end, left, right), boxes (maxX, maxY, minX,
    minY); ``order`` (RVO2's ``agents_``) is permuted in place as RVO2 permutes it."""
    n = order.shape[0]
    stack = np.empty((2 * n + 2, 3), dtype=np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2] = 0, n, 0
    sp = 1
    while sp > 0:
        sp -= 1
        begin, end, node = stack[sp, 0], stack[sp, 1], stack[sp, 2]
        nodes[node, 0] = begin
        nodes[node, 1] = end
        max_x = min_x = pos[order[begin], 0]
        max_y = min_y = pos[order[begin], 1]
        for i in range(begin + 1, end):
            x = pos[order[i], 0]
            y = pos[order[i], 1]
            max_x = x if max_x < x else max_x
            min_x = x if x < min_x else min_x
            max_y = y if max_y < y else max_y
            min_y = y if y < min_y else min_y
        boxes[node, 0], boxes[node, 1], boxes[node, 2], boxes[node, 3] = max_x, max_y, min_x, min_y
        if end - begin > MAX_LEAF_SIZE:
            vertical = max_x - min_x > max_y - min_y
            axis = 0 if vertical else 1
            split = HALF * ((max_x + min_x) if vertical else (max_y + min_y))
            left = begin
            right = end
            while left < right:
                while left < right and pos[order[left], axis] < split:
                    left += 1
                while right > left and pos[order[right - 1], axis] >= split:
                    right -= 1
                if left < right:
                    tmp = order[left]
                    order[left] = order[right - 1]
                    order[right - 1] = tmp
                    left += 1
                    right -= 1
            if left == begin:
                left += 1
                right += 1
            nodes[node, 2] = node + 1
            nodes[node, 3] = node + 2 * (left - begin)
            stack[sp, 0], stack[sp, 1], stack[sp, 2] = begin, left, node + 1
            stack[sp + 1, 0], stack[sp + 1, 1] = left, end
            stack[sp + 1, 2] = node + 2 * (left - begin)
            sp += 2


@njit(cache=True, error_model="numpy")
def _box_dist_sq(boxes, node, px, py):
    d_min_x = boxes[node, 2] - px
    d_min_x = d_min_x if F0 < d_min_x else F0
    d_max_x = px - boxes[node, 0]
    d_max_x = d_max_x if F0 < d_max_x else F0
    d_min_y = boxes[node, 3] - py
    d_min_y = d_min_y if F0 < d_min_y else F0
    d_max_y = py - boxes[node, 1]
    d_max_y = d_max_y if F0 < d_max_y else F0
    return d_min_x * d_min_x + d_max_x * d_max_x + d_min_y * d_min_y + d_max_y * d_max_y


@njit(cache=True, error_model="numpy")
def _agent_neighbors(
    a, pos, order, nodes, boxes, range_sq, max_neighbors, nb_dist, nb_id, st_node, st_test, st_dist
):  # fmt: skip
    """RVO2's ``computeAgentNeighbors`` + ``insertAgentNeighbor`` for agent ``a``; returns the
    count of neighbours written to ``nb_dist`` / ``nb_id`` (nearest first, RVO2's tie order).
    ``st_*``: scratch of 2 n + 2 stack frames (node, whether to test its distance against the
    range when popped, that distance)."""
    px = pos[a, 0]
    py = pos[a, 1]
    count = 0
    st_node[0] = 0
    st_test[0] = False
    st_dist[0] = F0
    sp = 1
    while sp > 0:
        sp -= 1
        node = st_node[sp]
        if st_test[sp] and not (st_dist[sp] < range_sq):
            continue
        begin = nodes[node, 0]
        end = nodes[node, 1]
        if end - begin <= MAX_LEAF_SIZE:
            for i in range(begin, end):
                j = order[i]
                if j == a:
                    continue
                dx = px - pos[j, 0]
                dy = py - pos[j, 1]
                dist_sq = dx * dx + dy * dy
                if dist_sq < range_sq:
                    if count < max_neighbors:
                        count += 1
                    k = count - 1
                    while k != 0 and dist_sq < nb_dist[k - 1]:
                        nb_dist[k] = nb_dist[k - 1]
                        nb_id[k] = nb_id[k - 1]
                        k -= 1
                    nb_dist[k] = dist_sq
                    nb_id[k] = j
                    if count == max_neighbors:
                        range_sq = nb_dist[count - 1]
        else:
            left = nodes[node, 2]
            right = nodes[node, 3]
            d_left = _box_dist_sq(boxes, left, px, py)
            d_right = _box_dist_sq(boxes, right, px, py)
            if d_left < d_right:
                if d_left < range_sq:
                    st_node[sp], st_test[sp], st_dist[sp] = right, True, d_right
                    st_node[sp + 1], st_test[sp + 1], st_dist[sp + 1] = left, False, F0
                    sp += 2
            elif d_right < range_sq:
                st_node[sp], st_test[sp], st_dist[sp] = left, True, d_left
                st_node[sp + 1], st_test[sp + 1], st_dist[sp + 1] = right, False, F0
                sp += 2
    return count


@njit(cache=True, error_model="numpy")
def _obstacle_neighbors(
    px, py, range_sq, verts, links, tree, root, ob_dist, ob_id, st_node, st_phase, st_left_of
):  # fmt: skip
    """RVO2's ``computeObstacleNeighbors`` + ``insertObstacleNeighbor``; returns the count.
    ``st_*``: scratch of t + 1 stack frames (node, phase, the agent's side of its line)."""
    count = 0
    if root < 0:
        return count
    st_node[0] = root
    st_phase[0] = 0
    sp = 1
    while sp > 0:
        top = sp - 1
        node = st_node[top]
        o1 = tree[node, 0]
        o2 = links[o1, 0]
        if st_phase[top] == 0:
            # leftOf(obstacle1, obstacle2, agent) = det(p1 - agent, p2 - p1)
            ax = verts[o1, 0] - px
            ay = verts[o1, 1] - py
            ex = verts[o2, 0] - verts[o1, 0]
            ey = verts[o2, 1] - verts[o1, 1]
            left_of = ax * ey - ay * ex
            st_left_of[top] = left_of
            st_phase[top] = 1
            child = tree[node, 1] if left_of >= F0 else tree[node, 2]
            if child >= 0:
                st_node[sp] = child
                st_phase[sp] = 0
                sp += 1
            continue
        left_of = st_left_of[top]
        sp -= 1  # this node is done after its far side is queued
        ex = verts[o2, 0] - verts[o1, 0]
        ey = verts[o2, 1] - verts[o1, 1]
        dist_sq_line = left_of * left_of / (ex * ex + ey * ey)
        if dist_sq_line < range_sq:
            if left_of < F0:
                # insertObstacleNeighbor(o1)
                qx = px - verts[o1, 0]
                qy = py - verts[o1, 1]
                r = (qx * ex + qy * ey) / (ex * ex + ey * ey)
                if r < F0:
                    dist_sq = qx * qx + qy * qy
                elif r > F1:
                    dx = px - verts[o2, 0]
                    dy = py - verts[o2, 1]
                    dist_sq = dx * dx + dy * dy
                else:
                    dx = px - (verts[o1, 0] + r * ex)
                    dy = py - (verts[o1, 1] + r * ey)
                    dist_sq = dx * dx + dy * dy
                if dist_sq < range_sq:
                    count += 1
                    k = count - 1
                    while k != 0 and dist_sq < ob_dist[k - 1]:
                        ob_dist[k] = ob_dist[k - 1]
                        ob_id[k] = ob_id[k - 1]
                        k -= 1
                    ob_dist[k] = dist_sq
                    ob_id[k] = o1
            child = tree[node, 2] if left_of >= F0 else tree[node, 1]
            if child >= 0:
                st_node[sp] = child
                st_phase[sp] = 0
                sp += 1
    return count


@njit(cache=True, error_model="numpy")
def _lp1(ld, lp, line_no, radius, opt_x, opt_y, direction_opt):
    """linearProgram1; returns (success, result x, result y)."""
    dx = ld[line_no, 0]
    dy = ld[line_no, 1]
    ptx = lp[line_no, 0]
    pty = lp[line_no, 1]
    dot = ptx * dx + pty * dy
    disc = dot * dot + radius * radius - (ptx * ptx + pty * pty)
    if disc < F0:
        return False, F0, F0
    sqrt_disc = np.sqrt(disc)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc
    for i in range(line_no):
        denominator = dx * ld[i, 1] - dy * ld[i, 0]
        wx = ptx - lp[i, 0]
        wy = pty - lp[i, 1]
        numerator = ld[i, 0] * wy - ld[i, 1] * wx
        if abs(denominator) <= EPS:
            if numerator < F0:
                return False, F0, F0
            continue
        t = numerator / denominator
        if denominator >= F0:
            t_right = t if t < t_right else t_right
        else:
            t_left = t if t_left < t else t_left
        if t_left > t_right:
            return False, F0, F0
    if direction_opt:
        if opt_x * dx + opt_y * dy > F0:
            return True, ptx + t_right * dx, pty + t_right * dy
        return True, ptx + t_left * dx, pty + t_left * dy
    t = dx * (opt_x - ptx) + dy * (opt_y - pty)
    if t < t_left:
        return True, ptx + t_left * dx, pty + t_left * dy
    if t > t_right:
        return True, ptx + t_right * dx, pty + t_right * dy
    return True, ptx + t * dx, pty + t * dy


@njit(cache=True, error_model="numpy")
def _lp2(ld, lp, num_lines, radius, opt_x, opt_y, direction_opt):
    """linearProgram2; returns (line it failed on or num_lines, result x, result y)."""
    if direction_opt:
        rx = opt_x * radius
        ry = opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        inv = F1 / np.sqrt(opt_x * opt_x + opt_y * opt_y)
        rx = opt_x * inv * radius
        ry = opt_y * inv * radius
    else:
        rx = opt_x
        ry = opt_y
    for i in range(num_lines):
        if ld[i, 0] * (lp[i, 1] - ry) - ld[i, 1] * (lp[i, 0] - rx) > F0:
            ok, nx, ny = _lp1(ld, lp, i, radius, opt_x, opt_y, direction_opt)
            if not ok:
                return i, rx, ry
            rx = nx
            ry = ny
    return num_lines, rx, ry


@njit(cache=True, error_model="numpy")
def _lp3(ld, lp, num_lines, num_obst_lines, begin_line, radius, rx, ry, pd, pp):
    """linearProgram3 (``pd`` / ``pp``: scratch for the projected lines); returns the result."""
    distance = F0
    for i in range(begin_line, num_lines):
        dix = ld[i, 0]
        diy = ld[i, 1]
        if dix * (lp[i, 1] - ry) - diy * (lp[i, 0] - rx) > distance:
            m = num_obst_lines
            for k in range(num_obst_lines):
                pd[k, 0] = ld[k, 0]
                pd[k, 1] = ld[k, 1]
                pp[k, 0] = lp[k, 0]
                pp[k, 1] = lp[k, 1]
            for j in range(num_obst_lines, i):
                djx = ld[j, 0]
                djy = ld[j, 1]
                determinant = dix * djy - diy * djx
                if abs(determinant) <= EPS:
                    if dix * djx + diy * djy > F0:
                        continue
                    ptx = HALF * (lp[i, 0] + lp[j, 0])
                    pty = HALF * (lp[i, 1] + lp[j, 1])
                else:
                    wx = lp[i, 0] - lp[j, 0]
                    wy = lp[i, 1] - lp[j, 1]
                    s = (djx * wy - djy * wx) / determinant
                    ptx = lp[i, 0] + s * dix
                    pty = lp[i, 1] + s * diy
                ux = djx - dix
                uy = djy - diy
                inv = F1 / np.sqrt(ux * ux + uy * uy)
                pd[m, 0] = ux * inv
                pd[m, 1] = uy * inv
                pp[m, 0] = ptx
                pp[m, 1] = pty
                m += 1
            fail, nx, ny = _lp2(pd, pp, m, radius, -diy, dix, True)
            if fail >= m:
                rx = nx
                ry = ny
            distance = dix * (lp[i, 1] - ry) - diy * (lp[i, 0] - rx)
    return rx, ry


@njit(cache=True, error_model="numpy")
def _obstacle_lines(a, pos, vel, radius, inv_tho, verts, links, ob_id, n_ob, ld, lp):
    """The ORCA lines of agent ``a``'s obstacle neighbours; returns their count."""
    px = pos[a, 0]
    py = pos[a, 1]
    vx = vel[a, 0]
    vy = vel[a, 1]
    n_lines = 0
    for q in range(n_ob):
        o1 = ob_id[q]
        o2 = links[o1, 0]
        r1x = verts[o1, 0] - px
        r1y = verts[o1, 1] - py
        r2x = verts[o2, 0] - px
        r2y = verts[o2, 1] - py
        covered = False
        for j in range(n_lines):
            ax = inv_tho * r1x - lp[j, 0]
            ay = inv_tho * r1y - lp[j, 1]
            bx = inv_tho * r2x - lp[j, 0]
            by = inv_tho * r2y - lp[j, 1]
            if (ax * ld[j, 1] - ay * ld[j, 0]) - inv_tho * radius >= NEG_EPS and (
                bx * ld[j, 1] - by * ld[j, 0]
            ) - inv_tho * radius >= NEG_EPS:
                covered = True
                break
        if covered:
            continue
        dist_sq1 = r1x * r1x + r1y * r1y
        dist_sq2 = r2x * r2x + r2y * r2y
        radius_sq = radius * radius
        ovx = verts[o2, 0] - verts[o1, 0]
        ovy = verts[o2, 1] - verts[o1, 1]
        s = ((-r1x) * ovx + (-r1y) * ovy) / (ovx * ovx + ovy * ovy)
        qx = -r1x - s * ovx
        qy = -r1y - s * ovy
        dist_sq_line = qx * qx + qy * qy
        if s < F0 and dist_sq1 <= radius_sq:
            if links[o1, 2] != 0:
                ux = -r1y
                uy = r1x
                inv = F1 / np.sqrt(ux * ux + uy * uy)
                ld[n_lines, 0] = ux * inv
                ld[n_lines, 1] = uy * inv
                lp[n_lines, 0] = F0
                lp[n_lines, 1] = F0
                n_lines += 1
            continue
        if s > F1 and dist_sq2 <= radius_sq:
            if links[o2, 2] != 0 and r2x * verts[o2, 3] - r2y * verts[o2, 2] >= F0:
                ux = -r2y
                uy = r2x
                inv = F1 / np.sqrt(ux * ux + uy * uy)
                ld[n_lines, 0] = ux * inv
                ld[n_lines, 1] = uy * inv
                lp[n_lines, 0] = F0
                lp[n_lines, 1] = F0
                n_lines += 1
            continue
        if s >= F0 and s <= F1 and dist_sq_line <= radius_sq:
            ld[n_lines, 0] = -verts[o1, 2]
            ld[n_lines, 1] = -verts[o1, 3]
            lp[n_lines, 0] = F0
            lp[n_lines, 1] = F0
            n_lines += 1
            continue
        if s < F0 and dist_sq_line <= radius_sq:
            if links[o1, 2] == 0:
                continue
            o2 = o1
            leg1 = np.sqrt(dist_sq1 - radius_sq)
            inv = F1 / dist_sq1
            llx = (r1x * leg1 - r1y * radius) * inv
            lly = (r1x * radius + r1y * leg1) * inv
            rlx = (r1x * leg1 + r1y * radius) * inv
            rly = ((-r1x) * radius + r1y * leg1) * inv
        elif s > F1 and dist_sq_line <= radius_sq:
            if links[o2, 2] == 0:
                continue
            o1 = o2
            leg2 = np.sqrt(dist_sq2 - radius_sq)
            inv = F1 / dist_sq2
            llx = (r2x * leg2 - r2y * radius) * inv
            lly = (r2x * radius + r2y * leg2) * inv
            rlx = (r2x * leg2 + r2y * radius) * inv
            rly = ((-r2x) * radius + r2y * leg2) * inv
        else:
            if links[o1, 2] != 0:
                leg1 = np.sqrt(dist_sq1 - radius_sq)
                inv = F1 / dist_sq1
                llx = (r1x * leg1 - r1y * radius) * inv
                lly = (r1x * radius + r1y * leg1) * inv
            else:
                llx = -verts[o1, 2]
                lly = -verts[o1, 3]
            if links[o2, 2] != 0:
                leg2 = np.sqrt(dist_sq2 - radius_sq)
                inv = F1 / dist_sq2
                rlx = (r2x * leg2 + r2y * radius) * inv
                rly = ((-r2x) * radius + r2y * leg2) * inv
            else:
                rlx = verts[o1, 2]
                rly = verts[o1, 3]
        left_neighbor = links[o1, 1]
        left_foreign = False
        right_foreign = False
        nlx = -verts[left_neighbor, 2]
        nly = -verts[left_neighbor, 3]
        if links[o1, 2] != 0 and llx * nly - lly * nlx >= F0:
            llx = nlx
            lly = nly
            left_foreign = True
        if links[o2, 2] != 0 and rlx * verts[o2, 3] - rly * verts[o2, 2] <= F0:
            rlx = verts[o2, 2]
            rly = verts[o2, 3]
            right_foreign = True
        lcx = inv_tho * (verts[o1, 0] - px)
        lcy = inv_tho * (verts[o1, 1] - py)
        rcx = inv_tho * (verts[o2, 0] - px)
        rcy = inv_tho * (verts[o2, 1] - py)
        cvx = rcx - lcx
        cvy = rcy - lcy
        same = o1 == o2
        if same:
            t = HALF
        else:
            t = ((vx - lcx) * cvx + (vy - lcy) * cvy) / (cvx * cvx + cvy * cvy)
        t_left = (vx - lcx) * llx + (vy - lcy) * lly
        t_right = (vx - rcx) * rlx + (vy - rcy) * rly
        scale = radius * inv_tho
        if (t < F0 and t_left < F0) or (same and t_left < F0 and t_right < F0):
            wx = vx - lcx
            wy = vy - lcy
            inv = F1 / np.sqrt(wx * wx + wy * wy)
            ux = wx * inv
            uy = wy * inv
            ld[n_lines, 0] = uy
            ld[n_lines, 1] = -ux
            lp[n_lines, 0] = lcx + scale * ux
            lp[n_lines, 1] = lcy + scale * uy
            n_lines += 1
            continue
        if t > F1 and t_right < F0:
            wx = vx - rcx
            wy = vy - rcy
            inv = F1 / np.sqrt(wx * wx + wy * wy)
            ux = wx * inv
            uy = wy * inv
            ld[n_lines, 0] = uy
            ld[n_lines, 1] = -ux
            lp[n_lines, 0] = rcx + scale * ux
            lp[n_lines, 1] = rcy + scale * uy
            n_lines += 1
            continue
        if t < F0 or t > F1 or same:
            dist_sq_cutoff = INF
        else:
            wx = vx - (lcx + t * cvx)
            wy = vy - (lcy + t * cvy)
            dist_sq_cutoff = wx * wx + wy * wy
        if t_left < F0:
            dist_sq_left = INF
        else:
            wx = vx - (lcx + t_left * llx)
            wy = vy - (lcy + t_left * lly)
            dist_sq_left = wx * wx + wy * wy
        if t_right < F0:
            dist_sq_right = INF
        else:
            wx = vx - (rcx + t_right * rlx)
            wy = vy - (rcy + t_right * rly)
            dist_sq_right = wx * wx + wy * wy
        if dist_sq_cutoff <= dist_sq_left and dist_sq_cutoff <= dist_sq_right:
            dx = -verts[o1, 2]
            dy = -verts[o1, 3]
            ld[n_lines, 0] = dx
            ld[n_lines, 1] = dy
            lp[n_lines, 0] = lcx + scale * (-dy)
            lp[n_lines, 1] = lcy + scale * dx
            n_lines += 1
            continue
        if dist_sq_left <= dist_sq_right:
            if left_foreign:
                continue
            ld[n_lines, 0] = llx
            ld[n_lines, 1] = lly
            lp[n_lines, 0] = lcx + scale * (-lly)
            lp[n_lines, 1] = lcy + scale * llx
            n_lines += 1
            continue
        if right_foreign:
            continue
        dx = -rlx
        dy = -rly
        ld[n_lines, 0] = dx
        ld[n_lines, 1] = dy
        lp[n_lines, 0] = rcx + scale * (-dy)
        lp[n_lines, 1] = rcy + scale * dx
        n_lines += 1
    return n_lines


@njit(cache=True, error_model="numpy")
def _agent_lines(a, pos, vel, radii, inv_th, time_step, nb_id, n_nb, ld, lp, n_lines):
    """Appends the ORCA lines of agent ``a``'s agent neighbours; returns the new line count."""
    px = pos[a, 0]
    py = pos[a, 1]
    vx = vel[a, 0]
    vy = vel[a, 1]
    for q in range(n_nb):
        b = nb_id[q]
        rpx = pos[b, 0] - px
        rpy = pos[b, 1] - py
        rvx = vx - vel[b, 0]
        rvy = vy - vel[b, 1]
        dist_sq = rpx * rpx + rpy * rpy
        combined = radii[a] + radii[b]
        combined_sq = combined * combined
        if dist_sq > combined_sq:
            wx = rvx - inv_th * rpx
            wy = rvy - inv_th * rpy
            w_len_sq = wx * wx + wy * wy
            dot = wx * rpx + wy * rpy
            if dot < F0 and dot * dot > combined_sq * w_len_sq:
                w_len = np.sqrt(w_len_sq)
                inv = F1 / w_len
                ux = wx * inv
                uy = wy * inv
                dx = uy
                dy = -ux
                k = combined * inv_th - w_len
                ux_ = k * ux
                uy_ = k * uy
            else:
                leg = np.sqrt(dist_sq - combined_sq)
                inv = F1 / dist_sq
                if rpx * wy - rpy * wx > F0:
                    dx = (rpx * leg - rpy * combined) * inv
                    dy = (rpx * combined + rpy * leg) * inv
                else:
                    dx = -(rpx * leg + rpy * combined) * inv
                    dy = -((-rpx) * combined + rpy * leg) * inv
                proj = rvx * dx + rvy * dy
                ux_ = proj * dx - rvx
                uy_ = proj * dy - rvy
        else:
            inv_ts = F1 / time_step
            wx = rvx - inv_ts * rpx
            wy = rvy - inv_ts * rpy
            w_len = np.sqrt(wx * wx + wy * wy)
            inv = F1 / w_len
            ux = wx * inv
            uy = wy * inv
            dx = uy
            dy = -ux
            k = combined * inv_ts - w_len
            ux_ = k * ux
            uy_ = k * uy
        ld[n_lines, 0] = dx
        ld[n_lines, 1] = dy
        lp[n_lines, 0] = vx + HALF * ux_
        lp[n_lines, 1] = vy + HALF * uy_
        n_lines += 1
    return n_lines


@njit(cache=True, error_model="numpy")
def orca_velocities(
    pos, vel, pref, radii, max_speeds, order, targets, params, max_neighbors, verts, links, tree,
    root,
):  # fmt: skip
    """:func:`socnav_envs.humans.orca_kernel.orca_velocities` unchecked, the obstacles as the
    arrays of an :class:`~socnav_envs.humans.orca_kernel.ObstacleArrays`."""
    out = np.empty((targets.shape[0], 2), dtype=np.float32)
    _world_velocities(
        pos, vel, pref, radii, max_speeds, order, targets, params, max_neighbors, verts, links,
        tree, root, out,
    )  # fmt: skip
    return out


@njit(cache=True, error_model="numpy")
def _max_nan(a, b):
    """``np.maximum`` of two float64: NaN wins."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a > b else b


@njit(cache=True, error_model="numpy")
def _min_nan(a, b):
    """``np.minimum`` of two float64: NaN wins."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a < b else b


@njit(cache=True, error_model="numpy")
def goal_velocity(px, py, gx, gy, v_pref, inv_dt):
    """:func:`socnav_envs.humans.simple.goal_velocity` of one human, the same float64
    operations in the same order: ``delta = goal - position``, ``scale = min(v_pref /
    max(hypot(delta), 1e-300), inv_dt)`` (NaN propagating as NumPy's ``maximum`` /
    ``minimum``), ``delta * scale``. ``math.hypot`` is the C library's ``hypot``, which NumPy's
    ``np.hypot`` calls too (``tests/humans/test_orca_fused.py`` compares them on 4 million
    pairs); so the result is the NumPy function's bytes. Returns (vx, vy)."""
    dx = gx - px
    dy = gy - py
    scale = _min_nan(v_pref / _max_nan(math.hypot(dx, dy), 1e-300), inv_dt)
    return dx * scale, dy * scale


@njit(cache=True, error_model="numpy")
def goal_velocities(positions, goals, v_pref, dt):
    """:func:`goal_velocity` of every row: (n, 2) float64 (the NumPy function's bytes)."""
    n = positions.shape[0]
    out = np.empty((n, 2), dtype=np.float64)
    inv_dt = 1.0 / dt
    for i in range(n):
        out[i, 0], out[i, 1] = goal_velocity(
            positions[i, 0], positions[i, 1], goals[i, 0], goals[i, 1], v_pref[i], inv_dt
        )
    return out


@njit(cache=True, error_model="numpy")
def crowd_velocities_batch(
    positions, velocities, goals, v_pref, agent_pos, agent_vel, human_rows, agent_rows, dt,
    worlds, driven, human_start, radii, max_speeds, order, agent_start, targets, target_start,
    params, max_neighbors, verts, links, tree, roots, vertex_start, node_start,
):  # fmt: skip
    """The ORCA step of some crowds of a pack from their crowd states' float64 arrays, in one
    call: what the ORCA policy computed with ``goal_velocity``, the float32 rounding and
    :func:`orca_velocities_batch` one after the other (the same bytes), unchecked.

    The pack (every array from ``driven`` on) holds W worlds' constant arrays as
    :func:`orca_velocities_batch` takes them: world ``w``'s RVO2 agents are the rows
    ``agent_start[w]:agent_start[w + 1]`` of ``radii``, ``max_speeds`` and ``order`` (its humans
    first, then its other visible agents), its humans the rows ``human_start[w]:human_start[w +
    1]`` of ``driven`` (whether the ORCA policy drives the human: its preferred velocity is then
    its goal velocity, :func:`goal_velocity` with step ``dt``, else its velocity); targets,
    parameters and obstacles as there. ``worlds`` (S,) names the worlds to step, in the order
    of the moving arrays: ``goals`` and ``v_pref`` hold their humans one world after the other;
    the humans of stepped world ``s`` are the rows from ``human_rows[s]`` on of ``positions`` /
    ``velocities``, its other agents (whose preferred velocity is their velocity) the rows from
    ``agent_rows[s]`` on of ``agent_pos`` / ``agent_vel`` (the crowd states' arrays one after the
    other, or every world's bodies, robots first, passed as both: no gather in Python).

    Returns:
        ((sum of the stepped worlds' targets, 2) float64 new velocities, world after world in
        the order of ``worlds``; whether all are finite).
    """
    k = 0
    cap = 0
    for s in range(worlds.shape[0]):
        w = worlds[s]
        k += target_start[w + 1] - target_start[w]
        cap = max(cap, agent_start[w + 1] - agent_start[w])
    pos = np.empty((cap, 2), dtype=np.float32)
    vel = np.empty((cap, 2), dtype=np.float32)
    pv = np.empty((cap, 2), dtype=np.float32)
    out = np.empty((k, 2), dtype=np.float32)
    inv_dt = 1.0 / dt
    h = 0  # the stepped world's first row in the goals and speeds, and in the results
    q = 0
    for s in range(worlds.shape[0]):
        w = worlds[s]
        a0, a1 = agent_start[w], agent_start[w + 1]
        d0 = human_start[w]
        n = human_start[w + 1] - d0
        p0 = human_rows[s]
        for i in range(n):
            px, py = positions[p0 + i, 0], positions[p0 + i, 1]
            vx, vy = velocities[p0 + i, 0], velocities[p0 + i, 1]
            pos[i, 0], pos[i, 1] = np.float32(px), np.float32(py)
            vel[i, 0], vel[i, 1] = np.float32(vx), np.float32(vy)
            if driven[d0 + i]:
                vx, vy = goal_velocity(
                    px, py, goals[h + i, 0], goals[h + i, 1], v_pref[h + i], inv_dt
                )
            pv[i, 0], pv[i, 1] = np.float32(vx), np.float32(vy)
        h += n
        j = agent_rows[s]
        for r in range(n, a1 - a0):
            pos[r, 0], pos[r, 1] = np.float32(agent_pos[j, 0]), np.float32(agent_pos[j, 1])
            vel[r, 0], vel[r, 1] = np.float32(agent_vel[j, 0]), np.float32(agent_vel[j, 1])
            pv[r, 0], pv[r, 1] = vel[r, 0], vel[r, 1]
            j += 1
        t0, t1 = target_start[w], target_start[w + 1]
        m = a1 - a0
        _world_velocities(
            pos[:m], vel[:m], pv[:m], radii[a0:a1], max_speeds[a0:a1], order[a0:a1],
            targets[t0:t1], params, max_neighbors, verts[vertex_start[w] : vertex_start[w + 1]],
            links[vertex_start[w] : vertex_start[w + 1]],
            tree[node_start[w] : node_start[w + 1]], roots[w], out[q : q + t1 - t0],
        )  # fmt: skip
        q += t1 - t0
    result = np.empty((k, 2), dtype=np.float64)
    finite = True
    for q in range(k):
        x = np.float64(out[q, 0])
        y = np.float64(out[q, 1])
        result[q, 0] = x
        result[q, 1] = y
        if not (math.isfinite(x) and math.isfinite(y)):
            finite = False
    return result, finite


@njit(cache=True, error_model="numpy")
def orca_velocities_batch(
    pos, vel, pref, radii, max_speeds, order, agent_start, targets, target_start, params,
    max_neighbors, verts, links, tree, roots, vertex_start, node_start,
):  # fmt: skip
    """:func:`socnav_envs.humans.orca_kernel.orca_velocities_batch` unchecked, the obstacles as
    the arrays of a :class:`~socnav_envs.humans.orca_kernel.PackedObstacles`."""
    out = np.empty((targets.shape[0], 2), dtype=np.float32)
    for w in range(agent_start.shape[0] - 1):
        a0, a1 = agent_start[w], agent_start[w + 1]
        t0, t1 = target_start[w], target_start[w + 1]
        v0, v1 = vertex_start[w], vertex_start[w + 1]
        n0, n1 = node_start[w], node_start[w + 1]
        _world_velocities(
            pos[a0:a1], vel[a0:a1], pref[a0:a1], radii[a0:a1], max_speeds[a0:a1],
            order[a0:a1], targets[t0:t1], params, max_neighbors, verts[v0:v1], links[v0:v1],
            tree[n0:n1], roots[w], out[t0:t1],
        )  # fmt: skip
    return out


@njit(cache=True, error_model="numpy")
def _world_velocities(
    pos, vel, pref, radii, max_speeds, order, targets, params, max_neighbors, verts, links, tree,
    root, out,
):  # fmt: skip
    """The body of :func:`orca_velocities`, writing into ``out``."""
    n = pos.shape[0]
    k = targets.shape[0]
    if n == 0:
        return
    nodes = np.zeros((2 * n - 1, 4), dtype=np.int64)
    boxes = np.zeros((2 * n - 1, 4), dtype=np.float32)
    _build_agent_tree(pos, order, nodes, boxes)
    neighbor_dist = params[0]
    inv_th = F1 / params[1]
    inv_tho = F1 / params[2]
    time_step = params[3]
    m = verts.shape[0]
    nb_dist = np.empty(max_neighbors, dtype=np.float32)
    nb_id = np.empty(max_neighbors, dtype=np.int64)
    ob_dist = np.empty(max(m, 1), dtype=np.float32)
    ob_id = np.empty(max(m, 1), dtype=np.int64)
    cap = m + max_neighbors
    ld = np.empty((cap, 2), dtype=np.float32)
    lp = np.empty((cap, 2), dtype=np.float32)
    pd = np.empty((cap, 2), dtype=np.float32)
    pp = np.empty((cap, 2), dtype=np.float32)
    st_node = np.empty(2 * n + 2, dtype=np.int64)
    st_test = np.empty(2 * n + 2, dtype=np.bool_)
    st_dist = np.empty(2 * n + 2, dtype=np.float32)
    t = tree.shape[0]
    ost_node = np.empty(t + 1, dtype=np.int64)
    ost_phase = np.empty(t + 1, dtype=np.int64)
    ost_left_of = np.empty(t + 1, dtype=np.float32)
    for q in range(k):
        a = targets[q]
        radius = radii[a]
        max_speed = max_speeds[a]
        reach = params[2] * max_speed + radius
        n_ob = _obstacle_neighbors(
            pos[a, 0], pos[a, 1], reach * reach, verts, links, tree, root, ob_dist, ob_id,
            ost_node, ost_phase, ost_left_of,
        )  # fmt: skip
        n_nb = _agent_neighbors(
            a, pos, order, nodes, boxes, neighbor_dist * neighbor_dist, max_neighbors,
            nb_dist, nb_id, st_node, st_test, st_dist,
        )  # fmt: skip
        n_obst_lines = _obstacle_lines(a, pos, vel, radius, inv_tho, verts, links, ob_id, n_ob,
                                       ld, lp)  # fmt: skip
        n_lines = _agent_lines(a, pos, vel, radii, inv_th, time_step, nb_id, n_nb, ld, lp,
                               n_obst_lines)  # fmt: skip
        fail, rx, ry = _lp2(ld, lp, n_lines, max_speed, pref[a, 0], pref[a, 1], False)
        if fail < n_lines:
            rx, ry = _lp3(ld, lp, n_lines, n_obst_lines, fail, max_speed, rx, ry, pd, pp)
        out[q, 0] = rx
        out[q, 1] = ry


@njit(cache=True, error_model="numpy")
def first_invalid_world(order, agent_start, targets, target_start, links, tree, roots,
                        vertex_start, node_start):  # fmt: skip
    """The first world whose ``order`` is not a permutation of its agents, whose targets, links
    or tree point outside it, or whose root is invalid; -1 if every world is consistent, -2 if
    an offset array decreases (their first and last entries already checked)."""
    for start in (agent_start, target_start, vertex_start, node_start):
        for w in range(start.shape[0] - 1):
            if start[w + 1] < start[w]:
                return -2
    seen = np.zeros(order.shape[0], dtype=np.bool_)
    for w in range(agent_start.shape[0] - 1):
        a0, a1 = agent_start[w], agent_start[w + 1]
        n = a1 - a0
        for i in range(a0, a1):
            o = order[i]
            if o < 0 or o >= n or seen[a0 + o]:
                return w
            seen[a0 + o] = True
        for i in range(target_start[w], target_start[w + 1]):
            if targets[i] < 0 or targets[i] >= n:
                return w
        v0, v1 = vertex_start[w], vertex_start[w + 1]
        m = v1 - v0
        for i in range(v0, v1):
            if links[i, 0] < 0 or links[i, 0] >= m or links[i, 1] < 0 or links[i, 1] >= m:
                return w
        n0, n1 = node_start[w], node_start[w + 1]
        t = n1 - n0
        for i in range(n0, n1):
            if tree[i, 0] < 0 or tree[i, 0] >= m:
                return w
            for c in (1, 2):
                if tree[i, c] < -1 or tree[i, c] >= t:
                    return w
        root = roots[w]
        if root < -1 or root >= t or (root == -1) != (t == 0):
            return w
    return -1
