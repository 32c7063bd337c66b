"""The crowd's inputs as the world's arrays (``CrowdArrays``): ORCA's ``numba`` backend computes
from them what it computes from the ``CrowdState`` bit for bit, alone and batched over
episodes, and the episode's desired velocities (single and vector step) stay the same."""

from __future__ import annotations

import numpy as np
import pytest

from socnav_envs.core.config import EnvConfig
from socnav_envs.core.episode import Episode, _batch_human_velocities, desired_velocities
from socnav_envs.humans import CrowdArrays, HumanPolicy, OrcaPolicy
from socnav_envs.humans.social_force import SocialForcePolicy

#: Episode kinds whose crowd inputs differ in layout: a hidden robot (no agents), three visible
#: robots (agents 0..2), learnable humans (ORCA drives a subset), a mixed crowd, a doorway
#: (way points instead of goals), a long route.
KINDS = {
    "circle": ({"num_humans": 7}, 1, 0),
    "hidden": ({"num_humans": 6, "robot_visible": False}, 1, 0),
    "robots": ({"num_humans": 5}, 3, 0),
    "learnable": ({"num_humans": 6}, 1, 2),
    "mixed": ({"num_humans": 8, "human_policy": {"orca": 0.5, "social_force": 0.5}}, 1, 0),
    "doorway": ({"scenario": "doorway", "num_humans": 4}, 1, 0),
    "long": ({"scenario": "long_multi_goal", "num_humans": 6}, 1, 0),
}


def _episode(kind: str, seed: int = 0) -> Episode:
    values, robots, learnable = KINDS[kind]
    ep = Episode(EnvConfig.from_dict(values), num_robots=robots, max_learnable=learnable)
    ep.reset(np.random.default_rng(seed))
    return ep


def _advance(ep: Episode, rng: np.random.Generator, steps: int) -> None:
    """Random tracked-agent commands for a few steps (the crowd moves by its policies)."""
    for _ in range(steps):
        vel = rng.uniform(-0.7, 0.7, (1, ep.num_tracked, 2))
        (tr,) = ep.simulate(vel, np.zeros((1, ep.num_tracked)))
        ep.commit(tr)
        if any(a is not None and (a.terminated or a.truncated) for a in tr.agents):
            ep.reset(rng)


@pytest.mark.parametrize("kind", list(KINDS))
def test_crowd_arrays_describe_the_crowd_state(kind):
    """Humans from ``first_human`` on, the first ``num_agents`` bodies are the state's visible
    agents, targets, speeds and step are the state's: the same values (and the goals the same
    object when the scenario has no way points)."""
    ep = _episode(kind)
    _advance(ep, np.random.default_rng(1), 6)
    crowd, state = ep.crowd_arrays(), ep.crowd_state()
    R = crowd.first_human
    assert R == ep.num_robots and crowd.num_humans == state.num_humans
    assert crowd.positions[R:].tobytes() == state.positions.tobytes()
    assert crowd.velocities[R:].tobytes() == state.velocities.tobytes()
    agent_pos, agent_vel, _ = state.visible_agents()
    A = crowd.num_agents
    assert A == len(agent_pos) == (0 if kind == "hidden" else ep.num_robots)
    assert crowd.positions[:A].tobytes() == np.asarray(agent_pos).reshape(-1, 2).tobytes()
    assert crowd.velocities[:A].tobytes() == np.asarray(agent_vel).reshape(-1, 2).tobytes()
    assert crowd.targets.tobytes() == state.goals.tobytes()
    assert crowd.v_pref.tobytes() == state.v_pref.tobytes()
    assert crowd.time_step_s == state.time_step_s
    if kind != "doorway":
        assert crowd.targets is ep.human_goals


def test_doorway_targets_are_way_points():
    """A doorway human pushed off its line heads for the door: the arrays carry the scenario's
    way points, not the goals (hand-placed: the human below the wall, its goal above, 2 m to
    the side of the door)."""
    ep = _episode("doorway")
    R = ep.num_robots
    pos = ep.world.positions.copy()
    pos[R] = (2.0, -1.0)
    ep.world.positions = pos
    goals = ep.human_goals.copy()
    goals[0] = (2.0, 1.0)
    ep.human_goals = goals
    crowd = ep.crowd_arrays()
    assert crowd.targets is not ep.human_goals
    assert crowd.targets[0, 0] == 0.0 and crowd.targets[0, 1] > 0.0  # the door's middle
    assert crowd.targets.tobytes() == ep.crowd_state().goals.tobytes()


@pytest.mark.parametrize("kind", list(KINDS))
def test_numba_policy_from_arrays_equals_from_state(kind):
    """Over several steps: ``checked_crowd_velocities(arrays)`` is ``checked_velocities(state)``
    bit for bit, and both permute the k-d tree order alike (two twin policies, one per path)."""
    ep = _episode(kind)
    rng = np.random.default_rng(2)
    compared = 0
    for _ in range(5):
        _advance(ep, rng, 3)
        state, crowd = ep.crowd_state(), ep.crowd_arrays()
        for policy in ep.human_policies:
            if not isinstance(policy, OrcaPolicy):
                assert policy.checked_crowd_velocities(crowd) is None  # (needs the state)
                continue
            twin = OrcaPolicy(policy.config)
            twin.reset(state, policy.indices, np.random.default_rng(0))
            twin.sim.order[:] = policy.sim.order
            got, ok = policy.checked_crowd_velocities(crowd)
            want, want_ok = twin.checked_velocities(state)
            assert ok and want_ok and got.dtype == np.float64
            assert got.tobytes() == want.tobytes()
            assert policy.sim.order.tobytes() == twin.sim.order.tobytes()
            compared += len(got)
    assert compared >= 10


def test_pyrvo_and_unbuilt_policies_decline_the_arrays():
    ep = _episode("circle")
    crowd = ep.crowd_arrays()
    state = ep.crowd_state()
    pyrvo = OrcaPolicy(ep.config.orca.__class__(backend="pyrvo"))
    pyrvo.reset(state, np.arange(state.num_humans), np.random.default_rng(0))
    assert pyrvo.checked_crowd_velocities(crowd) is None
    assert OrcaPolicy().checked_crowd_velocities(crowd) is None  # never reset
    assert HumanPolicy.checked_crowd_velocities(pyrvo, crowd) is None  # the default
    rows, ok = OrcaPolicy.checked_crowd_batch([pyrvo, ep.human_policies[0]], [crowd, crowd])
    assert rows[0] is None and rows[1] is not None and ok


def test_arrays_of_another_size_are_refused():
    ep = _episode("circle")
    (policy,) = ep.human_policies
    crowd = ep.crowd_arrays()
    hidden = crowd._replace(num_agents=0)
    with pytest.raises(ValueError, match="crowd changed size since reset: 7 agents, expected 8"):
        policy.checked_crowd_velocities(hidden)
    other = _episode("circle", seed=1)
    with pytest.raises(ValueError, match="crowd changed size since reset: 7 agents, expected 8"):
        OrcaPolicy.checked_crowd_batch(
            [policy, other.human_policies[0]], [hidden, other.crowd_arrays()]
        )


def _orca(ep: Episode) -> list[OrcaPolicy]:
    return [p for p in ep.human_policies if isinstance(p, OrcaPolicy)]


def _twin(policy: OrcaPolicy, ep: Episode) -> OrcaPolicy:
    """A policy built on the episode's state now, its k-d tree order the policy's."""
    twin = OrcaPolicy(policy.config)
    twin.reset(ep.crowd_state(), policy.indices, np.random.default_rng(0))
    twin.sim.order[:] = policy.sim.order
    return twin


@pytest.mark.parametrize("kinds", [["circle"] * 4, list(KINDS)])
def test_crowd_batch_equals_each_crowd_alone(kinds):
    """One compiled call over episodes of any layouts (bodies stacked once, rows offset per
    world) gives each policy's rows of its own call, k-d tree orders carried alike."""
    episodes = [_episode(k, seed=s) for s, k in enumerate(kinds)]
    rng = np.random.default_rng(3)
    for ep in episodes:
        _advance(ep, rng, 4)
    policies, crowds, twins = [], [], []
    for ep in episodes:
        for p in _orca(ep):
            policies.append(p)
            crowds.append(ep.crowd_arrays())
            twins.append(_twin(p, ep))
    rows, finite = OrcaPolicy.checked_crowd_batch(policies, crowds)
    assert finite and len(rows) == len(twins) >= len(kinds)
    for got, twin, crowd, p in zip(rows, twins, crowds, policies):
        want, ok = twin.checked_crowd_velocities(crowd)
        assert ok and got.tobytes() == want.tobytes()
        assert p.sim.order.tobytes() == twin.sim.order.tobytes()


def test_episode_desired_velocities_equal_the_state_path():
    """The episode's cached velocities (arrays first) equal ``desired_velocities`` on the state
    alone (every policy through ``checked_velocities``), in the vector batch and in the single
    step, with a mixed crowd, learnable humans and several robots among the episodes."""
    episodes = [_episode(k, seed=s) for s, k in enumerate(KINDS)]
    rng = np.random.default_rng(4)
    for _ in range(4):
        for ep in episodes:
            _advance(ep, rng, 2)
        orders = [[p.sim.order.copy() for p in _orca(ep)] for ep in episodes]

        def rewind(orders=orders):  # (each computation from the same k-d tree orders)
            for ep, kept in zip(episodes, orders):
                for p, order in zip(_orca(ep), kept):
                    p.sim.order[:] = order

        expected = [desired_velocities(ep.human_policies, ep.crowd_state()) for ep in episodes]
        rewind()
        _batch_human_velocities(episodes)
        for ep, want in zip(episodes, expected):
            assert ep.human_velocities().tobytes() == want.tobytes()
        rewind()
        for ep, want in zip(episodes, expected):
            ep._human_velocities = None
            assert ep.human_velocities().tobytes() == want.tobytes()


def test_batched_social_force_rows_still_checked_with_arrays(monkeypatch):
    """A mixed crowd's social-force share comes from its states' batch and is checked; the
    ORCA share from the arrays (the kernel's flag): a NaN in the former stops the step."""
    values = {**KINDS["mixed"][0], "social_force": {"backend": "numba"}}  # (batches shares)
    episodes = [Episode(EnvConfig.from_dict(values)) for _ in range(3)]
    for s, ep in enumerate(episodes):
        ep.reset(np.random.default_rng(s))
    real = SocialForcePolicy.batch

    def poisoned(policies, states):
        rows = [np.array(r, dtype=np.float64) for r in real(policies, states)]
        rows[2][0, 0] = np.nan
        return rows

    monkeypatch.setattr(SocialForcePolicy, "batch", staticmethod(poisoned))
    with pytest.raises(FloatingPointError, match="non-finite velocity"):
        _batch_human_velocities(episodes)
    assert all(ep._human_velocities is None for ep in episodes)


def test_crowd_arrays_type():
    crowd = CrowdArrays(np.zeros((4, 2)), np.zeros((4, 2)), 1, 1, np.zeros((3, 2)),
                        np.ones(3), 0.25)  # fmt: skip
    assert crowd.num_humans == 3
