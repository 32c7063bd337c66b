"""The social module of SOCSARL-OL (offline part): tracklets, network S, data sets, training.

See ``docs/social.md``. Quick use at action-selection time::

    from socnav_agents.social import candidate_tracklets, load_bundled_social_module

    S = load_bundled_social_module()
    social = S.score(candidate_tracklets(robot_history, candidate_velocities))  # (A,) in [0, 1]
"""

from socnav_agents.social.datasets import (
    DatasetError,
    TrackletDataset,
    build_dataset,
    load_dataset,
    scene_tracklets,
)
from socnav_agents.social.network import (
    PRETRAINED_WEIGHTS,
    CheckpointError,
    SocialModule,
    SocialModuleConfig,
    load_bundled_social_module,
    load_social_module,
    save_social_module,
)
from socnav_agents.social.orca_replay import OrcaReplayConfig, replay_scene
from socnav_agents.social.recordings import (
    RecordingError,
    Scene,
    Track,
    load_eth_ucy,
    load_scene,
    load_thor_magni,
)
from socnav_agents.social.tracklets import (
    OBSERVED_POINTS,
    PREDICTED_POINTS,
    TIME_STEP_S,
    TRACKLET_LENGTH,
    candidate_tracklets,
    cut_tracklets,
    extra_distance_ratio,
    normalize,
    segment_extra_distance_ratio,
    social_labels,
)
from socnav_agents.social.training import (
    TrainingHistory,
    evaluate_social_module,
    leave_one_scene_out,
    train_social_module,
)

__all__ = [
    "OBSERVED_POINTS",
    "PREDICTED_POINTS",
    "PRETRAINED_WEIGHTS",
    "TIME_STEP_S",
    "TRACKLET_LENGTH",
    "CheckpointError",
    "DatasetError",
    "OrcaReplayConfig",
    "RecordingError",
    "Scene",
    "SocialModule",
    "SocialModuleConfig",
    "Track",
    "TrackletDataset",
    "TrainingHistory",
    "build_dataset",
    "candidate_tracklets",
    "cut_tracklets",
    "evaluate_social_module",
    "extra_distance_ratio",
    "leave_one_scene_out",
    "load_bundled_social_module",
    "load_dataset",
    "load_eth_ucy",
    "load_scene",
    "load_social_module",
    "load_thor_magni",
    "normalize",
    "replay_scene",
    "save_social_module",
    "scene_tracklets",
    "segment_extra_distance_ratio",
    "social_labels",
    "train_social_module",
]
