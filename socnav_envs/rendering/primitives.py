"""Stateless drawing primitives on a pygame Surface: discs, stars, dashed lines and circles.

Coordinates are pixels ``(column, row)``; colours are :data:`~socnav_envs.rendering.style.Colour`
tuples.
"""

from __future__ import annotations

import math

import numpy as np
import pygame
import pygame.gfxdraw

from socnav_envs.rendering.style import Colour


def disc(surf, centre, radius: int, fill: Colour, edge: Colour, outline_px: int) -> None:
    """Antialiased filled disc with an outline ``outline_px`` thick."""
    x, y = int(centre[0]), int(centre[1])
    pygame.gfxdraw.filled_circle(surf, x, y, radius, edge)
    pygame.gfxdraw.aacircle(surf, x, y, radius, edge)
    inner = radius - outline_px
    if inner > 0:
        pygame.gfxdraw.filled_circle(surf, x, y, inner, fill)
        pygame.gfxdraw.aacircle(surf, x, y, inner, fill)


def dashed_circle(surf, colour: Colour, centre, radius: int) -> None:
    """A dashed antialiased circle of ``radius`` px (an even number of dashes, about 6 px each)."""
    n_dash = max(16, int(2 * math.pi * radius / 6)) // 2 * 2
    cx, cy = float(centre[0]), float(centre[1])
    for k in range(0, n_dash, 2):
        a0, a1 = 2 * math.pi * k / n_dash, 2 * math.pi * (k + 1) / n_dash
        pts = [
            (cx + radius * math.cos(a), cy + radius * math.sin(a)) for a in np.linspace(a0, a1, 4)
        ]
        pygame.draw.aalines(surf, colour, False, pts)


def dashed_line(surf, colour: Colour, a, b, dash: int, gap: int, width: int = 1) -> None:
    """A line from ``a`` to ``b`` in dashes of ``dash`` px separated by ``gap`` px."""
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


def star(surf, centre, radius: float, fill: Colour, edge: Colour) -> None:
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
