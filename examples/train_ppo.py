"""Train the PPO baseline (SB3 PPO, robot-centric view, deep set over humans) and export it.

    python examples/train_ppo.py --out results/ppo/ppo --log results/ppo/curve.json \
        --plot results/ppo/curve.png

Reads top to bottom, CleanRL-style: the settings, the training envs (the native vector env
through its SB3 adapter, :func:`socnav_envs.sb3.make_vec_env`, seen robot-centric with the
training reward), the warm start (behaviour cloning of the ORCA robot, then DAgger rounds), PPO
with an evaluation callback that records the learning curve (validation success and collision
against env steps, wall and CPU time), keeps the best weights and stops once the target is met,
and the export (pickle-free safetensors + JSON, loaded by ``load_pretrained("ppo")`` and the
benchmark's ``-p ppo``).

Design (docs/ppo.md): the observation and the actions are in the robot's goal frame
(:mod:`socnav_agents.ppo.frame`), a permutation-invariant deep set pools the humans and the 3
nearest are also given raw (:class:`socnav_agents.ppo.DeepSetExtractor`); the reward is the
env's CrowdNav reward plus its potential-based progress term (``progress_reward``, 0.5 per
metre), and a collision costs ``--collision-reward`` (-10) instead of -0.25 in training.
Before PPO the actor clones the ORCA robot (``--expert-safety-m`` of safety space) on
``--imitation-episodes`` episodes, then ``--dagger-rounds`` times drives the envs itself for
``--dagger-episodes`` episodes, the ORCA robot labelling every state it visits (DAgger), and is
refit on all labels; the critic regresses the discounted training returns of those episodes.
Training crowds are 5-10 humans, half ORCA and half social force, the benchmark's two
single-goal settings in one policy. Validation uses seeds 2 000 000+ (the benchmark's are
100 000+, the demonstrations' 500 000+, DAgger's 600 000+), so nothing is tuned on the
benchmark's episodes.
"""

from __future__ import annotations

import argparse
import json
import resource
import shlex
import signal
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecMonitor

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_agents.ppo import DeepSetExtractor, RobotCentric
from socnav_agents.ppo.frame import (
    goal_bearing,
    observation_size,
    robot_centric,
    to_goal_action,
    to_world_action,
)
from socnav_agents.ppo.policy import save_ppo
from socnav_envs.files import atomic_write_text
from socnav_envs.observations import OBS_BOUND
from socnav_envs.sb3 import make_vec_env

ENV_ID = "socnav_envs:CircleCrossing-v0"
CROWD = {"num_humans": (5, 10), "human_policy": {"orca": 0.5, "social_force": 0.5}}
VALIDATION_SEED = 2_000_000
DEMONSTRATION_SEED = 500_000
DAGGER_SEED = 600_000
#: Rows per forward when a fit scores its agreement (less memory traffic than all at once).
AGREEMENT_CHUNK = 4096


def cpu_s() -> float:
    """CPU time of this process so far (user + system, s): comparable across machine loads."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def env_kwargs(progress_reward: float) -> dict:
    """The training env's arguments: the crowd, CrowdNav's reward and the progress term.

    The human ORCA model runs on its Numba backend, bit-identical to ``pyrvo`` (the same
    episodes, fewer Python calls per step)."""
    return {
        **CROWD,
        "reward": "crowdnav",
        "progress_reward": progress_reward,
        "orca": {"backend": "numba"},
    }


def training_reward(reward, collision, collision_term, collision_reward: float):
    """The env's reward with a collision step's term (``info["rewards"]["collision"]``)
    replaced by ``collision_reward``; scalars or arrays (one entry per world)."""
    return np.where(collision, reward - collision_term + collision_reward, reward)


class CollisionReward(gym.Wrapper):
    """Training-side shaping of one env, from its own reward terms: a collision step earns
    ``collision_reward`` instead of the env's collision term (-0.25), so that a crash costs more
    than the progress it saved. Metrics and validation are untouched. (The reference for
    :class:`TrainingView`, which does the same on the vector env.)"""

    def __init__(self, env: gym.Env, collision_reward: float) -> None:
        super().__init__(env)
        self.collision_reward = collision_reward

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        term = info["rewards"]["collision"]
        reward = float(training_reward(reward, info["collision"], term, self.collision_reward))
        return obs, reward, terminated, truncated, info


class TrainingView(VecEnvWrapper):
    """The native vector env as PPO trains on it: :class:`~socnav_agents.ppo.RobotCentric`
    and :class:`CollisionReward` for every world at once.

    Observations are :func:`robot_centric` views (the terminal observation in
    ``info["terminal_observation"]`` too, for SB3's bootstrap on time-outs), actions are
    goal-frame indices turned into each world's action with the bearing of its current
    observation, and a collision step's reward is ``collision_reward`` instead of the env's
    collision term (``collision_reward=None``: the env's reward unchanged).

    Args:
        venv: a :class:`socnav_envs.sb3.SocNavSB3VecEnv` of holonomic ``Discrete(80)`` worlds.
        collision_reward: a collision step's training reward, or ``None``.
    """

    def __init__(self, venv: VecEnv, collision_reward: float | None) -> None:
        action_space = venv.action_space
        if not isinstance(action_space, spaces.Discrete) or action_space.n != 80:
            raise ValueError(f"TrainingView needs Discrete(80) actions, got {action_space}")
        slots = int(venv.get_attr("num_slots", [0])[0])
        size = observation_size(slots)
        obs_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (size,), np.float32)
        super().__init__(venv, observation_space=obs_space, action_space=spaces.Discrete(80))
        self.collision_reward = collision_reward
        self._bearing = np.zeros(venv.num_envs)

    def _view(self, obs) -> np.ndarray:
        self._bearing = goal_bearing(obs)
        return robot_centric(obs)

    def reset(self) -> np.ndarray:
        return self._view(self.venv.reset())

    def step_async(self, actions: np.ndarray) -> None:
        goal = np.asarray(actions).reshape(self.num_envs).astype(np.int64)
        self.venv.step_async(to_world_action(goal, self._bearing))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        if self.collision_reward is not None:
            hit = np.array([info["collision"] for info in infos])
            term = np.array([info["rewards"]["collision"] for info in infos])
            rewards = training_reward(rewards, hit, term, self.collision_reward)
            rewards = rewards.astype(np.float32)
        for i in np.flatnonzero(dones).tolist():
            infos[i]["terminal_observation"] = robot_centric(infos[i]["terminal_observation"])
        return self._view(obs), rewards, dones, infos


def make_training_env(args: argparse.Namespace, n_envs: int, seed: int) -> VecMonitor:
    """``n_envs`` training worlds (world k seeded ``seed + k``) as PPO sees them.

    ``--vec-env native`` (default): the native vector env through the SB3 adapter and
    :class:`TrainingView`; ``dummy``: SB3's ``DummyVecEnv`` of single envs with the same
    wrappers' single-env forms (the reference: the same episodes, one world at a time)."""
    if args.vec_env == "native":
        raw = make_vec_env(ENV_ID, n_envs, seed=seed, **env_kwargs(args.progress_reward))
        venv = TrainingView(raw, args.collision_reward)
    else:

        def thunk(k: int):
            def make():
                env = gym.make(ENV_ID, **env_kwargs(args.progress_reward))
                return CollisionReward(RobotCentric(env), args.collision_reward)

            return make

        venv = DummyVecEnv([thunk(k) for k in range(n_envs)])
        venv.seed(seed)
    return VecMonitor(venv, info_keywords=("is_success",))


def collect(
    args: argparse.Namespace, episodes: int, seed: int, model: PPO | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``episodes`` episodes on the vector env, every state labelled by the ORCA robot:
    ``(robot-centric views, the expert's goal-frame actions, discounted training returns)``.

    The worlds (``--n-envs`` of them, world k seeded ``seed + k``) are driven by the expert
    (``model=None``: demonstrations) or by the model's stochastic policy, as PPO then acts (a
    DAgger round); the returns are those of the policy that drove (the training reward, shaping
    and collision reward included): the critic's targets. Episodes are kept in the order they
    end (ties by world index) and unfinished ones dropped, so the same seed gives the same
    samples.
    """
    from socnav_agents.baselines import ORCAPolicy

    # The expert reads the env's own observations: step the adapter and view them here. It
    # takes the env's ORCA config (the Numba backend): each step labels all worlds in one
    # compiled call, the same labels as a pyrvo simulator per world.
    raw = make_vec_env(ENV_ID, args.n_envs, seed=seed, **env_kwargs(args.progress_reward))
    expert = ORCAPolicy(env=raw, safety_space_m=args.expert_safety_m)
    obs = raw.reset()
    n = raw.num_envs
    views, labels, rewards = ([[] for _ in range(n)] for _ in range(3))
    done_episodes: list[tuple[list, list, list]] = []
    while len(done_episodes) < episodes:
        view, bearing = robot_centric(obs), goal_bearing(obs)
        world_expert = np.asarray(expert.predict(obs)[0], dtype=np.int64)
        goal_expert = to_goal_action(world_expert, bearing)
        if model is None:
            world = world_expert
        else:
            goal, _ = model.predict(view, deterministic=False)
            world = to_world_action(np.asarray(goal, dtype=np.int64), bearing)
        obs, reward, dones, infos = raw.step(world)
        hit = np.array([info["collision"] for info in infos])
        term = np.array([info["rewards"]["collision"] for info in infos])
        reward = training_reward(reward.astype(np.float64), hit, term, args.collision_reward)
        for i in range(n):
            views[i].append(view[i])
            labels[i].append(int(goal_expert[i]))
            rewards[i].append(float(reward[i]))
        for i in np.flatnonzero(dones).tolist():
            done_episodes.append((views[i], labels[i], rewards[i]))
            views[i], labels[i], rewards[i] = [], [], []
    raw.close()
    obs_out, act_out, ret_out = [], [], []
    for ep_views, ep_labels, ep_rewards in done_episodes[:episodes]:
        g, returns = 0.0, []
        for r in reversed(ep_rewards):
            g = r + args.gamma * g
            returns.append(g)
        obs_out.extend(ep_views)
        act_out.extend(ep_labels)
        ret_out.extend(reversed(returns))
    return (
        np.asarray(obs_out, dtype=np.float32),
        np.asarray(act_out, dtype=np.int64),
        np.asarray(ret_out, dtype=np.float32),
    )


def fit(model: PPO, data: tuple, epochs: int, seed: int) -> float:
    """Behaviour cloning of the actor (cross-entropy on the expert's labels) and regression of
    the critic on the returns, ``epochs`` passes in minibatches of 256; returns the share of
    samples whose most likely action is the expert's. (Adam's multi-tensor form: one call for
    all tensors, the same arithmetic as its per-tensor loop, bit for bit.)"""
    obs, actions, returns = data
    policy = model.policy
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3, foreach=True)
    x, a, g = torch.from_numpy(obs), torch.from_numpy(actions), torch.from_numpy(returns)
    generator = torch.Generator().manual_seed(seed)
    policy.set_training_mode(True)
    for _ in range(epochs):
        for idx in torch.randperm(len(x), generator=generator).split(256):
            values, log_prob, _ = policy.evaluate_actions(x[idx], a[idx])
            loss = -log_prob.mean() + 0.5 * ((values.flatten() - g[idx]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    policy.set_training_mode(False)
    # The agreement in chunks of rows (less memory traffic than one forward of all samples).
    # The chunks start at multiples of AGREEMENT_CHUNK and the short tail joins the last full
    # chunk, so every row sits where it sat in the one batch modulo the GEMM kernels' row
    # blocks, and no chunk is small (MKL's results per row depend on both): the same logits.
    cuts = list(range(AGREEMENT_CHUNK, len(x), AGREEMENT_CHUNK))
    if cuts and len(x) % AGREEMENT_CHUNK:
        cuts.pop()
    with torch.inference_mode():
        probs = (policy.get_distribution(c).distribution.probs for c in x.tensor_split(cuts))
        chosen = torch.cat([p.argmax(dim=1) for p in probs])
    return float((chosen == a).float().mean())


def imitate(model: PPO, args: argparse.Namespace) -> dict:
    """The warm start: clone the ORCA robot on ``--imitation-episodes`` demonstrations, then
    ``--dagger-rounds`` DAgger rounds (the policy drives, the expert labels, refit on all the
    labels so far); 0 episodes: none."""
    t0, c0 = time.time(), cpu_s()
    seed = DEMONSTRATION_SEED + 1000 * args.seed
    data = collect(args, args.imitation_episodes, seed)
    agreement = fit(model, data, args.imitation_epochs, args.seed)
    rounds = [{"samples": len(data[0]), "agreement": round(agreement, 3)}]
    print(f"[imitation] {len(data[0])} samples, agreement {agreement:.2f}", flush=True)
    for r in range(args.dagger_rounds):
        seed = DAGGER_SEED + 10_000 * args.seed + 1000 * r
        new = collect(args, args.dagger_episodes, seed, model)
        data = tuple(np.concatenate([old, more]) for old, more in zip(data, new))
        agreement = fit(model, data, args.dagger_epochs, args.seed + 1 + r)
        rounds.append({"samples": len(data[0]), "agreement": round(agreement, 3)})
        print(f"[dagger {r + 1}] {len(data[0])} samples, agreement {agreement:.2f}", flush=True)
    wall, cpu = time.time() - t0, cpu_s() - c0
    print(f"[imitation] done in {wall:.0f} s wall, {cpu:.0f} s CPU", flush=True)
    return {"rounds": rounds, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1)}


def validate(model: PPO, episodes: int, batch: int = 50) -> dict[str, float]:
    """Success, collision, timeout and mean success time of the deterministic policy on the
    validation seeds ``VALIDATION_SEED + k``, k < ``episodes`` (the benchmark's reward and
    metrics, no shaping), ``batch`` episodes at a time: env j of a batch starting at k0 plays
    seed ``VALIDATION_SEED + k0 + j`` once, as ``env.reset(seed=...)``.

    Only the envs whose episode runs are stepped (a vector env steps the ended ones on: half
    of its world-steps here), but the views and the policy see the whole batch at every step,
    stacked as a vector env stacks it (an ended episode's row keeps its last observation, its
    action unused): every row is computed in a batch of the same shape as before, so the
    episodes and the actions are the vector env's."""
    outcomes: list[dict] = []
    for k0 in range(0, episodes, batch):
        n = min(batch, episodes - k0)
        envs = [gym.make(ENV_ID, **CROWD) for _ in range(n)]
        rows = [env.reset(seed=VALIDATION_SEED + k0 + j)[0] for j, env in enumerate(envs)]
        metrics: list[dict | None] = [None] * n
        running = list(range(n))
        while running:
            obs = {key: np.stack([row[key] for row in rows]) for key in rows[0]}
            goal, _ = model.predict(robot_centric(obs), deterministic=True)
            world = to_world_action(np.asarray(goal, dtype=np.int64), goal_bearing(obs))
            for j in running:
                rows[j], _, terminated, truncated, info = envs[j].step(int(world[j]))
                if terminated or truncated:
                    metrics[j] = info["metrics"]
            running = [j for j in running if metrics[j] is None]
        for env in envs:
            env.close()
        outcomes.extend(metrics)
    return summarize(outcomes)


def summarize(outcomes: list[dict]) -> dict[str, float]:
    """Success, collision and timeout rates of episode metrics, and the mean time of the
    successful ones (NaN if none succeeded)."""
    times = [m["time_s"] for m in outcomes if m["success"]]
    return {
        "success": float(np.mean([m["success"] for m in outcomes])),
        "collision": float(np.mean([m["collision"] for m in outcomes])),
        "timeout": float(np.mean([m["timeout"] for m in outcomes])),
        "time_s": float(np.mean(times)) if times else float("nan"),
    }


class CurveCallback(BaseCallback):
    """Every ``eval_freq`` env steps: validation metrics -> the curve, logger ``eval/``, and a
    copy of the best weights (highest success − collision, then lowest time); training stops
    once a validation reaches ``target`` success, after ``max_wall_s`` or on SIGTERM/SIGINT."""

    def __init__(
        self,
        eval_freq: int,
        episodes: int,
        t0: float,
        c0: float,
        max_wall_s: float,
        target: float,
        max_cpu_s: float = float("inf"),
    ) -> None:
        super().__init__()
        self.eval_freq, self.episodes = eval_freq, episodes
        self.t0, self.c0, self.max_wall_s, self.target = t0, c0, max_wall_s, target
        self.max_cpu_s = max_cpu_s
        self.curve: list[dict] = []
        self.best_key = None
        self.best: dict | None = None
        self.best_state = None
        self.stop = False
        self.reached = False
        self._next = eval_freq
        self._previous = {
            sig: signal.signal(sig, self._request_stop) for sig in (signal.SIGTERM, signal.SIGINT)
        }

    def restore_signals(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _request_stop(self, *_) -> None:
        self.stop = True  # finish this step, evaluate, export

    def evaluate(self, model: PPO | None = None) -> dict:
        model = model or self.model
        m = validate(model, self.episodes)
        m.update(
            timesteps=model.num_timesteps,
            wall_s=round(time.time() - self.t0, 1),
            cpu_s=round(cpu_s() - self.c0, 1),
        )
        self.curve.append(m)
        if getattr(self, "model", None) is not None:  # the logger exists once learn() started
            for key in ("success", "collision", "timeout", "time_s"):
                self.logger.record(f"eval/{key}", m[key])
        time_key = -m["time_s"] if np.isfinite(m["time_s"]) else -np.inf
        key = (round(m["success"] - m["collision"], 3), time_key)
        if self.best_key is None or key > self.best_key:
            self.best_key, self.best = key, m
            self.best_state = {k: v.clone() for k, v in model.policy.state_dict().items()}
        self.reached = self.reached or m["success"] >= self.target
        print(
            f"[eval] wall={m['wall_s']:.0f}s cpu={m['cpu_s']:.0f}s steps={model.num_timesteps} "
            f"success={m['success']:.2f} collision={m['collision']:.2f} "
            f"timeout={m['timeout']:.2f} time={m['time_s']:.2f}",
            flush=True,
        )
        return m

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.evaluate()
        out_of_time = time.time() - self.t0 > self.max_wall_s or cpu_s() - self.c0 > self.max_cpu_s
        return not (self.stop or out_of_time or self.reached)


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


def build_model(venv: VecEnv, args: argparse.Namespace) -> PPO:
    """SB3 PPO on the deep set, with a learning rate decaying linearly to 0 over
    ``--timesteps`` (``--lr-schedule constant``: fixed). The optimizer is SB3's (Adam, eps
    1e-5) in its multi-tensor form (the same updates bit for bit, fewer calls)."""
    lr = args.learning_rate
    schedule = (lambda progress: lr * progress) if args.lr_schedule == "linear" else lr
    return PPO(
        "MlpPolicy",
        venv,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=0.95,
        clip_range=args.clip_range,
        learning_rate=schedule,
        ent_coef=args.ent_coef,
        policy_kwargs={
            "features_extractor_class": DeepSetExtractor,
            "features_extractor_kwargs": {"hidden": args.hidden, "nearest": args.nearest},
            "net_arch": [128, 128],
            "optimizer_kwargs": {"eps": 1e-5, "foreach": True},
        },
        seed=args.seed,
        device="cpu",
        verbose=0,
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="output stem (.safetensors + .json)")
    p.add_argument("--timesteps", type=int, default=600_000, help="PPO env steps at most")
    p.add_argument("--max-wall-s", type=float, default=1200.0, help="stop training after this")
    p.add_argument(
        "--max-cpu-s",
        type=float,
        default=float("inf"),
        help="stop after this much CPU time (comparable on a busy machine)",
    )
    p.add_argument("--target-success", type=float, default=0.96, help="stop once validated")
    p.add_argument("--vec-env", choices=("native", "dummy"), default="native")
    p.add_argument("--n-envs", type=int, default=32)
    p.add_argument("--n-steps", type=int, default=128, help="rollout steps per env")
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--n-epochs", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--progress-reward", type=float, default=0.5, help="env shaping per metre")
    p.add_argument(
        "--collision-reward", type=float, default=-10.0, help="a collision's reward in training"
    )
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--lr-schedule", choices=("linear", "constant"), default="linear")
    p.add_argument("--clip-range", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.003)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--hidden", type=int, default=64, help="per-human MLP width")
    p.add_argument("--nearest", type=int, default=3, help="closest humans given raw (0: none)")
    p.add_argument(
        "--imitation-episodes", type=int, default=1000, help="ORCA demonstrations (0: none)"
    )
    p.add_argument("--imitation-epochs", type=int, default=10)
    p.add_argument("--expert-safety-m", type=float, default=0.3, help="ORCA robot's safety space")
    p.add_argument("--dagger-rounds", type=int, default=4, help="DAgger rounds after cloning")
    p.add_argument("--dagger-episodes", type=int, default=250, help="episodes per DAgger round")
    p.add_argument("--dagger-epochs", type=int, default=5, help="refit passes per DAgger round")
    p.add_argument("--eval-freq", type=int, default=50_000, help="env steps between validations")
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--log", type=Path, help="write the learning curve (JSON) here")
    p.add_argument("--plot", type=Path, help="write the learning curve (PNG) here")
    args = p.parse_args(argv)
    for name in ("imitation_episodes", "dagger_rounds", "dagger_episodes"):
        if getattr(args, name) < 0:
            p.error(f"--{name.replace('_', '-')}={getattr(args, name)} must be >= 0")
    if args.dagger_rounds and not args.imitation_episodes:
        p.error("--dagger-rounds needs --imitation-episodes >= 1 (DAgger refines a clone)")
    for name in (
        "timesteps",
        "n_envs",
        "n_steps",
        "batch_size",
        "n_epochs",
        "eval_freq",
        "eval_episodes",
        "hidden",
        "imitation_epochs",
        "dagger_epochs",
    ):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}={getattr(args, name)} must be >= 1")
    for name in ("learning_rate", "clip_range", "max_wall_s", "max_cpu_s"):
        if not getattr(args, name) > 0:
            p.error(f"--{name.replace('_', '-')}={getattr(args, name)} must be > 0")
    if not 0 < args.target_success <= 1:
        p.error(f"--target-success={args.target_success} must be in (0, 1]")
    if args.expert_safety_m < 0:
        p.error(f"--expert-safety-m={args.expert_safety_m} must be >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    # Training envs: one process; world k is seeded seed * 1000 + k.
    venv = make_training_env(args, args.n_envs, args.seed * 1000)
    model = build_model(venv, args)

    t0, c0 = time.time(), cpu_s()
    imitation = None
    callback = CurveCallback(
        args.eval_freq,
        args.eval_episodes,
        t0,
        c0,
        args.max_wall_s,
        args.target_success,
        args.max_cpu_s,
    )
    try:
        if args.imitation_episodes:
            imitation = imitate(model, args)
            callback.evaluate(model)  # the warm start's own score: PPO's step 0
        if not callback.reached:
            model.learn(args.timesteps, callback=callback)
        if not callback.curve or callback.curve[-1]["timesteps"] != model.num_timesteps:
            callback.evaluate(model)  # the final weights too
    finally:
        callback.restore_signals()
    train_s, train_cpu_s = time.time() - t0, cpu_s() - c0
    model.policy.load_state_dict(callback.best_state)
    record = {
        "command": "python examples/train_ppo.py " + shlex.join(argv or sys.argv[1:]),
        "seed": args.seed,
        "timesteps": model.num_timesteps,
        "train_wall_s": round(train_s, 1),
        "train_cpu_s": round(train_cpu_s, 1),
        "target_reached": callback.reached,
        "imitation": imitation,
        "best_validation": callback.best,
        "final_validation": callback.curve[-1],
        "validation": f"{args.eval_episodes} episodes, seeds {VALIDATION_SEED}+",
    }
    out = save_ppo(model, args.out, record)
    print(
        f"saved {out} ({model.num_timesteps} PPO steps; training {train_s:.0f} s wall, "
        f"{train_cpu_s:.0f} s CPU; best validation success {callback.best['success']:.2f}, "
        f"final {callback.curve[-1]['success']:.2f})"
    )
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
