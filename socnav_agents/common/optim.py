"""The one optimizer registry of the agents: SARL (RL and imitation), and S offline and online.

Every site names its optimizer with a key of :data:`OPTIMIZERS` and builds it with
:func:`make_optimizer`. What differs between the sites is an explicit argument, not a second
table: SARL's ``"sgd"`` has momentum 0.9 (the reference CrowdNav's,
:data:`socnav_agents.sarl.value_policy.SGD_MOMENTUM`), S's offline and online ``"sgd"`` has none;
only the offline training of S uses weight decay.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

OPTIMIZERS: dict[str, type[torch.optim.Optimizer]] = {
    "rmsprop": torch.optim.RMSprop,
    "adam": torch.optim.Adam,
    "sgd": torch.optim.SGD,
}
"""Optimizer name → torch class (``"rmsprop"`` is the papers' for both SARL and S)."""


def check_optimizer(name: str, argument: str = "optimizer") -> str:
    """``name`` if it is a key of :data:`OPTIMIZERS`.

    Args:
        name: the optimizer name to check.
        argument: the caller's argument name, used in the message.

    Raises:
        ValueError: naming the bad value and listing the valid ones.
    """
    if not isinstance(name, str) or name not in OPTIMIZERS:
        raise ValueError(f"{argument}={name!r} is not valid; allowed: {sorted(OPTIMIZERS)}")
    return name


def make_optimizer(
    name: str,
    params: Iterable[torch.nn.Parameter],
    *,
    lr: float,
    weight_decay: float = 0.0,
    sgd_momentum: float = 0.0,
    argument: str = "optimizer",
) -> torch.optim.Optimizer:
    """Build the optimizer ``name`` over ``params``.

    Args:
        name: a key of :data:`OPTIMIZERS`.
        params: the parameters to optimise.
        lr: learning rate.
        weight_decay: L2 weight decay (0: none, torch's default for all three).
        sgd_momentum: momentum of ``"sgd"`` (0: none, torch's default); the other optimizers
            have no such argument and ignore it.
        argument: the caller's argument name, for the error message.

    Raises:
        ValueError: an unknown name (the message lists the valid ones).
    """
    cls = OPTIMIZERS[check_optimizer(name, argument)]
    kwargs = {"lr": lr, "weight_decay": weight_decay}
    if cls is torch.optim.SGD:
        kwargs["momentum"] = sgd_momentum
    return cls(params, **kwargs)


__all__ = ["OPTIMIZERS", "check_optimizer", "make_optimizer"]
