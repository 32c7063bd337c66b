"""SOCSARL-OL on a long multi-goal route among social-force humans; plot its adaptation.

    python examples/socsarl_long_route.py                      # bundled SARL + bundled S
    python examples/socsarl_long_route.py --sarl path/to/sarl  # another SARL checkpoint stem

Runs ``--episodes`` seeded episodes of ``LongMultiGoal-v0`` (``route="circle"``: 68 m, 12 goals;
humans driven by the social-force model walk back at their goals so the crowd persists) with
SOCSARL-OL: the bundled SARL value network plus the social module S, re-trained online whenever
its accuracy on freshly labelled human tracklets falls below 0.5. Prints every accuracy check
and retrain event and plots them over time (``docs/img/socsarl_adaptation.png``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

import socnav_envs  # noqa: F401,E402
from socnav_agents import load_pretrained  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sarl", default=None, help="SARL checkpoint stem (default: bundled)")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--humans", type=int, default=10)
    p.add_argument("--route", default="circle", choices=["circle", "center"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--carry-over", action="store_true", help="keep S's adaptation across episodes")
    p.add_argument("--out", type=Path, default=Path("docs/img/socsarl_adaptation.png"))
    args = p.parse_args()
    torch.set_num_threads(1)

    env = gym.make(
        "LongMultiGoal-v0",
        num_humans=args.humans,
        human_policy="social_force",
        route=args.route,
    )
    policy = load_pretrained("socsarl-ol", sarl_path=args.sarl, carry_over=args.carry_over)
    dt = policy.time_step_s
    offsets, ends = [], []
    elapsed_s = 0.0
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        policy.reset()
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True, env=env)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        m = info["metrics"]
        offsets.append(elapsed_s)
        elapsed_s += m["time_s"]
        ends.append(elapsed_s)
        print(
            f"episode {episode}: success={m['success']} collision={m['collision']} "
            f"goals {m['goals_reached']}/{m['num_goals']} time {m['time_s']:.1f} s"
        )

    for c in policy.adaptation_checks:
        print(
            f"  check  ep {c.episode} t={c.step * dt:6.1f} s  accuracy {c.accuracy:.2f} "
            f"on {c.num_checked} human tracklets{'  -> retrain' if c.retrained else ''}"
        )
    for e in policy.adaptation_events:
        print(
            f"  retrain ep {e.episode} t={e.time_s:6.1f} s  accuracy {e.accuracy_before:.2f} -> "
            f"{e.accuracy_after:.2f}, loss {e.loss_before:.3f} -> {e.loss_after:.3f}, "
            f"{e.data_size} tracklets ({e.num_robot_tracklets} robot), {e.duration_s * 1e3:.1f} ms"
        )
    print(
        f"{len(policy.adaptation_checks)} checks, {len(policy.adaptation_events)} retrains "
        f"over {args.episodes} episode(s)"
    )

    fig, ax = plt.subplots(figsize=(9, 3.6))
    checks = policy.adaptation_checks
    ax.plot(
        [offsets[c.episode] + c.step * dt for c in checks],
        [c.accuracy for c in checks],
        "o-",
        color="tab:blue",
        label="accuracy of S at each check",
    )
    for i, e in enumerate(policy.adaptation_events):
        t = offsets[e.episode] + e.time_s
        ax.axvline(t, color="tab:red", alpha=0.4, label="retrain" if i == 0 else None)
        ax.plot([t], [e.accuracy_after], "^", color="tab:red")
    for end in ends[:-1]:
        ax.axvline(end, color="grey", ls=":", lw=1)
    ax.axhline(0.5, color="black", ls="--", lw=1, label="retrain threshold 0.5")
    ax.set_xlabel("time over consecutive episodes (s); dotted lines: episode boundaries")
    ax.set_ylabel("binary accuracy")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(
        f"SOCSARL-OL on LongMultiGoal-v0 (route={args.route}, {args.humans} social-force humans)"
    )
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
