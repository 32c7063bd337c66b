"""What the single-robot and the multi-robot envs share, so that the two can never drift apart.

* :class:`RouteProgress`: one agent's bookkeeping along its route — segment length, goal
  reached, reward, termination and truncation, reach points, path and the end-of-episode metrics.
  :meth:`RouteProgress.advance` is pure (``peek`` uses it), :meth:`RouteProgress.commit` applies
  a step.
* Crowd helpers: policy set-up in the env's RNG order, desired human velocities, walk-back.
* Observation rows: the agent's own 9-vector and the padded crowd rows of the ``Dict``
  observation.

Nothing here knows how many robots there are: the envs hand in one agent's positions and
outcome at a time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from socnav_envs.core.checks import all_finite
from socnav_envs.core.config import EnvConfig
from socnav_envs.core.metrics import episode_metrics
from socnav_envs.humans import HUMAN_POLICIES, CrowdState, HumanPolicy
from socnav_envs.observations import HUMAN_DIM
from socnav_envs.rewards import StepEvents, step_reward

#: Truncation tolerance on the time limit (floating-point sums of Δt).
TIME_LIMIT_EPS_S = 1e-9


def _distance(a: Sequence[float], b: Sequence[float]) -> float:
    """Distance between two points given as ``(x, y)`` floats (plain Python on the step's hot
    path: no numpy call overhead)."""
    return math.hypot(a[0] - b[0], a[1] - b[1])


@dataclass(frozen=True)
class AgentStep:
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
        self.time_limit_s = time_limit_s
        self.goal_index = 0
        self.segment_start = start.copy()
        self.segment_length = 0.0
        self.path: list[np.ndarray] = [start.copy()]
        self.reach_points: list[np.ndarray] = []
        self.step_min_distances: list[float] = []
        self.collided = False
        self.time_s = 0.0
        self.ended = False

    @property
    def num_goals(self) -> int:
        return len(self.route_goals)

    def goal(self, goal_index: int | None = None) -> np.ndarray:
        """The current goal (the last one once all are reached)."""
        index = self.goal_index if goal_index is None else goal_index
        return self.route_goals[min(index, self.num_goals - 1)]

    def advance(
        self,
        cfg: EnvConfig,
        before: np.ndarray,
        after: np.ndarray,
        radius_m: float,
        collision: bool,
        min_distance_m: float,
        time_s: float,
    ) -> AgentStep:
        """The step that moves the agent from ``before`` to ``after`` (no side effects).

        Args:
            cfg: reward name, comfortable distance and Δt.
            before, after: (2,) agent centre at the start and end of the step.
            radius_m: a goal counts as reached within one agent radius.
            collision: the agent touched anything during the step.
            min_distance_m: minimum edge-to-edge distance to any other body over the step.
            time_s: episode time at the end of the step.
        """
        b, a = before.tolist(), after.tolist()
        seg_len = self.segment_length + _distance(a, b)
        goal_index = self.goal_index
        reached = _distance(a, self.route_goals[goal_index].tolist()) < radius_m
        seg_start = self.segment_start
        ratio = 1.0
        if reached:
            straight = _distance(a, seg_start.tolist())
            # <= 1 by the triangle inequality; min() only drops a last-bit rounding excess
            # (1.0000000000000002 on a straight path).
            ratio = min(1.0, straight / seg_len) if seg_len > 0 else 1.0
            goal_index += 1
            seg_start, seg_len = after.copy(), 0.0
        events = StepEvents(
            collision=collision,
            reached_goal=reached,
            min_distance_m=min_distance_m,
            segment_ratio=ratio,
            discomfort_dist_m=cfg.discomfort_dist_m,
            time_step_s=cfg.world.time_step_s,
        )
        reward, terms = step_reward(cfg.reward, events)
        if cfg.progress_reward:
            goal = self.route_goals[self.goal_index].tolist()
            progress = cfg.progress_reward * (_distance(b, goal) - _distance(a, goal))
            terms["progress"] = progress
            reward += progress
        terminated = collision or goal_index >= self.num_goals
        truncated = (not terminated) and time_s >= self.time_limit_s - TIME_LIMIT_EPS_S
        return AgentStep(
            goal_index=goal_index,
            segment_start=seg_start,
            segment_length=seg_len,
            reached_goal=reached,
            collision=collision,
            min_distance=min_distance_m,
            reward=reward,
            reward_terms=terms,
            terminated=terminated,
            truncated=truncated,
            time_s=time_s,
        )

    def commit(self, step: AgentStep, position: np.ndarray) -> None:
        """Apply ``step``; ``position`` is the agent's centre at its end."""
        if step.reached_goal:
            self.reach_points.append(position.copy())
        self.goal_index = step.goal_index
        self.segment_start, self.segment_length = step.segment_start, step.segment_length
        self.time_s = step.time_s
        self.collided = step.collision
        self.path.append(position.copy())
        self.step_min_distances.append(step.min_distance)
        self.ended = step.terminated or step.truncated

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

    def metrics(self, cfg: EnvConfig) -> dict[str, Any]:
        """Episode metrics so far (complete once the agent's episode has ended)."""
        success = self.goal_index >= self.num_goals and not self.collided
        return episode_metrics(
            success=success,
            collision=self.collided,
            timeout=(not success) and (not self.collided) and self.ended,
            time_s=self.time_s,
            robot_path=np.array(self.path),
            route_start=self.route_start,
            reach_points=np.array(self.reach_points).reshape(-1, 2),
            num_goals=self.num_goals,
            step_min_distances=self.step_min_distances,
            discomfort_dist_m=cfg.discomfort_dist_m,
            goals_reached=min(self.goal_index, self.num_goals),
        ).as_dict()


# ---------------------------------------------------------------------------------- crowd
def sample_num_humans(cfg: EnvConfig, rng: np.random.Generator, options: dict | None) -> int:
    """This episode's crowd size: drawn from ``cfg.num_humans`` (inclusive range), or
    ``options["num_humans"]`` when given (it must lie in the range)."""
    low, high = cfg.num_humans_range
    num_humans = int(rng.integers(low, high + 1)) if high > low else low
    if options and "num_humans" in options:
        num_humans = int(options["num_humans"])
        if not low <= num_humans <= high:
            raise ValueError(
                f"options['num_humans']={num_humans} is outside num_humans={cfg.num_humans}"
            )
    return num_humans


def build_policies(
    cfg: EnvConfig,
    names: Sequence[str],
    state: CrowdState,
    rng: np.random.Generator,
    offset: int = 0,
) -> list[HumanPolicy]:
    """One policy per distinct name (first-seen order), reset on the humans it drives.

    ``names[i]`` drives crowd human ``offset + i`` (humans before ``offset`` are driven by
    someone else, e.g. learnable humans).
    """
    policies = []
    for name in dict.fromkeys(names):
        idx = np.array([offset + i for i, n in enumerate(names) if n == name])
        policy = HUMAN_POLICIES[name](cfg)
        policy.reset(state, idx, rng)
        policies.append(policy)
    return policies


def desired_velocities(policies: Sequence[HumanPolicy], state: CrowdState) -> np.ndarray:
    """Desired velocities (n, 2) of the crowd; rows no policy drives stay zero."""
    n = state.num_humans
    if len(policies) == 1 and len(policies[0].indices) == n:  # one model drives everyone
        vel = np.asarray(policies[0].velocities(state), dtype=np.float64).reshape(n, 2)
    else:
        vel = np.zeros((n, 2))
        for policy in policies:
            vel[policy.indices] = policy.velocities(state)
    if not all_finite(vel):
        raise FloatingPointError("a human policy returned a non-finite velocity")
    return vel


def walk_back(
    enabled: bool,
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    radii: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Humans within one radius of their goal swap start and goal (when ``enabled``).

    Returns the input arrays themselves when nobody turns, new arrays otherwise.
    """
    if not enabled or len(positions) == 0:
        return starts, goals
    d = positions - goals
    arrived = np.hypot(d[:, 0], d[:, 1]) < radii
    if not arrived.any():
        return starts, goals
    new_starts, new_goals = starts.copy(), goals.copy()
    new_starts[arrived], new_goals[arrived] = goals[arrived], starts[arrived]
    return new_starts, new_goals


# ---------------------------------------------------------------------------------- obs
def self_row(
    position: np.ndarray,
    velocity: np.ndarray,
    radius: float,
    goal: np.ndarray,
    v_pref: float,
    theta: float,
) -> np.ndarray:
    """The ``robot`` entry: px, py, vx, vy, radius, gx, gy, v_pref, θ (float32)."""
    return np.array(
        [
            position[0],
            position[1],
            velocity[0],
            velocity[1],
            radius,
            goal[0],
            goal[1],
            v_pref,
            theta,
        ],
        dtype=np.float32,
    )


def crowd_rows(
    num_slots: int, positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ``humans`` (num_slots, 5) rows and the ``mask`` of a crowd, padded with zeros."""
    n = len(positions)
    rows = np.zeros((num_slots, HUMAN_DIM), dtype=np.float32)
    rows[:n, 0:2] = positions
    rows[:n, 2:4] = velocities
    rows[:n, 4] = radii
    mask = np.zeros(num_slots, dtype=np.int8)
    mask[:n] = 1
    return rows, mask
