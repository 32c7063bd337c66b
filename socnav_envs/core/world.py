"""The simulator: robots and humans as discs in a plane, static obstacles as walls.

Numpy arrays hold the state (positions, velocities, headings). Each control step every body
is given a desired velocity by its controller. Over the step the exact minimum distance of
every pair of bodies under constant velocity is computed first:

* if no pair can come within ``contact_margin_m`` of touching (and no body nears a wall), the
  step is free flight, p + v dt (the pair check and free flight of one command in a compiled
  kernel, :func:`simulate_group`, the same bytes as the NumPy computation of a candidate
  batch);
* otherwise the step goes to the world's contact solver
  (:class:`~socnav_envs.core.contacts.ContactSolver`, ``World.contacts``): pymunk, with enough
  sub-steps that no pair closes by more than ``max_substep_travel_m`` per sub-step and a
  velocity servo, so bodies push each other instead of passing through. Robot contacts are
  recorded by pymunk's collision handler, and the minimum distance is taken exactly within
  each sub-step (docs in :mod:`socnav_envs.core.contacts`).

Every step is a pure function of the array state (the solver builds a fresh pymunk space for
each contact step), so :meth:`World.simulate` (used by the env's ``peek``) is side-effect free
and bit-identical to :meth:`World.step`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from socnav_envs.core.checks import all_finite
from socnav_envs.core.config import WorldConfig
from socnav_envs.core.contacts import ContactSolver, StepOutcome
from socnav_envs.core.metrics import (
    min_distance_over_step,
    point_segment_distance,
)

#: ``StepOutcome`` is the contact solver's and the world's result type (re-exported here).
__all__ = ["StepOutcome", "World"]

_MIN = np.minimum.reduce  # the ufunc itself: no ndarray.min dispatch layers on the hot path


class World:
    """Robots and humans as discs in a plane with optional static obstacles.

    Args:
        config: physical parameters.
        obstacles: static polygons, each a (k, 2) vertex array (k == 2 is a wall segment).
        compiled: whether a one-command step (the single env's) runs the compiled pair check
            and free flight of the vector env (:func:`simulate_group`,
            imports numba on the first step) or the NumPy one, and whether the contact solver
            plans and measures in compiled calls; the same bytes either way.
            The episode turns it off with ``orca={"backend": "pyrvo"}``, the configuration
            that imports no numba.

    Attributes:
        contacts: the :class:`~socnav_envs.core.contacts.ContactSolver` that integrates the
            steps with a possible contact (its counters tell how many ran).
    """

    def __init__(
        self, config: WorldConfig, obstacles: tuple[np.ndarray, ...] = (), compiled: bool = True
    ) -> None:
        self.config = config
        self.obstacles = tuple(np.asarray(o, dtype=np.float64) for o in obstacles)
        self._segments = [
            (poly[i], poly[(i + 1) % len(poly)])
            for poly in self.obstacles
            for i in range(len(poly) if len(poly) > 2 else 1)
        ]
        self.contacts = ContactSolver(config, self._segments, compiled)
        self.compiled = compiled
        self.num_robots = 0
        self.positions = np.zeros((0, 2))
        self.velocities = np.zeros((0, 2))
        self.radii = np.zeros(0)
        self.robot_headings = np.zeros(0)
        self.shape_key = (0, 0, config.time_step_s, config.contact_margin_m)

    @property
    def compiled(self) -> bool:
        """Whether the step runs the compiled kernels (the constructor's ``compiled``; the
        contact solver follows it)."""
        return self._compiled

    @compiled.setter
    def compiled(self, value: bool) -> None:
        self._compiled = self.contacts.compiled = bool(value)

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
        #: What worlds stepped in one compiled call share: (bodies, robots, step, margin).
        self.shape_key = (
            len(self.radii), self.num_robots, self.config.time_step_s,
            self.config.contact_margin_m,
        )  # fmt: skip
        self.contacts.reset(self.radii, self.num_robots)
        m = len(self.radii)
        #: The one-world free-flight outputs that no outcome keeps (:func:`simulate_group`):
        #: the pair gaps, whether they are exact, their minimum.
        self._flight_scratch = _flight_buffers(1, m, self.num_robots)[:3]
        self._radius_sums = self.contacts.radius_sums
        # Added to centre distances: edge gaps, with +inf on the diagonal (no self pairs).
        self._gap_offset = -self._radius_sums
        np.fill_diagonal(self._gap_offset, np.inf)
        self._kinematic = np.zeros(len(self.radii), dtype=bool)
        self._no_contact = np.zeros(self.num_robots, dtype=bool)
        self._no_contact.flags.writeable = False
        self._no_distance = np.full(self.num_robots, np.inf)
        self._no_distance.flags.writeable = False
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
        self._kinematic = flags
        offset = -self._radius_sums
        np.fill_diagonal(offset, np.inf)
        offset[np.ix_(flags, flags)] = np.inf
        self._gap_offset = offset
        self.contacts.set_kinematic(flags)

    @property
    def kinematic_humans(self) -> np.ndarray:
        """(n,) bool, which humans are kinematic now (:meth:`set_kinematic_humans`); a copy."""
        return self._kinematic[self.num_robots :].copy()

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
        R = self.num_robots
        rv = np.asarray(robot_velocities, dtype=np.float64).reshape(-1, R, 2)
        if len(rv) == 1 and self.compiled:
            # One candidate (a step): the compiled pair check and free flight of the vector
            # env's worlds (the same float64 operations as the NumPy ones below; the kernel
            # also checks that the velocities are finite).
            hv = np.asarray(human_velocities, dtype=np.float64).reshape(1, -1, 2)
            if robot_headings is None:
                headings = self.robot_headings[None]
            else:
                headings = np.asarray(robot_headings, dtype=np.float64).reshape(1, -1)
            return simulate_group([self], rv, hv, headings)
        dt = self.config.time_step_s
        hv = np.asarray(human_velocities, dtype=np.float64).reshape(self.num_humans, 2)
        batch = rv.shape[0]
        if not all_finite(rv, hv):
            raise ValueError("desired velocities must be finite (got NaN or inf)")
        if robot_headings is None:
            headings = np.broadcast_to(self.robot_headings, (batch, self.num_robots)).copy()
        else:
            headings = np.asarray(robot_headings, dtype=np.float64).reshape(batch, -1)
        pos = self.positions
        radii = self.radii
        margin = self.config.contact_margin_m
        offset = self._gap_offset
        if batch == 1:
            # The same in NumPy: every pair at once, no per-candidate bookkeeping.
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
            shared = self.contacts.crowd_step(pos, rv, hv, gap, gaps, headings)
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

    def _physics_step(
        self, vel: np.ndarray, headings: np.ndarray, touch_gap: np.ndarray | None = None
    ) -> StepOutcome:
        """A step with a possible contact, by the contact solver (:meth:`ContactSolver.step
        <socnav_envs.core.contacts.ContactSolver.step>`); ``touch_gap``: the free-flight
        edge gaps of every pair (+inf on the diagonal), computed here when not given."""
        if touch_gap is None:
            pos = self.positions
            dt = self.config.time_step_s
            touch_gap = min_distance_over_step(pos[:, None], vel[:, None], pos[None], vel[None], dt)
            touch_gap += self._gap_offset
        return self.contacts.step(self.positions, vel, headings, touch_gap)


def _free_flight(
    pos: np.ndarray, v: np.ndarray, offset: np.ndarray, dt: float, R: int, margin: float,
    exact_all: bool = False,
):  # fmt: skip
    """The pair gaps ``pair_distances_over_step(pos, v, dt) + offset`` (G, m, m) and whether each
    world's are all exact (G,), their world minima (G,) (exact where below ``margin``), the
    robots' nearest-human and nearest-robot gaps (G, R) and the free-flight positions
    ``pos + v * dt``, in one compiled call (:func:`socnav_envs.core.worlds_jit.free_flight`:
    the same operations, the same bytes; human pairs clearly farther than ``margin`` apart are
    left out unless ``exact_all``)."""
    from socnav_envs.core import worlds_jit  # imports numba

    out = _flight_buffers(*pos.shape[:2], R)
    worlds_jit.free_flight(pos, v, offset, float(dt), R, float(margin), exact_all, *out)
    return out


def _flight_buffers(
    G: int, m: int, R: int, scratch: tuple[np.ndarray, ...] | None = None
) -> tuple[np.ndarray, ...]:
    """The free-flight kernels' outputs for G worlds of m bodies and R robots: the pair gaps
    (G, m, m), whether each world's are exact (G,), their minima (G,), the robots' nearest-human
    and nearest-robot gaps (G, R) each, the moved positions (G, m, 2). ``scratch``: the first
    three to reuse (the outputs no outcome keeps: a one-world step passes the world's own
    scratch arrays), else new ones."""
    if scratch is None:
        scratch = (np.empty((G, m, m)), np.empty(G, dtype=bool), np.empty(G))
    return (*scratch, np.empty((G, R)), np.empty((G, R)), np.empty((G, m, 2)))


#: :mod:`socnav_envs.core.worlds_jit` once a compiled step has imported it (it imports numba).
_JIT: list = [None]


def _load_jit():
    from socnav_envs.core import worlds_jit

    _JIT[0] = worlds_jit
    return worlds_jit


def simulate_group(
    worlds: Sequence[World],
    robot_velocities: np.ndarray,
    human_velocities: np.ndarray,
    robot_headings: np.ndarray,
) -> list[StepOutcome]:
    """:func:`simulate_worlds` of G worlds of one shape (bodies, robots, time step, margin):
    their pair checks and free flight in one compiled call, a world with a possible contact
    its own pymunk step (imports numba). ``World.simulate`` of one command is this with G = 1.

    A free-flight outcome's arrays are rows of the group's arrays (positions, velocities,
    headings and distances: one allocation each for the group, no copy per world).

    Args:
        worlds: G worlds of one shape.
        robot_velocities: (G, R, 2) float64 desired robot velocities.
        human_velocities: (G, n, 2) float64 desired human velocities.
        robot_headings: (G, R) float64 robot headings after the step.

    Raises:
        ValueError: a desired velocity that is not finite (checked in the compiled call).
    """
    rv, hv = robot_velocities, human_velocities
    first = worlds[0]
    R, n = first.num_robots, first.num_humans
    dt, margin = first.config.time_step_s, first.config.contact_margin_m
    G = len(worlds)
    m = R + n
    if G == 1:  # (views, no copies; the outputs read only here are the world's own)
        pos, offset = first.positions[None], first._gap_offset[None]
        scratch = first._flight_scratch
        if scratch[0].shape[1] != m or offset.shape[1] != m:  # (never written out of bounds)
            raise ValueError(
                f"the world holds {m} bodies but was reset with {scratch[0].shape[1]}: set "
                "its bodies by reset(), not by assigning positions of another size"
            )
    else:
        # (np.concatenate and a reshape: np.array of the list's array at a third of its cost)
        pos = np.concatenate([w.positions for w in worlds]).reshape(G, m, 2)
        offset = np.concatenate([w._gap_offset for w in worlds]).reshape(G, m, m)
        scratch = None
    worlds_jit = _JIT[0] or _load_jit()
    v = np.empty((G, m, 2))
    full, exact, lowest, min_h, min_r, moved = _flight_buffers(G, m, R, scratch)
    if not worlds_jit.free_flight_step(
        pos, rv, hv, offset, float(dt), R, float(margin), v, full, exact, lowest, min_h, min_r,
        moved,
    ):  # fmt: skip
        raise ValueError("desired velocities must be finite (got NaN or inf)")
    headings = robot_headings.copy()  # (the outcomes' rows: one copy for the group)
    min_h = min_h if n else None
    min_r = min_r if R > 1 else None
    outcomes = []
    for g, low in enumerate(lowest.tolist()):
        w = worlds[g]
        if low < margin or (w._segments and w._near_wall(pos[g], v[g], w.radii)):
            gaps = full[g]
            if not exact[g]:  # the contact step reads every pair's exact gap
                gaps = _free_flight(
                    pos[g : g + 1], v[g : g + 1], offset[g : g + 1], dt, R, margin, True
                )[0][0]
            outcomes.append(w._physics_step(v[g], headings[g], gaps))
            continue
        no_distance, no_contact = w._no_distance, w._no_contact
        outcomes.append(
            StepOutcome(  # (positional: a third of the keyword call's cost)
                moved[g],
                v[g],
                headings[g],
                no_distance if min_h is None else min_h[g],
                no_distance if min_r is None else min_r[g],
                no_contact,
                no_contact,
                False,
            )
        )
    return outcomes
