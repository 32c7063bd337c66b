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
from typing import NamedTuple

import numpy as np

COLLISION_PENALTY = -0.25


class StepEvents(NamedTuple):
    """What happened to one robot during one step.

    Fields are scalars for one step, or arrays (broadcast together) for a batch of candidates.

    Attributes:
        collision: contact with a human, robot or obstacle.
        reached_goal: the robot reached its current goal.
        min_distance_m: minimum edge-to-edge distance to a human (or robot) over the step.
        segment_ratio: d_plan / d_real of the segment just completed (when ``reached_goal``).
        discomfort_dist_m: d_c.
        time_step_s: Δt.
    """

    collision: bool | np.ndarray
    reached_goal: bool | np.ndarray
    min_distance_m: float | np.ndarray
    segment_ratio: float | np.ndarray
    discomfort_dist_m: float
    time_step_s: float


def _and_not(a, b):
    """``a and not b``: element-wise for arrays, plain Python for one step (no numpy overhead)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.asarray(a, dtype=bool) & ~np.asarray(b, dtype=bool)
    return bool(a) and not bool(b)


def _select(condition, value):
    """``value`` where ``condition`` holds, else 0.0 (element-wise for arrays)."""
    if isinstance(condition, np.ndarray) or isinstance(value, np.ndarray):
        return np.where(condition, value, 0.0)
    return float(value) if condition else 0.0


def _exclusive_cases(ev: StepEvents):
    """``(goal, near)``: the goal case unless a collision, discomfort unless either."""
    goal = _and_not(ev.reached_goal, ev.collision)
    near = _and_not(_and_not(ev.min_distance_m < ev.discomfort_dist_m, ev.collision), goal)
    return goal, near


def paper_reward(ev: StepEvents) -> dict[str, float | np.ndarray]:
    d_min = ev.min_distance_m
    goal, near = _exclusive_cases(ev)
    return {
        "collision": _select(ev.collision, COLLISION_PENALTY),
        "goal": _select(goal, ev.segment_ratio),
        "discomfort": _select(near, -0.1 + d_min / 2.0),
    }


def crowdnav_reward(ev: StepEvents) -> dict[str, float | np.ndarray]:
    d_min = ev.min_distance_m
    goal, near = _exclusive_cases(ev)
    return {
        "collision": _select(ev.collision, COLLISION_PENALTY),
        "goal": _select(goal, 1.0),
        "discomfort": _select(near, (d_min - ev.discomfort_dist_m) * 0.5 * ev.time_step_s),
    }


REWARDS: dict[str, Callable[[StepEvents], dict[str, float | np.ndarray]]] = {
    "paper": paper_reward,
    "crowdnav": crowdnav_reward,
}


def _terms_fn(name: str) -> Callable[[StepEvents], dict[str, float | np.ndarray]]:
    try:
        return REWARDS[name]
    except KeyError:
        raise ValueError(f"reward={name!r} is not valid; allowed: {sorted(REWARDS)}") from None


def step_reward(name: str, events: StepEvents) -> tuple[float, dict[str, float]]:
    """Total reward and its named terms for one step (scalar events)."""
    terms = {k: float(v) for k, v in _terms_fn(name)(events).items()}
    return float(sum(terms.values())), terms


def scalar_step_reward(
    name: str,
    collision: bool,
    reached_goal: bool,
    min_distance_m: float,
    segment_ratio: float,
    discomfort_dist_m: float,
    time_step_s: float,
) -> tuple[float, dict[str, float]]:
    """:func:`step_reward` of one step's events given as scalars (the env step's
    hot path: no :class:`StepEvents`, no array checks).

    For the built-in rewards (``REWARDS[name]`` is :func:`paper_reward` or
    :func:`crowdnav_reward`) the terms are computed here with the very float operations of
    those functions, in their order, and summed as :func:`step_reward` sums them, so the result
    equals ``step_reward(name, StepEvents(...))`` bit for bit (tested); any other entry of
    :data:`REWARDS` goes through :func:`step_reward`.

    The events are :class:`StepEvents`' fields as scalars (bools and floats); the terms come
    back as Python floats, as from :func:`step_reward`.

    Args:
        name: the reward's name in :data:`REWARDS`.
        collision: contact with a human, robot or obstacle.
        reached_goal: the robot reached its current goal.
        min_distance_m: minimum edge-to-edge distance over the step.
        segment_ratio: d_plan / d_real of the segment just completed.
        discomfort_dist_m: d_c.
        time_step_s: Δt.
    """
    fn = REWARDS.get(name)
    if fn is paper_reward:
        goal = reached_goal and not collision
        c = COLLISION_PENALTY if collision else 0.0
        g = float(segment_ratio) if goal else 0.0
        near = min_distance_m < discomfort_dist_m and not collision and not goal
        d = float(-0.1 + min_distance_m / 2.0) if near else 0.0
    elif fn is crowdnav_reward:
        goal = reached_goal and not collision
        c = COLLISION_PENALTY if collision else 0.0
        g = 1.0 if goal else 0.0
        near = min_distance_m < discomfort_dist_m and not collision and not goal
        d = float((min_distance_m - discomfort_dist_m) * 0.5 * time_step_s) if near else 0.0
    else:
        return step_reward(
            name,
            StepEvents(
                collision, reached_goal, min_distance_m, segment_ratio, discomfort_dist_m,
                time_step_s,
            ),
        )  # fmt: skip
    # (sum() over the three terms in this order: exactly step_reward's sum of the dict values)
    return float(sum((c, g, d))), {"collision": c, "goal": g, "discomfort": d}


def step_rewards(name: str, events: StepEvents) -> np.ndarray:
    """Total rewards for a batch: ``events`` fields may be arrays (broadcast together).

    The same formulas as :func:`step_reward` (the lookahead of the agents scores every
    candidate action with it), so ``step_rewards(...)[i]`` equals the scalar reward exactly.
    """
    terms = _terms_fn(name)(events)
    return np.asarray(terms["collision"] + terms["goal"] + terms["discomfort"], dtype=np.float64)
