"""Pure functions over positions and trajectories: distances, path length, episode metrics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # social_metrics imports this module
    from socnav_envs.core.social_metrics import CrowdMetrics


def min_distance_over_step(
    p0: np.ndarray, v: np.ndarray, q0: np.ndarray, w: np.ndarray, dt: float
) -> np.ndarray:
    """Exact minimum centre distance between points moving at constant velocity over [0, dt].

    ``p0, v`` (..., 2) and ``q0, w`` (..., 2) broadcast against each other.
    """
    d = q0 - p0
    u = w - v
    return closest_approach(d[..., 0], d[..., 1], u[..., 0], u[..., 1], dt)


def closest_approach(dx, dy, ux, uy, dt: float) -> np.ndarray:
    """Minimum distance over ``[0, dt]`` of a relative position ``(dx, dy)`` moving at the
    relative velocity ``(ux, uy)`` (arrays of one shape): the kernel of
    :func:`min_distance_over_step` and of the world's batched pair distances, one sequence of
    operations so that the two agree bit for bit."""
    uu = ux * ux
    uu += uy * uy
    # Time of closest approach -(d·u)/|u|², clamped to [0, dt]; where the relative velocity is
    # zero the numerator is zero too (0 / 1).
    t = dx * ux
    t += dy * uy
    t /= np.where(uu > 0, -uu, 1.0)
    np.maximum(t, 0.0, out=t)
    np.minimum(t, dt, out=t)
    dx = dx + ux * t
    dy = dy + uy * t
    return np.hypot(dx, dy)


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point (n, 2) to the segment a-b."""
    ab = b - a
    denom = float(ab @ ab)
    if denom == 0.0:
        return np.linalg.norm(points - a, axis=1)
    t = np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def path_length(positions: np.ndarray) -> float:
    """Length of a polyline (T, 2)."""
    if len(positions) < 2:
        return 0.0
    return _track_length(np.diff(positions, axis=0))


def _track_length(steps: np.ndarray) -> float:
    """Sum of the lengths of the steps (K, 2) of a polyline: ``np.linalg.norm(steps, axis=1)``
    (the square root of each row's sum of squares, its very ufuncs) summed by ``np.sum``."""
    return float(np.sum(np.sqrt(np.add.reduce(steps * steps, axis=1))))


def _mean(values: np.ndarray) -> float:
    """``np.mean`` of a non-empty 1-D float64 array: its ``np.sum`` over its length (the
    same float64 division), without ``np.mean``'s dispatch."""
    return float(np.sum(values)) / len(values)


def route_length(start: np.ndarray, goals: np.ndarray) -> float:
    """Straight-line length start -> goal_1 -> ... -> goal_k."""
    return path_length(np.vstack([np.asarray(start)[None], np.asarray(goals)]))


def mean_jerk(positions: np.ndarray, dt: float) -> float | None:
    """Mean magnitude (m/s³) of the third finite difference of a track sampled every ``dt``:
    ``mean_k |p_k − 3p_{k−1} + 3p_{k−2} − p_{k−3}| / dt³``; ``None`` below 4 samples."""
    return _mean_jerk(np.diff(np.asarray(positions, dtype=np.float64), axis=0), dt)


def _mean_jerk(steps: np.ndarray, dt: float) -> float | None:
    """:func:`mean_jerk` of the track whose steps (first differences, (K, 2)) are ``steps``:
    ``np.diff(p, n=3)`` is ``np.diff`` of them twice more."""
    if len(steps) < 3:
        return None
    j = np.diff(steps, n=2, axis=0) / dt**3
    return _mean(np.hypot(j[:, 0], j[:, 1]))


def path_irregularity(positions: np.ndarray, goals: np.ndarray) -> float | None:
    """Mean angle (rad, in [0, π]) between the direction of each step's motion and the
    direction from the step's start to the goal the agent then heads for (SocNavBench's
    ``path_irregularity``, after Guzzi et al. 2013). Steps without motion, or that start on
    their goal, are left out; ``None`` when no step is left.

    Args:
        positions: (K + 1, 2) the track.
        goals: (K, 2) the goal the agent heads for during each step.
    """
    p = np.asarray(positions, dtype=np.float64)
    return _irregularity(p, np.diff(p, axis=0), goals)


def _irregularity(p: np.ndarray, step: np.ndarray, goals: np.ndarray) -> float | None:
    """:func:`path_irregularity` of the float64 track ``p`` whose steps are ``step``."""
    to_goal = np.asarray(goals, dtype=np.float64) - p[:-1]
    ok = (np.hypot(step[:, 0], step[:, 1]) > 0) & (np.hypot(to_goal[:, 0], to_goal[:, 1]) > 0)
    kept = np.count_nonzero(ok)
    if not kept:
        return None
    s, g = (step, to_goal) if kept == len(ok) else (step[ok], to_goal[ok])
    angle = np.arctan2(s[:, 0] * g[:, 1] - s[:, 1] * g[:, 0], np.einsum("ij,ij->i", s, g))
    return _mean(np.abs(angle))


@dataclass(frozen=True)
class EpisodeMetrics:
    """Metrics reported in ``info["metrics"]`` at the end of every episode.

    Attributes:
        success: every goal reached.
        collision: the robot touched a human (or another robot).
        timeout: the time limit ran out first.
        time_s: episode duration.
        path_length_m: distance travelled by the robot.
        extra_distance_ratio: d_plan / d_real (straight-line length through the points where each
            goal was reached, over the path length), in (0, 1]; only
            defined for successful episodes (``None`` otherwise, as the paper averages it over
            successes).
        discomfort_frequency: fraction of steps whose minimum robot-human edge distance was below
            the comfortable distance.
        min_distance_m: minimum edge-to-edge robot-human distance over the episode (``inf`` if
            there were no humans).
        goals_reached: number of route goals reached.
        num_goals: number of goals in the route.
        personal_space_cost: mean over the steps of the largest Kirby (2010) asymmetric
            Gaussian personal-space cost, in [0, 1], of the robot's centre among the present
            humans (σ_front = max(2 v, 0.5) m, σ_rear = σ_front/2, σ_side = 2/3 σ_front).
        intrusion_frequency: fraction of steps that end with a present human within 0.45 m,
            edge to edge.
        min_time_to_collision_s: smallest constant-velocity time until the robot's disc meets
            a present human's, over the states after each step (0: touching; ``inf``: never on
            a collision course).
        mean_jerk_mps3: mean |third finite difference| / Δt³ of the robot's positions
            (``None`` for episodes of fewer than 3 steps).
        path_irregularity_rad: mean angle between each step's motion and the direction to the
            goal the robot heads for (SocNavBench, after Guzzi et al. 2013; ``None`` when the
            robot never moved).
        mean_speed_mps: path length over episode duration (0 before the first step).
        group_intrusions: times the robot's disc entered the convex hull of a group's members
            (the segment joining two members).
        human_delay_s: mean over the humans of their time to reach their first goal in this
            episode minus in the same seeded episode re-simulated without the robot
            (``counterfactual_metrics``; ``None`` when off or with learnable humans).
        human_extra_path_m: the same difference for their path to the first goal.
    """

    success: bool
    collision: bool
    timeout: bool
    time_s: float
    path_length_m: float
    extra_distance_ratio: float | None
    discomfort_frequency: float
    min_distance_m: float
    goals_reached: int
    num_goals: int
    personal_space_cost: float
    intrusion_frequency: float
    min_time_to_collision_s: float
    mean_jerk_mps3: float | None
    path_irregularity_rad: float | None
    mean_speed_mps: float
    group_intrusions: int
    human_delay_s: float | None
    human_extra_path_m: float | None

    def as_dict(self) -> dict:
        """The fields in order as a plain dict (``dataclasses.asdict``'s result: every field is
        a bool, int, float or ``None``, which ``asdict`` would only deep-copy; this skips its
        recursion, a tenth of an episode's metrics)."""
        return {name: getattr(self, name) for name in _METRIC_FIELDS}


#: The field names of :class:`EpisodeMetrics`, in order (``info["metrics"]``'s keys).
_METRIC_FIELDS = tuple(f.name for f in fields(EpisodeMetrics))


def episode_metrics(
    *,
    success: bool,
    collision: bool,
    timeout: bool,
    time_s: float,
    robot_path: np.ndarray,
    route_start: np.ndarray,
    reach_points: np.ndarray,
    num_goals: int,
    step_min_distances: Sequence[float],
    discomfort_dist_m: float,
    goals_reached: int,
    step_goals: np.ndarray,
    time_step_s: float,
    crowd: CrowdMetrics,
) -> EpisodeMetrics:
    """Compute :class:`EpisodeMetrics` from an episode's record.

    ``step_goals`` (K, 2) is the goal the robot headed for during each of its K steps,
    ``crowd`` the metrics relative to the humans
    (:func:`~socnav_envs.core.social_metrics.crowd_metrics`).
    """
    # (the track's steps once, for its length, jerk and irregularity alike)
    path = np.asarray(robot_path, dtype=np.float64)
    steps = np.diff(path, axis=0)
    travelled = _track_length(steps)
    ratio = None
    if success and travelled > 0:
        # d_plan runs straight through the points where each goal was reached (a goal counts
        # as reached within one robot radius), so d_plan <= d_real by the triangle inequality.
        ratio = min(1.0, route_length(route_start, reach_points) / travelled)  # drop rounding
    dists = np.asarray(step_min_distances, dtype=np.float64)
    # (np.mean of the boolean array: float64(count) / size)
    uneasy = int(np.count_nonzero(dists < discomfort_dist_m))
    discomfort = uneasy / dists.size if dists.size else 0.0
    return EpisodeMetrics(
        success=bool(success),
        collision=bool(collision),
        timeout=bool(timeout),
        time_s=float(time_s),
        path_length_m=travelled,
        extra_distance_ratio=None if ratio is None else float(ratio),
        discomfort_frequency=discomfort,
        min_distance_m=float(dists.min()) if dists.size else float("inf"),
        goals_reached=int(goals_reached),
        num_goals=int(num_goals),
        personal_space_cost=float(crowd.personal_space_cost),
        intrusion_frequency=float(crowd.intrusion_frequency),
        min_time_to_collision_s=float(crowd.min_time_to_collision_s),
        mean_jerk_mps3=_mean_jerk(steps, time_step_s),
        path_irregularity_rad=_irregularity(path, steps, step_goals),
        mean_speed_mps=travelled / time_s if time_s > 0 else 0.0,
        group_intrusions=int(crowd.group_intrusions),
        human_delay_s=crowd.human_delay_s,
        human_extra_path_m=crowd.human_extra_path_m,
    )
