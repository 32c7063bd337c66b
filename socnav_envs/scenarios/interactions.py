"""Named interaction scenarios: the encounters the guidelines of the field ask for.

Frontal approach, overtaking, perpendicular intersection, bidirectional narrow corridor,
doorway, blind corner and parallel traffic (Francis et al., "Principles and Guidelines for
Evaluating Social Robot Navigation Algorithms", arXiv 2306.16740; Arena-Rosnav, SocialGym 2.0).
Each class carries its own geometry (robot route, walls), its crowd placement and the
:class:`~socnav_envs.core.config.EnvConfig` defaults that fit it (``config_defaults``: the
crowd size, the time limit, whether humans walk back); docs/scenarios.md draws each one.

Everything random is drawn from the env's generator: which flow a human joins, where along it
it starts (this sets *when* it reaches the robot's path: the scenarios' timing), its lateral
jitter and, for the overtaking crowd, its walking speed. A sampled human is accepted only when
its route (the straight line from start to goal; the blind corner's two legs by way of the
corner) keeps ``human_radius + WALL_CLEARANCE_M`` from every wall, then the base class's
spacing rule applies (starts and goals 2r + d_c apart, clear of the robot's).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from socnav_envs.scenarios.base import Scenario

#: Smallest gap, edge to edge, between a sampled human (start, goal, straight route) and a wall.
WALL_CLEARANCE_M = 0.1
#: Half the width of the corridors (narrow corridor, both arms of the blind corner).
CORRIDOR_HALF_WIDTH_M = 1.1
#: Half the width of the door gap.
DOOR_HALF_WIDTH_M = 0.55
#: Social-force settings of the walled scenarios: pysocialforce's wall force (a sum over 10
#: points per metre of wall) with its 0.2 m decay keeps humans ~0.45 m off every wall, so that
#: none ever passes a 1.1 m door, nor two each other in a 2.2 m corridor; a 0.1 m decay lets
#: them (they keep ~0.1 m off). Replaced as a whole by a ``social_force=`` argument.
WALLED_SOCIAL_FORCE = MappingProxyType({"obstacle_sigma_m": 0.1})


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance (m) from point ``p`` to the segment ``a``–``b``."""
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else min(1.0, max(0.0, float((p - a) @ ab) / denom))
    return float(np.hypot(*(a + t * ab - p)))


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """Smallest distance (m) between the segments ``p0``–``p1`` and ``q0``–``q1`` (0 when they
    cross)."""

    def cross(o, a, b) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    d1, d2 = cross(q0, q1, p0), cross(q0, q1, p1)
    d3, d4 = cross(p0, p1, q0), cross(p0, p1, q1)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return min(
        point_segment_distance(p0, q0, q1),
        point_segment_distance(p1, q0, q1),
        point_segment_distance(q0, p0, p1),
        point_segment_distance(q1, p0, p1),
    )


#: Where a plain-float route-to-wall distance lies within this (m) of the clearance, the
#: decision is left to the NumPy distance (:func:`segment_distance`); farther off, both give
#: the same answer (they differ by rounding, ~1e-15 m at the arenas' sizes).
CLEARANCE_MARGIN_M = 1e-9


def _point_segment_distance_xy(px, py, ax, ay, bx, by) -> float:
    """:func:`point_segment_distance` on plain floats (the same formula; the dot products and
    the norm may round differently in the last bit)."""
    abx, aby = bx - ax, by - ay
    denom = abx * abx + aby * aby
    t = 0.0 if denom == 0.0 else min(1.0, max(0.0, ((px - ax) * abx + (py - ay) * aby) / denom))
    return math.hypot(ax + t * abx - px, ay + t * aby - py)


def _segment_distance_xy(p0, p1, q0, q1) -> float:
    """:func:`segment_distance` on ``(x, y)`` tuples of floats: the same crossing test (the
    cross products with the same float operations), the endpoint distances in plain floats."""

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    d1, d2 = cross(q0, q1, p0), cross(q0, q1, p1)
    d3, d4 = cross(p0, p1, q0), cross(p0, p1, q1)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return min(
        _point_segment_distance_xy(*p0, *q0, *q1),
        _point_segment_distance_xy(*p1, *q0, *q1),
        _point_segment_distance_xy(*q0, *p0, *p1),
        _point_segment_distance_xy(*q1, *p0, *p1),
    )


def _walls(*polylines: tuple[tuple[float, float], ...]) -> tuple[np.ndarray, ...]:
    """Wall segments (2, 2) of open polylines (the world closes a polygon of k > 2 vertices,
    so a bent wall is given as its segments)."""
    return tuple(
        np.array([line[i], line[i + 1]], dtype=np.float64)
        for line in polylines
        for i in range(len(line) - 1)
    )


class InteractionScenario(Scenario):
    """A named encounter: a fixed robot route, optional walls, a crowd in flows.

    Subclasses set ``name``, ``robot_start_m`` and ``robot_goals_m``, ``walls`` (segments),
    ``config_defaults`` and ``arena_half_size_m``, and implement ``_sample_start`` /
    ``_sample_goal``. A sampled human's start, goal and the straight line between them must
    clear the walls (the blind corner checks its two legs instead).
    """

    robot_start_m: tuple[float, float] = (0.0, -4.0)
    robot_goals_m: tuple[tuple[float, float], ...] = ((0.0, 4.0),)
    walls: tuple[np.ndarray, ...] = ()
    #: EnvConfig values this scenario's env uses unless the caller sets them (read-only).
    config_defaults: Mapping[str, Any] = MappingProxyType({})
    arena_half_size_m = 6.5

    def robot_route(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.robot_start_m), np.array(self.robot_goals_m, dtype=np.float64)

    def robot_routes(self, num_robots: int) -> list[tuple[np.ndarray, np.ndarray]]:
        if self.walls and num_robots > 1:
            raise ValueError(
                f"scenario {self.name!r} has walls and one robot route; num_robots={num_robots} "
                "is not supported (rotated routes would cross the walls): use num_robots=1"
            )
        return super().robot_routes(num_robots)

    def obstacles(self) -> tuple[np.ndarray, ...]:
        return tuple(w.copy() for w in self.walls)

    def wall_distance(self, p: np.ndarray) -> float:
        """Distance (m) from point ``p`` to the nearest wall (inf without walls)."""
        return min((point_segment_distance(p, a, b) for a, b in self.walls), default=math.inf)

    def route_wall_distance(self, p: np.ndarray, q: np.ndarray) -> float:
        """Distance (m) from the segment ``p``–``q`` to the nearest wall (inf without walls)."""
        return min((segment_distance(p, q, a, b) for a, b in self.walls), default=math.inf)

    def route_clear(self, p: np.ndarray, q: np.ndarray, clear: float) -> bool:
        """``route_wall_distance(p, q) >= clear``, decided from plain floats unless their
        distance lies within ``CLEARANCE_MARGIN_M`` of ``clear`` (then by the NumPy one): the
        same answer at a fraction of the cost (the rejection loop asks it on every try)."""
        walls = self.__dict__.get("_wall_xy")
        if walls is None:
            walls = [(tuple(a), tuple(b)) for a, b in (w.tolist() for w in self.walls)]
            self._wall_xy = walls
        p_xy, q_xy = tuple(p.tolist()), tuple(q.tolist())
        near = min((_segment_distance_xy(p_xy, q_xy, a, b) for a, b in walls), default=math.inf)
        if near >= clear + CLEARANCE_MARGIN_M:
            return True
        if near <= clear - CLEARANCE_MARGIN_M:
            return False
        return self.route_wall_distance(p, q) >= clear

    def _feasible(self, start: np.ndarray, goal: np.ndarray) -> bool:
        if not self.walls:
            return True
        return self.route_clear(start, goal, self.human_radius_m + WALL_CLEARANCE_M)


class FrontalApproachScenario(InteractionScenario):
    """Humans walk head-on towards the robot along its path.

    Robot (0, −4) → (0, 4). Each human starts at x ~ U(−0.5, 0.5), y ~ U(0, 4.5) (ahead of the
    robot: where it starts sets when it meets the robot) and walks 11 m straight down (−y), so
    its goal lies behind the robot's start (y ∈ [−11, −6.5]). Defaults: 3 humans, no
    walk-back, 20 s.
    """

    name = "frontal_approach"
    config_defaults = MappingProxyType(
        {"num_humans": 3, "humans_return": False, "time_limit_per_goal_s": 20.0}
    )
    LATERAL_M = 0.5
    START_Y_M = (0.0, 4.5)
    TRAVEL_M = 11.0

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        return np.array(
            [rng.uniform(-self.LATERAL_M, self.LATERAL_M), rng.uniform(*self.START_Y_M)]
        )

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return start + np.array([0.0, -self.TRAVEL_M])

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        sx = rng.uniform(-self.LATERAL_M, self.LATERAL_M)
        sy = rng.uniform(*self.START_Y_M)
        return sx, sy, sx + 0.0, sy + -self.TRAVEL_M


class OvertakingScenario(InteractionScenario):
    """Slower humans ahead walk the robot's way; the robot must overtake them.

    Robot (0, −4) → (0, 4). Each human starts at x ~ U(−0.5, 0.5), y ~ U(−3, 1.5) and walks
    12 m straight up (+y) at its own preferred speed ~ U(0.3, 0.5) m/s (``human_speeds``; a
    context phase's ``human_v_pref_mps`` overrides it). The robot (1 m/s) catches a human
    starting at y₀ after (y₀ + 4)/(1 − v) s. Defaults: 2 humans, no walk-back, 25 s.
    """

    name = "overtaking"
    config_defaults = MappingProxyType(
        {"num_humans": 2, "humans_return": False, "time_limit_per_goal_s": 25.0}
    )
    LATERAL_M = 0.5
    START_Y_M = (-3.0, 1.5)
    TRAVEL_M = 12.0
    SPEED_MPS = (0.3, 0.5)

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        return np.array(
            [rng.uniform(-self.LATERAL_M, self.LATERAL_M), rng.uniform(*self.START_Y_M)]
        )

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return start + np.array([0.0, self.TRAVEL_M])

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        sx = rng.uniform(-self.LATERAL_M, self.LATERAL_M)
        sy = rng.uniform(*self.START_Y_M)
        return sx, sy, sx + 0.0, sy + self.TRAVEL_M

    def human_speeds(self, num_humans: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(*self.SPEED_MPS, size=num_humans)


class IntersectionScenario(InteractionScenario):
    """A perpendicular crossing flow at the middle of the robot's path.

    Robot (0, −4) → (0, 4). Each human enters from the left or the right (p = ½ each) at
    |x| ~ U(2, 6), y ~ U(−1, 1), and walks 12 m straight across (±x); at 1 m/s it crosses the
    robot's path 2–6 s after the start, when the robot (at the middle after 4 s) is near.
    Defaults: 4 humans, no walk-back, 20 s.
    """

    name = "intersection"
    config_defaults = MappingProxyType(
        {"num_humans": 4, "humans_return": False, "time_limit_per_goal_s": 20.0}
    )
    START_X_M = (2.0, 6.0)
    LATERAL_M = 1.0
    TRAVEL_M = 12.0

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        side = -1.0 if rng.random() < 0.5 else 1.0
        return np.array(
            [side * rng.uniform(*self.START_X_M), rng.uniform(-self.LATERAL_M, self.LATERAL_M)]
        )

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return start + np.array([-math.copysign(self.TRAVEL_M, start[0]), 0.0])

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        side = -1.0 if rng.random() < 0.5 else 1.0
        sx = side * rng.uniform(*self.START_X_M)
        sy = rng.uniform(-self.LATERAL_M, self.LATERAL_M)
        return sx, sy, sx + -math.copysign(self.TRAVEL_M, sx), sy + 0.0


class NarrowCorridorScenario(InteractionScenario):
    """A 2.2 m wide corridor with traffic both ways.

    Walls x = ±1.1 from y = −6 to 6; robot (0, −4) → (0, 4) along its axis. Each human starts at
    x ~ U(−0.55, 0.55), y ~ U(−2.5, 5.5) (ahead of the robot), walks towards the robot (−y) or
    the robot's way (+y), p = ½ each, for 9 m, and walks back (``humans_return``): the traffic
    goes on both ways all episode. Two people pass each other with 1 m to spare. Defaults: 4
    humans, walk-back, 30 s, social force's wall decay 0.1 m (``WALLED_SOCIAL_FORCE``).
    """

    name = "narrow_corridor"
    config_defaults = MappingProxyType(
        {
            "num_humans": 4,
            "humans_return": True,
            "time_limit_per_goal_s": 30.0,
            "social_force": WALLED_SOCIAL_FORCE,
        }
    )
    LATERAL_M = 0.55
    START_Y_M = (-2.5, 5.5)
    TRAVEL_M = 9.0
    walls = _walls(
        ((-CORRIDOR_HALF_WIDTH_M, -6.0), (-CORRIDOR_HALF_WIDTH_M, 6.0)),
        ((CORRIDOR_HALF_WIDTH_M, -6.0), (CORRIDOR_HALF_WIDTH_M, 6.0)),
    )

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        return np.array(
            [rng.uniform(-self.LATERAL_M, self.LATERAL_M), rng.uniform(*self.START_Y_M)]
        )

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        direction = -1.0 if rng.random() < 0.5 else 1.0
        return start + np.array([0.0, direction * self.TRAVEL_M])

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        sx = rng.uniform(-self.LATERAL_M, self.LATERAL_M)
        sy = rng.uniform(*self.START_Y_M)
        direction = -1.0 if rng.random() < 0.5 else 1.0
        return sx, sy, sx + 0.0, sy + direction * self.TRAVEL_M


class DoorwayScenario(InteractionScenario):
    """A wall across the robot's path with a 1.1 m door gap; humans pass it both ways.

    Wall y = 0 from x = −6 to 6 with the gap x ∈ (−0.55, 0.55); robot (0, −4) → (0, 4) through
    the gap. Each human starts on the far side (walking towards the robot, p = ½) or on the
    robot's side, at x ~ U(−2.5, 2.5), |y| ~ U(1.5, 5.5), and walks through the door at
    x = c ~ U(−0.15, 0.15) on to a goal U(1.5, 5) m past it along the same straight line; only
    lines that clear the door posts by 0.1 m are kept, so every route passes the gap. A human
    pushed off its line so that the wall blocks its way heads for the door first
    (``human_targets``). Humans walk back through it (``humans_return``). Only one person fits
    the door at a time.
    Defaults: 4 humans, walk-back, 30 s, social force's wall decay 0.1 m.
    """

    name = "doorway"
    config_defaults = MappingProxyType(
        {
            "num_humans": 4,
            "humans_return": True,
            "time_limit_per_goal_s": 30.0,
            "social_force": WALLED_SOCIAL_FORCE,
        }
    )
    START_X_M = 2.5
    START_Y_M = (1.5, 5.5)
    DOOR_AIM_M = 0.15
    BEYOND_M = (1.5, 5.0)
    DOOR_WAY_POINT_M = 0.5
    walls = _walls(((-6.0, 0.0), (-DOOR_HALF_WIDTH_M, 0.0)), ((DOOR_HALF_WIDTH_M, 0.0), (6.0, 0.0)))

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        side = 1.0 if rng.random() < 0.5 else -1.0  # +1: the far side (walks towards the robot)
        return np.array(
            [rng.uniform(-self.START_X_M, self.START_X_M), side * rng.uniform(*self.START_Y_M)]
        )

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        door = np.array([rng.uniform(-self.DOOR_AIM_M, self.DOOR_AIM_M), 0.0])
        direction = (door - start) / np.hypot(*(door - start))
        return door + direction * rng.uniform(*self.BEYOND_M)

    def human_targets(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """A human whose straight line to its goal crosses the wall outside the door (it was
        pushed off its line) heads for the door's middle, 0.5 m past the wall, instead."""
        py, gy = positions[:, 1], goals[:, 1]
        crossing = py * gy < 0
        if not crossing.any():
            return goals
        t = np.where(crossing, py / np.where(crossing, py - gy, 1.0), 0.0)
        x_at_wall = positions[:, 0] + t * (goals[:, 0] - positions[:, 0])
        blocked = crossing & (np.abs(x_at_wall) > DOOR_HALF_WIDTH_M - self.human_radius_m)
        if not blocked.any():
            return goals
        targets = goals.copy()
        targets[blocked, 0] = 0.0
        targets[blocked, 1] = np.sign(gy[blocked]) * self.DOOR_WAY_POINT_M
        return targets


class BlindCornerScenario(InteractionScenario):
    """An L-shaped corridor; humans come round the corner unseen.

    Two 2.2 m wide arms: the robot's, x ∈ [−1.1, 1.1] from y = −6 up to the corner, and the
    hidden one, y ∈ [0.9, 3.1] from the corner out to x = 9 (beyond the picture). The robot
    goes (0, −4) → (0, 2) (the corner) → (4.5, 2): two route goals, each a straight line along
    an arm. Each human
    starts in the hidden arm at x ~ U(2.5, 8.5), y ~ U(1.45, 2.55) (its distance to the corner
    sets when it appears) and heads for x ~ U(−0.55, 0.55), y ~ U(−9.5, −4.5), down the robot’s
    arm, by way of the corner's middle (0, 2) (``human_targets``: while it is in the other arm
    than its goal). Humans walk back (``humans_return``), round the corner again. The inner wall
    hides them from a robot in its arm until they reach the corner: the default ``sensor`` is
    ``{"occlusion": True}`` (walls and nearer bodies hide what lies behind them; unlimited
    range, all round, no noise), ``sensor=None`` shows every human. Defaults: 3 humans,
    walk-back, 15 s per route goal (30 s), social force's wall decay 0.1 m, the occluding
    sensor.
    """

    name = "blind_corner"
    config_defaults = MappingProxyType(
        {
            "num_humans": 3,
            "humans_return": True,
            "time_limit_per_goal_s": 15.0,
            "social_force": WALLED_SOCIAL_FORCE,
            "sensor": MappingProxyType({"occlusion": True}),
        }
    )
    robot_goals_m = ((0.0, 2.0), (4.5, 2.0))
    CORNER_Y_M = 2.0
    #: A human heading for the robot's arm turns to its goal once x < this; one heading for the
    #: hidden arm once y > CORNER_Y_M − this.
    TURN_M = 0.6
    START_X_M = (2.5, 8.5)
    LATERAL_M = 0.55
    GOAL_Y_M = (-9.5, -4.5)
    arena_half_size_m = 7.5
    walls = _walls(
        ((-1.1, -6.0), (-1.1, 3.1), (9.0, 3.1)),  # outer wall
        ((1.1, -6.0), (1.1, 0.9), (9.0, 0.9)),  # inner wall (its corner hides the humans)
    )

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        return np.array(
            [
                rng.uniform(*self.START_X_M),
                self.CORNER_Y_M + rng.uniform(-self.LATERAL_M, self.LATERAL_M),
            ]
        )

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.array([rng.uniform(-self.LATERAL_M, self.LATERAL_M), rng.uniform(*self.GOAL_Y_M)])

    def _feasible(self, start: np.ndarray, goal: np.ndarray) -> bool:
        # Both legs (start -> corner, corner -> goal) clear of the walls.
        corner = np.array([0.0, self.CORNER_Y_M])
        clear = self.human_radius_m + WALL_CLEARANCE_M
        return self.route_clear(start, corner, clear) and self.route_clear(corner, goal, clear)

    def human_targets(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The corner's middle for a human still in the other arm than its goal's."""
        x, y = positions[:, 0], positions[:, 1]
        to_robot_arm = (goals[:, 1] < self.CORNER_Y_M) & (x > self.TURN_M)
        to_hidden_arm = (goals[:, 0] > self.TURN_M) & (y < self.CORNER_Y_M - self.TURN_M)
        turning = to_robot_arm | to_hidden_arm
        if not turning.any():
            return goals
        targets = goals.copy()
        targets[turning] = (0.0, self.CORNER_Y_M)
        return targets


class ParallelTrafficScenario(InteractionScenario):
    """Flows of humans walking parallel to the robot, both directions, in lanes.

    Robot (0, −4) → (0, 4) up the middle. Four lanes at x = −2.2, −1.1 (walking +y, the robot's
    way) and x = 1.1, 2.2 (walking −y, towards it). Each human joins a lane (uniformly), starts
    at y ~ U(−6.5, 6.5) with x jittered by U(−0.15, 0.15), and walks 14 m along it. A robot
    keeping to x = 0 clears the lanes by 0.35 m at least. Defaults: 8 humans, no walk-back, 20 s.
    """

    name = "parallel_traffic"
    config_defaults = MappingProxyType(
        {"num_humans": 8, "humans_return": False, "time_limit_per_goal_s": 20.0}
    )
    LANES_X_M = (-2.2, -1.1, 1.1, 2.2)
    LANE_JITTER_M = 0.15
    START_Y_M = (-6.5, 6.5)
    TRAVEL_M = 14.0

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        lane = self.LANES_X_M[int(rng.integers(len(self.LANES_X_M)))]
        jitter = rng.uniform(-self.LANE_JITTER_M, self.LANE_JITTER_M)
        return np.array([lane + jitter, rng.uniform(*self.START_Y_M)])

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        # Lanes left of the robot walk its way (+y), lanes right of it towards it (−y).
        return start + np.array([0.0, self.TRAVEL_M if start[0] < 0 else -self.TRAVEL_M])

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        lane = self.LANES_X_M[int(rng.integers(len(self.LANES_X_M)))]
        sx = lane + rng.uniform(-self.LANE_JITTER_M, self.LANE_JITTER_M)
        sy = rng.uniform(*self.START_Y_M)
        return sx, sy, sx + 0.0, sy + (self.TRAVEL_M if sx < 0 else -self.TRAVEL_M)


#: Every interaction scenario class, by registry name.
INTERACTION_SCENARIOS: dict[str, type[InteractionScenario]] = {
    cls.name: cls
    for cls in (
        FrontalApproachScenario,
        OvertakingScenario,
        IntersectionScenario,
        NarrowCorridorScenario,
        DoorwayScenario,
        BlindCornerScenario,
        ParallelTrafficScenario,
    )
}
