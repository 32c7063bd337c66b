"""examples/train_ppo.py's pieces on the native vector env: the training view against the
single-env wrappers, the demonstrations against a single env driven by the ORCA robot, the
batched validation against one env at a time, and a tiny run of the whole script."""

import importlib.util
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import socnav_envs  # noqa: F401
from socnav_agents.baselines import ORCAPolicy
from socnav_agents.ppo import RobotCentric
from socnav_agents.ppo.frame import goal_bearing, robot_centric, to_goal_action
from socnav_agents.ppo.policy import load_ppo
from socnav_envs.sb3 import make_vec_env

PATH = Path(__file__).resolve().parents[2] / "examples" / "train_ppo.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("train_ppo_script", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def tiny_args(script, tmp_path, *extra):
    argv = ["--out", str(tmp_path / "ppo"), "--n-envs", "3", "--n-steps", "32"]
    argv += ["--batch-size", "48", "--hidden", "8", "--eval-episodes", "2"]
    return script.parse_args(argv + list(extra))


def test_training_view_matches_the_single_env_wrappers_step_for_step(script, tmp_path):
    """Same seeds, same goal-frame actions: the native vector env seen through TrainingView
    gives the DummyVecEnv of CollisionReward(RobotCentric(env)) observations, rewards and
    dones, autoresets included; a collision step's reward is the env's with its collision term
    replaced by -10."""
    args = tiny_args(script, tmp_path)
    native = script.make_training_env(args, 3, seed=7)
    args.vec_env = "dummy"
    dummy = script.make_training_env(args, 3, seed=7)
    plain = script.TrainingView(
        make_vec_env(script.ENV_ID, 3, seed=7, **script.env_kwargs(0.5)), None
    )
    assert native.observation_space == dummy.observation_space
    obs_n, obs_d, obs_p = native.reset(), dummy.reset(), plain.reset()
    np.testing.assert_array_equal(obs_n, obs_d)
    rng = np.random.default_rng(0)
    collisions = ends = 0
    for _ in range(150):
        actions = rng.integers(0, 80, size=3)
        obs_n, rew_n, done_n, info_n = native.step(actions)
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        obs_p, rew_p, _, _ = plain.step(actions)
        np.testing.assert_array_equal(obs_n, obs_d)
        np.testing.assert_array_equal(done_n, done_d)
        np.testing.assert_allclose(rew_n, rew_d, rtol=0, atol=1e-5)
        for i, info in enumerate(info_n):
            if info["collision"]:
                collisions += 1
                extra = -10.0 - info["rewards"]["collision"]
                assert info["rewards"]["collision"] == pytest.approx(-0.25)
                assert rew_n[i] == pytest.approx(rew_p[i] + extra, abs=1e-5)
            else:
                assert rew_n[i] == rew_p[i]
            if done_n[i]:
                ends += 1
                np.testing.assert_array_equal(
                    info["terminal_observation"], info_d[i]["terminal_observation"]
                )
                assert "episode" in info  # VecMonitor's record
    assert collisions >= 1 and ends >= 3  # random walking among 5-10 humans
    assert native.num_envs == 3


def test_demonstrations_are_the_orca_robots_episodes(script, tmp_path):
    """One world, two episodes: the samples are the episodes a single env seeded the same
    plays under the ORCA robot (views, goal-frame labels) and the returns are the discounted
    training rewards."""
    args = tiny_args(script, tmp_path, "--n-envs", "1", "--gamma", "0.9")
    obs, labels, returns = script.collect(args, episodes=2, seed=11)
    env = gym.make(script.ENV_ID, **script.env_kwargs(0.5)).unwrapped
    expert = ORCAPolicy(env=env, safety_space_m=args.expert_safety_m)
    views, actions, expected = [], [], []
    for k in range(2):
        o, _ = env.reset(seed=11) if k == 0 else env.reset()
        rewards, done = [], False
        while not done:
            world, _ = expert.predict(o)
            views.append(robot_centric(o))
            actions.append(int(to_goal_action(np.asarray(world), goal_bearing(o))))
            o, r, terminated, truncated, info = env.step(world)
            if info["collision"]:
                r = r - info["rewards"]["collision"] - 10.0
            rewards.append(r)
            done = terminated or truncated
        g, back = 0.0, []
        for r in reversed(rewards):
            g = r + 0.9 * g
            back.append(g)
        expected.extend(reversed(back))
    assert len(obs) == len(views) == len(labels) == len(returns)
    np.testing.assert_array_equal(obs, np.asarray(views, dtype=np.float32))
    np.testing.assert_array_equal(labels, actions)
    np.testing.assert_allclose(returns, expected, rtol=1e-5, atol=1e-5)
    # The last step of an episode is worth its own reward (nothing after it).
    assert returns[len(returns) - 1] == pytest.approx(rewards[-1], abs=1e-6)


def test_batched_validation_equals_one_env_at_a_time(script, tmp_path):
    args = tiny_args(script, tmp_path)
    torch.manual_seed(0)
    model = script.build_model(script.make_training_env(args, 3, seed=0), args)
    batched = script.validate(model, 3, batch=2)
    env = RobotCentric(gym.make(script.ENV_ID, **script.CROWD))
    outcomes = []
    for k in range(3):
        obs, _ = env.reset(seed=script.VALIDATION_SEED + k)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        outcomes.append(info["metrics"])
    for key in ("success", "collision", "timeout"):
        assert batched[key] == pytest.approx(np.mean([m[key] for m in outcomes]))
    times = [m["time_s"] for m in outcomes if m["success"]]
    if times:
        assert batched["time_s"] == pytest.approx(np.mean(times))
    else:
        assert np.isnan(batched["time_s"])


def _vector_validation(script, model, episodes: int, batch: int) -> dict[str, float]:
    """The previous validate(): every world of a vector env stepped until the batch's last
    episode ends (an ended world plays on), each world's first episode scored."""
    outcomes = []
    for k0 in range(0, episodes, batch):
        n = min(batch, episodes - k0)
        seed = script.VALIDATION_SEED + k0
        vec = script.TrainingView(make_vec_env(script.ENV_ID, n, seed=seed, **script.CROWD), None)
        obs = vec.reset()
        metrics = [None] * n
        while any(m is None for m in metrics):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, dones, infos = vec.step(action)
            for i in np.flatnonzero(dones).tolist():
                if metrics[i] is None:
                    metrics[i] = infos[i]["metrics"]
        vec.close()
        outcomes.extend(metrics)
    return script.summarize(outcomes)


def test_validation_stepping_only_running_envs_equals_the_vector_env(script, tmp_path):
    # A briefly cloned policy (episodes of different lengths: some end while others run),
    # 7 episodes in batches of 4 and 3: the same metrics, exactly, as the vector-env loop.
    args = tiny_args(script, tmp_path, "--imitation-episodes", "6", "--dagger-rounds", "0")
    torch.manual_seed(0)
    model = script.build_model(script.make_training_env(args, 3, seed=0), args)
    script.fit(model, script.collect(args, 6, script.DEMONSTRATION_SEED), 2, 0)
    fast = script.validate(model, 7, batch=4)
    slow = _vector_validation(script, model, 7, batch=4)
    assert fast.keys() == slow.keys()
    for key in fast:
        assert fast[key] == slow[key] or (np.isnan(fast[key]) and np.isnan(slow[key])), key


def test_tiny_run_collects_the_steps_asked_for_and_exports(script, tmp_path):
    """3 worlds x 32 steps per rollout, 192 steps asked: two rollouts (192 env steps), a
    validation after the warm start, one mid-way and the final one; the export loads."""
    log = tmp_path / "curve.json"
    argv = ["--out", str(tmp_path / "ppo"), "--n-envs", "3", "--n-steps", "32"]
    argv += ["--batch-size", "48", "--hidden", "8", "--eval-episodes", "2", "--eval-freq", "96"]
    argv += ["--timesteps", "192", "--imitation-episodes", "3", "--imitation-epochs", "1"]
    argv += ["--dagger-rounds", "1", "--dagger-episodes", "2", "--dagger-epochs", "1"]
    argv += ["--target-success", "1.0", "--log", str(log)]
    assert script.main(argv) == 0
    record = json.loads(log.read_text())
    assert record["timesteps"] == 192
    assert [c["timesteps"] for c in record["curve"]] == [0, 96, 192]
    assert record["train_cpu_s"] > 0 and record["train_wall_s"] > 0
    rounds = record["imitation"]["rounds"]
    assert len(rounds) == 2 and rounds[1]["samples"] > rounds[0]["samples"]
    best = max(record["curve"], key=lambda c: c["success"] - c["collision"])
    assert record["best_validation"]["success"] - record["best_validation"]["collision"] == (
        best["success"] - best["collision"]
    )
    policy = load_ppo(tmp_path / "ppo")
    env = gym.make("socnav_envs:CircleCrossing-v0")
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(policy.predict(obs)[0])


def _weights(model) -> bytes:
    return b"".join(t.numpy().tobytes() for t in model.policy.state_dict().values())


def test_multi_tensor_adam_equals_the_per_tensor_loop(script, tmp_path, monkeypatch):
    """The warm start's fit and PPO's updates use Adam's multi-tensor form (fewer calls): the
    weights after a clone fit and two PPO updates are those of Adam's per-tensor loop."""
    args = tiny_args(script, tmp_path, "--imitation-episodes", "4", "--dagger-rounds", "0")
    data = script.collect(args, 4, script.DEMONSTRATION_SEED)

    def train(per_tensor: bool):
        torch.manual_seed(0)
        model = script.build_model(script.make_training_env(args, 3, seed=0), args)
        optimizer = model.policy.optimizer
        assert optimizer.defaults["eps"] == 1e-5 and optimizer.defaults["foreach"] is True
        if per_tensor:  # SB3's default optimizer: Adam, eps 1e-5, the per-tensor loop
            model.policy.optimizer = torch.optim.Adam(
                model.policy.parameters(), lr=optimizer.defaults["lr"], eps=1e-5, foreach=False
            )
            adam, made = torch.optim.Adam, []

            def per_tensor_adam(params, **kw):  # fit's own optimizer
                made.append(kw)
                return adam(params, **{**kw, "foreach": False})

            monkeypatch.setattr(torch.optim, "Adam", per_tensor_adam)
        script.fit(model, data, 2, 0)
        monkeypatch.undo()
        if per_tensor:
            assert made == [{"lr": 1e-3, "foreach": True}]
        model.learn(2 * 3 * 32)
        return _weights(model)

    multi, loop = train(per_tensor=False), train(per_tensor=True)
    assert multi == loop


def test_fit_scores_its_agreement_in_chunks_as_in_one_batch(script, tmp_path, monkeypatch):
    """fit scores its agreement in chunks of rows that start at multiples of AGREEMENT_CHUNK,
    the short tail joined to the last full chunk: the same logits, bit for bit, as one forward
    of all the samples, so the same agreement. (Chunks of 7 rows are not, on this machine:
    MKL's per-row results depend on the row's place in its kernels' row blocks.)"""
    args = tiny_args(script, tmp_path, "--imitation-episodes", "4", "--dagger-rounds", "0")
    obs, actions, returns = script.collect(args, 4, script.DEMONSTRATION_SEED)
    n = 5 * 64 + 13  # real observations, tiled to 5 chunks of 64 rows and a tail of 13
    reps = -(-n // len(obs))
    data = tuple(np.tile(v, (reps,) + (1,) * (v.ndim - 1))[:n] for v in (obs, actions, returns))
    torch.manual_seed(0)
    model = script.build_model(script.make_training_env(args, 3, seed=0), args)
    monkeypatch.setattr(script, "AGREEMENT_CHUNK", 64)
    scored, forward = [], model.policy.get_distribution
    monkeypatch.setattr(model.policy, "get_distribution", lambda c: scored.append(c) or forward(c))
    agreement = script.fit(model, data, 1, 0)
    monkeypatch.undo()
    assert [len(c) for c in scored] == [64, 64, 64, 64, 77]  # the tail of 13 joins the last 64
    x, a = torch.from_numpy(data[0]), torch.from_numpy(data[1])
    with torch.no_grad():
        whole = model.policy.get_distribution(x).distribution
        logits = torch.cat([model.policy.get_distribution(c).distribution.logits for c in scored])
    assert logits.numpy().tobytes() == whole.logits.numpy().tobytes()
    assert agreement == float((whole.probs.argmax(dim=1) == a).float().mean())


@pytest.mark.parametrize(
    "flag, value, match",
    [
        ("--n-steps", "0", "--n-steps=0 must be >= 1"),
        ("--dagger-episodes", "-1", "--dagger-episodes=-1 must be >= 0"),
        ("--target-success", "1.5", "--target-success=1.5 must be in"),
        ("--learning-rate", "0", "--learning-rate=0.0 must be > 0"),
        ("--expert-safety-m", "-0.1", "--expert-safety-m=-0.1 must be >= 0"),
    ],
)
def test_bad_settings_are_refused_by_name(script, tmp_path, capsys, flag, value, match):
    with pytest.raises(SystemExit):
        script.parse_args(["--out", str(tmp_path / "ppo"), flag, value])
    assert match in capsys.readouterr().err


def test_dagger_needs_a_clone(script, tmp_path, capsys):
    with pytest.raises(SystemExit):
        script.parse_args(["--out", str(tmp_path / "p"), "--imitation-episodes", "0"])
    assert "--dagger-rounds needs --imitation-episodes" in capsys.readouterr().err
