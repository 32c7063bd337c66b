"""Render one episode of each registered env to an mp4 and print its metrics.

The robot walks straight to its goal (a stand-in until a trained policy is loaded); humans are
ORCA-driven in CircleCrossing-v0, social-force in SquareCrossing-v0 and a 50 % mixture in
LongMultiGoal-v0. Runs headless (no display needed).

    python examples/render_episodes.py --out videos
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

from socnav_envs.core.kinematics import holonomic_action_velocities
from socnav_envs.rendering import record_episode

EPISODES = {
    "CircleCrossing-v0": {"num_humans": 5, "human_policy": "orca"},
    "SquareCrossing-v0": {"num_humans": 8, "human_policy": "social_force"},
    "LongMultiGoal-v0": {"num_humans": 6, "human_policy": {"orca": 0.5, "social_force": 0.5}},
}


def goal_seeking(obs: dict) -> int:
    """The fastest discrete action whose heading is closest to the goal direction."""
    velocities = holonomic_action_velocities(float(obs["robot"][7]))[-16:]
    to_goal = obs["robot"][5:7] - obs["robot"][0:2]
    return 64 + int(np.argmax(velocities @ to_goal))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("videos"), help="output folder")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for env_id, kwargs in EPISODES.items():
        env = gym.make(f"socnav_envs:{env_id}", render_mode="rgb_array", **kwargs)
        path = args.out / f"{env_id}.mp4"
        info = record_episode(env, path, policy=goal_seeking, seed=args.seed)
        metrics = info["metrics"]
        print(
            f"{env_id:18s} success={metrics['success']!s:5s} collision={metrics['collision']!s:5s} "
            f"time={metrics['time_s']:.2f}s path={metrics['path_length_m']:.2f}m "
            f"min_dist={metrics['min_distance_m']:.2f}m frames={info['frames']} -> {path}"
        )
        env.close()


if __name__ == "__main__":
    main()
