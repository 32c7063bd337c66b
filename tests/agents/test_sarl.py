"""SARL: value network, lookahead, learning, save/load, determinism, callbacks."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import TINY_NET, tiny_sarl_kwargs
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
)
from stable_baselines3.common.env_util import make_vec_env

from socnav_agents.common.evaluation import evaluate_policy_metrics
from socnav_agents.sarl import SARL, SarlPolicy, ValueNetwork
from socnav_envs.observations import flatten, joint_state
from socnav_envs.rewards import StepEvents, step_rewards


def test_value_net_shapes_and_masking():
    net = ValueNetwork()
    x = torch.randn(4, 6, 13)
    x[:, :, :6] = x[:, :1, :6]  # the robot's own 6 entries are the same in every slot
    mask = torch.tensor([[1, 1, 1, 0, 0, 0]] * 4, dtype=torch.bool)
    v = net(x, mask)
    assert v.shape == (4, 1)
    # Padded slots do not matter.
    x2 = x.clone()
    x2[:, 3:, 6:] = 99.0
    torch.testing.assert_close(net(x2, mask), v)
    # Attention is permutation invariant over humans.
    perm = torch.tensor([2, 0, 1, 3, 4, 5])
    torch.testing.assert_close(net(x[:, perm], mask[:, perm]), v, atol=1e-5, rtol=1e-5)


def test_value_net_empty_crowd_is_finite():
    net = ValueNetwork()
    v = net(torch.randn(3, 2, 13), torch.zeros(3, 2, dtype=torch.bool))
    assert torch.all(torch.isfinite(v))
    env = gym.make("CircleCrossing-v0", num_humans=0)
    policy = SarlPolicy(env.observation_space, env.action_space)
    obs, _ = env.reset(seed=0)
    _, q = policy.action_values(obs)
    assert np.all(np.isfinite(q))


def test_value_net_rejects_bad_shape():
    with pytest.raises(ValueError, match="batch, humans, 13"):
        ValueNetwork()(torch.randn(4, 12))


def test_action_values_agree_with_predict_and_flat_obs():
    env = gym.make("CircleCrossing-v0")
    torch.manual_seed(0)
    policy = SarlPolicy(env.observation_space, env.action_space)
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        actions, q = policy.action_values(obs)
        assert actions.shape == (80,) and q.shape == (80,)
        action, _ = policy.predict(obs)
        assert action == actions[np.argmax(q)]
        assert policy.predict(flatten(obs))[0] == action
        # Batched input gives batched output.
        batch = {k: np.stack([v, v]) for k, v in obs.items()}
        assert policy.predict(batch)[0].tolist() == [action, action]
        obs, *_ = env.step(int(action))


def test_lookahead_reward_matches_env_for_static_humans():
    """Constant-velocity lookahead of standing humans == the env's own step (peek)."""
    env = gym.make("CircleCrossing-v0", num_humans=5, human_policy="static")
    policy = SarlPolicy(env.observation_space, env.action_space)
    obs, _ = env.reset(seed=1)
    la = policy.lookahead(obs)
    _, rewards, terminated, _, infos = env.unwrapped.peek(np.arange(80))
    d_env = np.array([i["min_distance_m"] for i in infos])
    no_contact = d_env > 0.01
    np.testing.assert_allclose(la.rewards[0][no_contact], rewards[no_contact], atol=1e-6)


def test_query_env_moves_humans_at_the_envs_coming_velocities():
    """With query_env the lookahead's next states are the env's own (peek's) wherever the
    step is free flight: humans at their policies' coming velocities, not their current ones."""
    env = gym.make("CircleCrossing-v0", num_humans=5, human_policy="orca", robot_visible=True)
    torch.manual_seed(0)
    policy = SarlPolicy(env.observation_space, env.action_space, query_env=True)
    constant = SarlPolicy(env.observation_space, env.action_space)
    constant.value_net.load_state_dict(policy.value_net.state_dict())
    obs, _ = env.reset(seed=0)
    for _ in range(8):
        obs, *_ = env.step(68)
    la = policy.lookahead(obs, env)
    peek_obs, _, _, _, infos = env.unwrapped.peek(np.arange(80))
    d = np.array([i["min_distance_m"] for i in infos])
    clear = np.flatnonzero(d > 0.05)
    assert len(clear) > 40
    peek_values = policy.state_values({k: v[clear] for k, v in peek_obs.items()})
    np.testing.assert_allclose(la.values[0, clear], peek_values, rtol=0, atol=1e-7)
    events = StepEvents(
        collision=np.array([i["collision"] for i in infos])[clear],
        reached_goal=np.array([i["reached_goal"] for i in infos])[clear],
        min_distance_m=d[clear],
        segment_ratio=1.0,
        discomfort_dist_m=0.2,
        time_step_s=0.25,
    )
    np.testing.assert_allclose(la.rewards[0, clear], step_rewards("paper", events), atol=1e-5)
    # The constant-velocity lookahead sees other next states (ORCA humans change velocity).
    current = obs["humans"][:5, 2:4]
    assert np.abs(env.unwrapped.human_step_velocities()[:5] - current).max() > 0.01
    assert np.abs(constant.lookahead(obs).values[0, clear] - peek_values).max() > 1e-6
    with pytest.raises(ValueError, match="query_env"):
        policy.lookahead(obs)


def test_query_env_equals_constant_velocity_for_standing_humans():
    env = gym.make("CircleCrossing-v0", num_humans=4, human_policy="static")
    policy = SarlPolicy(env.observation_space, env.action_space, query_env=True)
    constant = SarlPolicy(env.observation_space, env.action_space)
    constant.value_net.load_state_dict(policy.value_net.state_dict())
    obs, _ = env.reset(seed=3)
    la, lc = policy.lookahead(obs, env), constant.lookahead(obs)
    np.testing.assert_array_equal(la.q_values, lc.q_values)


def test_human_step_velocities_are_the_ones_the_step_uses():
    env = gym.make("CircleCrossing-v0", num_humans=3, human_policy="orca")
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.human_step_velocities()
    env.reset(seed=1)
    coming = env.unwrapped.human_step_velocities()
    assert coming.shape == (env.unwrapped.num_slots, 2) and not coming[3:].any()
    env.step(0)  # the robot stands still: free flight
    np.testing.assert_array_equal(env.unwrapped.world.velocities[1:], coming[:3])


def test_query_env_with_a_vec_env_needs_one_observation_per_env():
    venv = make_vec_env("CircleCrossing-v0", n_envs=2, seed=0)
    policy = SarlPolicy(venv.observation_space, venv.action_space, query_env=True)
    obs = venv.reset()
    assert policy.lookahead(obs, venv).q_values.shape == (2, 80)
    with pytest.raises(ValueError, match="one observation per env"):
        policy.lookahead({k: v[:1] for k, v in obs.items()}, venv)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(10, np.float32),
        np.zeros((2, 3, 39), np.float32),
        {"robot": np.zeros(8), "humans": np.zeros((5, 5)), "mask": np.ones(5)},
        {"robot": np.zeros(9), "humans": np.zeros((5, 4)), "mask": np.ones(5)},
        {"robot": np.zeros(9), "humans": np.zeros((5, 5))},
    ],
)
def test_predict_rejects_wrong_shapes(bad):
    env = gym.make("CircleCrossing-v0")
    policy = SarlPolicy(env.observation_space, env.action_space)
    with pytest.raises(ValueError, match="expected|lacks"):
        policy.predict(bad)


def test_tiny_sarl_learns_one_human_and_beats_random(trained_tiny_sarl, one_human_env):
    model = trained_tiny_sarl
    assert model.imitation_done and model.num_timesteps >= 600
    sarl = evaluate_policy_metrics(model, one_human_env, 10, seed=500)

    class Random:
        rng = np.random.default_rng(0)

        def predict(self, obs, deterministic=True):
            return int(self.rng.integers(80)), None

    rand = evaluate_policy_metrics(Random(), one_human_env, 10, seed=500)
    assert sarl["success"] >= 0.8
    assert sarl["success"] > rand["success"]


def test_save_load_round_trip(trained_tiny_sarl, tmp_path, one_human_env):
    model = trained_tiny_sarl
    model.save(tmp_path / "m.zip")
    loaded = SARL.load(tmp_path / "m.zip", env=one_human_env)
    obs, _ = one_human_env.reset(seed=7)
    for _ in range(20):
        a1, _ = model.predict(obs)
        a2, _ = loaded.predict(obs)
        assert a1 == a2
        obs, _, term, trunc, _ = one_human_env.step(int(a1))
        if term or trunc:
            break
    # Another crowd size is accepted (size-agnostic value network).
    big = gym.make("CircleCrossing-v0", num_humans=10)
    loaded.set_env(big)
    obs, _ = big.reset(seed=0)
    assert loaded.predict(obs)[0] == model.predict(obs, env=big)[0]


def test_seeded_trainings_give_identical_weights():
    def train():
        venv = make_vec_env("CircleCrossing-v0", n_envs=2, seed=1, env_kwargs={"num_humans": 1})
        model = SARL(
            "SarlPolicy",
            venv,
            **tiny_sarl_kwargs(
                il_episodes=4, il_epochs=2, seed=1, policy_kwargs={"net_arch": TINY_NET}
            ),
        )
        model.learn(120)
        return model.policy.value_net.state_dict()

    a, b = train(), train()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)


def test_callbacks_and_logger_keys(tmp_path):
    from stable_baselines3.common.logger import configure

    venv = make_vec_env("CircleCrossing-v0", n_envs=2, seed=2, env_kwargs={"num_humans": 1})
    model = SARL(
        "SarlPolicy",
        venv,
        **tiny_sarl_kwargs(il_episodes=4, il_epochs=1, policy_kwargs={"net_arch": TINY_NET}),
    )
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    eval_env = gym.make("CircleCrossing-v0", num_humans=1)
    callbacks = CallbackList(
        [
            EvalCallback(eval_env, n_eval_episodes=2, eval_freq=100, verbose=0),
            CheckpointCallback(save_freq=100, save_path=str(tmp_path / "ckpt"), name_prefix="s"),
        ]
    )
    model.learn(400, callback=callbacks, log_interval=1)
    assert list((tmp_path / "ckpt").glob("s_*_steps.zip"))
    header = (tmp_path / "log" / "progress.csv").read_text().splitlines()[0]
    for key in ("rollout/ep_len_mean", "train/loss", "eval/mean_reward", "il/loss"):
        assert key in header


class _PhaseRecorder(BaseCallback):
    """Records, at every ``on_step``, whether imitation was done; stops after ``stop_at`` calls."""

    def __init__(self, stop_at=None):
        super().__init__()
        self.phases, self.stop_at = [], stop_at

    def _on_step(self) -> bool:
        self.phases.append(self.model.imitation_done)
        return self.stop_at is None or self.n_calls < self.stop_at


def _tiny_vec_sarl(**overrides):
    venv = make_vec_env("CircleCrossing-v0", n_envs=2, seed=3, env_kwargs={"num_humans": 1})
    kwargs = tiny_sarl_kwargs(il_episodes=2, il_epochs=1, policy_kwargs={"net_arch": TINY_NET})
    return SARL("SarlPolicy", venv, **{**kwargs, **overrides})


def test_imitation_calls_the_callback_for_every_demonstration_step():
    model = _tiny_vec_sarl()
    recorder = _PhaseRecorder()
    model.learn(40, callback=recorder)
    demo_steps = recorder.phases.count(False)
    assert demo_steps > 0 and recorder.phases == [False] * demo_steps + [True] * 20
    assert model.num_timesteps == 40  # demonstrations are not counted: 40 TD steps


def test_a_callback_can_stop_the_demonstrations():
    model = _tiny_vec_sarl(il_episodes=50)
    recorder = _PhaseRecorder(stop_at=3)
    model.learn(40, callback=recorder)
    assert recorder.phases == [False, False, False]
    assert not model.imitation_done and model.num_timesteps == 0


def test_progress_remaining_drives_the_learning_rate_schedule(tmp_path):
    from stable_baselines3.common.logger import configure

    model = _tiny_vec_sarl(learning_rate=lambda progress: 1e-3 * (1 + progress))
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    model.learn(200, log_interval=1)
    # As in SB3's off-policy loop, the update after the last step sees progress 0:
    # lr = 1e-3 (1 + 0), not the initial 2e-3.
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)
    lines = (tmp_path / "log" / "progress.csv").read_text().splitlines()
    column = lines[0].split(",").index("train/learning_rate")
    logged = [float(r.split(",")[column]) for r in lines[1:] if r.split(",")[column]]
    assert logged and logged[-1] == pytest.approx(1e-3)  # not the initial 2e-3


def test_joint_state_is_the_envs():
    env = gym.make("CircleCrossing-v0")
    obs, _ = env.reset(seed=0)
    s, m = joint_state(obs)
    net = ValueNetwork()
    v = net(torch.from_numpy(s)[None], torch.from_numpy(m)[None])
    policy = SarlPolicy(env.observation_space, env.action_space)
    policy.value_net.load_state_dict(net.state_dict())
    np.testing.assert_allclose(
        policy.state_values(obs), v.detach().squeeze(-1).double().numpy(), rtol=1e-6
    )


def test_sarl_refuses_an_env_with_progress_shaping():
    env = gym.make("CircleCrossing-v0", progress_reward=1.0)
    with pytest.raises(ValueError, match="progress_reward=1.0"):
        SARL("SarlPolicy", env)


def test_bad_hyperparameter_names():
    env = gym.make("CircleCrossing-v0")
    with pytest.raises(ValueError, match="allowed"):
        SARL("SarlPolicy", env, optimizer="lbfgs")


@pytest.mark.slow
def test_short_training_improves_success():
    # A short but complete training (imitation warm start, then TD learning) on the paper's
    # scenario, 5 ORCA humans, against the same network untrained. (TD learning alone from a
    # random network does not find the sparse goal reward in a few thousand steps.)
    kwargs = {"num_humans": 5}
    venv = make_vec_env("CircleCrossing-v0", n_envs=2, seed=0, env_kwargs=kwargs)
    model = SARL("SarlPolicy", venv, **tiny_sarl_kwargs(il_episodes=50, exploration_episodes=50))
    env = gym.make("CircleCrossing-v0", **kwargs)
    before = evaluate_policy_metrics(model, env, 30, seed=900)["success"]
    model.learn(6_000)
    after = evaluate_policy_metrics(model, env, 30, seed=900)["success"]
    assert after >= before + 0.5 and after >= 0.7, (before, after)


@pytest.mark.parametrize(
    "net_arch",
    [{}, {"mlp2_dims": (50,), "attention_dims": (1,)}, {"attention_dims": (64, 32, 16, 1)}],
)
def test_numpy_inference_matches_torch_forward(net_arch):
    torch.manual_seed(0)
    net = ValueNetwork(**net_arch)
    s = torch.randn(7, 4, 13)
    s[:, :, :6] = s[:, :1, :6]
    m = torch.tensor([[1, 1, 0, 0], [0, 0, 0, 0], [1, 1, 1, 1], [1, 0, 0, 0]] * 2)[:7].bool()
    with torch.no_grad():
        ref = net(s, m).squeeze(-1).numpy()
    np.testing.assert_allclose(net.numpy_forward(s.numpy(), m.numpy()), ref, atol=1e-5)
    # The NumPy copy follows in-place parameter updates (an optimizer step).
    with torch.no_grad():
        net.mlp3[-1].bias += 1.0
        ref = net(s, m).squeeze(-1).numpy()
    np.testing.assert_allclose(net.numpy_forward(s.numpy(), m.numpy()), ref, atol=1e-5)


def test_numpy_inference_runs_with_one_blas_thread():
    from threadpoolctl import threadpool_info

    from socnav_agents.common.blas import one_blas_thread

    def blas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    assert before, "NumPy's BLAS is not visible to threadpoolctl"
    with one_blas_thread():
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before


def test_padded_human_slots_change_nothing_but_the_cost():
    from socnav_agents import load_pretrained

    sarl = load_pretrained("sarl", query_env=False).policy  # the padded obs has no env
    env = gym.make("CircleCrossing-v0", num_humans=3)
    obs, _ = env.reset(seed=1)
    padded = {
        "robot": obs["robot"],
        "humans": np.concatenate([obs["humans"], np.zeros((7, 5), np.float32)]),
        "mask": np.concatenate([obs["mask"], np.zeros(7, np.int8)]),
    }
    la, lp = sarl.lookahead(obs), sarl.lookahead(padded)
    np.testing.assert_array_equal(la.rewards, lp.rewards)
    np.testing.assert_array_equal(la.q_values, lp.q_values)  # bit for bit: slots are dropped
    empty = {
        "robot": obs["robot"],
        "humans": np.zeros((10, 5), np.float32),
        "mask": np.zeros(10, np.int8),
    }
    assert np.all(np.isfinite(sarl.lookahead(empty).q_values))  # one padded slot is kept


def test_evaluation_hands_a_query_env_model_the_env_it_acts_in():
    """evaluate_policy_metrics hands a query_env model the evaluation env (not its own)."""
    env = gym.make("CircleCrossing-v0", num_humans=2)
    seen = []

    class Peeker:
        query_env = True

        def predict(self, obs, deterministic=True, env=None):
            seen.append(env)
            return 0, None

    evaluate_policy_metrics(Peeker(), env, 1, seed=0)
    assert seen and all(e is env for e in seen)
    policy = SarlPolicy(env.observation_space, env.action_space, query_env=True)
    m = evaluate_policy_metrics(policy, env, 1, seed=0)
    assert m["episodes"] == 1


def test_query_env_training_asks_every_training_env(monkeypatch):
    """SARL(query_env=True).learn looks ahead with each training env's coming velocities."""
    from socnav_envs.envs.socnav_env import SocNavEnv

    asked = []
    original = SocNavEnv.human_step_velocities

    def counting(self):
        asked.append(id(self))
        return original(self)

    monkeypatch.setattr(SocNavEnv, "human_step_velocities", counting)
    venv = make_vec_env("CircleCrossing-v0", n_envs=2, seed=0, env_kwargs={"num_humans": 2})
    model = SARL("SarlPolicy", venv, query_env=True, **tiny_sarl_kwargs(il_episodes=2))
    model.learn(40)
    assert model.num_timesteps >= 40 and len(set(asked)) == 2 and len(asked) >= 40
