"""Scenarios: where the robot goes and where the crowd starts and heads."""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod

import numpy as np

#: Robot start and goal of the classic 8 m crossing (CrowdNav).
ROBOT_START = np.array([0.0, -4.0])
ROBOT_GOAL = np.array([0.0, 4.0])
#: Give up after this many rejected samples for one human (a crowd that cannot fit).
MAX_SAMPLE_TRIES = 10_000


@functools.cache
def _pair_is_own(cls: type) -> bool:
    """Whether ``cls._sample_pair`` is the default (it calls the two draws) or defined where
    (or below where) ``_sample_start`` and ``_sample_goal`` are: then it stands for them."""

    def owner(name: str) -> type:
        return next(k for k in cls.__mro__ if name in vars(k))

    pair = owner("_sample_pair")
    return pair is Scenario or all(
        issubclass(pair, owner(name)) for name in ("_sample_start", "_sample_goal")
    )


class Scenario(ABC):
    """A robot route plus a crowd generator.

    Args:
        human_radius_m: radius of every human (for spacing the starts).
        robot_radius_m: radius of the robot.
        discomfort_dist_m: extra spacing between sampled starts (and between goals).
    """

    name: str = "base"
    #: Half the side of the square that the renderer shows, metres.
    arena_half_size_m: float = 6.0
    #: Whether the crowd is replayed from a recording: the episode then asks the scenario for
    #: its crowd and route with ``draw_replay(rng)`` (``socnav_envs.replay.ReplayScenario``).
    replays: bool = False

    def __init__(self, human_radius_m: float, robot_radius_m: float, discomfort_dist_m: float):
        self.human_radius_m = human_radius_m
        self.robot_radius_m = robot_radius_m
        self.discomfort_dist_m = discomfort_dist_m

    def robot_route(self) -> tuple[np.ndarray, np.ndarray]:
        """Robot start (2,) and goals (k, 2). Fixed per scenario (the paper's protocol)."""
        return ROBOT_START.copy(), ROBOT_GOAL[None].copy()

    def robot_routes(self, num_robots: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Start and goals of each of ``num_robots`` robots (the multi-robot env).

        Robot 0 has :meth:`robot_route`; robot k has it rotated by 2πk/R about the arena
        centre, so R robots cross the crowd (and each other) symmetrically: on the circle they
        head for antipodes and meet in the middle. One robot gets exactly :meth:`robot_route`.
        """
        if num_robots < 1:
            raise ValueError(f"num_robots={num_robots!r} must be >= 1")
        start, goals = self.robot_route()
        routes = [(start, goals)]
        for k in range(1, num_robots):
            angle = 2.0 * np.pi * k / num_robots
            c, s = np.cos(angle), np.sin(angle)
            rot = np.array([[c, -s], [s, c]])
            routes.append((np.round(rot @ start, 12), np.round(goals @ rot.T, 12)))
        return routes

    def obstacles(self) -> tuple[np.ndarray, ...]:
        """The scenario's static walls, each a (k, 2) vertex array (k == 2: a segment); the
        episode adds them to ``EnvConfig.obstacles``. None by default."""
        return ()

    def human_speeds(self, num_humans: int, rng: np.random.Generator) -> np.ndarray | None:
        """Preferred speeds (num_humans,) in m/s of this episode's humans, drawn once per reset
        right after :meth:`sample_humans`; ``None`` (default, draws nothing): every human walks
        at ``WorldConfig.human_v_pref_mps``. A context phase that sets ``human_v_pref_mps``
        overrides them while it holds."""
        return None

    def human_targets(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Where each human heads now, (n, 2), from its position and goal (n, 2): the point the
        human policies steer to. A scenario with walls returns a way point (a door, a corner)
        for a human whose straight line to its goal the walls block; by default (open ground)
        ``goals`` itself."""
        return goals

    def _feasible(self, start: np.ndarray, goal: np.ndarray) -> bool:
        """Whether a sampled human start and goal may be used (e.g. clear of the walls); a
        rejected pair is drawn again. Everything is feasible by default."""
        return True

    @abstractmethod
    def _sample_start(self, rng: np.random.Generator) -> np.ndarray: ...

    @abstractmethod
    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        """One draw of a human's start and goal as plain floats ``(sx, sy, gx, gy)``: exactly
        :meth:`_sample_start` then :meth:`_sample_goal` (the same generator calls in the same
        order, the same values). Scenarios override it with the same arithmetic on Python
        floats (no NumPy array per draw); the rejection loop of :meth:`sample_humans` calls it
        once per try."""
        start = self._sample_start(rng)
        goal = self._sample_goal(start, rng)
        return float(start[0]), float(start[1]), float(goal[0]), float(goal[1])

    def _pair_draw(self):
        """The draw of :meth:`sample_humans`: :meth:`_sample_pair` where the class that defines
        it also defines (or inherits from the definers of) ``_sample_start`` and
        ``_sample_goal``; else (a subclass that replaced one of them but kept an inherited fast
        pair) the formulation by the two methods themselves."""
        if _pair_is_own(type(self)):
            return self._sample_pair
        return lambda rng: Scenario._sample_pair(self, rng)

    def _feasibility(self):
        """The pair check of :meth:`sample_humans`: ``None`` where the scenario keeps the
        default (everything feasible: nothing to call), else its :meth:`_feasible`."""
        if type(self)._feasible is Scenario._feasible:
            return None
        return self._feasible

    def sample_humans(
        self,
        num_humans: int,
        rng: np.random.Generator,
        avoid_starts: np.ndarray,
        avoid_goals: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rejection-sample human starts and goals (CrowdNav's scheme).

        A start must keep ``r_sum + discomfort_dist`` from every other start and from the
        ``avoid_starts`` (the robots' starts); likewise goals among goals and ``avoid_goals``;
        and the pair must pass :meth:`_feasible`. Each try draws one :meth:`_sample_pair`;
        the distances are ``math.dist`` of plain floats (a NaN distance rejects, as
        ``d >= min_gap`` fails).
        """
        min_gap = 2 * max(self.human_radius_m, self.robot_radius_m) + self.discomfort_dist_m
        # Plain-float points for the distance checks (math.dist: no numpy call per pair).
        # (tolist: the float() of each element, in one call)
        start_xy = [(x, y) for x, y in np.reshape(avoid_starts, (-1, 2)).tolist()]
        goal_xy = [(x, y) for x, y in np.reshape(avoid_goals, (-1, 2)).tolist()]
        n_fixed_s, n_fixed_g = len(start_xy), len(goal_xy)
        draw, feasible, dist = self._pair_draw(), self._feasibility(), math.dist
        for i in range(num_humans):
            for _ in range(MAX_SAMPLE_TRIES):
                sx, sy, gx, gy = draw(rng)
                s_xy, g_xy = (sx, sy), (gx, gy)
                for s in start_xy:
                    if not dist(s_xy, s) >= min_gap:
                        break
                else:
                    for g in goal_xy:
                        if not dist(g_xy, g) >= min_gap:
                            break
                    else:
                        if feasible is None or feasible(np.array(s_xy), np.array(g_xy)):
                            break
            else:
                raise RuntimeError(
                    f"{self.name}: could not place human {i} of {num_humans} without overlap "
                    f"after {MAX_SAMPLE_TRIES} tries; use fewer humans or a larger arena"
                )
            start_xy.append(s_xy)
            goal_xy.append(g_xy)
        return (
            np.array(start_xy[n_fixed_s:], dtype=np.float64).reshape(-1, 2),
            np.array(goal_xy[n_fixed_g:], dtype=np.float64).reshape(-1, 2),
        )
