"""The simplest crowds: humans walking straight to their goals, and standing humans."""

from __future__ import annotations

import numpy as np

from socnav_envs.humans.base import CrowdState, HumanPolicy


def goal_velocity(
    positions: np.ndarray, goals: np.ndarray, v_pref: np.ndarray, dt: float
) -> np.ndarray:
    """Velocity straight to the goal at ``v_pref``, slowing to land on the goal in one step."""
    delta = goals - positions
    dist = np.sqrt(delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1])
    speed = np.minimum(v_pref, dist / dt)
    scale = np.divide(speed, dist, out=np.zeros_like(dist), where=dist > 0)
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
