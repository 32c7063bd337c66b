"""Rendering: one offscreen pygame Surface per env, frames out as RGB arrays, videos on disk.

``RenderState`` is imported eagerly (the envs build it every step); ``Renderer`` (pygame) and the
video helpers (imageio) are loaded on first use, so importing an env for training stays light.
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

from socnav_envs.rendering.state import RenderState

if TYPE_CHECKING:
    from socnav_envs.rendering.renderer import Renderer
    from socnav_envs.rendering.video import record_episode, write_video

# Keep ``import pygame`` quiet in this package's modules (it prints a banner to stdout
# otherwise); a user's choice wins. The package runs before any of its modules.
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

__all__ = ["Renderer", "RenderState", "record_episode", "write_video"]

_LAZY = {
    "Renderer": "socnav_envs.rendering.renderer",
    "write_video": "socnav_envs.rendering.video",
    "record_episode": "socnav_envs.rendering.video",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
