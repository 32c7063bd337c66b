"""Training: determinism, history, evaluation and leave-one-scene-out on tiny data."""

import dataclasses

import numpy as np
import pytest
import torch

from socnav_agents.social.datasets import TrackletDataset
from socnav_agents.social.network import SocialModuleConfig
from socnav_agents.social.tracklets import cut_tracklets, normalize
from socnav_agents.social.training import (
    TrainSettings,
    evaluate_social_module,
    leave_one_scene_out,
    split_indices,
    train_social_module,
)


def _toy_dataset(n_per_class: int = 48, scenes: int = 2) -> TrackletDataset:
    """Wiggly 'humans' (1) vs straight constant-speed 'robots' (0): easy to separate."""
    rng = np.random.default_rng(0)
    tracklets, labels = [], []
    t = np.arange(16) * 0.25
    for label in (1, 0):
        for _ in range(n_per_class):
            heading = rng.uniform(0, 2 * np.pi)
            direction = np.array([np.cos(heading), np.sin(heading)])
            if label:
                speed = rng.uniform(0.3, 1.6)
                side = 0.4 * np.sin(2 * t + rng.uniform(0, 6))
            else:
                speed, side = 1.0, np.zeros_like(t)
            normal = np.array([-direction[1], direction[0]])
            path = speed * t[:, None] * direction + side[:, None] * normal
            tracklets.append(cut_tracklets(path)[0])
            labels.append(label)
    n = len(labels)
    return TrackletDataset(
        normalize(np.array(tracklets)).astype(np.float32),
        np.array(labels, np.int8),
        (np.arange(n) % scenes).astype(np.int32),
        np.arange(n, dtype=np.int32),
        tuple(f"scene{i}" for i in range(scenes)),
    )


def test_training_is_deterministic_and_leaves_global_state():
    ds = _toy_dataset()
    torch.manual_seed(123)
    before = torch.get_rng_state()
    threads = torch.get_num_threads()
    a, ha = train_social_module(ds, epochs=3, seed=7, progress=False)
    assert torch.equal(torch.get_rng_state(), before)
    assert torch.get_num_threads() == threads
    b, hb = train_social_module(ds, epochs=3, seed=7, progress=False)
    c, _ = train_social_module(ds, epochs=3, seed=8, progress=False)
    assert ha.epochs == hb.epochs
    for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(pa, pb), name
    assert not torch.equal(a.gru.weight_ih_l0, c.gru.weight_ih_l0)
    assert ha.n_train + ha.n_val == len(ds) and ha.n_val == round(0.3 * len(ds))
    assert set(ha.epochs[0]) == {
        "epoch",
        "train_loss",
        "train_accuracy",
        "val_loss",
        "val_accuracy",
        "lr",
    }
    assert not a.training


def test_training_learns_the_toy_problem():
    ds = _toy_dataset(150)
    module, history = train_social_module(ds, epochs=20, seed=0, progress=False)
    assert history.final_val_accuracy >= 0.65  # measured 0.81 (seed 0)
    result = evaluate_social_module(module, ds)
    assert result["n_tracklets"] == len(ds) and result["accuracy"] >= 0.75  # measured 0.85
    assert set(result["per_file"]) == {"scene0", "scene1"}


def test_reference_preset_and_track_split_train():
    ds = _toy_dataset(16)
    config = SocialModuleConfig.from_preset("reference")
    module, history = train_social_module(
        ds, config=config, epochs=1, split="track", val_fraction=0.25, progress=False
    )
    assert module.gru.num_layers == 3 and history.n_val == 8


def test_split_indices_options():
    ds = _toy_dataset(10)
    g = torch.Generator().manual_seed(0)
    train, val = split_indices(ds, 0.3, g, "tracklet")
    assert len(val) == 6 and len(np.intersect1d(train, val)) == 0
    with pytest.raises(ValueError, match="val_fraction"):
        split_indices(ds, 1.0, g, "tracklet")
    with pytest.raises(ValueError, match="valid"):
        split_indices(ds, 0.3, g, "scene")


def test_leave_one_scene_out_reports_every_scene():
    ds = _toy_dataset(16, scenes=2)
    results = leave_one_scene_out(ds, epochs=1, progress=False)
    assert set(results) == {"scene0", "scene1"}
    for r in results.values():  # each held-out scene's 16 tracklets: accuracy = k / 16
        k = r["accuracy"] * 16
        assert r["n_tracklets"] == 16 and k == pytest.approx(round(k))


def test_train_settings_and_keywords_are_the_same_call():
    ds = _toy_dataset(8)
    recipe = TrainSettings(epochs=2, seed=3, optimizer="adam", keep_best=True)
    a, ha = train_social_module(ds, settings=recipe, progress=False)
    b, hb = train_social_module(
        ds, epochs=2, seed=3, optimizer="adam", keep_best=True, progress=False
    )
    base = TrainSettings(epochs=5, seed=3)  # keywords override the given settings:
    c, hc = train_social_module(
        ds, settings=base, optimizer="adam", keep_best=True, epochs=2, progress=False
    )
    for other in (b, c):
        for (name, pa), pb in zip(a.state_dict().items(), other.state_dict().values(), strict=True):
            assert torch.equal(pa, pb), name
    assert ha.settings == hb.settings == hc.settings == dataclasses.asdict(recipe)
    # The keys recorded in a sidecar's metadata["settings"] (the shipped module has these).
    assert list(ha.settings) == [
        "epochs", "batch_size", "lr", "optimizer", "val_fraction", "split", "seed",
        "augment_rotation", "standardize_inputs", "keep_best", "augment_reflection",
        "lr_schedule", "weight_decay", "label_smoothing",
    ]  # fmt: skip
    assert TrainSettings.from_dict(ha.settings) == recipe
    with pytest.raises(dataclasses.FrozenInstanceError):
        recipe.epochs = 3  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"epoch": 2}, r"unknown TrainSettings key\(s\) \['epoch'\]; valid keys: .*epochs"),
        ({"split": "scene"}, r"unknown split 'scene'; valid: \['tracklet', 'track'\]"),
        ({"val_fraction": 1.0}, "val_fraction must be in"),
        ({"batch_size": 0}, "batch_size must be >= 1"),
    ],
)
def test_bad_settings_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        train_social_module(_toy_dataset(4), progress=False, **kwargs)
    with pytest.raises(ValueError, match=message):
        TrainSettings.from_dict(kwargs)
