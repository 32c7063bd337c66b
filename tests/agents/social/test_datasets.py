"""ORCA copies, data-set build and its .npz format."""

import dataclasses
from pathlib import Path

import numpy as np
import pyrvo
import pytest

from socnav_agents.social.datasets import (
    DatasetError,
    TrackletDataset,
    build_dataset,
    load_dataset,
)
from socnav_agents.social.orca_replay import OrcaReplayConfig, replay_scene
from socnav_agents.social.recordings import Scene, Track, load_eth_ucy
from socnav_agents.social.tracklets import finite_difference_velocities

DATA = Path(__file__).parent / "data"


def _scene(*tracks: Track) -> Scene:
    return Scene("synthetic", "", 0.25, 0.25, tuple(tracks), 0)


def _track(pid, start_step, positions):
    positions = np.asarray(positions, float)
    times = (start_step + np.arange(len(positions))) * 0.25
    return Track(pid, start_step, positions, times)


def _brute_force_replay(scene: Scene, config: OrcaReplayConfig) -> list[np.ndarray]:
    """One simulator per copy: the copy plus the other recorded humans (the obvious way)."""
    out = []
    for i, track in enumerate(scene.tracks):
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(0.25)
        sim.set_agent_defaults(
            config.neighbor_dist_m,
            config.max_neighbors,
            config.time_horizon_s,
            config.time_horizon_obst_s,
            config.radius_m,
            config.speed_limit_mps,
        )
        v0 = finite_difference_velocities(track.positions)
        me = sim.add_agent(tuple(track.positions[0]))
        sim.set_agent_velocity(me, tuple(v0[0]))
        others = []
        for j, other in enumerate(scene.tracks):
            if j != i:
                agent = sim.add_agent((1e4 + 10 * j, 1e4))
                sim.set_agent_max_neighbors(agent, 0)
                others.append((other, agent, finite_difference_velocities(other.positions)))
        positions = [track.positions[0]]
        n = len(track.positions)
        for local in range(n - 1):
            step = track.start_step + local
            for other, agent, vel in others:
                if other.start_step <= step < other.end_step:
                    k = step - other.start_step
                    sim.set_agent_position(agent, tuple(other.positions[k]))
                    sim.set_agent_velocity(agent, tuple(vel[k]))
                else:
                    sim.set_agent_position(agent, (1e4 + 10 * agent, 1e4))
                    sim.set_agent_velocity(agent, (0.0, 0.0))
            due = min((local // 16 + 1) * 16, n - 1)
            offset = track.positions[due] - positions[-1]
            dist = np.linalg.norm(offset)
            if config.preferred_speed == "match":
                speed = min(dist / ((due - local) * 0.25), config.speed_limit_mps)
                pref = offset / dist * speed if dist > 1e-9 else np.zeros(2)
            else:
                pref = offset * config.v_pref_mps / max(dist, 1.0)
            sim.set_agent_pref_velocity(me, tuple(pref))
            sim.do_step()
            p = sim.get_agent_position(me)
            positions.append(np.array([p.x, p.y]))
        out.append(np.array(positions))
    return out


def test_lone_copy_reaches_the_human_way_points_in_match_mode():
    t = np.arange(40)
    human = np.stack([0.1 * t + 0.02 * np.sin(t), 0.3 * np.sin(t / 6)], axis=1)
    match = OrcaReplayConfig(preferred_speed="match")
    (copy,) = replay_scene(_scene(_track("a", 3, human)), match)
    assert copy.shape == human.shape
    np.testing.assert_allclose(copy[0], human[0])
    np.testing.assert_allclose(copy[[16, 32, 39]], human[[16, 32, 39]], atol=1e-4)
    # Between way-points the copy moves straight at constant velocity (no neighbours).
    np.testing.assert_allclose(np.diff(copy[:17], n=2, axis=0), 0.0, atol=1e-4)


def test_constant_mode_copy_walks_at_v_pref_and_waits_at_goals():
    t = np.arange(48)
    human = np.stack([0.125 * t, np.zeros(48)], axis=1)  # 0.5 m/s: the copy (1 m/s) is faster
    (copy,) = replay_scene(_scene(_track("a", 0, human)))
    speed = np.linalg.norm(np.diff(copy, axis=0), axis=1) / 0.25
    assert speed.max() <= 1.0 + 1e-4
    np.testing.assert_allclose(speed[:4], 1.0, atol=1e-4)  # full speed towards the first goal
    assert speed[12:16].max() < 0.2  # ... then slows down near it before the goal moves on
    np.testing.assert_allclose(copy[-1], human[-1], atol=0.05)


def test_copy_avoids_recorded_human_which_does_not_react():
    t = np.arange(32)
    a = np.stack([-4 + 0.25 * t, np.zeros(32)], axis=1)  # 1 m/s along +x
    b = np.stack([4 - 0.25 * t, np.zeros(32)], axis=1)  # head-on, 1 m/s along -x
    copies = replay_scene(_scene(_track("a", 0, a), _track("b", 0, b)))
    gap = np.linalg.norm(copies[0] - b, axis=1)  # copy of a vs recorded b
    assert gap.min() > 0.5  # ORCA keeps (about) 2 radii = 0.6 m, humans a and b collide
    assert np.abs(copies[0][:, 1]).max() > 0.1  # it swerved


@pytest.mark.parametrize("mode", ["constant", "match"])
def test_one_simulator_worlds_match_one_simulator_per_copy(mode):
    scene = load_eth_ucy(DATA / "eth_small.txt")
    config = OrcaReplayConfig(preferred_speed=mode)
    fast = replay_scene(scene, config)
    slow = _brute_force_replay(scene, config)
    for f, s in zip(fast, slow, strict=True):
        np.testing.assert_allclose(f, s, atol=2e-3)  # RVO2 computes in float32


def test_build_dataset_labels_counts_and_npz_round_trip(tmp_path):
    ds = build_dataset(DATA / "eth_small.txt")
    assert ds.scene_names == ("eth_small",)
    assert ds.tracklets.shape[1:] == (16, 4) and ds.tracklets.dtype == np.float32
    np.testing.assert_array_equal(ds.tracklets[:, 0, :2], 0.0)  # normalised per tracklet
    counts = ds.counts()["eth_small"]
    assert counts["social"] == counts["non_social"] == 4  # 21, 21, 18, 20 points: 1 each
    # Paper polarity: humans (first half) are social.
    assert ds.labels[: counts["social"]].tolist() == [1] * 4
    inverted = build_dataset(DATA / "eth_small.txt", label_polarity="reference")
    np.testing.assert_array_equal(inverted.labels, 1 - ds.labels)
    loaded = load_dataset(ds.save(tmp_path / "ds.npz"))
    for name in ("tracklets", "labels", "scene_ids", "track_ids"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(ds, name))
    assert loaded.scene_names == ds.scene_names and loaded.info == ds.info


def test_copy_sampling_options():
    a = build_dataset(DATA / "eth_small.txt", copy_sampling="as_recorded")
    b = build_dataset(DATA / "eth_small.txt", copy_sampling="simulated")
    human = a.labels == 1
    np.testing.assert_array_equal(a.tracklets[human], b.tracklets[human])
    assert not np.array_equal(a.tracklets[~human], b.tracklets[~human])
    with pytest.raises(ValueError, match="valid"):
        build_dataset(DATA / "eth_small.txt", copy_sampling="nope")


def test_load_dataset_validation(tmp_path):
    ds = build_dataset(DATA / "eth_small.txt")
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "none.npz")
    path = tmp_path / "bad.npz"
    np.savez(path, tracklets=ds.tracklets)
    with pytest.raises(DatasetError, match="missing"):
        load_dataset(path)
    arrays = {
        "tracklets": ds.tracklets,
        "labels": ds.labels,
        "scene_ids": ds.scene_ids,
        "track_ids": ds.track_ids,
        "scene_names": np.array(ds.scene_names),
        "header": np.array('{"format": "socnav.social_tracklets", "version": 1, "info": {}}'),
    }
    np.savez(path, **{**arrays, "labels": ds.labels.astype(np.int8) * 2})
    with pytest.raises(DatasetError, match="0 or 1"):
        load_dataset(path)
    np.savez(path, **{**arrays, "scene_names": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(DatasetError):  # object arrays would need pickle: refused
        load_dataset(path)
    shifted = ds.tracklets.copy()
    shifted[..., :2] += 1.0
    with pytest.raises(DatasetError, match="normalised"):
        dataclasses.replace(ds, tracklets=shifted)
    with pytest.raises(DatasetError, match="NaN"):
        TrackletDataset(
            np.full((1, 16, 4), np.nan, np.float32),
            np.zeros(1, np.int8),
            np.zeros(1, np.int32),
            np.zeros(1, np.int32),
            ("x",),
        )
