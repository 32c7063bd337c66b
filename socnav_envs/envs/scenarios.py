"""The registered scenarios: thin subclasses of :class:`SocNavEnv` that fix the scenario."""

from __future__ import annotations

from socnav_envs.envs.socnav_env import SocNavEnv


class CircleCrossingEnv(SocNavEnv):
    """``CircleCrossing-v0``: humans cross a radius-4 m circle to the antipode while the robot
    goes from (0, −4) to (0, 4). Spec: :class:`SocNavEnv`; time limit 25 s."""

    scenario_name = "circle_crossing"


class SquareCrossingEnv(SocNavEnv):
    """``SquareCrossing-v0``: humans cross a 10 m square from one half to the other while the
    robot goes from (0, −4) to (0, 4). Spec: :class:`SocNavEnv`; time limit 25 s."""

    scenario_name = "square_crossing"


class LongMultiGoalEnv(SocNavEnv):
    """``LongMultiGoal-v0``: the paper's long routes.

    ``route="center"`` (default, 40 m, 7 goals): (0,−4) → (0,4) → (0,−4) → (0,0) → (4,0) →
    (−4,0) → (0,0) → (0,−4). ``route="circle"`` (68 m, 12 goals): quarter-circle hops around the
    radius-4 circle, 3 laps. Humans from ``crowd="circle"`` (default) or ``"square"``, walking
    back when they reach their goal. Success = every goal reached; time limit 25 s per goal.
    Spec otherwise: :class:`SocNavEnv`.
    """

    scenario_name = "long_multi_goal"
