"""What every config dataclass of the package builds on: :class:`ConfigError` and
:func:`config_from_dict`.

A leaf module (it imports nothing of socnav): the configs that :class:`~socnav_envs.core.config.
EnvConfig` holds (``SensorConfig``, ``ReplayConfig``, ``GroupConfig``) live beside the code that
uses them and import these two from here, so that :mod:`socnav_envs.core.config` can import
them without an import cycle. Both are re-exported by :mod:`socnav_envs.core.config`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """An invalid configuration key or value."""


def config_from_dict(cls: type[T], values: Mapping[str, Any]) -> T:
    """Build the dataclass ``cls`` from a mapping, rejecting unknown keys with a clear error."""
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown {cls.__name__} key(s) {unknown}; valid keys: {', '.join(sorted(names))}"
        )
    return cls(**values)
