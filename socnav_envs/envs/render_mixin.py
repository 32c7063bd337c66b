"""Rendering, closing and pickling shared by the Gymnasium and PettingZoo envs."""

from __future__ import annotations

from typing import Any

from gymnasium import logger


class RenderMixin:
    """``render()``, ``close()`` and pickling for an env that describes its frame.

    The env provides ``render_mode``, ``metadata["render_fps"]``, a ``progress`` attribute once
    reset, and ``render_state()`` returning a
    :class:`~socnav_envs.rendering.state.RenderState`. The pygame renderer is created on first
    use and never pickled.
    """

    _renderer: Any = None

    def render(self):
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        if not hasattr(self, "progress"):
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from socnav_envs.rendering.renderer import Renderer

            self._renderer = Renderer()
        state = self.render_state()
        if self.render_mode == "rgb_array":
            return self._renderer.render(state)
        self._renderer.show(state, fps=self.metadata["render_fps"])
        return None

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_renderer"}

    def __setstate__(self, values: dict) -> None:
        self.__dict__.update(values)
        self._renderer = None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
