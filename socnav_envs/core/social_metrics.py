"""Social-navigation metrics: pure functions over an episode's recorded tracks, and the
crowd-free counterfactual replay behind ``human_delay_s`` / ``human_extra_path_m``.

Every function here takes plain arrays (the states after each committed step, sampled every
Δt) and returns plain numbers, so each metric can be checked on a hand-made track. The
episode records what they need (:class:`CrowdRecord`, one entry per committed step); the
metrics are computed once, at the end of an agent's episode. Formulas, parameters and sources:
docs/envs.md, "Rewards and metrics".

Nothing here imports gymnasium, pygame or torch.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

# mean_jerk and path_irregularity live with the robot's metrics; still importable from here
from socnav_envs.core.metrics import mean_jerk, path_irregularity, point_segment_distance  # noqa: F401

#: Edge-to-edge distance below which a human counts as intruded upon (SocNavBench, HuNavSim).
INTRUSION_DISTANCE_M = 0.45
#: Kirby (2010): σ_front = max(FRONT_SPEED_GAIN_S · v, MIN_FRONT_SIGMA_M) along the heading.
FRONT_SPEED_GAIN_S = 2.0
MIN_FRONT_SIGMA_M = 0.5
#: σ_rear = REAR_RATIO · σ_front, σ_side = SIDE_RATIO · σ_front (Kirby 2010).
REAR_RATIO = 0.5
SIDE_RATIO = 2.0 / 3.0
#: Below this speed a human is standing: its heading stays the last one it walked with.
STANDING_SPEED_MPS = 1e-3
#: A state runs the exact group-hull test only where the robot's disc comes this close (m) to
#: the bounding box of a group's present members (:func:`group_intrusions`): far above the
#: rounding of either distance (~1e-13 m at arena scales), far below any gap that matters.
GROUP_BOX_MARGIN_M = 1e-6
#: Where the counterfactual replay parks the robots (far from any scene; at rest, unseen).
PARKED_ROBOT_XY_M = (1.0e6, 1.0e6)


# ---------------------------------------------------------------------------------- record
class CrowdRecord:
    """The bodies' states after each committed step (entry 0: the reset state).

    Args:
        positions: (m, 2) body positions at reset (robots, learnable humans, the crowd).
        velocities: (m, 2) body velocities at reset.
        present: (n,) which crowd humans are in the scene at reset.
        first_goals: (n,) crowd humans' goals at reset (their first goals).
        kept: as in :meth:`append`, for ``positions`` / ``present``: a ``present`` kept here
            is the episode's fixed presence mask, which every entry then shares as long as
            :meth:`append` is handed that same mask, kept (:meth:`arrays` then fills its
            rows in instead of stacking the entries).
    """

    def __init__(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        present: np.ndarray,
        first_goals: np.ndarray,
        kept: tuple[bool, bool] = (False, False),
    ) -> None:
        self.positions = [positions if kept[0] else positions.copy()]
        self.velocities = [velocities.copy()]
        self.present = [present if kept[1] else present.copy()]
        #: The presence mask every entry is (``None``: the entries may differ).
        self._fixed_present = present if kept[1] else None
        # (a view of entry 0, which nothing changes: the crowd's rows at reset)
        self.first_starts = self.positions[0][len(positions) - len(present) :]
        self.first_goals = first_goals.copy()

    def append(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        present: np.ndarray,
        kept: tuple[bool, bool] = (False, False),
    ) -> None:
        """Record the state after one committed step. Arrays are copied (the world may reuse
        them) unless ``kept`` says the caller hands over ``positions`` / ``present`` arrays
        that nothing changes any more (the episode's own trail row, its fixed presence mask):
        the hot path then saves two copies per step."""
        self.positions.append(positions if kept[0] else positions.copy())
        self.velocities.append(velocities.copy())
        if not kept[1]:
            present = present.copy()
            self._fixed_present = None
        elif present is not self._fixed_present:
            self._fixed_present = None
        self.present.append(present)

    def __len__(self) -> int:
        return len(self.positions)

    def arrays(self, states: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The first ``states`` entries as (states, m, 2), (states, m, 2), (states, n) arrays."""
        if states < 1:
            return (
                np.array(self.positions[:states]),
                np.array(self.velocities[:states]),
                np.array(self.present[:states]).reshape(states, -1),
            )
        # (np.concatenate of the entries and a reshape: np.array's stack, the same C-ordered
        # array, at a third of its cost; while every entry is the one fixed mask, the presence
        # is that mask's rows filled in, no stack)
        m, n = len(self.positions[0]), len(self.present[0])
        fixed = self._fixed_present
        if fixed is None:
            present = np.concatenate(self.present[:states]).reshape(states, n)
        else:
            present = np.empty((states, n), dtype=fixed.dtype)
            present[...] = fixed
        return (
            np.concatenate(self.positions[:states]).reshape(states, m, 2),
            np.concatenate(self.velocities[:states]).reshape(states, m, 2),
            present,
        )


# ---------------------------------------------------------------------------------- proxemics
def human_headings(
    velocities: np.ndarray,
    initial: np.ndarray,
    standing_mps: float = STANDING_SPEED_MPS,
    speed: np.ndarray | None = None,
) -> np.ndarray:
    """Each human's heading (rad) at each state: the direction of its velocity while it walks
    (speed ≥ ``standing_mps``), else the last heading it walked with, else ``initial``.

    Args:
        velocities: (K, n, 2) velocities per state.
        initial: (n,) headings before the first state (the direction to the first goal).
        speed: (K, n) the speeds ``np.hypot`` of the velocities, when the caller has them.
    """
    K, n = velocities.shape[:2]
    vx, vy = velocities[..., 0], velocities[..., 1]
    if speed is None:
        speed = np.hypot(vx, vy)
    walked = np.arctan2(vy, vx)
    moving = speed >= standing_mps
    initial = np.asarray(initial, dtype=np.float64)
    if K and moving[1:].all():  # (an episode's record: everyone walks after the reset state)
        headings = walked.astype(np.float64, copy=False)
        headings[0] = np.where(moving[0], walked[0], initial)
        return headings
    # Forward fill over the flat (K·n) headings: each entry reads the entry of the last walking
    # state at or before it (index k·n + i), else -n + i, which in the table below is the
    # initial heading appended after the K·n walked ones.
    last = np.where(moving, (np.arange(K) * n)[:, None], -n)
    if K:
        np.maximum.accumulate(last, axis=0, out=last)
    last += np.arange(n)
    if initial.shape != (n,):
        initial = np.broadcast_to(initial, (n,))
    return np.concatenate([walked.reshape(-1), initial])[last]


def personal_space_cost(relative: np.ndarray, heading: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Kirby's asymmetric Gaussian personal-space cost of a point around a human, in [0, 1].

    ``exp(-(x'²/(2σ_x²) + y'²/(2σ_s²)))`` with x' along the human's heading and y' to its
    left, σ_x = σ_front = max(2 v, 0.5 m) in front (x' ≥ 0), σ_x = σ_front / 2 behind,
    σ_s = 2/3 σ_front to the sides (Kirby 2010, "Social Robot Navigation", CMU PhD thesis;
    SocNavBench's ``asym_gauss``).

    Args:
        relative: (..., 2) point minus the human's centre (m).
        heading: (...) the human's heading (rad).
        speed: (...) the human's speed v (m/s).
    """
    cos, sin = np.cos(heading), np.sin(heading)
    x = relative[..., 0] * cos + relative[..., 1] * sin
    y = relative[..., 1] * cos - relative[..., 0] * sin
    front = np.maximum(FRONT_SPEED_GAIN_S * np.asarray(speed), MIN_FRONT_SIGMA_M)
    sigma_x = np.where(x >= 0, front, REAR_RATIO * front)
    sigma_s = SIDE_RATIO * front
    return np.exp(-(x * x / (2 * sigma_x * sigma_x) + y * y / (2 * sigma_s * sigma_s)))


def time_to_collision(
    relative: np.ndarray, relative_velocity: np.ndarray, radius_sum: np.ndarray | float
) -> np.ndarray:
    """Constant-velocity time (s) until two discs touch: the smallest t ≥ 0 with
    ``|d + u t| = r_sum``; 0 when they overlap already, ``inf`` when never on a collision course.

    Args:
        relative: (..., 2) the other disc's centre minus this one's, d (m).
        relative_velocity: (..., 2) its velocity minus this one's, u (m/s).
        radius_sum: the radii summed (m), broadcast against the leading axes.
    """
    d, u = relative, relative_velocity
    c = np.einsum("...i,...i->...", d, d) - np.square(radius_sum)
    a = np.einsum("...i,...i->...", u, u)
    b = np.einsum("...i,...i->...", d, u)
    disc = b * b - a * c
    moving = a > 0
    course = (b < 0) & (disc >= 0) & moving
    root = np.sqrt(np.maximum(disc, 0.0))
    t = np.where(course, (-b - root) / np.where(moving, a, 1.0), np.inf)
    return np.where(c <= 0, 0.0, t)


# ---------------------------------------------------------------------------------- groups
def convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices (h, 2) of the convex hull of (k, 2) points, counter-clockwise (Andrew's
    monotone chain); collinear points give the two ends, one point itself."""
    pts = sorted(set(map(tuple, np.asarray(points, dtype=np.float64).tolist())))
    if len(pts) <= 2:
        return np.array(pts, dtype=np.float64).reshape(-1, 2)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64)


def hull_distance(point: np.ndarray, hull: np.ndarray) -> float:
    """Distance (m) from ``point`` (2,) to a convex polygon / segment / point ``hull`` (h, 2)
    (counter-clockwise, as :func:`convex_hull` gives it); 0 inside."""
    point = np.asarray(point, dtype=np.float64)
    if len(hull) == 1:
        return float(np.hypot(*(point - hull[0])))
    edges = [(hull[i], hull[(i + 1) % len(hull)]) for i in range(len(hull) if len(hull) > 2 else 1)]
    if len(hull) > 2 and all(
        (b[0] - a[0]) * (point[1] - a[1]) - (b[1] - a[1]) * (point[0] - a[0]) >= 0 for a, b in edges
    ):
        return 0.0
    return float(min(point_segment_distance(point[None], a, b)[0] for a, b in edges))


def group_intrusions(
    robot: np.ndarray,
    robot_radius: float,
    humans: np.ndarray,
    present: np.ndarray,
    group_ids: np.ndarray,
) -> int:
    """Times the robot enters a group: the number of states at which its disc meets the convex
    hull of the centres of a group's present members (≥ 2 of them; for two members, the
    segment joining them) while it did not at the previous state, summed over groups (a robot
    that starts inside one counts once).

    The hull lies in the bounding box of those centres, so only the states at which the disc
    reaches the box (within :data:`GROUP_BOX_MARGIN_M`, far above rounding) run the hull test
    (:func:`convex_hull`, :func:`hull_distance`); at every other state the robot is outside.
    The boxes of every group at every state are one computation.

    Args:
        robot: (K, 2) robot centre per state.
        robot_radius: its radius (m).
        humans: (K, n, 2) human centres per state.
        present: (K, n) which humans are in the scene.
        group_ids: (n,) group of each human (-1: walks alone).
    """
    ids = np.asarray(group_ids)
    if not len(ids) or ids.max() < 0:  # nobody walks in a group
        return 0
    groups = [np.flatnonzero(ids == g) for g in np.unique(ids[ids >= 0]).tolist()]
    groups = [members for members in groups if len(members) >= 2]
    if not groups or not len(robot):
        return 0
    # (G, S) member slots of the groups, padded; (K, G, S) which are present, at which centres
    size = max(len(members) for members in groups)
    slots = np.zeros((len(groups), size), dtype=np.intp)
    used = np.zeros((len(groups), size), dtype=bool)
    for j, members in enumerate(groups):
        slots[j, : len(members)], used[j, : len(members)] = members, True
    here = present[:, slots] & used
    centres = humans[:, slots]
    low = np.where(here[..., None], centres, np.inf).min(axis=2)  # (K, G, 2) box corners
    high = np.where(here[..., None], centres, -np.inf).max(axis=2)
    point = robot[:, None]
    gap = np.maximum(np.maximum(low - point, point - high), 0.0)
    near = (np.count_nonzero(here, axis=2) >= 2) & (
        np.hypot(gap[..., 0], gap[..., 1]) <= robot_radius + GROUP_BOX_MARGIN_M
    )
    count = 0
    for j, members in enumerate(groups):
        inside = np.zeros(len(robot), dtype=bool)
        for k in np.flatnonzero(near[:, j]).tolist():
            hull = convex_hull(humans[k, members[present[k, members]]])
            inside[k] = hull_distance(robot[k], hull) <= robot_radius
        # entries: inside now and not at the previous state (before state 0: outside)
        count += int(inside[0]) + int(np.count_nonzero(inside[1:] & ~inside[:-1]))
    return count


# ---------------------------------------------------------------------------------- crowd
@dataclass(frozen=True)
class CrowdMetrics:
    """The metrics of one agent with respect to the humans around it (see
    :class:`~socnav_envs.core.metrics.EpisodeMetrics` for each field)."""

    personal_space_cost: float
    intrusion_frequency: float
    min_time_to_collision_s: float
    group_intrusions: int
    human_delay_s: float | None = None
    human_extra_path_m: float | None = None


def crowd_metrics(
    robot_positions: np.ndarray,
    robot_velocities: np.ndarray,
    robot_radius: float,
    human_positions: np.ndarray,
    human_velocities: np.ndarray,
    human_radii: np.ndarray,
    present: np.ndarray,
    group_ids: np.ndarray,
    initial_headings: np.ndarray,
) -> CrowdMetrics:
    """Personal space, intrusions, time to collision and group intrusions of one agent over
    the states 0..K of its episode (state 0, the reset, only seeds the humans' headings and
    the group test; the per-step metrics run over the states 1..K after each step).

    Args:
        robot_positions: (K + 1, 2) the agent's centre per state.
        robot_velocities: (K + 1, 2) its velocity per state.
        robot_radius: its radius (m).
        human_positions: (K + 1, n, 2) the humans' centres per state.
        human_velocities: (K + 1, n, 2) their velocities per state.
        human_radii: (n,) their radii (m).
        present: (K + 1, n) which humans are in the scene (absent ones count nowhere).
        group_ids: (n,) their groups (-1: alone).
        initial_headings: (n,) their headings before state 0 (rad).
    """
    K = len(robot_positions) - 1
    inter = group_intrusions(robot_positions, robot_radius, human_positions, present, group_ids)
    if K == 0 or human_positions.shape[1] == 0:
        return CrowdMetrics(0.0, 0.0, float("inf"), inter)
    speeds = np.hypot(human_velocities[..., 0], human_velocities[..., 1])
    headings = human_headings(human_velocities, initial_headings, speed=speeds)[1:]
    hp, hv, mask = human_positions[1:], human_velocities[1:], present[1:]
    # (with every human present at every state the masks below change nothing: skipped)
    everyone = bool(mask.all())
    rel = robot_positions[1:, None] - hp  # (K, n, 2), the robot seen from each human
    cost = personal_space_cost(rel, headings, speeds[1:])
    cost = (cost if everyone else np.where(mask, cost, 0.0)).max(axis=1)
    radius_sum = robot_radius + human_radii
    near = np.hypot(rel[..., 0], rel[..., 1]) - radius_sum < INTRUSION_DISTANCE_M
    intruded = (near if everyone else mask & near).any(axis=1)
    ttc = time_to_collision(-rel, hv - robot_velocities[1:, None], radius_sum)
    if not everyone:
        ttc = np.where(mask, ttc, np.inf)
    return CrowdMetrics(
        personal_space_cost=float(cost.mean()),
        # (the count over K: np.mean's value of the boolean array, float64(count) / K)
        intrusion_frequency=int(np.count_nonzero(intruded)) / K,
        min_time_to_collision_s=float(ttc.min()),
        group_intrusions=inter,
    )


# ---------------------------------------------------------------------------------- counterfactual
def first_goal_costs(
    positions: np.ndarray,
    present: np.ndarray,
    goals: np.ndarray,
    radii: np.ndarray,
    v_pref: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each human's time (s) and path (m) to its first goal over the states 0..K.

    A human arrives at the first present state k whose centre is within one radius of the
    goal (the walk-back rule): time k·Δt, path the length walked between present states up to
    k. A human that has not arrived by its last present state k_last is charged the rest at
    its preferred speed along the straight line: time k_last·Δt + |p − g| / v_pref, path the
    length walked plus |p − g|.

    Args:
        positions: (K + 1, n, 2) centres per state.
        present: (K + 1, n) which humans are in the scene.
        goals: (n, 2) first goals.
        radii: (n,) radii (m).
        v_pref: (n,) preferred speeds (m/s).
        dt: time between states (s).

    Returns:
        ``(times, paths, counted)``: (n,) arrays; ``counted`` is False for humans never present.
    """
    n = positions.shape[1]
    times, paths, counted = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
    for i in range(n):
        ks = np.flatnonzero(present[:, i])
        if len(ks) == 0:
            continue
        counted[i] = True
        p = positions[ks, i]
        dist = np.hypot(*(p - goals[i]).T)
        steps = np.hypot(*np.diff(p, axis=0).T)
        steps[np.diff(ks) != 1] = 0.0  # no path across an absence
        arrived = np.flatnonzero(dist < radii[i])
        if len(arrived):
            a = int(arrived[0])
            times[i], paths[i] = ks[a] * dt, float(steps[:a].sum())
        else:
            times[i] = ks[-1] * dt + dist[-1] / v_pref[i]
            paths[i] = float(steps.sum()) + dist[-1]
    return times, paths, counted


def counterfactual_costs(
    real: tuple[np.ndarray, np.ndarray], replay: tuple[np.ndarray, np.ndarray], counted: np.ndarray
) -> tuple[float, float]:
    """``(human_delay_s, human_extra_path_m)``: the mean over the counted humans of
    time (and path) to the first goal in the real run minus in the robot-free replay (0 when
    no human counts). ``real`` and ``replay`` are the ``(times, paths)`` of
    :func:`first_goal_costs`."""
    if not counted.any():
        return 0.0, 0.0
    delay = real[0][counted] - replay[0][counted]
    extra = real[1][counted] - replay[1][counted]
    return float(delay.mean()), float(extra.mean())


class Counterfactual:
    """The episode re-simulated without its robots, for as many steps as asked.

    The replay is a fresh episode of the same config, reset from a copy of the real episode's
    generator as it was at reset (so the crowd, its policies and goals are drawn identically),
    in which humans never see the robots (``robots_absent``: ``robot_visible`` is False in
    every phase) and the robots are parked far away at rest (nothing can touch them). Context
    phases switch after the same steps as in the real run, each from a copy of the generator
    as the real switch found it. The real episode and its generator are never touched.

    Args:
        episode: the real :class:`~socnav_envs.core.episode.Episode` (just reset).
        rng: a copy of its generator as it was at the start of the reset.
        options: the reset's ``options``.
        learnable_humans: the reset's ``learnable_humans``.
    """

    def __init__(self, episode: Any, rng: np.random.Generator, options, learnable_humans) -> None:
        self._real = episode
        replay = type(episode)(episode.config, episode.num_robots, episode.max_learnable)
        replay.robots_absent = True
        replay.reset(copy.deepcopy(rng), options, learnable_humans)
        w = replay.world
        R = replay.num_robots
        parked = w.positions.copy()
        parked[:R] = np.asarray(PARKED_ROBOT_XY_M) + np.arange(R)[:, None] * [10.0, 0.0]
        w.positions = parked
        replay.record.positions[0] = parked.copy()
        self.replay = replay

    def run(self, steps: int) -> Any:
        """The replay, stepped until it has ``steps`` committed steps; returns it."""
        replay = self.replay
        T = replay.num_tracked
        zero = np.zeros((1, T, 2))
        switches = self._real.context_switches
        while replay.steps < steps:
            headings = replay.world.robot_headings[None]
            (tr,) = replay.simulate(zero, headings)
            replay.commit(tr)
            for step, goal_index, rng in switches:
                if step == replay.steps:
                    replay._rng = copy.deepcopy(rng)
                    replay._enter_context(goal_index)
        return replay


def human_costs(episode: Any, steps: int) -> tuple[float, float]:
    """``(human_delay_s, human_extra_path_m)`` of an episode's first ``steps`` steps against
    its robot-free replay (:class:`Counterfactual`, kept on the episode and extended on
    demand). Every crowd human present in both runs counts."""
    replay = episode.counterfactual.run(steps)
    R = episode.num_robots
    dt = episode.config.world.time_step_s
    radii = episode.world.radii[R:]
    costs = []
    for ep in (episode, replay):
        pos, _, present = ep.record.arrays(steps + 1)
        costs.append(
            first_goal_costs(
                pos[:, R:], present, ep.record.first_goals, radii, ep._human_v_pref, dt
            )
        )
    counted = costs[0][2] & costs[1][2]
    return counterfactual_costs(costs[0][:2], costs[1][:2], counted)


def agent_crowd_metrics(
    episode: Any,
    agent: int,
    steps: int,
    stacks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> CrowdMetrics:
    """:class:`CrowdMetrics` of tracked agent ``agent`` over its ``steps`` committed steps of
    an :class:`~socnav_envs.core.episode.Episode` (from its :class:`CrowdRecord`). The humans
    are the crowd (learnable humans included, the agent itself excluded); the counterfactual
    fields are set when the config's ``counterfactual_metrics`` is on and the episode has no
    learnable humans (whose actions a replay cannot re-ask), ``None`` otherwise.

    ``stacks``: the record's ``arrays(steps + 1)`` when the caller has them
    (``Episode.metrics``, which reads the agent's track from them too).
    """
    R = episode.num_robots
    rec = episode.record
    pos, vel, present = rec.arrays(steps + 1) if stacks is None else stacks
    d = rec.first_goals - rec.first_starts
    initial = np.where(np.hypot(d[:, 0], d[:, 1]) > 0, np.arctan2(d[:, 1], d[:, 0]), 0.0)
    radii = episode.world.radii
    humans, human_vel, human_radii = pos[:, R:], vel[:, R:], radii[R:]
    ids = np.asarray(episode.human_group_ids)
    if agent >= R:  # a learnable human: the crowd without it (views of the rest otherwise)
        keep = np.arange(len(human_radii)) != agent - R
        humans, human_vel, human_radii = humans[:, keep], human_vel[:, keep], human_radii[keep]
        present, ids, initial = present[:, keep], ids[keep], initial[keep]
    metrics = crowd_metrics(
        pos[:, agent],
        vel[:, agent],
        float(radii[agent]),
        humans,
        human_vel,
        human_radii,
        present,
        ids,
        initial,
    )
    if not episode.config.counterfactual_metrics or episode.num_learnable:
        return metrics
    delay, extra = human_costs(episode, steps)
    return CrowdMetrics(
        metrics.personal_space_cost,
        metrics.intrusion_frequency,
        metrics.min_time_to_collision_s,
        metrics.group_intrusions,
        human_delay_s=delay,
        human_extra_path_m=extra,
    )
