"""The interface every human motion model implements.

A human policy maps the crowd state to the *desired* velocity of the humans it drives. The
:class:`~socnav_envs.core.world.World` then integrates all bodies with pymunk (which resolves
contacts), so a policy never moves bodies itself. Policies are pure functions of the state they
are given (plus what they set up in :meth:`HumanPolicy.reset`), which is what makes episodes
reproducible and the env's side-effect-free ``peek`` possible.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from socnav_envs.core.checks import all_finite


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


#: Shared empty defaults (read-only, so no state can leak between snapshots through them).
_NO_XY = _read_only(np.zeros((0, 2)))
_NO_RADII = _read_only(np.zeros(0))
_NO_IDS = _read_only(np.zeros(0, dtype=np.int64))


@dataclass(frozen=True)
class CrowdState:
    """A read-only snapshot of everything a human policy may look at.

    All arrays are ``float64``; positions in metres, velocities in m/s, world frame.

    Attributes:
        positions: (n, 2) human centres.
        velocities: (n, 2) human velocities at the start of the step.
        goals: (n, 2) current human goals.
        radii: (n,) human radii.
        v_pref: (n,) preferred (maximum) human speeds.
        robot_position: (2,) robot centre.
        robot_velocity: (2,) robot velocity at the start of the step.
        robot_radius: robot radius.
        robot_visible: whether humans perceive (and avoid) the robot.
        obstacles: static obstacles, each a (k, 2) array of polygon vertices in counter-clockwise
            order (k == 2 is a wall segment).
        time_step_s: control step length.
        extra_agents_positions: (m, 2) other visible agents (e.g. robots of the multi-robot env),
            treated like the robot. Empty by default.
        extra_agents_velocities: (m, 2).
        extra_agents_radii: (m,).
        group_ids: (n,) int group of each human (humans sharing an id >= 0 walk together,
            -1: alone), or empty (the default) when nobody is in a group.
    """

    positions: np.ndarray
    velocities: np.ndarray
    goals: np.ndarray
    radii: np.ndarray
    v_pref: np.ndarray
    robot_position: np.ndarray
    robot_velocity: np.ndarray
    robot_radius: float
    robot_visible: bool
    obstacles: tuple[np.ndarray, ...] = ()
    time_step_s: float = 0.25
    extra_agents_positions: np.ndarray = field(default_factory=lambda: _NO_XY)
    extra_agents_velocities: np.ndarray = field(default_factory=lambda: _NO_XY)
    extra_agents_radii: np.ndarray = field(default_factory=lambda: _NO_RADII)
    group_ids: np.ndarray = field(default_factory=lambda: _NO_IDS)

    @property
    def num_humans(self) -> int:
        return int(self.positions.shape[0])

    @classmethod
    def constant_parts(cls, **values) -> dict:
        """The fields that stay fixed from step to step (every field but those of
        :meth:`assemble`), checked by name, for :meth:`assemble`: an episode builds them once
        and again only when one of them changes.

        Raises:
            TypeError: a missing or unknown field name.
        """
        if set(values) != _CONSTANT_FIELDS:
            missing = sorted(_CONSTANT_FIELDS - set(values))
            unknown = sorted(set(values) - _CONSTANT_FIELDS)
            raise TypeError(f"constant_parts: missing fields {missing}, unknown fields {unknown}")
        return values

    @classmethod
    def assemble(
        cls,
        constant: dict,
        positions: np.ndarray,
        velocities: np.ndarray,
        goals: np.ndarray,
        robot_position: np.ndarray,
        robot_velocity: np.ndarray,
        extra_agents_positions: np.ndarray,
        extra_agents_velocities: np.ndarray,
    ) -> CrowdState:
        """The state of these moving parts and the ``constant`` ones (:meth:`constant_parts`):
        the object the constructor builds with the same values (it checks nothing either),
        filled by one dictionary update instead of fifteen frozen-field assignments (a third of
        the cost, on the step's hot path)."""
        state = object.__new__(cls)
        fields = state.__dict__
        fields.update(constant)
        fields["positions"] = positions
        fields["velocities"] = velocities
        fields["goals"] = goals
        fields["robot_position"] = robot_position
        fields["robot_velocity"] = robot_velocity
        fields["extra_agents_positions"] = extra_agents_positions
        fields["extra_agents_velocities"] = extra_agents_velocities
        return state

    def visible_agents(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and radii of the non-human agents the humans perceive."""
        if self.robot_visible and len(self.extra_agents_radii) == 0:
            return (
                self.robot_position[None],
                self.robot_velocity[None],
                np.array([self.robot_radius]),
            )
        if not self.robot_visible:
            return (
                self.extra_agents_positions,
                self.extra_agents_velocities,
                self.extra_agents_radii,
            )
        return (
            np.vstack([self.robot_position[None, :], self.extra_agents_positions]),
            np.vstack([self.robot_velocity[None, :], self.extra_agents_velocities]),
            np.concatenate([[self.robot_radius], self.extra_agents_radii]),
        )


#: The fields of :meth:`CrowdState.constant_parts`: every field but the moving ones that
#: :meth:`CrowdState.assemble` takes (so a new field must be given to ``constant_parts``).
_CONSTANT_FIELDS = frozenset(f.name for f in fields(CrowdState)) - frozenset(
    inspect.signature(CrowdState.assemble).parameters
)


#: No agent rows (crowds that see no robot and no other agent).
_NO_AGENTS = np.zeros((0, 2))


def stack_visible_agents(
    states: Sequence[CrowdState],
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """The visible agents of many crowd states one state after the other, each state's rows as
    :meth:`CrowdState.visible_agents` gives them (the robot when visible, then the other
    agents): (A, 2) positions, (A, 2) velocities, and how many rows each state has. One stack of
    the robots when every crowd sees its robot and nobody else (the batched kernels' inputs)."""
    if all(s.robot_visible and not len(s.extra_agents_radii) for s in states):
        # (np.concatenate and a reshape: np.array of the list's array at a third of its cost)
        positions = np.concatenate([s.robot_position for s in states]).reshape(-1, 2)
        velocities = np.concatenate([s.robot_velocity for s in states]).reshape(-1, 2)
        return positions, velocities, [1] * len(states)
    pos_parts, vel_parts, counts = [], [], []
    for s in states:
        if s.robot_visible:
            pos_parts.append(s.robot_position[None])
            vel_parts.append(s.robot_velocity[None])
        if len(s.extra_agents_radii):
            pos_parts.append(s.extra_agents_positions)
            vel_parts.append(s.extra_agents_velocities)
        counts.append(int(s.robot_visible) + len(s.extra_agents_radii))
    if not pos_parts:
        return _NO_AGENTS, _NO_AGENTS, counts
    return (
        np.concatenate(pos_parts).reshape(-1, 2),
        np.concatenate(vel_parts).reshape(-1, 2),
        counts,
    )


class CrowdArrays(NamedTuple):
    """A crowd's moving inputs as the world holds them, for the models that read only arrays
    (:meth:`HumanPolicy.checked_crowd_velocities`; ORCA's ``numba`` backend): no
    :class:`CrowdState` is built. The humans are the bodies from ``first_human`` on, the
    agents they perceive (what :meth:`CrowdState.visible_agents` gives: the robot, then the
    other robots) the first ``num_agents`` bodies.

    Attributes:
        positions: (m, 2) every body's centre, robots first (the world's array).
        velocities: (m, 2) every body's velocity at the start of the step.
        first_human: the first human's body row (the robots before it).
        num_agents: how many bodies from row 0 the humans perceive (0 when the robots are
            hidden).
        targets: (n, 2) where each human heads now (``CrowdState.goals``).
        v_pref: (n,) preferred (maximum) human speeds.
        time_step_s: control step length.
    """

    positions: np.ndarray
    velocities: np.ndarray
    first_human: int
    num_agents: int
    targets: np.ndarray
    v_pref: np.ndarray
    time_step_s: float

    @property
    def num_humans(self) -> int:
        return int(self.positions.shape[0]) - self.first_human


class HumanPolicy(ABC):
    """A motion model for a subset of the crowd.

    One instance per episode drives the humans whose indices it is given; several policies can
    share a crowd (mixtures). Subclasses must not keep random state of their own: everything
    random comes from the ``rng`` passed to :meth:`reset`.
    """

    #: Registry name, also used by the renderer to colour humans.
    name: str = "base"

    def reset(self, state: CrowdState, indices: np.ndarray, rng: np.random.Generator) -> None:
        """Prepare for a new episode. ``indices`` are the humans this policy drives."""
        self.indices = np.asarray(indices, dtype=np.int64)

    @abstractmethod
    def velocities(self, state: CrowdState) -> np.ndarray:
        """Desired velocities, shape (len(self.indices), 2), for the humans this policy drives.

        Must be a pure function of ``state`` (and of what ``reset`` set up): calling it twice on
        the same state returns the same array.
        """

    def checked_velocities(self, state: CrowdState) -> tuple[np.ndarray, bool]:
        """:meth:`velocities` as a float64 (len(indices), 2) array, and whether every entry is
        finite (what the episode checks before it uses them). A model whose compiled call
        already knows the answer overrides this to spare the second pass."""
        vel = np.asarray(self.velocities(state), dtype=np.float64).reshape(len(self.indices), 2)
        return vel, all_finite(vel)

    def checked_crowd_velocities(self, crowd: CrowdArrays) -> tuple[np.ndarray, bool] | None:
        """:meth:`checked_velocities` of the state that ``crowd`` describes, computed from its
        arrays, or ``None`` (the default) when the model needs the :class:`CrowdState`: the
        caller then builds it and calls :meth:`checked_velocities`. A model that reads only
        positions, velocities, targets and speeds overrides this (the same values as from the
        state, bit for bit)."""
        return None
