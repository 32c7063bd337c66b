"""Ready SOCSARL / SOCSARL-OL policies from the bundled weights (SARL + social module S)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from socnav_agents.social.network import load_bundled_social_module, load_social_module
from socnav_agents.socsarl.checkpoint import SarlBase
from socnav_agents.socsarl.social_policy import SocialNavigationPolicy, load_sarl_base


def load_socsarl(
    online: bool = True,
    sarl_path: str | Path | None = None,
    social_path: str | Path | None = None,
    env: Any = None,
    sarl_kwargs: dict[str, Any] | None = None,
    social_module: Any = None,
    **policy_kwargs: Any,
) -> SocialNavigationPolicy:
    """SOCSARL-OL (``online=True``) or SOCSARL around the bundled SARL and the bundled S.

    Args:
        online: online context learning on (SOCSARL-OL) or off (SOCSARL, fixed S).
        sarl_path: SARL checkpoint stem (default: the bundled ``socnav_agents/pretrained/sarl``).
        social_path: S ``.safetensors`` (default: the bundled ``social_module.safetensors``).
        env: optional env attached to SARL (``query_env``) and used by the ORCA fallback.
        sarl_kwargs: SARL hyper-parameters overriding the stored ones (e.g. ``query_env=True``).
        social_module: a :class:`~socnav_agents.social.network.SocialModule` to use instead of
            loading one (``social_path`` must then be ``None``).
        **policy_kwargs: :class:`SocialNavigationPolicy` keywords (``social_weight``,
            ``carry_over``, ``retrain_epochs``, ...).

    Raises:
        FileNotFoundError: the SARL weights are missing (not trained / not shipped yet).
    """
    provenance = SarlBase(None if sarl_path is None else Path(sarl_path), sarl_kwargs or {})
    base = load_sarl_base(provenance, env)
    if social_module is not None and social_path is not None:
        raise ValueError("pass social_path or social_module, not both")
    module = social_module
    if module is None:
        module = load_social_module(social_path) if social_path else load_bundled_social_module()
    # What save() records as the base (the SARL weights are referenced, not copied).
    return SocialNavigationPolicy(
        base, module, online=online, env=env, sarl_base=provenance, **policy_kwargs
    )


def load_socsarl_obs(online: bool = True, **kwargs: Any) -> SocialNavigationPolicy:
    """SOCSARL(-OL) over the observation-only SARL (``socsarl-ol-obs``): the bundled S on the
    bundled ``sarl-obs`` weights, ``query_env=False``; ``predict(obs)`` needs no env.

    Raises:
        ValueError: ``sarl_path`` or ``query_env=True`` given (use :func:`load_socsarl`).
    """
    from socnav_agents.common.checkpoints import PRETRAINED_DIR
    from socnav_agents.sarl.pretrained import OBSERVATION_ONLY

    sarl_kwargs = dict(kwargs.pop("sarl_kwargs", None) or {})
    if "sarl_path" in kwargs or sarl_kwargs.get("query_env"):
        raise ValueError(
            "socsarl-ol-obs is SOCSARL-OL over the bundled observation-only SARL; for another "
            "base use load_socsarl(sarl_path=..., sarl_kwargs=...)"
        )
    sarl_kwargs["query_env"] = False
    return load_socsarl(
        online=online,
        sarl_path=PRETRAINED_DIR / OBSERVATION_ONLY,
        sarl_kwargs=sarl_kwargs,
        **kwargs,
    )


def load_socsarl_fixed(**kwargs: Any) -> SocialNavigationPolicy:
    """SOCSARL: the bundled SARL + the bundled S, no online learning."""
    return load_socsarl(online=False, **kwargs)


def load_socsarl_online(**kwargs: Any) -> SocialNavigationPolicy:
    """SOCSARL-OL: the bundled SARL + the bundled S, adapted online."""
    return load_socsarl(online=True, **kwargs)


def load_social(path: str | Path | None = None, output: str | None = None):
    """The bundled social module S (or the one at ``path``), eval mode."""
    if path is None:
        return load_bundled_social_module(output=output)
    module = load_social_module(path)
    if output is not None:
        import dataclasses

        module.config = dataclasses.replace(module.config, output=output)
    return module
