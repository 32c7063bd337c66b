"""Pickle-free save / load of a SOCSARL / SOCSARL-OL policy.

A checkpoint is three files next to each other, for a path stem ``P``:

* ``P.json`` — format, the policy's options (every keyword of
  :class:`~socnav_agents.socsarl.social_policy.SocialNavigationPolicy` that is a plain value)
  and the base: the SARL checkpoint stem it was built on (``null`` = the bundled SARL);
* ``P.social.safetensors`` + ``P.social.json`` — network S as
  :func:`~socnav_agents.social.network.save_social_module` writes it (SHA-256 checked on load).

S is saved as the next episode will start from it: its initial weights, or with
``carry_over=True`` its adapted ones. The SARL weights are referenced, not copied (they are
frozen at deployment).

This module is the format only: :func:`save_policy` writes a policy's checkpoint and
:func:`read_policy` reads and checks one into a :class:`PolicyCheckpoint` (options, base, S);
:meth:`SocialNavigationPolicy.load
<socnav_agents.socsarl.social_policy.SocialNavigationPolicy.load>`
composes it with the SARL loader. It imports neither the policy nor the loaders.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from socnav_agents.common.checkpoints import CheckpointError
from socnav_agents.common.jsonfiles import read_json
from socnav_agents.social.network import SocialModule, load_social_module, save_social_module
from socnav_envs.files import atomic_write_text

FORMAT = "socnav-socsarl-v1"
#: The options a checkpoint stores: every plain-valued keyword of SocialNavigationPolicy.
OPTIONS = (
    "online",
    "social_weight",
    "combination",
    "trust_region_delta",
    "output",
    "carry_over",
    "tracklet_length",
    "observed_points",
    "check_every",
    "humans_factor",
    "accuracy_threshold",
    "rho_threshold",
    "retrain_lr",
    "retrain_optimizer",
    "retrain_epochs",
    "retrain_batch_size",
    "orca_fallback_radius_m",
    "trust_region_spread_fraction",
    "social_gate_radius_m",
    "personal_space_weight",
    "time_step_s",
    "inference",
    "num_threads",
    "seed",
)
#: Options added after the format's first files, with the value a file without them meant.
LATER_OPTIONS = {
    "trust_region_spread_fraction": 0.0,
    "social_gate_radius_m": None,
    "personal_space_weight": 0.0,
}


@dataclass(frozen=True)
class SarlBase:
    """Where a SOCSARL policy's base SARL came from (what :func:`save_policy` records).

    Args:
        path: the SARL checkpoint stem (``None``: the bundled SARL).
        kwargs: the SARL hyper-parameters given over the stored ones (e.g. ``query_env``).
    """

    path: Path | None = None
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.path is not None and not isinstance(self.path, Path):
            object.__setattr__(self, "path", Path(self.path))
        if not isinstance(self.kwargs, Mapping):
            raise ValueError(f"SarlBase.kwargs must be a mapping, got {self.kwargs!r}")
        object.__setattr__(self, "kwargs", dict(self.kwargs))


@dataclass(frozen=True)
class PolicyCheckpoint:
    """A read and checked SOCSARL checkpoint (:func:`read_policy`).

    Attributes:
        path: the checkpoint's ``.json``.
        options: every :data:`OPTIONS` value (overrides applied).
        base: the base SARL to load.
        social_module: S, loaded and checked.
    """

    path: Path
    options: dict[str, Any]
    base: SarlBase
    social_module: SocialModule


def social_path(path: str | Path) -> Path:
    """Where the checkpoint of stem ``path`` keeps S."""
    return Path(path).with_suffix(".social.safetensors")


def policy_options(policy: Any) -> dict[str, Any]:
    """The :data:`OPTIONS` of a :class:`SocialNavigationPolicy`, as plain values."""
    learner = policy.learner
    return {
        "online": policy.online,
        "social_weight": policy.social_weight,
        "combination": policy.combination,
        "trust_region_delta": policy.trust_region_delta,
        "output": policy.output,
        "carry_over": policy.carry_over,
        "tracklet_length": policy.tracklet_length,
        "observed_points": policy.observed_points,
        "check_every": learner.settings.check_every,
        "humans_factor": learner.settings.humans_factor,
        "accuracy_threshold": learner.settings.accuracy_threshold,
        "rho_threshold": learner.settings.rho_threshold,
        "retrain_lr": learner.settings.lr,
        "retrain_optimizer": learner.settings.optimizer,
        "retrain_epochs": learner.settings.epochs,
        "retrain_batch_size": learner.settings.batch_size,
        "orca_fallback_radius_m": policy.orca_fallback_radius_m,
        "trust_region_spread_fraction": policy.trust_region_spread_fraction,
        "social_gate_radius_m": policy.social_gate_radius_m,
        "personal_space_weight": policy.personal_space_weight,
        "time_step_s": policy.time_step_s,
        "inference": policy.inference,
        "num_threads": policy.num_threads,
        "seed": policy.seed,
    }


def save_policy(policy: Any, path: str | Path, sarl_path: str | Path | None = None) -> Path:
    """Write the checkpoint of ``policy`` at stem ``path``; returns ``P.json``.

    Args:
        policy: a :class:`SocialNavigationPolicy`.
        path: path stem (``results/socsarl_ol`` -> ``results/socsarl_ol.json``, ...).
        sarl_path: the SARL checkpoint stem of the base (default: the policy's
            ``sarl_base.path``; ``None`` there means the bundled SARL).

    Raises:
        ValueError: the base is not a SARL the checkpoint can name (a policy built without
            ``sarl_base`` and no ``sarl_path``).
    """
    path = Path(path)
    provenance = policy.sarl_base
    if sarl_path is None and provenance is None:
        raise ValueError(
            f"cannot save {policy!r}: its base is not a SARL loaded by load_socsarl; pass "
            "sarl_path= (the stem of the base's SARL checkpoint, saved with SARL.save)"
        )
    base = sarl_path if sarl_path is not None else provenance.path
    base_kwargs = dict(provenance.kwargs) if provenance is not None else {}
    module = policy.social_module
    state = module.state_dict() if policy.carry_over else policy.initial_state
    current = {k: v.detach().clone() for k, v in module.state_dict().items()}
    module.load_state_dict(state)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_social_module(module, social_path(path), metadata={"saved_by": FORMAT})
    finally:
        module.load_state_dict(current)
    record = {
        "format": FORMAT,
        "base": {
            "algorithm": "SARL",
            "path": None if base is None else str(base),
            "kwargs": base_kwargs,
        },
        "social_module": social_path(path).name,
        "options": policy_options(policy),
    }
    out = path.with_suffix(".json")
    atomic_write_text(out, json.dumps(record, indent=2, sort_keys=True) + "\n")
    return out


def read_policy(path: str | Path, overrides: Mapping[str, Any] | None = None) -> PolicyCheckpoint:
    """Read and check the checkpoint at stem ``path`` (no pickle; S's SHA-256 is checked).

    Args:
        path: the stem given to :func:`save_policy` (or its ``.json``).
        overrides: options that replace the saved ones (e.g. ``num_threads``).

    Raises:
        CheckpointError: a missing, unreadable or foreign file, unknown or missing options,
            or a damaged S; the message names the file.
    """
    overrides = dict(overrides or {})
    path = Path(path)
    meta = path if path.suffix == ".json" else path.with_suffix(".json")
    record = read_json(
        meta,
        CheckpointError,
        f"{meta}: no SOCSARL checkpoint there",
        f"{meta}: not a readable SOCSARL checkpoint",
    )
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise CheckpointError(f"{meta}: format {found!r}, expected {FORMAT!r}")
    options = record.get("options")
    base = record.get("base")
    if not isinstance(options, dict) or not isinstance(base, dict) or "path" not in base:
        raise CheckpointError(f"{meta}: needs an 'options' dict and a 'base' with a 'path'")
    options = {**{k: v for k, v in LATER_OPTIONS.items() if k not in options}, **options}
    unknown = sorted(set(options) - set(OPTIONS) | set(overrides) - set(OPTIONS))
    missing = sorted(set(OPTIONS) - set(options))
    if unknown or missing:
        raise CheckpointError(
            f"{meta}: unknown option(s) {unknown}, missing {missing}; valid: {list(OPTIONS)}"
        )
    if base["path"] is not None and not isinstance(base["path"], str):
        raise CheckpointError(f"{meta}: base path {base['path']!r} must be a string or null")
    sarl_kwargs = base.get("kwargs", {})
    if not isinstance(sarl_kwargs, dict):
        raise CheckpointError(f"{meta}: base kwargs {sarl_kwargs!r} must be a dict")
    s_file = meta.with_name(str(record.get("social_module", "")))
    if s_file.name != social_path(meta).name:
        raise CheckpointError(f"{meta}: social_module must be {social_path(meta).name!r}")
    module = load_social_module(s_file)  # raises CheckpointError naming the file
    return PolicyCheckpoint(
        path=meta,
        options={**options, **overrides},
        base=SarlBase(None if base["path"] is None else Path(base["path"]), sarl_kwargs),
        social_module=module,
    )
