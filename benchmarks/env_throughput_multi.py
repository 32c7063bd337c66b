"""Multi-robot env throughput: steps/s of ``multi_robot_v0`` with 3 robots and 10 humans.

Rows: the parallel env (ORCA and social-force crowds, and with the 10 humans learnable), its AEC
conversion, and, in the same run for reference, the single-robot ``CircleCrossing-v0`` with the
same crowd. Every agent takes seeded random actions; episodes reset when they end. An env step
moves every live agent once (an AEC "step" moves one agent, so its env steps/s are its agent
steps/s divided by the live agents).

Usage::

    python benchmarks/env_throughput_multi.py          # -> docs/benchmarks/env_throughput_multi.md
    python benchmarks/env_throughput_multi.py --quick  # fewer steps, prints only
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from _table import machine_line, markdown_table, write_report

from socnav_envs import multi_robot_v0

OUT = Path(__file__).resolve().parents[1] / "docs" / "benchmarks" / "env_throughput_multi.md"
NUM_ROBOTS = 3
NUM_HUMANS = 10


def parallel_rate(steps: int, seed: int = 0, **kwargs) -> tuple[float, float]:
    """(env steps/s, agent steps/s) of the parallel env."""
    env = multi_robot_v0.parallel_env(num_robots=NUM_ROBOTS, num_humans=NUM_HUMANS, **kwargs)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    agent_steps = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
        actions = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        agent_steps += len(actions)
        env.step(actions)
    seconds = time.perf_counter() - t0
    env.close()
    return steps / seconds, agent_steps / seconds


def aec_rate(steps: int, seed: int = 0) -> tuple[float, float]:
    """(env steps/s, agent steps/s) of the AEC conversion; ``steps`` env steps' worth."""
    env = multi_robot_v0.env(num_robots=NUM_ROBOTS, num_humans=NUM_HUMANS)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    agent_steps = env_steps = 0
    t0 = time.perf_counter()
    while env_steps < steps:
        if not env.agents:
            env.reset()
        _, _, terminated, truncated, _ = env.last()
        action = None if terminated or truncated else int(rng.integers(80))
        last = env.agent_selection == env.agents[-1]
        env.step(action)
        agent_steps += action is not None
        env_steps += last and action is not None
    seconds = time.perf_counter() - t0
    env.close()
    return env_steps / seconds, agent_steps / seconds


def single_rate(steps: int, policy: str, seed: int = 0) -> tuple[float, float]:
    env = gym.make(
        "socnav_envs:CircleCrossing-v0", num_humans=NUM_HUMANS, human_policy=policy
    ).unwrapped
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in rng.integers(0, 80, steps):
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    return rate, rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="env steps per row")
    parser.add_argument("--quick", action="store_true", help="300 steps per row, print only")
    args = parser.parse_args()
    steps = 300 if args.quick else args.steps
    rows = []
    cases = [
        (f"parallel, {NUM_ROBOTS} robots, ORCA", lambda: parallel_rate(steps)),
        (
            f"parallel, {NUM_ROBOTS} robots, social force",
            lambda: parallel_rate(steps, human_policy="social_force"),
        ),
        (
            f"parallel, {NUM_ROBOTS} robots + {NUM_HUMANS} learnable humans",
            lambda: parallel_rate(steps, learnable_humans=True),
        ),
        (f"AEC (PettingZoo conversion), {NUM_ROBOTS} robots, ORCA", lambda: aec_rate(steps)),
        ("single-robot CircleCrossing-v0, ORCA (reference)", lambda: single_rate(steps, "orca")),
        (
            "single-robot CircleCrossing-v0, social force (reference)",
            lambda: single_rate(steps, "social_force"),
        ),
    ]
    for name, run in cases:
        env_sps, agent_sps = run()
        rows.append((name, f"{env_sps:,.0f}", f"{agent_sps:,.0f}"))
        print(f"{name:62s} {env_sps:9,.0f} env steps/s {agent_sps:9,.0f} agent steps/s")
    table = markdown_table(("env", "env steps/s", "agent steps/s"), rows)
    if not args.quick:
        text = (
            "# Multi-robot env throughput\n\n"
            f"`python benchmarks/env_throughput_multi.py` ({steps} env steps per row, seeded "
            f"random actions, {NUM_HUMANS} humans on the 4 m circle, episodes reset when they "
            "end; one process, no vectorisation).\n\n"
            f"Machine: {machine_line()}; 1-min load average at the end "
            f"{os.getloadavg()[0]:.1f} (other jobs share the cores: treat as a lower bound)."
            f"\n\n{table}\n\n"
            "An env step moves every live agent once; agents that have left stay in the world "
            "at rest, so the physics cost per step does not fall as agents leave.\n"
        )
        write_report(OUT, text)
        print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
