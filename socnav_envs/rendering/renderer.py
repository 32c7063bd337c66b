"""Draw a :class:`RenderState` onto one offscreen pygame Surface.

``Renderer.render`` (``render_mode="rgb_array"``) needs no display and no audio: it initialises
only ``pygame.font``, draws on a plain offscreen ``pygame.Surface`` and copies its pixels out, so
it works on a headless server without ``SDL_VIDEODRIVER`` or ``SDL_AUDIODRIVER`` set.
``Renderer.show`` (``render_mode="human"``) lazily initialises ``pygame.display``, opens a window
and blits the same surface into it; ``Renderer.close`` shuts the display down again. On a
headless Linux machine (neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` set) it uses SDL's ``dummy``
video driver unless ``SDL_VIDEODRIVER`` is set, so no window opens and SDL prints nothing
(it would otherwise probe Wayland and print an ``XDG_RUNTIME_DIR`` error before falling back).

Example:
    >>> renderer = Renderer(640, 640)
    >>> frame = renderer.render(state)  # (640, 640, 3) uint8

The drawing is split by responsibility: :mod:`~socnav_envs.rendering.style` (palette, sizes),
:mod:`~socnav_envs.rendering.primitives` (discs, stars, dashes),
:mod:`~socnav_envs.rendering.panels` (text box, legend, off-view markers) and this module (the
frame: background, obstacles, trails, routes, humans, robots, pixel readout). The palette's
names are importable from here as before.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pygame
import pygame.gfxdraw

from socnav_envs.rendering.panels import PanelsMixin
from socnav_envs.rendering.primitives import dashed_circle, dashed_line, disc, star
from socnav_envs.rendering.state import RenderState, check_state
from socnav_envs.rendering.style import (
    AXIS_COLOUR,
    BACKGROUND_COLOUR,
    BORDER_COLOUR,
    COLLISION_COLOUR,
    GOAL_RADIUS_M,
    GRID_COLOUR,
    GRID_STEPS_M,
    GROUP_LINK_COLOUR,
    HUMAN_COLOURS,
    LABEL_MULTIPLES,
    MARGIN_COLOUR,
    MAX_GRID_LINES,
    MAX_TICK_LABELS,
    OBSTACLE_EDGE,
    OBSTACLE_FILL,
    OUTLINE_COLOUR,
    REACHED_EDGE,
    REACHED_FILL,
    ROBOT_COLOURS,
    SENSOR_EDGE_ALPHA,
    SENSOR_FILL_ALPHA,
    TEXT_ALPHA,
    TEXT_COLOUR,
    TICK_LABEL_COLOUR,
    UNKNOWN_HUMAN_COLOUR,
    WALL_WIDTH_M,
    Colour,
    darken,
    human_colour,
    mix,
    robot_colour,
)

__all__ = [
    "AXIS_COLOUR",
    "BACKGROUND_COLOUR",
    "BORDER_COLOUR",
    "COLLISION_COLOUR",
    "GOAL_RADIUS_M",
    "GRID_COLOUR",
    "GRID_STEPS_M",
    "HUMAN_COLOURS",
    "LABEL_MULTIPLES",
    "MARGIN_COLOUR",
    "MAX_GRID_LINES",
    "MAX_TICK_LABELS",
    "OBSTACLE_EDGE",
    "OBSTACLE_FILL",
    "OUTLINE_COLOUR",
    "PX_LIMIT",
    "READOUT_DEPTH",
    "READOUT_RGB_MASKS",
    "REACHED_EDGE",
    "REACHED_FILL",
    "ROBOT_COLOURS",
    "TEXT_ALPHA",
    "TEXT_COLOUR",
    "TICK_LABEL_COLOUR",
    "UNKNOWN_HUMAN_COLOUR",
    "WALL_WIDTH_M",
    "Colour",
    "Renderer",
    "RenderState",
    "human_colour",
    "robot_colour",
]

PX_LIMIT = 20_000  # clamp pixel coordinates (gfxdraw takes 16-bit integers)
# Frames are read out through a 24-bit surface with R, G, B in memory order: one SDL blit plus a
# plain memory copy (~0.3 ms at 640x640) instead of numpy's strided transpose of the default
# 32-bit XRGB surface (~1.5 ms). Drawing stays on the 32-bit surface (pygame.draw.aalines has
# crashed on 24-bit surfaces).
READOUT_DEPTH = 24
READOUT_RGB_MASKS = (0x0000FF, 0x00FF00, 0xFF0000, 0)


def _default_headless_driver() -> None:
    """``SDL_VIDEODRIVER=dummy`` on a Linux machine without a display, unless the user set one."""
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if sys.platform.startswith("linux") and headless:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


class Renderer(PanelsMixin):
    """Draws :class:`RenderState` snapshots; one offscreen Surface, reused every frame.

    Args:
        width_px: frame width.
        height_px: frame height.
        show_human_goals: draw a faint line from each human to its goal.
        show_legend: draw a legend of the robots and the human policies present.

    The arena ``[-h, h]^2`` (``h = state.arena_half_size_m``) is drawn as the largest centred
    square that leaves a margin for the axis tick labels; y points up.
    """

    def __init__(
        self,
        width_px: int = 640,
        height_px: int = 640,
        *,
        show_human_goals: bool = False,
        show_legend: bool = True,
    ):
        if int(width_px) < 64 or int(height_px) < 64:
            raise ValueError(f"frame must be at least 64x64 px, got {width_px}x{height_px}")
        self.width_px = int(width_px)
        self.height_px = int(height_px)
        self.show_human_goals = bool(show_human_goals)
        self.show_legend = bool(show_legend)
        size = min(self.width_px, self.height_px)
        self._ui_scale = size / 640.0
        self._margin_px = max(18, int(round(0.048 * size)))
        side = size - 2 * self._margin_px
        self._arena_rect = pygame.Rect(
            (self.width_px - side) // 2, (self.height_px - side) // 2, side, side
        )
        self._reset_pygame_objects()

    # ------------------------------------------------------------------ public API

    def render(self, state: RenderState) -> np.ndarray:
        """Draw ``state`` and return the frame as an RGB ``uint8`` array ``(height, width, 3)``."""
        surface = self._draw(state)
        if self._readout is None:
            size = (self.width_px, self.height_px)
            self._readout = pygame.Surface(size, 0, READOUT_DEPTH, READOUT_RGB_MASKS)
        self._readout.blit(surface, (0, 0))
        view = pygame.surfarray.pixels3d(self._readout)  # (W, H, 3) view, locks the surface
        try:
            frame = np.array(view.transpose(1, 0, 2), dtype=np.uint8, order="C", copy=True)
        finally:
            del view  # unlock
        return frame

    def show(self, state: RenderState, fps: float | None = None) -> None:
        """Draw ``state`` into a window (``render_mode="human"``), at most ``fps`` frames/s."""
        surface = self._draw(state)
        if self._window is None:
            _default_headless_driver()
            pygame.display.init()
            self._window = pygame.display.set_mode((self.width_px, self.height_px))
            pygame.display.set_caption("socnav")
            self._clock = pygame.time.Clock()
        self._window.blit(surface, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        if fps:
            self._clock.tick(fps)

    def close(self) -> None:
        """Close the window opened by :meth:`show` (if any) and quit the display module."""
        if self._window is not None:
            pygame.display.quit()
            self._window = None
            self._clock = None

    def to_pixels(self, points_m: np.ndarray, arena_half_size_m: float) -> np.ndarray:
        """World points ``(..., 2)`` in metres -> integer pixel ``(column, row)`` ``(..., 2)``."""
        points = np.asarray(points_m, dtype=float)
        scale = self._arena_rect.width / (2.0 * arena_half_size_m)
        cx, cy = self._arena_rect.centerx, self._arena_rect.centery
        px = np.empty(points.shape, dtype=float)
        px[..., 0] = cx + points[..., 0] * scale
        px[..., 1] = cy - points[..., 1] * scale
        return np.clip(np.rint(px), -PX_LIMIT, PX_LIMIT).astype(np.int64)

    def pixels_per_metre(self, arena_half_size_m: float) -> float:
        """Drawing scale for an arena of half-size ``arena_half_size_m``."""
        return self._arena_rect.width / (2.0 * arena_half_size_m)

    # ------------------------------------------------------------------ pickling

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in (
            "_surface",
            "_readout",
            "_window",
            "_clock",
            "_fonts",
            "_text_cache",
            "_background",
            "_veils",
            "_overlay",
        ):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._reset_pygame_objects()

    def _reset_pygame_objects(self) -> None:
        self._surface: pygame.Surface | None = None
        self._readout: pygame.Surface | None = None
        self._window: pygame.Surface | None = None
        self._clock: pygame.time.Clock | None = None
        self._fonts: dict[int, pygame.font.Font] = {}
        self._text_cache: dict[tuple[str, int, Colour], pygame.Surface] = {}
        self._background: tuple[float, pygame.Surface] | None = None
        self._veils: dict[tuple[int, int], pygame.Surface] = {}
        self._overlay: pygame.Surface | None = None

    # ------------------------------------------------------------------ drawing

    def _draw(self, state: RenderState) -> pygame.Surface:
        check_state(state)
        if self._surface is None:
            pygame.font.init()  # the only pygame module an offscreen frame needs
            self._surface = pygame.Surface((self.width_px, self.height_px))
        surf = self._surface
        half = float(state.arena_half_size_m)
        surf.blit(self._background_for(half), (0, 0))
        scale = self.pixels_per_metre(half)

        surf.set_clip(self._arena_rect)
        if state.sensor_range_m is not None:
            self._draw_sensor(surf, state, half, scale)
        for polygon in state.obstacles:
            self._draw_obstacle(surf, polygon, half, scale)
        n_robots = len(state.robot_positions)
        if self.show_human_goals:
            self._draw_human_goals(surf, state, half)
        self._draw_trails(surf, state, half, n_robots)
        for i in range(n_robots):
            self._draw_route(surf, state, i, half, scale)
        if state.human_group_ids is not None:
            self._draw_group_links(surf, state, half)
        for j in range(len(state.human_positions)):
            self._draw_human(surf, state, j, half, scale)
        off_view = [i for i in range(n_robots) if not self._draw_robot(surf, state, i, half, scale)]
        surf.set_clip(None)

        panels = [self._draw_text_box(surf, state)]
        if self.show_legend:
            panels.append(self._draw_legend(surf, state))
        for i in off_view:  # last, and beside the panels, so that neither hides the other
            self._draw_offscreen_robot(
                surf, state, i, state.robot_positions[i], half, [p for p in panels if p]
            )
        return surf

    def _background_for(self, half: float) -> pygame.Surface:
        """Margin, white arena, metre grid, axes and tick labels; cached per arena size."""
        if self._background is not None and self._background[0] == half:
            return self._background[1]
        bg = pygame.Surface((self.width_px, self.height_px))
        bg.fill(MARGIN_COLOUR)
        rect = self._arena_rect
        bg.fill(BACKGROUND_COLOUR, rect)
        span = 2.0 * half
        step = next((s for s in GRID_STEPS_M if span / s <= MAX_GRID_LINES), GRID_STEPS_M[-1])
        n_lines = int(math.floor(span / step + 1e-9)) + 1
        label_every = next(
            (k for k in LABEL_MULTIPLES if math.ceil(n_lines / k) <= MAX_TICK_LABELS),
            LABEL_MULTIPLES[-1],
        )
        k_max = int(math.floor(half / step + 1e-9))
        font_px = self._font_px(13)
        tick_px = max(3, int(round(5 * self._ui_scale)))
        for k in range(-k_max, k_max + 1):
            value = k * step
            x, y = self.to_pixels(np.array([value, value]), half)
            colour = AXIS_COLOUR if k == 0 else GRID_COLOUR
            pygame.draw.line(bg, colour, (x, rect.top), (x, rect.bottom - 1))
            pygame.draw.line(bg, colour, (rect.left, y), (rect.right - 1, y))
            if k % label_every:
                continue
            label = self._text(f"{value:g}", font_px, TICK_LABEL_COLOUR)
            pygame.draw.line(bg, BORDER_COLOUR, (x, rect.bottom), (x, rect.bottom + tick_px))
            bg.blit(label, label.get_rect(midtop=(x, rect.bottom + tick_px + 1)))
            pygame.draw.line(bg, BORDER_COLOUR, (rect.left - tick_px - 1, y), (rect.left - 1, y))
            bg.blit(label, label.get_rect(midright=(rect.left - tick_px - 3, y)))
        unit = self._text("[m]", font_px, TICK_LABEL_COLOUR)
        bg.blit(
            unit,
            unit.get_rect(
                midtop=(rect.right + self._margin_px // 2 + 3, rect.bottom + tick_px + 1)
            ),
        )
        pygame.draw.rect(bg, BORDER_COLOUR, rect.inflate(2, 2), width=1)
        self._background = (half, bg)
        return bg

    def _draw_obstacle(self, surf, polygon, half: float, scale: float) -> None:
        pts = [tuple(p) for p in self.to_pixels(polygon, half)]
        if len(pts) == 2:
            width = max(3, int(round(WALL_WIDTH_M * scale)))
            pygame.draw.line(surf, OBSTACLE_EDGE, pts[0], pts[1], width)
            for p in pts:
                pygame.draw.circle(surf, OBSTACLE_EDGE, p, width // 2)
            return
        pygame.gfxdraw.filled_polygon(surf, pts, OBSTACLE_FILL)
        pygame.gfxdraw.aapolygon(surf, pts, OBSTACLE_EDGE)
        pygame.draw.polygon(surf, OBSTACLE_EDGE, pts, width=2)

    def _draw_group_links(self, surf, state: RenderState, half: float) -> None:
        """A thin line from each member of a group to the next (in index order)."""
        ids = np.asarray(state.human_group_ids)
        centres = self.to_pixels(state.human_positions, half)
        width = max(1, int(round(2 * self._ui_scale)))
        for group in np.unique(ids[ids >= 0]):
            members = np.flatnonzero(ids == group)
            for a, b in zip(members[:-1], members[1:]):
                start, end = tuple(centres[a]), tuple(centres[b])
                pygame.draw.line(surf, GROUP_LINK_COLOUR, start, end, width)

    def _draw_human_goals(self, surf, state: RenderState, half: float) -> None:
        starts = self.to_pixels(state.human_positions, half)
        goals = self.to_pixels(state.human_goals, half)
        cross = max(2, int(round(3 * self._ui_scale)))
        for j, (a, b) in enumerate(zip(starts, goals, strict=True)):
            colour = mix(human_colour(state.human_policies[j]), BACKGROUND_COLOUR, 0.65)
            pygame.draw.aaline(surf, colour, tuple(a), tuple(b))
            gx, gy = b
            pygame.draw.line(surf, colour, (gx - cross, gy - cross), (gx + cross, gy + cross), 2)
            pygame.draw.line(surf, colour, (gx - cross, gy + cross), (gx + cross, gy - cross), 2)

    def _draw_trails(self, surf, state: RenderState, half: float, n_robots: int) -> None:
        trails = np.asarray(state.trails, dtype=float)
        if trails.shape[0] < 2:
            return
        px = self.to_pixels(np.nan_to_num(trails, nan=0.0), half)
        finite = np.isfinite(trails).all(axis=-1)
        n_seg = trails.shape[0] - 1
        width = max(2, int(round(3 * self._ui_scale)))
        for a in range(trails.shape[1]):
            if a < n_robots:
                base = darken(robot_colour(a), 0.15)
            else:
                base = human_colour(state.human_policies[a - n_robots])
            for t in range(n_seg):
                if not (finite[t, a] and finite[t + 1, a]):
                    continue
                fade = 0.88 - 0.68 * (t + 1) / n_seg  # oldest nearly white, newest 20 %
                colour = mix(base, BACKGROUND_COLOUR, fade)
                pygame.draw.line(surf, colour, tuple(px[t, a]), tuple(px[t + 1, a]), width)

    def _draw_route(self, surf, state: RenderState, i: int, half: float, scale: float) -> None:
        route = np.asarray(state.robot_routes[i], dtype=float)
        if len(route) == 0:
            return
        base = robot_colour(i)
        line_colour = darken(base, 0.3)
        pts = self.to_pixels(route, half)
        dash = max(4, int(round(9 * self._ui_scale)))
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            dashed_line(surf, line_colour, a, b, dash, dash * 2 // 3, width=2)
        # start: a small hollow square
        s = max(4, int(round(6 * self._ui_scale)))
        start = pygame.Rect(0, 0, 2 * s, 2 * s)
        start.center = tuple(pts[0])
        pygame.draw.rect(surf, line_colour, start, width=2)
        goal_index = int(state.robot_goal_index[i])
        r_goal = max(7, int(round(GOAL_RADIUS_M * scale)))
        n_goals = len(route) - 1
        # reached goals first, then future ones, the current goal on top
        for g in sorted(range(n_goals), key=lambda g: (g >= goal_index, g == goal_index)):
            centre = pts[g + 1]
            if g < goal_index:
                star(surf, centre, r_goal * 0.8, REACHED_FILL, REACHED_EDGE)
            elif g == goal_index:
                star(surf, centre, r_goal * 1.2, base, OUTLINE_COLOUR)
            else:
                star(surf, centre, r_goal, BACKGROUND_COLOUR, line_colour)
        if n_goals > 1:  # number the goals; goals at the same place share one label "2,5"
            numbers: dict[tuple[int, int], list[int]] = {}
            for g in range(n_goals):
                numbers.setdefault(tuple(pts[g + 1].tolist()), []).append(g)
            for (x, y), goals in numbers.items():
                colour = REACHED_EDGE if max(goals) < goal_index else TEXT_COLOUR
                text = ",".join(str(g + 1) for g in goals)
                label = self._text(text, self._font_px(12), colour)
                surf.blit(label, label.get_rect(midleft=(x + r_goal + 2, y)))

    def _draw_human(self, surf, state: RenderState, j: int, half: float, scale: float) -> None:
        centre = self.to_pixels(state.human_positions[j], half)
        radius = max(2, int(round(float(state.human_radii[j]) * scale)))
        colour = human_colour(state.human_policies[j])
        if state.human_detected is not None and not state.human_detected[j]:
            # Undetected by the sensor: hollow, in the policy's colour.
            outline = max(2, int(round(2 * self._ui_scale)))
            disc(surf, centre, radius, BACKGROUND_COLOUR, colour, outline_px=outline)
            return
        disc(surf, centre, radius, colour, darken(colour, 0.45), outline_px=1)

    def _draw_sensor(self, surf, state: RenderState, half: float, scale: float) -> None:
        """Each robot's field of view: a translucent wedge (a disc at 2π) out to the sensor
        range, or to beyond the view when the range is unlimited (nothing at 2π then)."""
        fov = float(state.sensor_fov_rad)
        full = fov >= 2 * math.pi - 1e-9
        if full and not math.isfinite(state.sensor_range_m):
            return
        if self._overlay is None:
            size = (self.width_px, self.height_px)
            self._overlay = pygame.Surface(size, pygame.SRCALPHA, 32)
        overlay = self._overlay
        overlay.fill((0, 0, 0, 0))
        far = 3.0 * self._arena_rect.width  # "unlimited": past every corner of the view
        reach = min(float(state.sensor_range_m) * scale, far)
        for i, position in enumerate(np.asarray(state.robot_positions, dtype=float)):
            cx, cy = (float(v) for v in self.to_pixels(position, half))
            colour = robot_colour(i)
            fill, edge = (*colour, SENSOR_FILL_ALPHA), (*darken(colour, 0.35), SENSOR_EDGE_ALPHA)
            if full:
                pygame.draw.circle(overlay, fill, (cx, cy), reach)
                pygame.draw.circle(overlay, edge, (cx, cy), reach, 2)
                continue
            heading = float(state.robot_headings[i])
            n = int(min(180, max(8, fov * min(reach, 2000.0) / 8.0)))
            angles = heading + np.linspace(-fov / 2, fov / 2, n)
            arc = [(cx + reach * math.cos(a), cy - reach * math.sin(a)) for a in angles]
            points = [(cx, cy), *arc]
            pygame.draw.polygon(overlay, fill, points)
            pygame.draw.lines(overlay, edge, True, points, 2)
        surf.blit(overlay, (0, 0))

    def _draw_robot(self, surf, state: RenderState, i: int, half: float, scale: float) -> bool:
        """Draw robot ``i``; ``False`` (nothing drawn) when it is outside the view."""
        n_robots = len(state.robot_positions)
        position = np.asarray(state.robot_positions[i], dtype=float)
        if np.max(np.abs(position)) > half:
            return False
        centre = self.to_pixels(position, half)
        radius_m = float(state.robot_radii[i])
        radius = max(3, int(round(radius_m * scale)))
        colour = robot_colour(i)
        ring = int(round((radius_m + float(state.discomfort_dist_m)) * scale))
        if state.discomfort_dist_m > 0 and ring > radius + 1:
            dashed_circle(surf, darken(colour, 0.4), centre, ring)
        disc(surf, centre, radius, colour, OUTLINE_COLOUR, outline_px=2)
        heading = float(state.robot_headings[i])
        tip = (
            int(round(centre[0] + math.cos(heading) * radius)),
            int(round(centre[1] - math.sin(heading) * radius)),
        )
        pygame.draw.line(surf, OUTLINE_COLOUR, tuple(centre), tip, max(2, radius // 6))
        if n_robots > 1:
            label = self._text(state.robot_names[i], self._font_px(13), TEXT_COLOUR)
            surf.blit(label, label.get_rect(midbottom=(centre[0], centre[1] - radius - 3)))
        if bool(state.robot_collided[i]):
            r = radius + max(4, int(round(5 * self._ui_scale)))
            width = max(3, int(round(4 * self._ui_scale)))
            pygame.draw.circle(surf, COLLISION_COLOUR, tuple(centre), r, width)
            d = int(round(radius * 0.75))
            cx, cy = centre
            pygame.draw.line(surf, COLLISION_COLOUR, (cx - d, cy - d), (cx + d, cy + d), width)
            pygame.draw.line(surf, COLLISION_COLOUR, (cx - d, cy + d), (cx + d, cy - d), width)
        return True
