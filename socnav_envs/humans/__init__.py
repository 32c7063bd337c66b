"""Human motion models and their registry.

``HUMAN_POLICIES[name](config)`` builds a policy for one episode from an
:class:`~socnav_envs.core.config.EnvConfig`. Names: ``orca``, ``social_force``, ``linear``,
``static``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from socnav_envs.core.config import EnvConfig
from socnav_envs.humans.base import CrowdArrays, CrowdState, HumanPolicy
from socnav_envs.humans.orca import OrcaPolicy
from socnav_envs.humans.simple import LinearPolicy, StaticPolicy


def _social_force(cfg: EnvConfig) -> HumanPolicy:
    from socnav_envs.core.config import config_from_dict
    from socnav_envs.humans.social_force import SocialForceConfig, SocialForcePolicy

    # Humans must reach their goal to turn back, so by default they do not stop short of it
    # (pysocialforce stops at 0.5 m); a user-given stop_distance_m wins.
    values = {"stop_distance_m": 0.0, **cfg.social_force}
    return SocialForcePolicy(config_from_dict(SocialForceConfig, values))


HUMAN_POLICIES: dict[str, Callable[[EnvConfig], HumanPolicy]] = {
    "orca": lambda cfg: OrcaPolicy(cfg.orca),
    "social_force": _social_force,
    "linear": lambda cfg: LinearPolicy(),
    "static": lambda cfg: StaticPolicy(),
}


def check_policy_name(name: str) -> None:
    if name not in HUMAN_POLICIES:
        raise ValueError(
            f"human policy {name!r} is not valid; allowed: {', '.join(sorted(HUMAN_POLICIES))}"
        )


def assign_policies(spec, num_humans: int, rng: np.random.Generator) -> list[str]:
    """One policy name per human from a name, a ``{name: fraction}`` mixture or a list.

    A mixture gets counts by largest remainder (e.g. 50 % of 5 -> 3 and 2, ties to the first
    listed) and a random assignment of humans to policies drawn from ``rng``.
    """
    if isinstance(spec, str):
        check_policy_name(spec)
        return [spec] * num_humans
    if isinstance(spec, tuple):
        for name in spec:
            check_policy_name(name)
        return list(spec)
    names = list(spec)
    for name in names:
        check_policy_name(name)
    exact = np.array([spec[n] * num_humans for n in names])
    counts = np.floor(exact).astype(int)
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[: num_humans - counts.sum()]] += 1
    assigned = [n for n, c in zip(names, counts) for _ in range(c)]
    return [assigned[i] for i in rng.permutation(num_humans)]


__all__ = [
    "HUMAN_POLICIES",
    "CrowdArrays",
    "CrowdState",
    "HumanPolicy",
    "LinearPolicy",
    "OrcaPolicy",
    "StaticPolicy",
    "assign_policies",
    "check_policy_name",
]
