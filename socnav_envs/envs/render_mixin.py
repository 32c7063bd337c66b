"""Rendering, closing and pickling shared by the Gymnasium and PettingZoo envs."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import logger


class RenderMixin:
    """``render()``, ``close()`` and pickling for an env that describes its frame.

    The env provides ``render_mode``, ``metadata["render_fps"]``, its
    :class:`~socnav_envs.core.episode.Episode` as ``episode``, and ``render_state()`` returning
    a :class:`~socnav_envs.rendering.state.RenderState`. The pygame renderer is created on
    first use and never pickled.
    """

    _renderer: Any = None

    def _set_render_mode(self, render_mode: str | None) -> None:
        """Check and set ``render_mode`` (one of ``metadata["render_modes"]`` or ``None``)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not valid; allowed: "
                f"{self.metadata['render_modes']} or None"
            )
        self.render_mode = render_mode

    def _scene_fields(self) -> dict[str, Any]:
        """The :class:`RenderState` fields both envs fill alike: arena, bodies, trails, time.

        The robots are the world's first ``num_robots`` bodies, everything after them is drawn
        as a human (learnable humans too, which the world tracks like robots); routes, goals,
        names and text are each env's own. Only the humans present are drawn (a replayed
        pedestrian who has not entered yet or has left is not, ``Episode.human_present``).
        """
        ep = self.episode
        w = ep.world
        r = ep.num_robots
        here = ep.human_present
        bodies = np.concatenate([np.ones(r, dtype=bool), here])
        return {
            "arena_half_size_m": ep.scenario.arena_half_size_m,
            "robot_positions": w.positions[:r].copy(),
            "robot_radii": w.radii[:r].copy(),
            "robot_headings": w.robot_headings[:r].copy(),
            "human_positions": w.positions[r:][here],
            "human_radii": w.radii[r:][here],
            "human_policies": tuple(n for n, p in zip(ep.human_policy_names, here) if p),
            "human_goals": ep.human_goals[here],
            "human_group_ids": ep.human_group_ids[here],
            "trails": np.array(ep.trail)[:, bodies],
            "discomfort_dist_m": ep.config.discomfort_dist_m,
            "obstacles": w.obstacles,
            "time_s": ep.time_s,
            "step": ep.steps,
        }

    def render(self):
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        if not self.episode.progress:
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
