"""Crowds of real recorded pedestrians (ETH/UCY format), replayed in the simulator.

* :mod:`~socnav_envs.replay.recording` reads and checks a recording and resamples it to the
  controller rate;
* :mod:`~socnav_envs.replay.scene` turns it into human slots, windows and the robot's route;
* :mod:`~socnav_envs.replay.crowd` is the ``"replay"`` scenario and the crowd of an episode;
* :class:`~socnav_envs.replay.config.ReplayConfig` is ``EnvConfig.replay``.

``ReplayCrowd-v0`` (:class:`~socnav_envs.envs.registered.ReplayCrowdEnv`) is the env; the
shipped scenes (``SCENES``) live in ``socnav_envs/data/replay``. Guide: docs/replay.md.
"""

from socnav_envs.replay.config import REACTIVE_MODELS, ReplayConfig
from socnav_envs.replay.crowd import ReplayCrowd, ReplayScenario
from socnav_envs.replay.recording import (
    SAMPLE_PERIOD_S,
    Recording,
    RecordingError,
    Track,
    parse_recording,
    read_recording,
)
from socnav_envs.replay.scene import SCENES, ReplayScene, ReplayWindow, load_recording

__all__ = [
    "REACTIVE_MODELS",
    "SAMPLE_PERIOD_S",
    "SCENES",
    "Recording",
    "RecordingError",
    "ReplayConfig",
    "ReplayCrowd",
    "ReplayScenario",
    "ReplayScene",
    "ReplayWindow",
    "Track",
    "load_recording",
    "parse_recording",
    "read_recording",
]
