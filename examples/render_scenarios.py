"""Draw one frame of each named interaction scenario to docs/img/scenarios/<name>.png.

Each env is reset with the same seed, the robot walks straight at its current goal for a few
steps (so the trails show where everyone is going), and the env's own ``rgb_array`` renderer
draws the frame. Runs headless (no display needed).

    python examples/render_scenarios.py                       # writes docs/img/scenarios/
    python examples/render_scenarios.py --out /tmp/pictures --seed 3
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # headless pygame

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pygame  # noqa: E402

from socnav_envs.files import atomic_path  # noqa: E402

#: Env id -> (scenario name, steps to walk before the picture).
SCENES = {
    "FrontalApproach-v0": ("frontal_approach", 8),
    "Overtaking-v0": ("overtaking", 8),
    "Intersection-v0": ("intersection", 10),
    "NarrowCorridor-v0": ("narrow_corridor", 8),
    "Doorway-v0": ("doorway", 8),
    "BlindCorner-v0": ("blind_corner", 14),
    "ParallelTraffic-v0": ("parallel_traffic", 8),
    "GroupCrossing-v0": ("group_crossing", 10),
}
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "scenarios"


def straight_to_goal(obs: dict) -> np.ndarray:
    """The continuous holonomic action (vx, vy) at full speed towards the current goal."""
    to_goal = obs["robot"][5:7] - obs["robot"][0:2]
    v_pref = obs["robot"][7]
    return (to_goal / max(float(np.hypot(*to_goal)), 1e-9) * v_pref).astype(np.float32)


def save_png(frame: np.ndarray, path: Path) -> None:
    """Write an (H, W, 3) uint8 frame as a PNG (through a temp file, renamed)."""
    surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
    with atomic_path(path) as tmp:
        pygame.image.save(surface, str(tmp))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for env_id, (name, steps) in SCENES.items():
        env = gym.make(f"socnav_envs:{env_id}", action_type="continuous", render_mode="rgb_array")
        obs, info = env.reset(seed=args.seed)
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(straight_to_goal(obs))
            if terminated or truncated:
                break
        path = args.out / f"{name}.png"
        save_png(env.render(), path)
        print(f"{env_id:20s} t={info.get('time_s', 0.0):.2f}s -> {path}")
        env.close()


if __name__ == "__main__":
    main()
