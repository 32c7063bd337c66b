"""Pickle-free save / load of a SOCSARL / SOCSARL-OL policy.

A checkpoint is three files next to each other, for a path stem ``P``:

* ``P.json`` — format, the policy's options (every keyword of
  :class:`~socnav_agents.socsarl.policies.SocialNavigationPolicy` that is a plain value) and the
  base: the SARL checkpoint stem it was built on (``null`` = the bundled SARL);
* ``P.social.safetensors`` + ``P.social.json`` — network S as
  :func:`~socnav_agents.social.network.save_social_module` writes it (SHA-256 checked on load).

S is saved as the next episode will start from it: its initial weights, or with
``carry_over=True`` its adapted ones. The SARL weights are referenced, not copied (they are
frozen at deployment, spec §1).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from socnav_agents.social.network import CheckpointError, load_social_module, save_social_module
from socnav_envs.core.atomic import atomic_write_text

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
    "time_step_s",
    "inference",
    "num_threads",
    "seed",
)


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
        sarl_path: the SARL checkpoint stem of the base (default: the one the policy was loaded
            with, ``policy.sarl_path``; ``None`` there means the bundled SARL).

    Raises:
        ValueError: the base is not a SARL the checkpoint can name (a custom base without
            ``sarl_path``).
    """
    path = Path(path)
    base = sarl_path if sarl_path is not None else getattr(policy, "sarl_path", None)
    if base is None and not getattr(policy, "bundled_base", False):
        raise ValueError(
            f"cannot save {policy!r}: its base is not a SARL loaded by load_socsarl; pass "
            "sarl_path= (the stem of the base's SARL checkpoint, saved with SARL.save)"
        )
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
            "kwargs": dict(getattr(policy, "sarl_kwargs", {})),
        },
        "social_module": social_path(path).name,
        "options": policy_options(policy),
    }
    out = path.with_suffix(".json")
    atomic_write_text(out, json.dumps(record, indent=2, sort_keys=True) + "\n")
    return out


def load_policy(path: str | Path, env: Any = None, **overrides: Any) -> Any:
    """The policy saved at stem ``path`` (no pickle; S's SHA-256 is checked).

    Args:
        path: the stem given to :func:`save_policy` (or its ``.json``).
        env: optional env for the base and the ORCA fallback.
        **overrides: options that replace the saved ones (e.g. ``num_threads``).

    Raises:
        CheckpointError: a missing, unreadable or foreign file, unknown or missing options,
            or a damaged S; the message names the file.
    """
    from socnav_agents.socsarl.pretrained import load_socsarl

    path = Path(path)
    meta = path if path.suffix == ".json" else path.with_suffix(".json")
    try:
        record = json.loads(meta.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"{meta}: no SOCSARL checkpoint there") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{meta}: not a readable SOCSARL checkpoint: {e}") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise CheckpointError(f"{meta}: format {found!r}, expected {FORMAT!r}")
    options = record.get("options")
    base = record.get("base")
    if not isinstance(options, dict) or not isinstance(base, dict) or "path" not in base:
        raise CheckpointError(f"{meta}: needs an 'options' dict and a 'base' with a 'path'")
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
    base_path = None if base["path"] is None else Path(base["path"])
    kwargs = {**options, **overrides}
    online = kwargs.pop("online")
    try:
        return load_socsarl(
            online=online,
            sarl_path=base_path,
            env=env,
            sarl_kwargs=sarl_kwargs,
            social_module=module,
            **kwargs,
        )
    except FileNotFoundError as e:
        raise CheckpointError(f"{meta}: the base SARL is missing: {e}") from e
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{meta}: invalid options: {e}") from e
