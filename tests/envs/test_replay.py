"""ReplayCrowd-v0: humans replayed from recordings in the ETH/UCY format (socnav_envs/replay).

The registry-wide contracts (``check_env``, seeded rollouts, pickling, the vector env's bit
identity) run for this id too: tests/envs/test_envs.py and test_vector_env.py parametrize over
``ENV_IDS``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from socnav_envs.core.config import ConfigError, WorldConfig
from socnav_envs.core.world import World
from socnav_envs.replay import (
    SCENES,
    RecordingError,
    ReplayConfig,
    parse_recording,
    read_recording,
)

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "socnav_envs" / "data" / "replay"
DT = 0.25
PERIOD = 0.4


def make(**kwargs) -> gym.Env:
    return gym.make("socnav_envs:ReplayCrowd-v0", **kwargs)


# ------------------------------------------------------------------ a recording never seen
def _walker(pid, frames, x0, vx, y):
    """Rows of a pedestrian walking along x at vx (m/s) on the line y, over ``frames``."""
    rows = []
    for f in frames:
        t = (f - frames[0]) / 10 * PERIOD
        rows.append((f, pid, x0 + vx * t, y))
    return rows


def _new_recording(path: Path) -> Path:
    """Six pedestrians on lines y = const, frames 0..150 every 10 (6 s): 1 and 6 walk +x side
    by side 0.4 m apart (closer than two radii), 2 walks −x, 4 leaves after 1.2 s, 3 enters at
    1.6 s, 5 at 3.2 s."""
    full = range(0, 160, 10)
    rows = (
        _walker(1, full, -3.0, 1.0, 0.5)
        + _walker(6, full, -3.0, 1.0, 0.9)
        + _walker(2, full, 3.0, -1.0, -0.5)
        + _walker(4, range(0, 40, 10), 2.0, -1.0, -1.5)
        + _walker(3, range(40, 110, 10), -4.0, 1.0, 1.5)
        + _walker(5, range(80, 160, 10), -2.0, 1.0, -1.5)
    )
    rows.sort(key=lambda r: (r[0], r[1]))
    path.write_text("".join(f"{f:.1f}\t{p:.1f}\t{x!r}\t{y!r}\n" for f, p, x, y in rows))
    return path


NEW = {"time_limit_per_goal_s": 5.0, "action_type": "continuous"}
NEW_REPLAY = {"window_length_s": 5.0, "window_start_s": 0.0}
#: The recording's bounding box is x in [-4, 3], y in [-1.5, 1.5]: the env's origin is its
#: centre, (-0.5, 0) in the recording's frame.
NEW_ORIGIN = np.array([-0.5, 0.0])


def _recorded(pid: int, t: float) -> np.ndarray | None:
    """Where pedestrian ``pid`` of :func:`_new_recording` is at time t (None: absent),
    in the recording's frame."""
    # id: (first seen s, last seen s, x at first sight, vx, y)
    lines = {
        1: (0, 6, -3, 1, 0.5),
        6: (0, 6, -3, 1, 0.9),
        2: (0, 6, 3, -1, -0.5),
        4: (0, 1.2, 2, -1, -1.5),
        3: (1.6, 4.0, -4, 1, 1.5),
        5: (3.2, 6, -2, 1, -1.5),
    }
    t0, t1, x0, vx, y = lines[pid]
    if not t0 - 1e-9 <= t <= t1 + 1e-9:
        return None
    return np.array([x0 + vx * (t - t0), y])


def test_a_recording_never_seen_works_with_no_code_change(tmp_path):
    path = _new_recording(tmp_path / "my_street.txt")
    env = make(replay={"recording": str(path), **NEW_REPLAY}, **NEW)
    # Slots held at once (a slot rests a step between two people): 1, 2, 4, 6 from step 0; 3
    # takes 4's slot at step 7 (t = 1.75 s); 5 enters at step 13 while 1, 2, 3, 6 are there.
    assert env.unwrapped.num_slots == 5
    obs, _ = env.reset(seed=0)
    ep = env.unwrapped.episode
    assert obs["mask"].tolist() == [1, 1, 1, 1, 0]
    seen = set()
    for k in range(20):  # the robot stands at its start, away from everyone
        t = k * DT
        for slot in range(5):
            pid = int(ep.replay.window.pedestrian[k, slot])
            expected = _recorded(pid, t) if pid >= 0 else None
            assert ep.human_present[slot] == (expected is not None)
            assert bool(obs["mask"][slot]) == (expected is not None)
            if expected is not None:
                seen.add(pid)
                got = ep.world.positions[1 + slot]
                np.testing.assert_allclose(got, expected - NEW_ORIGIN, rtol=0, atol=1e-9)
        obs, _, terminated, truncated, _ = env.step(np.zeros(2))
        assert not terminated and truncated == (k == 19)  # the 5 s time limit
    assert seen == {1, 2, 3, 4, 5, 6}
    # Pedestrian 3 enters at step 7 (t = 1.75 s) in the slot 4 left (4 last seen at t = 1 s).
    assert ep.replay.window.pedestrian[7].tolist().count(3) == 1
    assert int(np.flatnonzero(ep.replay.window.pedestrian[7] == 3)[0]) == int(
        np.flatnonzero(ep.replay.window.pedestrian[0] == 4)[0]
    )


def test_the_robot_path_crosses_the_flow_through_its_busy_part(tmp_path):
    path = _new_recording(tmp_path / "street.txt")
    env = make(replay={"recording": str(path), **NEW_REPLAY}, **NEW)
    for seed in range(4):
        env.reset(seed=seed)
        start, goals = env.unwrapped.episode.routes[0]
        d = goals[0] - start
        # Everyone walks along x: the route runs along y, 8 m long, through the crowd.
        assert abs(d[0]) < 1e-12 and abs(abs(d[1]) - 8.0) < 1e-12
        middle = (start + goals[0]) / 2
        assert -3.5 <= middle[0] <= 3.5 and abs(middle[1]) <= 1.5
    # The shipped scenes: the route crosses the recorded velocities at a wide angle.
    for scene in SCENES:
        env = make(replay={"recording": scene})
        env.reset(seed=3)
        ep = env.unwrapped.episode
        w = ep.replay.window
        v = w.velocities[w.present[:-1] & w.present[1:]]
        v = v[np.hypot(v[:, 0], v[:, 1]) > 0.3]
        start, goals = ep.routes[0]
        u = (goals[0] - start) / np.linalg.norm(goals[0] - start)
        sines = np.abs(v @ np.array([-u[1], u[0]])) / np.hypot(v[:, 0], v[:, 1])
        # (A random direction gives 2/π ≈ 0.64; students003's plaza has flows in every
        # direction, the others one dominant axis.)
        assert sines.mean() > 0.75, scene


def _reference_positions(path: Path, start_step: int, steps: int, origin: np.ndarray):
    """The recording interpolated independently: {pedestrian id: (steps + 1, 2) positions with
    NaN where absent}, at the controller times of the window."""
    data = np.loadtxt(path)
    t = (data[:, 0] - data[0, 0]) / 10 * PERIOD
    times = (start_step + np.arange(steps + 1)) * DT
    out = {}
    for pid in np.unique(data[:, 1]):
        rows = data[:, 1] == pid
        tp = t[rows]
        pos = np.stack(
            [np.interp(times, tp, data[rows, 2]), np.interp(times, tp, data[rows, 3])], axis=1
        )
        pos[(times < tp[0] - 1e-9) | (times > tp[-1] + 1e-9)] = np.nan
        out[int(pid)] = pos - origin
    return out


@pytest.mark.parametrize("scene", ["biwi_hotel", "students003"])
def test_non_reactive_humans_equal_the_interpolated_recording(scene):
    env = make(replay={"recording": scene}, action_type="continuous")
    obs, _ = env.reset(seed=2)
    ep = env.unwrapped.episode
    w = ep.replay.window
    raw = np.loadtxt(SHIPPED / f"{scene}.txt")
    origin = (raw[:, 2:].min(axis=0) + raw[:, 2:].max(axis=0)) / 2
    np.testing.assert_array_equal(env.unwrapped.scenario.scene.origin_m, origin)
    ref = _reference_positions(SHIPPED / f"{scene}.txt", w.start_step, w.num_steps, origin)
    rng = np.random.default_rng(0)
    steps = 0
    while True:
        k = ep.steps
        here = {pid: p[k] for pid, p in ref.items() if np.isfinite(p[k]).all()}
        slots = ep.replay.window.pedestrian[k]
        assert {int(p) for p in slots[ep.human_present]} == set(here)
        for slot in np.flatnonzero(ep.human_present):
            got = ep.world.positions[1 + slot]
            assert np.abs(got - here[int(slots[slot])]).max() <= 1e-9
        absent = ~ep.human_present
        assert (obs["mask"][absent] == 0).all() and (obs["humans"][absent] == 0).all()
        # A random walk of the robot (it cannot move the recorded humans).
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
        steps += 1
        if terminated or truncated:
            break
    assert steps > 20


def test_a_shipped_scene_episode_runs_to_its_time_limit(tmp_path):
    env = make(replay={"recording": "crowds_zara01", "window_start_s": 10.0})
    env.reset(seed=0)
    ep = env.unwrapped.episode
    assert ep.replay.window.start_step == 40
    truncated = terminated = False
    n = 0
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(0)  # slowest speed, heading +x
        n += 1
    assert n <= 100 and (terminated or n == 100)


def test_recorded_humans_closer_than_two_radii_are_not_pushed_apart(tmp_path):
    # Pedestrians 1 and 6 walk 0.4 m apart (radii 0.3 m): positions stay the recording's.
    path = _new_recording(tmp_path / "close.txt")
    env = make(replay={"recording": str(path), **NEW_REPLAY}, **NEW)
    env.reset(seed=1)
    ep = env.unwrapped.episode
    s1 = int(np.flatnonzero(ep.replay.window.pedestrian[0] == 1)[0])
    s6 = int(np.flatnonzero(ep.replay.window.pedestrian[0] == 6)[0])
    for k in range(1, 19):
        env.step(np.zeros(2))
        for slot, pid in ((s1, 1), (s6, 6)):
            expected = _recorded(pid, k * DT) - NEW_ORIGIN
            assert np.abs(ep.world.positions[1 + slot] - expected).max() <= 1e-9


def _full_speed_at(d: np.ndarray) -> np.ndarray:
    """The continuous holonomic action moving at v_pref = 1 m/s along ``d`` (the action square
    is mapped radially onto the speed disc)."""
    return d / np.abs(d).max()


def test_the_robot_colliding_with_a_replayed_human_ends_the_episode(tmp_path):
    path = _new_recording(tmp_path / "hit.txt")
    env = make(replay={"recording": str(path), **NEW_REPLAY, "path_length_m": 4.0}, **NEW)
    env.reset(seed=0)
    ep = env.unwrapped.episode
    slot = int(np.flatnonzero(ep.replay.window.pedestrian[0] == 2)[0])
    for _ in range(19):
        d = ep.world.positions[1 + slot] - ep.world.positions[0]
        _, reward, terminated, truncated, info = env.step(_full_speed_at(d))
        if terminated:
            break
    assert terminated and info["collision"] and reward == -0.25
    # The replayed human was not pushed: still where the recording puts it.
    expected = _recorded(2, ep.steps * DT) - NEW_ORIGIN
    assert np.abs(ep.world.positions[1 + slot] - expected).max() <= 1e-9


@pytest.mark.parametrize("model", ["orca", "social_force"])
def test_reactive_humans_switch_when_the_robot_comes_close_and_not_before(tmp_path, model):
    path = _new_recording(tmp_path / "react.txt")
    radius = 2.0
    replay = {
        **NEW_REPLAY, "recording": str(path), "path_length_m": 4.0, "reactive": model,
        "reactive_radius_m": radius,
    }  # fmt: skip
    env = make(replay=replay, **NEW)
    env.reset(seed=0)
    ep = env.unwrapped.episode
    window = ep.replay.window
    slot = int(np.flatnonzero(window.pedestrian[0] == 2)[0])
    came_near = np.zeros(window.present.shape[1], dtype=bool)
    previous = window.pedestrian[0]
    switched_at = None
    for k in range(20):
        w = ep.world
        occupant = window.pedestrian[ep.steps]
        came_near &= occupant == previous  # a slot's next pedestrian starts afresh
        d = np.hypot(*(w.positions[1:] - w.positions[0]).T)
        came_near |= ep.human_present & (d <= radius)
        # Reactive exactly from the step the robot first comes within the radius, not before.
        assert ep.replay.reactive.tolist() == came_near.tolist()
        assert ep.human_policy_names == [model if e else "replay" for e in came_near]
        assert (w.kinematic_humans == ~came_near).all()
        if came_near.any():
            (policy,) = ep.human_policies
            assert policy.name == model
            assert policy.indices.tolist() == np.flatnonzero(came_near).tolist()
        else:
            assert ep.human_policies == ()
        if switched_at is None and came_near[slot]:
            switched_at = k
        previous = occupant
        if k == 19 or ep.progress[0].ended:
            break
        # Head for pedestrian 2 at full speed (it comes towards the robot too).
        env.step(_full_speed_at(w.positions[1 + slot] - w.positions[0]))
    assert switched_at is not None and switched_at > 2
    # It heads for the end of its recorded track, (-3, -0.5) in the recording's frame.
    np.testing.assert_allclose(ep.human_goals[slot], np.array([-3.0, -0.5]) - NEW_ORIGIN)


def test_reactive_off_nobody_switches_however_close(tmp_path):
    path = _new_recording(tmp_path / "off.txt")
    env = make(replay={"recording": str(path), **NEW_REPLAY}, **NEW)
    env.reset(seed=0)
    ep = env.unwrapped.episode
    slot = int(np.flatnonzero(ep.replay.window.pedestrian[0] == 2)[0])
    for _ in range(15):
        d = ep.world.positions[1 + slot] - ep.world.positions[0]
        _, _, terminated, _, _ = env.step(0.3 * d / np.linalg.norm(d))
        assert not ep.replay.reactive.any() and set(ep.human_policy_names) == {"replay"}
        if terminated:
            break


# ------------------------------------------------------------------ determinism, checks
def test_check_env_passes_and_episodes_are_deterministic_per_seed():
    for kwargs in ({}, {"replay": {"recording": "biwi_hotel", "reactive": "social_force"}}):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(make(**kwargs).unwrapped, skip_render_check=True)

    def rollout(seed, reactive):
        env = make(replay={"recording": "biwi_eth", "reactive": reactive})
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        chunks = [obs["humans"].tobytes(), env.unwrapped.episode.routes[0][0].tobytes()]
        for _ in range(60):
            obs, r, te, tr, _ = env.step(env.action_space.sample())
            chunks.append(
                obs["humans"].tobytes() + obs["robot"].tobytes() + np.float64(r).tobytes()
            )
            if te or tr:
                obs, _ = env.reset()
        return b"".join(chunks)

    for reactive in (None, "orca"):
        assert rollout(3, reactive) == rollout(3, reactive)
        assert rollout(3, reactive) != rollout(4, reactive)


def test_window_start_is_drawn_per_seed_or_fixed():
    env = make(replay={"recording": "biwi_eth"})
    starts = set()
    for seed in range(6):
        env.reset(seed=seed)
        starts.add(env.unwrapped.episode.replay.window.start_step)
    assert len(starts) > 1
    fixed = make(replay={"recording": "biwi_eth", "window_start_s": 12.5})
    for seed in range(3):
        fixed.reset(seed=seed)
        assert fixed.unwrapped.episode.replay.window.start_step == 50


def test_rendering_shows_present_humans_only(tmp_path):
    path = _new_recording(tmp_path / "render.txt")
    env = make(replay={"recording": str(path), **NEW_REPLAY}, render_mode="rgb_array", **NEW)
    env.reset(seed=0)
    for _ in range(8):
        env.step(np.zeros(2))
    state = env.unwrapped.render_state()
    ep = env.unwrapped.episode
    assert len(state.human_positions) == int(ep.human_present.sum()) == 4
    assert state.trails.shape[1] == 1 + 4 and set(state.human_policies) == {"replay"}
    frame = env.render()
    assert frame.shape == (640, 640, 3)


# ------------------------------------------------------------------ malformed recordings
@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0\t1\t0.0\t0.0\n10\t1\t0.4\n", r"bad\.txt, line 2: expected 4 columns .* got 3"),
        ("0\t1\t0.0\t0.0\n10\t1\tabc\t0.0\n", r"bad\.txt, line 2: column 'x_m' is not a number"),
        ("10\t1\t0.0\t0.0\n0\t1\t0.4\t0.0\n", r"bad\.txt, line 2: frame 0 comes after frame 10"),
        ("0\t1\t0.0\t0.0\n10\t1\tnan\t0.0\n", r"bad\.txt, line 2: column 'x_m' must be finite"),
        ("0\t1\t0.0\t0.0\n0\t1\t0.1\t0.0\n", r"line 2: pedestrian 1 appears twice in frame 0"),
        ("0\t1.5\t0.0\t0.0\n10\t1\t0.1\t0.0\n", r"line 1: column 'pedestrian_id' must be a whole"),
        ("0\t1\t0\t0\n10\t1\t1\t0\n25\t1\t2\t0\n", r"line 3: frame 25 is not on the common"),
        ("0\t-2\t0\t0\n10\t1\t1\t0\n", r"line 1: pedestrian_id must be >= 0, got -2"),
        (b"\xff\xfe0\t1\t0\t0\n", r"bad\.txt: not a text file"),
        ("0\t1\t0.0\t0.0\n", r"needs at least two distinct frames"),
        ("\n# nothing\n", r"no observations"),
    ],
)
def test_malformed_recordings_give_clear_errors(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    with pytest.raises(RecordingError, match=message):
        read_recording(path)
    with pytest.raises(RecordingError, match=message):  # and through the env
        make(replay={"recording": str(path)})


def test_bad_replay_arguments_are_rejected(tmp_path):
    with pytest.raises(FileNotFoundError, match="neither a shipped scene"):
        make(replay={"recording": str(tmp_path / "missing.txt")})
    with pytest.raises(ConfigError, match="reactive='rvo' is not valid"):
        make(replay={"reactive": "rvo"})
    with pytest.raises(ConfigError, match="unknown ReplayConfig key"):
        make(replay={"window_s": 30})
    with pytest.raises(ValueError, match="shorter than the episode's time limit"):
        make(replay={"window_length_s": 20.0})
    with pytest.raises(ValueError, match="window_start_s=0.3 must be a multiple"):
        make(replay={"window_start_s": 0.3})
    with pytest.raises(ValueError, match="num_humans=5: a replay env has one human slot"):
        make(num_humans=5)
    with pytest.raises(ValueError, match="context_shift is not supported"):
        make(context_shift=[{"from_goal": 0, "human_policy": "orca"}])


def test_a_recording_is_resampled_to_the_controller_rate():
    rec = parse_recording("0 7 0.0 0.0\n10 7 0.4 -0.8\n20 7 0.4 -0.8\n", name="tiny")
    (track,) = rec.tracks(DT)
    # Samples at 0, 0.4, 0.8 s; controller steps at 0, 0.25, 0.5, 0.75 s.
    assert track.pedestrian_id == 7 and track.first_step == 0
    np.testing.assert_allclose(
        track.positions,
        [[0.0, 0.0], [0.25, -0.5], [0.4, -0.8], [0.4, -0.8]],
        rtol=0,
        atol=1e-12,
    )


# ------------------------------------------------------------------ the world's mechanism
def test_kinematic_humans_overlap_freely_and_are_never_pushed():
    world = World(WorldConfig())
    # Two humans walking into each other head-on: kinematic, they pass through each other.
    start = [[2.0, 0.0], [2.7, 0.0]]
    v = np.array([[1.0, 0.0], [-1.0, 0.0]])
    world.reset([[0.0, -5.0]], [0.0], start, kinematic_humans=[True, True])
    for _ in range(3):
        out = world.step(np.array([[0.0, 0.0]]), v)
    np.testing.assert_allclose(out.positions[1:], [[2.75, 0.0], [1.95, 0.0]], rtol=0, atol=1e-12)
    # Without the flags they stop each other (pymunk contacts).
    world.reset([[0.0, -5.0]], [0.0], start)
    for _ in range(3):
        out = world.step(np.array([[0.0, 0.0]]), v)
    assert out.positions[2, 0] - out.positions[1, 0] > 0.55
    # The robot driven into a kinematic human collides, and the human is not pushed.
    world.reset([[0.0, 0.0]], [0.0], [[0.7, 0.0], [0.9, 0.0]], kinematic_humans=[True, True])
    v = np.array([[0.5, 0.0], [0.5, 0.0]])
    out = world.step(np.array([[1.0, 0.0]]), v)
    np.testing.assert_allclose(out.positions[1:], [[0.825, 0.0], [1.025, 0.0]], atol=1e-12)
    assert out.collided[0] and out.physics


def test_replay_config_defaults():
    cfg = ReplayConfig()
    assert (cfg.recording, cfg.window_length_s, cfg.window_start_s, cfg.reactive) == (
        "biwi_eth",
        30.0,
        None,
        None,
    )
    assert set(SCENES) == {p.stem for p in SHIPPED.glob("*.txt")}


def test_peek_equals_step_also_where_pedestrians_enter_and_leave(tmp_path):
    path = _new_recording(tmp_path / "peek.txt")
    env = make(replay={"recording": str(path), **NEW_REPLAY}, **NEW).unwrapped
    env.reset(seed=0)
    changes = 0
    for k in range(19):
        action = np.array([0.1, 0.0])
        before = env.episode.human_present.copy()
        obs, rewards, terminated, truncated, _ = env.peek([action])
        step_obs, reward, term, trunc, _ = env.step(action)
        for key in step_obs:
            assert obs[key][0].tobytes() == step_obs[key].tobytes(), (k, key)
        assert rewards[0] == reward and terminated[0] == term and truncated[0] == trunc
        changes += int((before != env.episode.human_present).any())
    assert changes >= 3  # 4 leaves, 3 enters, 5 enters, 3 leaves within the 19 steps


def test_the_robot_free_counterfactual_replays_the_recording_untouched(tmp_path):
    path = _new_recording(tmp_path / "cf.txt")
    replay = {
        **NEW_REPLAY, "recording": str(path), "path_length_m": 4.0, "reactive": "orca",
        "reactive_radius_m": 3.0,
    }  # fmt: skip
    env = make(replay=replay, counterfactual_metrics=True, **NEW)
    env.reset(seed=0)
    ep = env.unwrapped.episode
    assert ep.replay.reactive.any()  # someone within 3 m of the robot's start reacts at once
    slot = int(np.flatnonzero(ep.replay.window.pedestrian[0] == 2)[0])
    for _ in range(20):  # (the time limit: 20 steps)
        d = ep.world.positions[1 + slot] - ep.world.positions[0]
        _, _, terminated, truncated, info = env.step(_full_speed_at(d))
        if terminated or truncated:
            break
    assert ep.replay.reactive.any()  # the robot made someone react
    free = ep.counterfactual.run(ep.steps)
    assert not free.replay.reactive.any()  # without the robot nobody reacts ...
    window = free.replay.window
    here = window.present[free.steps]
    got = free.world.positions[1:][here]
    assert np.abs(got - window.positions[free.steps][here]).max() <= 1e-9  # ... or deviates
    assert info["metrics"]["human_delay_s"] is not None


def _digest(seed: int) -> str:
    """A hash of a seeded replay rollout (random actions, reactive ORCA)."""
    import hashlib

    env = make(replay={"recording": "crowds_zara01", "reactive": "orca"})
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    h = hashlib.sha256(obs["humans"].tobytes())
    for _ in range(40):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        h.update(obs["humans"].tobytes() + obs["robot"].tobytes() + np.float64(reward).tobytes())
        if terminated or truncated:
            obs, _ = env.reset()
    return h.hexdigest()


def test_replay_episodes_are_identical_across_processes():
    import subprocess
    import sys

    code = "from tests.envs.test_replay import _digest; print(_digest(5))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == _digest(5)


def test_pickled_mid_episode_continues_identically():
    import pickle

    env = make(replay={"recording": "biwi_hotel", "reactive": "social_force"})
    env.action_space.seed(1)
    env.reset(seed=1)
    for _ in range(10):
        env.step(env.action_space.sample())
    twin = pickle.loads(pickle.dumps(env))
    for k in range(30):
        action = env.action_space.sample()
        a, b = env.step(action), twin.step(action)
        for key in a[0]:
            assert a[0][key].tobytes() == b[0][key].tobytes(), (k, key)
        assert a[1:4] == b[1:4]
        if a[2] or a[3]:
            break


def test_a_sensor_never_reports_absent_pedestrians():
    env = make(replay={"recording": "crowds_zara01"}, sensor={"range_m": 6.0, "fov_rad": 3.0})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    ep = env.unwrapped.episode
    for _ in range(40):
        assert not (obs["mask"].astype(bool) & ~ep.human_present).any()
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()


@pytest.mark.parametrize("reactive", ["orca", "social_force"])
def test_vector_env_worlds_equal_single_envs_with_reactive_pedestrians(reactive):
    from gymnasium.vector import AutoresetMode

    from tests.envs.test_vector_env import run_both

    seen = run_both(
        "ReplayCrowd-v0", 3, 100, seed=2, autoreset_mode=AutoresetMode.NEXT_STEP,
        replay={"recording": "biwi_hotel", "reactive": reactive},
    )  # fmt: skip
    assert seen["ends"] > 0


# ------------------------------------------------------------------ entering onto the robot
def test_a_pedestrian_entering_onto_the_robot_is_held_back_until_clear():
    from socnav_envs.core.config import EnvConfig
    from socnav_envs.core.world import StepOutcome
    from socnav_envs.replay.crowd import ReplayCrowd
    from socnav_envs.replay.scene import ReplayWindow

    # One slot, 3 steps: absent at step 0, then recorded at (0, 0), (0, 0.2), (3, 0).
    park = np.array([[60.0, 0.0]])
    positions = np.array([park, [[0.0, 0.0]], [[0.0, 0.2]], [[3.0, 0.0]]])
    window = ReplayWindow(
        start_step=0,
        positions=positions,
        present=np.array([[False], [True], [True], [True]]),
        pedestrian=np.array([[-1], [7], [7], [7]]),
        goals=np.array([park, [[3.0, 0.0]], [[3.0, 0.0]], [[3.0, 0.0]]]),
        velocities=np.array([[[0.0, 0.0]], [[0.0, 0.8]], [[11.2, -0.8]]]),
        mean_speed_mps=np.ones((4, 1)),
        robot_start=np.zeros(2),
        robot_goal=np.array([0.0, 8.0]),
        park=park,
    )
    crowd = ReplayCrowd(window, EnvConfig(), ReplayConfig(recording="biwi_eth"))
    radii = np.array([0.3, 0.3])

    def step(robot_xy):
        out = StepOutcome(
            positions=np.array([robot_xy, park[0]]),
            velocities=np.zeros((2, 2)),
            robot_headings=np.zeros(1),
            min_human_distance=np.array([np.inf]),
            min_robot_distance=np.array([np.inf]),
            collided=np.array([False]),
            collided_with_robot=np.array([False]),
            physics=False,
        )
        settled, present = crowd.settle(out, 1, radii)
        crowd.commit(settled.positions[:1], settled.positions[1:], present)
        return settled, present

    # The robot stands where the pedestrian would appear: held back, parked, no collision.
    settled, present = step([0.0, 0.1])
    assert not present[0] and not crowd.present[0] and not settled.collided[0]
    np.testing.assert_array_equal(settled.positions[1], park[0])
    assert settled.min_human_distance[0] == np.inf
    # Still in the way at (0, 0.2): held again.
    settled, present = step([0.0, 0.3])
    assert not present[0] and not settled.collided[0]
    # Clear: it enters at its recorded place, 3 m − 0.6 m from the robot.
    settled, present = step([0.0, 0.0])
    assert present[0] and crowd.present[0]
    np.testing.assert_array_equal(settled.positions[1], [3.0, 0.0])
    assert settled.min_human_distance[0] == pytest.approx(2.4)
