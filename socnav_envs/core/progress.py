"""One agent's bookkeeping along its route: goals, reward, termination, path and metrics.

:class:`RouteProgress` is the per-agent part of the episode core
(:class:`~socnav_envs.core.episode.Episode` holds one per tracked agent, robots and learnable
humans alike). :meth:`RouteProgress.advance` is pure (``peek`` and the lookahead use it),
:meth:`RouteProgress.commit` applies a step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from socnav_envs.core.config import EnvConfig
from socnav_envs.core.metrics import episode_metrics
from socnav_envs.core.social_metrics import CrowdMetrics
from socnav_envs.rewards import scalar_step_reward

#: Truncation tolerance on the time limit (floating-point sums of Δt).
TIME_LIMIT_EPS_S = 1e-9


def _distance(a: Sequence[float], b: Sequence[float]) -> float:
    """Distance between two points given as ``(x, y)`` floats (plain Python on the step's hot
    path: no numpy call overhead)."""
    return math.hypot(a[0] - b[0], a[1] - b[1])


def goal_reached(distance_m, radius_m):
    """The goal rule of every agent (env step, ``peek`` and SARL's lookahead alike): the
    agent's centre is within one agent radius of the goal. Works on floats and arrays."""
    return distance_m < radius_m


class AgentStep(NamedTuple):
    """One agent's share of one control step, computed without changing its progress."""

    goal_index: int
    segment_start: np.ndarray
    segment_length: float
    reached_goal: bool
    collision: bool
    min_distance: float
    reward: float
    reward_terms: dict[str, float]
    terminated: bool
    truncated: bool
    time_s: float


class RouteProgress:
    """One agent's progress along its route (start, then goals in turn) over an episode.

    Args:
        start: (2,) route start.
        goals: (k, 2) route goals.
        time_limit_s: the agent truncates once the episode time reaches this.
    """

    def __init__(self, start: np.ndarray, goals: np.ndarray, time_limit_s: float) -> None:
        self.route_start = start
        self.route_goals = goals
        #: The goals as Python ``(x, y)`` pairs (the step's distances, without NumPy calls).
        self._goal_xy: list[tuple[float, float]] = [tuple(g) for g in goals.tolist()]
        #: The goals' rows (views of ``goals``), the last repeated for :meth:`goal` past it.
        self._goal_rows: tuple[np.ndarray, ...] = tuple(goals)
        self.time_limit_s = time_limit_s
        self.goal_index = 0
        self.segment_start = start.copy()
        self.segment_length = 0.0
        self.path: list[np.ndarray] = [start.copy()]
        self.reach_points: list[np.ndarray] = []
        #: The step (1-based) on which each reached goal was reached.
        self.reach_steps: list[int] = []
        self.step_min_distances: list[float] = []
        self.collided = False
        self.time_s = 0.0
        self.ended = False

    @property
    def num_goals(self) -> int:
        return len(self.route_goals)

    def goal(self, goal_index: int | None = None) -> np.ndarray:
        """The current goal (the last one once all are reached)."""
        rows = self._goal_rows
        index = self.goal_index if goal_index is None else goal_index
        return rows[index] if index < len(rows) else rows[-1]

    def advance(
        self,
        cfg: EnvConfig,
        before: Sequence[float],
        after: Sequence[float],
        radius_m: float,
        collision: bool,
        min_distance_m: float,
        time_s: float,
    ) -> AgentStep:
        """The step that moves the agent from ``before`` to ``after`` (no side effects).

        Args:
            cfg: reward name, comfortable distance and Δt.
            before: the agent's centre at the start of the step, ``(x, y)`` floats (a list
                row of ``positions.tolist()``; a (2,) array gives the same step).
            after: the agent's centre at the end of the step, likewise.
            radius_m: a goal counts as reached within one agent radius.
            collision: the agent touched anything during the step.
            min_distance_m: minimum edge-to-edge distance to any other body over the step.
            time_s: episode time at the end of the step.
        """
        bx, by = before
        ax, ay = after
        seg_len = self.segment_length + math.hypot(ax - bx, ay - by)
        goal_index = self.goal_index
        goals = self._goal_xy
        gx, gy = goals[goal_index]
        reached = goal_reached(math.hypot(ax - gx, ay - gy), radius_m)
        seg_start = self.segment_start
        ratio = 1.0
        if reached:
            sx, sy = seg_start.tolist()
            straight = math.hypot(ax - sx, ay - sy)
            # <= 1 by the triangle inequality; min() only drops a last-bit rounding excess
            # (1.0000000000000002 on a straight path).
            ratio = min(1.0, straight / seg_len) if seg_len > 0 else 1.0
            goal_index += 1
            # (a new float64 array of the same two values: after.copy() of the array row)
            seg_start, seg_len = np.array([ax, ay], dtype=np.float64), 0.0
        # (plain Python floats: rewards.scalar_step_reward, the same bytes as step_reward)
        reward, terms = scalar_step_reward(
            cfg.reward, collision, reached, min_distance_m, ratio, cfg.discomfort_dist_m,
            cfg.world.time_step_s,
        )  # fmt: skip
        if cfg.progress_reward:
            goal = goals[self.goal_index]
            progress = cfg.progress_reward * (_distance(before, goal) - _distance(after, goal))
            terms["progress"] = progress
            reward += progress
        terminated = collision or goal_index >= len(goals)
        truncated = (not terminated) and time_s >= self.time_limit_s - TIME_LIMIT_EPS_S
        return AgentStep(
            goal_index, seg_start, seg_len, reached, collision, min_distance_m, reward, terms,
            terminated, truncated, time_s,
        )  # fmt: skip

    def commit(self, step: AgentStep, position: np.ndarray, kept: bool = False) -> None:
        """Apply ``step``; ``position`` is the agent's centre at its end.

        Args:
            step: the :meth:`advance` result to apply.
            position: (2,) the agent's centre after the step; copied into the path unless
                ``kept``: the caller hands over an array that nothing changes any more (the
                episode's trail row: its path entries are views of it).
        """
        path = self.path
        # (one unpacking of the step's fields: cheaper than eight attribute reads)
        goal_index, seg_start, seg_len, reached, collision, d_min, _, _, term, trunc, t = step
        if reached:
            self.reach_points.append(position.copy())
            self.reach_steps.append(len(path))
        self.goal_index = goal_index
        self.segment_start, self.segment_length = seg_start, seg_len
        self.time_s = t
        self.collided = collision
        path.append(position if kept else position.copy())
        self.step_min_distances.append(d_min)
        self.ended = term or trunc

    @staticmethod
    def info(step: AgentStep) -> dict[str, Any]:
        """The per-step ``info`` entries of the single-agent format."""
        return {
            "min_distance_m": step.min_distance,
            "collision": step.collision,
            "reached_goal": step.reached_goal,
            "goal_index": step.goal_index,
            "time_s": step.time_s,
            "rewards": step.reward_terms,
        }

    def step_goals(self) -> np.ndarray:
        """(K, 2) the goal the agent headed for during each of its K committed steps."""
        # Goal g during the steps after the one that reached goal g - 1, up to the one that
        # reached it (steps s..e are rows s-1..e-1); the last goal past the end.
        goals = self.route_goals
        out = np.empty((len(self.path) - 1, 2), dtype=goals.dtype)
        last, start = self.num_goals - 1, 0
        for g, end in enumerate([*self.reach_steps, len(out)]):
            out[start:end] = goals[min(g, last)]
            start = end
        return out

    def metrics(
        self, cfg: EnvConfig, crowd: CrowdMetrics, path: np.ndarray | None = None
    ) -> dict[str, Any]:
        """Episode metrics so far (complete once the agent's episode has ended); ``crowd``:
        the agent's metrics relative to the humans (``Episode.metrics`` computes them);
        ``path``: (K + 1, 2) the agent's track when the caller has it stacked (the episode's
        record: the values of :attr:`path`), else stacked from :attr:`path`."""
        success = self.goal_index >= self.num_goals and not self.collided
        if path is None:
            # (np.concatenate and a reshape: the same array as np.array of the list, cheaper)
            path = np.concatenate(self.path).reshape(-1, 2)
        return episode_metrics(
            success=success,
            collision=self.collided,
            timeout=(not success) and (not self.collided) and self.ended,
            time_s=self.time_s,
            robot_path=path,
            route_start=self.route_start,
            reach_points=np.array(self.reach_points).reshape(-1, 2),
            num_goals=self.num_goals,
            step_min_distances=self.step_min_distances,
            discomfort_dist_m=cfg.discomfort_dist_m,
            goals_reached=min(self.goal_index, self.num_goals),
            step_goals=self.step_goals(),
            time_step_s=cfg.world.time_step_s,
            crowd=crowd,
        ).as_dict()
