"""What the renderer draws: a plain snapshot, built by the envs, free of simulator objects."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RenderState:
    """One frame's content. Positions in metres, world frame (x right, y up).

    Attributes:
        arena_half_size_m: the view spans [-h, h] in x and y (centred on the origin).
        robot_positions: (R, 2).
        robot_radii: (R,).
        robot_headings: (R,) radians (drawn as a heading line).
        robot_routes: per robot, its start followed by its goals, (k + 1, 2).
        robot_goal_index: (R,) index of the current goal in the robot's goal list (0-based; equal
            to the number of goals once all are reached).
        robot_collided: (R,) bool, draw a collision marker.
        robot_names: per robot, a label (single-robot env: ``["robot"]``).
        human_positions: (n, 2).
        human_radii: (n,).
        human_policies: per human, its policy name (``"orca"``, ``"social_force"``, ``"linear"``,
            ``"static"``, ``"learned"`` ...), used for colour.
        human_goals: (n, 2).
        trails: (T, R + n, 2) the last T positions of robots then humans (oldest first).
        discomfort_dist_m: radius of the discomfort ring drawn around each robot, beyond its disc.
        obstacles: static polygons (k, 2); k == 2 is a wall segment.
        time_s: simulated time.
        step: control step count.
        text: extra lines to print (e.g. ``{"reward": "0.00", "min dist": "0.41 m"}``).
    """

    arena_half_size_m: float
    robot_positions: np.ndarray
    robot_radii: np.ndarray
    robot_headings: np.ndarray
    robot_routes: tuple[np.ndarray, ...]
    robot_goal_index: np.ndarray
    robot_collided: np.ndarray
    robot_names: tuple[str, ...]
    human_positions: np.ndarray
    human_radii: np.ndarray
    human_policies: tuple[str, ...]
    human_goals: np.ndarray
    trails: np.ndarray
    discomfort_dist_m: float
    obstacles: tuple[np.ndarray, ...] = ()
    time_s: float = 0.0
    step: int = 0
    text: dict[str, str] = field(default_factory=dict)
