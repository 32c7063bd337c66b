"""Which behaviour does each reward prefer? Discounted returns of policies' episodes, per reward.

    python examples/sarl_returns.py                              # goal-seeking vs bundled SARL
    python examples/sarl_returns.py --stems /tmp/a/sarl /tmp/b/sarl --episodes 100

Runs each policy on CircleCrossing-v0 (5 ORCA humans, robot visible; validation seeds
1 000 000+, not the test's) once per reward type and reports the mean discounted return
Σ_t γ^(t·Δt·v_pref)·R_t (the quantity SARL's value estimates, γ = 0.9), its discomfort part,
success and time. The rewards only score the episodes: every policy acts the same under each
(SARL's lookahead keeps its stored reward). The policy with the higher return is the one a
perfect SARL learner would converge to under that reward: this is how the cause of the old SARL's
detours was found (docs/records/sarl_training.md).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_agents.baselines import GoalSeekingPolicy
from socnav_agents.common.evaluation import env_for_lookahead
from socnav_agents.sarl.pretrained import load_sarl
from socnav_envs.rewards import REWARDS

VALIDATION_SEED = 1_000_000


def episode_returns(policy, env, n_episodes: int, seed: int, gamma: float) -> dict[str, float]:
    """Mean discounted return, its discomfort part, success and time over seeded episodes."""
    cfg = env.unwrapped.config
    step_discount = gamma ** (cfg.world.time_step_s * cfg.world.robot_v_pref_mps)
    rows = []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=seed + k)
        done, g, ret, disc = False, 1.0, 0.0, 0.0
        while not done:
            action, _ = policy.predict(obs, deterministic=True, **env_for_lookahead(policy, env))
            obs, r, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            ret += g * r
            disc += g * info["rewards"]["discomfort"]
            g *= step_discount
        rows.append((ret, disc, info["metrics"]["success"], info["metrics"]["time_s"]))
    a = np.array(rows, dtype=float)
    return {
        "return": float(a[:, 0].mean()),
        "discomfort": float(a[:, 1].mean()),
        "success": float(a[:, 2].mean()),
        "time_s": float(a[a[:, 2] > 0, 3].mean()) if a[:, 2].any() else float("nan"),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--stems", nargs="*", default=[None], help="SARL weight stems (default: bundled)"
    )
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=VALIDATION_SEED)
    p.add_argument("--gamma", type=float, default=0.9)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    print("| reward | policy | discounted return | of which discomfort | success | time (s) |")
    print("|---|---|---|---|---|---|")
    for reward in REWARDS:
        env = gym.make(
            "CircleCrossing-v0",
            num_humans=5,
            human_policy="orca",
            robot_visible=True,
            reward=reward,
        )
        policies = {"goal-seeking": GoalSeekingPolicy(env)}
        for stem in args.stems:
            policies[f"SARL {stem or '(bundled)'}"] = load_sarl(stem)
        for name, policy in policies.items():
            m = episode_returns(policy, env, args.episodes, args.seed, args.gamma)
            print(
                f"| {reward} | {name} | {m['return']:.3f} | {m['discomfort']:.3f} | "
                f"{m['success']:.2f} | {m['time_s']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
