"""The replay crowd's configuration (``EnvConfig.replay``)."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from socnav_envs.core.config_base import ConfigError, config_from_dict

#: Models a replayed pedestrian can switch to when the robot comes near (``reactive=``).
REACTIVE_MODELS = ("orca", "social_force")


def _positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name}={value!r} must be a finite number")
    if value <= 0:
        raise ConfigError(f"{name}={value!r} must be > 0")


@dataclass(frozen=True)
class ReplayConfig:
    """Which recording a replay crowd plays, which part of it, and how its people react.

    Attributes:
        recording: the name of a shipped scene (``socnav_envs.replay.SCENES``: ``"biwi_eth"``,
            ``"biwi_hotel"``, ``"crowds_zara01"``, ``"students003"``) or the path of any file in
            the ETH/UCY format (``frame id x y``; relative paths from the working directory).
        window_length_s: length of the replayed part of the recording; at least the episode's
            time limit, so that the recording covers every step of an episode.
        window_start_s: start of the window, seconds after the recording's first frame, on the
            controller grid (a multiple of Δt); ``None`` (default): drawn per episode from the
            env's generator, uniformly over the controller steps at which a whole window fits.
        path_length_m: length of the robot's straight start-goal segment, centred on the busy
            point of the window and across the dominant flow (docs/replay.md has the rule).
        reactive: ``None`` (default): every pedestrian follows the recording whatever the robot
            does; ``"orca"`` or ``"social_force"``: a pedestrian switches to that model, for
            good, once the robot comes within ``reactive_radius_m`` of it, walking on to the end
            of its recorded track.
        reactive_radius_m: robot-pedestrian centre distance at which a pedestrian switches.
        sample_period_s: seconds between two annotated frames of the recording (ETH/UCY:
            0.4 s, every 10 video frames).
    """

    recording: str = "biwi_eth"
    window_length_s: float = 30.0
    window_start_s: float | None = None
    path_length_m: float = 8.0
    reactive: str | None = None
    reactive_radius_m: float = 2.0
    sample_period_s: float = 0.4

    def __post_init__(self) -> None:
        if isinstance(self.recording, os.PathLike):
            object.__setattr__(self, "recording", os.fspath(self.recording))
        if not isinstance(self.recording, str) or not self.recording:
            raise ConfigError(
                f"recording={self.recording!r} must be a shipped scene name or a file path"
            )
        _positive("window_length_s", self.window_length_s)
        if self.window_start_s is not None:
            value = self.window_start_s
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and value >= 0)
            ):
                raise ConfigError(f"window_start_s={value!r} must be None or a number >= 0")
        _positive("path_length_m", self.path_length_m)
        if self.reactive is not None and self.reactive not in REACTIVE_MODELS:
            raise ConfigError(
                f"reactive={self.reactive!r} is not valid; allowed: None, "
                f"{', '.join(map(repr, REACTIVE_MODELS))}"
            )
        _positive("reactive_radius_m", self.reactive_radius_m)
        _positive("sample_period_s", self.sample_period_s)


def replay_config(value: Any) -> ReplayConfig | None:
    """``EnvConfig.replay`` normalised: ``None``, a :class:`ReplayConfig`, or a dict of its
    fields."""
    if value is None or isinstance(value, ReplayConfig):
        return value
    if isinstance(value, Mapping):
        return config_from_dict(ReplayConfig, value)
    raise ConfigError(f"replay={value!r} must be a ReplayConfig, a dict of its fields or None")
