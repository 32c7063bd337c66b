"""The simulator: robots and humans as pymunk discs, static obstacles as static shapes.

Numpy arrays hold the state (positions, velocities, headings); pymunk resolves contacts. Each
control step every body is given a desired velocity by its controller. Over the step the exact
minimum distance of every pair of bodies under constant velocity is computed first:

* if no pair can come within ``contact_margin_m`` of touching (and no body nears a wall), the
  step is free flight and is integrated exactly in numpy (p + v dt);
* otherwise the step is integrated by pymunk with enough sub-steps that no pair closes by more
  than ``max_substep_travel_m`` per sub-step. The desired velocities are re-imposed before the
  contact solver at every sub-step (a velocity servo), so bodies push each other instead of
  passing through and an overlap never exceeds one sub-step's travel. Robot contacts are
  recorded by pymunk's collision handler, and the minimum distance is taken exactly within
  each sub-step.

The servo runs inside pymunk's C step: the space has zero damping and each body is given the
force ``m·v_desired/h`` before every sub-step of length ``h``, so pymunk's own velocity update
(``v ← damping·v + f/m·h``, forces cleared after the step) sets ``v = v_desired`` (to the last
bit when ``h`` is a power of two, within one rounding otherwise) just before it solves the
contacts. States and forces move in and out through ``pymunk.batch`` (one call per sub-step
for all bodies), so no Python runs per body per sub-step.

A fresh pymunk ``Space`` (holding the bodies that may touch, and the static obstacles) is built
for every step that needs contact resolution, so no contact cache or broad-phase history
carries over and a step is a pure function of the array state. That makes
:meth:`World.simulate` (used by the env's ``peek``) side-effect free and bit-identical to
:meth:`World.step`. The bodies and shapes themselves are kept for the episode and re-added,
as they carry nothing over: each space sets their position and velocity, pymunk clears forces
after every step, and the solver's bias velocity that a body holds after its last sub-step is
cleared by one more step of the bare bodies (:meth:`World._release`).

Native memory stays flat over any number of steps (``benchmarks/soak.py``): the
``pymunk.batch`` buffers that carry states and forces are made once per world and reused
(pymunk 7.4 never frees a ``Buffer``'s C arrays, so a new one per contact step leaked about
1 KiB a step, ≈ 17 MiB per 100 000 steps of 10 social-force humans), and a finished space's
collision-handler cycle is broken so that the space is freed at once
(:func:`_break_handler_cycles`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pymunk
import pymunk.batch as pb

from socnav_envs.core.checks import all_finite
from socnav_envs.core.config import WorldConfig
from socnav_envs.core.metrics import (
    min_distance_over_step,
    point_segment_distance,
)

ROBOT_TYPE = 1
HUMAN_TYPE = 2
OBSTACLE_TYPE = 3
#: pymunk shape group of kinematic humans: shapes of one group never touch each other.
KINEMATIC_GROUP = 1
COLLISION_SLOP_M = 1e-4
_POSITION = pb.BodyFields.POSITION
_VELOCITY = pb.BodyFields.VELOCITY
_FORCE = pb.BodyFields.FORCE
_STATE = _POSITION | _VELOCITY
_MIN = np.minimum.reduce  # the ufunc itself: no ndarray.min dispatch layers on the hot path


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


class World:
    """Robots and humans as discs in a plane with optional static obstacles.

    Args:
        config: physical parameters.
        obstacles: static polygons, each a (k, 2) vertex array (k == 2 is a wall segment).
    """

    def __init__(self, config: WorldConfig, obstacles: tuple[np.ndarray, ...] = ()) -> None:
        self.config = config
        self.obstacles = tuple(np.asarray(o, dtype=np.float64) for o in obstacles)
        self._segments = [
            (poly[i], poly[(i + 1) % len(poly)])
            for poly in self.obstacles
            for i in range(len(poly) if len(poly) > 2 else 1)
        ]
        self.num_robots = 0
        self.positions = np.zeros((0, 2))
        self.velocities = np.zeros((0, 2))
        self.radii = np.zeros(0)
        self.robot_headings = np.zeros(0)
        self._pool = []
        self._buffers: tuple[pb.Buffer, pb.Buffer, pb.Buffer] | None = None

    # ----------------------------------------------------------------------------- set-up
    def reset(
        self,
        robot_positions: np.ndarray,
        robot_headings: np.ndarray,
        human_positions: np.ndarray,
        robot_radii: np.ndarray | None = None,
        human_radii: np.ndarray | None = None,
        kinematic_humans: np.ndarray | None = None,
    ) -> None:
        """Start a new episode with one disc per robot and human (robots first), at rest.

        No pymunk state survives from the previous episode: pymunk spaces are built fresh from
        these arrays for every step that needs contact resolution. ``kinematic_humans`` ((n,)
        bool, default none): see :meth:`set_kinematic_humans`.
        """
        robot_positions = np.asarray(robot_positions, dtype=np.float64).reshape(-1, 2)
        human_positions = np.asarray(human_positions, dtype=np.float64).reshape(-1, 2)
        self.num_robots = len(robot_positions)
        num_humans = len(human_positions)
        if robot_radii is None:
            robot_radii = np.full(self.num_robots, self.config.robot_radius_m)
        if human_radii is None:
            human_radii = np.full(num_humans, self.config.human_radius_m)
        self.positions = np.vstack([robot_positions, human_positions]).astype(np.float64)
        self.velocities = np.zeros_like(self.positions)
        self.radii = np.concatenate([robot_radii, human_radii]).astype(np.float64)
        self.robot_headings = np.asarray(robot_headings, dtype=np.float64).reshape(-1).copy()
        self._radius_sums = self.radii[:, None] + self.radii[None]
        # Added to centre distances: edge gaps, with +inf on the diagonal (no self pairs).
        self._gap_offset = -self._radius_sums
        np.fill_diagonal(self._gap_offset, np.inf)
        self._kinematic = np.zeros(len(self.radii), dtype=bool)
        self._no_contact = np.zeros(self.num_robots, dtype=bool)
        self._no_contact.flags.writeable = False
        self._no_distance = np.full(self.num_robots, np.inf)
        self._no_distance.flags.writeable = False
        self._pool: list[tuple[pymunk.Body, pymunk.Circle] | None] = [None] * len(self.radii)
        # Sub-step travel bound per pair: robot pairs (any pair with a robot), human pairs.
        self._substep_bound = np.full(self._radius_sums.shape, self.config.max_substep_travel_m)
        self._substep_bound[self.num_robots :, self.num_robots :] = (
            self.config.human_substep_travel_m
        )
        if kinematic_humans is not None:
            self.set_kinematic_humans(kinematic_humans)

    def set_kinematic_humans(self, kinematic: np.ndarray) -> None:
        """Mark humans as kinematic ((n,) bool, every human's flag; robots never are).

        A kinematic human moves at its desired velocity whatever touches it (a pymunk
        kinematic body: contacts push the others, never it), and two kinematic humans never
        touch (their pairs are left out of the contact checks and share a pymunk shape group),
        so replayed pedestrians, who walk closer than two radii, keep their recorded tracks. A
        robot that touches one collides as with any human. The flags hold until the next
        :meth:`reset` or call; a world that never sets any steps exactly as before.
        """
        flags = np.zeros(len(self.radii), dtype=bool)
        flags[self.num_robots :] = np.asarray(kinematic, dtype=bool).reshape(self.num_humans)
        changed = np.flatnonzero(flags != self._kinematic)
        self._kinematic = flags
        offset = -self._radius_sums
        np.fill_diagonal(offset, np.inf)
        offset[np.ix_(flags, flags)] = np.inf
        self._gap_offset = offset
        for i in changed.tolist():
            self._pool[i] = None  # rebuilt with its new body type on next use

    def _body(self, i: int) -> tuple[pymunk.Body, pymunk.Circle]:
        """The pymunk body and disc of body ``i``, made on first use in an episode."""
        pair = self._pool[i]
        if pair is None:
            if self._kinematic[i]:
                body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            else:
                body = pymunk.Body(1.0, float("inf"))  # unit mass; discs do not spin
            shape = pymunk.Circle(body, float(self.radii[i]))
            if self._kinematic[i]:
                shape.filter = pymunk.ShapeFilter(group=KINEMATIC_GROUP)
            shape.collision_type = ROBOT_TYPE if i < self.num_robots else HUMAN_TYPE
            shape.friction = 0.0
            shape.elasticity = 0.0
            shape.body_index = i  # type: ignore[attr-defined]
            pair = self._pool[i] = (body, shape)
        return pair

    def _contact_space(self, idx: np.ndarray, start: np.ndarray) -> tuple[pymunk.Space, list]:
        """A fresh space holding the bodies ``idx`` (in that order) and the static obstacles.

        Built anew for every step that needs contact resolution, so no contact cache or
        broad-phase history carries over from one step to the next. ``start`` holds the
        bodies' ``pymunk.batch`` state records (position, velocity; see :meth:`_physics_step`);
        it is set before the shapes go in, so that the broad phase indexes every shape where
        its body is now, not where a pooled body was last.
        """
        space = pymunk.Space()
        space.collision_slop = COLLISION_SLOP_M
        space.iterations = 20
        space.damping = 0.0  # the velocity servo: v = f/m·h at every sub-step
        for a, b in self._segments:
            wall = pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0)
            wall.collision_type = OBSTACLE_TYPE
            wall.friction = 0.0
            space.add(wall)
        space.on_collision(ROBOT_TYPE, None, begin=self._on_robot_contact)
        objects = [part for i in idx.tolist() for part in self._body(i)]
        space.add(*objects[0::2])
        state = self._batch_buffers()[0]
        state.set_float_buf(start)
        pb.set_space_bodies(space, _STATE, state)
        space.add(*objects[1::2])
        return space, objects

    def _on_robot_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        a, b = arbiter.shapes
        ia = getattr(a, "body_index", -1)
        ib = getattr(b, "body_index", -1)
        self._contacts.add((ia, ib))
        self._contacts.add((ib, ia))

    def _release(self, space: pymunk.Space, objects: list) -> None:
        """Free the bodies of a finished step for the next step's space.

        After its last sub-step a body still holds the contact solver's bias velocity (its
        position correction), which pymunk clears only in the body's next position update and
        cannot reset otherwise. So the shapes (and with them every contact) go first, one more
        step of the bare bodies clears it, and then the bodies go; the next space sets their
        position and velocity anew.
        """
        space.remove(*objects[1::2])
        space.step(1.0)
        space.remove(*objects[0::2])
        _break_handler_cycles(space)

    def _batch_buffers(self) -> tuple[pb.Buffer, pb.Buffer, pb.Buffer]:
        """The world's ``pymunk.batch`` buffers: (state in, forces in, records out).

        Made on first use and kept (see the module docstring: pymunk never frees a buffer).
        The two input buffers only ever point at numpy arrays (``set_float_buf``); the output
        buffer only ever grows its own C array, cleared before each use.
        """
        buffers = getattr(self, "_buffers", None)
        if buffers is None:
            buffers = self._buffers = (pb.Buffer(), pb.Buffer(), pb.Buffer())
        return buffers

    def __getstate__(self) -> dict:
        # pymunk bodies and buffers are rebuilt on demand: a pickled world holds only arrays.
        state = dict(self.__dict__)
        state["_pool"] = [None] * len(self._pool)
        state["_buffers"] = None
        return state

    # ----------------------------------------------------------------------------- stepping
    @property
    def num_humans(self) -> int:
        return len(self.positions) - self.num_robots

    def step(
        self, robot_velocities: np.ndarray, human_velocities: np.ndarray, robot_headings=None
    ) -> StepOutcome:
        """Integrate one control step and commit it. See :meth:`simulate`."""
        outcome = self.simulate(
            np.asarray(robot_velocities, dtype=np.float64)[None],
            human_velocities,
            None if robot_headings is None else np.asarray(robot_headings)[None],
        )[0]
        self.commit(outcome)
        return outcome

    def commit(self, outcome: StepOutcome) -> None:
        self.positions = outcome.positions
        self.velocities = outcome.velocities
        self.robot_headings = outcome.robot_headings

    def simulate(
        self,
        robot_velocities: np.ndarray,
        human_velocities: np.ndarray,
        robot_headings: np.ndarray | None = None,
    ) -> list[StepOutcome]:
        """Integrate one step for a batch of B candidate robot velocities, without side effects.

        Args:
            robot_velocities: (B, R, 2) desired robot velocities per candidate.
            human_velocities: (n, 2) desired human velocities (shared by all candidates).
            robot_headings: (B, R) robot headings after the step (default: unchanged).

        Returns:
            One :class:`StepOutcome` per candidate.
        """
        dt = self.config.time_step_s
        rv = np.asarray(robot_velocities, dtype=np.float64).reshape(-1, self.num_robots, 2)
        hv = np.asarray(human_velocities, dtype=np.float64).reshape(self.num_humans, 2)
        if not all_finite(rv, hv):
            raise ValueError("desired velocities must be finite (got NaN or inf)")
        batch = rv.shape[0]
        if robot_headings is None:
            headings = np.broadcast_to(self.robot_headings, (batch, self.num_robots)).copy()
        else:
            headings = np.asarray(robot_headings, dtype=np.float64).reshape(batch, -1)
        R = self.num_robots
        pos = self.positions
        radii = self.radii
        margin = self.config.contact_margin_m
        offset = self._gap_offset
        if batch == 1:
            # One candidate (a step): every pair at once, no per-candidate bookkeeping.
            v = np.concatenate([rv[0], hv])
            full = min_distance_over_step(pos[:, None], v[:, None], pos[None], v[None], dt)
            full += offset
            if _MIN(full, axis=None) < margin or (
                self._segments and self._near_wall(pos, v, radii)
            ):
                return [self._physics_step(v, headings[0], full)]
            return [self._free_flight(v, headings[0], full[:R])]
        # Human-human pairs do not depend on the candidate: check them once.
        hh_contact = False
        hp = pos[R:]
        gap = min_distance_over_step(hp[:, None], hv[:, None], hp[None], hv[None], dt)
        gap += offset[R:, R:]
        if self.num_humans > 1:
            hh_contact = bool(gap.min() < margin)
        vel_all = np.concatenate([rv, np.broadcast_to(hv, (batch, *hv.shape))], axis=1)
        rd = min_distance_over_step(
            pos[None, :R, None], rv[:, :, None], pos[None, None], vel_all[:, None], dt
        )
        gaps = rd + offset[:R]  # (B, R, m)
        contact = gaps.reshape(batch, -1).min(axis=1) < margin
        shared: dict[int, StepOutcome] = {}
        if hh_contact or self._near_wall(pos[R:], hv, radii[R:]):
            contact[:] = True
            shared = self._crowd_contacts(rv, hv, gap, gaps, headings)
        outcomes = []
        for b in range(batch):
            if b in shared:
                outcomes.append(shared[b])
            elif contact[b] or (self._segments and self._near_wall(pos[:R], rv[b], radii[:R])):
                outcomes.append(self._physics_step(vel_all[b], headings[b]))
            else:
                outcomes.append(self._free_flight(vel_all[b].copy(), headings[b], gaps[b]))
        return outcomes

    def _free_flight(
        self, vel: np.ndarray, headings: np.ndarray, robot_gaps: np.ndarray
    ) -> StepOutcome:
        """The outcome of a step without contacts: ``p + v dt`` for every body.

        ``vel`` (m, 2) becomes the outcome's velocities (pass an array of its own);
        ``robot_gaps`` (R, m) are the robots' minimum edge gaps to every body over the step.
        """
        R = self.num_robots
        return StepOutcome(
            positions=self.positions + vel * self.config.time_step_s,
            velocities=vel,
            robot_headings=headings.copy(),
            min_human_distance=(
                _MIN(robot_gaps[:, R:], axis=1) if self.num_humans else self._no_distance
            ),
            min_robot_distance=_MIN(robot_gaps[:, :R], axis=1) if R > 1 else self._no_distance,
            collided=self._no_contact,
            collided_with_robot=self._no_contact,
            physics=False,
        )

    def _near_wall(self, positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray) -> bool:
        if not self._segments or len(positions) == 0:
            return False
        travel = np.linalg.norm(velocities, axis=1) * self.config.time_step_s
        for a, b in self._segments:
            dist = point_segment_distance(positions, a, b)
            if np.any(dist - travel - radii < self.config.contact_margin_m):
                return True
        return False

    def _contact_plan(
        self, vel: np.ndarray, touch_gap: np.ndarray, first: int = 0
    ) -> tuple[int, np.ndarray, np.ndarray, float]:
        """Sub-step count and the bodies that take part in contact resolution.

        ``touch_gap`` (m, m) is every pair's minimum edge-to-edge distance over the step in
        free flight (+inf on the diagonal). A body is simulated by pymunk when it may come
        within ``contact_margin_m`` of another body (or a wall) during the step, or of such a
        body after being pushed (a push moves a body at most by the pusher's travel). Every
        other body flies free, exactly. Sub-steps are chosen so that no pair that touches in
        free flight closes by more than ``max_substep_travel_m`` (robot pairs) or
        ``human_substep_travel_m`` (human pairs) per sub-step.

        ``first`` plans for the bodies ``first..`` alone (``vel`` and ``touch_gap`` are theirs):
        the crowd's plan of a step in which no robot comes near anything, which every such
        candidate of :meth:`simulate` shares (:meth:`_crowd_contacts`).

        Returns:
            ``(substeps, active, touching, push)``: the sub-step count, the simulated bodies,
            those of them that touch a body or a wall in free flight, and the largest travel
            of those (m) that can push a neighbour.
        """
        cfg = self.config
        pos, dt, margin = self.positions[first:], cfg.time_step_s, cfg.contact_margin_m
        radii, radius_sums = self.radii[first:], self._radius_sums[first:, first:]
        touch = touch_gap < margin
        dv = vel[:, None] - vel[None]
        closing = np.hypot(dv[..., 0], dv[..., 1])
        bound = self._substep_bound[first:, first:]
        max_rate = float((closing[touch] / bound[touch]).max(initial=0.0))
        active = touch.any(axis=1)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        for a, b in self._segments:  # bodies close on a wall at their own speed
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
        return max(1, math.ceil(max_rate * dt)), active, touching, push

    def _physics_step(
        self, vel: np.ndarray, headings: np.ndarray, touch_gap: np.ndarray | None = None
    ) -> StepOutcome:
        """Integrate a step with contacts; ``touch_gap``: the free-flight gaps (see
        :meth:`_contact_plan`), computed here when not given."""
        dt = self.config.time_step_s
        R = self.num_robots
        if touch_gap is None:
            pos = self.positions
            touch_gap = min_distance_over_step(pos[:, None], vel[:, None], pos[None], vel[None], dt)
            touch_gap += self._gap_offset
        substeps, active, _, _ = self._contact_plan(vel, touch_gap)
        if not active.any():  # (only a wall check can flag a step with no body near one)
            active[:R] = True
        track, velocities = self._resolve(vel, np.flatnonzero(active), substeps)
        return self._contact_outcomes(track[None], velocities[None], headings[None], substeps)[0]

    def _resolve(
        self, vel: np.ndarray, idx: np.ndarray, substeps: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """pymunk's integration of the bodies ``idx`` over ``substeps`` sub-steps, every other
        body flying free at ``vel``; records the robots' contacts in ``self._contacts``.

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
        pad = np.zeros((1 if self._segments else 0, 2))
        start = np.hstack([np.vstack([self.positions[idx], pad]), np.vstack([v, pad])]).ravel()
        push = np.vstack([v / h, pad]).ravel()  # unit mass
        space, objects = self._contact_space(idx, start)
        _, forces, out = self._batch_buffers()
        forces.set_float_buf(push)
        out.clear()
        # Free flyers move straight; pymunk moves the rest, recording each sub-step.
        track = self._free_track(vel, substeps)
        for _ in range(substeps):
            pb.set_space_bodies(space, _FORCE, forces)  # pymunk clears forces after a step
            space.step(h)
            pb.get_space_bodies(space, _POSITION, out)  # appends this sub-step's positions
        track[1:, idx] = np.frombuffer(out.float_buf()).reshape(substeps, -1, 2)[:, :n]
        out.clear()
        pb.get_space_bodies(space, _VELOCITY, out)
        velocities = vel.copy()
        velocities[idx] = np.frombuffer(out.float_buf()).reshape(-1, 2)[:n]
        self._release(space, objects)
        return track, velocities

    def _free_track(self, vel: np.ndarray, substeps: int, bodies: slice = slice(None)):
        """(..., substeps + 1, k, 2) free-flight positions of ``bodies`` at the sub-step bounds,
        for their velocities ``vel`` (..., k, 2) (leading axes: candidates)."""
        frac = np.linspace(0.0, 1.0, substeps + 1)[:, None, None]
        return self.positions[bodies] + frac * (vel * self.config.time_step_s)[..., None, :, :]

    def _contact_outcomes(
        self,
        tracks: np.ndarray,
        velocities: np.ndarray,
        headings: np.ndarray,
        substeps: int,
    ) -> list[StepOutcome]:
        """The outcomes of B integrated steps, (B, substeps + 1, m, 2) ``tracks`` and (B, m, 2)
        end ``velocities``, with the robot contacts pymunk recorded (``self._contacts``)."""
        R = self.num_robots
        h = self.config.time_step_s / substeps
        # Exact minimum distances within each sub-step (constant velocity over a sub-step).
        seg_vel = np.diff(tracks, axis=1) / h
        d = min_distance_over_step(
            tracks[:, :-1, :R, None],
            seg_vel[:, :, :R, None],
            tracks[:, :-1, None],
            seg_vel[:, :, None],
            h,
        )
        min_all = d.min(axis=1) - self._radius_sums[:R]  # (B, R, m)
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
            min_h = gaps[:, R:].min(axis=1) if self.num_humans else self._no_distance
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

    def _crowd_contacts(
        self,
        rv: np.ndarray,
        hv: np.ndarray,
        hh_gap: np.ndarray,
        robot_gaps: np.ndarray,
        headings: np.ndarray,
    ) -> dict[int, StepOutcome]:
        """The outcomes of the candidates of :meth:`simulate` whose robots take no part in the
        crowd's contacts, all from one pymunk integration of the crowd.

        When humans touch each other (or a wall) every candidate needs contact resolution, yet
        a candidate whose robots come near nothing leaves pymunk the same bodies, velocities
        and sub-steps: the crowd's own plan (:meth:`_contact_plan` on the humans). Its outcome
        is that integration with the robots flying free, bit for bit what
        :meth:`_physics_step` gives it alone. The other candidates are not in the result.

        Args:
            rv: (B, R, 2) candidate robot velocities; ``hv``: (n, 2) human velocities.
            hh_gap: (n, n) free-flight edge gaps of the human pairs (+inf on the diagonal).
            robot_gaps: (B, R, m) free-flight edge gaps of the robots to every body.
            headings: (B, R) robot headings after the step.
        """
        cfg = self.config
        R, dt, margin = self.num_robots, cfg.time_step_s, cfg.contact_margin_m
        substeps, crowd, touching, push = self._contact_plan(hv, hh_gap, first=R)
        if not crowd.any():
            return {}
        free = robot_gaps.reshape(len(rv), -1).min(axis=1) >= margin  # robots touch nothing
        pos = self.positions
        speed = np.hypot(rv[..., 0], rv[..., 1])  # (B, R)
        for a, b in self._segments:  # ... and near no wall
            wall = point_segment_distance(pos[:R], a, b) - self.radii[:R] < speed * dt + margin
            free &= ~wall.any(axis=1)
        if touching.any():  # ... and cannot be pushed into, nor push, a touching human
            near = pos[R:][touching]
            dp = pos[:R, None] - near[None]
            gap = np.hypot(dp[..., 0], dp[..., 1]) - self._radius_sums[:R, R:][:, touching]
            dv = rv[:, :, None] - hv[touching][None, None]
            closing = np.hypot(dv[..., 0], dv[..., 1])  # (B, R, k)
            free &= ~(gap[None] < closing * dt + push + margin).any(axis=(1, 2))
        cands = np.flatnonzero(free)
        if len(cands) == 0:
            return {}
        vel = np.concatenate([rv[cands[0]], hv])
        track, velocities = self._resolve(vel, R + np.flatnonzero(crowd), substeps)
        tracks = np.repeat(track[None], len(cands), axis=0)
        tracks[:, :, :R] = self._free_track(rv[cands], substeps, slice(0, R))
        ends = np.repeat(velocities[None], len(cands), axis=0)
        ends[:, :R] = rv[cands]
        outcomes = self._contact_outcomes(tracks, ends, headings[cands], substeps)
        return dict(zip(cands.tolist(), outcomes))
