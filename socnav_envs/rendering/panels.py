"""What is drawn over the arena: the text box, the legend, off-view robot markers, text itself.

:class:`PanelsMixin` is a part of :class:`~socnav_envs.rendering.renderer.Renderer`, split out
by responsibility. It reads the renderer's geometry (``_arena_rect``, ``_ui_scale``,
``to_pixels``, ``pixels_per_metre``) and keeps its pygame caches (``_fonts``, ``_text_cache``,
``_veils``, created by ``Renderer._reset_pygame_objects``).
"""

from __future__ import annotations

import math

import numpy as np
import pygame

from socnav_envs.rendering.primitives import disc
from socnav_envs.rendering.state import RenderState
from socnav_envs.rendering.style import (
    BACKGROUND_COLOUR,
    BORDER_COLOUR,
    OUTLINE_COLOUR,
    REACHED_EDGE,
    TEXT_ALPHA,
    TEXT_COLOUR,
    Colour,
    darken,
    human_colour,
    robot_colour,
)


class PanelsMixin:
    """Text box, legend and off-view robot markers, and the cached text they are made of."""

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
            entries.append((name.replace("_", " "), colour, darken(colour, 0.45)))
        detected = state.human_detected
        if detected is not None and not np.all(detected):  # the sensor missed someone
            entries.append(("undetected", BACKGROUND_COLOUR, REACHED_EDGE))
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
            disc(surf, (box.left + pad + dot, cy), dot, fill, edge, outline_px=1)
            surf.blit(lab, lab.get_rect(midleft=(box.left + pad + 2 * dot + pad, cy)))
        return box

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
