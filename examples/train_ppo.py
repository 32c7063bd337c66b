"""Train the PPO baseline (SB3 PPO, robot-centric view, deep set over humans) and export it.

    python examples/train_ppo.py --out socnav_agents/pretrained/ppo \
        --log docs/img/ppo_learning_curve.json --plot docs/img/ppo_learning_curve.png

Reads top to bottom, CleanRL-style: the settings, the training envs, the model, an evaluation
callback that records the learning curve (validation success and collision vs env steps and
wall time) and keeps the best weights, training, export (pickle-free safetensors + JSON, loaded
by ``load_pretrained("ppo")`` and the benchmark's ``-p ppo``).

Design (docs/ppo.md): the observation and the actions are in the robot's goal frame
(:class:`socnav_agents.ppo.RobotCentric`), a permutation-invariant deep set pools the humans and
the 3 nearest are also given raw (:class:`socnav_agents.ppo.DeepSetExtractor`); the reward is
the env's CrowdNav reward plus its potential-based progress term (``progress_reward``, 0.5 per
metre), and a collision costs ``--collision-reward`` (-10) instead of -0.25 in training. Before
PPO, the actor clones 1 000 episodes of the ORCA robot (0.15 m safety space) and the critic
regresses their returns (``--imitation-episodes``; 0 for PPO from scratch). Training crowds are
5-10 humans, half ORCA and half social force, the benchmark's two single-goal settings in one
policy. Validation uses seeds 2 000 000+ (the benchmark's are 100 000+, the demonstrations'
500 000+), so nothing is tuned on the benchmark's episodes.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_agents.ppo import DeepSetExtractor, RobotCentric
from socnav_agents.ppo.policy import save_ppo
from socnav_envs.files import atomic_write_text

ENV_ID = "socnav_envs:CircleCrossing-v0"
CROWD = {"num_humans": (5, 10), "human_policy": {"orca": 0.5, "social_force": 0.5}}
VALIDATION_SEED = 2_000_000


def training_reward(reward: float, info: dict, collision_reward: float) -> float:
    """The env's reward with a collision step's term replaced by ``collision_reward``."""
    if info["collision"]:
        return reward - info["rewards"]["collision"] + collision_reward
    return reward


class CollisionReward(gym.Wrapper):
    """Training-side shaping from the env's own reward terms: a collision step earns
    ``collision_reward`` instead of the env's collision term (-0.25), so that a crash costs more
    than the progress it saved. Metrics and validation are untouched."""

    def __init__(self, env: gym.Env, collision_reward: float) -> None:
        super().__init__(env)
        self.collision_reward = collision_reward

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        reward = training_reward(reward, info, self.collision_reward)
        return obs, reward, terminated, truncated, info


def make_env(progress_reward: float, collision_reward: float, seed: int):
    def thunk():
        env = gym.make(ENV_ID, **CROWD, reward="crowdnav", progress_reward=progress_reward)
        env = CollisionReward(RobotCentric(env), collision_reward)
        env.reset(seed=seed)
        return env

    return thunk


def demonstrations(
    episodes: int, seed: int, args: argparse.Namespace
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ORCA demonstrations in the goal frame: ``(observations, goal-frame actions, returns)``.

    The demonstrator is the ORCA robot (``socnav_agents.baselines.ORCAPolicy``, with CrowdNav's
    0.15 m safety space for imitation) on the training crowds; the returns are the discounted
    training rewards (shaping and collision reward included), the critic's first targets.
    """
    from socnav_agents.baselines import ORCAPolicy
    from socnav_agents.ppo.frame import goal_bearing, robot_centric, to_goal_action

    env = make_env(args.progress_reward, args.collision_reward, seed)()
    base = env.unwrapped
    expert = ORCAPolicy(env=base, safety_space_m=0.15)
    views, actions, returns = [], [], []
    for k in range(episodes):
        obs, _ = base.reset(seed=seed + k)
        rewards, done = [], False
        while not done:
            world, _ = expert.predict(obs)
            views.append(robot_centric(obs))
            actions.append(int(to_goal_action(np.asarray(world), goal_bearing(obs))))
            obs, reward, terminated, truncated, info = base.step(world)
            rewards.append(training_reward(reward, info, args.collision_reward))
            done = terminated or truncated
        g, episode_returns = 0.0, []
        for r in reversed(rewards):
            g = r + args.gamma * g
            episode_returns.append(g)
        returns.extend(reversed(episode_returns))
    return np.array(views), np.array(actions), np.array(returns, dtype=np.float32)


def imitate(model: PPO, episodes: int, epochs: int, args: argparse.Namespace) -> dict:
    """Behaviour cloning of the actor (cross-entropy) and regression of the critic on the
    demonstrations' returns, before PPO starts (the warm start; 0 episodes: none)."""
    t0 = time.time()
    obs, actions, returns = demonstrations(episodes, args.seed * 1000 + 500_000, args)
    policy = model.policy
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    x, a, g = torch.from_numpy(obs), torch.from_numpy(actions), torch.from_numpy(returns)
    generator = torch.Generator().manual_seed(args.seed)
    policy.set_training_mode(True)
    for _ in range(epochs):
        for idx in torch.randperm(len(x), generator=generator).split(256):
            values, log_prob, _ = policy.evaluate_actions(x[idx], a[idx])
            loss = -log_prob.mean() + 0.5 * ((values.flatten() - g[idx]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    policy.set_training_mode(False)
    with torch.no_grad():
        chosen = policy.get_distribution(x).distribution.probs.argmax(dim=1)
    agreement = float((chosen == a).float().mean())
    print(f"[imitation] {len(x)} samples, agreement {agreement:.2f}, {time.time() - t0:.0f} s")
    return {"samples": len(x), "agreement": round(agreement, 3), "wall_s": round(time.time() - t0)}


def validate(model: PPO, episodes: int) -> dict[str, float]:
    """Success, collision, timeout and mean success time of the deterministic policy on
    ``episodes`` validation seeds (the benchmark's reward and metrics, no shaping)."""
    env = RobotCentric(gym.make(ENV_ID, **CROWD))
    outcomes = []
    for k in range(episodes):
        obs, _ = env.reset(seed=VALIDATION_SEED + k)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        outcomes.append(info["metrics"])
    times = [m["time_s"] for m in outcomes if m["success"]]
    return {
        "success": float(np.mean([m["success"] for m in outcomes])),
        "collision": float(np.mean([m["collision"] for m in outcomes])),
        "timeout": float(np.mean([m["timeout"] for m in outcomes])),
        "time_s": float(np.mean(times)) if times else float("nan"),
    }


class CurveCallback(BaseCallback):
    """Every ``eval_freq`` env steps: validation metrics -> the curve, logger ``eval/``, and a
    copy of the best weights (highest success − collision, then lowest time)."""

    def __init__(self, eval_freq: int, episodes: int, t0: float, max_wall_s: float) -> None:
        super().__init__()
        self.eval_freq, self.episodes = eval_freq, episodes
        self.t0, self.max_wall_s = t0, max_wall_s
        self.curve: list[dict] = []
        self.best_key = None
        self.best: dict | None = None
        self.best_state = None
        self.stop = False
        self._next = eval_freq
        self._previous = {
            sig: signal.signal(sig, self._request_stop) for sig in (signal.SIGTERM, signal.SIGINT)
        }

    def restore_signals(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _request_stop(self, *_) -> None:
        self.stop = True  # finish this step, evaluate, export

    def evaluate(self) -> None:
        m = validate(self.model, self.episodes)
        m.update(timesteps=self.num_timesteps, wall_s=round(time.time() - self.t0, 1))
        self.curve.append(m)
        for key in ("success", "collision", "timeout", "time_s"):
            self.logger.record(f"eval/{key}", m[key])
        time_key = -m["time_s"] if np.isfinite(m["time_s"]) else -np.inf
        key = (round(m["success"] - m["collision"], 3), time_key)
        if self.best_key is None or key > self.best_key:
            self.best_key, self.best = key, m
            self.best_state = {k: v.clone() for k, v in self.model.policy.state_dict().items()}
        print(
            f"[eval] t={m['wall_s']:.0f}s steps={self.num_timesteps} success={m['success']:.2f} "
            f"collision={m['collision']:.2f} timeout={m['timeout']:.2f} time={m['time_s']:.2f}",
            flush=True,
        )

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.evaluate()
        out_of_time = time.time() - self.t0 > self.max_wall_s
        return not (self.stop or out_of_time)


def plot_curve(curve: list[dict], path: Path, title: str) -> None:
    """Validation success and collision against env steps, as a PNG (written atomically)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from socnav_envs.files import atomic_write_bytes

    steps = [c["timesteps"] / 1e6 for c in curve]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, [c["success"] for c in curve], "o-", label="success")
    ax.plot(steps, [c["collision"] for c in curve], "s-", label="collision")
    ax.set_xlabel("env steps (millions)")
    ax.set_ylabel("rate (validation episodes)")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="output stem (.safetensors + .json)")
    p.add_argument("--timesteps", type=int, default=900_000)
    p.add_argument("--max-wall-s", type=float, default=1200.0, help="stop training after this")
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--progress-reward", type=float, default=0.5, help="env shaping per metre")
    p.add_argument(
        "--collision-reward", type=float, default=-10.0, help="a collision's reward in training"
    )
    p.add_argument("--learning-rate", type=float, default=1e-4)
    p.add_argument("--ent-coef", type=float, default=0.003)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--hidden", type=int, default=64, help="per-human MLP width")
    p.add_argument("--nearest", type=int, default=3, help="closest humans given raw (0: none)")
    p.add_argument(
        "--imitation-episodes", type=int, default=1000, help="ORCA demonstrations (0: none)"
    )
    p.add_argument("--imitation-epochs", type=int, default=10)
    p.add_argument("--eval-freq", type=int, default=100_000, help="env steps between validations")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--log", type=Path, help="write the learning curve (JSON) here")
    p.add_argument("--plot", type=Path, help="write the learning curve (PNG) here")
    args = p.parse_args(argv)
    if args.imitation_episodes < 0 or args.imitation_epochs < 1:
        p.error("--imitation-episodes must be >= 0 and --imitation-epochs >= 1")
    for name in ("timesteps", "n_envs", "eval_freq", "eval_episodes", "hidden"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}={getattr(args, name)} must be >= 1")
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    # Training envs: one process (DummyVecEnv); env k is seeded seed * 1000 + k.
    envs = [
        make_env(args.progress_reward, args.collision_reward, args.seed * 1000 + k)
        for k in range(args.n_envs)
    ]
    venv = VecMonitor(DummyVecEnv(envs), info_keywords=("is_success",))

    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=256,
        batch_size=512,
        n_epochs=5,
        gamma=args.gamma,
        gae_lambda=0.95,
        learning_rate=args.learning_rate,
        ent_coef=args.ent_coef,
        policy_kwargs={
            "features_extractor_class": DeepSetExtractor,
            "features_extractor_kwargs": {"hidden": args.hidden, "nearest": args.nearest},
            "net_arch": [128, 128],
        },
        seed=args.seed,
        device="cpu",
        verbose=0,
    )

    t0 = time.time()
    imitation = None
    if args.imitation_episodes:
        imitation = imitate(model, args.imitation_episodes, args.imitation_epochs, args)
    callback = CurveCallback(args.eval_freq, args.eval_episodes, t0, args.max_wall_s)
    try:
        model.learn(args.timesteps, callback=callback)
    finally:
        callback.restore_signals()
    train_s = time.time() - t0
    callback.evaluate()  # the final weights too
    model.policy.load_state_dict(callback.best_state)
    record = {
        "command": "python examples/train_ppo.py " + shlex.join(argv or sys.argv[1:]),
        "seed": args.seed,
        "timesteps": model.num_timesteps,
        "train_wall_s": round(train_s, 1),
        "imitation": imitation,
        "best_validation": callback.best,
        "validation": f"{args.eval_episodes} episodes, seeds {VALIDATION_SEED}+",
    }
    out = save_ppo(model, args.out, record)
    print(f"saved {out} ({model.num_timesteps} steps, {train_s:.0f} s of training)")
    if args.log:
        text = json.dumps({**record, "curve": callback.curve}, indent=2) + "\n"
        atomic_write_text(args.log, text)
        print(f"wrote {args.log}")
    if args.plot:
        title = f"PPO on CircleCrossing-v0, 5-10 humans ({train_s / 60:.0f} min of training)"
        plot_curve(callback.curve, args.plot, title)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
