"""Draw a :class:`RenderState` onto one offscreen pygame Surface.

``Renderer.render`` (``render_mode="rgb_array"``) needs no display and no audio: it initialises
only ``pygame.font``, draws on a plain offscreen ``pygame.Surface`` and copies its pixels out, so
it works on a headless server without ``SDL_VIDEODRIVER`` or ``SDL_AUDIODRIVER`` set.
``Renderer.show`` (``render_mode="human"``) lazily initialises ``pygame.display``, opens a window
and blits the same surface into it; ``Renderer.close`` shuts the display down again.

Example:
    >>> renderer = Renderer(640, 640)
    >>> frame = renderer.render(state)  # (640, 640, 3) uint8
"""

from __future__ import annotations

import math
import os

import numpy as np

# Keep ``import pygame`` quiet (it prints a banner to stdout otherwise); a user's choice wins.
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402  (after the banner switch above)
import pygame.gfxdraw  # noqa: E402

from socnav_envs.rendering.state import RenderState  # noqa: E402

Colour = tuple[int, int, int]

# Okabe-Ito based palette (colour-blind friendly) where it has a matching hue.
HUMAN_COLOURS: dict[str, Colour] = {
    "orca": (0, 114, 178),  # blue
    "social_force": (0, 158, 115),  # bluish green
    "linear": (230, 159, 0),  # orange
    "static": (150, 150, 150),  # grey
    "learned": (117, 112, 179),  # purple
}
UNKNOWN_HUMAN_COLOUR: Colour = (255, 0, 255)  # magenta: a policy name without a colour
ROBOT_COLOURS: tuple[Colour, ...] = (
    (245, 200, 20),  # gold, the single robot (as in CrowdNav)
    (86, 180, 233),  # sky blue
    (204, 121, 167),  # reddish purple
    (160, 100, 60),  # brown
    (150, 200, 70),  # light green
    (90, 90, 90),  # dark grey
)
COLLISION_COLOUR: Colour = (215, 25, 28)
BACKGROUND_COLOUR: Colour = (255, 255, 255)
MARGIN_COLOUR: Colour = (244, 244, 244)
GRID_COLOUR: Colour = (228, 228, 228)
AXIS_COLOUR: Colour = (200, 200, 200)
BORDER_COLOUR: Colour = (120, 120, 120)
TICK_LABEL_COLOUR: Colour = (90, 90, 90)
TEXT_COLOUR: Colour = (25, 25, 25)
OUTLINE_COLOUR: Colour = (25, 25, 25)
OBSTACLE_FILL: Colour = (120, 124, 132)
OBSTACLE_EDGE: Colour = (60, 62, 68)
REACHED_FILL: Colour = (215, 215, 215)
REACHED_EDGE: Colour = (160, 160, 160)

GRID_STEPS_M = (0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
MAX_GRID_LINES = 16
MAX_TICK_LABELS = 13
LABEL_MULTIPLES = (1, 2, 5, 10, 20, 50)  # tick labels every k grid lines
TEXT_ALPHA = 215  # text / legend box opacity, 0..255
WALL_WIDTH_M = 0.08
GOAL_RADIUS_M = 0.25
PX_LIMIT = 20_000  # clamp pixel coordinates (gfxdraw takes 16-bit integers)
# Frames are read out through a 24-bit surface with R, G, B in memory order: one SDL blit plus a
# plain memory copy (~0.3 ms at 640x640) instead of numpy's strided transpose of the default
# 32-bit XRGB surface (~1.5 ms). Drawing stays on the 32-bit surface (pygame.draw.aalines has
# crashed on 24-bit surfaces).
READOUT_DEPTH = 24
READOUT_RGB_MASKS = (0x0000FF, 0x00FF00, 0xFF0000, 0)


def _mix(colour: Colour, other: Colour, t: float) -> Colour:
    """``colour`` moved a fraction ``t`` towards ``other``."""
    return tuple(int(round(a + (b - a) * t)) for a, b in zip(colour, other, strict=True))


def _darken(colour: Colour, t: float = 0.35) -> Colour:
    return _mix(colour, (0, 0, 0), t)


def human_colour(policy_name: str) -> Colour:
    """The disc colour of a human driven by ``policy_name`` (magenta when unknown)."""
    return HUMAN_COLOURS.get(policy_name, UNKNOWN_HUMAN_COLOUR)


def robot_colour(index: int) -> Colour:
    """The disc colour of robot ``index`` (gold for a single robot)."""
    return ROBOT_COLOURS[index % len(ROBOT_COLOURS)]


class Renderer:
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

    # ------------------------------------------------------------------ drawing

    def _draw(self, state: RenderState) -> pygame.Surface:
        _check_state(state)
        if self._surface is None:
            pygame.font.init()  # the only pygame module an offscreen frame needs
            self._surface = pygame.Surface((self.width_px, self.height_px))
        surf = self._surface
        half = float(state.arena_half_size_m)
        surf.blit(self._background_for(half), (0, 0))
        scale = self.pixels_per_metre(half)

        surf.set_clip(self._arena_rect)
        for polygon in state.obstacles:
            self._draw_obstacle(surf, polygon, half, scale)
        n_robots = len(state.robot_positions)
        if self.show_human_goals:
            self._draw_human_goals(surf, state, half)
        self._draw_trails(surf, state, half, n_robots)
        for i in range(n_robots):
            self._draw_route(surf, state, i, half, scale)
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

    def _draw_human_goals(self, surf, state: RenderState, half: float) -> None:
        starts = self.to_pixels(state.human_positions, half)
        goals = self.to_pixels(state.human_goals, half)
        cross = max(2, int(round(3 * self._ui_scale)))
        for j, (a, b) in enumerate(zip(starts, goals, strict=True)):
            colour = _mix(human_colour(state.human_policies[j]), BACKGROUND_COLOUR, 0.65)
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
                base = _darken(robot_colour(a), 0.15)
            else:
                base = human_colour(state.human_policies[a - n_robots])
            for t in range(n_seg):
                if not (finite[t, a] and finite[t + 1, a]):
                    continue
                fade = 0.88 - 0.68 * (t + 1) / n_seg  # oldest nearly white, newest 20 %
                colour = _mix(base, BACKGROUND_COLOUR, fade)
                pygame.draw.line(surf, colour, tuple(px[t, a]), tuple(px[t + 1, a]), width)

    def _draw_route(self, surf, state: RenderState, i: int, half: float, scale: float) -> None:
        route = np.asarray(state.robot_routes[i], dtype=float)
        if len(route) == 0:
            return
        base = robot_colour(i)
        line_colour = _darken(base, 0.3)
        pts = self.to_pixels(route, half)
        dash = max(4, int(round(9 * self._ui_scale)))
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            _dashed_line(surf, line_colour, a, b, dash, dash * 2 // 3, width=2)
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
                _star(surf, centre, r_goal * 0.8, REACHED_FILL, REACHED_EDGE)
            elif g == goal_index:
                _star(surf, centre, r_goal * 1.2, base, OUTLINE_COLOUR)
            else:
                _star(surf, centre, r_goal, BACKGROUND_COLOUR, line_colour)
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
        _disc(surf, centre, radius, colour, _darken(colour, 0.45), outline_px=1)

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
            _dashed_circle(surf, _darken(colour, 0.4), centre, ring)
        _disc(surf, centre, radius, colour, OUTLINE_COLOUR, outline_px=2)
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

    def marker_tip(self, position: np.ndarray, half: float, avoid=()) -> tuple[int, int]:
        """Pixel where the off-view marker of a robot at ``position`` points from: where the ray
        from the arena centre to the robot crosses the border (at 95 % of the half-size),
        moved along the border past any rect of ``avoid`` (the text panels) that holds it."""
        position = np.asarray(position, dtype=float)
        edge = position * (0.95 * half / float(np.max(np.abs(position))))
        x, y = (int(v) for v in self.to_pixels(edge, half))
        margin = 2 * self._marker_px()
        arena = self._arena_rect
        for rect in avoid:
            grown = rect.inflate(margin, margin)
            if not grown.collidepoint(x, y):
                continue
            if abs(edge[1]) >= abs(edge[0]):  # on the top or bottom border: slide sideways
                sides = sorted((grown.left - 1, grown.right), key=lambda v: abs(v - x))
                x = next((v for v in sides if arena.left <= v < arena.right), x)
            else:  # on the left or right border: slide up or down
                sides = sorted((grown.top - 1, grown.bottom), key=lambda v: abs(v - y))
                y = next((v for v in sides if arena.top <= v < arena.bottom), y)
        return x, y

    def _marker_px(self) -> int:
        """Length scale of the off-view marker's arrowhead (pixels)."""
        return max(8, int(round(12 * self._ui_scale)))

    def _draw_offscreen_robot(
        self, surf, state, i: int, position: np.ndarray, half: float, panels=()
    ):
        """A robot outside the view: an arrow on the arena's border pointing at it, labelled
        with its position, so a video never silently loses the robot. Drawn after the text
        panels and beside them (:meth:`marker_tip`), its label moved off them too."""
        position = np.asarray(position, dtype=float)
        colour = robot_colour(i)
        tip = self.marker_tip(position, half, panels)
        scale = self.pixels_per_metre(half)
        tip_m = (  # in metres: the robot's pixels may lie beyond PX_LIMIT, clamped per axis
            (tip[0] - self._arena_rect.centerx) / scale,
            (self._arena_rect.centery - tip[1]) / scale,
        )
        angle = math.atan2(position[1] - tip_m[1], position[0] - tip_m[0])  # at the robot
        size = self._marker_px()
        c, s_ = math.cos(angle), -math.sin(angle)  # screen y points down
        back = (tip[0] - c * size * 2.0, tip[1] - s_ * size * 2.0)  # a narrow arrowhead
        left = (back[0] - s_ * size * 0.6, back[1] + c * size * 0.6)
        right = (back[0] + s_ * size * 0.6, back[1] - c * size * 0.6)
        points = [tuple(map(float, tip)), left, right]
        pygame.draw.polygon(surf, colour, points)
        pygame.draw.polygon(surf, OUTLINE_COLOUR, points, 2)
        text = f"{state.robot_names[i]} at ({position[0]:.1f}, {position[1]:.1f}) m"
        label = self._text(text, self._font_px(13), TEXT_COLOUR)
        gap = (int(round(back[0] - c * 4)), int(round(back[1] - s_ * 4)))  # inward of the arrow
        if abs(c) >= abs(s_):
            rect = label.get_rect(midright=gap) if c > 0 else label.get_rect(midleft=gap)
        else:
            rect = label.get_rect(midbottom=gap) if s_ > 0 else label.get_rect(midtop=gap)
        rect = rect.clamp(self._arena_rect)
        for panel in panels:  # beside, below or above a text panel it would cover
            if not rect.colliderect(panel):
                continue
            moves = (
                rect.move(panel.right + 4 - rect.left, 0),
                rect.move(panel.left - 4 - rect.right, 0),
                rect.move(0, panel.bottom + 4 - rect.top),
                rect.move(0, panel.top - 4 - rect.bottom),
            )
            fits = [m for m in moves if self._arena_rect.contains(m)]
            free = [m for m in fits if not any(m.colliderect(p) for p in panels)]
            rect = (free or fits or [rect])[0]
        self._panel(surf, rect.inflate(6, 4))  # legible over whatever lies below
        surf.blit(label, rect)

    def _draw_text_box(self, surf, state: RenderState) -> pygame.Rect:
        font_px = self._font_px(17)
        lines = [f"t = {state.time_s:.2f} s    step {state.step}"]
        lines += [f"{key}: {value}" for key, value in state.text.items()]
        labels = [self._text(line, font_px, TEXT_COLOUR) for line in lines]
        pad = max(4, int(round(6 * self._ui_scale)))
        gap = max(1, int(round(2 * self._ui_scale)))
        width = max(lab.get_width() for lab in labels) + 2 * pad
        height = sum(lab.get_height() for lab in labels) + gap * (len(labels) - 1) + 2 * pad
        offset = max(4, int(round(8 * self._ui_scale)))
        box = pygame.Rect(
            self._arena_rect.left + offset, self._arena_rect.top + offset, width, height
        )
        self._panel(surf, box)
        y = box.top + pad
        for lab in labels:
            surf.blit(lab, (box.left + pad, y))
            y += lab.get_height() + gap
        return box

    def _draw_legend(self, surf, state: RenderState) -> pygame.Rect | None:
        n_robots = len(state.robot_positions)
        entries: list[tuple[str, Colour, Colour]] = [
            (state.robot_names[i], robot_colour(i), OUTLINE_COLOUR) for i in range(n_robots)
        ]
        for name in dict.fromkeys(state.human_policies):  # order of first appearance
            colour = human_colour(name)
            entries.append((name.replace("_", " "), colour, _darken(colour, 0.45)))
        if not entries:
            return None
        font_px = self._font_px(14)
        labels = [self._text(name, font_px, TEXT_COLOUR) for name, _, _ in entries]
        pad = max(4, int(round(6 * self._ui_scale)))
        row = max(lab.get_height() for lab in labels) + max(1, int(round(3 * self._ui_scale)))
        dot = max(3, int(round(row * 0.32)))
        width = 2 * pad + 2 * dot + pad + max(lab.get_width() for lab in labels)
        height = 2 * pad + row * len(entries)
        offset = max(4, int(round(8 * self._ui_scale)))
        box = pygame.Rect(0, 0, width, height)
        box.topright = (self._arena_rect.right - offset, self._arena_rect.top + offset)
        self._panel(surf, box)
        for k, ((_, fill, edge), lab) in enumerate(zip(entries, labels, strict=True)):
            cy = box.top + pad + k * row + row // 2
            _disc(surf, (box.left + pad + dot, cy), dot, fill, edge, outline_px=1)
            surf.blit(lab, lab.get_rect(midleft=(box.left + pad + 2 * dot + pad, cy)))
        return box

    # ------------------------------------------------------------------ helpers

    def _panel(self, surf: pygame.Surface, rect: pygame.Rect) -> None:
        """A translucent white box with a thin border (contents are drawn on ``surf`` after)."""
        veil = self._veils.get(rect.size)
        if veil is None:
            veil = self._veils[rect.size] = pygame.Surface(rect.size)
            veil.fill(BACKGROUND_COLOUR)
            veil.set_alpha(TEXT_ALPHA)
        surf.blit(veil, rect)
        pygame.draw.rect(surf, BORDER_COLOUR, rect, width=1)

    def _font_px(self, size_at_640: int) -> int:
        return max(9, int(round(size_at_640 * self._ui_scale)))

    def _text(self, text: str, size: int, colour: Colour) -> pygame.Surface:
        key = (text, size, colour)
        cached = self._text_cache.get(key)
        if cached is None:
            if len(self._text_cache) > 1024:
                self._text_cache.clear()
            font = self._fonts.get(size)
            if font is None:
                pygame.font.init()
                font = self._fonts[size] = pygame.font.Font(None, size + size // 3)
            cached = self._text_cache[key] = font.render(text, True, colour)
        return cached


def _disc(surf, centre, radius: int, fill: Colour, edge: Colour, outline_px: int) -> None:
    """Antialiased filled disc with an outline ``outline_px`` thick."""
    x, y = int(centre[0]), int(centre[1])
    pygame.gfxdraw.filled_circle(surf, x, y, radius, edge)
    pygame.gfxdraw.aacircle(surf, x, y, radius, edge)
    inner = radius - outline_px
    if inner > 0:
        pygame.gfxdraw.filled_circle(surf, x, y, inner, fill)
        pygame.gfxdraw.aacircle(surf, x, y, inner, fill)


def _dashed_circle(surf, colour: Colour, centre, radius: int) -> None:
    n_dash = max(16, int(2 * math.pi * radius / 6)) // 2 * 2
    cx, cy = float(centre[0]), float(centre[1])
    for k in range(0, n_dash, 2):
        a0, a1 = 2 * math.pi * k / n_dash, 2 * math.pi * (k + 1) / n_dash
        pts = [
            (cx + radius * math.cos(a), cy + radius * math.sin(a)) for a in np.linspace(a0, a1, 4)
        ]
        pygame.draw.aalines(surf, colour, False, pts)


def _dashed_line(surf, colour: Colour, a, b, dash: int, gap: int, width: int = 1) -> None:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    length = float(np.hypot(*(b - a)))
    if length < 1:
        return
    direction = (b - a) / length
    starts = np.arange(0.0, length, dash + gap)
    ends = np.minimum(starts + dash, length)
    p = np.rint(a + starts[:, None] * direction).astype(int).tolist()
    q = np.rint(a + ends[:, None] * direction).astype(int).tolist()
    for p0, q0 in zip(p, q, strict=True):
        pygame.draw.line(surf, colour, p0, q0, width)


def _star(surf, centre, radius: float, fill: Colour, edge: Colour) -> None:
    """Five-pointed star, point up."""
    cx, cy = float(centre[0]), float(centre[1])
    pts = []
    for k in range(10):
        r = radius if k % 2 == 0 else radius * 0.45
        a = math.pi / 2 + k * math.pi / 5
        pts.append((int(round(cx + r * math.cos(a))), int(round(cy - r * math.sin(a)))))
    pygame.gfxdraw.filled_polygon(surf, pts, fill)
    pygame.gfxdraw.aapolygon(surf, pts, edge)
    pygame.draw.polygon(surf, edge, pts, width=1)


def _check_state(state: RenderState) -> None:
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
