"""Robot action spaces and kinematics: action -> velocity, and constant-velocity propagation.

Shared by the env and by the agents' lookahead, so the two can never drift apart.

Discrete holonomic actions (paper): 5 speeds x 16 headings, exponentially spaced speeds
``v_k = (e^(k/5) - 1) / (e - 1) * v_pref`` for k = 1..5 and world-frame headings
``theta_j = 2*pi*j/16``. Action index ``a = (k - 1) * 16 + j``.

Discrete unicycle actions (reference code): the same 5 speeds x 16 rotations evenly spaced in
``[-max_rotation, max_rotation]`` relative to the current heading, plus a final stop action
(index 80), 81 actions in all.

Continuous holonomic actions ``(vx, vy)`` live in the square ``[-v_pref, v_pref]^2``; the square
is mapped onto the disc of radius v_pref by radial scaling ``v = a * |a|_inf / |a|_2`` (a
bijection, so every speed up to v_pref is reachable and nothing is clipped). Continuous unicycle
actions are ``(v, omega)`` with ``v in [0, v_pref]`` and ``omega in [-w_max, w_max]``,
``w_max = max_rotation / dt``.
"""

from __future__ import annotations

import math

import numpy as np

NUM_SPEEDS = 5
NUM_HEADINGS = 16
NUM_HOLONOMIC_ACTIONS = NUM_SPEEDS * NUM_HEADINGS
NUM_UNICYCLE_ACTIONS = NUM_SPEEDS * NUM_HEADINGS + 1


def speed_levels(v_pref: float) -> np.ndarray:
    """The 5 exponentially spaced speeds in (0, v_pref]."""
    k = np.arange(1, NUM_SPEEDS + 1, dtype=np.float64)
    return (np.exp(k / NUM_SPEEDS) - 1.0) / (math.e - 1.0) * v_pref


def holonomic_action_velocities(v_pref: float) -> np.ndarray:
    """World-frame velocities (80, 2) of the discrete holonomic actions."""
    speeds = np.repeat(speed_levels(v_pref), NUM_HEADINGS)
    headings = np.tile(np.arange(NUM_HEADINGS) * (2.0 * math.pi / NUM_HEADINGS), NUM_SPEEDS)
    return np.stack([speeds * np.cos(headings), speeds * np.sin(headings)], axis=1)


def unicycle_action_table(v_pref: float, max_rotation: float) -> np.ndarray:
    """(81, 2) table of (speed, rotation) for the discrete unicycle actions (last = stop)."""
    speeds = np.repeat(speed_levels(v_pref), NUM_HEADINGS)
    rotations = np.tile(np.linspace(-max_rotation, max_rotation, NUM_HEADINGS), NUM_SPEEDS)
    table = np.stack([speeds, rotations], axis=1)
    return np.vstack([table, [[0.0, 0.0]]])


def square_to_disc(actions: np.ndarray) -> np.ndarray:
    """Map points of the square [-1, 1]^2 (or any scaled square) onto the inscribed disc.

    ``v = a * |a|_inf / |a|_2``; the origin maps to itself. Works on (..., 2) arrays.
    """
    a = np.asarray(actions, dtype=np.float64)
    norm2 = np.linalg.norm(a, axis=-1, keepdims=True)
    norm_inf = np.max(np.abs(a), axis=-1, keepdims=True)
    scale = np.divide(norm_inf, norm2, out=np.ones_like(norm2), where=norm2 > 0)
    return a * scale


def disc_to_square(velocities: np.ndarray) -> np.ndarray:
    """Inverse of :func:`square_to_disc`: the square point that maps onto each disc point.

    Use it to command a velocity ``v`` (|v| <= v_pref) in the continuous holonomic space:
    ``action = disc_to_square(v / v_pref) * v_pref``.
    """
    v = np.asarray(velocities, dtype=np.float64)
    norm2 = np.linalg.norm(v, axis=-1, keepdims=True)
    norm_inf = np.max(np.abs(v), axis=-1, keepdims=True)
    scale = np.divide(norm2, norm_inf, out=np.ones_like(norm2), where=norm_inf > 0)
    return v * scale


class RobotKinematics:
    """Turns robot actions into world-frame velocities and new headings.

    Args:
        kinematics: ``"holonomic"`` or ``"unicycle"``.
        action_type: ``"discrete"`` or ``"continuous"``.
        v_pref: robot preferred (maximum) speed, m/s.
        time_step_s: control step, s.
        max_rotation: unicycle heading change bound per step, rad.
    """

    def __init__(
        self,
        kinematics: str,
        action_type: str,
        v_pref: float,
        time_step_s: float,
        max_rotation: float = math.pi / 4,
    ) -> None:
        self.kinematics = kinematics
        self.action_type = action_type
        self.v_pref = float(v_pref)
        self.time_step_s = float(time_step_s)
        self.max_rotation = float(max_rotation)
        self.max_angular_speed = self.max_rotation / self.time_step_s
        if kinematics == "holonomic":
            self._table = holonomic_action_velocities(self.v_pref)
            # Every holonomic action moves (speeds > 0): its heading is its direction.
            self._table_headings = np.arctan2(self._table[:, 1], self._table[:, 0])
        else:
            self._table = unicycle_action_table(self.v_pref, self.max_rotation)

    @property
    def num_discrete_actions(self) -> int:
        return int(self._table.shape[0])

    @property
    def continuous_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.kinematics == "holonomic":
            return np.full(2, -self.v_pref), np.full(2, self.v_pref)
        return (
            np.array([0.0, -self.max_angular_speed]),
            np.array([self.v_pref, self.max_angular_speed]),
        )

    def validate(self, actions: np.ndarray | int, *, single: bool = False) -> np.ndarray:
        """Check actions against the action space; raise ``ValueError`` if outside.

        Args:
            actions: a batch of B actions (ints, or a (B, 2) array), or one action.
            single: ``actions`` must be exactly one action, of the action space's own shape:
                an int (or a 0-d integer array) for ``Discrete``, a (2,) array for ``Box``.
                A batch of one (``[3]``, a (1, 2) array) is refused: a step takes one action,
                and silently unwrapping a batch would hide a caller's shape bug.

        Returns the actions as an int64 (discrete, shape (B,)) or float64 (continuous, (B, 2))
        array (B = 1 with ``single``).
        """
        if single:
            self._check_single_shape(actions)
        if self.action_type == "discrete":
            if isinstance(actions, (int, np.integer)) and not isinstance(actions, bool):
                if 0 <= actions < self.num_discrete_actions:  # fast path: one valid int
                    return np.array([actions], dtype=np.int64)
            arr = np.asarray(actions)
            if arr.ndim == 0:
                arr = arr[None]
            if arr.ndim != 1 or not (
                np.issubdtype(arr.dtype, np.integer)
                or (np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr)))
            ):
                raise ValueError(
                    f"action {actions!r} is not valid: expected an int in "
                    f"[0, {self.num_discrete_actions - 1}] (Discrete({self.num_discrete_actions}))"
                )
            arr = arr.astype(np.int64)
            bad = (arr < 0) | (arr >= self.num_discrete_actions)
            if np.any(bad):
                raise ValueError(
                    f"action {arr[bad][0]} is outside Discrete({self.num_discrete_actions}): "
                    f"expected an int in [0, {self.num_discrete_actions - 1}]"
                )
            return arr
        arr = np.asarray(actions, dtype=np.float64)
        if arr.ndim == 1:
            arr = arr[None]
        low, high = self.continuous_bounds
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(
                f"action of shape {np.shape(actions)} is not valid: expected shape (2,) in "
                f"Box(low={low.tolist()}, high={high.tolist()})"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"action {actions!r} contains NaN or inf")
        tol = 1e-6
        if np.any(arr < low - tol) or np.any(arr > high + tol):
            raise ValueError(
                f"action {np.asarray(actions).tolist()} is outside the action space "
                f"Box(low={low.tolist()}, high={high.tolist()})"
            )
        return arr

    def _check_single_shape(self, action) -> None:
        if self.action_type == "discrete":
            if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
                return
            shape, expected = np.shape(action), "an int (shape ())"
            if shape == ():
                return  # a 0-d array, float or string: the element checks below judge it
        else:
            shape, expected = np.shape(action), "shape (2,)"
            if shape == (2,):
                return
        low, high = self.continuous_bounds
        space = (
            f"Discrete({self.num_discrete_actions})"
            if self.action_type == "discrete"
            else f"Box(low={low.tolist()}, high={high.tolist()}, shape=(2,))"
        )
        raise ValueError(
            f"action of shape {shape} is not valid: expected one action, {expected}, in {space}"
            + (" (a batch of one is not one action)" if shape[:1] == (1,) else "")
        )

    def action_velocities(
        self, actions: np.ndarray | int, heading: float, *, single: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """World-frame velocities (B, 2) and new headings (B,) for valid actions
        (``single``: exactly one action, see :meth:`validate`)."""
        if (
            self.kinematics == "holonomic"
            and self.action_type == "discrete"
            and (type(actions) is int or type(actions) is np.int64)
            and 0 <= actions < self.num_discrete_actions
        ):  # one valid discrete action (a step's): the table's rows, copied
            return (
                self._table[actions : actions + 1].copy(),
                self._table_headings[actions : actions + 1].copy(),
            )
        arr = self.validate(actions, single=single)
        if self.action_type == "discrete":
            entries = self._table[arr]
            if self.kinematics == "holonomic":
                return entries, self._table_headings[arr]
            speed, rotation = entries[:, 0], entries[:, 1]
        elif self.kinematics == "holonomic":
            vel = square_to_disc(arr / self.v_pref) * self.v_pref
            speed = np.linalg.norm(vel, axis=1)
            new_heading = np.where(speed > 0, np.arctan2(vel[:, 1], vel[:, 0]), heading)
            return vel, new_heading
        else:
            speed, rotation = arr[:, 0], arr[:, 1] * self.time_step_s
        new_heading = heading + rotation
        vel = np.stack([speed * np.cos(new_heading), speed * np.sin(new_heading)], axis=1)
        return vel, new_heading

    def all_discrete_velocities(self, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """Velocities and headings of every discrete action (the lookahead's candidates)."""
        return self.action_velocities(np.arange(self.num_discrete_actions), heading)
