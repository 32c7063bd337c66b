"""The SB3 contract of privileged models: a ``query_env`` SARL bound to one env
refuses an observation of another state, every built-in takes the same ``predict`` signature,
and the native vector env serves a batched privileged lookahead."""

import inspect

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from socnav_agents import load_pretrained
from socnav_agents.benchmark.policy_specs import BUILTIN_POLICIES, PolicySpec, build_policy_object
from socnav_agents.sarl.value_policy import ObservationMismatchError

SF5 = {"num_humans": 5, "human_policy": "social_force"}


def _envs():
    """Two envs of the same config in different episodes (a training and an eval env)."""
    train_env = gym.make("CircleCrossing-v0", **SF5)
    train_env.reset(seed=1)
    eval_env = Monitor(gym.make("CircleCrossing-v0", **SF5))
    return train_env, eval_env


def test_evaluate_policy_with_a_model_bound_to_another_env_raises():
    """SB3's evaluate_policy calls predict without env: the model would look ahead with the
    training env's crowd (it scored 0.10 instead of 0.90); now it refuses."""
    train_env, eval_env = _envs()
    model = load_pretrained("sarl", env=train_env)
    with pytest.raises(ObservationMismatchError, match="does not come from that env's current"):
        evaluate_policy(model, eval_env, n_eval_episodes=1)


def test_eval_callback_with_a_model_bound_to_another_env_raises():
    train_env, eval_env = _envs()
    model = load_pretrained("sarl", env=train_env)
    callback = EvalCallback(eval_env, n_eval_episodes=1, eval_freq=1, verbose=0)
    callback.init_callback(model)
    with pytest.raises(ObservationMismatchError, match=r"human slot \d"):
        callback.on_step()


def test_evaluate_policy_with_the_model_bound_to_the_eval_env_runs():
    """The check refuses nothing real: bound to the eval env, SB3's evaluation runs, and it
    takes the actions predict(obs, env=eval_env) takes."""
    _, eval_env = _envs()
    model = load_pretrained("sarl", env=eval_env)
    rewards, lengths = evaluate_policy(
        model, eval_env, n_eval_episodes=1, return_episode_rewards=True
    )
    assert lengths[0] > 10 and np.isfinite(rewards[0])
    obs, _ = eval_env.reset(seed=4)
    free = load_pretrained("sarl")
    for _ in range(5):
        action = model.predict(obs)[0]
        assert action == free.predict(obs, env=eval_env)[0]
        obs, *_ = eval_env.step(action)


def test_a_stale_observation_is_refused():
    env = gym.make("CircleCrossing-v0", **SF5)
    model = load_pretrained("sarl")
    obs0, _ = env.reset(seed=0)
    obs1, *_ = env.step(model.predict(obs0, env=env)[0])
    with pytest.raises(ObservationMismatchError, match="the robot at"):
        model.predict(obs0, env=env)
    model.predict(obs1, env=env)  # the current one is accepted


def test_a_moved_human_is_refused():
    env = gym.make("CircleCrossing-v0", **SF5)
    model = load_pretrained("sarl")
    obs, _ = env.reset(seed=0)
    moved = {k: v.copy() for k, v in obs.items()}
    moved["humans"][3, 1] += 0.01  # 1 cm
    with pytest.raises(ObservationMismatchError, match="human slot 3"):
        model.predict(moved, env=env)


def test_socsarl_over_the_privileged_sarl_refuses_another_env():
    train_env, eval_env = _envs()
    policy = load_pretrained("socsarl-ol", env=train_env)
    obs, _ = eval_env.reset(seed=0)
    with pytest.raises(ObservationMismatchError):
        policy.predict(obs)
    bound = load_pretrained("socsarl-ol", env=eval_env)  # the same policy bound to eval_env
    assert policy.predict(obs, env=eval_env)[0] == bound.predict(obs)[0]


def test_predict_without_env_says_how_to_pass_it():
    env = gym.make("CircleCrossing-v0", **SF5)
    obs, _ = env.reset(seed=0)
    model = load_pretrained("sarl")
    with pytest.raises(ValueError, match=r"privileged.*predict\(obs, env=env\).*'sarl-obs'"):
        model.predict(obs)
    bound = load_pretrained("sarl", env=env)
    assert bound.predict(obs)[0] == model.predict(obs, env=env)[0]


def test_sensor_noise_is_tolerated_and_another_episode_still_refused():
    sensor = {"position_noise_m": 0.05, "velocity_noise_mps": 0.05}
    env = gym.make("CircleCrossing-v0", sensor=sensor, **SF5)
    other = gym.make("CircleCrossing-v0", sensor=sensor, **SF5)
    model = load_pretrained("sarl")
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, _, term, trunc, _ = env.step(model.predict(obs, env=env)[0])
        assert not (term or trunc)
    obs_other, _ = other.reset(seed=3)
    with pytest.raises(ObservationMismatchError):
        model.predict(obs_other, env=env)


# ---------------------------------------------------------------------- the native vector env
def _vector(n=3):
    return gym.make_vec(
        "socnav_envs:CircleCrossing-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        **SF5,
    )


def test_vector_env_exposes_each_worlds_human_step_velocities():
    venv = _vector()
    venv.reset(seed=0)
    got = venv.unwrapped.human_step_velocities()
    assert got.shape == (3, 5, 2)
    for i, world in enumerate(venv.unwrapped.envs):
        np.testing.assert_array_equal(got[i], world.human_step_velocities())
    assert np.abs(got).max() > 0.1  # real velocities, not zeros


def test_native_vector_env_serves_a_batched_privileged_lookahead():
    """One batched predict over N worlds = N single predicts, across autoresets."""
    venv = _vector()
    model = load_pretrained("sarl")
    obs, _ = venv.reset(seed=0)
    worlds = venv.unwrapped.envs
    ended = 0
    for _ in range(45):
        actions, _ = model.predict(obs, env=venv)
        for i, world in enumerate(worlds):
            single = {k: v[i] for k, v in obs.items()}
            assert actions[i] == model.predict(single, env=world)[0]
        obs, _, term, trunc, _ = venv.step(actions)
        ended += int(np.sum(term | trunc))
    assert ended >= 1  # the lookahead ran on the steps after an autoreset too


def test_vector_env_observations_of_other_worlds_are_refused():
    venv = _vector()
    model = load_pretrained("sarl")
    obs, _ = venv.reset(seed=0)
    swapped = {k: v[[1, 0, 2]] for k, v in obs.items()}
    with pytest.raises(ObservationMismatchError, match="observation 0"):
        model.predict(swapped, env=venv)
    with pytest.raises(ValueError, match="one observation per env: got 2"):
        model.predict({k: v[:2] for k, v in obs.items()}, env=venv)


# ---------------------------------------------------------------------- one predict signature
@pytest.mark.parametrize("name", sorted(BUILTIN_POLICIES))
def test_every_builtin_takes_the_common_predict_signature(name):
    """predict(observation, state=None, episode_start=None, deterministic=True, env=None) on
    every built-in; an observation-only policy accepts env= and ignores it."""
    env = gym.make("CircleCrossing-v0", **SF5)
    policy = build_policy_object(PolicySpec(name, name, "builtin"), env)
    params = list(inspect.signature(policy.predict).parameters.values())
    assert [p.name for p in params] == [
        "observation",
        "state",
        "episode_start",
        "deterministic",
        "env",
    ]
    assert [p.default for p in params[1:]] == [None, None, True, None]
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, None, None, True, env=env)
    assert env.action_space.contains(int(action))
    if getattr(policy, "information", "observations") == "observations":
        assert policy.predict(obs, env=env)[0] == policy.predict(obs)[0]


# ---------------------------------------------------------------------- the observation-only SARL
def test_sarl_obs_predicts_without_env():
    env = gym.make("CircleCrossing-v0", **SF5)
    other = gym.make("CircleCrossing-v0", **SF5)
    other.reset(seed=9)
    model = load_pretrained("sarl-obs")
    assert model.query_env is False and model.information == "observations"
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        action, _ = model.predict(obs)
        assert action == model.predict(obs, env=other)[0]  # no env is read
        obs, *_ = env.step(action)


def test_sarl_obs_is_never_privileged():
    from socnav_agents.common.checkpoints import PRETRAINED_DIR, CheckpointError
    from socnav_agents.sarl.pretrained import load_sarl_obs

    with pytest.raises(ValueError, match="observation-only"):
        load_pretrained("sarl-obs", query_env=True)
    with pytest.raises(CheckpointError, match="stores query_env=True"):
        load_sarl_obs(PRETRAINED_DIR / "sarl")  # the privileged checkpoint
    for suffix in (".safetensors", ".json"):
        assert (PRETRAINED_DIR / "sarl-obs").with_suffix(suffix).stat().st_size < 5_000_000


def test_socsarl_ol_obs_predicts_without_env():
    env = gym.make("CircleCrossing-v0", **SF5)
    policy = load_pretrained("socsarl-ol-obs")
    assert policy.information == "observations" and policy.base.query_env is False
    obs, _ = env.reset(seed=0)
    for _ in range(14):  # past the 11 observed states: S scores the trust region
        action, _ = policy.predict(obs)
        obs, *_ = env.step(action)
    assert policy.last_social_term is not None and policy.learner.total_steps == 14
