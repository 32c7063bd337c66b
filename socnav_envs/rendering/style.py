"""The renderer's look: palette (Okabe-Ito based, colour-blind friendly), sizes and spacing.

Colours are ``(r, g, b)`` tuples; sizes in metres carry ``_M`` and are scaled with the arena,
everything else is in pixels at a 640 px frame (the renderer scales it with the frame).
"""

from __future__ import annotations

Colour = tuple[int, int, int]

# Okabe-Ito based palette (colour-blind friendly) where it has a matching hue.
HUMAN_COLOURS: dict[str, Colour] = {
    "orca": (0, 114, 178),  # blue
    "social_force": (0, 158, 115),  # bluish green
    "linear": (230, 159, 0),  # orange
    "static": (150, 150, 150),  # grey
    "learned": (117, 112, 179),  # purple
    "replay": (86, 180, 233),  # sky blue: a replayed recorded pedestrian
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
SENSOR_FILL_ALPHA = 38  # the sensor's field of view: a faint wedge in the robot's colour
SENSOR_EDGE_ALPHA = 150
GOAL_RADIUS_M = 0.25
GROUP_LINK_COLOUR: Colour = (110, 110, 110)  # the thin line joining the members of a group


def mix(colour: Colour, other: Colour, t: float) -> Colour:
    """``colour`` moved a fraction ``t`` towards ``other``."""
    return tuple(int(round(a + (b - a) * t)) for a, b in zip(colour, other, strict=True))


def darken(colour: Colour, t: float = 0.35) -> Colour:
    """``colour`` moved a fraction ``t`` towards black."""
    return mix(colour, (0, 0, 0), t)


def human_colour(policy_name: str) -> Colour:
    """The disc colour of a human driven by ``policy_name`` (magenta when unknown)."""
    return HUMAN_COLOURS.get(policy_name, UNKNOWN_HUMAN_COLOUR)


def robot_colour(index: int) -> Colour:
    """The disc colour of robot ``index`` (gold for a single robot)."""
    return ROBOT_COLOURS[index % len(ROBOT_COLOURS)]
