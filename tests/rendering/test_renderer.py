"""Renderer: frames drawn from hand-built RenderStates, checked pixel by pixel.

The SDL variables below are only for the ``show`` (human mode) test; ``Renderer.render`` needs no
display and no audio driver (checked in a clean subprocess without them).
"""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import pickle  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pygame  # noqa: E402
import pytest  # noqa: E402

from socnav_envs.rendering import Renderer, RenderState  # noqa: E402
from socnav_envs.rendering.renderer import (  # noqa: E402
    COLLISION_COLOUR,
    HUMAN_COLOURS,
    OBSTACLE_EDGE,
    OBSTACLE_FILL,
    ROBOT_COLOURS,
    UNKNOWN_HUMAN_COLOUR,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
HALF = 5.0


def make_state(n_humans: int = 3, **overrides) -> RenderState:
    """One robot at (-2, -2) heading +x; humans on a row at y = 2; no trails, no obstacles."""
    policies = ("orca", "social_force", "linear", "static", "learned", "who_knows")
    humans = np.array([[-3.0 + 1.5 * j, 2.0] for j in range(n_humans)]).reshape(n_humans, 2)
    kwargs = dict(
        arena_half_size_m=HALF,
        robot_positions=np.array([[-2.0, -2.0]]),
        robot_radii=np.array([0.3]),
        robot_headings=np.array([0.0]),
        robot_routes=(np.array([[-2.0, -4.0], [2.0, -3.0], [3.0, 3.0]]),),
        robot_goal_index=np.array([1]),
        robot_collided=np.array([False]),
        robot_names=("robot",),
        human_positions=humans,
        human_radii=np.full(n_humans, 0.3),
        human_policies=tuple(policies[j % len(policies)] for j in range(n_humans)),
        human_goals=-humans,
        trails=np.zeros((0, 1 + n_humans, 2)),
        discomfort_dist_m=0.2,
        time_s=1.5,
        step=6,
        text={"reward": "0.00"},
    )
    kwargs.update(overrides)
    return RenderState(**kwargs)


@pytest.fixture(scope="module")
def renderer():
    return Renderer(640, 640)


def pixel(frame, renderer, xy_m):
    col, row = renderer.to_pixels(np.asarray(xy_m), HALF)
    return tuple(int(v) for v in frame[row, col])


def changed(a, b, renderer, xy_m, half_box_px=12):
    col, row = renderer.to_pixels(np.asarray(xy_m), HALF)
    box = np.s_[row - half_box_px : row + half_box_px, col - half_box_px : col + half_box_px]
    return int(np.any(a[box] != b[box], axis=-1).sum())


def test_frame_shape_and_dtype(renderer):
    frame = renderer.render(make_state())
    assert frame.shape == (640, 640, 3)
    assert frame.dtype == np.uint8
    assert frame.flags["C_CONTIGUOUS"] and frame.flags["WRITEABLE"]
    again = renderer.render(make_state(step=7))
    assert not np.shares_memory(frame, again)  # a fresh array per call, not the surface buffer
    wide = Renderer(800, 480).render(make_state())
    assert wide.shape == (480, 800, 3)


def test_frame_is_not_blank(renderer):
    frame = renderer.render(make_state(n_humans=6))
    colours = np.unique(frame.reshape(-1, 3), axis=0)
    assert len(colours) > 50
    assert (frame == 255).all(axis=-1).mean() > 0.3  # mostly white arena


def test_robot_and_human_colours_at_their_positions(renderer):
    state = make_state(n_humans=6)
    frame = renderer.render(state)
    # left of the robot's centre (the heading line points right, +x)
    assert pixel(frame, renderer, [-2.0 - 0.15, -2.0]) == ROBOT_COLOURS[0]
    for j, name in enumerate(state.human_policies):
        expected = HUMAN_COLOURS.get(name, UNKNOWN_HUMAN_COLOUR)
        assert pixel(frame, renderer, state.human_positions[j]) == expected, name
    assert pixel(frame, renderer, state.human_positions[5]) == UNKNOWN_HUMAN_COLOUR


def test_to_pixels_maps_metres_with_y_up(renderer):
    centre = renderer.to_pixels(np.array([0.0, 0.0]), HALF)
    right_top = renderer.to_pixels(np.array([1.0, 1.0]), HALF)
    ppm = renderer.pixels_per_metre(HALF)
    assert right_top[0] - centre[0] == round(ppm)
    assert centre[1] - right_top[1] == round(ppm)  # y up -> smaller row
    assert abs(centre[0] - 320) <= 1 and abs(centre[1] - 320) <= 1


def test_robot_outside_the_view_gets_a_marker_on_the_border(renderer):
    inside = renderer.render(make_state(robot_positions=np.array([[0.0, 1.0]])))
    outside = renderer.render(make_state(robot_positions=np.array([[20.0, 5.0]])))
    # The marker: robot-coloured pixels near the right border, towards (20, 5); none when the
    # robot is inside the view, at (0, 1).
    col, row = renderer.to_pixels(np.array([0.95 * HALF, 0.95 * HALF * 5 / 20]), HALF)
    patch = outside[row - 10 : row + 10, col - 25 : col + 2].reshape(-1, 3)
    gold = np.array(ROBOT_COLOURS[0])
    assert np.any(np.all(np.abs(patch.astype(int) - gold) <= 2, axis=1))
    same = inside[row - 10 : row + 10, col - 25 : col + 2].reshape(-1, 3)
    assert not np.any(np.all(np.abs(same.astype(int) - gold) <= 2, axis=1))


def test_off_view_marker_and_label_stay_off_the_text_panels(renderer):
    # (-11, 20): the ray from the centre leaves the view through the text box (top left)
    frame = renderer.render(make_state(robot_positions=np.array([[-11.0, 20.0]])))
    plain = renderer.render(make_state(robot_positions=np.array([[0.0, 1.0]])))
    box = renderer._draw_text_box(pygame.Surface(frame.shape[1::-1]), make_state())
    x, y = renderer.marker_tip(np.array([-11.0, 20.0]), HALF, [box])
    assert not box.inflate(4, 4).collidepoint(x, y) and y < box.centery  # slid along the top
    panel = np.s_[box.top : box.bottom, box.left : box.right]
    gold = np.array(ROBOT_COLOURS[0])
    assert not np.any(np.all(np.abs(frame[panel].astype(int) - gold) <= 2, axis=-1))
    assert np.array_equal(frame[panel], plain[panel])  # the text box is untouched
    near = frame[max(0, y - 30) : y + 30, x - 30 : x + 30].reshape(-1, 3)
    assert np.any(np.all(np.abs(near.astype(int) - gold) <= 2, axis=1))  # the arrow is there
    # a robot far to the left, at the text box's height: the marker goes below the box
    x, y = renderer.marker_tip(np.array([-30.0, 4.0]), HALF, [box])
    assert y >= box.bottom and x < box.centerx


def test_collision_marker_changes_pixels_near_robot(renderer):
    ok = renderer.render(make_state())
    hit = renderer.render(make_state(robot_collided=np.array([True])))
    assert changed(ok, hit, renderer, [-2.0, -2.0], half_box_px=30) > 100
    col, row = renderer.to_pixels(np.array([-2.0, -2.0]), HALF)
    patch = hit[row - 30 : row + 30, col - 30 : col + 30].reshape(-1, 3)
    assert (patch == COLLISION_COLOUR).all(axis=-1).sum() > 50
    assert not (ok[row - 30 : row + 30, col - 30 : col + 30] == COLLISION_COLOUR).all(-1).any()


def test_trails_are_drawn_for_robots_and_humans(renderer):
    base = make_state(n_humans=2)
    current = np.r_[base.robot_positions, base.human_positions]
    offset = np.array([0.0, -1.6])  # each agent came from 1.6 m below, straight up
    trails = np.stack([current + offset * (1 - t / 4) for t in range(5)])
    with_trails = renderer.render(replace(base, trails=trails))
    without = renderer.render(base)
    for agent in range(3):
        midpoint = current[agent] + offset * 0.6  # clear of the disc (0.3 m)
        assert changed(with_trails, without, renderer, midpoint, half_box_px=4) > 0, agent
    # the newest part of a human trail is darker (less faded) than the oldest part
    human = current[1]
    newest = np.array(pixel(with_trails, renderer, human + offset * 0.3))
    oldest = np.array(pixel(with_trails, renderer, human + offset * 0.95))
    assert newest.sum() < oldest.sum()


def test_non_finite_trail_points_are_skipped(renderer):
    base = make_state(n_humans=1)
    trails = np.full((4, 2, 2), np.nan)
    trails[-1] = np.r_[base.robot_positions, base.human_positions]
    frame = renderer.render(replace(base, trails=trails))
    np.testing.assert_array_equal(frame, renderer.render(base))


def test_obstacles_are_drawn(renderer):
    square = np.array([[1.0, -1.0], [2.0, -1.0], [2.0, 0.0], [1.0, 0.0]])
    wall = np.array([[-4.0, 0.0], [-4.0, 1.0]])
    frame = renderer.render(make_state(obstacles=(square, wall)))
    assert pixel(frame, renderer, [1.5, -0.5]) == OBSTACLE_FILL
    assert pixel(frame, renderer, [-4.0, 0.5]) == OBSTACLE_EDGE


def test_current_goal_highlighted_and_reached_goal_greyed(renderer):
    first, second = [2.0, -3.0], [3.0, 3.0]  # the route's two goals
    at_first = renderer.render(make_state(robot_goal_index=np.array([0])))
    assert pixel(at_first, renderer, first) == ROBOT_COLOURS[0]  # current: filled
    assert pixel(at_first, renderer, second) == (255, 255, 255)  # future: hollow
    at_second = renderer.render(make_state(robot_goal_index=np.array([1])))
    grey = pixel(at_second, renderer, first)
    assert grey[0] == grey[1] == grey[2] and grey != (255, 255, 255)  # reached: grey
    assert pixel(at_second, renderer, second) == ROBOT_COLOURS[0]
    done = renderer.render(make_state(robot_goal_index=np.array([2])))
    assert pixel(done, renderer, second) == grey


def test_text_box_shows_text_items(renderer):
    a = renderer.render(make_state(text={}))
    b = renderer.render(make_state(text={"reward": "-0.25", "min dist": "0.41 m"}))
    c = renderer.render(make_state(text={}, time_s=9.75, step=39))
    # text box sits in the arena's top-left corner
    assert np.any(a[30:120, 30:250] != b[30:120, 30:250])
    assert np.any(a[30:60, 30:250] != c[30:60, 30:250])


def test_multi_robot_and_no_humans():
    r = Renderer(320, 320)
    state = make_state(
        n_humans=0,
        robot_positions=np.array([[-2.0, -2.0], [2.0, 2.0]]),
        robot_radii=np.array([0.3, 0.3]),
        robot_headings=np.array([0.0, np.pi]),
        robot_routes=(np.array([[-2.0, -2.0], [2.0, -2.0]]), np.array([[2.0, 2.0], [-2, 2.0]])),
        robot_goal_index=np.array([0, 0]),
        robot_collided=np.array([False, True]),
        robot_names=("a", "b"),
        trails=np.zeros((0, 2, 2)),
    )
    frame = r.render(state)
    assert pixel(frame, r, [-2.0 - 0.15, -2.0]) == ROBOT_COLOURS[0]
    assert pixel(frame, r, [2.0 + 0.15, 2.0]) == ROBOT_COLOURS[1]  # heading left, X diagonal


def test_bad_state_raises_a_clear_error(renderer):
    with pytest.raises(ValueError, match="trails"):
        renderer.render(make_state(trails=np.zeros((3, 2, 2))))  # should be (T, 4, 2)
    with pytest.raises(ValueError, match="human_policies"):
        renderer.render(make_state(human_policies=("orca",)))
    with pytest.raises(ValueError, match="robot_positions"):
        renderer.render(make_state(robot_positions=np.array([[np.nan, 0.0]])))
    with pytest.raises(TypeError, match="RenderState"):
        renderer.render({"robot_positions": []})


def test_renderer_pickles_and_renders_the_same(renderer):
    state = make_state()
    clone = pickle.loads(pickle.dumps(renderer))
    np.testing.assert_array_equal(clone.render(state), renderer.render(state))


def test_rgb_array_touches_neither_display_nor_mixer():
    """A fresh interpreter, no SDL variables: rendering must not initialise display or audio."""
    code = (
        "import os, numpy as np, pygame\n"
        "from socnav_envs.rendering import Renderer, RenderState\n"
        "z = np.zeros((1, 2))\n"
        "state = RenderState(5.0, z, np.ones(1) * 0.3, np.zeros(1), (np.zeros((2, 2)),),\n"
        "    np.zeros(1, int), np.ones(1, bool), ('robot',), z + 1, np.ones(1) * 0.3, ('orca',),\n"
        "    z, np.zeros((2, 2, 2)), 0.2, text={'a': 'b'})\n"
        "f = Renderer().render(state)\n"
        "assert f.shape == (640, 640, 3)\n"
        "assert 'SDL_VIDEODRIVER' not in os.environ and 'SDL_AUDIODRIVER' not in os.environ\n"
        "print(pygame.mixer.get_init(), pygame.display.get_init(), pygame.get_init())\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("SDL_")}
    env["DISPLAY"] = ""
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO_ROOT,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["None", "False", "False"], out.stdout + out.stderr
    assert "ALSA" not in out.stderr and "pygame" not in out.stdout.lower()


def test_show_opens_and_close_quits_the_display():
    import pygame

    r = Renderer(200, 200)
    r.render(make_state())
    assert not pygame.display.get_init()
    r.show(make_state())
    assert pygame.display.get_init()
    assert pygame.display.get_surface().get_size() == (200, 200)
    r.show(make_state(step=7))
    r.close()
    assert not pygame.display.get_init()
    r.close()  # idempotent


def test_frame_time_at_ten_humans(renderer):
    state = make_state(
        n_humans=10,
        trails=np.random.default_rng(0).uniform(-4, 4, (8, 11, 2)),
        human_positions=np.random.default_rng(1).uniform(-4, 4, (10, 2)),
    )
    renderer.render(state)
    n = 30
    start = time.perf_counter()
    for _ in range(n):
        renderer.render(state)
    per_frame_s = (time.perf_counter() - start) / n
    assert per_frame_s < 0.05, f"{per_frame_s * 1e3:.1f} ms per frame"
