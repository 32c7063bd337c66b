"""The ORCA robot on the compiled RVO2 port == one pyrvo simulator per observation, bit for bit.

``ORCAPolicy`` with ``orca.backend="numba"`` (the default) steps a whole batch of observations in
one call of :func:`socnav_envs.humans.orca_kernel.orca_velocities_batch`; ``"pyrvo"`` builds a
``pyrvo`` simulator per observation (``desired_velocity``, the reference). The velocities and
the actions must be the same bytes: on the observations of real episodes (the PPO warm start's
env and a walled scenario), on random crowds with padded slots, empty crowds and humans that
touch the robot, sit on it or on each other, and for both action spaces.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from socnav_agents.baselines import ORCAPolicy
from socnav_agents.common.preprocessing import parse_observation
from socnav_envs.observations import as_dict_obs
from socnav_envs.sb3 import make_vec_env

CROWD = {"num_humans": (5, 10), "human_policy": {"orca": 0.5, "social_force": 0.5}}


def _both(env, safety_space_m: float = 0.3) -> tuple[ORCAPolicy, ORCAPolicy]:
    compiled = ORCAPolicy(env, safety_space_m=safety_space_m)
    assert compiled.orca.backend == "numba"
    orca = dataclasses.replace(compiled.orca, backend="pyrvo")
    return compiled, ORCAPolicy(env, orca=orca, safety_space_m=safety_space_m)


def _reference(policy: ORCAPolicy, batch: dict) -> np.ndarray:
    rows = zip(batch["robot"], batch["humans"], batch["mask"])
    return np.array([policy.desired_velocity(r, h, m) for r, h, m in rows])


def _assert_same(compiled: ORCAPolicy, reference: ORCAPolicy, obs) -> None:
    batch, _ = parse_observation(obs)
    fast = compiled.desired_velocities(batch)
    slow = _reference(reference, batch)
    assert fast.dtype == slow.dtype == np.float64 and fast.shape == slow.shape
    assert fast.tobytes() == slow.tobytes()
    a_fast, a_slow = compiled.predict(obs)[0], reference.predict(obs)[0]
    assert a_fast.dtype == a_slow.dtype and a_fast.tobytes() == a_slow.tobytes()


def test_vector_env_episodes_under_the_expert_are_the_pyrvo_ones():
    # The warm start's setting: 16 worlds of mixed crowds driven by the ORCA robot (0.3 m),
    # every step's batch compared, autoresets included; the episodes then equal too.
    venv = make_vec_env("socnav_envs:CircleCrossing-v0", 16, seed=3, **CROWD)
    compiled, reference = _both(venv)
    obs = venv.reset()
    for _ in range(120):
        _assert_same(compiled, reference, obs)
        obs, _, _, _ = venv.step(np.asarray(compiled.predict(obs)[0], dtype=np.int64))
    venv.close()


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_walled_scenario_single_env(action_type):
    env = gym.make("socnav_envs:Doorway-v0", num_humans=4, action_type=action_type)
    compiled, reference = _both(env, safety_space_m=0.0)
    assert compiled._obstacles  # the scenario's walls reach both
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        for _ in range(40):
            _assert_same(compiled, reference, obs)
            obs, _, terminated, truncated, _ = env.step(compiled.predict(obs)[0])
            if terminated or truncated:
                break


def test_random_crowds_padding_contact_and_coincident_agents():
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=6)
    obs, _ = env.reset(seed=0)
    compiled, reference = _both(env)
    base = as_dict_obs(obs)
    rng = np.random.default_rng(7)
    b, n = 64, base["humans"].shape[0]
    robot = np.repeat(base["robot"][None].astype(np.float64), b, axis=0)
    robot[:, 0:4] = rng.uniform(-3, 3, (b, 4))
    robot[:, 5:7] = rng.uniform(-4, 4, (b, 2))
    humans = np.zeros((b, n, 5))
    humans[:, :, 0:2] = robot[:, None, 0:2] + rng.normal(0, 1.0, (b, n, 2))
    humans[:, :, 2:4] = rng.uniform(-1.5, 1.5, (b, n, 2))
    humans[:, :, 4] = rng.uniform(0.2, 0.4, (b, n))
    mask = rng.random((b, n)) < 0.7
    mask[0] = False  # no human seen
    mask[1] = mask[6] = True
    humans[2, 0, 0:2] = robot[2, 0:2] + [robot[2, 4] + humans[2, 0, 4], 0.0]  # touching
    humans[3, 1, 0:2] = robot[3, 0:2] + [0.05, 0.0]  # overlapping the robot
    humans[4, 2, 0:4] = [0.0, 0.0, 0.0, 0.0]  # at rest: max speed 1.0
    humans[6, 0, 0:4] = robot[6, 0:4]  # on the robot's centre, at its velocity
    humans[6, 1, 0:4] = humans[6, 2, 0:4]  # two humans on one spot
    robot[5, 0:2] = robot[5, 5:7]  # on its goal
    batch = {"robot": robot, "humans": humans, "mask": mask}
    _assert_same(compiled, reference, batch)
    # One row alone is the same bytes as that row in the batch.
    alone = compiled.desired_velocities({k: v[7:8] for k, v in batch.items()})
    assert alone.tobytes() == compiled.desired_velocities(batch)[7:8].tobytes()


def test_discrete_batch_picks_the_first_nearest_action_as_row_by_row():
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=1)
    policy = ORCAPolicy(env)
    table, _ = policy._discrete.all_discrete_velocities(0.0)
    # Each action's own velocity, midpoints between two actions (ties: the lower index wins),
    # zero (all of speed 0's rows tie) and points outside the table.
    mids = (table[:-1] + table[1:]) / 2
    velocities = np.vstack([table, mids, [[0.0, 0.0], [5.0, 5.0], [-0.3, 0.01]]])
    headings = np.linspace(-3, 3, len(velocities))
    rows = [policy.velocity_to_action(v, float(h)) for v, h in zip(velocities, headings)]
    batched = policy.velocities_to_actions(velocities, headings)
    assert batched.dtype == np.int64
    np.testing.assert_array_equal(batched, rows)
    np.testing.assert_array_equal(batched[: len(table)], [int(np.argmin(
        np.sum((table - v) ** 2, axis=1))) for v in table])  # fmt: skip
