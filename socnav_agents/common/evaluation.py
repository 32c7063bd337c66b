"""Seeded evaluation over the env's own episode metrics."""

from __future__ import annotations

from typing import Any

import numpy as np


def env_for_lookahead(model: Any, env: Any) -> dict[str, Any]:
    """``{"env": env}`` for a model that looks ahead in the env it acts in (``query_env=True``,
    e.g. SARL, or any model that declares ``information = "privileged"``, e.g. SOCSARL-OL over
    it), so that it queries ``env`` and not the one it was trained or loaded with (such a model
    refuses an observation of another env's state); ``{}`` for any other model. Pass it to
    ``predict``."""
    privileged = getattr(model, "information", None) == "privileged"
    return {"env": env} if privileged or getattr(model, "query_env", False) else {}


def evaluate_policy_metrics(
    model: Any,
    env: Any,
    n_episodes: int = 500,
    seed: int = 10_000,
    deterministic: bool = True,
    **predict_kwargs: Any,
) -> dict[str, float]:
    """Run ``n_episodes`` episodes (episode k reset with ``seed + k``) and average the metrics.

    Args:
        model: anything with ``predict(obs, deterministic=...) -> (action, state)``.
        env: a single (non-vector) socnav env.
        n_episodes: number of test episodes.
        seed: seed of the first episode.
        deterministic: passed to ``predict``.
        **predict_kwargs: extra keywords for ``predict``; :func:`env_for_lookahead` adds
            ``env=env`` for a ``query_env`` model.

    Returns:
        ``success``, ``collision``, ``timeout`` rates, ``time_s`` (mean over successes),
        ``extra_distance_ratio`` (mean over successes), ``discomfort_frequency``,
        ``episodes``.
    """
    predict_kwargs = {**env_for_lookahead(model, env), **predict_kwargs}
    rows = []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic, **predict_kwargs)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        rows.append(info["metrics"])
    succ = [r for r in rows if r["success"]]
    return {
        "episodes": n_episodes,
        "success": float(np.mean([r["success"] for r in rows])),
        "collision": float(np.mean([r["collision"] for r in rows])),
        "timeout": float(np.mean([r["timeout"] for r in rows])),
        "time_s": float(np.mean([r["time_s"] for r in succ])) if succ else float("nan"),
        "extra_distance_ratio": (
            float(np.mean([r["extra_distance_ratio"] for r in succ])) if succ else float("nan")
        ),
        "discomfort_frequency": float(np.mean([r["discomfort_frequency"] for r in rows])),
    }
