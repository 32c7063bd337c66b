"""Offline training and evaluation of the social module (SOCSARL-OL spec, section 3).

Paper recipe (all defaults): binary cross-entropy, RMSProp with learning rate 0.001, batch 32,
50 epochs, a random 70/30 train/validation split of the tracklets. The module returned is the
one after the last epoch (no early stopping, as in the paper; ``keep_best=True`` returns the
best validation epoch instead). Options beyond the paper, all off by default:
``standardize_inputs``, ``keep_best`` (epoch selection on the validation split),
``augment_rotation``, ``augment_reflection`` (mirror images), ``lr_schedule="cosine"``,
``weight_decay`` and ``label_smoothing``; the data set adds ``tracklet_stride`` (overlapping
training tracklets). Which of them raise leave-one-scene-out accuracy on ETH/UCY, and which the
bundled module uses, is recorded in docs/records/social_module.md.

Determinism: for a given seed, data split, initialisation and batch order come from one
``torch.Generator`` and a seeded, *forked* global torch RNG (the caller's RNG state is left
untouched); training runs with ``num_threads`` torch threads (default 1, restored afterwards)
so that results are reproducible on the same machine and software.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from socnav_agents.common.optim import check_optimizer, make_optimizer
from socnav_agents.social.datasets import TrackletDataset
from socnav_agents.social.network import (
    SocialModule,
    SocialModuleConfig,
    input_scale_from_tracklets,
)
from socnav_envs.core.config import config_from_dict

STANDARDIZE_INPUTS_DEFAULT = False
"""Default of ``train_social_module(standardize_inputs=...)`` (see docs/social.md)."""
KEEP_BEST_DEFAULT = False
"""Default of ``train_social_module(keep_best=...)`` (see docs/social.md)."""
AUGMENT_REFLECTION_DEFAULT = False
"""Default of ``train_social_module(augment_reflection=...)`` (see docs/social.md)."""
LR_SCHEDULE_DEFAULT = "constant"
"""Default of ``train_social_module(lr_schedule=...)`` (see docs/social.md)."""
LR_SCHEDULES = ("constant", "cosine")
"""``constant``: the paper's fixed learning rate. ``cosine``: the learning rate falls from ``lr``
to 0 along a half cosine over all optimiser steps of the run (our choice; the paper gives no
schedule), so the last epoch is a converged module rather than a draw from the epoch-to-epoch
spread."""
SPLITS = ("tracklet", "track")
"""``tracklet``: random tracklets (paper). ``track``: whole human tracks (and their copies) go
to one side, so no track is split between training and validation."""


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    """The training recipe of S (paper values by default); recorded in a module's sidecar as
    ``metadata["settings"]`` (``dataclasses.asdict``), read back with :meth:`from_dict`.

    Attributes:
        epochs: passes over the training set (50).
        batch_size: mini-batch size (32).
        lr: learning rate (0.001).
        optimizer: a key of :data:`socnav_agents.common.optim.OPTIMIZERS` (``"rmsprop"``;
            ``"sgd"`` has no momentum here).
        val_fraction: fraction held out for validation (0.3); 0 trains on everything.
        split: ``"tracklet"`` (paper) or ``"track"`` (see :data:`SPLITS`).
        seed: seed of the split, the initialisation and the batch order.
        augment_rotation: rotate every training tracklet (positions and velocities) by a fresh
            random angle each time it is drawn (not in the paper, default off). Both classes
            are rotation-symmetric, so this only removes scene-specific walking directions.
        standardize_inputs: for a *fresh* module, set its fixed input scale
            (:func:`~socnav_agents.social.network.input_scale_from_tracklets`) from the training
            split before training; it is saved with the weights and applied inside the module.
            Not in the paper (which does not say how inputs are scaled). A given ``module``
            keeps its own scale (retraining never changes what the inputs mean).
        keep_best: return the module of the epoch with the highest validation accuracy
            (earliest on ties; ``history.best_epoch``) instead of the last one. Needs
            validation data (ignored with ``val_fraction=0``). The paper does not say which
            epoch it kept; with its learning rate and batch norm validation accuracy swings by
            several points between consecutive epochs (docs/social.md).
        augment_reflection: mirror each training tracklet across its x axis with probability
            1/2, drawn afresh each time it is drawn (not in the paper).
        lr_schedule: a key of :data:`LR_SCHEDULES` (``"constant"``, the paper's; ``"cosine"``
            anneals to 0 over the run).
        weight_decay: L2 weight decay of the optimiser (0, the paper's; not in the paper).
        label_smoothing: ε in [0, 0.5): training targets become ``y (1 − ε) + ε / 2`` (0, the
            paper's). Validation loss and accuracy use the true labels.

    Raises:
        ValueError: a value out of range or an unknown name (listing the valid ones).
    """

    epochs: int = 50
    batch_size: int = 32
    lr: float = 1e-3
    optimizer: str = "rmsprop"
    val_fraction: float = 0.3
    split: str = "tracklet"
    seed: int = 0
    augment_rotation: bool = False
    standardize_inputs: bool = STANDARDIZE_INPUTS_DEFAULT
    keep_best: bool = KEEP_BEST_DEFAULT
    augment_reflection: bool = AUGMENT_REFLECTION_DEFAULT
    lr_schedule: str = LR_SCHEDULE_DEFAULT
    weight_decay: float = 0.0
    label_smoothing: float = 0.0

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError("epochs and batch_size must be >= 1 and lr > 0")
        check_optimizer(self.optimizer)
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.split not in SPLITS:
            raise ValueError(f"unknown split {self.split!r}; valid: {list(SPLITS)}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(
                f"unknown lr_schedule {self.lr_schedule!r}; valid: {list(LR_SCHEDULES)}"
            )
        if not 0.0 <= self.weight_decay < float("inf"):
            raise ValueError(f"weight_decay must be a finite number >= 0, got {self.weight_decay}")
        if not 0.0 <= self.label_smoothing < 0.5:
            raise ValueError(f"label_smoothing must be in [0, 0.5), got {self.label_smoothing}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainSettings:
        """Build from a dict (e.g. a sidecar's ``metadata["settings"]``), rejecting unknown
        keys with the list of valid ones."""
        return config_from_dict(cls, dict(data))


@dataclasses.dataclass
class TrainingHistory:
    """Per-epoch record of a training run.

    Attributes:
        epochs: one dict per epoch with ``epoch``, ``train_loss``, ``train_accuracy``,
            ``val_loss`` and ``val_accuracy`` (these two ``None`` without validation data) and
            ``lr``, the learning rate after the epoch's last step.
        n_train: training tracklets.
        n_val: validation tracklets.
        wall_time_s: duration of the whole run.
        settings: the hyper-parameters used.
        best_epoch: the (1-based) epoch whose module was returned.
    """

    epochs: list[dict[str, float | None]]
    n_train: int
    n_val: int
    wall_time_s: float
    settings: dict[str, Any]
    best_epoch: int | None = None

    @property
    def final_val_accuracy(self) -> float | None:
        """Validation accuracy of the module returned (the kept epoch; the last by default)."""
        if not self.epochs:
            return None
        if self.best_epoch is not None:
            return self.epochs[self.best_epoch - 1]["val_accuracy"]
        return self.epochs[-1]["val_accuracy"]

    @property
    def last_val_accuracy(self) -> float | None:
        """Validation accuracy after the last epoch."""
        return self.epochs[-1]["val_accuracy"] if self.epochs else None


@contextlib.contextmanager
def _torch_threads(num_threads: int | None) -> Iterator[None]:
    previous = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(num_threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def split_indices(
    dataset: TrackletDataset, val_fraction: float, generator: torch.Generator, split: str
) -> tuple[np.ndarray, np.ndarray]:
    """Random train/validation indices (``split`` in :data:`SPLITS`)."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; valid: {list(SPLITS)}")
    n = len(dataset)
    if split == "tracklet":
        order = torch.randperm(n, generator=generator).numpy()
        n_val = int(round(val_fraction * n))
        return np.sort(order[n_val:]), np.sort(order[:n_val])
    keys = dataset.scene_ids.astype(np.int64) * (1 << 32) + dataset.track_ids
    unique, inverse = np.unique(keys, return_inverse=True)
    order = torch.randperm(len(unique), generator=generator).numpy()
    val_groups = order[: int(round(val_fraction * len(unique)))]
    is_val = np.isin(inverse, val_groups)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _batches(n: int, batch_size: int, generator: torch.Generator | None, min_size: int):
    order = torch.randperm(n, generator=generator) if generator is not None else torch.arange(n)
    for start in range(0, n, batch_size):
        batch = order[start : start + batch_size]
        if len(batch) >= min_size:
            yield batch


def _rotate(tracklets: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Rotate each ``(L, 4)`` tracklet about its first point by a random angle."""
    angle = torch.rand(len(tracklets), generator=generator) * (2 * torch.pi)
    c, s = torch.cos(angle)[:, None], torch.sin(angle)[:, None]
    out = torch.empty_like(tracklets)
    for i in (0, 2):  # (x, y) and (vx, vy)
        a, b = tracklets[..., i], tracklets[..., i + 1]
        out[..., i] = c * a - s * b
        out[..., i + 1] = s * a + c * b
    return out


def reflect_tracklets(tracklets: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Mirror each ``(L, 4)`` tracklet across the x axis (y, v_y negated) with probability 1/2.

    A mirror image of a walk is as human (or as ORCA-like) as the walk itself; the reflection
    commutes with translation to the first point, and mirroring then rotating to the heading
    equals rotating then mirroring, so it is also a valid augmentation with
    ``rotation="heading"`` (where random rotations are a no-op).
    """
    flip = torch.rand(len(tracklets), generator=generator) < 0.5
    sign = torch.where(flip, -1.0, 1.0).to(tracklets.dtype)[:, None]
    out = tracklets.clone()
    out[..., 1] = out[..., 1] * sign
    out[..., 3] = out[..., 3] * sign
    return out


@torch.no_grad()
def _evaluate(module: SocialModule, x: torch.Tensor, y: torch.Tensor, batch_size: int = 4096):
    module.eval()
    loss_fn = nn.BCEWithLogitsLoss(reduction="sum")
    loss, correct = 0.0, 0
    for batch in _batches(len(x), batch_size, None, 1):
        logits = module.logits(x[batch])
        loss += float(loss_fn(logits, y[batch]))
        correct += int(((logits > 0).float() == y[batch]).sum())
    return loss / max(len(x), 1), correct / max(len(x), 1)


def train_social_module(
    dataset: TrackletDataset,
    *,
    settings: TrainSettings | None = None,
    config: SocialModuleConfig | None = None,
    num_threads: int | None = 1,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    module: SocialModule | None = None,
    **overrides: Any,
) -> tuple[SocialModule, TrainingHistory]:
    """Train network S on a :class:`TrackletDataset` with binary cross-entropy.

    ``train_social_module(ds, settings=TrainSettings(epochs=5))`` and
    ``train_social_module(ds, epochs=5)`` are the same call: keyword arguments named after
    :class:`TrainSettings` fields override ``settings`` (default: the paper's recipe).

    Args:
        dataset: normalised tracklets with 0/1 labels.
        settings: the training recipe (:class:`TrainSettings`; default its defaults).
        config: architecture (default: the paper preset); ignored when ``module`` is given.
        num_threads: torch threads during training (restored afterwards); None leaves them.
        progress: show a tqdm bar over epochs (validation accuracy in its postfix).
        log: optional callable receiving one line per epoch.
        module: continue training this module instead of a fresh one.
        **overrides: :class:`TrainSettings` fields (``epochs``, ``lr``, ``optimizer``, ...).

    Returns:
        ``(module, history)``; the module is in eval mode. ``history.settings`` is
        ``dataclasses.asdict`` of the recipe used.

    Raises:
        ValueError: a bad recipe value, an unknown keyword (the valid ones are listed) or
            fewer than 2 tracklets.
    """
    base = settings if settings is not None else TrainSettings()
    recipe = TrainSettings.from_dict({**base.to_dict(), **overrides}) if overrides else base
    if len(dataset) < 2:
        raise ValueError(f"need at least 2 tracklets to train, got {len(dataset)}")
    started = time.perf_counter()
    records: list[dict[str, float | None]] = []
    with _torch_threads(num_threads), torch.random.fork_rng(devices=[]):
        torch.manual_seed(recipe.seed)
        generator = torch.Generator().manual_seed(recipe.seed)
        train_idx, val_idx = split_indices(dataset, recipe.val_fraction, generator, recipe.split)
        x = torch.from_numpy(np.ascontiguousarray(dataset.tracklets, dtype=np.float32))
        y = torch.from_numpy(dataset.labels.astype(np.float32))
        x_train, y_train = x[train_idx], y[train_idx]
        x_val, y_val = x[val_idx], y[val_idx]
        if module is None:
            module = SocialModule(config)
            if recipe.standardize_inputs:
                module.set_input_scale(input_scale_from_tracklets(x_train))
        opt = make_optimizer(
            recipe.optimizer, module.parameters(), lr=recipe.lr, weight_decay=recipe.weight_decay
        )
        loss_fn = nn.BCEWithLogitsLoss()
        # Batch norm cannot normalise a batch of one: such a trailing batch is skipped.
        min_size = 2 if module.config.batch_norm else 1
        scheduler = None
        if recipe.lr_schedule == "cosine":
            # The loop's own batching (without shuffling, which does not change the count).
            steps_per_epoch = sum(
                1 for _ in _batches(len(x_train), recipe.batch_size, None, min_size)
            )
            scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(
                opt, T_max=max(steps_per_epoch * recipe.epochs, 1)
            )
        targets = y_train * (1.0 - recipe.label_smoothing) + 0.5 * recipe.label_smoothing
        best: tuple[float, int, dict[str, torch.Tensor]] | None = None
        bar = tqdm(range(1, recipe.epochs + 1), desc="train S", unit="epoch", disable=not progress)
        for epoch in bar:
            module.train()
            total, correct, seen = 0.0, 0, 0
            for batch in _batches(len(x_train), recipe.batch_size, generator, min_size):
                inputs = x_train[batch]
                if recipe.augment_rotation:
                    inputs = _rotate(inputs, generator)
                if recipe.augment_reflection:
                    inputs = reflect_tracklets(inputs, generator)
                logits = module.logits(inputs)
                loss = loss_fn(logits, targets[batch])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                if scheduler is not None:
                    scheduler.step()
                total += loss.item() * len(batch)
                correct += int(((logits.detach() > 0).float() == y_train[batch]).sum())
                seen += len(batch)
            record: dict[str, float | None] = {
                "epoch": epoch,
                "train_loss": total / max(seen, 1),
                "train_accuracy": correct / max(seen, 1),
                "val_loss": None,
                "val_accuracy": None,
                "lr": opt.param_groups[0]["lr"],
            }
            if len(x_val):
                record["val_loss"], record["val_accuracy"] = _evaluate(module, x_val, y_val)
                if recipe.keep_best and (best is None or record["val_accuracy"] > best[0]):
                    state = {k: v.detach().clone() for k, v in module.state_dict().items()}
                    best = (record["val_accuracy"], epoch, state)
            records.append(record)
            shown = {"loss": f"{record['train_loss']:.3f}"}
            if record["val_accuracy"] is not None:
                shown["val_acc"] = f"{record['val_accuracy']:.3f}"
            bar.set_postfix(shown)
            if log is not None:
                line = (
                    f"epoch {epoch:3d}/{recipe.epochs}  train loss {record['train_loss']:.4f}  "
                    f"train acc {record['train_accuracy']:.4f}"
                )
                if record["val_accuracy"] is not None:
                    line += (
                        f"  val loss {record['val_loss']:.4f}  val acc {record['val_accuracy']:.4f}"
                    )
                log(line)
        bar.close()
    best_epoch = recipe.epochs
    if best is not None:
        module.load_state_dict(best[2])
        best_epoch = best[1]
    module.eval()
    history = TrainingHistory(
        records,
        len(train_idx),
        len(val_idx),
        time.perf_counter() - started,
        recipe.to_dict(),
        best_epoch,
    )
    return module, history


def evaluate_social_module(module: SocialModule, dataset: TrackletDataset) -> dict[str, Any]:
    """Binary accuracy (probability ≥ 0.5 ⇒ social) overall and per scene.

    Returns:
        ``{"accuracy", "n_tracklets", "per_file": {scene: {"accuracy", "n_tracklets"}}}``.
    """
    if len(dataset) == 0:
        raise ValueError("cannot evaluate on an empty data set")
    probs = np.concatenate(
        [module.score(dataset.tracklets[i : i + 4096]) for i in range(0, len(dataset), 4096)]
    )
    if module.config.output == "binary":
        predicted = probs.astype(np.int64)
    else:
        predicted = (probs >= 0.5).astype(np.int64)
    correct = predicted == dataset.labels
    per_file = {}
    for index, name in enumerate(dataset.scene_names):
        mask = dataset.scene_ids == index
        if mask.any():
            per_file[name] = {
                "accuracy": float(correct[mask].mean()),
                "n_tracklets": int(mask.sum()),
            }
    return {"accuracy": float(correct.mean()), "n_tracklets": len(dataset), "per_file": per_file}


def leave_one_scene_out(
    dataset: TrackletDataset,
    *,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    test_dataset: TrackletDataset | None = None,
    scenes: list[str] | tuple[str, ...] | None = None,
    **train_kwargs: Any,
) -> dict[str, dict[str, Any]]:
    """Train on all scenes but one and test on the held-out one, for every scene.

    Args:
        dataset: the full data set (at least two scenes).
        progress: tqdm bars during each training.
        log: optional callable receiving one line per held-out scene.
        test_dataset: take the held-out scene from this data set instead (matched by scene
            name), e.g. the full data set when ``dataset`` had its stationary pairs dropped, so
            that held-out accuracy is measured on every tracklet of the scene.
        scenes: hold out only these scenes (default: every scene), e.g. to run the folds in
            parallel processes.
        **train_kwargs: passed to :func:`train_social_module` (same recipe as the shipped
            module by default: the 70/30 split is applied to the training scenes).

    Returns:
        ``{scene: {"accuracy", "n_tracklets", "val_accuracy", "wall_time_s"}}`` (held-out
        accuracy; ``val_accuracy`` is on the training scenes' validation split); with
        ``test_dataset`` also ``accuracy_own_data`` / ``n_tracklets_own_data``, the held-out
        scene as it is in ``dataset``.
    """
    present = [n for i, n in enumerate(dataset.scene_names) if np.any(dataset.scene_ids == i)]
    if len(present) < 2:
        raise ValueError("leave-one-scene-out needs at least two scenes")
    if scenes is not None:
        unknown = sorted(set(scenes) - set(present))
        if unknown:
            raise ValueError(f"unknown scene(s) {unknown}; scenes: {present}")
        present = [n for n in present if n in scenes]
    results = {}
    for name in present:
        held = dataset.scene_ids == dataset.scene_names.index(name)
        module, history = train_social_module(
            dataset.subset(~held), progress=progress, **train_kwargs
        )
        own = evaluate_social_module(module, dataset.subset(held))
        scores = (
            own
            if test_dataset is None
            else evaluate_social_module(module, test_dataset.scene(name))
        )
        results[name] = {
            "accuracy": scores["accuracy"],
            "n_tracklets": scores["n_tracklets"],
            "val_accuracy": history.final_val_accuracy,
            "wall_time_s": history.wall_time_s,
        }
        if test_dataset is not None:
            results[name]["accuracy_own_data"] = own["accuracy"]
            results[name]["n_tracklets_own_data"] = own["n_tracklets"]
        if log is not None:
            log(
                f"held out {name}: accuracy {scores['accuracy']:.4f} "
                f"({scores['n_tracklets']} tracklets)"
            )
    return results
