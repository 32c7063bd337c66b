"""The simplest crowds: humans walking straight to their goals, and standing humans."""

from __future__ import annotations

import numpy as np

from socnav_envs.humans.base import CrowdState, HumanPolicy


def goal_velocity(
    positions: np.ndarray, goals: np.ndarray, v_pref: np.ndarray, dt: float
) -> np.ndarray:
    """Velocity straight to the goal at ``v_pref``, slowing to land on the goal in one step."""
    delta = goals - positions
    dist = np.hypot(delta[:, 0], delta[:, 1])
    # speed / dist = min(v_pref, dist / dt) / dist; a human on its goal (dist 0, delta 0) gets
    # a finite scale (the floor keeps v_pref / dist finite) and so a zero velocity.
    scale = v_pref / np.maximum(dist, 1e-300)
    np.minimum(scale, 1.0 / dt, out=scale)
    return delta * scale[:, None]


class LinearPolicy(HumanPolicy):
    """Straight to the goal at the preferred speed, ignoring everyone (CrowdNav's ``linear``)."""

    name = "linear"

    def velocities(self, state: CrowdState) -> np.ndarray:
        idx = self.indices
        return goal_velocity(
            state.positions[idx], state.goals[idx], state.v_pref[idx], state.time_step_s
        )


class StaticPolicy(HumanPolicy):
    """Humans that stand still (obstacles that the robot must walk around)."""

    name = "static"

    def velocities(self, state: CrowdState) -> np.ndarray:
        return np.zeros((len(self.indices), 2))
