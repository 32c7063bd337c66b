"""Pickle-free checkpoints: ``.safetensors`` weights + a ``.json`` sidecar, validated on load.

The sidecar records the weights' SHA-256 (tampering, a truncated copy or weights swapped from
another checkpoint are caught before anything is parsed) and the tensor names and shapes.
Loading checks, in this order, and raises :class:`CheckpointError` naming the file and the
problem: both files exist; the sidecar is a JSON object; the SHA-256 matches; the safetensors
header parses; the tensor names match the architecture exactly (none missing, none extra);
every shape and dtype matches the architecture (and the sidecar); every floating-point tensor is
finite. safetensors holds raw tensors only: nothing is unpickled.

Used by the social module S (:mod:`socnav_agents.social.network`) and SARL
(:mod:`socnav_agents.sarl.pretrained`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as safetensors_load
from safetensors.torch import save as safetensors_save

from socnav_envs.core.atomic import atomic_write_bytes

#: Where the bundled weights live (``socnav_agents/pretrained/``): SARL, PPO and the social module.
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
SHA256_KEY = "weights_sha256"
TENSORS_KEY = "tensors"


class CheckpointError(ValueError):
    """A checkpoint is missing, malformed or does not match its sidecar or architecture."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """A checkpoint file is missing (also a ``FileNotFoundError``)."""


def sha256_hex(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()


def require_files(what: str, *paths: Path) -> None:
    """Raise :class:`CheckpointNotFoundError` for the first of ``paths`` that is not a file."""
    for p in paths:
        if not Path(p).is_file():
            raise CheckpointNotFoundError(f"{what} checkpoint file not found: {p}")


def read_sidecar(path: Path) -> dict[str, Any]:
    """The JSON object in ``path``, or a :class:`CheckpointError` saying why not."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def serialize_tensors(state: Mapping[str, torch.Tensor]) -> tuple[bytes, dict[str, Any]]:
    """``(payload, sidecar entries)``: the safetensors bytes of ``state`` (detached, on the CPU,
    contiguous) and the sidecar's ``tensors`` (name → shape) and ``weights_sha256``."""
    tensors = {k: v.detach().cpu().contiguous() for k, v in state.items()}
    payload = safetensors_save(tensors)
    entries = {
        TENSORS_KEY: {k: list(v.shape) for k, v in sorted(tensors.items())},
        SHA256_KEY: sha256_hex(payload),
    }
    return payload, entries


def write_weights(path: Path, payload: bytes) -> Path:
    """Write the weights atomically (temp file beside ``path``, then rename)."""
    return atomic_write_bytes(path, payload)


def read_weights(path: Path, sha256: str | None) -> dict[str, torch.Tensor]:
    """The tensors of the safetensors file ``path``, after checking its SHA-256.

    Args:
        path: the ``.safetensors`` file.
        sha256: the digest recorded in the sidecar (``None``: not checked).

    Raises:
        CheckpointError: digest mismatch, or not a (complete) safetensors file.
    """
    payload = Path(path).read_bytes()
    if sha256 is not None:
        digest = sha256_hex(payload)
        if digest != sha256:
            raise CheckpointError(
                f"{path}: SHA-256 {digest} does not match the sidecar ({sha256}); "
                "the weights were modified or belong to another checkpoint"
            )
    try:
        return safetensors_load(payload)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path} is not a valid safetensors file: {exc}") from exc


def check_tensors(
    path: Path,
    tensors: Mapping[str, torch.Tensor],
    reference: Mapping[str, torch.Tensor],
    declared: Mapping[str, Any] | None = None,
    architecture: str = "the architecture",
) -> None:
    """Check ``tensors`` against a reference ``state_dict`` (names, shapes, dtypes, finiteness).

    Args:
        path: the weights file (for messages).
        tensors: what the file holds.
        reference: the freshly built module's ``state_dict()``.
        declared: the sidecar's name → shape map, checked too when given.
        architecture: how messages name the reference (e.g. ``"the 'paper' architecture"``).

    Raises:
        CheckpointError: naming the first tensor that is wrong and how.
    """
    missing = sorted(set(reference) - set(tensors))
    extra = sorted(set(tensors) - set(reference))
    if missing or extra:
        raise CheckpointError(
            f"{path}: tensors do not match {architecture}; missing {missing}, unexpected {extra}"
        )
    if declared is not None and not isinstance(declared, Mapping):
        raise CheckpointError(f"{path}: the sidecar's '{TENSORS_KEY}' must map names to shapes")
    for name, ref in reference.items():
        shape = list(tensors[name].shape)
        said = None if declared is None else declared.get(name)
        said = list(said) if isinstance(said, (list, tuple)) else said
        if shape != list(ref.shape) or (declared is not None and said != shape):
            raise CheckpointError(
                f"{path}: tensor {name!r} has shape {shape}, {architecture} needs "
                f"{list(ref.shape)}" + ("" if declared is None else f" (sidecar says {said})")
            )
        if tensors[name].dtype != ref.dtype:
            raise CheckpointError(
                f"{path}: tensor {name!r} has dtype {tensors[name].dtype}, expected {ref.dtype}"
            )
        if ref.is_floating_point() and not torch.isfinite(tensors[name]).all():
            raise CheckpointError(f"{path}: tensor {name!r} contains NaN or inf")


__all__ = [
    "CheckpointError",
    "CheckpointNotFoundError",
    "check_tensors",
    "read_sidecar",
    "read_weights",
    "require_files",
    "serialize_tensors",
    "sha256_hex",
    "write_weights",
]
