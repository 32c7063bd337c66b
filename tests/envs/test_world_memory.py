"""Native memory of the simulator: contact steps must not leak pymunk memory.

pymunk (7.4) never frees a ``pymunk.batch.Buffer`` and keeps a space with a collision handler in
a reference cycle; the world reuses its buffers and breaks the cycle (benchmarks/soak.py shows the
RSS figure). These tests check the mechanism, not a timing or an RSS reading.
"""

import gc
import pickle
import weakref

import numpy as np
import pymunk
import pymunk.batch as pb

from socnav_envs.core.config import WorldConfig
from socnav_envs.core.world import World


def _pushing_world() -> World:
    """A robot driving into a wall next to two humans: every step needs contact resolution."""
    world = World(WorldConfig(), obstacles=(np.array([[-3.0, 0.5], [3.0, 0.5]]),))
    world.reset([[0.0, 0.15]], [np.pi / 2], [[0.7, 0.1], [-0.7, 0.1]])
    return world


def _push(world: World, steps: int) -> int:
    physics = 0
    for _ in range(steps):
        outcome = world.step([0.0, 1.0], np.zeros((world.num_humans, 2)), [np.pi / 2])
        physics += outcome.physics
    return physics


def test_contact_steps_reuse_the_worlds_batch_buffers(monkeypatch):
    made = []

    class CountingBuffer(pb.Buffer):
        def __init__(self):
            super().__init__()
            made.append(self)

    monkeypatch.setattr(pb, "Buffer", CountingBuffer)
    world = _pushing_world()
    assert _push(world, 1) == 1
    first = len(made)
    assert _push(world, 20) == 20
    assert len(made) == first == world.contacts.buffers_held == 3  # once per world, not per step
    assert world.contacts.integrations == 21


def test_a_finished_contact_space_is_freed_without_the_cyclic_collector(monkeypatch):
    spaces = []
    original = pymunk.Space

    def tracked(*args, **kwargs):
        space = original(*args, **kwargs)
        spaces.append(weakref.ref(space))
        return space

    monkeypatch.setattr(pymunk, "Space", tracked)
    world = _pushing_world()
    gc.collect()
    gc.disable()
    try:
        assert _push(world, 10) == 10
        alive = sum(ref() is not None for ref in spaces)
    finally:
        gc.enable()
    assert len(spaces) == 10 and alive == 0


def test_contact_steps_match_a_fresh_copy_after_buffer_reuse():
    # The reused output buffer is cleared before each step: a copy with new buffers agrees.
    world = _pushing_world()
    _push(world, 3)  # the buffers now hold the last step's arrays and records
    copy = pickle.loads(pickle.dumps(world))
    assert copy.contacts.buffers_held == 0 and copy.contacts.pooled_bodies == 0
    for _ in range(5):
        a = world.step([0.0, 1.0], np.zeros((2, 2)), [np.pi / 2])
        b = copy.step([0.0, 1.0], np.zeros((2, 2)), [np.pi / 2])
        assert a.physics and b.physics
        assert np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.velocities, b.velocities)
        assert np.array_equal(a.collided, b.collided)
