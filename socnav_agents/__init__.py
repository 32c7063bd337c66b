"""Agents for socially compliant navigation.

``load_pretrained(name)`` returns a ready model from pickle-free weights bundled in the package.
The registry :data:`PRETRAINED` maps each name to its loader; other modules add theirs with
:func:`register_pretrained`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def _load_sarl(**kwargs: Any) -> Any:
    from socnav_agents.sarl.pretrained import load_sarl

    return load_sarl(**kwargs)


def _load_sarl_obs(**kwargs: Any) -> Any:
    from socnav_agents.sarl.pretrained import load_sarl_obs

    return load_sarl_obs(**kwargs)


def _load_sarl_mm(**kwargs: Any) -> Any:
    from socnav_agents.sarl.pretrained import load_sarl_mm

    return load_sarl_mm(**kwargs)


def _load_socsarl_ol_obs(**kwargs: Any) -> Any:
    from socnav_agents.socsarl.pretrained import load_socsarl_obs

    return load_socsarl_obs(online=True, **kwargs)


def _load_socsarl(**kwargs: Any) -> Any:
    from socnav_agents.socsarl.pretrained import load_socsarl_fixed

    return load_socsarl_fixed(**kwargs)


def _load_socsarl_ol(**kwargs: Any) -> Any:
    from socnav_agents.socsarl.pretrained import load_socsarl_online

    return load_socsarl_online(**kwargs)


def _load_socsarl_paper(**kwargs: Any) -> Any:
    from socnav_agents.socsarl.pretrained import load_socsarl_fixed

    return load_socsarl_fixed(**{"combination": "paper", **kwargs})


def _load_socsarl_ol_paper(**kwargs: Any) -> Any:
    from socnav_agents.socsarl.pretrained import load_socsarl_online

    return load_socsarl_online(**{"combination": "paper", **kwargs})


def _load_ppo(**kwargs: Any) -> Any:
    from socnav_agents.ppo.policy import load_ppo

    return load_ppo(**kwargs)


def _load_social_module(**kwargs: Any) -> Any:
    from socnav_agents.socsarl.pretrained import load_social

    return load_social(**kwargs)


#: name -> loader(**kwargs) -> ready model.
PRETRAINED: dict[str, Callable[..., Any]] = {
    # The privileged SARL (query_env: CrowdNav's and the paper's setting), the reproduction
    # reference; "sarl-obs" looks ahead with what the observation holds.
    "sarl": _load_sarl,
    "sarl-obs": _load_sarl_obs,
    # The observation-only SARL with a crowd motion model (ETH/UCY prior, updated online).
    "sarl-mm": _load_sarl_mm,
    "socsarl": _load_socsarl,
    "socsarl-ol": _load_socsarl_ol,
    # The spec's literal combination rule Q + λ·S over every candidate (the two above use the
    # measured default, the trust region; docs/social.md).
    "socsarl-paper": _load_socsarl_paper,
    "socsarl-ol-paper": _load_socsarl_ol_paper,
    "socsarl-ol-obs": _load_socsarl_ol_obs,
    "social_module": _load_social_module,
    # SB3 PPO in the robot-centric frame with a deep set over humans (examples/train_ppo.py).
    "ppo": _load_ppo,
}


def register_pretrained(name: str, loader: Callable[..., Any]) -> None:
    """Add (or replace) a pretrained model loader under ``name``."""
    PRETRAINED[name] = loader


def load_pretrained(name: str, **kwargs: Any) -> Any:
    """Load the bundled pretrained model ``name`` (e.g. ``"sarl"``).

    Args:
        name: a key of :data:`PRETRAINED`.
        **kwargs: passed to the loader (e.g. ``env=`` to attach an env).

    Raises:
        ValueError: for an unknown name, listing the valid ones.
    """
    try:
        loader = PRETRAINED[name]
    except KeyError:
        raise ValueError(
            f"no pretrained model named {name!r}; valid names: {sorted(PRETRAINED)}"
        ) from None
    return loader(**kwargs)


__all__ = ["PRETRAINED", "load_pretrained", "register_pretrained"]
