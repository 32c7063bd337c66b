"""The social module S: a GRU classifier over tracklets (SOCSARL-OL spec, section 3).

S(T) ∈ [0, 1] is the probability that tracklet ``T`` (16 points of ``(x, y, v_x, v_y)``,
normalised to its own first point, metres and m/s) is *social*, i.e. human-like.

Architecture: GRU (input 4, hidden 16) over the 16 points; its last hidden state (top layer)
goes through four fully connected layers ``16 → 80 → 40 → 20 → 1`` with ReLU after the first
three, then a sigmoid. Two presets:

=============  ==========  ===========  ===========
preset         GRU layers  GRU dropout  batch norm
=============  ==========  ===========  ===========
``paper``      1           0            yes (Linear → BatchNorm1d → ReLU)
``reference``  3           0.5          no
=============  ==========  ===========  ===========

Output modes: ``"probability"`` (the sigmoid, default) or ``"binary"`` (the rounded 0/1 class of
the reference code).

Input scale (our choice; the paper does not specify input scaling): a fixed per-feature divisor
``input_scale`` (a ``(4,)`` buffer, stored with the weights) applied inside :meth:`logits`, so
callers always pass raw normalised tracklets in metres and m/s. All ones (no scaling) for a fresh
module and for checkpoints written before the buffer existed; :func:`input_scale_from_tracklets`
computes it from a training set (one RMS shared by ``x, y`` and one by ``v_x, v_y``).

Checkpoints are a ``.safetensors`` file (weights) plus a ``.json`` sidecar (the config, the
tensor names and shapes and the weights' SHA-256), both validated on load by the shared helpers
of :mod:`socnav_agents.common.checkpoints`; nothing is unpickled.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from socnav_agents.common.checkpoints import (
    PRETRAINED_DIR,
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
)
from socnav_agents.social.tracklets import (
    OBSERVED_POINTS,
    STATIONARY_PATH_M,
    TRACKLET_LENGTH,
    normalize,
)
from socnav_envs.core.config import config_from_dict

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"num_layers": 1, "gru_dropout": 0.0, "batch_norm": True},
    "reference": {"num_layers": 3, "gru_dropout": 0.5, "batch_norm": False},
}
"""Preset name → the config fields it sets (everything else is shared)."""
OUTPUT_MODES = ("probability", "binary")
CHECKPOINT_FORMAT = "socnav.social_module"
CHECKPOINT_VERSION = 1
PRETRAINED_WEIGHTS = PRETRAINED_DIR / "social_module.safetensors"
"""The bundled module shipped with the package (trained on ETH/UCY, see docs/social.md)."""


INPUT_SCALE_BUFFER = "input_scale"
"""Name of the input-scale buffer; optional in checkpoints (absent = ones, format v1 before it)."""


ROTATIONS = ("none", "heading")


@dataclasses.dataclass(frozen=True)
class SocialModuleConfig:
    """Hyper-parameters of network S. Build it with :meth:`from_preset`.

    Attributes:
        preset: name of the preset the config was built from (``"paper"`` or ``"reference"``).
        input_size: features per tracklet point (4: x, y, v_x, v_y).
        hidden_size: GRU hidden size (16).
        num_layers: GRU layers (paper 1, reference 3).
        gru_dropout: dropout between GRU layers (paper 0, reference 0.5; needs ``num_layers > 1``).
        fc_sizes: hidden widths of the fully connected stack (80, 40, 20); a final layer → 1.
        batch_norm: batch normalisation after each hidden fully connected layer (paper yes).
        output: ``"probability"`` (sigmoid) or ``"binary"`` (rounded to 0/1).
        sequence_length: points per tracklet the module was trained on (16).
        rotation: ``"none"`` (the spec: tracklets are only translated to their first point) or
            ``"heading"``: each tracklet is also rotated so that the direction from its first
            to its 11th point (the end of a robot candidate's observed part) lies along +x,
            making S blind to the recording's world frame (see docs/social.md).
    """

    preset: str = "paper"
    input_size: int = 4
    hidden_size: int = 16
    num_layers: int = 1
    gru_dropout: float = 0.0
    fc_sizes: tuple[int, ...] = (80, 40, 20)
    batch_norm: bool = True
    output: str = "probability"
    sequence_length: int = TRACKLET_LENGTH
    rotation: str = "none"

    def __post_init__(self) -> None:
        if self.rotation not in ROTATIONS:
            raise ValueError(f"unknown rotation {self.rotation!r}; valid: {list(ROTATIONS)}")
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; valid presets: {sorted(PRESETS)}")
        if self.output not in OUTPUT_MODES:
            raise ValueError(f"unknown output {self.output!r}; valid outputs: {list(OUTPUT_MODES)}")
        object.__setattr__(self, "fc_sizes", tuple(int(s) for s in self.fc_sizes))
        for name in ("input_size", "hidden_size", "num_layers", "sequence_length"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if any(s < 1 for s in self.fc_sizes):
            raise ValueError(f"fc_sizes must be positive, got {self.fc_sizes}")
        if not 0.0 <= float(self.gru_dropout) < 1.0:
            raise ValueError(f"gru_dropout must be in [0, 1), got {self.gru_dropout}")
        if self.gru_dropout > 0.0 and self.num_layers == 1:
            raise ValueError("gru_dropout acts between GRU layers: it needs num_layers > 1")
        if not isinstance(self.batch_norm, bool):
            raise ValueError(f"batch_norm must be a bool, got {self.batch_norm!r}")

    @classmethod
    def from_preset(cls, preset: str = "paper", **overrides: Any) -> SocialModuleConfig:
        """The config of a named preset, with optional field overrides."""
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; valid presets: {sorted(PRESETS)}")
        return cls.from_dict({"preset": preset, **PRESETS[preset], **overrides})

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["fc_sizes"] = list(self.fc_sizes)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SocialModuleConfig:
        """Build from a dict, rejecting unknown keys (typos) with the list of valid ones."""
        return config_from_dict(cls, data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> SocialModuleConfig:
        return cls.from_dict(json.loads(text))


class SocialModule(nn.Module):
    """Network S: GRU over a tracklet → fully connected stack → sigmoid.

    Args:
        config: a :class:`SocialModuleConfig`; default the paper preset.
        preset: shortcut for ``SocialModuleConfig.from_preset(preset, **overrides)`` when no
            config is given.
        **overrides: config fields overriding the preset (e.g. ``output="binary"``).

    Input: ``(B, L, 4)`` float32 *normalised* tracklets (use :meth:`score` for raw numpy
    tracklets). :meth:`forward` returns ``(B,)`` probabilities (or 0/1 in binary mode);
    :meth:`logits` the pre-sigmoid values used for training with ``BCEWithLogitsLoss``.
    """

    def __init__(
        self,
        config: SocialModuleConfig | None = None,
        *,
        preset: str = "paper",
        **overrides: Any,
    ) -> None:
        super().__init__()
        if config is None:
            config = SocialModuleConfig.from_preset(preset, **overrides)
        elif overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        self.gru = nn.GRU(
            input_size=config.input_size,
            hidden_size=config.hidden_size,
            num_layers=config.num_layers,
            dropout=config.gru_dropout,
            batch_first=True,
        )
        layers: list[nn.Module] = []
        width = config.hidden_size
        for size in config.fc_sizes:
            layers.append(nn.Linear(width, size))
            if config.batch_norm:
                layers.append(nn.BatchNorm1d(size))
            layers.append(nn.ReLU())
            width = size
        layers.append(nn.Linear(width, 1))
        self.head = nn.Sequential(*layers)
        self.register_buffer(INPUT_SCALE_BUFFER, torch.ones(config.input_size))

    def set_input_scale(self, scale: np.ndarray | torch.Tensor | None) -> None:
        """Set the fixed per-feature input divisor (``None``: ones, i.e. no scaling).

        Raises:
            ValueError: wrong shape, or a non-finite or non-positive entry.
        """
        if scale is None:
            value = torch.ones(self.config.input_size)
        else:
            value = torch.as_tensor(np.asarray(scale, dtype=np.float32))
        if value.shape != (self.config.input_size,):
            raise ValueError(
                f"input scale must have shape ({self.config.input_size},), got {tuple(value.shape)}"
            )
        if not (torch.isfinite(value).all() and (value > 0).all()):
            raise ValueError(f"input scale must be finite and positive, got {value.tolist()}")
        self.input_scale.copy_(value)

    def logits(self, tracklets: torch.Tensor) -> torch.Tensor:
        """``(B, L, input_size)`` normalised raw tracklets → ``(B,)`` logits.

        The fixed input scale (module docstring) is applied here, so callers pass metres/m/s.
        """
        if tracklets.ndim != 3 or tracklets.shape[-1] != self.config.input_size:
            raise ValueError(
                f"expected tracklets of shape (B, L, {self.config.input_size}), "
                f"got {tuple(tracklets.shape)}"
            )
        if self.config.rotation == "heading":
            tracklets = _heading_frame(tracklets)
        _, hidden = self.gru(tracklets / self.input_scale)
        return self.head(hidden[-1]).squeeze(-1)

    def forward(self, tracklets: torch.Tensor) -> torch.Tensor:
        probability = torch.sigmoid(self.logits(tracklets))
        if self.config.output == "binary":
            return torch.round(probability)
        return probability

    def score(self, tracklets: np.ndarray) -> np.ndarray:
        """S(T) for raw numpy tracklets, for use at action-selection time.

        Normalises each tracklet to its first point (idempotent, so already-normalised input is
        fine), runs in eval mode without gradients in float32, and restores the previous
        train/eval mode afterwards.

        Args:
            tracklets: ``(B, 16, 4)`` or ``(16, 4)`` tracklets, world or normalised frame.

        Returns:
            ``(B,)`` (or scalar-shaped ``()``) float32 probabilities, or 0/1 in binary mode.
        """
        array = np.asarray(tracklets)
        single = array.ndim == 2
        if single:
            array = array[None]
        if array.ndim != 3 or array.shape[-1] != self.config.input_size:
            raise ValueError(
                f"tracklets must have shape (B, L, {self.config.input_size}), got {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError("tracklets contain NaN or inf; refusing to score them")
        inputs = torch.from_numpy(normalize(array).astype(np.float32, copy=False))
        was_training = self.training
        if was_training:  # toggling modes walks every submodule: skip it when already in eval
            self.eval()
        try:
            with torch.inference_mode():
                out = self.forward(inputs).numpy()
        finally:
            if was_training:
                self.train()
        return out[0] if single else out


def input_scale_from_tracklets(tracklets: np.ndarray | torch.Tensor) -> np.ndarray:
    """Per-feature input scale of a training set: ``(s_p, s_p, s_v, s_v)`` (float32).

    ``s_p`` is the root mean square of the normalised positions ``(x, y)`` over every point of
    every tracklet, ``s_v`` that of the velocities ``(v_x, v_y)``. One value per pair (not per
    axis) keeps S's input rotation-symmetric: scaling x and y differently would make the scale
    depend on the scenes' dominant walking directions.

    Raises:
        ValueError: not ``(N, L, 4)``, empty, non-finite, or all-zero positions or velocities.
    """
    array = np.asarray(tracklets, dtype=np.float64)
    if array.ndim != 3 or array.shape[-1] != 4 or array.shape[0] == 0:
        raise ValueError(f"expected non-empty tracklets of shape (N, L, 4), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("tracklets contain NaN or inf")
    position = float(np.sqrt(np.mean(array[..., :2] ** 2)))
    velocity = float(np.sqrt(np.mean(array[..., 2:] ** 2)))
    if not (position > 0 and velocity > 0):
        raise ValueError("cannot compute an input scale: positions or velocities are all zero")
    return np.array([position, position, velocity, velocity], dtype=np.float32)


def _heading_frame(x: torch.Tensor) -> torch.Tensor:
    """Torch twin of :func:`~socnav_agents.social.tracklets.heading_rotation` +
    :func:`~socnav_agents.social.tracklets.rotate_tracklets` for (B, L, 4) tracklets."""
    d = x[:, OBSERVED_POINTS - 1, 0:2] - x[:, 0, 0:2]
    norm = torch.hypot(d[:, 0], d[:, 1])
    moving = norm > STATIONARY_PATH_M
    safe = torch.where(moving, norm, torch.ones_like(norm))
    c = torch.where(moving, d[:, 0] / safe, torch.ones_like(norm))[:, None]
    s = torch.where(moving, -d[:, 1] / safe, torch.zeros_like(norm))[:, None]
    out = torch.empty_like(x)
    for k in (0, 2):
        out[..., k] = c * x[..., k] - s * x[..., k + 1]
        out[..., k + 1] = s * x[..., k] + c * x[..., k + 1]
    return out


def save_social_module(
    module: SocialModule, path: str | Path, metadata: dict[str, Any] | None = None
) -> Path:
    """Write ``path`` (safetensors weights) and its ``.json`` sidecar (config + checks).

    Args:
        module: the module to save.
        path: target ``.safetensors`` path; the sidecar is the same path with ``.json``.
        metadata: optional JSON-serialisable provenance (training data, settings, accuracy),
            stored in the sidecar under ``"metadata"`` and ignored when loading.

    Returns:
        The weights path.
    """
    sidecar: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": module.config.to_dict(),
    }
    if metadata is not None:
        sidecar["metadata"] = json.loads(json.dumps(metadata))  # fails early if not JSON
    save_checkpoint(path, module.state_dict(), sidecar)
    return Path(path)


def load_social_module(path: str | Path = PRETRAINED_WEIGHTS) -> SocialModule:
    """Load a module saved by :func:`save_social_module`, validating everything.

    Checks: both files exist; the sidecar is JSON with exactly the expected keys, a known
    format/version and a valid config; the weights' SHA-256 matches the sidecar (tampering);
    the safetensors header parses; tensor names match the architecture exactly (no missing, no
    extra), every shape and dtype matches, and every float tensor is finite. Nothing is
    unpickled (safetensors holds raw tensors only).

    Args:
        path: the ``.safetensors`` file (default: the bundled pretrained module).

    Returns:
        The module in eval mode.

    Raises:
        CheckpointError: with a message naming what is wrong.
    """
    path = Path(path)
    module, _ = load_checkpoint(
        path,
        _build,
        what="social-module",
        architecture=lambda m: f"the {m.config.preset!r} architecture",
        optional=(INPUT_SCALE_BUFFER,),  # written before the input scale existed: ones
    )
    if not (module.input_scale > 0).all():
        raise CheckpointError(f"{path}: input scale must be positive")
    module.eval()
    return module


def _build(sidecar: dict[str, Any], sidecar_path: Path) -> SocialModule:
    """The module a sidecar describes, its keys checked (:func:`load_checkpoint`'s build)."""
    expected = {"format", "version", "config", "tensors", "weights_sha256"}
    if not expected <= set(sidecar) <= expected | {"metadata"}:
        raise CheckpointError(
            f"{sidecar_path}: expected keys {sorted(expected)} (and optionally 'metadata'), "
            f"got {sorted(sidecar)}"
        )
    if sidecar["format"] != CHECKPOINT_FORMAT or sidecar["version"] != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{sidecar_path}: unsupported format {sidecar['format']!r} version "
            f"{sidecar['version']!r} (expected {CHECKPOINT_FORMAT!r} v{CHECKPOINT_VERSION})"
        )
    try:
        config = SocialModuleConfig.from_dict(sidecar["config"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{sidecar_path}: invalid config: {exc}") from exc
    return SocialModule(config)


def load_bundled_social_module(output: str | None = None) -> SocialModule:
    """The pretrained module shipped in ``socnav_agents/pretrained/`` (eval mode).

    Args:
        output: optionally switch the output mode (``"probability"`` or ``"binary"``).
    """
    module = load_social_module(PRETRAINED_WEIGHTS)
    if output is not None:
        if output not in OUTPUT_MODES:
            raise ValueError(f"unknown output {output!r}; valid outputs: {list(OUTPUT_MODES)}")
        module.config = dataclasses.replace(module.config, output=output)
    return module
