"""Named reward terms. ``REWARDS[name]`` maps a step's events to ``{term: value}``.

Paper (SOCSARL-OL, modified SARL), exclusive cases in this order:

* ``collision``: −0.25 if the robot collided (d_min < 0);
* ``goal``: d_plan / d_real when a goal is reached (straight-line length of the segment since
  the previous goal over the distance travelled on it, in (0, 1]);
* ``discomfort``: −0.1 + d_min / 2 if d_min < d_c;
* otherwise 0.

CrowdNav (original SARL): collision −0.25, goal +1, discomfort (d_min − d_c) · 0.5 · Δt.

The step reward is the sum of the terms (only one is non-zero).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

COLLISION_PENALTY = -0.25


@dataclass(frozen=True)
class StepEvents:
    """What happened to one robot during one step.

    Attributes:
        collision: contact with a human, robot or obstacle.
        reached_goal: the robot reached its current goal.
        min_distance_m: minimum edge-to-edge distance to a human (or robot) over the step.
        segment_ratio: d_plan / d_real of the segment just completed (when ``reached_goal``).
        discomfort_dist_m: d_c.
        time_step_s: Δt.
    """

    collision: bool
    reached_goal: bool
    min_distance_m: float
    segment_ratio: float
    discomfort_dist_m: float
    time_step_s: float


def _terms(collision: float, goal: float, discomfort: float) -> dict[str, float]:
    return {"collision": collision, "goal": goal, "discomfort": discomfort}


def paper_reward(ev: StepEvents) -> dict[str, float]:
    if ev.collision:
        return _terms(COLLISION_PENALTY, 0.0, 0.0)
    if ev.reached_goal:
        return _terms(0.0, float(ev.segment_ratio), 0.0)
    if ev.min_distance_m < ev.discomfort_dist_m:
        return _terms(0.0, 0.0, -0.1 + ev.min_distance_m / 2.0)
    return _terms(0.0, 0.0, 0.0)


def crowdnav_reward(ev: StepEvents) -> dict[str, float]:
    if ev.collision:
        return _terms(COLLISION_PENALTY, 0.0, 0.0)
    if ev.reached_goal:
        return _terms(0.0, 1.0, 0.0)
    if ev.min_distance_m < ev.discomfort_dist_m:
        return _terms(0.0, 0.0, (ev.min_distance_m - ev.discomfort_dist_m) * 0.5 * ev.time_step_s)
    return _terms(0.0, 0.0, 0.0)


REWARDS: dict[str, Callable[[StepEvents], dict[str, float]]] = {
    "paper": paper_reward,
    "crowdnav": crowdnav_reward,
}


def step_reward(name: str, events: StepEvents) -> tuple[float, dict[str, float]]:
    """Total reward and its named terms."""
    try:
        fn = REWARDS[name]
    except KeyError:
        raise ValueError(f"reward={name!r} is not valid; allowed: {sorted(REWARDS)}") from None
    terms = fn(events)
    return float(sum(terms.values())), terms
