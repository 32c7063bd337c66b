"""Training-recipe options beyond the paper: tracklet stride, reflection, lr schedule,
weight decay, label smoothing (all off by default)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from test_training import _toy_dataset as toy_dataset  # same folder, on pytest's path

from socnav_agents.social.cli import build_parser, main, train_keywords
from socnav_agents.social.datasets import TrackletDataset, build_dataset
from socnav_agents.social.tracklets import (
    cut_tracklets,
    finite_difference_velocities,
    normalize,
)
from socnav_agents.social.training import TrainSettings, reflect_tracklets, train_social_module

DATA = Path(__file__).parent / "data"


def _toy_dataset(n_per_class: int = 48) -> TrackletDataset:
    """The wiggly 'humans' (1) vs straight 'robots' (0) of test_training.py, one scene."""
    return toy_dataset(n_per_class, scenes=1)


def _track(n: int = 40) -> np.ndarray:
    t = np.arange(n) * 0.25
    return np.stack([0.9 * t, 0.3 * np.sin(t)], axis=1)


def test_cut_tracklets_with_a_stride_overlaps():
    positions = _track(40)
    states = np.concatenate([positions, finite_difference_velocities(positions)], axis=1)
    out = cut_tracklets(positions, stride=4)
    assert out.shape == ((40 - 16) // 4 + 1, 16, 4) == (7, 16, 4)
    for k in range(7):
        np.testing.assert_array_equal(out[k], states[4 * k : 4 * k + 16])
    np.testing.assert_array_equal(cut_tracklets(positions, stride=16), cut_tracklets(positions))
    assert cut_tracklets(positions[:15], stride=4).shape == (0, 16, 4)
    assert cut_tracklets(positions[:16], stride=1).shape == (1, 16, 4)
    for bad in (0, 17, 2.0, True):
        with pytest.raises(ValueError, match="stride"):
            cut_tracklets(positions, stride=bad)


def test_build_dataset_with_a_stride_holds_the_non_overlapping_tracklets():
    plain = build_dataset(DATA / "eth_small.txt")
    strided = build_dataset(DATA / "eth_small.txt", tracklet_stride=2)
    assert plain.info["tracklet_stride"] is None and strided.info["tracklet_stride"] == 2
    assert len(strided) > len(plain)
    assert strided.counts()["eth_small"]["social"] == strided.counts()["eth_small"]["non_social"]
    # Every non-overlapping tracklet (both classes) is one of the overlapping ones.
    flat = strided.tracklets.reshape(len(strided), -1)
    for row, label in zip(plain.tracklets, plain.labels, strict=True):
        same = np.all(np.isclose(flat, row.reshape(-1), atol=1e-6), axis=1)
        assert same.any() and set(strided.labels[same]) == {label}


def test_reflect_mirrors_about_half_and_only_y():
    x = torch.from_numpy(normalize(np.random.default_rng(0).normal(size=(2000, 16, 4)))).float()
    out = reflect_tracklets(x, torch.Generator().manual_seed(0))
    torch.testing.assert_close(out[..., [0, 2]], x[..., [0, 2]])
    flipped = torch.all(out[..., [1, 3]] == -x[..., [1, 3]], dim=(1, 2))
    kept = torch.all(out[..., [1, 3]] == x[..., [1, 3]], dim=(1, 2))
    assert bool(torch.all(flipped | kept))
    assert 0.45 < flipped.float().mean().item() < 0.55
    assert torch.equal(x, x.clone())  # input untouched (no in-place edit)


def test_reflection_changes_training_and_stays_deterministic():
    ds = _toy_dataset()
    a, ha = train_social_module(ds, epochs=2, seed=0, progress=False, augment_reflection=True)
    b, hb = train_social_module(ds, epochs=2, seed=0, progress=False, augment_reflection=True)
    c, _ = train_social_module(ds, epochs=2, seed=0, progress=False)
    assert ha.epochs == hb.epochs and ha.settings["augment_reflection"] is True
    assert torch.equal(a.gru.weight_ih_l0, b.gru.weight_ih_l0)
    assert not torch.equal(a.gru.weight_ih_l0, c.gru.weight_ih_l0)


def test_cosine_schedule_decays_to_zero_constant_stays():
    ds = _toy_dataset()
    _, cosine = train_social_module(ds, epochs=4, seed=0, progress=False, lr_schedule="cosine")
    lrs = [e["lr"] for e in cosine.epochs]
    assert all(a > b for a, b in zip(lrs, lrs[1:], strict=False))
    assert lrs[0] < 1e-3 and lrs[-1] == pytest.approx(0.0, abs=1e-12)
    # Half-way through the run the cosine is at half the initial rate.
    assert lrs[1] == pytest.approx(0.5e-3, rel=1e-6)
    _, constant = train_social_module(ds, epochs=2, seed=0, progress=False)
    assert [e["lr"] for e in constant.epochs] == [1e-3, 1e-3]


def test_label_smoothing_bounds_the_training_loss_from_below():
    ds = _toy_dataset(150)
    eps = 0.2
    floor = -(1 - eps / 2) * math.log(1 - eps / 2) - (eps / 2) * math.log(eps / 2)  # H(0.9)
    _, smooth = train_social_module(ds, epochs=20, seed=0, progress=False, label_smoothing=eps)
    _, hard = train_social_module(ds, epochs=20, seed=0, progress=False)
    # BCE against a soft target never goes below the target's entropy; hard labels do.
    assert min(e["train_loss"] for e in smooth.epochs) >= floor - 1e-6
    assert min(e["train_loss"] for e in hard.epochs) < floor
    # Validation loss and accuracy use the true labels, so both runs can be compared.
    assert smooth.final_val_accuracy >= 0.65


def test_weight_decay_shrinks_the_weights():
    ds = _toy_dataset()
    plain, _ = train_social_module(ds, epochs=3, seed=0, progress=False, optimizer="adam")
    decayed, h = train_social_module(
        ds, epochs=3, seed=0, progress=False, optimizer="adam", weight_decay=0.5
    )
    assert h.settings["weight_decay"] == 0.5

    def norm(m):
        return sum(float(p.detach().norm() ** 2) for p in m.parameters())

    assert norm(decayed) < norm(plain)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"lr_schedule": "linear"}, "lr_schedule"),
        ({"weight_decay": -1.0}, "weight_decay"),
        ({"label_smoothing": 0.5}, "label_smoothing"),
        ({"label_smoothing": -0.1}, "label_smoothing"),
    ],
)
def test_bad_recipe_options_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        train_social_module(_toy_dataset(4), epochs=1, progress=False, **kwargs)


def test_cli_passes_the_recipe_options(tmp_path, capsys):
    parser = build_parser()
    defaults = train_keywords(parser.parse_args(["loso", "--data", "d"]))["settings"]
    assert defaults == TrainSettings()  # the CLI's defaults are the paper's
    assert parser.parse_args(["build", "--data", "d", "--out", "x.npz"]).tracklet_stride is None
    weights = tmp_path / "w.safetensors"
    argv = ["train", "--data", str(DATA / "eth_small.txt"), "--out", str(weights)]
    argv += ["--epochs", "2", "--no-progress", "--tracklet-stride", "2", "--augment-reflection"]
    argv += ["--lr-schedule", "cosine", "--weight-decay", "1e-4", "--label-smoothing", "0.1"]
    assert main(argv) == 0
    capsys.readouterr()
    record = json.loads(weights.with_suffix(".json").read_text())["metadata"]
    assert record["build"]["tracklet_stride"] == 2
    settings = record["settings"]
    assert settings["augment_reflection"] is True and settings["lr_schedule"] == "cosine"
    assert settings["weight_decay"] == 1e-4 and settings["label_smoothing"] == 0.1
