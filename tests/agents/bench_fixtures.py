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


class Slow(GoalSeeker):
    """The goal seeker, sleeping ``SOCNAV_TEST_SLEEP_S`` (default 0.03) s per step: the same
    episodes, slow enough to be interrupted mid-run."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        import os
        import time

        time.sleep(float(os.environ.get("SOCNAV_TEST_SLEEP_S", "0.03")))
        return super().predict(obs, state, episode_start, deterministic)


def make_slow(env=None):
    return Slow(env)


def make_hanging():
    """Hangs (sleeps 60 s) on the third step of every episode."""

    class Hanging(GoalSeeker):
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            if self.steps >= 2:
                import time

                time.sleep(60)
            return super().predict(obs, state, episode_start, deterministic)

    return Hanging()


def make_bad_later():
    """Valid actions for two steps, then one outside Discrete(80)."""

    class BadLater(GoalSeeker):
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            if self.steps >= 2:
                return 999, state
            return super().predict(obs, state, episode_start, deterministic)

    return BadLater()


def make_crashing_with_two_humans():
    """The goal seeker, raising on the third step of an episode with exactly two humans (a
    function of the seed: in the tiny scenario seeds 7 and 8 have three, 9 has two)."""

    class CrashingWithTwo(GoalSeeker):
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            if self.steps >= 2 and int(np.asarray(obs["mask"]).sum()) == 2:
                raise RuntimeError("two humans")
            return super().predict(obs, state, episode_start, deterministic)

    return CrashingWithTwo()


class PrivilegedGoalSeeker(GoalSeeker):
    """The goal seeker, declaring that it uses privileged information (the benchmark marks it)."""

    information = "privileged"


def make_privileged(env=None):
    return PrivilegedGoalSeeker(env)


def make_bad_information():
    """Declares an ``information`` value the benchmark does not know."""

    class Oracle(GoalSeeker):
        information = "oracle"

    return Oracle()
