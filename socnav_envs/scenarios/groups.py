"""Human groups: who walks with whom, where a group starts and where it heads.

:class:`GroupConfig` is the ``EnvConfig.groups`` option; under it every scenario places its
crowd with :func:`sample_grouped_humans` instead of :meth:`Scenario.sample_humans`, and the
episode hands the group ids to the human policies (``CrowdState.group_ids``), where the social
force's group terms (coherence, repulsion, gaze; ``humans/social_force.py``) keep members
together. :class:`GroupCrossingScenario` (``GroupCrossing-v0``) is the scenario built for it.

Placement, drawn from the env's generator (so a seed fixes the groups):

1. Group sizes: with ``n`` humans, ``m = floor(fraction * n + 1/2)`` of them are meant to walk
   in groups; sizes are drawn uniformly from ``sizes = (low, high)`` (capped at what is left)
   while at least ``low`` of the ``m`` are left; the rest of the crowd walks alone. Group
   members get the first indices (group 0 first), the humans alone the last ones (id -1). (In
   the multi-robot env the learnable humans are the crowd's first ones, so they are group
   members first: their scripted mates feel them through the group terms, while they move
   as their agents choose.)
2. Each group, then each human alone, draws an anchor start and goal from the scenario (its
   ``_sample_start`` / ``_sample_goal``, as a single human would). The members stand abreast,
   ``member_spacing_m`` apart (centre to centre) on the line through the anchor perpendicular
   to the walking direction (anchor goal - anchor start), centred on the anchor; their goals
   are the anchor goal shifted by the same offsets, so the members walk parallel lines and
   arrive side by side, never on one spot.
3. The draw is accepted when every member's start keeps ``2 max(r_human, r_robot) + d_c``
   (the scenarios' spacing rule) from every start placed before it (and the robots'), every
   member's goal likewise from the goals, and the scenario accepts each member's start and goal
   (``_feasible``: clear of its walls); otherwise the whole group is drawn again.

Without the option nothing here runs and every scenario draws exactly what it drew before.

ORCA humans have no group terms: RVO2 computes each agent's velocity from its own preferred
velocity under reciprocal collision-avoidance constraints, and a leader-follower hack (steering
the followers' preferred velocities to slots beside a leader) would be a model of our own, with
no reference implementation to test it against. ``groups`` with ORCA humans is therefore
rejected with a :class:`~socnav_envs.core.config.ConfigError` (social force is the group model;
linear and static humans keep a formation by construction and are allowed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from socnav_envs.core.config_base import ConfigError, config_from_dict
from socnav_envs.scenarios.base import MAX_SAMPLE_TRIES, Scenario
from socnav_envs.scenarios.interactions import IntersectionScenario

#: Human models that may walk in groups (ORCA has no group terms; see the module docstring).
GROUP_POLICIES = ("social_force", "linear", "static")


@dataclass(frozen=True)
class GroupConfig:
    """``EnvConfig.groups``: the crowd walks partly in groups.

    Attributes:
        sizes: inclusive ``(low, high)`` range of members per group, ``2 <= low <= high``.
        fraction: share of the crowd meant to walk in groups, in (0, 1]:
            ``floor(fraction * n + 1/2)`` humans at most (fewer when the last draw leaves less
            than ``low``; those walk alone).
        member_spacing_m: centre-to-centre distance of neighbours in a group, abreast; at
            least two human radii (members never overlap).
    """

    sizes: tuple[int, int] = (2, 3)
    fraction: float = 0.5
    member_spacing_m: float = 0.8

    def __post_init__(self) -> None:
        sizes = self.sizes
        if (
            isinstance(sizes, (str, bytes))
            or not isinstance(sizes, (tuple, list))
            or len(sizes) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in sizes)
            or not 2 <= sizes[0] <= sizes[1]
        ):
            raise ConfigError(
                f"groups sizes={sizes!r} must be a (low, high) pair of ints with 2 <= low <= high"
            )
        object.__setattr__(self, "sizes", (int(sizes[0]), int(sizes[1])))
        for name in ("fraction", "member_spacing_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"groups {name}={value!r} must be a finite number")
        if not (math.isfinite(self.fraction) and 0.0 < self.fraction <= 1.0):
            raise ConfigError(f"groups fraction={self.fraction!r} must be in (0, 1]")
        if not (math.isfinite(self.member_spacing_m) and self.member_spacing_m > 0.0):
            raise ConfigError(
                f"groups member_spacing_m={self.member_spacing_m!r} must be finite and > 0"
            )

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> GroupConfig:
        """Build from a mapping, rejecting unknown keys."""
        return config_from_dict(cls, values)


def group_config(value: Any) -> GroupConfig | None:
    """``EnvConfig.groups`` normalised: ``None``, a :class:`GroupConfig` or a dict of its
    fields."""
    if value is None or isinstance(value, GroupConfig):
        return value
    if isinstance(value, Mapping):
        return GroupConfig.from_dict(value)
    names = ", ".join(f.name for f in fields(GroupConfig))
    raise ConfigError(f"groups={value!r} must be None, a GroupConfig or a dict of {names}")


def check_groups(config: Any) -> None:
    """Reject ``groups`` the env cannot honour: a replayed crowd, members that would overlap,
    ORCA humans.

    Args:
        config: the :class:`~socnav_envs.core.config.EnvConfig` (``groups`` normalised).
    """
    groups = config.groups
    if groups is None:
        return
    if config.scenario == "replay":
        raise ConfigError(
            "groups are not supported with the replayed crowd of scenario 'replay' (its "
            "pedestrians walk as recorded): use groups=None"
        )
    radius = config.world.human_radius_m
    if groups.member_spacing_m < 2 * radius:
        raise ConfigError(
            f"groups member_spacing_m={groups.member_spacing_m!r} is less than two human radii "
            f"({2 * radius} m): members would overlap"
        )
    policy = config.human_policy
    if isinstance(policy, str):
        names = [policy]
    elif isinstance(policy, Mapping):
        names = [name for name, share in policy.items() if share > 0]
    else:
        names = list(policy)
    names += [p.human_policy for p in config.context_shift if p.human_policy is not None]
    bad = sorted({n for n in names if n not in GROUP_POLICIES})
    if bad:
        raise ConfigError(
            f"groups need humans of {', '.join(GROUP_POLICIES)}; human model(s) {bad} have no "
            "group terms (ORCA groups are not supported, docs/humans_social_force.md): set "
            "human_policy='social_force', or groups=None for humans who walk alone"
        )


def draw_group_sizes(num_humans: int, groups: GroupConfig, rng: np.random.Generator) -> list[int]:
    """The sizes of this episode's groups (step 1 of the module docstring)."""
    low, high = groups.sizes
    left = int(math.floor(groups.fraction * num_humans + 0.5))
    sizes = []
    while left >= low:
        size = int(rng.integers(low, min(high, left) + 1))
        sizes.append(size)
        left -= size
    return sizes


def formation_offsets(size: int, start: np.ndarray, goal: np.ndarray, spacing_m: float):
    """Offsets (size, 2) of the members from the anchor: abreast, ``spacing_m`` apart, on the
    line perpendicular to ``goal - start`` (the x axis when the two coincide)."""
    heading = goal - start
    length = math.hypot(float(heading[0]), float(heading[1]))
    across = np.array([1.0, 0.0]) if length == 0.0 else np.array([-heading[1], heading[0]]) / length
    slots = (np.arange(size) - (size - 1) / 2) * spacing_m
    return slots[:, None] * across[None, :]


def sample_grouped_humans(
    scenario: Scenario,
    groups: GroupConfig,
    num_humans: int,
    rng: np.random.Generator,
    avoid_starts: np.ndarray,
    avoid_goals: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Starts (n, 2), goals (n, 2) and group ids (n,) of a crowd walking partly in groups.

    Args:
        scenario: where single humans start and head (its ``_sample_start`` / ``_sample_goal``
            and ``_feasible``).
        groups: the group option.
        num_humans: crowd size n.
        rng: the env's generator.
        avoid_starts: the robots' starts (kept clear).
        avoid_goals: the robots' first goals (kept clear).

    Raises:
        ValueError: the scenario replays a recorded crowd (its pedestrians are who they are).
        RuntimeError: a group (or a human alone) found no room in ``MAX_SAMPLE_TRIES`` draws.
    """
    if getattr(scenario, "replays", False):
        raise ValueError(f"groups are not supported with the replayed crowd of {scenario.name!r}")
    sizes = draw_group_sizes(num_humans, groups, rng)
    units = sizes + [1] * (num_humans - sum(sizes))
    ids = np.concatenate(
        [np.full(s, g, dtype=np.int64) for g, s in enumerate(sizes)]
        + [np.full(len(units) - len(sizes), -1, dtype=np.int64)]
    )
    min_gap = 2 * max(scenario.human_radius_m, scenario.robot_radius_m) + scenario.discomfort_dist_m
    feasible = getattr(scenario, "_feasible", lambda start, goal: True)
    start_xy = [(float(x), float(y)) for x, y in np.reshape(avoid_starts, (-1, 2))]
    goal_xy = [(float(x), float(y)) for x, y in np.reshape(avoid_goals, (-1, 2))]
    n_fixed_s, n_fixed_g = len(start_xy), len(goal_xy)
    for u, size in enumerate(units):
        for _ in range(MAX_SAMPLE_TRIES):
            start = scenario._sample_start(rng)
            goal = scenario._sample_goal(start, rng)
            offsets = formation_offsets(size, start, goal, groups.member_spacing_m)
            starts, goals = start + offsets, goal + offsets
            s_new = [(float(x), float(y)) for x, y in starts]
            g_new = [(float(x), float(y)) for x, y in goals]
            if all(feasible(s, g) for s, g in zip(starts, goals, strict=True)) and all(
                math.dist(p, q) >= min_gap
                for new, placed in ((s_new, start_xy), (g_new, goal_xy))
                for p in new
                for q in placed
            ):
                break
        else:
            what = f"group {u} ({size} members)" if size > 1 else "a human walking alone"
            raise RuntimeError(
                f"{scenario.name}: could not place {what} of {num_humans} humans without overlap "
                f"after {MAX_SAMPLE_TRIES} tries; use fewer humans, smaller groups or a larger "
                "arena"
            )
        start_xy.extend(s_new)
        goal_xy.extend(g_new)
    return (
        np.array(start_xy[n_fixed_s:], dtype=np.float64).reshape(-1, 2),
        np.array(goal_xy[n_fixed_g:], dtype=np.float64).reshape(-1, 2),
        ids,
    )


class GroupCrossingScenario(IntersectionScenario):
    """Groups of social-force humans cross the robot's path (the intersection's flow, wider and
    in groups).

    Robot (0, −4) → (0, 4). Each group (and each human alone) enters from the left or the right
    (p = ½ each) with its anchor at |x| ~ U(2.5, 6), y ~ U(−1.5, 1.5), and walks 12 m straight
    across (±x); the members stand abreast 0.8 m apart, across the walking direction (so a
    group of three is 1.6 m wide along the robot's path), and head for goals side by side. At
    1 m/s a group crosses the robot's path 2.5–6 s after the start, when the robot (at the
    middle after 4 s) is near. Defaults: 6 social-force humans, all meant to walk in groups of
    2–3 (``groups={"sizes": (2, 3), "fraction": 1.0}``), no walk-back, 20 s.
    """

    name = "group_crossing"
    #: EnvConfig values this scenario's env uses unless the caller sets them.
    config_defaults: Mapping[str, Any] = {
        "num_humans": 6,
        "human_policy": "social_force",
        "groups": {"sizes": (2, 3), "fraction": 1.0},
        "humans_return": False,
        "time_limit_per_goal_s": 20.0,
    }
    START_X_M = (2.5, 6.0)
    LATERAL_M = 1.5
    TRAVEL_M = 12.0
    arena_half_size_m = 7.0


__all__ = [
    "GROUP_POLICIES",
    "GroupConfig",
    "GroupCrossingScenario",
    "check_groups",
    "draw_group_sizes",
    "formation_offsets",
    "group_config",
    "sample_grouped_humans",
]
