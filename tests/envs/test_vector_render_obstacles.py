"""Vector envs, rendering through the env, RecordVideo, static obstacles, unicycle kinematics."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

ENV = "socnav_envs:CircleCrossing-v0"


def test_make_vec_async_matches_single_envs():
    envs = gym.make_vec(ENV, num_envs=2, vectorization_mode="async", num_humans=4)
    obs, _ = envs.reset(seed=[1, 2])
    single = gym.make(ENV, num_humans=4)
    ref, _ = single.reset(seed=2)
    assert np.array_equal(obs["humans"][1], ref["humans"])
    for _ in range(5):
        obs, *_ = envs.step(np.array([3, 5]))
        ref, *_ = single.step(5)
    assert np.array_equal(obs["humans"][1], ref["humans"])
    envs.close()


def test_sb3_subproc_vec_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = SubprocVecEnv([lambda: gym.make(ENV, num_humans=3, observation="flat")] * 2)
    vec.seed(0)
    obs = vec.reset()
    assert obs.shape == (2, 9 + 6 * 3)
    obs, rewards, dones, infos = vec.step(np.array([0, 79]))
    assert rewards.shape == (2,) and len(infos) == 2
    vec.close()


def test_render_rgb_array_shape_and_content():
    env = gym.make(ENV, num_humans=5, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(68)
    frame = env.render()
    assert frame.shape == (640, 640, 3) and frame.dtype == np.uint8
    colours = np.unique(frame.reshape(-1, 3), axis=0)
    assert len(colours) > 20  # arena, grid, robot, humans, text
    assert frame.std() > 10
    import pygame

    assert not pygame.display.get_init()  # offscreen: no window was opened
    env.close()


def test_record_video_wrapper(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    env = gym.make(ENV, num_humans=3, render_mode="rgb_array")
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: True)
    env.reset(seed=0)
    for _ in range(6):
        env.step(68)
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_wall_blocks_robot_and_counts_as_collision():
    wall = [(-2.0, -3.0), (2.0, -3.0)]
    env = gym.make(ENV, num_humans=0, obstacles=[wall]).unwrapped
    env.reset(seed=0)
    for _ in range(12):
        _, reward, terminated, _, info = env.step(4 * 16 + 4)  # full speed towards +y
        assert env.world.positions[0, 1] < -3.0 - 0.3 + 0.011  # never through the wall
        if terminated:
            break
    assert info["collision"] and reward == pytest.approx(-0.25)


def test_orca_humans_avoid_a_wall():
    wall = [(-1.0, 0.0), (1.0, 0.0)]
    env = gym.make(ENV, num_humans=1, obstacles=[wall], humans_return=False).unwrapped
    env.reset(seed=0)
    env.episode.human_starts = np.array([[0.1, -3.0]])
    env.episode.human_goals = np.array([[0.1, 3.0]])
    env.world.reset([[6.0, -6.0]], [0.0], env.episode.human_starts)
    (policy,) = env.episode.human_policies  # reset on the hand-placed state
    policy.reset(env.episode.crowd_state(), policy.indices, np.random.default_rng(0))
    closest = np.inf
    for _ in range(60):
        env.step(0)
        p = env.world.positions[1]
        if abs(p[0]) <= 1.0:
            closest = min(closest, abs(p[1]) - 0.3)
    # ORCA knows the wall: the human stops short of it (ORCA is local, so a wall square across
    # the way to the goal is a local minimum) instead of being stopped by contact with it.
    assert 0.01 < closest < 1.0
    assert env.world.positions[1, 1] < 0


def test_unicycle_turns_at_most_max_rotation():
    env = gym.make(ENV, num_humans=0, world={"kinematics": "unicycle"}).unwrapped
    env.reset(seed=0)
    heading = env.world.robot_headings[0]
    obs, *_ = env.step(4 * 16 + 15)  # top speed, largest left rotation
    assert obs["robot"][8] == pytest.approx(heading + np.pi / 4)
    obs, *_ = env.step(80)  # stop
    assert np.allclose(obs["robot"][2:4], 0)
