"""Pickle-free SARL weights: ``<name>.safetensors`` (the value network) + ``<name>.json``.

The JSON sidecar holds the SARL and policy settings, the observation layout, a training record,
and the weights' tensor names and shapes and SHA-256. :func:`load_sarl` validates both files
with the checks of :mod:`socnav_agents.common.checkpoints` (the social module's): every failure
(a missing or truncated file, bad JSON, missing keys, a hash mismatch, wrong tensor names or
shapes, NaN/inf weights) raises :class:`~socnav_agents.common.checkpoints.CheckpointError`
naming the file and the problem. Nothing is unpickled.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from gymnasium import spaces

from socnav_agents.common.checkpoints import (
    PRETRAINED_DIR,
    SHA256_KEY,
    TENSORS_KEY,
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
)
from socnav_envs.observations import dict_space, flat_space

FORMAT = "socnav-sarl-v1"
#: Sidecar keys :func:`load_sarl` needs (``seed``, ``record``, ``algorithm`` are optional).
REQUIRED_KEYS = ("format", "observation", "num_slots", "num_actions", "policy_kwargs")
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
    "il_safety_space_m",
    "max_grad_norm",
    "td_transitions",
    "query_env",
)


def save_pretrained(model: Any, path: str | Path, record: dict[str, Any] | None = None) -> Path:
    """Write ``path.safetensors`` and ``path.json`` (``path`` without suffix); returns the json.

    Args:
        model: a :class:`~socnav_agents.sarl.SARL`.
        path: output path stem.
        record: free-form training record stored under ``"record"`` (command, seed, timing).
    """
    obs_space = model.observation_space
    kwargs = {
        k: v for k, v in model.policy_kwargs.items() if k not in ("gamma", "query_env", "optimizer")
    }
    config = {
        "format": FORMAT,
        "algorithm": "SARL",
        "observation": "dict" if isinstance(obs_space, spaces.Dict) else "flat",
        "num_slots": model.num_slots,
        "num_actions": int(model.action_space.n),
        "policy_kwargs": kwargs,
        "hyperparameters": {k: getattr(model, k) for k in HYPERPARAMETERS},
        "seed": model.seed,
        "record": record or {},
    }
    # Weights first, then the sidecar that vouches for them, each atomically (save_checkpoint).
    weights = Path(path).with_suffix(".safetensors")
    return save_checkpoint(weights, model.policy.value_net.state_dict(), config)


#: Lookahead settings a checkpoint keeps whatever env it is attached to.
TRAINED_REWARD_KEYS = ("reward", "discomfort_dist_m")


def load_sarl(
    path: str | Path | None = None,
    env: Any = None,
    motion_online: bool | None = None,
    **kwargs: Any,
):
    """A ready :class:`~socnav_agents.sarl.SARL` from ``path.{json,safetensors}`` (no pickle).

    Args:
        path: path stem (default: the bundled ``socnav_agents/pretrained/sarl``).
        env: optional env to attach (any crowd size, same action space). It gets the checks of
            ``SARL(policy, env)`` (:func:`~socnav_agents.sarl.sarl.env_policy_kwargs`: e.g. a
            ``progress_reward`` env is refused), and, as there, the lookahead follows the env's
            dynamics (``time_step_s``, ``kinematics``, ``v_pref_mps``, ...); without an env it
            keeps the stored ones. The reward (``reward``, ``discomfort_dist_m``) is always the
            checkpoint's: the value network was trained with it, and Q = R + γV mixes the two.
        motion_online: with a crowd motion model in the checkpoint (``policy_kwargs``'
            ``motion_model``): ``True`` updates it online, ``False`` freezes it at its offline
            initialisation; ``None`` keeps the stored setting.
        **kwargs: SARL hyper-parameters overriding the stored ones (e.g. ``query_env=True``).

    Raises:
        CheckpointError: a missing (also a ``FileNotFoundError``), malformed, tampered or
            mismatched checkpoint, naming the file and the problem.
        ValueError: an env SARL cannot act in (the constructor's check, or another action
            space or observation layout than the weights').
    """
    from socnav_agents.sarl.sarl import SARL, env_policy_kwargs

    path = Path(path) if path is not None else PRETRAINED_DIR / "sarl"
    env_kwargs = env_policy_kwargs(env) if env is not None else {}
    for key in TRAINED_REWARD_KEYS:  # the value was trained with the stored reward
        env_kwargs.pop(key, None)
    if motion_online is not None:
        if not isinstance(motion_online, bool):
            raise ValueError(f"motion_online={motion_online!r} must be True, False or None")
        env_kwargs["motion_online"] = motion_online
    built: list[Any] = []

    def build(sidecar: dict[str, Any], json_path: Path):
        config = _check_config(sidecar, json_path)
        if config.get(SHA256_KEY) is None:
            warnings.warn(
                f"{json_path} records no SHA-256 of the weights (written before save_pretrained "
                "recorded one): the weights are checked for shape and finiteness only; save the "
                "model again to add it",
                UserWarning,
                stacklevel=4,
            )
        hyper = {**config.get("hyperparameters", {}), **kwargs}
        n = config["num_slots"]
        try:
            model = SARL(
                "SarlPolicy",
                None,
                policy_kwargs={**config["policy_kwargs"], **env_kwargs},
                seed=config.get("seed"),
                _init_setup_model=False,
                **hyper,
            )
            model.observation_space = (
                dict_space(n) if config["observation"] == "dict" else (flat_space(n))
            )
            model.action_space = spaces.Discrete(config["num_actions"])
            model._setup_model()
        except (TypeError, ValueError) as e:
            given = f" with the keywords {sorted(kwargs)}" if kwargs else ""
            raise CheckpointError(f"{json_path}: invalid SARL settings{given}: {e}") from e
        built.append(model)
        return model.policy.value_net

    net, config = load_checkpoint(
        path.with_suffix(".safetensors"),
        build,
        what="SARL",
        format_name=FORMAT,
        architecture="SARL's net",
        require_digest=False,
        required=REQUIRED_KEYS,
    )
    model = built[0]
    model.policy.target_net.load_state_dict(net.state_dict())
    model.imitation_done = True
    model.pretrained_record = config.get("record", {})
    if env is not None:
        model.set_env(env)
    return model


def _check_config(config: dict[str, Any], json_path: Path) -> dict[str, Any]:
    """``config`` (the sidecar), its values' types checked (:func:`load_checkpoint` has checked
    its format and that the :data:`REQUIRED_KEYS` are there)."""
    if config["observation"] not in ("dict", "flat"):
        raise CheckpointError(
            f"{json_path}: observation={config['observation']!r}; allowed: 'dict', 'flat'"
        )
    for key in ("num_slots", "num_actions"):
        value = config[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise CheckpointError(f"{json_path}: {key}={value!r} must be a positive int")
    for key in ("policy_kwargs", "hyperparameters", "record", TENSORS_KEY):
        if key in config and not isinstance(config[key], dict):
            raise CheckpointError(f"{json_path}: {key!r} must be a JSON object")
    if SHA256_KEY in config and not isinstance(config[SHA256_KEY], str):
        raise CheckpointError(f"{json_path}: {SHA256_KEY!r} must be a hex string")
    return config


#: The bundled observation-only SARL's stem in ``socnav_agents/pretrained/``.
OBSERVATION_ONLY = "sarl-obs"


def load_sarl_obs(path: str | Path | None = None, env: Any = None, **kwargs: Any):
    """The observation-only SARL (``load_pretrained("sarl-obs")``): its lookahead moves the
    humans at their observed velocities (constant velocity, ``query_env=False``), so
    ``predict(obs)`` needs no env and its ``information`` is ``"observations"``.

    Args:
        path: path stem (default: the bundled ``socnav_agents/pretrained/sarl-obs``).
        env: optional env to attach (as :func:`load_sarl`).
        **kwargs: SARL hyper-parameters overriding the stored ones, except ``query_env``.

    Raises:
        ValueError: ``query_env=True`` asked for (that is the privileged ``"sarl"``).
        CheckpointError: as :func:`load_sarl`; also a checkpoint that stores
            ``query_env=True``.
    """
    if kwargs.get("query_env"):
        raise ValueError(
            "sarl-obs is the observation-only SARL (query_env=False); the privileged lookahead "
            "is load_pretrained('sarl') (CrowdNav's query_env setting)"
        )
    path = Path(path) if path is not None else PRETRAINED_DIR / OBSERVATION_ONLY
    model = load_sarl(path, env=env, **kwargs)
    if model.query_env:
        raise CheckpointError(
            f"{path.with_suffix('.json')} stores query_env=True: not an observation-only SARL"
        )
    return model


#: The bundled observation-only SARL with the crowd motion model.
MOTION_MODEL = "sarl-mm"


def load_sarl_mm(
    path: str | Path | None = None, env: Any = None, online: bool = True, **kwargs: Any
):
    """The observation-only SARL whose lookahead moves the humans at the velocities a crowd
    motion model predicts from the observations (``load_pretrained("sarl-mm")``;
    :mod:`socnav_agents.sarl.motion_model`): initialised offline on ETH/UCY and, with
    ``online=True`` (default), updated online from each episode's observations. ``predict(obs)``
    needs no env; ``information`` is ``"observations"``; call ``reset()`` at episode starts
    (the benchmark does; a jump in the observations is caught too).

    Args:
        path: path stem (default: the bundled ``socnav_agents/pretrained/sarl-mm``).
        env: optional env to attach (as :func:`load_sarl`).
        online: update the motion model online (``False``: frozen at its offline fit, the
            ablation of ``socnav-bench -p socnav_agents.sarl.pretrained:load_sarl_mm_frozen``).
        **kwargs: SARL hyper-parameters overriding the stored ones, except ``query_env``.

    Raises:
        ValueError: ``query_env=True`` asked for.
        CheckpointError: as :func:`load_sarl`; also a checkpoint without a motion model or
            with ``query_env=True``.
    """
    if kwargs.get("query_env"):
        raise ValueError(
            "sarl-mm is the observation-only SARL with a crowd motion model (query_env=False); "
            "the privileged lookahead is load_pretrained('sarl')"
        )
    if not isinstance(online, bool):
        raise ValueError(f"online={online!r} must be True or False")
    path = Path(path) if path is not None else PRETRAINED_DIR / MOTION_MODEL
    model = load_sarl(path, env=env, motion_online=online, **kwargs)
    if model.query_env or model.policy.motion_model is None:
        raise CheckpointError(
            f"{path.with_suffix('.json')} holds no crowd motion model (policy_kwargs."
            "motion_model) or stores query_env=True: not the motion-model SARL"
        )
    return model


def load_sarl_mm_frozen(env: Any = None, **kwargs: Any):
    """``sarl-mm`` with its motion model frozen at the offline (ETH/UCY) fit: the ablation of
    the online update (``socnav-bench -p
    frozen=socnav_agents.sarl.pretrained:load_sarl_mm_frozen``)."""
    return load_sarl_mm(env=env, online=False, **kwargs)
