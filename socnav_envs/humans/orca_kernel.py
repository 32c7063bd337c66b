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
"""RVO2's ORCA agent update, compiled with Numba: the ``"numba"`` backend of the ORCA humans.

An exact port of what ``pyrvo``'s ``RVOSimulator.do_step`` computes for one agent: neighbour
selection through RVO2's agent k-d tree (leaves of 10 agents, the tree's agent order kept from
call to call as RVO2 keeps it, so that ties between equal distances resolve as RVO2 resolves them),
the static-obstacle k-d tree (with RVO2's splitting of obstacle edges), the ORCA half-planes of
obstacles and agents, and ``linearProgram1/2/3``. Every operation is written in single precision
in RVO2's order of evaluation (RVO2's ``Vector2`` is ``float``; ``v / s`` is ``v * (1 / s)``,
``normalize(v)`` is ``v / abs(v)``), compiled without ``fastmath`` and with IEEE division
(``error_model="numpy"``), so no operation is fused or reordered.

The shipped ``pyrvo`` wheel (0.4.3, manylinux, GCC 10, generic x86-64) computes in scalar SSE
single precision with no fused multiply-add (its ``libRVO`` holds no ``vfmadd``), and its
``Vector2`` operators are out-of-line calls, so every product and sum is rounded on its own: the
port reproduces it bit for bit (``tests/humans/test_orca_kernel.py``).

This module holds the obstacle processing, built once per obstacle set in Python on
``numpy.float32`` scalars (:func:`build_obstacles`), and the checked entry points
:func:`orca_velocities` (one world) and :func:`orca_velocities_batch` (B worlds in one call);
the compiled code is in :mod:`socnav_envs.humans.orca_jit`. Importing it imports ``numba``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from socnav_envs.humans import orca_jit
from socnav_envs.humans.orca_jit import EPS, F0, F1, NEG_EPS

__all__ = [
    "ObstacleArrays",
    "PackedObstacles",
    "build_obstacles",
    "cached_obstacles",
    "orca_velocities",
    "orca_velocities_batch",
    "pack_obstacles",
]

_F32 = np.float32


@dataclass(frozen=True)
class ObstacleArrays:
    """RVO2's processed obstacles as flat arrays (one row per obstacle vertex, split ones too).

    Attributes:
        vertices: (m, 4) float32: point x, y and the unit direction x, y of the edge to the next
            vertex.
        links: (m, 3) int64: next vertex, previous vertex, 1 if the vertex is convex else 0.
        tree: (t, 3) int64 obstacle k-d tree nodes: vertex, left node, right node (-1: none).
        root: the root node of the tree, -1 when there are no obstacles.
    """

    vertices: np.ndarray
    links: np.ndarray
    tree: np.ndarray
    root: int


def _det(ax, ay, bx, by):
    return ax * by - ay * bx


def _left_of(p1, p2, p3):
    return _det(p1[0] - p3[0], p1[1] - p3[1], p2[0] - p1[0], p2[1] - p1[1])


def build_obstacles(polygons) -> ObstacleArrays:
    """RVO2's ``addObstacle`` for each polygon then ``processObstacles``, in float32.

    Args:
        polygons: sequence of (k, 2) vertex arrays, counter-clockwise (k == 2: a wall segment);
            polygons of fewer than 2 vertices are skipped, as RVO2 skips them.

    Returns:
        The vertex arrays and the obstacle k-d tree, with the vertices RVO2 adds where the tree
        splits an edge.
    """
    points: list[tuple] = []
    directions: list[tuple] = []
    nxt: list[int] = []
    prv: list[int] = []
    convex: list[bool] = []
    with np.errstate(all="ignore"):
        for poly in polygons:
            verts = [(_F32(float(x)), _F32(float(y))) for x, y in np.asarray(poly).tolist()]
            k = len(verts)
            if k < 2:
                continue
            start = len(points)
            for i in range(k):
                me = len(points)
                points.append(verts[i])
                nxt.append(-1)
                prv.append(-1)
                if i != 0:
                    prv[me] = me - 1
                    nxt[me - 1] = me
                if i == k - 1:
                    nxt[me] = start
                    prv[start] = me
                after = verts[0 if i == k - 1 else i + 1]
                dx, dy = after[0] - verts[i][0], after[1] - verts[i][1]
                inv = F1 / np.sqrt(dx * dx + dy * dy)
                directions.append((dx * inv, dy * inv))
                if k == 2:
                    convex.append(True)
                else:
                    before = verts[k - 1 if i == 0 else i - 1]
                    convex.append(bool(_left_of(before, verts[i], after) >= F0))
        tree: list[list[int]] = []

        def build(obstacles: list[int]) -> int:
            if not obstacles:
                return -1
            n = len(obstacles)
            optimal, min_left, min_right = 0, n, n
            for i in range(n):
                left_size = right_size = 0
                i1 = obstacles[i]
                i2 = nxt[i1]
                for j in range(n):
                    if i == j:
                        continue
                    j1 = obstacles[j]
                    j2 = nxt[j1]
                    l1 = _left_of(points[i1], points[i2], points[j1])
                    l2 = _left_of(points[i1], points[i2], points[j2])
                    if l1 >= NEG_EPS and l2 >= NEG_EPS:
                        left_size += 1
                    elif l1 <= EPS and l2 <= EPS:
                        right_size += 1
                    else:
                        left_size += 1
                        right_size += 1
                    key = (max(left_size, right_size), min(left_size, right_size))
                    if key >= (max(min_left, min_right), min(min_left, min_right)):
                        break
                key = (max(left_size, right_size), min(left_size, right_size))
                if key < (max(min_left, min_right), min(min_left, min_right)):
                    min_left, min_right, optimal = left_size, right_size, i
            left: list[int] = []
            right: list[int] = []
            i1 = obstacles[optimal]
            i2 = nxt[i1]
            for j in range(n):
                if j == optimal:
                    continue
                j1 = obstacles[j]
                j2 = nxt[j1]
                l1 = _left_of(points[i1], points[i2], points[j1])
                l2 = _left_of(points[i1], points[i2], points[j2])
                if l1 >= NEG_EPS and l2 >= NEG_EPS:
                    left.append(j1)
                elif l1 <= EPS and l2 <= EPS:
                    right.append(j1)
                else:  # split edge j1 -> j2 where the line of edge i crosses it
                    p_i1, p_i2, p_j1, p_j2 = points[i1], points[i2], points[j1], points[j2]
                    ex, ey = p_i2[0] - p_i1[0], p_i2[1] - p_i1[1]
                    t = _det(ex, ey, p_j1[0] - p_i1[0], p_j1[1] - p_i1[1]) / _det(
                        ex, ey, p_j1[0] - p_j2[0], p_j1[1] - p_j2[1]
                    )
                    split = (
                        p_j1[0] + t * (p_j2[0] - p_j1[0]),
                        p_j1[1] + t * (p_j2[1] - p_j1[1]),
                    )
                    new = len(points)
                    points.append(split)
                    directions.append(directions[j1])
                    nxt.append(j2)
                    prv.append(j1)
                    convex.append(True)
                    nxt[j1] = new
                    prv[j2] = new
                    if l1 > F0:
                        left.append(j1)
                        right.append(new)
                    else:
                        right.append(j1)
                        left.append(new)
            node = len(tree)
            tree.append([i1, -1, -1])
            tree[node][1] = build(left)
            tree[node][2] = build(right)
            return node

        root = build(list(range(len(points)))) if points else -1
    rows = [(*p, *d) for p, d in zip(points, directions)]
    vertices = np.array(rows, dtype=np.float32).reshape(-1, 4)
    links = np.array(list(zip(nxt, prv, map(int, convex))), dtype=np.int64).reshape(-1, 3)
    return ObstacleArrays(vertices, links, np.array(tree, dtype=np.int64).reshape(-1, 3), root)


@dataclass(frozen=True)
class PackedObstacles:
    """The obstacles of B worlds, concatenated (indices stay local to their world).

    Attributes:
        vertices: the worlds' :attr:`ObstacleArrays.vertices`, one after the other.
        links: their :attr:`ObstacleArrays.links`.
        tree: their :attr:`ObstacleArrays.tree`.
        roots: (B,) each world's root.
        vertex_start: (B + 1,) world ``w``'s vertex rows are ``vertex_start[w]:vertex_start[w+1]``.
        node_start: (B + 1,) its tree rows likewise.
    """

    vertices: np.ndarray
    links: np.ndarray
    tree: np.ndarray
    roots: np.ndarray
    vertex_start: np.ndarray
    node_start: np.ndarray


#: :func:`cached_obstacles`' results by their polygons' bytes (a scenario's walls are a few
#: sets at most; the oldest entry goes once there are more than this many).
OBSTACLE_CACHE_SIZE = 64
_OBSTACLE_CACHE: dict[tuple, ObstacleArrays] = {}


def cached_obstacles(polygons) -> ObstacleArrays:
    """:func:`build_obstacles` of ``polygons``, computed once per distinct set of vertices.

    The key is every polygon's float64 vertex bytes and shape in order, so equal walls share one
    :class:`ObstacleArrays` (its arrays are only read by the kernels) and other walls get their
    own; the result is the very object :func:`build_obstacles` returned for the first of them.
    An ORCA crowd builds its obstacles at every reset: the walls of a scenario are the same
    from episode to episode.
    """
    arrays = [np.ascontiguousarray(poly, dtype=np.float64) for poly in polygons]
    key = tuple((a.shape, a.tobytes()) for a in arrays)
    found = _OBSTACLE_CACHE.get(key)
    if found is None:
        found = build_obstacles(arrays)
        if len(_OBSTACLE_CACHE) >= OBSTACLE_CACHE_SIZE:
            del _OBSTACLE_CACHE[next(iter(_OBSTACLE_CACHE))]
        _OBSTACLE_CACHE[key] = found
    return found


def pack_obstacles(worlds) -> PackedObstacles:
    """The obstacles of B worlds (a sequence of :class:`ObstacleArrays`) for
    :func:`orca_velocities_batch`."""
    worlds = list(worlds)
    vertex_start = np.cumsum([0] + [len(w.vertices) for w in worlds], dtype=np.int64)
    node_start = np.cumsum([0] + [len(w.tree) for w in worlds], dtype=np.int64)
    verts = np.concatenate([w.vertices for w in worlds] or [np.zeros((0, 4), np.float32)])
    links = np.concatenate([w.links for w in worlds] or [np.zeros((0, 3), np.int64)])
    tree = np.concatenate([w.tree for w in worlds] or [np.zeros((0, 3), np.int64)])
    roots = np.array([w.root for w in worlds], dtype=np.int64)
    return PackedObstacles(verts, links, tree, roots, vertex_start, node_start)


# ----------------------------------------------------------------------------- checked entries


def _array(name: str, value, dtype, shape: tuple) -> None:
    """``value`` must be a ``dtype`` ndarray of ``shape`` (None: any length)."""
    ok = (
        isinstance(value, np.ndarray)
        and value.dtype == dtype
        and value.ndim == len(shape)
        and all(s is None or s == d for s, d in zip(shape, value.shape))
    )
    if not ok:
        got = type(value).__name__
        if isinstance(value, np.ndarray):
            got = f"{value.dtype} array of shape {value.shape}"
        want = ", ".join("n" if s is None else str(s) for s in shape)
        want = f"({want},)" if len(shape) == 1 else f"({want})"
        raise ValueError(f"{name} must be a {np.dtype(dtype)} array of shape {want}, got {got}")


def _check_common(pos, vel, pref, radii, max_speeds, order, targets, params, max_neighbors):
    n = pos.shape[0] if isinstance(pos, np.ndarray) and pos.ndim == 2 else None
    _array("pos", pos, np.float32, (None, 2))
    for name, value in (("vel", vel), ("pref", pref)):
        _array(name, value, np.float32, (n, 2))
    for name, value in (("radii", radii), ("max_speeds", max_speeds)):
        _array(name, value, np.float32, (n,))
    _array("order", order, np.int64, (n,))
    _array("targets", targets, np.int64, (None,))
    _array("params", params, np.float32, (4,))
    if not (np.all(np.isfinite(params)) and np.all(params > 0)):
        raise ValueError(
            f"params={params.tolist()} (neighbour distance, time horizon, obstacle time horizon, "
            "time step) must be finite and > 0"
        )
    if isinstance(max_neighbors, bool) or not isinstance(max_neighbors, (int, np.integer)):
        raise ValueError(f"max_neighbors={max_neighbors!r} must be an int >= 1")
    if max_neighbors < 1:
        raise ValueError(f"max_neighbors={max_neighbors!r} must be >= 1")


def _check_obstacle_arrays(o) -> None:
    m = len(o.vertices) if isinstance(o.vertices, np.ndarray) else None
    _array("obstacles.vertices", o.vertices, np.float32, (None, 4))
    _array("obstacles.links", o.links, np.int64, (m, 3))
    _array("obstacles.tree", o.tree, np.int64, (None, 3))


def _check_world(name: str, order, targets, n: int, vertices, links, tree, root) -> None:
    if not np.array_equal(np.sort(order), np.arange(n)):
        raise ValueError(f"{name}order must be a permutation of 0..{n - 1}, got {order.tolist()}")
    bad = targets[(targets < 0) | (targets >= n)]
    if bad.size:
        raise ValueError(f"{name}targets {bad.tolist()} out of range for {n} agents")
    m, t = len(vertices), len(tree)
    if links.size and (links[:, :2].min() < 0 or links[:, :2].max() >= m):
        raise ValueError(f"{name}obstacle links point outside the {m} vertices")
    children = tree[:, 1:]
    if tree.size and (tree[:, 0].min() < 0 or tree[:, 0].max() >= m or children.min() < -1
                      or children.max() >= t):  # fmt: skip
        raise ValueError(f"{name}obstacle tree points outside its {m} vertices / {t} nodes")
    if not (-1 <= root < t) or (root == -1) != (t == 0):
        raise ValueError(f"{name}obstacle root {root} is not valid for a tree of {t} nodes")


def orca_velocities(
    pos, vel, pref, radii, max_speeds, order, targets, params, max_neighbors, obstacles
) -> np.ndarray:
    """New velocities of the ``targets`` agents of one world, as RVO2's ``doStep`` computes them.

    Args:
        pos: (n, 2) float32 positions of all agents.
        vel: (n, 2) float32 velocities.
        pref: (n, 2) float32 preferred velocities.
        radii: (n,) float32 radii.
        max_speeds: (n,) float32 speed limits.
        order: (n,) int64 RVO2's k-d tree agent order (``KdTree::agents_``): ``arange(n)`` for a
            new simulator, then the array the previous call left (it is permuted in place).
        targets: (k,) int64 the agents whose new velocity to compute.
        params: (4,) float32 neighbour distance, time horizon, obstacle time horizon, time step.
        max_neighbors: RVO2's ``maxNeighbors`` (>= 1).
        obstacles: :func:`build_obstacles` of the world's obstacles.

    Returns:
        (k, 2) float32 new velocities (NaN where RVO2 gives NaN: agents on the same spot).

    Raises:
        ValueError: an argument of the wrong dtype or shape, an ``order`` that is not a
            permutation, a target out of range, bad ``params`` or ``max_neighbors``.
    """
    _check_common(pos, vel, pref, radii, max_speeds, order, targets, params, max_neighbors)
    o = obstacles
    _check_obstacle_arrays(o)
    _check_world("", order, targets, len(pos), o.vertices, o.links, o.tree, o.root)
    return orca_jit.orca_velocities(
        pos, vel, pref, radii, max_speeds, order, targets, params, int(max_neighbors),
        o.vertices, o.links, o.tree, o.root,
    )  # fmt: skip


def _offsets_message(name: str, start: np.ndarray, total: int, worlds: int) -> str:
    return f"{name}={start.tolist()} must rise from 0 to {total} in {worlds + 1} entries"


def orca_velocities_batch(
    pos, vel, pref, radii, max_speeds, order, agent_start, targets, target_start, params,
    max_neighbors, obstacles: PackedObstacles,
) -> np.ndarray:  # fmt: skip
    """:func:`orca_velocities` for B worlds in one call, each world as its own RVO2 simulator.

    World ``w`` holds the agent rows ``agent_start[w]:agent_start[w + 1]`` of ``pos``, ``vel``,
    ``pref``, ``radii``, ``max_speeds`` and ``order`` (``order`` holds each world's own
    permutation of its agents), the targets ``targets[target_start[w]:target_start[w + 1]]``
    (indices local to the world) and the obstacles of world ``w`` in ``obstacles``
    (:func:`pack_obstacles`). ``params`` and ``max_neighbors`` are shared.

    Returns:
        (len(targets), 2) float32 new velocities, world after world.

    Raises:
        ValueError: as :func:`orca_velocities`, or offsets that do not start at 0, decrease,
            do not end at the array's length, or count another number of worlds.
    """
    _check_common(pos, vel, pref, radii, max_speeds, order, targets, params, max_neighbors)
    o = obstacles
    _check_obstacle_arrays(o)
    starts = {
        "agent_start": (agent_start, len(pos)),
        "target_start": (target_start, len(targets)),
        "obstacles.vertex_start": (o.vertex_start, len(o.vertices)),
        "obstacles.node_start": (o.node_start, len(o.tree)),
    }
    worlds = len(agent_start) - 1 if isinstance(agent_start, np.ndarray) else -1
    for name, (start, total) in starts.items():
        _array(name, start, np.int64, (None,))
        if len(start) != worlds + 1 or start[0] != 0 or start[-1] != total:
            raise ValueError(_offsets_message(name, start, total, worlds))
    _array("obstacles.roots", o.roots, np.int64, (worlds,))
    w = orca_jit.first_invalid_world(
        order, agent_start, targets, target_start, o.links, o.tree, o.roots, o.vertex_start,
        o.node_start,
    )  # fmt: skip
    if w == -2:  # an offset array decreases
        for name, (start, total) in starts.items():
            if np.any(np.diff(start) < 0):
                raise ValueError(_offsets_message(name, start, total, worlds))
    if w >= 0:  # name what is wrong in it
        a0, a1 = agent_start[w], agent_start[w + 1]
        v0, v1 = o.vertex_start[w], o.vertex_start[w + 1]
        n0, n1 = o.node_start[w], o.node_start[w + 1]
        _check_world(
            f"world {w}: ", order[a0:a1], targets[target_start[w] : target_start[w + 1]],
            a1 - a0, o.vertices[v0:v1], o.links[v0:v1], o.tree[n0:n1], o.roots[w],
        )  # fmt: skip
        raise ValueError(f"world {w}: its order, targets or obstacles are inconsistent")
    return orca_jit.orca_velocities_batch(
        pos, vel, pref, radii, max_speeds, order, agent_start, targets, target_start, params,
        int(max_neighbors), o.vertices, o.links, o.tree, o.roots, o.vertex_start, o.node_start,
    )  # fmt: skip
