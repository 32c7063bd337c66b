"""Online context learning of the social module S (SOCSARL-OL spec, section 3, steps 1–5).

Two pieces, both independent of any robot policy:

* :class:`StateBuffer` — step 1: the robot and human positions of the current episode, one
  entry per control step. It also gives the robot's recent history for the candidate
  tracklets of the combination rule (``SOCSARL`` needs that too, without any learning).
* :class:`OnlineContextLearner` — steps 2–5: every ``tracklet_length`` steps it cuts the latest
  robot tracklet and one tracklet per visible human; every ``check_every`` robot tracklets it
  checks S on the last ``humans_factor × (number of humans)`` human tracklets labelled by their
  extra-distance ratio (ρ ≥ ``rho_threshold`` ⇒ social); when the binary accuracy is below
  ``accuracy_threshold`` it retrains S on all buffered human tracklets (ρ-labels) plus all
  buffered robot tracklets (labelled non-social), then clears both tracklet buffers. Every
  check is an :class:`AdaptationCheck`, every retrain an :class:`AdaptationEvent`.

Human identity: a human *is* its slot index in the observation (the env keeps a human in the
same slot for the whole episode; the mask marks real humans). A human tracklet is cut for a
slot only if that slot was real (mask 1) at every point of the window; a slot that was padded
at any point of the window gives no tracklet, so a human that left and a new one that took its
slot are never stitched together across a gap.

Velocities follow :mod:`socnav_agents.social.tracklets`: backward differences of the buffered
positions (``v_k = (p_k − p_{k−1}) / Δt``), using the point just before a window when the
buffer has it, otherwise the ``v_0 = v_1`` convention. This is the convention the offline
module was trained with and the one the candidate tracklets use.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections import deque
from typing import Any

import numpy as np
import torch

from socnav_agents.common.optim import check_optimizer, make_optimizer
from socnav_agents.social.network import SocialModule
from socnav_agents.social.tracklets import (
    OBSERVED_POINTS,
    SOCIAL_RHO_THRESHOLD,
    TIME_STEP_S,
    TRACKLET_LENGTH,
    finite_difference_velocities,
    normalize,
    social_labels,
)


class StateBuffer:
    """Step 1: robot and human positions of the current episode, one entry per step.

    Only the last ``capacity`` entries are kept (a tracklet plus the point before it, by
    default), so memory stays constant over arbitrarily long routes; :attr:`steps` counts every
    entry since the last :meth:`clear`.

    Args:
        time_step_s: Δt between entries (the control step, 0.25 s).
        capacity: entries kept (default ``TRACKLET_LENGTH + 1``).
    """

    def __init__(self, time_step_s: float = TIME_STEP_S, capacity: int = TRACKLET_LENGTH + 1):
        if capacity < 2:
            raise ValueError(f"capacity must be at least 2, got {capacity}")
        self.time_step_s = float(time_step_s)
        self.capacity = int(capacity)
        self._robot: deque[np.ndarray] = deque(maxlen=self.capacity)
        self._humans: deque[np.ndarray] = deque(maxlen=self.capacity)
        self._mask: deque[np.ndarray] = deque(maxlen=self.capacity)
        self.steps = 0

    def clear(self) -> None:
        self._robot.clear()
        self._humans.clear()
        self._mask.clear()
        self.steps = 0

    def __len__(self) -> int:
        return len(self._robot)

    def last_entry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The last entry's robot position (2,), human positions (N, 2) and mask (N,);
        ``None`` when empty."""
        if not self._robot:
            return None
        return self._robot[-1], self._humans[-1], self._mask[-1]

    def append(self, robot_xy: np.ndarray, humans_xy: np.ndarray, mask: np.ndarray) -> None:
        """Record one step: robot position (2,), human positions (N, 2), mask (N,) (m)."""
        robot_xy = np.asarray(robot_xy, dtype=np.float64).reshape(2)
        humans_xy = np.asarray(humans_xy, dtype=np.float64).reshape(-1, 2)
        mask = np.asarray(mask).astype(bool).reshape(-1)
        if len(mask) != len(humans_xy):
            raise ValueError(f"mask has {len(mask)} slots but humans has {len(humans_xy)}")
        if self._humans and len(self._humans[-1]) != len(humans_xy):
            raise ValueError(
                f"the observation's number of human slots changed within an episode "
                f"({len(self._humans[-1])} -> {len(humans_xy)}); call reset() between episodes"
            )
        if not (np.all(np.isfinite(robot_xy)) and np.all(np.isfinite(humans_xy[mask]))):
            raise ValueError("robot or human positions contain NaN or inf")
        self._robot.append(robot_xy.copy())
        self._humans.append(humans_xy.copy())
        self._mask.append(mask.copy())
        self.steps += 1

    def _with_velocities(self, positions: np.ndarray, n: int) -> np.ndarray:
        """The last ``n`` points of ``positions`` (K, 2) as (n, 4) with backward velocities."""
        states = np.concatenate(
            [positions, finite_difference_velocities(positions, self.time_step_s)], axis=1
        )
        return states[-n:]

    def robot_history(self, n: int = OBSERVED_POINTS) -> np.ndarray:
        """The last ``n`` robot states ``(x, y, v_x, v_y)`` (n, 4), oldest first.

        Raises:
            ValueError: fewer than ``n`` entries (the social term is then 0).
        """
        if len(self._robot) < n:
            raise ValueError(f"the buffer holds {len(self._robot)} robot state(s), need {n}")
        k = min(len(self._robot), n + 1)
        return self._with_velocities(np.array(list(self._robot)[-k:]), n)

    def robot_tracklet(self, length: int = TRACKLET_LENGTH) -> np.ndarray:
        """The latest robot tracklet (length, 4), world frame."""
        return self.robot_history(length)

    def human_tracklets(self, length: int = TRACKLET_LENGTH) -> tuple[np.ndarray, np.ndarray]:
        """One tracklet per human slot real at every point of the last ``length`` entries.

        Returns:
            ``(tracklets, slots)``: (K, length, 4) world-frame tracklets and their slot indices.
        """
        if len(self._humans) < length:
            raise ValueError(f"the buffer holds {len(self._humans)} step(s), need {length}")
        k = min(len(self._humans), length + 1)
        positions = np.array(list(self._humans)[-k:])  # (k, N, 2)
        masks = np.array(list(self._mask)[-k:])  # (k, N)
        window_real = masks[-length:].all(axis=0)
        out, slots = [], []
        for slot in np.flatnonzero(window_real):
            track = positions[:, slot]
            if k > length and not masks[0, slot]:  # the point before the window is padding
                track = track[1:]
            out.append(self._with_velocities(track, length))
            slots.append(slot)
        if not out:
            return np.zeros((0, length, 4)), np.zeros(0, dtype=np.int64)
        return np.stack(out), np.asarray(slots, dtype=np.int64)


@dataclasses.dataclass(frozen=True)
class AdaptationCheck:
    """One accuracy check of S on freshly labelled human tracklets (step 3–4).

    Attributes:
        episode: episode index (0-based, counted by ``reset``).
        step: control step within the episode (number of buffered states).
        total_step: control steps since the learner was built.
        accuracy: binary accuracy of S on the checked tracklets.
        num_checked: human tracklets checked (≤ ``humans_factor`` × humans).
        retrained: whether the check triggered a retrain.
    """

    episode: int
    step: int
    total_step: int
    accuracy: float
    num_checked: int
    retrained: bool


@dataclasses.dataclass(frozen=True)
class AdaptationEvent:
    """One online retrain of S (step 4–5).

    Attributes:
        episode: episode index (0-based).
        step: control step within the episode at which S was retrained.
        total_step: control steps since the learner was built.
        time_s: ``step`` in seconds of episode time (``step × Δt``).
        accuracy_before: binary accuracy on the checked human tracklets before retraining.
        accuracy_after: the same tracklets, after retraining.
        train_accuracy_before, train_accuracy_after: accuracy on the whole retrain data set.
        loss_before, loss_after: binary cross-entropy on the whole retrain data set.
        num_checked: human tracklets checked.
        num_human_tracklets: buffered human tracklets in the retrain set (ρ-labels).
        num_robot_tracklets: buffered robot tracklets in the retrain set (label 0).
        data_size: ``num_human_tracklets + num_robot_tracklets``.
        gradient_steps: optimiser steps taken.
        duration_s: wall-clock seconds the retrain took.
    """

    episode: int
    step: int
    total_step: int
    time_s: float
    accuracy_before: float
    accuracy_after: float
    train_accuracy_before: float
    train_accuracy_after: float
    loss_before: float
    loss_after: float
    num_checked: int
    num_human_tracklets: int
    num_robot_tracklets: int
    data_size: int
    gradient_steps: int
    duration_s: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class AdaptationSettings:
    """The settings of online context learning (steps 2–5), validated on construction.

    Attributes:
        tracklet_length: points per tracklet and steps between snapshots (16).
        check_every: M, robot tracklets between accuracy checks (3).
        humans_factor: N = ``humans_factor`` × (number of humans) tracklets checked (3). The
            number of humans is the number of real humans in the current observation.
        accuracy_threshold: retrain when the binary accuracy is below this (0.5).
        rho_threshold: ρ-label rule, social iff ρ ≥ this (0.9).
        lr: learning rate of the retrain (0.001).
        optimizer: a key of :data:`socnav_agents.common.optim.OPTIMIZERS` (``"rmsprop"``, the
            paper's; ``"sgd"`` without momentum). A fresh optimiser per retrain (no state
            carried from one retrain to the next).
        epochs: passes over the retrain set (1).
        batch_size: mini-batch size; ``None`` (default) = the whole set in one batch, i.e. the
            reference's one gradient step per epoch. Batches of one are skipped (batch norm).
        carry_over: keep adapted weights across episodes instead of restoring the initial ones.
        time_step_s: Δt between steps (0.25 s).
        seed: seed of the ``torch.Generator`` that shuffles mini-batches.
        num_threads: torch threads during a retrain (restored afterwards); ``None`` leaves them.
    """

    tracklet_length: int = TRACKLET_LENGTH
    check_every: int = 3
    humans_factor: int = 3
    accuracy_threshold: float = 0.5
    rho_threshold: float = SOCIAL_RHO_THRESHOLD
    lr: float = 1e-3
    optimizer: str = "rmsprop"
    epochs: int = 1
    batch_size: int | None = None
    carry_over: bool = False
    time_step_s: float = TIME_STEP_S
    seed: int = 0
    num_threads: int | None = 1

    def __post_init__(self) -> None:
        check_optimizer(self.optimizer)
        for name in ("tracklet_length", "check_every", "humans_factor", "epochs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.tracklet_length < 2:
            raise ValueError(f"tracklet_length must be at least 2, got {self.tracklet_length}")
        if self.batch_size is not None and self.batch_size < 2:
            raise ValueError(f"batch_size must be None (whole set) or >= 2, got {self.batch_size}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")


class OnlineContextLearner:
    """Steps 2–5 of online context learning around a live social module.

    Args:
        module: network S to adapt (used and modified in place; its initial weights are kept
            for :meth:`reset`).
        settings: the loop's :class:`AdaptationSettings` (default: the paper's values).
        logger: optional SB3 ``Logger``; each retrain records ``social/*`` keys and dumps at
            ``total_step``.
        **overrides: fields of :class:`AdaptationSettings` that replace those of ``settings``
            (``OnlineContextLearner(S, lr=0.5)``).
    """

    def __init__(
        self,
        module: SocialModule,
        settings: AdaptationSettings | None = None,
        *,
        logger: Any = None,
        **overrides: Any,
    ) -> None:
        settings = AdaptationSettings() if settings is None else settings
        if overrides:
            fields = [f.name for f in dataclasses.fields(AdaptationSettings)]
            unknown = sorted(set(overrides) - set(fields))
            if unknown:
                raise ValueError(
                    f"unknown OnlineContextLearner setting(s) {unknown}; valid: {', '.join(fields)}"
                )
            settings = dataclasses.replace(settings, **overrides)
        self.settings = settings
        self.module = module
        self.logger = logger
        self.generator = torch.Generator().manual_seed(settings.seed)
        self.initial_state = copy.deepcopy(module.state_dict())
        self.robot_tracklets: list[np.ndarray] = []
        self.human_tracklets: list[np.ndarray] = []
        self.checks: list[AdaptationCheck] = []
        self.events: list[AdaptationEvent] = []
        self.episode = 0
        self.total_steps = 0

    # ------------------------------------------------------------------ episode bookkeeping
    def reset(self, new_episode: bool = True) -> None:
        """Clear the tracklet buffers; restore S's initial weights unless ``carry_over``."""
        if not self.settings.carry_over:
            self.restore_initial_weights()
        self.robot_tracklets.clear()
        self.human_tracklets.clear()
        if new_episode and (self.checks or self.events or self.total_steps):
            self.episode += 1

    def restore_initial_weights(self) -> None:
        self.module.load_state_dict(self.initial_state)
        self.module.eval()

    # ------------------------------------------------------------------ the loop
    def after_step(self, buffer: StateBuffer, num_humans: int) -> AdaptationEvent | None:
        """Run steps 2–5 after the state of this step was appended to ``buffer``.

        Args:
            buffer: the episode's state buffer (step 1 is the caller's ``buffer.append``).
            num_humans: real humans in the current observation (sets N).

        Returns:
            The retrain event if S was retrained at this step, else ``None``.
        """
        self.total_steps += 1
        length = self.settings.tracklet_length
        if buffer.steps < length or buffer.steps % length:
            return None
        self.robot_tracklets.append(buffer.robot_tracklet(length))
        humans, _ = buffer.human_tracklets(length)
        self.human_tracklets.extend(humans)
        if len(self.robot_tracklets) % self.settings.check_every:
            return None
        return self.check(buffer.steps, num_humans)

    def predict_labels(self, tracklets: np.ndarray) -> np.ndarray:
        """S's binary class (probability > 0.5) of raw tracklets, independent of its output."""
        x = torch.from_numpy(normalize(tracklets).astype(np.float32))
        self.module.eval()
        with torch.inference_mode():
            return (self.module.logits(x) > 0).numpy().astype(np.int64)

    def check(self, step: int, num_humans: int) -> AdaptationEvent | None:
        """Steps 3–4: check S on the last N human tracklets; retrain if it is wrong."""
        n_check = self.settings.humans_factor * int(num_humans)
        if n_check == 0 or not self.human_tracklets:
            return None
        checked = np.stack(self.human_tracklets[-n_check:])
        labels = social_labels(checked, threshold=self.settings.rho_threshold)
        accuracy = float(np.mean(self.predict_labels(checked) == labels))
        retrain = accuracy < self.settings.accuracy_threshold
        self.checks.append(
            AdaptationCheck(self.episode, step, self.total_steps, accuracy, len(checked), retrain)
        )
        if not retrain:
            return None
        event = self.retrain(step, checked, labels, accuracy)
        self.robot_tracklets.clear()
        self.human_tracklets.clear()
        return event

    def retrain_set(self) -> tuple[np.ndarray, np.ndarray]:
        """All buffered human tracklets (ρ-labels) + robot tracklets (0), normalised."""
        human = np.stack(self.human_tracklets) if self.human_tracklets else np.zeros((0, 1, 4))
        robot = np.stack(self.robot_tracklets)
        human_labels = (
            social_labels(human, threshold=self.settings.rho_threshold) if len(human) else []
        )
        x = np.concatenate([human, robot]) if len(human) else robot
        y = np.concatenate([np.asarray(human_labels, np.int64), np.zeros(len(robot), np.int64)])
        return normalize(x), y

    def _loss_accuracy(self, x: torch.Tensor, y: torch.Tensor) -> tuple[float, float]:
        self.module.eval()
        with torch.inference_mode():
            logits = self.module.logits(x)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, y)
            accuracy = ((logits > 0).float() == y).float().mean()
        return float(loss), float(accuracy)

    def retrain(
        self, step: int, checked: np.ndarray, labels: np.ndarray, accuracy_before: float
    ) -> AdaptationEvent:
        """Step 4: BCE training of S on the buffered data; records and returns the event."""
        started = time.perf_counter()
        previous_threads = torch.get_num_threads()
        if self.settings.num_threads is not None:
            torch.set_num_threads(self.settings.num_threads)
        try:
            x_np, y_np = self.retrain_set()
            x = torch.from_numpy(x_np.astype(np.float32))
            y = torch.from_numpy(y_np.astype(np.float32))
            loss_before, train_acc_before = self._loss_accuracy(x, y)
            optimizer = make_optimizer(
                self.settings.optimizer, self.module.parameters(), lr=self.settings.lr
            )
            n = len(x)
            batch = n if self.settings.batch_size is None else min(self.settings.batch_size, n)
            steps = 0
            self.module.train()
            for _ in range(self.settings.epochs):
                order = (
                    torch.arange(n)
                    if self.settings.batch_size is None
                    else torch.randperm(n, generator=self.generator)
                )
                for start in range(0, n, batch):
                    idx = order[start : start + batch]
                    if len(idx) < 2:  # batch norm cannot train on a single sample
                        continue
                    optimizer.zero_grad()
                    loss = torch.nn.functional.binary_cross_entropy_with_logits(
                        self.module.logits(x[idx]), y[idx]
                    )
                    loss.backward()
                    optimizer.step()
                    steps += 1
            self.module.eval()
            loss_after, train_acc_after = self._loss_accuracy(x, y)
            accuracy_after = float(np.mean(self.predict_labels(checked) == labels))
        finally:
            torch.set_num_threads(previous_threads)
        n_robot = len(self.robot_tracklets)
        event = AdaptationEvent(
            episode=self.episode,
            step=step,
            total_step=self.total_steps,
            time_s=step * self.settings.time_step_s,
            accuracy_before=accuracy_before,
            accuracy_after=accuracy_after,
            train_accuracy_before=train_acc_before,
            train_accuracy_after=train_acc_after,
            loss_before=loss_before,
            loss_after=loss_after,
            num_checked=len(checked),
            num_human_tracklets=len(x) - n_robot,
            num_robot_tracklets=n_robot,
            data_size=len(x),
            gradient_steps=steps,
            duration_s=time.perf_counter() - started,
        )
        self.events.append(event)
        if self.logger is not None:
            for key, value in event.to_dict().items():
                if key not in ("episode", "total_step") and math.isfinite(float(value)):
                    self.logger.record(f"social/{key}", value)
            self.logger.record("social/retrains", len(self.events))
            self.logger.dump(self.total_steps)
        return event
