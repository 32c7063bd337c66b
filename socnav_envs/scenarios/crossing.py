"""Circle crossing, square crossing and the paper's long multi-goal routes."""

from __future__ import annotations

import math

import numpy as np

from socnav_envs.scenarios.base import ROBOT_START, Scenario


class CircleCrossingScenario(Scenario):
    """Humans start on a circle (with uniform noise) and head for the antipode.

    Args:
        circle_radius_m: circle radius (4 m in the paper).
        start_noise_m: full width of the uniform noise added to x and y of each start.
    """

    name = "circle_crossing"

    def __init__(self, *, circle_radius_m: float, start_noise_m: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.circle_radius_m = circle_radius_m
        self.start_noise_m = start_noise_m
        self.arena_half_size_m = circle_radius_m + 2.0

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        angle = rng.random() * 2.0 * math.pi
        noise = (rng.random(2) - 0.5) * self.start_noise_m
        return self.circle_radius_m * np.array([math.cos(angle), math.sin(angle)]) + noise

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return -start

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        # _sample_start and _sample_goal on Python floats: the same draws, the same operations.
        angle = rng.random() * 2.0 * math.pi
        nx, ny = rng.random(2).tolist()
        r, w = self.circle_radius_m, self.start_noise_m
        sx = r * math.cos(angle) + (nx - 0.5) * w
        sy = r * math.sin(angle) + (ny - 0.5) * w
        return sx, sy, -sx, -sy


class SquareCrossingScenario(Scenario):
    """Humans start in one half of a square (left or right) and head for a point in the other.

    Args:
        square_width_m: side of the square (10 m in the paper).
    """

    name = "square_crossing"

    def __init__(self, *, square_width_m: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.square_width_m = square_width_m
        self.arena_half_size_m = square_width_m / 2 + 1.0

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        sign = -1.0 if rng.random() > 0.5 else 1.0
        w = self.square_width_m
        return np.array([rng.random() * w * 0.5 * sign, (rng.random() - 0.5) * w])

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        sign = -1.0 if start[0] > 0 else 1.0
        w = self.square_width_m
        return np.array([rng.random() * w * 0.5 * sign, (rng.random() - 0.5) * w])

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        # _sample_start and _sample_goal on Python floats: the same draws, the same operations.
        w = self.square_width_m
        sign = -1.0 if rng.random() > 0.5 else 1.0
        sx = rng.random() * w * 0.5 * sign
        sy = (rng.random() - 0.5) * w
        sign = -1.0 if sx > 0 else 1.0
        gx = rng.random() * w * 0.5 * sign
        return sx, sy, gx, (rng.random() - 0.5) * w


def center_route() -> np.ndarray:
    """The 40 m route: (0,-4) -> (0,4) -> (0,-4) -> (0,0) -> (4,0) -> (-4,0) -> (0,0) -> (0,-4)."""
    return np.array([[0, 4], [0, -4], [0, 0], [4, 0], [-4, 0], [0, 0], [0, -4]], dtype=np.float64)


def circle_route(radius_m: float = 4.0, laps: int = 3) -> np.ndarray:
    """The 68 m route: quarter-circle hops around the radius-4 circle from (0,-4), 3 laps."""
    angles = -math.pi / 2 + np.arange(1, 4 * laps + 1) * (math.pi / 2)
    points = radius_m * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.round(points, 12)


ROUTES = {"center": center_route, "circle": circle_route}


class LongMultiGoalScenario(Scenario):
    """A multi-goal robot route through a circle- or square-crossing crowd.

    Args:
        route: ``"center"`` (40 m) or ``"circle"`` (68 m).
        crowd: the :class:`Scenario` generating the humans.
    """

    name = "long_multi_goal"

    def __init__(self, *, route: str, crowd: Scenario, **kwargs) -> None:
        super().__init__(**kwargs)
        if route not in ROUTES:
            raise ValueError(f"route={route!r} is not valid; allowed: {sorted(ROUTES)}")
        self.route = route
        self.crowd = crowd
        self.arena_half_size_m = crowd.arena_half_size_m

    def robot_route(self) -> tuple[np.ndarray, np.ndarray]:
        return ROBOT_START.copy(), ROUTES[self.route]()

    def _sample_start(self, rng: np.random.Generator) -> np.ndarray:
        return self.crowd._sample_start(rng)

    def _sample_goal(self, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.crowd._sample_goal(start, rng)

    def _sample_pair(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        return self.crowd._sample_pair(rng)
