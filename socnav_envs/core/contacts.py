"""The contact solver: a control step integrated by pymunk where bodies may touch.

:class:`~socnav_envs.core.world.World` decides per step whether any pair of bodies (or a body
and a wall) can come within ``contact_margin_m`` of touching; if so, it hands the step to its
:class:`ContactSolver`, which integrates it with enough sub-steps that no pair closes by more
than ``max_substep_travel_m`` (robot pairs) or ``human_substep_travel_m`` (human pairs) per
sub-step. The desired velocities are re-imposed before the contact solver at every sub-step (a
velocity servo), so bodies push each other instead of passing through and an overlap never
exceeds one sub-step's travel. Robot contacts are recorded by pymunk's collision handler, and
the minimum distance is taken exactly within each sub-step. Only the bodies that can take part
in a contact go into pymunk (:meth:`ContactSolver.plan`); the others fly free, exactly.

The servo runs inside pymunk's C step: the space has zero damping and each body is given the
force ``m·v_desired/h`` before every sub-step of length ``h``, so pymunk's own velocity update
(``v ← damping·v + f/m·h``, forces cleared after the step) sets ``v = v_desired`` (to the last
bit when ``h`` is a power of two, within one rounding otherwise) just before it solves the
contacts. States and forces move in and out through ``pymunk.batch`` (one call per sub-step
for all bodies), so no Python runs per body per sub-step.

A fresh pymunk ``Space`` (holding the bodies that may touch, and the static obstacles) is built
for every integration, so no contact cache or broad-phase history carries over and a step is a
pure function of the array state: ``World.simulate`` (the env's ``peek``) is side-effect free
and bit-identical to ``World.step``. The bodies and shapes themselves are kept for the episode
(the solver's pool) and re-added, as they carry nothing over: each space sets their position
and velocity, pymunk clears forces after every step, and the solver's bias velocity that a
body holds after its last sub-step is cleared by one more step of the bare bodies
(:meth:`ContactSolver.release`). They go in and out by the C calls behind ``Space.add`` and
``Space.remove`` (``ContactSolver.direct_calls``).

Native memory stays flat over any number of steps (``benchmarks/soak.py``): the
``pymunk.batch`` buffers that carry states and forces are made once per solver and reused
(pymunk 7.4 never frees a ``Buffer``'s C arrays, so a new one per contact step leaked about
1 KiB a step, ≈ 17 MiB per 100 000 steps of 10 social-force humans), and a finished space's
collision-handler cycle is broken so that the space is freed at once
(:func:`_break_handler_cycles`).

The solver counts its work in public counters (:attr:`ContactSolver.integrations`,
:attr:`ContactSolver.substeps`, :attr:`ContactSolver.shared_candidates`,
:attr:`ContactSolver.pooled_bodies`, :attr:`ContactSolver.buffers_held`) that tests and
benchmarks read.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pymunk
import pymunk.batch as pb

from socnav_envs.core.config import WorldConfig
from socnav_envs.core.metrics import min_distance_over_step, point_segment_distance

ROBOT_TYPE = 1
HUMAN_TYPE = 2
OBSTACLE_TYPE = 3
#: pymunk shape group of kinematic humans: shapes of one group never touch each other.
KINEMATIC_GROUP = 1
COLLISION_SLOP_M = 1e-4
#: pymunk's solver iterations per sub-step.
SOLVER_ITERATIONS = 20
_POSITION = pb.BodyFields.POSITION
_VELOCITY = pb.BodyFields.VELOCITY
_FORCE = pb.BodyFields.FORCE
_STATE = _POSITION | _VELOCITY
#: Sub-step bounds as fractions of the step, (substeps + 1, 1, 1) per sub-step count (cached).
_FRACTIONS: dict[int, np.ndarray] = {}


def _break_handler_cycles(space: pymunk.Space) -> None:
    """Let a finished space be freed now rather than by a later garbage collection.

    pymunk (7.4) keeps a space's collision handlers in a reference cycle (the space holds the
    handler, the handler holds the space and a cffi handle to itself), so the space's C memory
    (its contact hash, arbiters, broad phase) lived until the cyclic collector came by: with a
    new space per contact step that let RSS float up by several MiB between collections.
    Dropping the handlers and their self-handles (private attributes, hence the ``getattr``
    guards) leaves plain references, and the space goes when its last one does. Only called once
    every dynamic shape is gone, so no callback can fire again.
    """
    handlers = getattr(space, "_handlers", None)
    if not isinstance(handlers, dict):
        return
    for handler in handlers.values():
        if hasattr(handler, "_userData"):
            handler._userData = None
    handlers.clear()


def _c_entry_points() -> tuple | None:
    """pymunk's C entry points behind ``pymunk.batch.get/set_space_bodies`` and
    ``Space.step``, for the sub-step loop (:meth:`ContactSolver.integrate`), or ``None`` where
    this pymunk does not expose them (its cffi ``ffi``/``lib`` and the buffers' C arrays are
    private: then the loop uses the public functions, with the same results)."""
    ffi, lib = getattr(pb, "ffi", None), getattr(pb, "lib", None)
    try:
        return (
            ffi,
            lib.cpSpaceEachBody,
            lib.cpSpaceStep,
            ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched"),
            ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched"),
        )
    except AttributeError:
        return None


_C_ENTRY_POINTS = _c_entry_points()


def _c_add_remove() -> tuple | None:
    """pymunk's C calls behind ``Space.add`` and ``Space.remove`` of bodies and shapes
    (``cpSpaceAddBody``, ``cpSpaceAddShape``, ``cpSpaceRemoveShape``, ``cpSpaceRemoveBody``:
    what the Python methods call once they have checked the objects and recorded them in the
    space's dictionaries), or ``None`` where this pymunk does not expose them."""
    lib = getattr(pb, "lib", None)
    try:
        return (
            lib.cpSpaceAddBody, lib.cpSpaceAddShape, lib.cpSpaceRemoveShape,
            lib.cpSpaceRemoveBody,
        )  # fmt: skip
    except AttributeError:
        return None


_C_ADD_REMOVE = _c_add_remove()


def _jit():
    """:mod:`socnav_envs.core.worlds_jit` (imports numba: only for a compiled solver)."""
    from socnav_envs.core import worlds_jit

    return worlds_jit


class StepOutcome(NamedTuple):
    """The result of integrating one control step (not yet committed to the world).

    Attributes:
        positions: (m, 2) body positions at the end of the step (robots first, then humans).
        velocities: (m, 2) body velocities at the end of the step.
        robot_headings: (R,) robot headings at the end of the step.
        min_human_distance: (R,) minimum edge-to-edge robot-human distance over the step
            (``inf`` when there are no humans).
        min_robot_distance: (R,) minimum edge-to-edge distance to another robot (``inf`` if one
            robot).
        collided: (R,) bool, the robot touched a human, another robot or an obstacle.
        collided_with_robot: (R,) bool, the robot touched another robot.
        physics: whether pymunk sub-steps were used (a contact was possible).
    """

    positions: np.ndarray
    velocities: np.ndarray
    robot_headings: np.ndarray
    min_human_distance: np.ndarray
    min_robot_distance: np.ndarray
    collided: np.ndarray
    collided_with_robot: np.ndarray
    physics: bool


class ContactPlan(NamedTuple):
    """Which bodies a contact step hands to pymunk, and how finely (:meth:`ContactSolver.plan`).

    Attributes:
        substeps: the sub-step count.
        active: (k,) bool, the bodies pymunk simulates.
        touching: (k,) bool, those of them that touch a body or a wall in free flight.
        push: the largest travel (m) over the step of a touching body: how far it can push a
            neighbour.
    """

    substeps: int
    active: np.ndarray
    touching: np.ndarray
    push: float


class ContactSolver:
    """pymunk contact resolution for one world: pooled bodies, reused buffers, a fresh space
    per integration (module docstring).

    Args:
        config: the world's physical parameters (time step, margins, sub-step bounds).
        segments: the static obstacles as wall segments, ``(a, b)`` pairs of (2,) end points.
        compiled: the plan of a world without walls and the robots' sub-step distances in
            compiled calls (:func:`~socnav_envs.core.worlds_jit.contact_plan`,
            :func:`~socnav_envs.core.worlds_jit.substep_gaps`: the same float64 operations,
            the same bytes; imports numba at the first contact step) instead of NumPy.

    Attributes:
        integrations: pymunk integrations run (each in its own fresh space), over the
            solver's life.
        substeps: pymunk sub-steps run in them.
        shared_candidates: lookahead candidates served by a shared integration of the crowd
            (:meth:`crowd_step`) instead of one of their own.
        direct_calls: the sub-step loop calls pymunk's C functions directly (the very calls
            that ``pymunk.batch.set_space_bodies``, ``Space.step`` and
            ``pymunk.batch.get_space_bodies`` make, without their Python layers, which took
            about 60 % of the sub-step loop's time), and a space's pooled bodies and discs go
            in and out by the C calls of ``Space.add`` / ``Space.remove`` (its Python checks
            and bookkeeping were about 20 µs of a contact step; the solver's bodies are always
            valid, and nothing reads the space's object dictionaries); ``True`` wherever this
            pymunk exposes them. ``False`` takes the public functions; the results are the
            same, bit for bit (tested).
        num_robots, radii, radius_sums, kinematic: the episode's discs (robots first), their
            pairwise radius sums and kinematic flags (:meth:`reset`, :meth:`set_kinematic`).
        compiled: as the argument (the world keeps it equal to its own flag).
    """

    def __init__(
        self,
        config: WorldConfig,
        segments: list[tuple[np.ndarray, np.ndarray]],
        compiled: bool = False,
    ) -> None:
        self.config = config
        self.segments = segments
        self.compiled = bool(compiled)
        self.num_robots = 0
        self.radii = np.zeros(0)
        self.radius_sums = np.zeros((0, 0))
        self.kinematic = np.zeros(0, dtype=bool)
        self._substep_bound = np.zeros((0, 0))
        self._no_distance = np.zeros(0)
        self.integrations = 0
        self.substeps = 0
        self.shared_candidates = 0
        self.direct_calls = _C_ENTRY_POINTS is not None and _C_ADD_REMOVE is not None
        self._pool: list[tuple[pymunk.Body, pymunk.Circle] | None] = []
        self._buffers: tuple[pb.Buffer, pb.Buffer, pb.Buffer] | None = None
        self._records: tuple | None = None
        self._contacts: set[tuple[int, int]] = set()

    # ----------------------------------------------------------------------------- set-up
    def reset(self, radii: np.ndarray, num_robots: int) -> None:
        """A new episode of discs ``radii`` (robots first, ``num_robots`` of them), none
        kinematic: the pool is emptied (bodies are made again on first use)."""
        self.num_robots = R = num_robots
        self.radii = radii
        self.radius_sums = radii[:, None] + radii[None]
        self.kinematic = np.zeros(len(radii), dtype=bool)
        self._pool = [None] * len(radii)
        # Sub-step travel bound per pair: robot pairs (any pair with a robot), human pairs.
        self._substep_bound = np.full(self.radius_sums.shape, self.config.max_substep_travel_m)
        self._substep_bound[R:, R:] = self.config.human_substep_travel_m
        self._no_distance = np.full(R, np.inf)
        self._no_distance.flags.writeable = False

    def set_kinematic(self, flags: np.ndarray) -> None:
        """Mark bodies kinematic ((m,) bool; see ``World.set_kinematic_humans``); a body whose
        flag changes is made again, with its new body type, on next use."""
        changed = np.flatnonzero(flags != self.kinematic)
        self.kinematic = flags
        for i in changed.tolist():
            self._pool[i] = None

    @property
    def pooled_bodies(self) -> int:
        """Bodies made (and kept for re-use) this episode: 0 after a reset or unpickling."""
        return sum(pair is not None for pair in self._pool)

    @property
    def buffers_held(self) -> int:
        """``pymunk.batch`` buffers the solver holds: 3 once it has integrated (made once and
        reused), 0 before that and after unpickling."""
        return 0 if self._buffers is None else len(self._buffers)

    def _body(self, i: int) -> tuple[pymunk.Body, pymunk.Circle]:
        """The pymunk body and disc of body ``i``, made on first use in an episode."""
        pair = self._pool[i]
        if pair is None:
            if self.kinematic[i]:
                body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            else:
                body = pymunk.Body(1.0, float("inf"))  # unit mass; discs do not spin
            shape = pymunk.Circle(body, float(self.radii[i]))
            if self.kinematic[i]:
                shape.filter = pymunk.ShapeFilter(group=KINEMATIC_GROUP)
            shape.collision_type = ROBOT_TYPE if i < self.num_robots else HUMAN_TYPE
            shape.friction = 0.0
            shape.elasticity = 0.0
            shape.body_index = i  # type: ignore[attr-defined]
            pair = self._pool[i] = (body, shape)
        return pair

    def _batch_buffers(self) -> tuple[pb.Buffer, pb.Buffer, pb.Buffer]:
        """The solver's ``pymunk.batch`` buffers: (state in, forces in, records out).

        Made on first use and kept (see the module docstring: pymunk never frees a buffer).
        The two input buffers only ever point at numpy arrays (``set_float_buf``); the output
        buffer only ever grows its own C array, cleared before each use.
        """
        buffers = self._buffers
        if buffers is None:
            buffers = self._buffers = (pb.Buffer(), pb.Buffer(), pb.Buffer())
        return buffers

    def __getstate__(self) -> dict:
        # pymunk bodies and buffers are rebuilt on demand: a pickled solver holds only arrays.
        state = dict(self.__dict__)
        state["_pool"] = [None] * len(self._pool)
        state["_buffers"] = None
        state["_records"] = None
        state["_contacts"] = set()
        return state

    # ----------------------------------------------------------------------------- spaces
    def space(self, idx: np.ndarray, start: np.ndarray) -> tuple[pymunk.Space, list]:
        """A fresh space holding the bodies ``idx`` (in that order) and the static obstacles.

        Built anew for every integration, so no contact cache or broad-phase history carries
        over from one step to the next. ``start`` holds the bodies' ``pymunk.batch`` state
        records (position, velocity; see :meth:`integrate`); it is set before the shapes go
        in, so that the broad phase indexes every shape where its body is now, not where a
        pooled body was last.

        Returns:
            ``(space, objects)``: the space and its bodies and shapes, interleaved (body,
            shape, body, ...), for :meth:`release`.
        """
        space = pymunk.Space()
        space.collision_slop = COLLISION_SLOP_M
        space.iterations = SOLVER_ITERATIONS
        space.damping = 0.0  # the velocity servo: v = f/m·h at every sub-step
        for a, b in self.segments:
            wall = pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0)
            wall.collision_type = OBSTACLE_TYPE
            wall.friction = 0.0
            space.add(wall)
        space.on_collision(ROBOT_TYPE, None, begin=self._on_robot_contact)
        objects = [part for i in idx.tolist() for part in self._body(i)]
        direct = _C_ADD_REMOVE if self.direct_calls else None
        if direct is None:
            space.add(*objects[0::2])
        else:
            c_space, add_body = space._space, direct[0]
            for body in objects[0::2]:
                add_body(c_space, body._body)
        state = self._batch_buffers()[0]
        state.set_float_buf(start)
        pb.set_space_bodies(space, _STATE, state)
        if direct is None:
            space.add(*objects[1::2])
        else:
            add_shape = direct[1]
            for shape in objects[1::2]:
                add_shape(c_space, shape._shape)
        return space, objects

    def _on_robot_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        a, b = arbiter.shapes
        ia = getattr(a, "body_index", -1)
        ib = getattr(b, "body_index", -1)
        self._contacts.add((ia, ib))
        self._contacts.add((ib, ia))

    def release(self, space: pymunk.Space, objects: list) -> None:
        """Free the bodies of a finished integration for the next one's space.

        After its last sub-step a body still holds the contact solver's bias velocity (its
        position correction), which pymunk clears only in the body's next position update and
        cannot reset otherwise. So the shapes (and with them every contact) go first, one more
        step of the bare bodies clears it, and then the bodies go; the next space sets their
        position and velocity anew.
        """
        direct = _C_ADD_REMOVE if self.direct_calls else None
        if direct is None:
            space.remove(*objects[1::2])
            space.step(1.0)
            space.remove(*objects[0::2])
        else:
            c_space, remove_shape, remove_body = space._space, direct[2], direct[3]
            for shape in objects[1::2]:
                remove_shape(c_space, shape._shape)
            space.step(1.0)
            for body in objects[0::2]:
                remove_body(c_space, body._body)
        _break_handler_cycles(space)

    # ----------------------------------------------------------------------------- planning
    def plan(
        self, positions: np.ndarray, vel: np.ndarray, touch_gap: np.ndarray, first: int = 0
    ) -> ContactPlan:
        """Sub-step count and the bodies that take part in contact resolution.

        ``touch_gap`` (m, m) is every pair's minimum edge-to-edge distance over the step in
        free flight (+inf on the diagonal) from ``positions`` (m, 2) at velocities ``vel``. A
        body is simulated by pymunk when it may come within ``contact_margin_m`` of another
        body (or a wall) during the step, or of such a body after being pushed (a push moves a
        body at most by the pusher's travel). Every other body flies free, exactly. Sub-steps
        are chosen so that no pair that touches in free flight closes by more than
        ``max_substep_travel_m`` (robot pairs) or ``human_substep_travel_m`` (human pairs) per
        sub-step.

        ``first`` plans for the bodies ``first..`` alone (``vel`` and ``touch_gap`` are theirs):
        the crowd's plan of a step in which no robot comes near anything, which every such
        candidate of a lookahead shares (:meth:`crowd_step`).
        """
        cfg = self.config
        pos, dt, margin = positions[first:], cfg.time_step_s, cfg.contact_margin_m
        if self.compiled and not first and not self.segments:
            # (the same operations in one compiled call: worlds_jit.contact_plan)
            active = np.empty(len(pos), dtype=bool)
            touching = np.empty(len(pos), dtype=bool)
            max_rate, push = _jit().contact_plan(
                pos, vel, touch_gap, self.radius_sums, self._substep_bound, dt, margin, active,
                touching,
            )  # fmt: skip
            return ContactPlan(max(1, math.ceil(max_rate * dt)), active, touching, push)
        radii, radius_sums = self.radii[first:], self.radius_sums[first:, first:]
        touch = touch_gap < margin
        dv = vel[:, None] - vel[None]
        closing = np.hypot(dv[..., 0], dv[..., 1])
        bound = self._substep_bound[first:, first:]
        max_rate = float((closing[touch] / bound[touch]).max(initial=0.0))
        active = touch.any(axis=1)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        for a, b in self.segments:  # bodies close on a wall at their own speed
            wall = point_segment_distance(pos, a, b) - radii < speed * dt + margin
            active |= wall
            if wall.any():
                max_rate = max(max_rate, float(speed[wall].max()) / cfg.max_substep_travel_m)
        touching = active.copy()
        push = 0.0
        if active.any():
            push = float(speed[active].max()) * dt
            dp = pos[:, None] - pos[active][None]
            gap = np.hypot(dp[..., 0], dp[..., 1]) - radius_sums[:, active]
            # (A body's own column marks only bodies that are active already.)
            active |= (gap < closing[:, active] * dt + push + margin).any(axis=1)
        return ContactPlan(max(1, math.ceil(max_rate * dt)), active, touching, push)

    # ----------------------------------------------------------------------------- stepping
    def step(
        self,
        positions: np.ndarray,
        vel: np.ndarray,
        headings: np.ndarray,
        touch_gap: np.ndarray,
    ) -> StepOutcome:
        """The outcome of a step with a possible contact from ``positions`` (m, 2) at desired
        velocities ``vel`` (m, 2), robot ``headings`` (R,) after it; ``touch_gap``: the
        free-flight gaps (see :meth:`plan`)."""
        substeps, active, _, _ = self.plan(positions, vel, touch_gap)
        if not active.any():  # (only a wall check can flag a step with no body near one)
            active[: self.num_robots] = True
        track, velocities = self.integrate(positions, vel, np.flatnonzero(active), substeps)
        return self._outcomes(track[None], velocities[None], headings[None], substeps)[0]

    def integrate(
        self, positions: np.ndarray, vel: np.ndarray, idx: np.ndarray, substeps: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """pymunk's integration of the bodies ``idx`` over ``substeps`` sub-steps, every other
        body flying free at ``vel``; the robots' contacts go to the solver's contact record,
        which the next integration replaces.

        Returns:
            ``(track, velocities)``: (substeps + 1, m, 2) positions at the sub-step bounds and
            (m, 2) velocities at the end.
        """
        dt = self.config.time_step_s
        self._contacts = set()
        h = dt / substeps
        v, n = vel[idx], len(idx)
        # pymunk.batch reads one record per body of the space, dynamic bodies first (in the
        # order added), then the static body holding the walls, which is left at rest at the
        # origin. The arrays stay referenced here while pymunk reads them.
        records = n + (1 if self.segments else 0)
        start = np.zeros((records, 4))  # position, velocity
        start[:n, :2] = positions[idx]
        start[:n, 2:] = v
        start = start.ravel()
        push = np.zeros((records, 2))
        np.divide(v, h, out=push[:n])  # unit mass
        push = push.ravel()
        space, objects = self.space(idx, start)
        _, forces, out = self._batch_buffers()
        forces.set_float_buf(push)
        out.clear()
        # Free flyers move straight; pymunk moves the rest, recording each sub-step.
        track = self.free_track(positions, vel, substeps)
        self._substeps(space, h, substeps)
        track[1:, idx] = np.frombuffer(out.float_buf()).reshape(substeps, -1, 2)[:, :n]
        out.clear()
        pb.get_space_bodies(space, _VELOCITY, out)
        velocities = vel.copy()
        velocities[idx] = np.frombuffer(out.float_buf()).reshape(-1, 2)[:n]
        self.release(space, objects)
        self.integrations += 1
        self.substeps += substeps
        return track, velocities

    def _substeps(self, space: pymunk.Space, h: float, substeps: int) -> None:
        """Run ``substeps`` sub-steps of length ``h``: before each, every body's servo force
        (the forces buffer; pymunk clears forces after a step), and after it every body's
        position, appended to the output buffer."""
        _, forces, out = self._batch_buffers()
        records = self._c_records() if self.direct_calls and not space.threaded else None
        if records is None:
            for _ in range(substeps):
                pb.set_space_bodies(space, _FORCE, forces)
                space.step(h)
                pb.get_space_bodies(space, _POSITION, out)  # appends this sub-step's positions
            return
        each, step, set_body, get_body, force_records, position_records = records
        c_space = space._space
        force_array = forces._float_arr
        num = force_array.num
        for _ in range(substeps):
            # set_space_bodies reads its records from the start of the buffer
            force_array.num = 0
            each(c_space, set_body, force_records)
            force_array.num = num
            step(c_space, h)
            each(c_space, get_body, position_records)

    def _c_records(self) -> tuple | None:
        """The C entry points and the two ``pmBatchedData`` records (forces in, positions out)
        over the solver's buffers, made once with them; ``None`` where unavailable."""
        records = self._records
        if records is None:
            if _C_ENTRY_POINTS is None:
                return None
            ffi, each, step, set_body, get_body = _C_ENTRY_POINTS
            _, forces, out = self._batch_buffers()
            made = []
            for fields, buffer in ((_FORCE, forces), (_POSITION, out)):
                data = ffi.new("pmBatchedData *")
                data.fields = fields.value
                data.floatArray = buffer._float_arr
                data.intArray = buffer._int_arr
                made.append(data)
            records = self._records = (each, step, set_body, get_body, *made)
        return records

    def free_track(self, positions: np.ndarray, vel: np.ndarray, substeps: int) -> np.ndarray:
        """(..., substeps + 1, k, 2) free-flight positions at the sub-step bounds of bodies at
        ``positions`` (k, 2) moving at ``vel`` (..., k, 2) (leading axes: candidates)."""
        frac = _FRACTIONS.get(substeps)
        if frac is None:
            frac = np.linspace(0.0, 1.0, substeps + 1)[:, None, None]
            frac.flags.writeable = False
            if len(_FRACTIONS) < 256:
                _FRACTIONS[substeps] = frac
        return positions + frac * (vel * self.config.time_step_s)[..., None, :, :]

    def _outcomes(
        self,
        tracks: np.ndarray,
        velocities: np.ndarray,
        headings: np.ndarray,
        substeps: int,
    ) -> list[StepOutcome]:
        """The outcomes of B integrated steps, (B, substeps + 1, m, 2) ``tracks`` and (B, m, 2)
        end ``velocities``, with the robot contacts pymunk recorded in the last integration."""
        R = self.num_robots
        num_humans = len(self.radii) - R
        h = self.config.time_step_s / substeps
        # Exact minimum distances within each sub-step (constant velocity over a sub-step).
        if self.compiled:  # (the same operations in one call: worlds_jit.substep_gaps)
            min_all = np.empty((len(tracks), R, len(self.radii)))
            _jit().substep_gaps(tracks, h, self.radius_sums, R, min_all)
        else:
            seg_vel = tracks[:, 1:] - tracks[:, :-1]  # (np.diff's subtraction)
            seg_vel /= h
            d = min_distance_over_step(
                tracks[:, :-1, :R, None],
                seg_vel[:, :, :R, None],
                tracks[:, :-1, None],
                seg_vel[:, :, None],
                h,
            )
            min_all = d.min(axis=1) - self.radius_sums[:R]  # (B, R, m)
            min_all[:, np.arange(R), np.arange(R)] = np.inf
        touched = np.zeros(R, dtype=bool)
        by_robot = np.zeros(R, dtype=bool)
        for ia, ib in self._contacts:
            if 0 <= ia < R:
                touched[ia] = True
                if 0 <= ib < R:
                    by_robot[ia] = True
        outcomes = []
        for b in range(len(tracks)):
            gaps = min_all[b]
            min_h = gaps[:, R:].min(axis=1) if num_humans else self._no_distance
            min_r = gaps[:, :R].min(axis=1) if R > 1 else self._no_distance
            outcomes.append(
                StepOutcome(
                    positions=tracks[b, -1].copy(),
                    velocities=velocities[b],
                    robot_headings=headings[b].copy(),
                    min_human_distance=min_h,
                    min_robot_distance=min_r,
                    # A touch that the solver resolved within one sub-step still counts.
                    collided=touched | (gaps.min(axis=1) < 0),
                    collided_with_robot=by_robot | (min_r < 0),
                    physics=True,
                )
            )
        return outcomes

    def crowd_step(
        self,
        positions: np.ndarray,
        rv: np.ndarray,
        hv: np.ndarray,
        hh_gap: np.ndarray,
        robot_gaps: np.ndarray,
        headings: np.ndarray,
    ) -> dict[int, StepOutcome]:
        """The outcomes of the lookahead candidates whose robots take no part in the crowd's
        contacts, all from one pymunk integration of the crowd.

        When humans touch each other (or a wall) every candidate needs contact resolution, yet
        a candidate whose robots come near nothing leaves pymunk the same bodies, velocities
        and sub-steps: the crowd's own plan (:meth:`plan` on the humans). Its outcome is that
        integration with the robots flying free, bit for bit what :meth:`step` gives it alone.
        The other candidates are not in the result.

        Args:
            positions: (m, 2) body positions now.
            rv: (B, R, 2) candidate robot velocities; ``hv``: (n, 2) human velocities.
            hh_gap: (n, n) free-flight edge gaps of the human pairs (+inf on the diagonal).
            robot_gaps: (B, R, m) free-flight edge gaps of the robots to every body.
            headings: (B, R) robot headings after the step.
        """
        cfg = self.config
        R, dt, margin = self.num_robots, cfg.time_step_s, cfg.contact_margin_m
        substeps, crowd, touching, push = self.plan(positions, hv, hh_gap, first=R)
        if not crowd.any():
            return {}
        free = robot_gaps.reshape(len(rv), -1).min(axis=1) >= margin  # robots touch nothing
        pos = positions
        speed = np.hypot(rv[..., 0], rv[..., 1])  # (B, R)
        for a, b in self.segments:  # ... and near no wall
            wall = point_segment_distance(pos[:R], a, b) - self.radii[:R] < speed * dt + margin
            free &= ~wall.any(axis=1)
        if touching.any():  # ... and cannot be pushed into, nor push, a touching human
            near = pos[R:][touching]
            dp = pos[:R, None] - near[None]
            gap = np.hypot(dp[..., 0], dp[..., 1]) - self.radius_sums[:R, R:][:, touching]
            dv = rv[:, :, None] - hv[touching][None, None]
            closing = np.hypot(dv[..., 0], dv[..., 1])  # (B, R, k)
            free &= ~(gap[None] < closing * dt + push + margin).any(axis=(1, 2))
        cands = np.flatnonzero(free)
        if len(cands) == 0:
            return {}
        vel = np.concatenate([rv[cands[0]], hv])
        track, velocities = self.integrate(positions, vel, R + np.flatnonzero(crowd), substeps)
        tracks = np.repeat(track[None], len(cands), axis=0)
        tracks[:, :, :R] = self.free_track(positions[:R], rv[cands], substeps)
        ends = np.repeat(velocities[None], len(cands), axis=0)
        ends[:, :R] = rv[cands]
        outcomes = self._outcomes(tracks, ends, headings[cands], substeps)
        self.shared_candidates += len(cands)
        return dict(zip(cands.tolist(), outcomes))
