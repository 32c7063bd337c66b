"""Pickle-free checkpoints: ``.safetensors`` weights + a ``.json`` sidecar, validated on load.

The sidecar records the weights' SHA-256 (tampering, a truncated copy or weights swapped from
another checkpoint are caught before anything is parsed) and the tensor names and shapes.
Loading checks, in this order, and raises :class:`CheckpointError` naming the file and the
problem: both files exist; the sidecar is a JSON object; the SHA-256 matches; the safetensors
header parses; the tensor names match the architecture exactly (none missing, none extra);
every shape and dtype matches the architecture (and the sidecar); every floating-point tensor is
finite. safetensors holds raw tensors only: nothing is unpickled.

One save / load pair serves every format: :func:`save_checkpoint` writes the weights and then
the sidecar that vouches for them (each atomically: a temp file beside it, then a rename, so a
crash leaves the old pair, or new weights that the old sidecar refuses by their SHA-256);
:func:`load_checkpoint` runs the checks above around a format's own ``build(sidecar, path) ->
module`` (which validates the format's keys and builds the architecture) and returns the
module with the checked weights loaded. A format is then its sidecar keys and its ``build``:
the PPO baseline (:mod:`socnav_agents.ppo.policy`) and the social module S
(:mod:`socnav_agents.social.network`) use the pair; SARL (:mod:`socnav_agents.sarl.pretrained`)
uses the same checks step by step.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import torch
from safetensors import SafetensorError
from safetensors.torch import load as safetensors_load
from safetensors.torch import save as safetensors_save

from socnav_envs.files import atomic_write_bytes, atomic_write_text

#: Where the bundled weights live (``socnav_agents/pretrained/``): SARL, PPO and the social module.
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
SHA256_KEY = "weights_sha256"
TENSORS_KEY = "tensors"
FORMAT_KEY = "format"

ModuleT = TypeVar("ModuleT", bound=torch.nn.Module)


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


def sidecar_path(weights_path: str | Path) -> Path:
    """The sidecar of a weights file: the same path with ``.json``."""
    return Path(weights_path).with_suffix(".json")


def save_checkpoint(
    weights_path: str | Path, state: Mapping[str, torch.Tensor], sidecar: Mapping[str, Any]
) -> Path:
    """Write ``weights_path`` (safetensors) and its sidecar ``weights_path.with_suffix('.json')``.

    The sidecar is ``sidecar`` plus the ``tensors`` (name -> shape) and ``weights_sha256``
    entries, as indented JSON with sorted keys. It is serialised before anything is written (a
    value that is not JSON fails first); then the weights and the sidecar are each written
    atomically, weights first.

    Args:
        weights_path: the ``.safetensors`` file to write.
        state: the tensors (a ``state_dict``); detached and copied to the CPU.
        sidecar: the format's own entries (must not hold ``tensors`` or ``weights_sha256``).

    Returns:
        The sidecar's path.

    Raises:
        ValueError: ``weights_path`` does not end in ``.safetensors``, or ``sidecar`` holds a
            key the pair writes itself.
        TypeError: a sidecar value JSON cannot hold.
    """
    weights_path = Path(weights_path)
    if weights_path.suffix != ".safetensors":
        raise ValueError(f"weights path must end in .safetensors, got {weights_path}")
    taken = sorted({TENSORS_KEY, SHA256_KEY} & set(sidecar))
    if taken:
        raise ValueError(f"the sidecar keys {taken} are written by save_checkpoint itself")
    payload, entries = serialize_tensors(state)
    text = json.dumps({**sidecar, **entries}, indent=2, sort_keys=True) + "\n"
    write_weights(weights_path, payload)
    out = sidecar_path(weights_path)
    atomic_write_text(out, text)
    return out


def load_checkpoint(
    weights_path: str | Path,
    build: Callable[[dict[str, Any], Path], ModuleT],
    *,
    what: str,
    format_name: str | None = None,
    architecture: str | Callable[[ModuleT], str] = "the architecture",
    reference: Callable[[ModuleT], Mapping[str, torch.Tensor]] | None = None,
    optional: Collection[str] = (),
    require_digest: bool = True,
    required: Sequence[str] = (),
) -> tuple[ModuleT, dict[str, Any]]:
    """Read, check and load a checkpoint written by :func:`save_checkpoint`.

    Args:
        weights_path: the ``.safetensors`` file (its sidecar is the same path with ``.json``).
        build: the format's constructor, ``build(sidecar, sidecar_path) -> module``: checks the
            format's own sidecar keys (raising :class:`CheckpointError` naming the sidecar's
            path) and returns the freshly built module the weights must fit.
        what: the format's name in messages (``"PPO"``, ``"social-module"``).
        format_name: the sidecar's required ``"format"`` value, checked before ``build``
            (``None``: ``build`` checks it).
        architecture: how messages name the reference (``"PPO's net"``), or a function of the
            built module giving it.
        reference: the module's tensors the file must hold exactly (default: its
            ``state_dict()``); a reference narrower than the ``state_dict`` (SB3's aliases of
            one extractor) loads with ``strict=False``, the rest being aliases of it.
        optional: names of reference tensors an older file may lack (absent from the weights
            and the sidecar): they keep the built module's values.
        require_digest: ``False`` accepts a sidecar without ``weights_sha256`` (the weights are
            then checked for names, shapes, dtypes and finiteness only).
        required: the format's sidecar keys, checked before ``build`` (a missing one raises
            :class:`CheckpointError` naming the sidecar, the missing keys and all required).

    Returns:
        ``(module, sidecar)``: the module with the weights loaded, and the sidecar as read.

    Raises:
        CheckpointNotFoundError: a file is missing.
        CheckpointError: anything else wrong, naming the file and the problem.
    """
    weights_path = Path(weights_path)
    json_path = sidecar_path(weights_path)
    require_files(what, json_path, weights_path)
    sidecar = read_sidecar(json_path)
    if format_name is not None and sidecar.get(FORMAT_KEY) != format_name:
        raise CheckpointError(
            f"{json_path} is not a socnav {what} checkpoint (format "
            f"{sidecar.get(FORMAT_KEY)!r}, expected {format_name!r})"
        )
    missing = [k for k in required if k not in sidecar]
    if missing:
        raise CheckpointError(f"{json_path}: missing key(s) {missing}; needs {list(required)}")
    digest = sidecar.get(SHA256_KEY)
    if not isinstance(digest, str) and (require_digest or digest is not None):
        raise CheckpointError(f"{json_path}: {SHA256_KEY!r} must be the weights' hex digest")
    declared = sidecar.get(TENSORS_KEY)
    if declared is not None and not isinstance(declared, dict):
        raise CheckpointError(f"{json_path}: {TENSORS_KEY!r} must map tensor names to shapes")
    module = build(sidecar, json_path)
    tensors = read_weights(weights_path, digest)
    full = module.state_dict()
    ref = dict(full if reference is None else reference(module))
    declared = None if declared is None else dict(declared)
    for name in optional:
        if name in ref and name not in tensors and (declared is None or name not in declared):
            tensors[name] = ref[name].clone()
            if declared is not None:
                declared[name] = list(ref[name].shape)
    named = architecture if isinstance(architecture, str) else architecture(module)
    check_tensors(weights_path, tensors, ref, declared, named)
    module.load_state_dict(tensors, strict=set(ref) == set(full))
    return module, sidecar


__all__ = [
    "CheckpointError",
    "CheckpointNotFoundError",
    "check_tensors",
    "load_checkpoint",
    "read_sidecar",
    "read_weights",
    "require_files",
    "save_checkpoint",
    "serialize_tensors",
    "sidecar_path",
    "sha256_hex",
    "write_weights",
]
