"""write_video / record_episode, with a tiny fake env (the real envs live elsewhere).

The SDL variables are a belt-and-braces default for the test process; rgb_array rendering itself
needs neither a display nor an audio driver (see test_renderer.py).
"""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import subprocess  # noqa: E402
import sys  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from socnav_envs.rendering import Renderer, RenderState, record_episode, write_video  # noqa: E402
from socnav_envs.rendering import video as video_module  # noqa: E402

imageio = pytest.importorskip("imageio")
pytest.importorskip("imageio_ffmpeg")
import imageio.v3 as iio3  # noqa: E402


def frames_of(n: int, height: int = 64, width: int = 64) -> list[np.ndarray]:
    """Smooth colour gradients (what H.264 keeps well), shifted a little each frame."""
    rows, cols = np.mgrid[0:height, 0:width]
    base = np.stack([cols * 255 // width, rows * 255 // height, np.full_like(rows, 128)], -1)
    return [np.roll(base, 2 * k, axis=1).astype(np.uint8) for k in range(n)]


def read_mp4(path, height: int, width: int) -> np.ndarray:
    """Decode to ``(n, height, width, 3)`` with the ffmpeg binary that imageio-ffmpeg ships.

    (A plain subprocess: imageio's ffmpeg reader leaves pipes open, a ResourceWarning.)
    """
    import imageio_ffmpeg

    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path)]
    cmd += ["-f", "rawvideo", "-pix_fmt", "rgb24", "-"]
    raw = subprocess.run(cmd, capture_output=True, check=True, timeout=60).stdout
    assert len(raw) % (height * width * 3) == 0, "decoded size does not match the frame shape"
    return np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3)


class FakeNavEnv(gym.Env):
    """A robot that moves 0.3 m per step along the action; terminates after ``n_steps``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, n_steps: int = 5, render_mode: str | None = None):
        self.n_steps = n_steps
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._renderer = Renderer(96, 96)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._pos = np.zeros(2)
        self._t = 0
        self._trail = [self._pos.copy()]
        return self._pos.copy(), {"t": 0}

    def step(self, action):
        self._pos = np.clip(self._pos + 0.3 * np.asarray(action, dtype=float), -4, 4)
        self._t += 1
        self._trail.append(self._pos.copy())
        terminated = self._t >= self.n_steps
        info = {"t": self._t, "is_success": terminated}
        return self._pos.copy(), 0.0, terminated, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        trail = np.array(self._trail[-5:])[:, None, :]
        state = RenderState(
            arena_half_size_m=5.0,
            robot_positions=self._pos[None],
            robot_radii=np.array([0.3]),
            robot_headings=np.array([0.0]),
            robot_routes=(np.array([[0.0, 0.0], [3.0, 3.0]]),),
            robot_goal_index=np.array([0]),
            robot_collided=np.array([False]),
            robot_names=("robot",),
            human_positions=np.zeros((0, 2)),
            human_radii=np.zeros(0),
            human_policies=(),
            human_goals=np.zeros((0, 2)),
            trails=trail,
            discomfort_dist_m=0.2,
            time_s=0.25 * self._t,
            step=self._t,
        )
        return self._renderer.render(state)


# ------------------------------------------------------------------ write_video


def test_mp4_written_and_decodable(tmp_path):
    path = tmp_path / "clip.mp4"
    out = write_video(frames_of(6, 640, 640), path, fps=4)
    assert out == path and path.stat().st_size > 0
    decoded = read_mp4(path, 640, 640)
    assert decoded.shape == (6, 640, 640, 3)
    # H.264 is lossy but close
    assert np.abs(decoded[0].astype(int) - frames_of(1, 640, 640)[0]).mean() < 4
    assert os.listdir(tmp_path) == ["clip.mp4"]  # no temp file left


def test_mp4_with_odd_size_is_padded_to_even(tmp_path):
    path = tmp_path / "odd.mp4"
    write_video(frames_of(3, 75, 101), path)
    decoded = read_mp4(path, 76, 102)
    assert decoded.shape == (3, 76, 102, 3)


def test_gif_written_and_decodable(tmp_path):
    path = tmp_path / "clip.GIF"  # suffix is case-insensitive
    frames = frames_of(4, 48, 40)
    write_video(frames, path, fps=10)
    decoded = iio3.imread(path, index=None)
    assert decoded.shape[:3] == (4, 48, 40)
    assert os.listdir(tmp_path) == ["clip.GIF"]


def test_existing_file_is_replaced(tmp_path):
    path = tmp_path / "clip.gif"
    path.write_bytes(b"old")
    write_video(frames_of(2, 16, 16), path)
    assert path.read_bytes()[:3] == b"GIF"
    assert os.listdir(tmp_path) == ["clip.gif"]


def test_failed_write_leaves_old_file_and_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "clip.mp4"
    path.write_bytes(b"old")

    def boom(*args, **kwargs):
        raise RuntimeError("encoder crashed")

    monkeypatch.setattr(video_module, "_write_mp4", boom)
    with pytest.raises(RuntimeError, match="encoder crashed"):
        write_video(frames_of(2), path)
    assert path.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["clip.mp4"]


@pytest.mark.parametrize("name", ["clip.avi", "clip", "clip.mp4.txt"])
def test_bad_suffix_lists_the_allowed_ones(tmp_path, name):
    with pytest.raises(ValueError, match=r"\.mp4, \.gif"):
        write_video(frames_of(2), tmp_path / name)


def test_bad_frames_raise(tmp_path):
    path = tmp_path / "clip.mp4"
    with pytest.raises(ValueError, match="no frames"):
        write_video([], path)
    with pytest.raises(ValueError, match="uint8"):
        write_video([np.zeros((8, 8, 3), dtype=np.float32)], path)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        write_video([np.zeros((8, 8), dtype=np.uint8)], path)
    with pytest.raises(ValueError, match="same size"):
        write_video([np.zeros((8, 8, 3), np.uint8), np.zeros((8, 10, 3), np.uint8)], path)
    with pytest.raises(ValueError, match="fps"):
        write_video(frames_of(2), path, fps=0)
    assert os.listdir(tmp_path) == []


def test_missing_imageio_says_how_to_install(tmp_path, monkeypatch):
    for name in ("imageio", "imageio.v2", "imageio.v3"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ImportError, match=r'pip install "socnav\[video\]"'):
        write_video(frames_of(2), tmp_path / "clip.gif")


# ------------------------------------------------------------------ record_episode


def test_record_episode_random_policy(tmp_path):
    env = FakeNavEnv(n_steps=5, render_mode="rgb_array")
    info = record_episode(env, tmp_path / "ep.mp4", seed=3)
    assert info["frames"] == 6  # reset + 5 steps
    assert info["path"] == str(tmp_path / "ep.mp4")
    assert info["t"] == 5 and info["is_success"] is True  # the env's final info is kept
    decoded = read_mp4(info["path"], 96, 96)
    assert decoded.shape == (6, 96, 96, 3)


def test_record_episode_is_seeded(tmp_path):
    a = record_episode(FakeNavEnv(render_mode="rgb_array"), tmp_path / "a.gif", seed=7)
    b = record_episode(FakeNavEnv(render_mode="rgb_array"), tmp_path / "b.gif", seed=7)
    np.testing.assert_array_equal(
        iio3.imread(a["path"], index=None), iio3.imread(b["path"], index=None)
    )


def test_record_episode_callable_and_predict_policies(tmp_path):
    seen = []

    def go_right(obs):
        seen.append(obs)
        return np.array([1.0, 0.0], dtype=np.float32)

    env = FakeNavEnv(n_steps=4, render_mode="rgb_array")
    info = record_episode(env, tmp_path / "callable.gif", policy=go_right)
    assert info["frames"] == 5 and len(seen) == 4
    np.testing.assert_allclose(seen[-1], [0.9, 0.0])

    class Model:
        def predict(self, obs, deterministic=False):
            assert deterministic is True
            return np.array([0.0, 1.0], dtype=np.float32), None

    info = record_episode(env, tmp_path / "model.gif", policy=Model(), max_steps=2)
    assert info["frames"] == 3 and info["t"] == 2


def test_record_episode_wrapped_env_and_fps_default(tmp_path, monkeypatch):
    env = gym.wrappers.TimeLimit(FakeNavEnv(n_steps=50, render_mode="rgb_array"), 3)
    calls = {}
    real = video_module.write_video

    def spy(frames, path, fps=4):
        calls["fps"] = fps
        return real(frames, path, fps=fps)

    monkeypatch.setattr(video_module, "write_video", spy)
    info = record_episode(env, tmp_path / "ep.gif")
    assert info["frames"] == 4  # truncated by the time limit
    assert calls["fps"] == 5  # env.metadata["render_fps"]


def test_record_episode_needs_rgb_array(tmp_path):
    with pytest.raises(ValueError, match="rgb_array"):
        record_episode(FakeNavEnv(render_mode=None), tmp_path / "ep.mp4")
    with pytest.raises(TypeError, match="policy"):
        record_episode(FakeNavEnv(render_mode="rgb_array"), tmp_path / "ep.mp4", policy=42)
    assert os.listdir(tmp_path) == []
