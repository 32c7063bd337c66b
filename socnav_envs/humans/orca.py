"""ORCA humans through ``pyrvo`` (RVO2).

ONE ``RVOSimulator`` per episode holds every human (whatever policy drives it, so ORCA humans
avoid all of them), the robot when it is visible, and any extra visible agents, plus the static
obstacles. Each step the simulator's agent positions and velocities are overwritten from the
world state, so its result depends on the state alone (no drift from pymunk contacts, and a pure
function as the :class:`HumanPolicy` contract requires). CrowdNav instead builds a new simulator
per human per step, which makes a step cost quadratic in the crowd size.

With ``OrcaConfig(backend="numba")`` (the default) no simulator is built: the same update runs
in :mod:`socnav_envs.humans.orca_kernel` (RVO2 ported to Numba, bit-identical to ``pyrvo``), on
the same state, with RVO2's k-d tree agent order carried from step to step as the simulator
carries it, and :meth:`OrcaPolicy.batch` computes the crowds of many episodes (the native vector
env's worlds) in one compiled call. ``numba`` is imported only then; ``backend="pyrvo"`` (the
reference) builds an RVO2 simulator as described above.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import pyrvo

from socnav_envs.core.config import OrcaConfig
from socnav_envs.humans.base import CrowdArrays, CrowdState, HumanPolicy, stack_visible_agents
from socnav_envs.humans.simple import goal_velocity

#: Added to each agent's radius, as in CrowdNav, so ORCA keeps a sliver of clearance.
RADIUS_PAD_M = 0.01


class OrcaPolicy(HumanPolicy):
    """Optimal Reciprocal Collision Avoidance (van den Berg et al., 2011) for humans.

    Args:
        config: ORCA parameters (CrowdNav defaults).
    """

    name = "orca"

    def __init__(self, config: OrcaConfig | None = None) -> None:
        self.config = config or OrcaConfig()
        self.sim: pyrvo.RVOSimulator | _KernelSim | None = None

    def reset(self, state: CrowdState, indices: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(state, indices, rng)
        self.sim = self._build(state)

    def _build(self, state: CrowdState) -> pyrvo.RVOSimulator | _KernelSim:
        cfg = self.config
        if cfg.backend == "numba":
            sim = _KernelSim(cfg, state, self.indices)
            self._num_agents = sim.num_agents
            return sim
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(state.time_step_s)
        sim.set_agent_defaults(
            cfg.neighbor_dist_m,
            cfg.max_neighbors,
            cfg.time_horizon_s,
            cfg.time_horizon_obst_s,
            0.3,
            1.0,
        )
        for p, r, v in zip(state.positions, state.radii, state.v_pref):
            self._add(sim, p, r, v)
        agent_pos, _, agent_radii = state.visible_agents()
        for p, r in zip(agent_pos, agent_radii):
            # Robots' max speed only bounds ORCA's (ignored) robot velocity.
            self._add(sim, p, r, 10.0)
        for poly in state.obstacles:
            sim.add_obstacle([(float(x), float(y)) for x, y in poly])
        if state.obstacles:
            sim.process_obstacles()
        self._num_agents = state.num_humans + len(agent_pos)
        return sim

    def __getstate__(self) -> dict:
        # The RVO simulator is not picklable; it holds nothing that the state does not, so it
        # is rebuilt from the next state it sees.
        return {k: v for k, v in self.__dict__.items() if k != "sim"}

    def __setstate__(self, values: dict) -> None:
        self.__dict__.update(values)
        self.sim = None

    def _add(self, sim: pyrvo.RVOSimulator, p, radius: float, max_speed: float) -> None:
        cfg = self.config
        sim.add_agent(
            (float(p[0]), float(p[1])),
            cfg.neighbor_dist_m,
            cfg.max_neighbors,
            cfg.time_horizon_s,
            cfg.time_horizon_obst_s,
            float(radius) + RADIUS_PAD_M + cfg.safety_space_m,
            float(max_speed),
        )

    def velocities(self, state: CrowdState) -> np.ndarray:
        if not hasattr(self, "indices"):
            raise RuntimeError("OrcaPolicy.velocities called before reset")
        if self.sim is None:
            self.sim = self._build(state)
        sim = self.sim
        agent_pos, agent_vel, _ = state.visible_agents()
        n = state.num_humans
        if n + len(agent_pos) != self._num_agents:
            raise ValueError(
                f"crowd changed size since reset: {n + len(agent_pos)} agents, "
                f"expected {self._num_agents}"
            )
        idx = self.indices
        if isinstance(sim, _KernelSim):
            return sim.velocities(state, agent_pos, agent_vel)[0]
        pref = _preferred_velocities(state, idx)
        set_position, set_velocity = sim.set_agent_position, sim.set_agent_velocity
        set_pref = sim.set_agent_pref_velocity
        # pyrvo takes [x, y] lists directly (cheaper than building tuples).
        rows = zip(state.positions.tolist(), state.velocities.tolist(), pref.tolist())
        for i, (p, v, pv) in enumerate(rows):
            set_position(i, p)
            set_velocity(i, v)
            set_pref(i, pv)
        for k, (p, v) in enumerate(zip(agent_pos.tolist(), agent_vel.tolist()), start=n):
            set_position(k, p)
            set_velocity(k, v)
            set_pref(k, v)
        sim.do_step()
        rows = map(pyrvo.Vector2.to_tuple, map(sim.get_agent_velocity, idx.tolist()))
        return np.array(list(rows), dtype=np.float64).reshape(len(idx), 2)

    def checked_velocities(self, state: CrowdState) -> tuple[np.ndarray, bool]:
        """:meth:`velocities` and whether they are all finite; with the ``"numba"`` backend the
        compiled call tells (no second pass over the result)."""
        sim = self.sim
        if isinstance(sim, _KernelSim) and hasattr(self, "indices"):
            agent_pos, agent_vel, _ = state.visible_agents()
            if state.num_humans + len(agent_pos) != self._num_agents:
                self.velocities(state)  # (raises the size error)
            return sim.velocities(state, agent_pos, agent_vel)
        return super().checked_velocities(state)

    def checked_crowd_velocities(self, crowd: CrowdArrays) -> tuple[np.ndarray, bool] | None:
        """With the ``"numba"`` backend: :meth:`checked_velocities` from the world's arrays
        (the same compiled call, reading the humans and the agents from the bodies in place).
        ``None`` (the state is needed) for ``"pyrvo"`` and a simulator not built yet.

        Raises:
            ValueError: a crowd that changed size since the reset.
        """
        sim = self.sim
        if not isinstance(sim, _KernelSim):  # (a simulator is built at the reset, or later)
            return None
        size = crowd.positions.shape[0] - crowd.first_human + crowd.num_agents
        if size != sim.num_agents:
            _check_size(size, sim)
        return sim.crowd_velocities(crowd)

    @staticmethod
    def batch(policies: Sequence[OrcaPolicy], states: Sequence[CrowdState]) -> list:
        """The new velocities of many ORCA policies, policy ``i`` on its own crowd ``states[i]``
        (one per episode), as ``[p.velocities(s) for p, s in zip(policies, states)]`` gives them
        bit for bit.

        The policies of the ``"numba"`` backend that share their parameters and time step get
        theirs from ONE compiled call
        (:func:`~socnav_envs.humans.orca_jit.crowd_velocities_batch`: the goal velocities, the
        float32 rounding and each world's own RVO2 update, its k-d tree order carried as its
        own simulator carries it; the single env's :meth:`velocities` is the same call for one
        world). The entries of the ``"pyrvo"`` policies are ``None``: RVO2's simulators step one
        at a time, the caller calls their :meth:`velocities`.

        Raises:
            RuntimeError: a policy that was never reset.
            ValueError: a crowd that changed size since its policy's reset.
        """
        return OrcaPolicy.checked_batch(policies, states)[0]

    @staticmethod
    def checked_batch(
        policies: Sequence[OrcaPolicy], states: Sequence[CrowdState]
    ) -> tuple[list, bool]:
        """:meth:`batch`, and whether every velocity it returns (the entries that are not
        ``None``) is finite, as the compiled calls tell (no second pass over the rows)."""
        groups: dict[tuple, list[int]] = {}
        for i, (policy, state) in enumerate(zip(policies, states, strict=True)):
            if policy.config.backend != "numba":
                continue
            if not hasattr(policy, "indices"):
                raise RuntimeError("OrcaPolicy.batch called before reset")
            if policy.sim is None:
                policy.sim = policy._build(state)
            groups.setdefault(policy.sim.batch_key, []).append(i)
        return _grouped_calls(
            policies, states, groups, OrcaPolicy.checked_velocities, _state_inputs
        )

    @staticmethod
    def checked_crowd_batch(
        policies: Sequence[OrcaPolicy], crowds: Sequence[CrowdArrays]
    ) -> tuple[list, bool]:
        """:meth:`checked_batch` from the worlds' arrays, policy ``i`` on crowd ``crowds[i]``
        (one per episode): the rows of :meth:`checked_crowd_velocities` bit for bit, the
        ``"numba"`` policies that share their parameters and time step in ONE compiled call
        that reads every world's bodies in place (stacked once: no crowd state, no gather of
        humans and agents). ``None`` entries: ``"pyrvo"`` policies and simulators not built
        yet (the caller computes them from the state).

        Raises:
            ValueError: a crowd that changed size since its policy's reset.
        """
        groups: dict[tuple, list[int]] = {}
        for i, policy in enumerate(policies):
            sim = policy.sim
            if isinstance(sim, _KernelSim):  # (built at the reset, or later)
                groups.setdefault(sim.batch_key, []).append(i)
        return _grouped_calls(
            policies, crowds, groups, OrcaPolicy.checked_crowd_velocities, _crowd_inputs
        )


#: The packed constant arrays of the last batch's simulators (:class:`_BatchPack`), kept from
#: call to call: a batch of simulators that it holds steps them in place; a new simulator takes
#: the place of one of the same shape that this batch does not step (the vector env's world
#: that started a new episode), or the batch gets a new pack.
_LAST_PACK: list = [None]


def _shape(sim: _KernelSim, policy: OrcaPolicy) -> tuple:
    """What must match for a simulator to take another's place in a pack."""
    o = sim.obstacle_arrays
    return (sim.num_agents, sim.num_humans, len(policy.indices), len(o.vertices), len(o.tree))


class _BatchPack:
    """The constant arrays of W kernel simulators (its worlds), concatenated world after world:
    radii, speed limits, targets, which humans the policies drive, the obstacles and the
    offsets of each world's humans, agents and targets. Each simulator's k-d tree order is a view
    into the pack's ``order``, so that the kernel's in-place permutation is the simulator's
    own."""

    def __init__(self, sims: tuple, policies: Sequence[OrcaPolicy]) -> None:
        from socnav_envs.humans import orca_kernel

        self.sims = list(sims)
        #: id of each simulator held (held, so no other object can have its id) -> its world.
        self.slot_of = {id(sim): w for w, sim in enumerate(sims)}
        self.shapes = [_shape(sim, p) for sim, p in zip(sims, policies)]
        cat = np.concatenate
        self.agent_start = np.cumsum([0, *(sim.num_agents for sim in sims)], dtype=np.int64)
        self.human_start = np.cumsum([0, *(sim.num_humans for sim in sims)], dtype=np.int64)
        self.radii = cat([sim.radii for sim in sims])
        self.max_speeds = cat([sim.max_speeds for sim in sims])
        self.order = cat([sim.order for sim in sims])
        for sim, a0, a1 in zip(sims, self.agent_start[:-1].tolist(), self.agent_start[1:].tolist()):
            sim.order = self.order[a0:a1]
        self.targets = cat([p.indices for p in policies]).astype(np.int64)
        self.target_start = np.cumsum([0, *(len(p.indices) for p in policies)], dtype=np.int64)
        if any(sim.obstacle_arrays.root >= 0 for sim in sims):
            self.obstacles = orca_kernel.pack_obstacles(sim.obstacle_arrays for sim in sims)
        else:  # no world has obstacles
            none = np.zeros(len(sims) + 1, dtype=np.int64)
            self.obstacles = orca_kernel.PackedObstacles(
                _NO_VERTICES, _NO_LINKS, _NO_LINKS, np.full(len(sims), -1), none, none
            )
        self.driven = cat([sim.driven for sim in sims])
        self.params = sims[0].params
        self.max_neighbors = sims[0].max_neighbors

    def worlds_of(self, sims: tuple, policies: Sequence[OrcaPolicy]) -> list[int] | None:
        """The world of each of ``sims`` in this pack, a new simulator put in place of one of
        the same shape that ``sims`` does not hold (:meth:`replace`); None, changing nothing,
        when a new one finds no such place or most of ``sims`` are new (another batch's
        simulators, e.g. a second vector env's: the caller builds a new pack)."""
        slot_of = self.slot_of
        found = [slot_of.get(id(sim), -1) for sim in sims]
        missing = [i for i, w in enumerate(found) if w < 0]
        if not missing:
            return found
        if 2 * len(missing) > len(sims):  # (mostly new simulators: a new pack is as cheap)
            return None
        taken = set(found)
        free = [w for w in range(len(self.sims)) if w not in taken]
        moves = []
        for i in missing:
            shape = _shape(sims[i], policies[i])
            w = next((w for w in free if self.shapes[w] == shape), None)
            if w is None:
                return None
            free.remove(w)
            moves.append((w, i))
        for w, i in moves:
            self.replace(w, sims[i], policies[i])
            found[i] = w
        return found

    def replace(self, w: int, new: _KernelSim, policy: OrcaPolicy) -> None:
        """Put simulator ``new`` (of the shape of world ``w``'s) in world ``w``'s place: its
        constant arrays copied into the world's rows, its k-d tree order made a view of the
        pack's; the simulator it replaces keeps a copy of its own order."""
        old = self.sims[w]
        a0, a1 = self.agent_start[w], self.agent_start[w + 1]
        old.order = old.order.copy()
        del self.slot_of[id(old)]
        self.radii[a0:a1] = new.radii
        self.max_speeds[a0:a1] = new.max_speeds
        self.order[a0:a1] = new.order
        new.order = self.order[a0:a1]
        self.targets[self.target_start[w] : self.target_start[w + 1]] = policy.indices
        self.driven[self.human_start[w] : self.human_start[w + 1]] = new.driven
        o, a = self.obstacles, new.obstacle_arrays
        if len(a.vertices) or len(a.tree):
            v0, v1 = o.vertex_start[w], o.vertex_start[w + 1]
            o.vertices[v0:v1] = a.vertices
            o.links[v0:v1] = a.links
            o.tree[o.node_start[w] : o.node_start[w + 1]] = a.tree
        o.roots[w] = a.root
        self.sims[w] = new
        self.slot_of[id(new)] = w


_NO_VERTICES = np.zeros((0, 4), dtype=np.float32)
_NO_LINKS = np.zeros((0, 3), dtype=np.int64)


class _MovingInputs(NamedTuple):
    """The moving arrays of :func:`~socnav_envs.humans.orca_jit.crowd_velocities_batch` for S
    worlds (see there), the step, and each world's agent count (humans and visible agents) for
    the size check."""

    positions: np.ndarray
    velocities: np.ndarray
    goals: np.ndarray
    v_pref: np.ndarray
    agent_pos: np.ndarray
    agent_vel: np.ndarray
    human_rows: np.ndarray
    agent_rows: np.ndarray
    time_step_s: float
    sizes: list


def _starts(counts) -> np.ndarray:
    """Each entry's first row when entries of these row counts lie one after the other."""
    return np.cumsum([0, *counts], dtype=np.int64)[:-1]


def _state_inputs(states: Sequence[CrowdState]) -> _MovingInputs:
    """The kernel's moving arrays from crowd states: their humans one world after the other,
    and their visible agents (:func:`~socnav_envs.humans.base.stack_visible_agents`)."""
    agent_pos, agent_vel, extra = stack_visible_agents(states)
    cat = np.concatenate
    humans = [s.positions.shape[0] for s in states]
    return _MovingInputs(
        cat([s.positions for s in states]), cat([s.velocities for s in states]),
        cat([s.goals for s in states]), cat([s.v_pref for s in states]), agent_pos, agent_vel,
        _starts(humans), _starts(extra), float(states[0].time_step_s),
        [n + a for n, a in zip(humans, extra)],
    )  # fmt: skip


def _crowd_inputs(crowds: Sequence[CrowdArrays]) -> _MovingInputs:
    """The kernel's moving arrays from the worlds' arrays: every world's bodies stacked once,
    read in place by the kernel for both the humans and the agents (rows offset by the
    robots)."""
    positions, velocities, first, agents, targets, v_pref, dt = zip(*crowds)
    bodies = np.concatenate(positions)
    motion = np.concatenate(velocities)
    sizes = list(map(len, positions))
    starts = _starts(sizes)
    return _MovingInputs(
        bodies, motion, np.concatenate(targets), np.concatenate(v_pref), bodies, motion,
        starts + np.array(first, dtype=np.int64), starts, float(dt[0]),
        [m - f + a for m, f, a in zip(sizes, first, agents)],
    )  # fmt: skip


def _grouped_calls(
    policies: Sequence[OrcaPolicy],
    items: Sequence,
    groups: dict[tuple, list[int]],
    alone: Callable,
    moving: Callable[[Sequence], _MovingInputs],
) -> tuple[list, bool]:
    """The rows of policy ``i`` on ``items[i]`` (its crowd state or arrays) and whether all are
    finite: each group of policies of one parameter set in one kernel call on ``moving`` of
    their items, one by one (``alone(policy, item)``) where the items' steps differ (a step
    that is not a simulator's); ``None`` for the policies in no group."""
    result: list = [None] * len(policies)
    finite = True
    for members in groups.values():
        dt = items[members[0]].time_step_s
        if len(members) == 1 or any(items[i].time_step_s != dt for i in members):
            for i in members:
                result[i], ok = alone(policies[i], items[i])
                finite = finite and ok
            continue
        rows, ok = _kernel_batch(
            [policies[i] for i in members], moving([items[i] for i in members])
        )
        finite = finite and ok
        for i, vel in zip(members, rows):
            result[i] = vel
    return result, finite


def _check_size(size: int, sim: _KernelSim) -> None:
    """A crowd of ``size`` agents (humans and visible agents) is the simulator's, or
    ``ValueError``."""
    if size != sim.num_agents:
        raise ValueError(
            f"crowd changed size since reset: {size} agents, expected {sim.num_agents}"
        )


def _kernel_batch(policies: Sequence[OrcaPolicy], inputs: _MovingInputs) -> tuple[list, bool]:
    """:meth:`OrcaPolicy.checked_batch` / :meth:`OrcaPolicy.checked_crowd_batch` for numba
    policies of one parameter set and time step, on their crowds' moving arrays."""
    from socnav_envs.humans import orca_jit

    sims = tuple(p.sim for p in policies)
    for sim, size in zip(sims, inputs.sizes):
        _check_size(size, sim)
    pack = _LAST_PACK[0]
    worlds = None if pack is None else pack.worlds_of(sims, policies)
    if worlds is None:
        pack = _LAST_PACK[0] = _BatchPack(sims, policies)
        worlds = list(range(len(sims)))
    o = pack.obstacles
    out, finite = orca_jit.crowd_velocities_batch(
        *inputs[:8], inputs.time_step_s, np.array(worlds, dtype=np.int64), pack.driven,
        pack.human_start, pack.radii, pack.max_speeds, pack.order, pack.agent_start,
        pack.targets, pack.target_start, pack.params, pack.max_neighbors, o.vertices, o.links,
        o.tree, o.roots, o.vertex_start, o.node_start,
    )  # fmt: skip
    result = []
    t0 = 0
    for p in policies:
        t1 = t0 + len(p.indices)
        result.append(out[t0:t1])
        t0 = t1
    return result, finite


def _preferred_velocities(state: CrowdState, idx: np.ndarray) -> np.ndarray:
    """The humans' preferred velocities (the ``"pyrvo"`` backend's): towards the goal for the
    driven humans ``idx``, the current velocity for the others."""
    if len(idx) == state.num_humans:  # ORCA drives the whole crowd: no gather/scatter
        return goal_velocity(state.positions, state.goals, state.v_pref, state.time_step_s)
    pref = state.velocities.copy()
    pref[idx] = goal_velocity(
        state.positions[idx], state.goals[idx], state.v_pref[idx], state.time_step_s
    )
    return pref


class _KernelSim:
    """What an RVO2 simulator holds, as the compiled kernel's arrays (float32 as RVO2 stores
    them): the agents' radii and speed limits, the parameters and the processed obstacles, all
    fixed when it is built, which humans its policy drives (``indices``), and RVO2's k-d tree
    agent order, carried between steps. Its :meth:`velocities` is the batch kernel's call for
    one world (B = 1)."""

    def __init__(self, cfg: OrcaConfig, state: CrowdState, indices: np.ndarray) -> None:
        from socnav_envs.humans import orca_jit, orca_kernel  # import numba

        self._kernel = orca_jit.crowd_velocities_batch
        _, _, agent_radii = state.visible_agents()
        # The same float64 sums as the pyrvo path (radius + pad + safety), then RVO2's float.
        radii = [float(r) + RADIUS_PAD_M + cfg.safety_space_m for r in state.radii]
        radii += [float(r) + RADIUS_PAD_M + cfg.safety_space_m for r in agent_radii]
        self.radii = np.array(radii, dtype=np.float32)
        speeds = [float(v) for v in state.v_pref] + [10.0] * len(agent_radii)
        self.max_speeds = np.array(speeds, dtype=np.float32)
        self.num_agents = len(radii)
        self.num_humans = n = state.num_humans
        #: (n,) bool: the humans the policy drives (their preferred velocity is the goal's).
        self.driven = np.zeros(n, dtype=bool)
        self.driven[indices] = True
        self.order = np.arange(self.num_agents, dtype=np.int64)
        self.params = np.array(
            [cfg.neighbor_dist_m, cfg.time_horizon_s, cfg.time_horizon_obst_s, state.time_step_s],
            dtype=np.float32,
        )
        self.max_neighbors = int(cfg.max_neighbors)
        self.time_step_s = float(state.time_step_s)
        #: Simulators of one key batch together (parameters and the goal velocities' step).
        self.batch_key = (self.params.tobytes(), self.max_neighbors, self.time_step_s)
        obstacles = orca_kernel.cached_obstacles(state.obstacles if state.obstacles else ())
        #: The :class:`~socnav_envs.humans.orca_kernel.ObstacleArrays` (for a batch's pack).
        self.obstacle_arrays = obstacles
        # This world as a pack of one (its own arrays; the order is the simulator's).
        self._world = np.zeros(1, dtype=np.int64)  # (world 0; also row 0 of a state's arrays)
        #: [first human's body row] of the last :meth:`crowd_velocities` (kept: it is fixed).
        self._human_rows: np.ndarray | None = None
        self._one = (
            self._world, self.driven, np.array([0, n], dtype=np.int64), self.radii,
            self.max_speeds,
        )  # fmt: skip
        self._packed = (
            np.array([0, self.num_agents], dtype=np.int64), indices.astype(np.int64),
            np.array([0, len(indices)], dtype=np.int64), self.params, self.max_neighbors,
            obstacles.vertices, obstacles.links, obstacles.tree,
            np.array([obstacles.root], dtype=np.int64),
            np.array([0, len(obstacles.vertices)], dtype=np.int64),
            np.array([0, len(obstacles.tree)], dtype=np.int64),
        )  # fmt: skip

    def velocities(
        self, state: CrowdState, agent_pos: np.ndarray, agent_vel: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """The new velocities (k, 2) of the k humans its policy drives (``indices``, those of
        ``driven``) and whether they are all finite."""
        first = self._world
        return self._kernel(
            state.positions, state.velocities, state.goals, state.v_pref, agent_pos, agent_vel,
            first, first, float(state.time_step_s), *self._one, self.order, *self._packed,
        )  # fmt: skip

    def crowd_velocities(self, crowd: CrowdArrays) -> tuple[np.ndarray, bool]:
        """:meth:`velocities` from the world's arrays (:class:`~socnav_envs.humans.base.
        CrowdArrays`): the same call, reading the humans and agents from the bodies."""
        first = crowd.first_human
        rows = self._human_rows
        if rows is None or rows[0] != first:
            self._human_rows = rows = np.array([first], dtype=np.int64)
        bodies, motion = crowd.positions, crowd.velocities
        return self._kernel(
            bodies, motion, crowd.targets, crowd.v_pref, bodies, motion, rows, self._world,
            float(crowd.time_step_s), *self._one, self.order, *self._packed,
        )  # fmt: skip
