"""Draw what the robot's sensor sees: two frames side by side -> docs/img/sensor.png.

Left: a circle crossing with a 6 m, 120° sensor and occlusion by a wall and by nearer humans.
Right: ``BlindCorner-v0`` (occluding sensor by default) a few steps in. Filled humans are
detected, hollow ones are not; the tinted wedge / disc is the field of view.

    python examples/render_sensor.py                 # writes docs/img/sensor.png
    python examples/render_sensor.py --out frame.png
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

import socnav_envs  # noqa: F401  (registers the envs)

OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "sensor.png"


def frame(env_id: str, seed: int, steps: int, **kwargs) -> np.ndarray:
    """The frame after ``steps`` steps towards the robot's goal; the visible count printed."""
    env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    obs, info = env.reset(seed=seed)
    for _ in range(steps):
        robot = obs["robot"]
        heading = math.atan2(robot[6] - robot[1], robot[5] - robot[0])
        action = 4 * 16 + round(heading / (2 * math.pi / 16)) % 16  # full speed to the goal
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    print(f"{env_id}: {info['num_visible']} of {len(obs['mask'])} humans visible")
    image = env.render()
    env.close()
    return image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    sensor = {"range_m": 6.0, "fov_rad": math.radians(120), "occlusion": True}
    wall = [((-2.5, -1.0), (-0.8, -1.0))]
    left = frame(
        "socnav_envs:CircleCrossing-v0", 3, 4, num_humans=10, obstacles=wall, sensor=sensor
    )
    right = frame("socnav_envs:BlindCorner-v0", 0, 14)
    gap = np.full((left.shape[0], 12, 3), 255, dtype=np.uint8)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.png")
    iio.imwrite(tmp, np.concatenate([left, gap, right], axis=1))
    tmp.replace(args.out)  # written whole, then renamed
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
