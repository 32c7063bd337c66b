"""Train an SB3 PPO policy on the flat observation: the benchmark's "third-party" entry.

A plain ``MlpPolicy`` on ``observation="flat"`` (9 + 6 x 10 numbers: robot, humans, mask), the
paper's discrete action space, 5-10 humans that are half ORCA and half social force, circle
crossing. Nothing socnav-specific beyond the env: this is what a user with their own
Stable-Baselines3 agent would do. Then benchmark it against SOCSARL-OL:

    python examples/train_ppo_flat.py --timesteps 300000 --out results/ppo_flat.zip
    socnav-bench --policies ppo=sb3:PPO:results/ppo_flat.zip socsarl-ol sarl orca --quick

The reward is CrowdNav's (``reward="crowdnav"``: +1 at the goal, -0.25 on collision, a small
discomfort penalty), denser than the paper's for an agent without imitation learning, plus the
env's potential-based progress term (``progress_reward``, ``--progress-reward``, default 1;
without it PPO learned to wait for the time limit: no goal in 200 k steps). The benchmark
measures the env's metrics, not the reward, so the choice does not favour anybody.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import socnav_envs  # noqa: F401  (registers the ids)

ENV_ID = "socnav_envs:CircleCrossing-v0"
ENV_KWARGS = {
    "num_humans": (5, 10),  # the benchmark's maximum: the flat size must match (9 + 6 x 10)
    "human_policy": {"orca": 0.5, "social_force": 0.5},
    "observation": "flat",
    "reward": "crowdnav",
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--timesteps", type=int, default=300_000)
    p.add_argument("--n-envs", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--subproc", action="store_true", help="one process per env")
    p.add_argument("--out", default="results/ppo_flat.zip")
    p.add_argument(
        "--progress-reward", type=float, default=1.0, help="the env's shaping coefficient (0: off)"
    )
    args = p.parse_args()

    torch.set_num_threads(1)
    venv = make_vec_env(
        ENV_ID,
        n_envs=args.n_envs,
        seed=args.seed,
        env_kwargs={**ENV_KWARGS, "progress_reward": args.progress_reward},
        vec_env_cls=SubprocVecEnv if args.subproc else None,
    )
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=512,
        batch_size=256,
        n_epochs=10,
        gamma=0.99,
        gae_lambda=0.95,
        learning_rate=3e-4,
        ent_coef=0.01,
        policy_kwargs={"net_arch": [256, 256]},
        seed=args.seed,
        device="cpu",
        verbose=1,
    )
    t0 = time.perf_counter()
    try:
        import rich  # noqa: F401  (SB3's progress bar needs tqdm and rich)

        bar = True
    except ImportError:
        bar = False
    model.learn(args.timesteps, progress_bar=bar)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    print(f"saved {out} after {args.timesteps} steps in {time.perf_counter() - t0:.0f} s")
    print(f"benchmark it:  socnav-bench --policies ppo=sb3:PPO:{out} socsarl-ol orca --quick")


if __name__ == "__main__":
    main()
