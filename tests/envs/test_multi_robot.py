"""The multi-robot PettingZoo env: PettingZoo's harness, determinism, equivalence with the
single-robot env, robot-robot collisions, learnable humans, rendering, registry, examples."""

from __future__ import annotations

import hashlib
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

import pettingzoo  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test  # noqa: E402

from socnav_envs import SocNavEnv, multi_robot_v0  # noqa: E402
from socnav_envs.core.kinematics import disc_to_square  # noqa: E402
from socnav_envs.observations import joint_state  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FAST = {"num_humans": 4, "time_limit_per_goal_s": 8.0}
UP, DOWN = 4 * 16 + 4, 4 * 16 + 12  # full speed, headings pi/2 and 3 pi/2


def make(**kwargs):
    return multi_robot_v0.parallel_env(**{**FAST, **kwargs})


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"scenario": "square", "observation": "flat", "human_policy": "social_force"},
        {"scenario": "long_multi_goal", "num_robots": 2, "time_limit_per_goal_s": 2.0},
        {"learnable_humans": 2, "action_type": "continuous"},
    ],
)
def test_parallel_api(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(make(**kwargs), num_cycles=200)


def test_parallel_seed():
    parallel_seed_test(lambda: make(human_policy={"orca": 0.5, "social_force": 0.5}), 100)


def test_aec_api():
    env = multi_robot_v0.env(**FAST, learnable_humans=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # api_test's advisory notes on observation dtypes
        api_test(env, num_cycles=100)


def _digest(seed: int, steps: int = 60, **kwargs) -> str:
    env = make(**kwargs)
    obs, _ = env.reset(seed=seed)
    for k, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + k)
    h = hashlib.sha256()
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        h.update(pickle.dumps((obs, rewards, env.state())))
    return h.hexdigest()


def test_seeded_determinism():
    kwargs = {"human_policy": {"orca": 0.5, "social_force": 0.5}, "num_humans": (3, 6)}
    assert _digest(3, **kwargs) == _digest(3, **kwargs)
    assert _digest(3, **kwargs) != _digest(4, **kwargs)


def test_seeded_determinism_across_processes():
    code = "from tests.envs.test_multi_robot import _digest; print(_digest(7, learnable_humans=1))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == _digest(7, learnable_humans=1)


@pytest.mark.parametrize("scenario", ["circle", "long_multi_goal"])
def test_one_robot_is_the_single_robot_env_bit_for_bit(scenario):
    """The same simulator: with one robot, episodes equal SocNavEnv's exactly."""
    kwargs = {"num_humans": 5, "human_policy": {"orca": 0.5, "social_force": 0.5}}
    multi = multi_robot_v0.parallel_env(num_robots=1, scenario=scenario, **kwargs)
    single = SocNavEnv(scenario={"circle": "circle_crossing"}.get(scenario, scenario), **kwargs)
    mo, _ = multi.reset(seed=5)
    so, _ = single.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(120):
        for key in so:
            assert np.array_equal(mo["robot_0"][key], so[key])
        action = int(rng.integers(80))
        mo, mr, mt, mu, mi = multi.step({"robot_0": action})
        so, sr, st, su, si = single.step(action)
        assert (mr["robot_0"], mt["robot_0"], mu["robot_0"]) == (sr, st, su)
        mi["robot_0"].pop("collided_with_robot")
        assert mi["robot_0"] == si
        if st or su:
            assert not multi.agents
            mo, _ = multi.reset(seed=6)
            so, _ = single.reset(seed=6)


def test_robots_colliding_with_each_other_is_recorded_for_both():
    env = multi_robot_v0.parallel_env(num_robots=2, num_humans=0)
    env.reset(seed=0)
    assert np.allclose(env.world.positions, [[0, -4], [0, 4]])  # head-on
    for _ in range(40):
        obs, rewards, terminated, truncated, infos = env.step({a: (UP, DOWN)[i] for i, a in
                                                                enumerate(env.agents)})  # fmt: skip
        if not env.agents:
            break
    for agent in ("robot_0", "robot_1"):
        assert terminated[agent] and not truncated[agent]
        info = infos[agent]
        assert info["collision"] and info["collided_with_robot"]
        assert rewards[agent] == pytest.approx(-0.25)
        assert info["metrics"]["collision"] and not info["is_success"]
    gap = np.linalg.norm(env.world.positions[0] - env.world.positions[1]) - 0.6
    assert gap > -0.01  # the physics kept them apart


def test_other_robots_in_observation_with_type_flag():
    env = make(num_robots=3, num_humans=4)
    obs, _ = env.reset(seed=1)
    o = obs["robot_1"]
    assert o["humans"].shape == (6, 5) and o["mask"].tolist() == [1] * 6
    assert o["is_robot"].tolist() == [1, 1, 0, 0, 0, 0]
    assert np.allclose(o["humans"][:2, :2], env.world.positions[[0, 2]])
    assert np.allclose(o["robot"][:2], env.world.positions[1])
    js, mask = joint_state(o)  # the single-agent SARL joint state applies unchanged
    assert js.shape == (6, 13) and mask.all()
    flat = make(observation="flat")
    fo, _ = flat.reset(seed=1)
    assert fo["robot_0"].shape == flat.observation_space("robot_0").shape == (9 + 7 * 6,)


@pytest.mark.parametrize("visible", [True, False])
def test_humans_avoid_visible_robots(visible):
    """An ORCA human walking at a (nearly) parked robot_1 swerves only if it sees robots."""
    env = make(
        num_robots=2, num_humans=1, humans_return=False, robot_visible=visible,
        time_limit_per_goal_s=20.0,
    )  # fmt: skip
    env.reset(seed=0)
    env.episode.human_goals = np.array([[-4.0, 0.05]])
    env.world.reset([[0.0, -6.0], [0.0, 0.0]], [0.0, 0.0], [[4.0, 0.05]])
    closest = np.inf
    for _ in range(40):
        env.step({a: 0 for a in env.agents})  # slowest speed, heading 0
        closest = min(closest, np.linalg.norm(env.world.positions[2] - env.world.positions[1]))
    assert (closest > 0.6) == visible  # 0.6 m: the two radii (touching)
    assert env.world.positions[2, 0] < -1.0  # and the human got past


def test_learnable_humans_are_agents_and_reach_their_goals():
    env = make(
        num_robots=1, num_humans=3, learnable_humans=1, action_type="continuous",
        humans_return=False, human_policy="static", time_limit_per_goal_s=20.0,
    )  # fmt: skip
    obs, infos = env.reset(seed=2)
    assert env.agents == ["robot_0", "human_0"]
    assert infos["human_0"]["human_policies"] == ("learned", "static", "static")
    assert obs["human_0"]["is_robot"].tolist() == [1, 0, 0]
    goal = env.progress["human_0"].route_goals[0]
    total = 0.0
    for _ in range(60):
        pos = env.world.positions[1]
        direction = (goal - pos) / max(np.linalg.norm(goal - pos), 1e-9)
        act = disc_to_square(direction * min(1.0, np.linalg.norm(goal - pos) / 0.25))
        # The robot drives off to the right, out of the human's way.
        actions = {"human_0": act.astype(np.float32), "robot_0": np.array([1, 0], np.float32)}
        obs, rewards, terminated, truncated, infos = env.step({a: actions[a] for a in env.agents})
        total += rewards.get("human_0", 0.0)
        if "human_0" not in env.agents:
            break
    info = infos["human_0"]
    assert terminated["human_0"] and info["reached_goal"] and info["is_success"]
    assert 0.9 < info["rewards"]["goal"] <= 1.0 + 1e-9  # straight path: 1 up to rounding
    assert set(info["rewards"]) == {"collision", "goal", "discomfort"}


def test_all_humans_learnable_and_state():
    env = make(num_robots=2, num_humans=3, learnable_humans=True)
    env.reset(seed=0)
    assert env.agents == ["robot_0", "robot_1", "human_0", "human_1", "human_2"]
    state = env.state().reshape(5, -1)
    assert env.state_space.contains(env.state())
    assert state[:, 7].tolist() == [1, 1, 0, 0, 0] and state[:, 8].tolist() == [1] * 5
    env.step({a: 0 for a in env.agents})


def test_bad_arguments_and_actions():
    with pytest.raises(ValueError, match="scenario"):
        make(scenario="corridor")
    with pytest.raises(ValueError, match="num_robots"):
        make(num_robots=0)
    with pytest.raises(ValueError, match="learnable_humans"):
        make(learnable_humans=9)
    with pytest.raises(ValueError, match=r"unknown MultiRobotEnv keyword\(s\) \['num_humanz'\]"):
        make(num_humanz=3)
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no action"):
        env.step({"robot_0": 0})
    with pytest.raises(ValueError, match="unknown agent"):
        env.step({a: 0 for a in env.agents} | {"robot_9": 0})
    with pytest.raises(ValueError, match="action"):
        env.step({a: 80 for a in env.agents})


def test_pickle_round_trip_mid_episode():
    env = make()
    env.reset(seed=5)
    for _ in range(5):
        env.step({a: 66 for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(10):
        actions = {a: 66 for a in env.agents}
        a, b = env.step(actions), clone.step(actions)
        assert pickle.dumps(a) == pickle.dumps(b)
        if not env.agents:
            break


def test_commit_step_is_step_and_the_end_needs_reset():
    env = make()
    env.reset(seed=5)
    clone = pickle.loads(pickle.dumps(env))
    assert env.needs_reset is False
    for _ in range(200):
        actions = {a: 66 for a in env.agents}
        ep = env.episode
        live = [a in env.agents for a in env.possible_agents[: ep.num_tracked]]
        velocities = np.zeros((ep.num_tracked, 2))
        headings = ep.world.robot_headings.copy()
        for b in np.flatnonzero(live):
            vel, heading = ep.kinematics(b).action_velocities(66, headings[b], single=True)
            velocities[b], headings[b] = vel[0], heading[0]
        (tr,) = ep.simulate(velocities[None], headings[None], live)
        got, want = env.commit_step(tr), clone.step(actions)
        assert pickle.dumps(got) == pickle.dumps(want)
        if not env.agents:
            break
        with pytest.raises(ValueError, match="not one of the current state"):
            env.commit_step(tr)
    assert env.needs_reset and not clone.agents
    with pytest.raises(RuntimeError, match="reset"):
        env.commit_step(tr)


def test_render_each_robot_its_colour_and_video(tmp_path):
    pytest.importorskip("pygame")
    env = make(render_mode="rgb_array", num_robots=3)
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    from socnav_envs.rendering.renderer import Renderer

    renderer = Renderer()  # the layout every env's renderer has
    colours = set()
    for p, heading in zip(env.world.positions[:3], env.world.robot_headings):
        # Half a radius behind the centre: clear of the heading line.
        p = p - 0.15 * np.array([np.cos(heading), np.sin(heading)])
        x, y = np.asarray(renderer.to_pixels(p, env.scenario.arena_half_size_m)).astype(int)
        colours.add(tuple(frame[y, x]))
    assert len(colours) == 3
    pytest.importorskip("imageio")
    out = multi_robot_v0.record_episode(env, tmp_path / "ep.gif", seed=0, max_steps=3)
    assert out["frames"] == 4 and (tmp_path / "ep.gif").stat().st_size > 0
    env.close()


def test_pettingzoo_registry():
    if not hasattr(pettingzoo, "make"):
        pytest.skip("this PettingZoo has no registry")
    env = pettingzoo.make("parallel", "socnav/multi_robot_v0", num_robots=2, num_humans=2)
    assert isinstance(env, multi_robot_v0.MultiRobotEnv) and env.num_robots == 2
    aec = pettingzoo.make("aec", "socnav/multi_robot_v0", num_humans=2)
    aec.reset(seed=0)
    assert aec.agent_selection == "robot_0"


def test_sb3_example_pipeline_in_process(load_example):
    """The SB3 example's SuperSuit pipeline trains and evaluates (a few dozen steps)."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    example = load_example("multi_robot_ppo_sb3")
    vec = example.make_vec_env(1)
    assert vec.num_envs == 3  # one slot per robot
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=48, n_epochs=1, device="cpu")
    model.learn(total_timesteps=48)
    assert 0.0 <= example.success_rate(model, episodes=1, seed=0) <= 1.0
    vec.close()


@pytest.mark.slow
def test_sb3_example_tiny_run():
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("supersuit")
    out = subprocess.run(
        [sys.executable, "examples/multi_robot_ppo_sb3.py", "--tiny"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert "success before" in out.stdout and "success after" in out.stdout


@pytest.mark.slow
def test_rllib_example_tiny_run():
    pytest.importorskip("ray.rllib")
    out = subprocess.run(
        [sys.executable, "examples/multi_robot_rllib.py", "--tiny"],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert "success before:" in out.stdout and "success after:" in out.stdout, out.stdout
