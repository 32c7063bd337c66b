"""Episode fingerprints: a SHA-256 over everything that six env configurations emit.

    python benchmarks/episode_hashes.py                      # print the table
    python benchmarks/episode_hashes.py --write docs/benchmarks/episode_hashes.json
    python benchmarks/episode_hashes.py --check docs/benchmarks/episode_hashes.json

A refactor of the simulator or the envs that claims "episodes are bit-identical" checks it here:
each configuration runs ``--episodes`` seeded episodes and hashes every observation, reward,
flag and info (floats by their exact bytes), and for the ``peek`` configurations also each
step's lookahead of 8 random candidate actions. The actions head for the agent's goal at full
speed (so goals are reached, routes advance and context shifts fire), one in ten is a seeded
random action (so contacts and collisions happen too). ``--check`` exits 1
naming every configuration whose hash differs from the file.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_envs import multi_robot_v0

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

#: name -> (env id or "multi_robot", keywords, whether to hash a peek of 8 actions each step)
CONFIGS: dict[str, tuple[str, dict, bool]] = {
    "circle-orca-dict": ("CircleCrossing-v0", {"num_humans": 5}, False),
    "circle-orca-peek": (
        "CircleCrossing-v0",
        {"num_humans": 10, "robot_visible": False, "time_limit_per_goal_s": 9.0},
        True,
    ),
    "square-sf-flat-continuous": (
        "SquareCrossing-v0",
        {
            "num_humans": (5, 10),
            "human_policy": "social_force",
            "observation": "flat",
            "action_type": "continuous",
            "obstacles": (((1.0, 0.5), (3.0, 0.5), (3.0, 0.8), (1.0, 0.8)),),
        },
        False,
    ),
    "long-mixed-unicycle-shift": (
        "LongMultiGoal-v0",
        {
            "num_humans": 8,
            "human_policy": {"orca": 0.5, "social_force": 0.3, "linear": 0.2},
            "world": {"kinematics": "unicycle"},
            "progress_reward": 0.1,
            "route": "circle",
            "context_shift": ({"from_goal": 1, "human_policy": "social_force"},),
        },
        True,
    ),
    "multi-robot-orca": (
        "multi_robot",
        {"num_robots": 3, "num_humans": 3, "time_limit_per_goal_s": 5.0},
        False,
    ),
    "multi-robot-learnable-sf": (
        "multi_robot",
        {"num_robots": 2, "num_humans": 4, "learnable_humans": 2, "human_policy": "social_force"},
        False,
    ),
}


class _Hasher:
    def __init__(self) -> None:
        self.h = hashlib.sha256()
        self.outcomes = {"success": 0, "collision": 0, "timeout": 0, "goals": 0}

    def tally(self, info: dict) -> None:
        """Count an ended agent's outcome (so the table shows what the episodes exercised)."""
        metrics = info.get("metrics")
        if metrics is not None:
            for key in ("success", "collision", "timeout"):
                self.outcomes[key] += bool(metrics[key])
            self.outcomes["goals"] += metrics["goals_reached"]

    def add(self, value) -> None:
        if isinstance(value, dict):
            for k in sorted(value, key=str):
                self.h.update(repr(k).encode())
                self.add(value[k])
        elif isinstance(value, (list, tuple)):
            self.h.update(b"[")
            for v in value:
                self.add(v)
            self.h.update(b"]")
        elif isinstance(value, np.ndarray):
            self.h.update(str(value.dtype).encode() + repr(value.shape).encode())
            self.h.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, (float, np.floating)):
            self.h.update(float(value).hex().encode())
        else:
            self.h.update(repr(value).encode())


RANDOM_ACTION_P = 0.1


def _towards_goal(space: gym.Space, robot_row: np.ndarray, peek=None):
    """Full speed towards the goal: the (vx, vy) Box action, the holonomic Discrete(80) action
    nearest the goal's bearing, or (unicycle, via ``peek``) the action ending nearest it."""
    px, py, _, _, _, gx, gy, v_pref, _ = (float(v) for v in robot_row)
    bearing = np.arctan2(gy - py, gx - px)
    if isinstance(space, gym.spaces.Box):
        return np.array([np.cos(bearing), np.sin(bearing)], dtype=np.float32) * v_pref
    if space.n == 80:
        return 4 * 16 + int(round(bearing / (2 * np.pi / 16))) % 16
    nxt = peek(np.arange(space.n))[0]
    rows = nxt["robot"] if isinstance(nxt, dict) else nxt[:, :9]
    return int(np.argmin(np.hypot(rows[:, 0] - gx, rows[:, 1] - gy)))


def _robot_row(obs) -> np.ndarray:
    return obs["robot"] if isinstance(obs, dict) else obs[:9]


def _single(env_id: str, kwargs: dict, peek: bool, episodes: int, hasher: _Hasher) -> int:
    env = gym.make(env_id, **kwargs)
    base = env.unwrapped
    steps = 0
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        env.action_space.seed(seed)
        rng = np.random.default_rng(seed)
        hasher.add((obs, info))
        done = False
        while not done:
            if peek:
                batch = [env.action_space.sample() for _ in range(8)]
                hasher.add(base.peek(np.array(batch)))
            if rng.random() < RANDOM_ACTION_P:
                action = env.action_space.sample()
            else:
                action = _towards_goal(env.action_space, _robot_row(obs), base.peek)
            obs, reward, terminated, truncated, info = env.step(action)
            hasher.add((obs, reward, terminated, truncated, info))
            hasher.tally(info)
            done = terminated or truncated
            steps += 1
    env.close()
    return steps


def _multi(kwargs: dict, episodes: int, hasher: _Hasher) -> int:
    env = multi_robot_v0.parallel_env(**kwargs)
    steps = 0
    for seed in range(episodes):
        obs, infos = env.reset(seed=seed)
        for k, agent in enumerate(env.possible_agents):
            env.action_space(agent).seed(seed * 100 + k)
        rng = np.random.default_rng(seed)
        hasher.add((obs, infos, env.state()))
        while env.agents:
            actions = {
                a: env.action_space(a).sample()
                if rng.random() < RANDOM_ACTION_P
                else _towards_goal(env.action_space(a), _robot_row(obs[a]))
                for a in env.agents
            }
            out = env.step(actions)
            obs = out[0]
            for info in out[4].values():
                hasher.tally(info)
            hasher.add((out, env.state()))
            steps += 1
    env.close()
    return steps


def fingerprints(episodes: int) -> dict[str, dict]:
    """``{config: {"sha256", "episodes", "steps", "success", "collision", "timeout",
    "goals"}}`` for every configuration (outcomes counted per ended agent)."""
    result = {}
    for name, (env_id, kwargs, peek) in CONFIGS.items():
        hasher = _Hasher()
        if env_id == "multi_robot":
            steps = _multi(kwargs, episodes, hasher)
        else:
            steps = _single(env_id, kwargs, peek, episodes, hasher)
        result[name] = {
            "sha256": hasher.h.hexdigest(),
            "episodes": episodes,
            "steps": steps,
            **hasher.outcomes,
        }
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6, help="episodes per configuration")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", type=Path, help="write the fingerprints to this JSON file")
    group.add_argument("--check", type=Path, help="compare with this JSON file (exit 1 if not)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} must be >= 1")
    result = fingerprints(args.episodes)
    print(
        "| configuration | episodes | steps | success | collision | timeout | goals | sha256 |\n"
        "|---|---:|---:|---:|---:|---:|---:|---|"
    )
    for name, r in result.items():
        print(
            f"| {name} | {r['episodes']} | {r['steps']} | {r['success']} | {r['collision']} | "
            f"{r['timeout']} | {r['goals']} | `{r['sha256'][:16]}` |"
        )
    if args.write:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=args.write.parent, delete=False) as f:
            json.dump(result, f, indent=2)
            f.write("\n")
        os.replace(f.name, args.write)
        print(f"wrote {args.write}")
    if args.check:
        expected = json.loads(args.check.read_text())
        bad = [n for n in result if expected.get(n) != result[n]]
        missing = sorted(set(expected) - set(result))
        for n in bad:
            print(f"DIFFERS: {n}: {expected.get(n)} != {result[n]}", file=sys.stderr)
        for n in missing:
            print(f"MISSING: {n}", file=sys.stderr)
        if bad or missing:
            return 1
        print(f"all {len(result)} configurations identical to {args.check}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
