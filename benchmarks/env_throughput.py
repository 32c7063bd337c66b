"""Env throughput: steps/s of the Gymnasium envs against the bare ``pyrvo`` floor.

For 5, 10, 20 and 50 humans, ORCA and social-force crowds: a single ``CircleCrossing-v0`` (no
wrappers beyond ``gymnasium.make``'s), a 2-env async vector env, and, in the same run, a bare
loop that only steps one ``pyrvo`` simulator holding the same agents (the floor any ORCA env
pays). The robot takes seeded random actions; episodes reset when they end.

Usage::

    python benchmarks/env_throughput.py            # full table -> docs/benchmarks/env_throughput.md
    python benchmarks/env_throughput.py --quick    # fewer steps, prints only
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyrvo
from _table import machine_line, markdown_table, write_report

OUT = Path(__file__).resolve().parents[1] / "docs" / "benchmarks" / "env_throughput.md"


def crowd_kwargs(num_humans: int, policy: str) -> dict:
    # 50 humans do not fit on the 4 m circle with 0.8 m spacing: widen it for that row.
    radius = 4.0 if num_humans <= 20 else 8.0
    return {"num_humans": num_humans, "human_policy": policy, "circle_radius_m": radius}


def env_rate(num_humans: int, policy: str, steps: int, seed: int = 0) -> float:
    env = gym.make("socnav_envs:CircleCrossing-v0", **crowd_kwargs(num_humans, policy))
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, env.action_space.n, steps)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def vector_rate(num_humans: int, policy: str, steps: int, num_envs: int = 2) -> float:
    envs = gym.make_vec(
        "socnav_envs:CircleCrossing-v0",
        num_envs=num_envs,
        vectorization_mode="async",
        **crowd_kwargs(num_humans, policy),
    )
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    batches = max(1, steps // num_envs)
    actions = rng.integers(0, 80, (batches, num_envs))
    t0 = time.perf_counter()
    for a in actions:
        envs.step(a)  # autoreset handles episode ends
    rate = batches * num_envs / (time.perf_counter() - t0)
    envs.close()
    return rate


def pyrvo_floor(num_humans: int, steps: int) -> float:
    """A bare RVO2 loop on the same agents: set prefs, step, read velocities."""
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(0.25)
    sim.set_agent_defaults(10.0, 10, 5.0, 5.0, 0.31, 1.0)
    n = num_humans + 1  # + the visible robot
    for i in range(n):
        a = 2 * math.pi * i / n
        sim.add_agent((4 * math.cos(a), 4 * math.sin(a)))
    t0 = time.perf_counter()
    for _ in range(steps):
        for i in range(n):
            p = sim.get_agent_position(i)
            sim.set_agent_pref_velocity(i, (-p.x / 4, -p.y / 4))
        sim.do_step()
        for i in range(n):
            sim.get_agent_velocity(i)
    return steps / (time.perf_counter() - t0)


def best_of(repeats: int, measure, *args) -> float:
    """The highest rate of ``repeats`` runs: the least disturbed by other jobs on the machine."""
    return max(measure(*args) for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps; do not write docs")
    parser.add_argument("--steps", type=int, default=3000, help="env steps per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (best is kept)")
    args = parser.parse_args()
    steps = 300 if args.quick else args.steps
    rows = []
    for n in (5, 10, 20, 50):
        floor = best_of(args.repeats, pyrvo_floor, n, steps * 2)
        for policy in ("orca", "social_force"):
            k = max(200, steps * 10 // max(n, 10))
            single = best_of(args.repeats, env_rate, n, policy, k)
            vec = best_of(args.repeats, vector_rate, n, policy, k)
            ratio = f"{floor / single:.1f}x" if policy == "orca" else "-"
            rows.append([n, policy, f"{single:,.0f}", f"{vec:,.0f}", f"{floor:,.0f}", ratio])
            print(rows[-1], flush=True)
    header = [
        "humans",
        "human policy",
        "env steps/s",
        "2-env async vector steps/s",
        "bare pyrvo steps/s",
        "env cost / pyrvo cost",
    ]
    table = markdown_table(header, rows)
    print(table)
    if not args.quick:
        text = (
            "# Env throughput\n\n"
            "`python benchmarks/env_throughput.py` on this machine "
            f"({machine_line()}).\n\n{table}\n\n"
            "*env steps/s*: one `gymnasium.make('socnav_envs:CircleCrossing-v0')` env, seeded "
            "random robot actions, resets included. *bare pyrvo*: one RVO2 simulator with the "
            "same number of agents (humans + robot), setting preferred velocities, stepping and "
            "reading velocities — the floor of any ORCA crowd. The ratio is measured in the same "
            "run. Each figure is the best of `--repeats` runs (3), the one least disturbed by "
            "other jobs. Machines are shared: compare ratios, not absolute figures, across runs.\n"
        )
        write_report(OUT, text)
        print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
