"""The built-ins' one ``predict`` (common.predictor): checks, batching, state, NaN refusals."""

import gymnasium as gym
import numpy as np
import pytest

from socnav_agents import load_pretrained
from socnav_agents.baselines.reactive import GoalSeekingPolicy, ORCAPolicy
from socnav_agents.common.predictor import ObservationPredictor
from socnav_agents.socsarl.social_policy import SocialNavigationPolicy


class _Recorder(ObservationPredictor):
    """Returns the row index of each observation and records what it was handed."""

    def __init__(self):
        self.calls = []

    def _predict_batch(self, observation, batch, episode_start, deterministic, env):
        self.calls.append((observation, batch, episode_start, deterministic, env))
        return np.arange(len(batch["robot"])) + 10


def _obs(n_humans=2, batch=None):
    robot = np.arange(9, dtype=np.float32)
    humans = np.ones((n_humans, 5), dtype=np.float32)
    mask = np.array([True] + [False] * (n_humans - 1))
    obs = {"robot": robot, "humans": humans, "mask": mask}
    if batch is None:
        return obs
    return {k: np.stack([v] * batch) for k, v in obs.items()}


def test_single_and_batched_observations_and_what_the_hook_sees():
    p = _Recorder()
    action, state = p.predict(_obs(), state="s", episode_start=True, deterministic=False, env=7)
    assert action == 10 and state == "s"
    observation, batch, start, deterministic, env = p.calls[-1]
    assert observation["robot"] is not batch["robot"]  # the hook sees the checked copy too
    assert batch["robot"].shape == (1, 9) and batch["robot"].dtype == np.float64
    assert batch["humans"].shape == (1, 2, 5) and batch["mask"].tolist() == [[True, False]]
    assert (start, deterministic, env) == (True, False, 7)
    actions, state = p.predict(_obs(batch=3))
    assert actions.tolist() == [10, 11, 12] and state is None
    flat = np.concatenate([_obs()["robot"], np.ones(12, dtype=np.float32)])
    assert p.predict(flat)[0] == 10  # the flat layout (9 + 6 N): N = 2
    assert p.calls[-1][1]["humans"].shape == (1, 2, 5)


@pytest.mark.parametrize(
    "key, index, where",
    [("robot", (3,), r"'robot' at \[3\]"), ("humans", (1, 4), r"'humans' at \[1, 4\]")],
)
def test_a_non_finite_value_is_named_before_the_policy_runs(key, index, where):
    p = _Recorder()
    obs = _obs()
    obs[key] = obs[key].copy()
    obs[key][index] = np.inf
    with pytest.raises(ValueError, match=rf"non-finite value in {where} \(inf\)"):
        p.predict(obs)
    batched = _obs(batch=2)
    batched[key][(1, *index)] = np.nan
    with pytest.raises(ValueError, match=rf"non-finite value in '{key}' at \[1, "):
        p.predict(batched)
    obs = _obs()
    obs["mask"] = np.array([1.0, np.nan])
    with pytest.raises(ValueError, match=r"non-finite value in 'mask' at \[1\] \(nan\)"):
        p.predict(obs)
    assert p.calls == []


def test_bad_shapes_are_refused_before_the_policy_runs():
    p = _Recorder()
    with pytest.raises(ValueError, match=r"robot=\(8,\), humans=\(2, 5\).*expected robot"):
        p.predict({**_obs(), "robot": np.zeros(8)})
    with pytest.raises(ValueError, match=r"observation of shape \(1, 2, 3\)"):
        p.predict(np.zeros((1, 2, 3)))
    assert p.calls == []


def _builtins(env):
    return {
        "goal-seeking": GoalSeekingPolicy(env),
        "orca": ORCAPolicy(env),
        "ppo": load_pretrained("ppo"),
        "socsarl-ol-obs": load_pretrained("socsarl-ol-obs"),
    }


@pytest.mark.parametrize("name", ["goal-seeking", "orca", "ppo", "socsarl-ol-obs"])
def test_builtins_share_the_predict_and_its_refusal(name):
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=3)
    obs, _ = env.reset(seed=1)
    policy = _builtins(env)[name]
    assert type(policy).predict is ObservationPredictor.predict
    if isinstance(policy, SocialNavigationPolicy):
        before = policy.num_timesteps
    action, state = policy.predict(obs, state="kept", env=env)
    assert env.action_space.contains(int(action)) and state == "kept"
    if isinstance(policy, SocialNavigationPolicy):
        assert policy.num_timesteps == before + 1  # the hook ran once, on one row
    bad = {k: v.copy() for k, v in obs.items()}
    bad["humans"][2, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value in 'humans' at \[2, 1\] \(nan\)"):
        policy.predict(bad, env=env)


def test_a_batch_gives_each_rows_own_action():
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=3)
    rows = [env.reset(seed=s)[0] for s in (2, 3, 4)]
    batch = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
    for name in ("goal-seeking", "orca", "ppo"):
        policy = _builtins(env)[name]
        actions, _ = policy.predict(batch)
        assert np.asarray(actions).tolist() == [int(policy.predict(r)[0]) for r in rows], name
