"""A "third-party" policy module for the benchmark tests (no socnav_agents imports)."""

from __future__ import annotations

import math

import numpy as np

HEADINGS = 16


def goal_action(obs) -> int:
    """Discrete holonomic action: full speed towards the current goal (world-frame heading)."""
    robot = np.asarray(obs["robot"])
    angle = math.atan2(robot[6] - robot[1], robot[5] - robot[0])
    j = int(round(angle / (2 * math.pi / HEADINGS))) % HEADINGS
    return 4 * HEADINGS + j


class GoalSeeker:
    """SB3-style ``predict``; stateful (a step counter), reset at each episode start."""

    def __init__(self, env=None):
        self.env = env
        self.resets = 0
        self.steps = 0

    def reset(self):
        self.resets += 1
        self.steps = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.steps += 1
        # A policy whose action depends on its state: without reset() the episodes would
        # depend on which worker ran which seeds before.
        if self.steps <= 2:
            return 0, state
        return goal_action(obs), state


def make_goal_seeker(env=None):
    return GoalSeeker(env)


def make_callable():
    """A plain ``obs -> action`` callable, built without arguments."""
    return goal_action


def make_out_of_range():
    return lambda obs: 999


def make_continuous():
    return lambda obs: np.array([0.5, 0.1], dtype=np.float32)


NOT_CALLABLE = 42


def make_crashing():
    """Raises on the third step of every episode."""

    class Crashing(GoalSeeker):
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            if self.steps >= 2:
                raise ZeroDivisionError("boom")
            return super().predict(obs, state, episode_start, deterministic)

    return Crashing()
