"""Named options beyond the paper: input scale, stationary pairs, sampled copy speeds."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from socnav_agents.social.cli import main
from socnav_agents.social.datasets import TrackletDataset, build_dataset, stationary_pairs
from socnav_agents.social.network import (
    SocialModule,
    input_scale_from_tracklets,
    load_social_module,
    save_social_module,
)
from socnav_agents.social.orca_replay import OrcaReplayConfig, replay_scene
from socnav_agents.social.recordings import Scene, Track
from socnav_agents.social.tracklets import cut_tracklets, normalize
from socnav_agents.social.training import (
    evaluate_social_module,
    leave_one_scene_out,
    split_indices,
    train_social_module,
)

DATA = Path(__file__).parent / "data"


def _toy_dataset(n: int) -> TrackletDataset:
    rng = np.random.default_rng(0)
    t = np.arange(16) * 0.25
    paths = [
        rng.uniform(0.3, 1.6) * np.stack([t, np.sin(t * rng.uniform(1, 3))], 1) for _ in range(n)
    ]
    tracklets = normalize(np.stack([cut_tracklets(p)[0] for p in paths])).astype(np.float32)
    return TrackletDataset(
        tracklets,
        (np.arange(n) % 2).astype(np.int8),
        np.zeros(n, np.int32),
        np.arange(n, dtype=np.int32),
        ("toy",),
    )


def test_input_scale_is_applied_inside_the_module_and_saved(tmp_path):
    torch.manual_seed(0)
    module = SocialModule().eval()
    x = normalize(np.random.default_rng(0).normal(size=(6, 16, 4)))
    scale = np.array([2.0, 2.0, 0.5, 0.5], np.float32)
    unscaled = module.score(x)
    expected = module.score(x / scale)  # ones: no scaling
    module.set_input_scale(scale)
    np.testing.assert_allclose(module.score(x), expected, atol=1e-6)  # callers pass raw input
    path = save_social_module(module, tmp_path / "s.safetensors")
    loaded = load_social_module(path)
    torch.testing.assert_close(loaded.input_scale, torch.from_numpy(scale))
    np.testing.assert_allclose(loaded.score(x), expected, atol=1e-6)
    for bad in ([1.0, 1.0, 0.0, 1.0], [1.0, np.nan, 1.0, 1.0], [1.0, 1.0]):
        with pytest.raises(ValueError, match="input scale"):
            module.set_input_scale(np.array(bad))
    module.set_input_scale(None)
    np.testing.assert_allclose(module.score(x), unscaled, atol=1e-6)


def test_checkpoint_without_input_scale_loads_as_ones(tmp_path):
    """Checkpoints written before the buffer existed (the first bundled module) still load."""
    module = SocialModule()
    path = save_social_module(module, tmp_path / "old.safetensors")
    sidecar = json.loads(path.with_suffix(".json").read_text())
    tensors = {k: v for k, v in module.state_dict().items() if k != "input_scale"}
    save_file(tensors, str(path))
    del sidecar["tensors"]["input_scale"]
    sidecar["weights_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    path.with_suffix(".json").write_text(json.dumps(sidecar))
    loaded = load_social_module(path)
    torch.testing.assert_close(loaded.input_scale, torch.ones(4))


def test_input_scale_from_tracklets_pools_axes():
    t = np.zeros((2, 16, 4))
    t[0, :, 0] = 3.0  # x only
    t[1, :, 3] = 2.0  # v_y only
    scale = input_scale_from_tracklets(t)
    np.testing.assert_allclose(scale, [np.sqrt(9 / 4), np.sqrt(9 / 4), 1.0, 1.0])
    with pytest.raises(ValueError, match="all zero"):
        input_scale_from_tracklets(np.zeros((3, 16, 4)))


def test_standardize_inputs_sets_scale_of_fresh_module_only():
    ds = _toy_dataset(16)
    module, history = train_social_module(ds, epochs=1, progress=False, standardize_inputs=True)
    assert history.settings["standardize_inputs"] is True
    assert not torch.equal(module.input_scale, torch.ones(4))
    plain, _ = train_social_module(ds, epochs=1, progress=False, standardize_inputs=False)
    torch.testing.assert_close(plain.input_scale, torch.ones(4))
    kept = module.input_scale.clone()
    again, _ = train_social_module(
        ds, epochs=1, progress=False, module=module, standardize_inputs=True
    )
    torch.testing.assert_close(again.input_scale, kept)


def test_stationary_pairs_mask():
    t = np.arange(16) * 0.25
    walk = cut_tracklets(np.stack([t, 0 * t], 1))[0]  # 3.75 m
    stand = cut_tracklets(np.stack([0.001 * np.sin(t), 0 * t], 1))[0]  # jitter, < 2 cm
    human = normalize(np.stack([stand, stand, walk]))
    copies = normalize(np.stack([stand, walk, stand]))
    assert stationary_pairs(human, copies, 0.25).tolist() == [True, False, False]
    assert stationary_pairs(human, copies, 10.0).tolist() == [True, True, True]
    with pytest.raises(ValueError, match="one shape"):
        stationary_pairs(human, copies[:2], 0.25)


def test_build_dataset_drops_stationary_pairs_and_counts_them():
    full = build_dataset(DATA / "eth_small.txt")
    same = build_dataset(DATA / "eth_small.txt", drop_stationary_pairs_m=0.0)
    np.testing.assert_array_equal(same.tracklets, full.tracklets)
    # A huge threshold drops every pair whose human and copy both move less than it: all of them
    # except none -> the build refuses to return an empty scene.
    with pytest.raises(ValueError, match="stationary"):
        build_dataset(DATA / "eth_small.txt", drop_stationary_pairs_m=1e3)
    n = len(full) // 2
    path = np.linalg.norm(np.diff(full.tracklets[:, :, :2], axis=1), axis=-1).sum(1)
    threshold = float(np.sort(np.maximum(path[:n], path[n:]))[0]) + 1e-6  # exactly one pair
    ds = build_dataset(DATA / "eth_small.txt", drop_stationary_pairs_m=threshold)
    assert len(ds) == len(full) - 2
    assert ds.info["scenes"]["eth_small"]["dropped_stationary_pairs"] == 1
    assert ds.info["drop_stationary_pairs_m"] == threshold
    assert ds.counts()["eth_small"]["social"] == ds.counts()["eth_small"]["non_social"] == n - 1


def test_sampled_copy_speeds_are_seeded_and_bounded():
    config = OrcaReplayConfig(preferred_speed="sampled", seed=3)
    speeds = config.copy_speeds_mps(50)
    np.testing.assert_array_equal(
        speeds, OrcaReplayConfig(preferred_speed="sampled", seed=3).copy_speeds_mps(50)
    )
    assert speeds.min() >= 0.5 and speeds.max() <= 1.5 and speeds.std() > 0.1
    np.testing.assert_array_equal(OrcaReplayConfig().copy_speeds_mps(3), [1.0, 1.0, 1.0])
    t = np.arange(48)
    human = np.stack([0.5 * t, np.zeros(48)], axis=1)  # 2 m/s: every copy walks flat out
    tracks = tuple(
        Track(str(k), 0, human + [0, 100.0 * k], t * 0.25) for k in range(4)
    )  # far apart: no interaction
    copies = replay_scene(Scene("s", "", 0.25, 0.25, tracks, 0), config)
    for copy, v in zip(copies, config.copy_speeds_mps(4), strict=True):
        speed = np.linalg.norm(np.diff(copy, axis=0), axis=1) / 0.25
        np.testing.assert_allclose(speed[:8], v, atol=1e-3)
    with pytest.raises(ValueError, match="v_pref_range"):
        OrcaReplayConfig(preferred_speed="sampled", v_pref_range_mps=(1.5, 0.5))


def test_cli_options_reach_build_and_training(tmp_path, capsys):
    weights = tmp_path / "w.safetensors"
    argv = [
        "train", "--data", str(DATA / "eth_small.txt"), "--out", str(weights), "--epochs", "1",
        "--no-progress", "--standardize-inputs", "--preferred-speed", "sampled",
        "--v-pref-range", "0.6", "1.4", "--replay-seed", "5", "--drop-stationary-pairs", "0.01",
    ]  # fmt: skip
    assert main(argv) == 0
    meta = json.loads(weights.with_suffix(".json").read_text())["metadata"]
    assert meta["settings"]["standardize_inputs"] is True
    assert meta["build"]["replay"]["v_pref_range_mps"] == [0.6, 1.4]
    assert meta["build"]["replay"]["seed"] == 5
    assert meta["build"]["drop_stationary_pairs_m"] == 0.01
    assert not torch.equal(load_social_module(weights).input_scale, torch.ones(4))


def test_leave_one_scene_out_can_test_on_another_dataset():
    full = _toy_dataset(24)
    two = TrackletDataset(
        full.tracklets,
        full.labels,
        (np.arange(24) % 2).astype(np.int32),
        full.track_ids,
        ("a", "b"),
    )
    results = leave_one_scene_out(
        two.subset(np.arange(20)), test_dataset=two, epochs=1, progress=False
    )
    assert {name: r["n_tracklets"] for name, r in results.items()} == {"a": 12, "b": 12}
    only = leave_one_scene_out(two, scenes=["b"], epochs=1, progress=False)
    assert list(only) == ["b"]
    with pytest.raises(ValueError, match="unknown scene"):
        leave_one_scene_out(two, scenes=["c"], epochs=1, progress=False)


def test_keep_best_returns_the_best_validation_epoch():
    ds = _toy_dataset(64)
    last, h_last = train_social_module(ds, epochs=6, seed=2, progress=False, keep_best=False)
    best, h_best = train_social_module(ds, epochs=6, seed=2, progress=False, keep_best=True)
    assert h_last.epochs == h_best.epochs  # same run, only the returned module differs
    assert h_last.best_epoch == 6 and h_last.final_val_accuracy == h_last.last_val_accuracy
    accuracies = [e["val_accuracy"] for e in h_best.epochs]
    assert h_best.best_epoch == int(np.argmax(accuracies)) + 1
    assert h_best.final_val_accuracy == max(accuracies)
    _, val = split_indices(ds, 0.3, torch.Generator().manual_seed(2), "tracklet")
    scores = evaluate_social_module(best, ds.subset(val))["accuracy"]
    assert scores == pytest.approx(max(accuracies))
    assert h_best.settings["keep_best"] is True
