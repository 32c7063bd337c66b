"""The contact solver (core/contacts.py) on hand-built cases: its plan, its counters, and the
direct C sub-step loop equal to the public pymunk calls, bit for bit."""

from __future__ import annotations

import numpy as np

from socnav_envs.core.config import WorldConfig
from socnav_envs.core.contacts import ContactSolver
from socnav_envs.core.metrics import min_distance_over_step
from socnav_envs.core.world import World


def _world(robot, humans, obstacles=()) -> World:
    world = World(WorldConfig(), obstacles)
    world.reset([robot], [0.0], humans)
    return world


def test_a_robot_driven_into_a_human_is_one_integration_of_planned_sub_steps():
    # Edge gap 0.2 m, closing at 1 m/s over 0.25 s: they touch. Robot pairs close by at most
    # max_substep_travel_m = 0.01 m per sub-step: 1 m/s / 0.01 m * 0.25 s = 25 sub-steps. The
    # far human (6 m away) takes no part.
    world = _world([0.0, 0.0], [[0.8, 0.0], [0.0, 6.0]])
    solver = world.contacts
    vel = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    pos = world.positions
    gap = min_distance_over_step(pos[:, None], vel[:, None], pos[None], vel[None], 0.25) - 0.6
    np.fill_diagonal(gap, np.inf)
    assert abs(gap[0, 1] + 0.05) < 1e-12  # in free flight they would overlap by 5 cm
    plan = solver.plan(pos, vel, gap)
    assert plan.substeps == 25
    assert plan.active.tolist() == [True, True, False]
    assert plan.touching.tolist() == [True, True, False] and plan.push == 0.25
    assert (solver.integrations, solver.substeps, solver.pooled_bodies) == (0, 0, 0)
    out = world.step([1.0, 0.0], np.zeros((2, 2)), [0.0])
    assert out.physics and out.collided.tolist() == [True]
    assert (solver.integrations, solver.substeps, solver.pooled_bodies) == (1, 25, 2)
    assert solver.buffers_held == 3
    # The robot pushed the human on: it moved, the far one stood still, no deep overlap.
    assert out.positions[1, 0] > 0.8 and out.positions[2].tolist() == [0.0, 6.0]
    assert np.hypot(*(out.positions[0] - out.positions[1])) - 0.6 > -0.011


def test_two_humans_closing_head_on_sub_step_at_the_human_bound():
    # Humans close at 1 m/s; human pairs close by at most 0.05 m per sub-step: 5 sub-steps.
    world = _world([0.0, -5.0], [[-0.35, 0.0], [0.35, 0.0]])
    out = world.step([0.0, 0.0], np.array([[0.5, 0.0], [-0.5, 0.0]]), [0.0])
    assert out.physics and not out.collided.any()
    assert (world.contacts.integrations, world.contacts.substeps) == (1, 5)
    assert world.contacts.pooled_bodies == 2  # the robot, far away, flew free


def test_free_flight_runs_no_integration():
    world = _world([0.0, 0.0], [[3.0, 0.0]])
    out = world.step([1.0, 0.0], np.array([[-1.0, 0.0]]), [0.0])
    assert not out.physics and out.positions[0].tolist() == [0.25, 0.0]
    assert world.contacts.integrations == 0 and world.contacts.pooled_bodies == 0


def test_reset_empties_the_pool_and_keeps_the_counters():
    world = _world([0.0, 0.0], [[0.8, 0.0]])
    world.step([1.0, 0.0], np.zeros((1, 2)), [0.0])
    assert world.contacts.pooled_bodies == 2
    world.reset([[0.0, 0.0]], [0.0], [[0.8, 0.0]])
    assert world.contacts.pooled_bodies == 0 and world.contacts.integrations == 1


def _dense_steps(direct: bool, cases: int = 12) -> tuple[list, int]:
    walls = (np.array([[-2.0, 1.0], [2.0, 1.0]]),)
    outcomes, integrations = [], 0
    for case in range(cases):
        rng = np.random.default_rng(case)
        robots, humans = 1 + case % 2, 6 + case % 4
        world = World(WorldConfig(), walls if case % 2 else ())
        pos = rng.uniform(-1.5, 1.5, (robots + humans, 2))
        world.reset(pos[:robots], np.zeros(robots), pos[robots:])
        if case % 3 == 0:
            world.set_kinematic_humans(rng.random(humans) < 0.5)
        world.contacts.direct_calls = direct
        for _ in range(8):
            rv = rng.normal(0, 1.0, (4, robots, 2))
            hv = rng.normal(0, 0.8, (humans, 2))
            outcomes += world.simulate(rv, hv)
            outcomes.append(world.step(rv[0], hv))
        integrations += world.contacts.integrations
    return outcomes, integrations


def test_the_direct_sub_step_loop_equals_the_public_pymunk_calls():
    # (The installed pymunk exposes its C entry points: the fast loop is the one that runs.)
    assert ContactSolver(WorldConfig(), []).direct_calls
    direct, ran = _dense_steps(True)
    public, ran_public = _dense_steps(False)
    assert ran == ran_public > 100  # many contact steps, walls and kinematic humans among them
    for a, b in zip(direct, public, strict=True):
        assert a.physics == b.physics
        for x, y in zip(a[:-1], b[:-1]):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()


def _dense_world(rng: np.random.Generator, num_robots: int, n: int, kinematic: bool) -> World:
    world = World(WorldConfig(), ())
    spread = rng.uniform(0.6, 2.0)
    pos = rng.normal(size=(num_robots + n, 2)) * spread
    world.reset(pos[:num_robots], rng.normal(size=num_robots), pos[num_robots:])
    if kinematic:
        world.set_kinematic_humans(rng.random(n) < 0.4)
    return world


def test_compiled_plan_and_sub_step_gaps_equal_numpy():
    """Random crowds from packed to loose, 1 and 3 robots, kinematic humans: the compiled plan
    (sub-steps, active and touching bodies, push) and the contact step's outcome (the robots'
    sub-step gaps, contacts) are the NumPy solver's, byte for byte; so are a lookahead's
    shared crowd integrations (``World.simulate`` of several candidates)."""
    import pickle

    rng = np.random.default_rng(8)
    planned = stepped = shared = 0
    for trial in range(60):
        R = 1 if trial % 2 else 3
        world = _dense_world(rng, R, int(rng.integers(2, 12)), kinematic=trial % 3 == 0)
        vel = rng.normal(size=(len(world.radii), 2))
        pos = world.positions
        gap = min_distance_over_step(pos[:, None], vel[:, None], pos[None], vel[None], 0.25)
        gap += world._gap_offset
        plans = []
        for compiled in (True, False):
            world.compiled = compiled
            plans.append(world.contacts.plan(pos, vel, gap))
        (a, b) = plans
        assert a.substeps == b.substeps and a.push == b.push
        assert a.active.tolist() == b.active.tolist()
        assert a.touching.tolist() == b.touching.tolist()
        planned += bool(a.touching.any())
        outs = []
        for compiled in (True, False):
            world.compiled = compiled
            outs.append(pickle.dumps(world.contacts.step(pos, vel, world.robot_headings, gap)))
        assert outs[0] == outs[1]
        stepped += 1
        cands = rng.normal(size=(4, R, 2))
        hv = vel[R:]
        batch = []
        for compiled in (True, False):
            world.compiled = compiled
            before = world.contacts.shared_candidates
            batch.append(pickle.dumps(world.simulate(cands, hv)))
            shared += world.contacts.shared_candidates - before
        assert batch[0] == batch[1]
    assert planned > 20 and stepped == 60 and shared > 0


def test_a_world_built_uncompiled_plans_with_numpy():
    world = World(WorldConfig(), (), compiled=False)
    assert not world.contacts.compiled
    world.compiled = True
    assert world.contacts.compiled and world.compiled
