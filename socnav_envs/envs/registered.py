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


# ------------------------------------------------------------- named interaction scenarios
# Geometry, placement, randomisation and defaults: socnav_envs/scenarios/interactions.py and
# docs/scenarios.md. Each id's own defaults apply to the fields the caller leaves out.
class FrontalApproachEnv(SocNavEnv):
    """``FrontalApproach-v0``: humans walk head-on towards the robot along its path, (0, −4) →
    (0, 4); their goals lie behind its start. Defaults: 3 humans, no walk-back, 20 s.
    Spec: :class:`SocNavEnv`; scenario: :class:`~socnav_envs.scenarios.interactions.
    FrontalApproachScenario`."""

    scenario_name = "frontal_approach"


class OvertakingEnv(SocNavEnv):
    """``Overtaking-v0``: slower humans (0.3–0.5 m/s) ahead walk the robot's way; it must
    overtake them. Defaults: 2 humans, no walk-back, 25 s. Spec: :class:`SocNavEnv`; scenario:
    :class:`~socnav_envs.scenarios.interactions.OvertakingScenario`."""

    scenario_name = "overtaking"


class IntersectionEnv(SocNavEnv):
    """``Intersection-v0``: a perpendicular crossing flow at the middle of the robot's path.
    Defaults: 4 humans, no walk-back, 20 s. Spec: :class:`SocNavEnv`; scenario:
    :class:`~socnav_envs.scenarios.interactions.IntersectionScenario`."""

    scenario_name = "intersection"


class NarrowCorridorEnv(SocNavEnv):
    """``NarrowCorridor-v0``: a 2.2 m wide corridor (walls x = ±1.1), traffic both ways.
    Defaults: 4 humans, walk-back, 30 s. Spec: :class:`SocNavEnv`; scenario:
    :class:`~socnav_envs.scenarios.interactions.NarrowCorridorScenario`."""

    scenario_name = "narrow_corridor"


class DoorwayEnv(SocNavEnv):
    """``Doorway-v0``: a wall across the robot's path (y = 0) with a 1.1 m door; humans pass it
    both ways. Defaults: 4 humans, walk-back, 30 s. Spec: :class:`SocNavEnv`; scenario:
    :class:`~socnav_envs.scenarios.interactions.DoorwayScenario`."""

    scenario_name = "doorway"


class BlindCornerEnv(SocNavEnv):
    """``BlindCorner-v0``: an L-shaped corridor, route (0, −4) → (0, 2) → (4.5, 2); humans come
    round the corner from the hidden arm. Defaults: 3 humans, walk-back, 15 s per route goal.
    Spec: :class:`SocNavEnv`; scenario:
    :class:`~socnav_envs.scenarios.interactions.BlindCornerScenario`."""

    scenario_name = "blind_corner"


class ParallelTrafficEnv(SocNavEnv):
    """``ParallelTraffic-v0``: four lanes of humans walking parallel to the robot, two each
    way. Defaults: 8 humans, no walk-back, 20 s. Spec: :class:`SocNavEnv`; scenario:
    :class:`~socnav_envs.scenarios.interactions.ParallelTrafficScenario`."""

    scenario_name = "parallel_traffic"


class GroupCrossingEnv(SocNavEnv):
    """``GroupCrossing-v0``: groups of social-force humans cross the robot's path, (0, −4) →
    (0, 4), from the left and the right.

    Randomisation (from the env's generator): the group sizes (2–3 members, uniform, until the
    crowd is used up; a last human left over walks alone), each group's side (left or right,
    p = ½), its anchor at |x| ~ U(2.5, 6), y ~ U(−1.5, 1.5); members stand abreast 0.8 m apart
    across their walking direction and walk 12 m straight across to goals side by side. The
    social force's group terms (coherence, repulsion, gaze) keep them together. Defaults: 6
    humans, ``human_policy="social_force"``, ``groups={"sizes": (2, 3), "fraction": 1.0}``,
    no walk-back, 20 s; ``groups=`` replaces the group option as a whole. Spec:
    :class:`SocNavEnv`; scenario: :class:`~socnav_envs.scenarios.groups.
    GroupCrossingScenario`; docs/scenarios.md ("Group crossing").
    """

    scenario_name = "group_crossing"


# ------------------------------------------------------------------ replayed pedestrians
class ReplayCrowdEnv(SocNavEnv):
    """``ReplayCrowd-v0``: the robot crosses a crowd of real recorded pedestrians.

    ## Description
    Every human follows the track of a pedestrian of a recording in the ETH/UCY format
    (``frame id x y``, 2.5 Hz, metres), interpolated linearly to Δt = 0.25 s: a shipped scene
    (``"biwi_eth"`` default, ``"biwi_hotel"``, ``"crowds_zara01"``, ``"students003"``) or any
    file. Non-reactive by default: each human is exactly where the recording puts it whatever
    the robot does (recorded humans are kinematic bodies that never touch each other). With
    ``replay={"reactive": "orca" | "social_force"}`` a pedestrian switches to that model, for
    good, once the robot's centre comes within ``reactive_radius_m`` (2 m) of its centre,
    heading for the end of its recorded track; it leaves when its recorded track ends.

    ## Action Space, Rewards
    As :class:`SocNavEnv`.

    ## Observation Space
    As :class:`SocNavEnv` with N = the scene's human slots, the most pedestrians present at
    once in any window the env can draw (a slot rests one step between two pedestrians). A slot
    without a pedestrian (not entered yet, or left) has ``mask`` 0 and a zero row; its body is
    parked off-stage (no contacts) and not drawn (``Episode.human_present``).

    ## Starting State
    A window of ``window_length_s`` (30 s) starts at a controller step drawn from the env's
    generator (or at ``window_start_s``). The robot's route is a straight ``path_length_m``
    (8 m) segment through the window's busy point, perpendicular to the dominant flow axis
    (principal axis of the recorded velocities near it), its direction drawn, its start clear
    of the pedestrians of the first second (docs/replay.md has the rule); robot at rest.

    ## Episode End
    As :class:`SocNavEnv`: terminated on reaching the goal or on a collision (touching a
    replayed human included; a pedestrian entering onto the robot counts), truncated at the
    time limit (25 s; the window must be at least that long).

    ## Arguments
    ``replay=`` a :class:`~socnav_envs.replay.config.ReplayConfig` or a dict of its fields
    (``recording``, ``window_length_s``, ``window_start_s``, ``path_length_m``, ``reactive``,
    ``reactive_radius_m``, ``sample_period_s``), and every other :class:`SocNavEnv` argument;
    ``num_humans`` is the recording's (another value raises), ``human_policy`` does not apply,
    ``context_shift`` raises. Guide: docs/replay.md.

    ## Version History
    * v0: initial release.
    """

    scenario_name = "replay"

    def __init__(self, config=None, render_mode: str | None = None, **kwargs) -> None:
        from socnav_envs.core.config import config_values
        from socnav_envs.replay.crowd import replay_values

        values = replay_values(config_values(config, kwargs))
        super().__init__(values, render_mode=render_mode)
