"""What the renderer draws: a plain snapshot, built by the envs, free of simulator objects.

:func:`check_state` is the renderer's check of the shapes its drawing code relies on.
"""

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
        sensor_range_m: the robots' sensor range (``inf``: unlimited), drawn with
            ``sensor_fov_rad`` as a field-of-view wedge (a circle at 2π) at every robot;
            ``None``: no sensor, nothing drawn.
        sensor_fov_rad: the sensor's field of view, centred on each robot's heading.
        human_detected: (n,) bool, the humans the sensor reports this step (the others are
            drawn hollow); ``None``: all drawn as detected.
        human_group_ids: (n,) int, each human's group (members are joined by a thin line; -1:
            alone); ``None``: nobody is in a group.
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
    sensor_range_m: float | None = None
    sensor_fov_rad: float = 2.0 * np.pi
    human_detected: np.ndarray | None = None
    human_group_ids: np.ndarray | None = None


def check_state(state: RenderState) -> None:
    """Shapes that the drawing code relies on; a clear error instead of a garbled frame."""
    if not isinstance(state, RenderState):
        raise TypeError(f"expected a RenderState, got {type(state).__name__}")
    if not (np.isfinite(state.arena_half_size_m) and state.arena_half_size_m > 0):
        raise ValueError(f"arena_half_size_m must be > 0, got {state.arena_half_size_m}")
    robots = np.asarray(state.robot_positions)
    humans = np.asarray(state.human_positions)
    n_robots = 0 if robots.size == 0 else len(robots)
    n_humans = 0 if humans.size == 0 else len(humans)
    for name, arr, n in (
        ("robot_positions", robots, n_robots),
        ("human_positions", humans, n_humans),
    ):
        if n and (arr.ndim != 2 or arr.shape[1] != 2):
            raise ValueError(f"{name} must have shape (n, 2), got {arr.shape}")
        if n and not np.isfinite(arr).all():
            raise ValueError(f"{name} contains non-finite values: {arr}")
    per_robot = (
        "robot_radii",
        "robot_headings",
        "robot_routes",
        "robot_goal_index",
        "robot_collided",
        "robot_names",
    )
    for name in per_robot:
        if len(getattr(state, name)) != n_robots:
            raise ValueError(
                f"len({name}) = {len(getattr(state, name))}, expected {n_robots} (one per robot)"
            )
    if state.human_detected is not None and len(state.human_detected) != n_humans:
        raise ValueError(
            f"len(human_detected) = {len(state.human_detected)}, expected {n_humans} (one per "
            "human)"
        )
    if state.sensor_range_m is not None and not (
        state.sensor_range_m > 0 and 0 < state.sensor_fov_rad <= 2 * np.pi + 1e-12
    ):
        raise ValueError(
            f"sensor_range_m={state.sensor_range_m} must be > 0 and sensor_fov_rad="
            f"{state.sensor_fov_rad} in (0, 2π]"
        )
    if state.human_group_ids is not None and len(state.human_group_ids) != n_humans:
        raise ValueError(
            f"len(human_group_ids) = {len(state.human_group_ids)}, expected {n_humans} (one per "
            "human)"
        )
    for name in ("human_radii", "human_policies", "human_goals"):
        if len(getattr(state, name)) != n_humans:
            raise ValueError(
                f"len({name}) = {len(getattr(state, name))}, expected {n_humans} (one per human)"
            )
    trails = np.asarray(state.trails)
    if trails.size and (trails.ndim != 3 or trails.shape[1:] != (n_robots + n_humans, 2)):
        raise ValueError(
            f"trails must have shape (T, R + n, 2) = (T, {n_robots + n_humans}, 2), "
            f"got {trails.shape}"
        )
    for k, polygon in enumerate(state.obstacles):
        poly = np.asarray(polygon)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 2:
            raise ValueError(f"obstacles[{k}] must have shape (k >= 2, 2), got {poly.shape}")
