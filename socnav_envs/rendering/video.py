"""Write rendered frames to ``.mp4`` / ``.gif`` and record whole episodes.

Needs the optional ``video`` extra (``pip install "socnav[video]"``: imageio and imageio-ffmpeg);
it is imported only when a video is written.

Example:
    >>> env = gym.make("SocNav-Crossing-v0", render_mode="rgb_array")
    >>> info = record_episode(env, "episode.mp4", policy=model, seed=0)
    >>> info["frames"], info["path"]
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from socnav_envs.files import atomic_path

VIDEO_SUFFIXES = (".mp4", ".gif")
_INSTALL_HINT = 'writing videos needs imageio and imageio-ffmpeg: pip install "socnav[video]"'


def write_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float = 4) -> Path:
    """Write RGB frames to ``path``; the format follows the suffix (``.mp4`` or ``.gif``).

    ``.mp4`` is H.264 in yuv420p (opens in every player; odd frame sizes are padded by one
    edge row/column). ``.gif`` loops forever. The file is written to a temporary file in the same
    directory and moved into place, so ``path`` is either the old file or the complete new one.

    Args:
        frames: ``(H, W, 3)`` ``uint8`` arrays, all of the same shape.
        path: output file, ``.mp4`` or ``.gif``.
        fps: frames per second.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: unknown suffix, no frames, a frame that is not ``(H, W, 3)`` ``uint8``, frames
            of different shapes, or ``fps <= 0``.
        ImportError: imageio / imageio-ffmpeg missing.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(
            f"unsupported video suffix {path.suffix!r} for {str(path)!r}; "
            f"allowed: {', '.join(VIDEO_SUFFIXES)}"
        )
    if not (isinstance(fps, int | float) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    frames = _check_frames(frames)
    try:
        import imageio.v2 as iio2
        import imageio.v3 as iio3

        if suffix == ".mp4":
            import imageio_ffmpeg  # noqa: F401  (the FFMPEG plugin's backend)
    except ImportError as err:
        raise ImportError(_INSTALL_HINT) from err

    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise FileNotFoundError(f"directory {str(directory)!r} for {str(path)!r} does not exist")
    with atomic_path(path) as tmp:
        if suffix == ".mp4":
            _write_mp4(iio2, frames, str(tmp), fps)
        else:
            # pillow takes the frame duration in milliseconds; loop=0 loops forever
            iio3.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return path


def _write_mp4(iio2, frames: list[np.ndarray], filename: str, fps: float) -> None:
    height, width = frames[0].shape[:2]
    pad = ((0, height % 2), (0, width % 2), (0, 0))  # yuv420p needs even sizes
    writer = iio2.get_writer(
        filename,
        format="FFMPEG",
        mode="I",
        fps=fps,
        codec="libx264",
        pixelformat="yuv420p",
        quality=8,  # 0..10; thin grid lines and text stay crisp
        macro_block_size=2,  # sizes are even after padding: no rescaling, no warning
        ffmpeg_log_level="error",
    )
    try:
        for frame in frames:
            writer.append_data(np.pad(frame, pad, mode="edge") if any(p[1] for p in pad) else frame)
    finally:
        writer.close()


def _check_frames(frames: Iterable[np.ndarray]) -> list[np.ndarray]:
    if isinstance(frames, np.ndarray) and frames.ndim == 4:
        frames = list(frames)
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to write (got an empty sequence)")
    first = frames[0]
    for k, frame in enumerate(frames):
        if not isinstance(frame, np.ndarray):
            raise ValueError(f"frame {k} is a {type(frame).__name__}, expected a numpy array")
        if frame.dtype != np.uint8:
            raise ValueError(f"frame {k} has dtype {frame.dtype}, expected uint8 (RGB 0..255)")
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frame {k} has shape {frame.shape}, expected (H, W, 3) RGB")
        if frame.shape != first.shape:
            raise ValueError(
                f"frame {k} has shape {frame.shape}, but frame 0 has {first.shape}; "
                "all frames must have the same size"
            )
    return frames


def record_episode(
    env,
    path: str | os.PathLike,
    policy: Callable[[Any], Any] | Any | None = None,
    seed: int | None = None,
    max_steps: int | None = None,
    fps: float | None = None,
) -> dict:
    """Run one episode of ``env`` and write its ``env.render()`` frames to ``path``.

    The first frame is the one after ``reset``, then one per step, until ``terminated``,
    ``truncated`` or ``max_steps`` steps (an env without a time limit needs ``max_steps``). The env
    is not closed.

    Args:
        env: a Gymnasium env made with ``render_mode="rgb_array"``.
        path: ``.mp4`` or ``.gif`` (see :func:`write_video`).
        policy: ``obs -> action`` callable, or an object with ``predict(obs, deterministic=True)``
            returning ``(action, state)`` (Stable-Baselines3 style). Default: random actions from
            ``env.action_space``, seeded with ``seed``.
        seed: passed to ``env.reset(seed=seed)`` (and to the action space when sampling).
        max_steps: stop after this many steps even if the episode has not ended.
        fps: frames per second; default ``env.metadata["render_fps"]``.

    Returns:
        The episode's final ``info`` plus ``"frames"`` (number written) and ``"path"`` (str).
    """
    render_mode = getattr(env, "render_mode", None)
    if render_mode != "rgb_array":
        raise ValueError(
            f"record_episode needs an env made with render_mode='rgb_array', got {render_mode!r}"
        )
    if max_steps is not None and max_steps < 0:
        raise ValueError(f"max_steps must be >= 0 or None, got {max_steps}")
    if fps is None:
        fps = (getattr(env, "metadata", None) or {}).get("render_fps")
        if fps is None:
            raise ValueError("env.metadata has no 'render_fps'; pass fps=...")
    act = _as_action_fn(env, policy, seed)

    obs, info = env.reset(seed=seed)
    frames = [_frame(env)]
    steps = 0
    while max_steps is None or steps < max_steps:
        obs, _reward, terminated, truncated, info = env.step(act(obs))
        frames.append(_frame(env))
        steps += 1
        if terminated or truncated:
            break
    out = write_video(frames, path, fps=fps)
    return {**info, "frames": len(frames), "path": str(out)}


def _as_action_fn(env, policy, seed: int | None) -> Callable[[Any], Any]:
    if policy is None:
        env.action_space.seed(seed)
        return lambda obs: env.action_space.sample()
    if hasattr(policy, "predict"):
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    if callable(policy):
        return policy
    raise TypeError(
        f"policy must be None, a callable obs -> action, or have .predict(obs, deterministic=True);"
        f" got {type(policy).__name__}"
    )


def _frame(env) -> np.ndarray:
    frame = env.render()
    if not isinstance(frame, np.ndarray):
        raise ValueError(
            f"env.render() returned {type(frame).__name__}, expected an RGB numpy array "
            "(is render_mode='rgb_array'?)"
        )
    return frame
