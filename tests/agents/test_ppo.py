"""The PPO baseline: goal-frame view and actions, deep-set extractor, pickle-free checkpoints."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

import socnav_envs  # noqa: F401
from socnav_agents import load_pretrained
from socnav_agents.common.checkpoints import CheckpointError
from socnav_agents.ppo import (
    DeepSetExtractor,
    RobotCentric,
    robot_centric,
    to_goal_action,
    to_world_action,
)
from socnav_agents.ppo.frame import goal_bearing, observation_size
from socnav_agents.ppo.policy import PPOPolicy, load_ppo, save_ppo
from socnav_envs.observations import fit_crowd_slots, flatten


def _model(env, seed=0):
    return PPO(
        "MlpPolicy",
        env,
        n_steps=32,
        batch_size=32,
        policy_kwargs={
            "features_extractor_class": DeepSetExtractor,
            "features_extractor_kwargs": {"hidden": 8, "nearest": 2},
            "net_arch": [16],
        },
        seed=seed,
        device="cpu",
    )


def test_goal_frame_action_zero_heads_for_the_goal():
    env = RobotCentric(gym.make("socnav_envs:CircleCrossing-v0", num_humans=0))
    env.reset(seed=0)
    # Robot at (0, -4), goal (0, 4): bearing pi/2; goal-frame heading 0 is world heading 4/16.
    assert int(to_world_action(4 * 16, np.pi / 2)) == 4 * 16 + 4
    _, _, _, _, info = env.step(4 * 16)
    assert env.unwrapped.world.velocities[0] == pytest.approx([0.0, 1.0], abs=1e-12)
    # Heading 8 (backwards) at speed level 1.
    assert int(to_world_action(8, np.pi / 2)) == 12
    for bad in (-1, 80, 3.0):
        with pytest.raises(ValueError, match="goal-frame action"):
            to_world_action(np.asarray(bad), 0.0)
    # to_goal_action is its exact inverse, at any bearing.
    actions = np.arange(80)
    for bearing in (0.0, 0.3, np.pi / 2, -2.9, 7.0):
        assert np.array_equal(to_world_action(to_goal_action(actions, bearing), bearing), actions)
    with pytest.raises(ValueError, match="world action"):
        to_goal_action(np.asarray(81), 0.0)


def test_robot_centric_view_is_rotation_invariant_and_masks_padding():
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=(3, 5))
    obs, _ = env.reset(seed=3, options={"num_humans": 3})
    view = robot_centric(obs)
    assert view.shape == (observation_size(5),) and view.dtype == np.float32
    assert np.array_equal(view[-5:], [1, 1, 1, 0, 0])
    assert not view[6 + 3 * 7 : 6 + 5 * 7].any()  # padded human entries are zeros
    # The same scene rotated about the robot gives the same view.
    c, s = np.cos(1.1), np.sin(1.1)
    rot = np.array([[c, -s], [s, c]])
    o = {k: np.asarray(v, dtype=np.float64).copy() for k, v in obs.items()}
    centre = o["robot"][0:2].copy()
    for cols, base in ((slice(0, 2), centre), (slice(5, 7), centre)):
        o["robot"][cols] = (o["robot"][cols] - base) @ rot.T + base
    o["robot"][2:4] = o["robot"][2:4] @ rot.T
    o["humans"][:, 0:2] = (o["humans"][:, 0:2] - centre) @ rot.T + centre
    o["humans"][:, 2:4] = o["humans"][:, 2:4] @ rot.T
    o["humans"][3:] = 0.0
    np.testing.assert_allclose(robot_centric(o), view, atol=1e-5)
    assert goal_bearing(o) == pytest.approx(goal_bearing(obs) + 1.1)


def test_deep_set_is_permutation_invariant_and_ignores_padding():
    env = RobotCentric(gym.make("socnav_envs:CircleCrossing-v0", num_humans=(2, 4)))
    ext = DeepSetExtractor(env.observation_space, hidden=8, nearest=4)
    obs, _ = env.reset(seed=1, options={"num_humans": 3})
    x = th.from_numpy(obs)[None]
    n = 4
    humans = x[:, 6 : 6 + n * 7].reshape(1, n, 7)
    perm = humans[:, [2, 0, 1, 3]].reshape(1, -1)
    mask = x[:, 6 + n * 7 :][:, [2, 0, 1, 3]]
    y = th.cat([x[:, :6], perm, mask], dim=1)
    th.testing.assert_close(ext(x), ext(y))
    junk = x.clone()
    junk[:, 6 + 3 * 7 : 6 + 4 * 7] = 123.0  # the padded slot's entries do not matter
    th.testing.assert_close(ext(x), ext(junk))
    assert ext(x).shape == (1, 2 * 8 + 6 + 4 * 7)
    # The nearest-humans block: nearest first, the padded slot zero.
    near = ext(x)[0, 22:].reshape(4, 7)
    assert (near[:3, 5].diff() >= 0).all() and not near[3].any()
    with pytest.raises(ValueError, match="not a robot-centric view"):
        DeepSetExtractor(gym.spaces.Box(-1, 1, (10,)), hidden=8)


def test_deep_set_pools_the_same_bits_with_and_without_autograd():
    """Acting (no autograd) pools with amax, training with max (whose indices its backward
    needs): the same features bit for bit, ties included (a duplicated human, humans whose
    embedding units are all zero, padded slots, no human at all)."""
    env = RobotCentric(gym.make("socnav_envs:CircleCrossing-v0", num_humans=(5, 10)))
    th.manual_seed(0)
    ext = DeepSetExtractor(env.observation_space, hidden=32, nearest=3)
    rows = [env.reset(seed=s)[0] for s in range(40)]
    n = 10
    dup = rows[0].copy()  # slot 1 a copy of slot 0: equal positive embeddings, tied maxima
    dup[6 + 7 : 6 + 14], dup[6 + 7 * n + 1] = dup[6 : 6 + 7], 1.0
    empty = rows[1].copy()
    empty[6:] = 0.0  # no human: every slot padded, every pooled unit a tie of zeros
    x = th.from_numpy(np.stack([*rows, dup, empty]))
    assert x[:, 6 + 7 * n :].sum(dim=1).min() == 0 and (x[:, 6 + 7 * n :] == 0).any()
    with th.no_grad():
        acting = ext(x)
    training = ext(x)
    assert training.requires_grad and not acting.requires_grad
    assert acting.numpy().tobytes() == training.detach().numpy().tobytes()
    humans = x[:, 6 : 6 + 7 * n].reshape(-1, n, 7)
    emb = ext.embed(th.cat([x[:, None, :6].expand(-1, n, -1), humans], -1))
    emb = emb * x[:, 6 + 7 * n :, None]  # the pooled embeddings, as forward computes them
    assert (emb == 0).all(dim=1).any() and not th.signbit(emb[emb == 0]).any()
    assert th.equal(acting[:, 32:64], emb.max(dim=1).values)


def test_save_load_round_trip_acts_like_the_model_in_any_layout(tmp_path):
    train = RobotCentric(gym.make("socnav_envs:CircleCrossing-v0"))
    model = _model(train)
    path = save_ppo(model, tmp_path / "ppo", {"command": "test"})
    policy = load_ppo(tmp_path / "ppo")
    assert isinstance(policy, PPOPolicy) and policy.num_slots == 5
    assert policy.record == {"command": "test"}
    for observation, humans in (("dict", 5), ("flat", 5), ("dict", 10)):
        env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=humans, observation=observation)
        obs, _ = env.reset(seed=4)
        fitted = fit_crowd_slots(obs if observation == "dict" else _unflat(obs, humans), 5)
        want, _ = model.predict(robot_centric(fitted), deterministic=True)
        got, _ = policy.predict(obs)
        assert got == int(to_world_action(want, goal_bearing(fitted)))
        assert env.action_space.contains(got)
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    assert policy.predict(batch)[0].shape == (2,)
    # Tampered or mismatched files are refused, naming the file.
    weights = path.with_suffix(".safetensors")
    weights.write_bytes(weights.read_bytes()[:-8])
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_ppo(tmp_path / "ppo")
    config = json.loads(path.read_text())
    path.write_text(json.dumps({**config, "format": "other"}))
    with pytest.raises(CheckpointError, match="not a socnav PPO checkpoint"):
        load_ppo(tmp_path / "ppo")
    with pytest.raises(CheckpointError, match="not found"):
        load_ppo(tmp_path / "missing")
    with pytest.raises(ValueError, match="Discrete"):
        load_ppo(tmp_path / "ppo", env=gym.make("CircleCrossing-v0", action_type="continuous"))


def _unflat(flat, n):
    from socnav_envs.observations import unflatten

    return unflatten(flat, n)


def test_wrapper_refuses_other_action_spaces():
    with pytest.raises(ValueError, match="Discrete"):
        RobotCentric(gym.make("socnav_envs:CircleCrossing-v0", action_type="continuous"))


def test_training_example_runs_end_to_end(tmp_path):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "train_ppo.py"
    spec = importlib.util.spec_from_file_location("train_ppo_example", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    out, log = tmp_path / "ppo", tmp_path / "curve.json"
    argv = ["--out", str(out), "--timesteps", "512", "--n-envs", "2", "--eval-freq", "256"]
    argv += ["--eval-episodes", "1", "--hidden", "8", "--log", str(log)]
    argv += ["--imitation-episodes", "2", "--imitation-epochs", "1", "--dagger-episodes", "2"]
    argv += ["--plot", str(tmp_path / "curve.png")]
    assert example.main(argv) == 0
    curve = json.loads(log.read_text())
    assert curve["timesteps"] >= 512 and len(curve["curve"]) >= 2
    assert set(curve["curve"][0]) >= {"success", "collision", "timesteps", "wall_s"}
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"
    policy = load_ppo(out)
    assert policy.record["command"].startswith("python examples/train_ppo.py --out")
    env = gym.make("socnav_envs:CircleCrossing-v0")
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(policy.predict(obs)[0])
    with pytest.raises(SystemExit):
        example.main(["--out", str(out), "--timesteps", "0"])


def test_bundled_ppo_loads_and_acts_in_a_benchmark_scenario():
    from socnav_agents.benchmark.policy_specs import build_policy, parse_policy_spec
    from socnav_agents.benchmark.suite import SCENARIOS

    policy = load_pretrained("ppo")
    assert policy.record["command"].startswith("python examples/train_ppo.py")
    scenario = SCENARIOS["circle-sf-v0"]
    env = scenario.make_env()
    bench = build_policy(parse_policy_spec("ppo"), env, scenario.name)
    obs, _ = env.reset(seed=0)
    assert bench.act(obs) == policy.predict(obs)[0]
    assert flatten(obs).shape == (69,)
