"""Pickle-free PPO weights (``<name>.safetensors`` + ``<name>.json``) and the acting policy.

:func:`save_ppo` writes the SB3 ``ActorCriticPolicy``'s tensors and a sidecar with its
architecture, the number of human slots, the training record and the weights' SHA-256.
:func:`load_ppo` rebuilds the policy from the sidecar and validates the weights with the checks
of :mod:`socnav_agents.common.checkpoints` (missing or truncated files, bad JSON, a hash
mismatch, wrong tensor names or shapes, NaN/inf all raise
:class:`~socnav_agents.common.checkpoints.CheckpointError`); nothing is unpickled.

:class:`PPOPolicy` acts on the env's own observations (``Dict`` or flat, any number of human
slots: they are re-laid on the policy's own with
:func:`socnav_envs.observations.fit_crowd_slots`) and returns the env's world-frame
``Discrete(80)`` action.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from socnav_agents.common import checkpoints
from socnav_agents.common.checkpoints import CheckpointError
from socnav_agents.common.predictor import ObservationPredictor
from socnav_agents.ppo.features import DeepSetExtractor
from socnav_agents.ppo.frame import NUM_ACTIONS, fitted_view, observation_size, to_world_action
from socnav_envs.observations import OBS_BOUND

FORMAT = "socnav-ppo-v1"
"""The sidecar's ``"format"`` value."""
REQUIRED_KEYS = ("format", "num_slots", "net_arch", "hidden", "nearest")
"""Sidecar keys :func:`load_ppo` needs (``algorithm`` and ``record`` are optional)."""


def _policy(num_slots: int, net_arch: list[int], hidden: int, nearest: int) -> ActorCriticPolicy:
    obs_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (observation_size(num_slots),), np.float32)
    return ActorCriticPolicy(
        obs_space,
        spaces.Discrete(NUM_ACTIONS),
        lr_schedule=lambda _: 0.0,
        net_arch=list(net_arch),
        features_extractor_class=DeepSetExtractor,
        features_extractor_kwargs={"hidden": hidden, "nearest": nearest},
    )


def _own_state(policy: ActorCriticPolicy) -> dict[str, th.Tensor]:
    """The policy's tensors without SB3's aliases of the shared extractor
    (``pi_features_extractor.*`` and ``vf_features_extractor.*`` are ``features_extractor.*``)."""
    aliases = ("pi_features_extractor.", "vf_features_extractor.")
    return {k: v for k, v in policy.state_dict().items() if not k.startswith(aliases)}


def save_ppo(model: Any, path: str | Path, record: dict[str, Any] | None = None) -> Path:
    """Write ``path.safetensors`` and ``path.json`` of an SB3 PPO trained by
    ``examples/train_ppo.py`` (robot-centric view, :class:`DeepSetExtractor`); returns the json.

    Args:
        model: the SB3 ``PPO`` model.
        path: output path stem.
        record: free-form training record stored under ``"record"`` (command, timing, curve).
    """
    policy = model.policy
    extractor = policy.features_extractor
    if not isinstance(extractor, DeepSetExtractor):
        raise ValueError(
            f"save_ppo saves PPO policies with a DeepSetExtractor, got {type(extractor).__name__}"
        )
    arch = policy.net_arch
    net_arch = list(arch["pi"]) if isinstance(arch, dict) else list(arch)
    if isinstance(arch, dict) and list(arch["vf"]) != net_arch:
        raise ValueError(f"save_ppo needs the same pi and vf net_arch, got {arch}")
    if not policy.share_features_extractor:
        raise ValueError("save_ppo needs one features extractor shared by actor and critic")
    config = {
        "format": FORMAT,
        "algorithm": "PPO",
        "num_slots": extractor.num_slots,
        "net_arch": net_arch,
        "hidden": extractor.hidden,
        "nearest": extractor.nearest,
        "record": record or {},
    }
    weights = Path(path).with_suffix(".safetensors")
    return checkpoints.save_checkpoint(weights, _own_state(policy), config)


class PPOPolicy(ObservationPredictor):
    """A trained PPO acting in any env of the family (holonomic, ``Discrete(80)``).

    ``predict(obs, deterministic=True) -> (action, state)`` in SB3's shape (the built-ins'
    common signature, :class:`~socnav_agents.common.predictor.ObservationPredictor`): ``obs`` is
    the env's observation (``Dict`` or flat, one or a batch, checked: a NaN or inf raises
    ``ValueError`` naming where); the action is the env's world-frame index; ``env`` is accepted
    and ignored. ``deterministic=False`` samples from the policy's distribution (torch's global
    RNG).

    Args:
        policy: the SB3 ``ActorCriticPolicy`` (robot-centric view).
        num_slots: its human slots.
        record: the training record of the checkpoint.
    """

    #: Acts on the observation alone (the benchmark's mark).
    information = "observations"

    def __init__(
        self, policy: ActorCriticPolicy, num_slots: int, record: dict | None = None
    ) -> None:
        self.policy = policy.eval()
        self.num_slots = num_slots
        self.record = record or {}

    def _predict_batch(self, observation, batch, episode_start, deterministic, env) -> np.ndarray:
        """The world-frame action indices of the checked batch (:meth:`predict`, from
        :class:`~socnav_agents.common.predictor.ObservationPredictor`); ``episode_start`` and
        ``env`` are ignored (PPO acts on the observation alone)."""
        view, bearing = fitted_view(observation, self.num_slots)
        with th.no_grad():
            actions, _ = self.policy.predict(view, deterministic=deterministic)
        return to_world_action(np.asarray(actions).reshape(-1), bearing)


def load_ppo(path: str | Path | None = None, env: Any = None) -> PPOPolicy:
    """The :class:`PPOPolicy` of ``path.{json,safetensors}`` (default: the bundled
    ``socnav_agents/pretrained/ppo``); validated, nothing unpickled.

    Args:
        path: the checkpoint's path stem.
        env: optional env the policy will act in: its action space must be the holonomic
            ``Discrete(80)`` (checked here, so a mismatch fails before the first step).

    Raises:
        CheckpointError: a missing (also a ``FileNotFoundError``), malformed, tampered or
            mismatched checkpoint, naming the file and the problem.
    """
    if env is not None:
        space = env.action_space
        if not isinstance(space, spaces.Discrete) or space.n != NUM_ACTIONS:
            raise ValueError(
                f"the PPO baseline acts in the holonomic Discrete({NUM_ACTIONS}) action space; "
                f"the env has {space}"
            )
    path = Path(path) if path is not None else checkpoints.PRETRAINED_DIR / "ppo"
    policy, config = checkpoints.load_checkpoint(
        path.with_suffix(".safetensors"),
        _build,
        what="PPO",
        format_name=FORMAT,
        architecture="PPO's net",
        reference=_own_state,  # the aliases share the extractor's tensors
        required=REQUIRED_KEYS,
    )
    record = config.get("record", {})
    return PPOPolicy(policy, config["num_slots"], record if isinstance(record, dict) else {})


def _build(config: dict[str, Any], json_path: Path) -> ActorCriticPolicy:
    """The policy a PPO sidecar describes, its values checked (the build of
    :func:`~socnav_agents.common.checkpoints.load_checkpoint`, which has checked that the
    :data:`REQUIRED_KEYS` are there)."""
    n, hidden, arch = config["num_slots"], config["hidden"], config["net_arch"]
    nearest = config["nearest"]
    for key, value, low in (("num_slots", n, 1), ("hidden", hidden, 1), ("nearest", nearest, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise CheckpointError(f"{json_path}: {key}={value!r} must be an int >= {low}")
    if nearest > n:
        raise CheckpointError(f"{json_path}: nearest={nearest} exceeds num_slots={n}")
    if not isinstance(arch, list) or not all(
        isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in arch
    ):
        raise CheckpointError(f"{json_path}: net_arch={arch!r} must be a list of positive ints")
    return _policy(n, arch, hidden, nearest)
