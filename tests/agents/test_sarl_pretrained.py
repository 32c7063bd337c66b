"""The bundled SARL weights: pickle-free loading, a recorded rollout, the registry."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch

import socnav_agents
from socnav_agents import PRETRAINED, load_pretrained, register_pretrained
from socnav_agents.sarl.pretrained import PRETRAINED_DIR

#: Actions of the bundled weights on CircleCrossing-v0 (10 social-force humans), reset(seed=1),
#: the first 30 steps (a seed where the robot swerves). After retraining, re-record in
#: tests/agents with
#: ``python -c "from test_sarl_pretrained import rollout; print(rollout())"``.
RECORDED_ACTIONS = [68] * 16 + [66, 68, 69, 68, 68, 65, 68, 68, 68, 68, 69, 68, 69, 68]


def rollout(model=None, steps=30):
    model = model or load_pretrained("sarl")
    env = gym.make("CircleCrossing-v0", num_humans=10, human_policy="social_force")
    obs, _ = env.reset(seed=1)
    actions = []
    for _ in range(steps):
        action = int(model.predict(obs, env=env)[0])  # env: the query_env lookahead
        actions.append(action)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    return actions


def _no_pickle(*args, **kwargs):
    raise AssertionError("pretrained loading must not unpickle anything")


def test_bundled_weights_load_without_pickle(monkeypatch):
    monkeypatch.setattr(pickle, "load", _no_pickle)
    monkeypatch.setattr(pickle, "loads", _no_pickle)
    monkeypatch.setattr(torch, "load", _no_pickle)
    model = load_pretrained("sarl")
    assert np.isfinite(
        model.policy.state_values(gym.make("CircleCrossing-v0").reset(seed=0)[0])
    ).all()
    size = sum(p.stat().st_size for p in PRETRAINED_DIR.glob("sarl.*"))
    assert size < 5 * 2**20


def test_bundled_weights_reproduce_recorded_actions():
    assert rollout() == RECORDED_ACTIONS


def test_pretrained_with_another_crowd_size():
    env = gym.make("CircleCrossing-v0", num_humans=10, human_policy="social_force")
    model = load_pretrained("sarl", env=env)
    obs, _ = env.reset(seed=0)
    action = int(model.predict(obs)[0])
    actions, q = model.policy.action_values(obs, env)
    assert q.shape == (80,) and np.isfinite(q).all()  # every candidate valued, 10 humans in
    assert action == actions[np.argmax(q)]  # predict is the lookahead's greedy choice


def test_registry_lists_valid_names(monkeypatch):
    with pytest.raises(ValueError, match="valid names: .*'sarl'"):
        load_pretrained("nope")
    monkeypatch.setitem(PRETRAINED, "dummy", lambda **kw: ("dummy", kw))
    assert load_pretrained("dummy", x=1) == ("dummy", {"x": 1})
    register_pretrained("dummy2", lambda **kw: 2)
    assert socnav_agents.load_pretrained("dummy2") == 2
    del PRETRAINED["dummy2"]


def test_record_is_stored():
    record = load_pretrained("sarl").pretrained_record
    assert record["env"] == "CircleCrossing-v0"
    assert np.isfinite(record["test_500"]["success"])
