"""Pickle-free SARL weights: ``<name>.safetensors`` (the value network) + ``<name>.json``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gymnasium import spaces
from safetensors.torch import load_file, save_file

from socnav_envs.core.atomic import atomic_path, atomic_write_text
from socnav_envs.observations import dict_space, flat_space

PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
#: SARL keywords stored in the JSON (everything that changes acting or further training).
HYPERPARAMETERS = (
    "learning_rate",
    "gamma",
    "buffer_size",
    "batch_size",
    "optimizer",
    "train_freq",
    "gradient_steps",
    "learning_starts",
    "exploration_initial_eps",
    "exploration_final_eps",
    "exploration_episodes",
    "target_update_episodes",
    "il_episodes",
    "il_epochs",
    "il_learning_rate",
    "il_optimizer",
    "il_keep",
    "max_grad_norm",
    "query_env",
)


def save_pretrained(model: Any, path: str | Path, record: dict[str, Any] | None = None) -> Path:
    """Write ``path.safetensors`` and ``path.json`` (``path`` without suffix); returns the json.

    Args:
        model: a :class:`~socnav_agents.sarl.SARL`.
        path: output path stem.
        record: free-form training record stored under ``"record"`` (command, seed, timing).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        k: v.detach().clone().contiguous() for k, v in model.policy.value_net.state_dict().items()
    }
    with atomic_path(path.with_suffix(".safetensors")) as tmp:
        save_file(state, str(tmp))
    obs_space = model.observation_space
    kwargs = {
        k: v for k, v in model.policy_kwargs.items() if k not in ("gamma", "query_env", "optimizer")
    }
    config = {
        "format": "socnav-sarl-v1",
        "algorithm": "SARL",
        "observation": "dict" if isinstance(obs_space, spaces.Dict) else "flat",
        "num_slots": model.num_slots,
        "num_actions": int(model.action_space.n),
        "policy_kwargs": kwargs,
        "hyperparameters": {k: getattr(model, k) for k in HYPERPARAMETERS},
        "seed": model.seed,
        "record": record or {},
    }
    out = path.with_suffix(".json")
    atomic_write_text(out, json.dumps(config, indent=2, sort_keys=True) + "\n")
    return out


def load_sarl(path: str | Path | None = None, env: Any = None, **kwargs: Any):
    """A ready :class:`~socnav_agents.sarl.SARL` from ``path.{json,safetensors}`` (no pickle).

    Args:
        path: path stem (default: the bundled ``socnav_agents/pretrained/sarl``).
        env: optional env to attach (any crowd size, same action space).
        **kwargs: SARL hyper-parameters overriding the stored ones (e.g. ``query_env=True``).
    """
    from socnav_agents.sarl.sarl import SARL

    path = Path(path) if path is not None else PRETRAINED_DIR / "sarl"
    json_path, weights_path = path.with_suffix(".json"), path.with_suffix(".safetensors")
    for p in (json_path, weights_path):
        if not p.is_file():
            raise FileNotFoundError(f"pretrained SARL file {p} is missing")
    config = json.loads(json_path.read_text())
    if config.get("format") != "socnav-sarl-v1":
        raise ValueError(
            f"{json_path} is not a socnav SARL checkpoint (format {config.get('format')!r})"
        )
    hyper = {**config["hyperparameters"], **kwargs}
    n = config["num_slots"]
    obs_space = dict_space(n) if config["observation"] == "dict" else flat_space(n)
    model = SARL(
        "SarlPolicy",
        None,
        policy_kwargs=dict(config["policy_kwargs"]),
        seed=config.get("seed"),
        _init_setup_model=False,
        **hyper,
    )
    model.observation_space = obs_space
    model.action_space = spaces.Discrete(config["num_actions"])
    model._setup_model()
    model.policy.value_net.load_state_dict(load_file(str(weights_path)))
    model.policy.target_net.load_state_dict(model.policy.value_net.state_dict())
    model.imitation_done = True
    model.pretrained_record = config.get("record", {})
    if env is not None:
        model.set_env(env)
    return model
