"""The native vector env: Gymnasium vector semantics, and every world bit-identical to a single
env with the same seed and actions (compared with ``SyncVectorEnv`` of single envs, which has
the same autoreset and info layout)."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from socnav_envs import ENV_IDS
from socnav_envs.envs.vector import SocNavVectorEnv


def _crowd(env_id: str, kwargs: dict) -> dict:
    """``kwargs`` without ``num_humans`` for an id whose recording fixes the crowd size, and
    without groups for ORCA humans where the id's humans walk in groups by default (ORCA
    humans cannot, docs/humans_social_force.md)."""
    if env_id == "ReplayCrowd-v0":
        return {k: v for k, v in kwargs.items() if k != "num_humans"}
    if env_id == "GroupCrossing-v0" and "orca" in str(kwargs.get("human_policy", "")):
        return {"groups": None, **kwargs}
    return kwargs


def native(env_id: str, num_envs: int, **kwargs) -> SocNavVectorEnv:
    kwargs = _crowd(env_id, kwargs)
    return gym.make_vec(
        f"socnav_envs:{env_id}",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        **kwargs,
    )


def reference(env_id: str, num_envs: int, autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs):
    kwargs = _crowd(env_id, kwargs)
    return gym.make_vec(
        f"socnav_envs:{env_id}",
        num_envs=num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": autoreset_mode},
        **kwargs,
    )


def assert_same(a, b, path="") -> None:
    """Exactly equal, recursively: same keys, dtypes, shapes and bits."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype and a.shape == b.shape, f"{path}: {a.dtype}{a.shape}"
        assert a.tobytes() == b.tobytes(), f"{path}: {a} != {b}"
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"


def _heading_action(d: np.ndarray) -> np.ndarray:
    """The full-speed discrete holonomic action closest to direction ``d`` (..., 2)."""
    return 4 * 16 + np.round(np.arctan2(d[..., 1], d[..., 0]) / (2 * np.pi / 16)).astype(int) % 16


def mixed_actions(obs, rng: np.random.Generator) -> np.ndarray:
    """Per world, at random: full speed at the nearest human (contact steps), full speed at the
    current goal (route goals), or a random action."""
    robot, humans, mask = obs["robot"], obs["humans"], obs["mask"]
    d = humans[..., :2] - robot[:, None, :2]
    dist = np.where(mask > 0, np.hypot(d[..., 0], d[..., 1]), np.inf)
    nearest = d[np.arange(len(robot)), np.argmin(dist, axis=1)]
    chase = _heading_action(nearest)
    to_goal = _heading_action(robot[:, 5:7] - robot[:, :2])
    pick = rng.random(len(robot))
    return np.where(
        pick < 0.3, chase, np.where(pick < 0.8, to_goal, rng.integers(0, 80, len(robot)))
    )


def run_both(env_id, num_envs, steps, seed, autoreset_mode, chase=True, **kwargs):
    """Step the native and the reference vector env side by side; return what happened."""
    vec = native(env_id, num_envs, autoreset_mode=autoreset_mode, **kwargs)
    ref = reference(env_id, num_envs, autoreset_mode, **kwargs)
    rng = np.random.default_rng(seed)
    obs, info = vec.reset(seed=seed)
    ref_obs, ref_info = ref.reset(seed=seed)
    assert_same(obs, ref_obs, "reset obs")
    assert_same(info, ref_info, "reset info")
    seen = {"contacts": 0, "goals": 0, "ends": 0}
    vec.action_space.seed(seed)
    for t in range(steps):
        if chase and isinstance(obs, dict):
            actions = mixed_actions(obs, rng)
        else:
            actions = vec.action_space.sample()
        out = vec.step(actions)
        ref_out = ref.step(actions)
        for name, a, b in zip(("obs", "reward", "terminated", "truncated", "info"), out, ref_out):
            assert_same(a, b, f"step {t} {name}")
        obs, _, terminated, truncated, info = out
        if "collision" in info:
            seen["contacts"] += int(info["collision"].sum())
        if "reached_goal" in info:
            seen["goals"] += int(info["reached_goal"].sum())
        seen["ends"] += int((terminated | truncated).sum())
    vec.close()
    ref.close()
    return seen


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("policy", ["orca", "social_force"])
def test_worlds_bit_identical_to_single_envs(env_id, policy):
    seen = run_both(
        env_id, 3, 120, seed=5, autoreset_mode=AutoresetMode.NEXT_STEP,
        num_humans=5, human_policy=policy,
    )  # fmt: skip
    assert seen["contacts"] > 0 and seen["ends"] > 0
    if env_id == "LongMultiGoal-v0":
        assert seen["goals"] > 0


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_step_autoreset_bit_identical(env_id):
    seen = run_both(
        env_id, 3, 100, seed=11, autoreset_mode=AutoresetMode.SAME_STEP,
        num_humans=4, human_policy={"orca": 0.5, "social_force": 0.5},
    )  # fmt: skip
    assert seen["ends"] > 0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"observation": "flat"},
        {"action_type": "continuous"},
        {"world": {"kinematics": "unicycle"}, "num_humans": (2, 5)},
        {"context_shift": [{"from_goal": 1, "human_policy": "social_force"}], "progress_reward": 1},
        {"sensor": {"range_m": 3.0}, "num_humans": (2, 5)},
        {"sensor": {"range_m": 3.0}, "observation": "flat"},
    ],
)
def test_variants_bit_identical(kwargs):
    env_id = "LongMultiGoal-v0" if "context_shift" in kwargs else "CircleCrossing-v0"
    kwargs = {"num_humans": 4, **kwargs}
    run_both(env_id, 3, 80, seed=2, autoreset_mode=AutoresetMode.NEXT_STEP, chase=False, **kwargs)


def test_long_route_goals_reached():
    """Driving straight at each goal reaches route goals: goal rewards, context, metrics."""
    vec = native("LongMultiGoal-v0", 2, num_humans=2, human_policy="static")
    ref = reference("LongMultiGoal-v0", 2, num_humans=2, human_policy="static")
    obs, _ = vec.reset(seed=3)
    ref.reset(seed=3)
    goals = 0
    for t in range(150):
        actions = _heading_action(obs["robot"][:, 5:7] - obs["robot"][:, :2])
        out, ref_out = vec.step(actions), ref.step(actions)
        for a, b in zip(out, ref_out):
            assert_same(a, b, f"step {t}")
        obs, info = out[0], out[4]
        goals += int(info.get("reached_goal", np.zeros(2)).sum())
    assert goals >= 4


def test_spaces_and_metadata():
    vec = native("CircleCrossing-v0", 4, num_humans=3)
    assert isinstance(vec, SocNavVectorEnv) and vec.num_envs == 4
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert vec.single_action_space == gym.spaces.Discrete(80)
    assert vec.action_space == gym.spaces.MultiDiscrete([80] * 4)
    assert vec.observation_space["humans"].shape == (4, 3, 5)
    obs, _ = vec.reset(seed=0)
    assert obs in vec.observation_space
    obs, *_ = vec.step(vec.action_space.sample())
    assert obs in vec.observation_space
    flat = native("SquareCrossing-v0", 2, num_humans=3, observation="flat")
    assert flat.observation_space.shape == (2, 9 + 6 * 3)
    assert flat.reset(seed=0)[0] in flat.observation_space
    same = native("CircleCrossing-v0", 2, autoreset_mode=AutoresetMode.SAME_STEP)
    assert same.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP


def test_reset_seeds_and_options():
    vec = native("CircleCrossing-v0", 3, num_humans=(2, 6))
    single = gym.make("socnav_envs:CircleCrossing-v0", num_humans=(2, 6))
    obs, info = vec.reset(seed=[7, None, 9])
    ref, ref_info = single.reset(seed=9)
    assert_same({k: v[2] for k, v in obs.items()}, ref)
    assert info["num_humans"][2] == ref_info["num_humans"]
    obs, info = vec.reset(seed=1, options={"num_humans": 4})
    assert (info["num_humans"] == 4).all()
    mask = np.array([False, True, False])
    before = obs["robot"].copy()
    vec.step(np.array([3, 3, 3]))
    obs, info = vec.reset(seed=1, options={"reset_mask": mask})
    assert info["_num_humans"].tolist() == [False, True, False]
    assert np.array_equal(obs["robot"][1], before[1])
    with pytest.raises(ValueError, match="num_envs=3"):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([1, 0, 0])})


def test_bad_actions_raise_value_error():
    vec = native("CircleCrossing-v0", 3, num_humans=2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros(3, dtype=int))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\).*expected shape \(3,\)"):
        vec.step(np.array([1, 2]))
    with pytest.raises(ValueError, match=r"action 80 is outside Discrete\(80\)"):
        vec.step(np.array([1, 80, 2]))
    box = native("CircleCrossing-v0", 2, num_humans=2, action_type="continuous")
    box.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(2, 2\)"):
        box.step(np.zeros(2))
    with pytest.raises(ValueError, match="outside the action space"):
        box.step(np.array([[0.0, 0.0], [2.0, 0.0]]))
    with pytest.raises(ValueError, match="num_envs"):
        SocNavVectorEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        SocNavVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="render_mode"):
        SocNavVectorEnv(2, render_mode="human")
    with pytest.raises(ValueError, match="num_humans"):
        SocNavVectorEnv(2, num_humans=-1)


def test_disabled_autoreset_needs_reset_mask():
    vec = native("CircleCrossing-v0", 2, num_humans=1, autoreset_mode="Disabled",
                 human_policy="static")  # fmt: skip
    vec.reset(seed=0)
    for _ in range(200):
        _, _, terminated, truncated, _ = vec.step(np.array([68, 68]))
        if (terminated | truncated).any():
            break
    with pytest.raises(RuntimeError, match="reset_mask"):
        vec.step(np.array([68, 68]))
    vec.reset(options={"reset_mask": terminated | truncated})
    vec.step(np.array([68, 68]))


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED])
def test_an_ended_world_needs_reset_as_a_single_env(mode):
    """World 0 drives to its goal (step 31), world 1 creeps sideways: world 0's env then needs
    a reset as a single env that ended; the autoreset (or a reset_mask) clears it."""
    vec = native("CircleCrossing-v0", 2, num_humans=0, autoreset_mode=mode)
    obs, _ = vec.reset(seed=0)
    actions = np.array([4 * 16 + 4, 0])
    for _ in range(40):
        obs, _, terminated, _, info = vec.step(actions)
        if terminated[0]:
            break
    assert vec.envs[0].episode.steps == 31 and terminated.tolist() == [True, False]
    assert info["_metrics"].tolist() == [True, False] and info["metrics"]["success"][0]
    first, second = vec.envs
    assert first.needs_reset and not second.needs_reset
    with pytest.raises(RuntimeError, match="reset"):
        first.step(0)
    states = vec.query_states()  # the ended world's state is still readable
    assert states[0]["robot"][1] == pytest.approx(3.75)
    worlds = vec.world_infos()
    assert worlds[0]["metrics"] == vec.world_infos()[0]["metrics"]
    worlds[0].clear()  # a caller's copy: the next call is whole again
    assert vec.world_infos()[0]["is_success"]
    if mode is AutoresetMode.DISABLED:
        with pytest.raises(RuntimeError, match="reset_mask"):
            vec.step(actions)
        obs, _ = vec.reset(options={"reset_mask": np.array([True, False])})
    else:
        obs, rewards, _, _, info = vec.step(actions)  # world 0 is reset, its action ignored
        assert rewards[0] == 0.0 and info["_num_humans"].tolist() == [True, False]
        assert vec.world_infos()[0] == {}
    assert not first.needs_reset and obs["robot"][0, 1] == pytest.approx(-4.0)


def test_render_and_close():
    vec = native("CircleCrossing-v0", 2, num_humans=3, render_mode="rgb_array")
    vec.reset(seed=0)
    vec.step(np.array([1, 2]))
    frames = vec.render()
    assert len(frames) == 2 and all(f.shape == (640, 640, 3) for f in frames)
    ref = vec.envs[1].render()
    assert np.array_equal(frames[1], ref)
    vec.close()
    assert vec.closed
    quiet = native("CircleCrossing-v0", 2, num_humans=3)
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None


def test_pickle_mid_episode():
    vec = native("CircleCrossing-v0", 2, num_humans=4)
    vec.reset(seed=0)
    vec.step(np.array([5, 6]))
    copy = pickle.loads(pickle.dumps(vec))
    a, b = vec.step(np.array([7, 8])), copy.step(np.array([7, 8]))
    for x, y in zip(a, b):
        assert_same(x, y)


def test_sync_reference_is_what_we_think():
    """The reference really is gymnasium's SyncVectorEnv of single envs."""
    ref = reference("CircleCrossing-v0", 2, num_humans=2)
    assert isinstance(ref, SyncVectorEnv)


def test_batched_kernels_equal_their_single_forms():
    """The batched pair distances and social-force velocities are the single ones, bit for bit."""
    from socnav_envs.core.config import EnvConfig
    from socnav_envs.core.episode import Episode
    from socnav_envs.core.metrics import min_distance_over_step
    from socnav_envs.core.worlds import pair_distances_over_step
    from socnav_envs.humans.social_force import SocialForcePolicy

    rng = np.random.default_rng(0)
    for scale in (1e-3, 1.0, 1e3):
        p = rng.normal(size=(6, 9, 2)) * scale
        v = rng.normal(size=(6, 9, 2))
        v[:, :3] = 0.0  # pairs at rest relative to each other
        ref = min_distance_over_step(p[:, :, None], v[:, :, None], p[:, None], v[:, None], 0.25)
        assert pair_distances_over_step(p, v, 0.25).tobytes() == ref.tobytes()
    for visible in (True, False):
        cfg = EnvConfig.from_dict(
            {"num_humans": 6, "human_policy": "social_force", "robot_visible": visible}
        )
        episodes = [Episode(cfg) for _ in range(4)]
        for k, ep in enumerate(episodes):
            ep.reset(np.random.default_rng(k))
            for _ in range(4):  # moving crowds
                ep.commit(ep.simulate(np.full((1, 1, 2), 0.3), np.zeros((1, 1)))[0])
        policies = [ep.human_policies[0] for ep in episodes]
        states = [ep.crowd_state() for ep in episodes]
        assert SocialForcePolicy.can_batch(policies, states)
        batch = SocialForcePolicy.batch_velocities(policies, states)
        for g, (policy, state) in enumerate(zip(policies, states)):
            assert batch[g].tobytes() == policy.velocities(state).tobytes()


def test_stack_robot_observations_equals_one_at_a_time():
    """The batched builder of the vector step gives the bytes of stacking each view's own
    observation: crowds of two sizes in one batch, hidden humans, both layouts."""
    from socnav_envs.observations import (
        ObservationView,
        robot_observation,
        stack_observations,
        stack_robot_observations,
    )

    rng = np.random.default_rng(4)

    def view(n, visible=None):
        m = n + 1
        return ObservationView(
            rng.normal(size=(m, 2)) * 3, rng.normal(size=(m, 2)), np.full(m, 0.3) + rng.random(m),
            rng.normal(size=2), 1.0, float(rng.normal()), visible,
        )  # fmt: skip

    views = [
        view(3), view(5), view(3, np.array([True, False, True])), view(0),
        view(5, np.array([False] * 5)), view(3),
    ]  # fmt: skip
    for layout in ("dict", "flat"):
        one = stack_observations([robot_observation(layout, 6, *v) for v in views], layout)
        assert_same(stack_robot_observations(layout, 6, views), one, layout)
        same = [views[0], views[5], views[2]]  # one crowd size: the whole-batch path
        rows = stack_observations([robot_observation(layout, 6, *v) for v in same], layout)
        assert_same(stack_robot_observations(layout, 6, same), rows, layout)
    obs = stack_robot_observations("dict", 6, views)
    # (view 2 hides its human 1: a zero row, masked; view 3 has no humans)
    assert obs["mask"].tolist()[2:4] == [[1, 0, 1, 0, 0, 0], [0] * 6]
    assert not obs["humans"][2, 1].any() and obs["humans"][2, 2, 4] == np.float32(views[2].radii[3])
    assert obs["robot"][1, 8] == np.float32(views[1].theta)
    with pytest.raises(ValueError, match="at least one view"):
        stack_robot_observations("dict", 6, [])


def test_walk_back_batched_as_single_envs():
    """The crowds' walk-back, computed for all worlds at once, turns the same humans at the
    same steps as each single env (crowd sizes 2-5 in one batch; humans do turn)."""
    kwargs = {"num_humans": (2, 5), "human_policy": "orca"}
    vec = native("CircleCrossing-v0", 4, **kwargs)
    singles = [gym.make("socnav_envs:CircleCrossing-v0", **kwargs).unwrapped for _ in range(4)]
    vec.reset(seed=7)
    for i, env in enumerate(singles):
        env.reset(seed=7 + i)
    first = [env.episode.human_goals.copy() for env in singles]
    turned = 0
    for _ in range(90):
        actions = np.zeros(4, dtype=np.int64)  # (standing still: the episodes run long)
        vec.step(actions)
        for i, env in enumerate(singles):
            if env.needs_reset:
                continue
            env.step(0)
            mine = vec.envs[i].episode
            assert mine.human_goals.tobytes() == env.episode.human_goals.tobytes()
            assert mine.human_starts.tobytes() == env.episode.human_starts.tobytes()
    for f, env in zip(first, singles):
        if len(f) == len(env.episode.human_goals):
            turned += int((env.episode.human_goals != f).any())
    assert turned > 0
