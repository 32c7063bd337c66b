"""The Numba social-force kernel (``social_force={"backend": "numba"}``) against the NumPy model.

The two are not held to bit-identity (NumPy's ``exp``/``arctan2``/``tanh`` and its reductions are
SIMD kernels of its own); they are held to a bound on every human update, on random and recorded
states. The kernel itself is held to bytes: a batch of crowds gives each crowd's own result, the
native vector env equals single envs, and the compiled code gives the same bytes compiled for a
generic x86-64 CPU as for this one.
"""

from __future__ import annotations

import dataclasses
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_envs.core.config import ConfigError, EnvConfig
from socnav_envs.core.episode import Episode, simulate_episodes
from socnav_envs.humans import social_force_jit
from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.social_force import (
    SocialForceConfig,
    SocialForcePolicy,
    kernel_params,
    kernel_velocities,
    obstacle_points,
)

#: The largest |numba - numpy| allowed on one human update (m/s); measured: 4.4e-16.
BOUND_MPS = 1e-12
PILLAR = np.array([[1.0, 0.5], [3.0, 0.5], [3.0, 0.8], [1.0, 0.8]])
WALL = np.array([[-3.0, -2.0], [-3.0, 2.0]])


def _policy(backend: str, indices, **values) -> SocialForcePolicy:
    policy = SocialForcePolicy(SocialForceConfig(backend=backend, **values))
    policy.indices = np.asarray(indices, dtype=np.int64)
    return policy


def _random_state(rng: np.random.Generator, n: int, trial: int) -> CrowdState:
    extra = int(trial % 3 == 0)
    return CrowdState(
        positions=rng.uniform(-3, 3, (n, 2)),
        velocities=rng.uniform(-1, 1, (n, 2)),
        goals=rng.uniform(-3, 3, (n, 2)),
        radii=rng.uniform(0.2, 0.4, n),
        v_pref=rng.uniform(0.5, 1.5, n),
        robot_position=rng.uniform(-3, 3, 2),
        robot_velocity=rng.uniform(-1, 1, 2),
        robot_radius=0.3,
        robot_visible=bool(trial % 2),
        obstacles=(PILLAR, WALL) if trial % 4 == 0 else (),
        time_step_s=0.25,
        extra_agents_positions=rng.uniform(-3, 3, (extra, 2)),
        extra_agents_velocities=rng.uniform(-1, 1, (extra, 2)),
        extra_agents_radii=np.full(extra, 0.3),
        group_ids=rng.integers(-1, 3, n) if trial % 2 == 0 else np.zeros(0, dtype=np.int64),
    )


def test_hand_built_lone_human_relaxes_to_its_goal():
    """One human, nothing else: v + dt (v_pref e - v) / tau, exactly what both backends give."""
    state = CrowdState(
        positions=np.array([[0.0, 0.0]]), velocities=np.array([[0.0, 0.5]]),
        goals=np.array([[4.0, 0.0]]), radii=np.array([0.3]), v_pref=np.array([1.0]),
        robot_position=np.zeros(2), robot_velocity=np.zeros(2), robot_radius=0.3,
        robot_visible=False, time_step_s=0.25,
    )  # fmt: skip
    # v + 0.25 * ((1, 0) - (0, 0.5)) / 0.5 = (0.5, 0.25); speed 0.559 < 1.3: uncapped.
    for backend in ("numpy", "numba"):
        got = _policy(backend, [0]).velocities(state)
        np.testing.assert_array_equal(got, [[0.5, 0.25]])
    # within stop_distance_m of the goal: zero
    near = dataclasses.replace(state, goals=np.array([[0.1, 0.0]]))
    for backend in ("numpy", "numba"):
        np.testing.assert_array_equal(_policy(backend, [0], stop_distance_m=0.5).velocities(near),
                                      [[0.0, 0.0]])  # fmt: skip


def test_random_states_within_bound_of_numpy():
    """Over 10 000 human updates of random crowds (1-14 humans, groups, a pillar and a wall,
    visible robot and extra agents, both angle conventions, both coherence variants, driven
    subsets, the stop rule)."""
    rng = np.random.default_rng(0)
    updates, worst = 0, 0.0
    trial = 0
    while updates < 10_000:
        n = int(rng.integers(1, 15))
        state = _random_state(rng, n, trial)
        idx = np.arange(n) if trial % 5 else np.sort(rng.choice(n, (n + 1) // 2, replace=False))
        values = {
            "wrap_interaction_angle": bool(trial % 3),
            "soften_coherence_by_distance": bool(trial % 7),
            "stop_distance_m": 0.5 if trial % 6 == 0 else 0.0,
        }
        expected = _policy("numpy", idx, **values).velocities(state)
        got = _policy("numba", idx, **values).velocities(state)
        assert got.dtype == np.float64 and got.shape == expected.shape == (len(idx), 2)
        assert np.all(np.isfinite(got))
        worst = max(worst, float(np.abs(got - expected).max()))
        updates += len(idx)
        trial += 1
    assert worst <= BOUND_MPS, worst


def _record(monkeypatch, env_id: str, episodes: int, **kwargs) -> list:
    """The (state, indices) of every social-force call of NumPy-backend episodes."""
    seen = []
    original = SocialForcePolicy.velocities

    def spy(self, state):
        seen.append((state, self.indices.copy(), self.config))
        return original(self, state)

    monkeypatch.setattr(SocialForcePolicy, "velocities", spy)
    env = gym.make(env_id, **kwargs)
    for seed in range(episodes):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        while not any(env.step(env.action_space.sample())[2:4]):
            pass
    monkeypatch.undo()
    return seen


def test_recorded_episode_states_within_bound(monkeypatch):
    """States of real episodes (groups, walls, mixed crowds where social force drives a
    subset), each computed by both backends."""
    records = (
        _record(monkeypatch, "socnav_envs:GroupCrossing-v0", 16)
        + _record(
            monkeypatch,
            "socnav_envs:SquareCrossing-v0",
            8,
            num_humans=10,
            human_policy={"social_force": 0.6, "orca": 0.4},
            obstacles=(tuple(map(tuple, PILLAR)),),
        )  # fmt: skip
        + _record(monkeypatch, "socnav_envs:NarrowCorridor-v0", 6, human_policy="social_force")
    )
    updates, worst, subsets, grouped = 0, 0.0, 0, 0
    for state, idx, config in records:
        expected = _policy("numpy", idx, **_fields(config)).velocities(state)
        got = _policy("numba", idx, **_fields(config)).velocities(state)
        worst = max(worst, float(np.abs(got - expected).max()))
        updates += len(idx)
        subsets += len(idx) < state.num_humans
        grouped += state.group_ids.size > 0
    assert subsets and grouped
    assert updates >= 10_000, updates
    assert worst <= BOUND_MPS, worst


def _fields(config: SocialForceConfig) -> dict:
    values = dataclasses.asdict(config)
    del values["backend"]
    return values


def test_batch_of_crowds_equals_one_at_a_time():
    """Crowds of different sizes, obstacles, groups, agents and subsets in one call: each row
    block is the crowd's own result, byte for byte."""
    rng = np.random.default_rng(1)
    states = [_random_state(rng, int(rng.integers(1, 12)), t) for t in range(24)]
    policies = []
    for t, s in enumerate(states):
        n = s.num_humans
        policies.append(_policy("numba", np.arange(n) if t % 3 else np.arange(0, n, 2)))
    batch = SocialForcePolicy.batch(policies, states)  # all numba: one kernel call
    for rows, policy, state in zip(batch, policies, states, strict=True):
        assert rows.tobytes() == policy.velocities(state).tobytes()
    # through the policy class's batch entry: the same, and None for a lone NumPy policy
    mixed = [*policies[:3], _policy("numpy", np.arange(states[3].num_humans))]
    out = SocialForcePolicy.batch(mixed, states[:4])
    assert out[3] is None
    for rows, policy, state in zip(out[:3], mixed, states):
        assert rows.tobytes() == policy.velocities(state).tobytes()


def test_equal_configs_are_shared_and_batch_in_one_call(monkeypatch):
    """Policies built from equal configs share one config object (grouped by identity, no field
    comparison a step); a different config is its own kernel call; every block is the policy's
    own result."""
    a = _policy("numba", np.arange(3))
    b = _policy("numba", np.arange(4))
    c = _policy("numba", np.arange(3), relaxation_time_s=0.7)
    assert a.config is b.config and a.config == SocialForceConfig(backend="numba")
    assert c.config is not a.config and c.config.relaxation_time_s == 0.7
    rng = np.random.default_rng(4)
    states = [_random_state(rng, n, t) for t, n in ((1, 3), (3, 4), (5, 3), (7, 4))]
    d = _policy("numba", np.arange(4), relaxation_time_s=0.7)
    calls = []
    real = social_force_jit.batch_kernel
    monkeypatch.setattr(
        social_force_jit, "batch_kernel", lambda *args: (calls.append(1), real(*args))[1]
    )
    out = SocialForcePolicy.batch([a, b, c, d], states)
    assert len(calls) == 2  # {a, b} and {c, d}
    monkeypatch.undo()
    for rows, policy, state in zip(out, (a, b, c, d), states, strict=True):
        assert rows.tobytes() == policy.velocities(state).tobytes()


def test_episode_batch_equals_each_episode_alone():
    """simulate_episodes over episodes of mixed crowds (social force, ORCA, linear) with the
    numba backends: the transitions of each episode stepped alone, bit for bit."""
    cfg = EnvConfig.from_dict({
        "num_humans": (3, 8), "human_policy": {"social_force": 0.5, "orca": 0.3, "linear": 0.2},
        "social_force": {"backend": "numba"}, "orca": {"backend": "numba"},
    })  # fmt: skip
    batch, alone = ([Episode(cfg) for _ in range(5)] for _ in range(2))
    for k, (a, b) in enumerate(zip(batch, alone)):
        a.reset(np.random.default_rng(k))
        b.reset(np.random.default_rng(k))
    v = np.full((5, 1, 2), 0.4)
    h = np.zeros((5, 1))
    for _ in range(12):
        together = simulate_episodes(batch, v, h)
        for ep, tr in zip(alone, together):
            own = ep.simulate(v[0][None], h[0][None])[0]
            assert pickle.dumps(own.outcome) == pickle.dumps(tr.outcome)
            ep.commit(own)
        for ep, tr in zip(batch, together):
            ep.commit(tr)


def _assert_same(a, b) -> None:
    """Equal down to the bytes: same keys, dtypes, shapes and bits."""
    if isinstance(a, dict):
        assert sorted(a) == sorted(b)
        for k in a:
            _assert_same(a[k], b[k])
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("env_id", ["CircleCrossing-v0", "GroupCrossing-v0", "NarrowCorridor-v0"])
def test_native_vector_env_equals_single_envs(env_id):
    """The vector env (one kernel call for all worlds) against single envs (one call each)."""
    kwargs = {"human_policy": "social_force", "social_force": {"backend": "numba"}}
    if env_id == "CircleCrossing-v0":
        kwargs["num_humans"] = 10
    vec = gym.make_vec(f"socnav_envs:{env_id}", num_envs=3,
                       vectorization_mode="vector_entry_point", **kwargs)  # fmt: skip
    ref = gym.make_vec(f"socnav_envs:{env_id}", num_envs=3, vectorization_mode="sync", **kwargs)
    _assert_same(vec.reset(seed=4)[0], ref.reset(seed=4)[0])
    vec.action_space.seed(4)
    ends = 0
    for _ in range(150):
        actions = vec.action_space.sample()
        out, ref_out = vec.step(actions), ref.step(actions)
        for x, y in zip(out[:4], ref_out[:4]):
            _assert_same(x, y)
        ends += int((out[2] | out[3]).sum())
    assert ends > 0
    vec.close()
    ref.close()


def _simd_probe() -> str:
    """The kernel's bytes on 40 random crowds (hex)."""
    rng = np.random.default_rng(7)
    out = []
    for t in range(40):
        s = _random_state(rng, int(rng.integers(1, 12)), t)
        out.append(_policy("numba", np.arange(s.num_humans)).velocities(s))
    return np.concatenate(out).tobytes().hex()


def test_same_bytes_compiled_for_a_generic_cpu(tmp_path):
    """The kernel compiled for a generic x86-64 CPU (``NUMBA_CPU_NAME=generic``: no AVX, no FMA)
    gives the bytes it gives compiled for this machine's CPU: no result depends on the SIMD
    level."""
    import os
    from pathlib import Path

    script = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_social_force_kernel import _simd_probe\n"
        "sys.stdout.write(_simd_probe())\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "NUMBA_CPU_NAME": "generic"}
    generic = subprocess.run([sys.executable, "-c", script], env=env, check=True,
                             capture_output=True, text=True).stdout  # fmt: skip
    host = _simd_probe()
    assert len(host) > 1000 and generic == host


def test_backend_is_validated_and_numpy_by_default():
    assert SocialForceConfig().backend == "numpy"
    with pytest.raises(ConfigError, match=r"backend='jax' is not valid; allowed: 'numpy', 'numba'"):
        SocialForceConfig(backend="jax")
    with pytest.raises(ConfigError, match="backend=3"):
        gym.make("socnav_envs:CircleCrossing-v0", human_policy="social_force",
                 social_force={"backend": 3})  # fmt: skip


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("positions", np.zeros((3, 3)), r"positions must have shape \(None, 2\)"),
        ("v_pref", np.ones(2), r"v_pref must have shape \(3,\)"),
        ("targets", np.array([0, 3]), r"targets \[3\] out of range for 3 humans"),
        ("targets", np.array([0.5]), "targets must be a 1-D integer array"),
        ("time_step_s", 0.0, r"time_step_s=0.0 must be finite and > 0"),
        ("velocities", np.array([[0, 0], [np.nan, 0], [0, 0]]), "velocities must be finite"),
        ("group_ids", np.zeros(2, dtype=int), r"group_ids must be an integer array of shape"),
        ("agent_velocities", np.zeros((2, 2)), r"agent_velocities must have shape \(0, 2\)"),
    ],
)
def test_checked_entry_rejects_bad_arguments(key, value, message):
    args = {
        "positions": np.zeros((3, 2)) + np.arange(3)[:, None], "velocities": np.zeros((3, 2)),
        "goals": np.ones((3, 2)), "v_pref": np.ones(3), "radii": np.full(3, 0.3),
        "targets": np.arange(3), "time_step_s": 0.25,
    }  # fmt: skip
    args[key] = value
    with pytest.raises(ValueError, match=message):
        kernel_velocities(SocialForceConfig(), **args)


def test_kernel_parameters_in_the_kernels_order():
    config = SocialForceConfig(relaxation_time_s=0.7, wrap_interaction_angle=False)
    params = kernel_params(config)
    assert len(params) == len(social_force_jit.PARAM_FIELDS) == 19
    for value, name in zip(params[:-1], social_force_jit.PARAM_FIELDS):
        assert value == float(getattr(config, name)), name
    assert social_force_jit.PARAM_FIELDS[-1] == "min_interaction_range_m" and params[-1] == 1e-9


def test_checked_entry_equals_the_policy():
    rng = np.random.default_rng(5)
    state = _random_state(rng, 9, 0)  # groups, obstacles
    idx = np.array([1, 4, 8])
    got = kernel_velocities(
        SocialForceConfig(), state.positions, state.velocities, state.goals, state.v_pref,
        state.radii, idx, *(a.reshape(-1, 2) for a in state.visible_agents()[:2]),
        obstacle_points(state.obstacles, 10.0), state.time_step_s, state.group_ids,
    )  # fmt: skip
    assert got.tobytes() == _policy("numba", idx).velocities(state).tobytes()


def test_import_does_not_import_numba():
    code = (
        "import sys, gymnasium as gym, socnav_envs\n"
        "env = gym.make('socnav_envs:CircleCrossing-v0', num_humans=3,"
        " human_policy='social_force', orca={'backend': 'pyrvo'})\n"
        "env.reset(seed=0); env.step(env.action_space.sample())\n"
        "assert 'numba' not in sys.modules, 'numba imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
