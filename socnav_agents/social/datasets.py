"""Offline data set of the social module: human tracklets (social) vs ORCA copies (non-social).

Pipeline (SOCSARL-OL spec, section 3, "Offline initialisation"), per recording:

1. Load the per-pedestrian tracks, resampled to 0.25 s (:mod:`socnav_agents.social.recordings`:
   ETH/UCY ``.txt`` and THOR-Magni ``.csv`` loaders).
2. Replay every human with an ORCA copy that follows the same start and intermediate goals while
   avoiding the other recorded humans (:mod:`socnav_agents.social.orca_replay`).
3. Optionally put the copies through the same resampling as the humans (``copy_sampling``).
4. Cut both into non-overlapping 16-point ``(x, y, v_x, v_y)`` tracklets, normalise each to its
   first point, and label human tracklets **1 (social)** and copies **0 (non-social)** — the
   paper's polarity (the released code inverts it; see ``label_polarity``).

``copy_sampling``:
    * ``"as_recorded"`` (default): the copy is sampled at the times the human was observed and
      linearly re-interpolated to 0.25 s exactly like the human. With low-rate recordings such as
      ETH/UCY (0.4 s) the humans' tracklets are piecewise linear between observations; without
      this step S could tell the classes apart by that resampling artefact alone instead of by
      behaviour. For 100 Hz THOR-Magni this step is a no-op in effect.
    * ``"simulated"``: the copy's simulator positions as they are.

``drop_stationary_pairs_m`` (our choice, not in the paper):
    A human who stands still for 4 s has a copy that also stands still (its goal 4 s ahead is
    where the human is), so the two tracklets are nearly identical (a few cm apart) but carry
    opposite labels: they teach S nothing and cap its accuracy. With a threshold ``d`` (metres),
    a human tracklet and the copy tracklet cut at the same time from its copy are both removed
    when *both* paths (sum of the 15 segment lengths, 3.75 s) are at most ``d``. A standing
    human whose copy moves (or vice versa) is kept. ``None`` or 0 keeps everything (paper).
    Counts per scene are recorded in ``info["scenes"][name]["dropped_stationary_pairs"]``.

``tracklet_stride`` (our choice, not in the paper, which cuts non-overlapping tracklets):
    points between the starts of consecutive tracklets of one track; ``None`` (default) = 16,
    non-overlapping. A smaller stride gives overlapping tracklets (more, correlated training
    data): use it for *training* data only, with ``split="track"`` so that overlapping
    tracklets do not land on both sides of the validation split, and evaluate held-out scenes
    on a data set built with the default stride.

Re-exports the recording loaders for convenience (``load_eth_ucy``, ``load_thor_magni``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from socnav_agents.social.orca_replay import OrcaReplayConfig, replay_scene
from socnav_agents.social.recordings import (
    RecordingError,
    Scene,
    load_eth_ucy,
    load_scene,
    load_thor_magni,
    recording_files,
)
from socnav_agents.social.tracklets import TRACKLET_LENGTH, cut_tracklets, normalize
from socnav_envs.files import atomic_path

__all__ = [
    "COPY_SAMPLINGS",
    "LABEL_POLARITIES",
    "DatasetError",
    "TrackletDataset",
    "build_dataset",
    "load_dataset",
    "load_eth_ucy",
    "load_thor_magni",
    "scene_tracklets",
    "stationary_pairs",
]

DROP_STATIONARY_PAIRS_M_DEFAULT: float | None = None
"""Default path threshold (m) of ``build_dataset(drop_stationary_pairs_m=...)``."""

COPY_SAMPLINGS = ("as_recorded", "simulated")
LABEL_POLARITIES = ("paper", "reference")
"""``"paper"``: humans 1, copies 0 (default). ``"reference"``: the released code's inversion."""
DATASET_FORMAT = "socnav.social_tracklets"
DATASET_VERSION = 1
_ARRAYS = {
    "tracklets": (np.float32, 3),
    "labels": (np.int8, 1),
    "scene_ids": (np.int32, 1),
    "track_ids": (np.int32, 1),
}


class DatasetError(ValueError):
    """A tracklet data set file is missing or malformed."""


@dataclasses.dataclass(frozen=True)
class TrackletDataset:
    """Labelled, normalised tracklets.

    Attributes:
        tracklets: ``(N, 16, 4)`` float32, each normalised to its first point (m, m/s).
        labels: ``(N,)`` int8, 1 = social (human), 0 = non-social (ORCA copy) by default.
        scene_ids: ``(N,)`` int32 index into ``scene_names``.
        track_ids: ``(N,)`` int32 index of the human track within its scene (a copy shares its
            human's id).
        scene_names: names of the recordings.
        info: build options and per-scene counts (JSON-serialisable).
    """

    tracklets: np.ndarray
    labels: np.ndarray
    scene_ids: np.ndarray
    track_ids: np.ndarray
    scene_names: tuple[str, ...]
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        _validate(self, "dataset")

    def __len__(self) -> int:
        return len(self.labels)

    def subset(self, mask: np.ndarray) -> TrackletDataset:
        """The tracklets where ``mask`` (boolean or index array) selects; same scene names."""
        return TrackletDataset(
            self.tracklets[mask],
            self.labels[mask],
            self.scene_ids[mask],
            self.track_ids[mask],
            self.scene_names,
            dict(self.info),
        )

    def scene(self, name: str) -> TrackletDataset:
        """The tracklets of one scene."""
        if name not in self.scene_names:
            raise ValueError(f"unknown scene {name!r}; scenes: {list(self.scene_names)}")
        return self.subset(self.scene_ids == self.scene_names.index(name))

    def counts(self) -> dict[str, dict[str, int]]:
        """Per scene: ``{"social": n1, "non_social": n0}``."""
        out = {}
        for index, name in enumerate(self.scene_names):
            labels = self.labels[self.scene_ids == index]
            out[name] = {"social": int((labels == 1).sum()), "non_social": int((labels == 0).sum())}
        return out

    def save(self, path: str | Path) -> Path:
        """Write an uncompressed ``.npz`` (no pickled objects)."""
        path = Path(path)
        header = {"format": DATASET_FORMAT, "version": DATASET_VERSION, "info": self.info}
        with atomic_path(path) as tmp, tmp.open("wb") as handle:
            np.savez(
                handle,
                tracklets=self.tracklets,
                labels=self.labels,
                scene_ids=self.scene_ids,
                track_ids=self.track_ids,
                scene_names=np.asarray(self.scene_names, dtype=np.str_),
                header=np.asarray(json.dumps(header, sort_keys=True), dtype=np.str_),
            )
        return path


def _validate(ds: TrackletDataset, where: str) -> None:
    for name, (dtype, ndim) in _ARRAYS.items():
        array = getattr(ds, name)
        if not isinstance(array, np.ndarray) or array.dtype != dtype or array.ndim != ndim:
            got = f"{array.dtype} {array.ndim}-D" if isinstance(array, np.ndarray) else type(array)
            raise DatasetError(
                f"{where}: {name} must be a {ndim}-D {np.dtype(dtype)} array, got {got}"
            )
    n = len(ds.tracklets)
    if ds.tracklets.shape[1:] != (TRACKLET_LENGTH, 4):
        raise DatasetError(
            f"{where}: tracklets must have shape (N, {TRACKLET_LENGTH}, 4), "
            f"got {ds.tracklets.shape}"
        )
    for name in ("labels", "scene_ids", "track_ids"):
        if len(getattr(ds, name)) != n:
            raise DatasetError(
                f"{where}: {name} has {len(getattr(ds, name))} entries, expected {n}"
            )
    if not np.all(np.isfinite(ds.tracklets)):
        raise DatasetError(f"{where}: tracklets contain NaN or inf")
    if np.any(ds.tracklets[:, 0, :2] != 0):
        raise DatasetError(f"{where}: tracklets are not normalised (first point must be (0, 0))")
    if not np.isin(ds.labels, (0, 1)).all():
        raise DatasetError(f"{where}: labels must be 0 or 1")
    if n and (ds.scene_ids.min() < 0 or ds.scene_ids.max() >= len(ds.scene_names)):
        raise DatasetError(f"{where}: scene_ids out of range for {len(ds.scene_names)} scene names")


def load_dataset(path: str | Path) -> TrackletDataset:
    """Load and validate a data set written by :meth:`TrackletDataset.save` (no pickle).

    Raises:
        DatasetError: missing file, not an npz, missing or unexpected arrays, wrong dtypes or
            shapes, unknown format, unnormalised tracklets or labels other than 0/1.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"data set file not found: {path}")
    expected = set(_ARRAYS) | {"scene_names", "header"}
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = set(archive.files)
            if names != expected:
                raise DatasetError(
                    f"{path}: expected arrays {sorted(expected)}, got {sorted(names)} "
                    f"(missing {sorted(expected - names)}, unexpected {sorted(names - expected)})"
                )
            arrays = {name: archive[name] for name in expected}
    except DatasetError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        raise DatasetError(f"{path} is not a readable .npz data set: {exc}") from exc
    try:
        header = json.loads(str(arrays["header"]))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: header is not JSON: {exc}") from exc
    if header.get("format") != DATASET_FORMAT or header.get("version") != DATASET_VERSION:
        raise DatasetError(
            f"{path}: unsupported data set format {header.get('format')!r} "
            f"v{header.get('version')!r} (expected {DATASET_FORMAT!r} v{DATASET_VERSION})"
        )
    if arrays["scene_names"].dtype.kind != "U" or arrays["scene_names"].ndim != 1:
        raise DatasetError(f"{path}: scene_names must be a 1-D string array")
    return TrackletDataset(
        arrays["tracklets"],
        arrays["labels"],
        arrays["scene_ids"],
        arrays["track_ids"],
        tuple(str(s) for s in arrays["scene_names"]),
        header.get("info", {}),
    )


def _as_recorded(copy: np.ndarray, start_step: int, dt: float, times_s: np.ndarray) -> np.ndarray:
    """Sample a copy at the human's observation times, then re-interpolate onto the grid."""
    grid = (start_step + np.arange(len(copy))) * dt
    inside = times_s[(times_s >= grid[0] - 1e-9) & (times_s <= grid[-1] + 1e-9)]
    knots = np.unique(np.concatenate([[grid[0]], inside, [grid[-1]]]))
    sampled = np.stack([np.interp(knots, grid, copy[:, d]) for d in range(2)], axis=1)
    return np.stack([np.interp(grid, knots, sampled[:, d]) for d in range(2)], axis=1)


def scene_tracklets(
    scene: Scene,
    replay: OrcaReplayConfig | None = None,
    copy_sampling: str = "as_recorded",
    tracklet_stride: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised human and copy tracklets of one scene.

    ``tracklet_stride`` (points between tracklet starts, see
    :func:`~socnav_agents.social.tracklets.cut_tracklets`): ``None`` = 16, non-overlapping.

    Returns:
        ``(human, copies, track_ids)``: two ``(k, 16, 4)`` float64 arrays of normalised
        tracklets, row ``r`` of ``copies`` cut from the copy of the human of row ``r``, and the
        ``(k,)`` index of that human's track in ``scene.tracks``.
    """
    if copy_sampling not in COPY_SAMPLINGS:
        raise ValueError(f"unknown copy_sampling {copy_sampling!r}; valid: {list(COPY_SAMPLINGS)}")
    copies = replay_scene(scene, replay)
    dt = scene.time_step_s
    human, robot, ids = [], [], []
    for index, (track, copy) in enumerate(zip(scene.tracks, copies, strict=True)):
        if copy_sampling == "as_recorded":
            copy = _as_recorded(copy, track.start_step, dt, track.recorded_times_s)
        h = cut_tracklets(track.positions, dt, stride=tracklet_stride)
        c = cut_tracklets(copy, dt, stride=tracklet_stride)
        human.append(h)
        robot.append(c)
        ids.append(np.full(len(h), index, dtype=np.int32))
    return (
        normalize(np.concatenate(human)),
        normalize(np.concatenate(robot)),
        np.concatenate(ids),
    )


def stationary_pairs(human: np.ndarray, copies: np.ndarray, max_path_m: float) -> np.ndarray:
    """Rows where both the human tracklet and its copy's tracklet move at most ``max_path_m``.

    Args:
        human: ``(k, L, 4)`` human tracklets.
        copies: ``(k, L, 4)`` copy tracklets, row ``r`` cut from the copy of row ``r``'s human.
        max_path_m: path-length threshold in metres (sum of the ``L - 1`` segment lengths).

    Returns:
        ``(k,)`` boolean mask.
    """
    human, copies = np.asarray(human), np.asarray(copies)
    if human.shape != copies.shape or human.ndim != 3:
        raise ValueError(
            f"human and copies must be (k, L, 4) arrays of one shape, got {human.shape} and "
            f"{copies.shape}"
        )
    if not max_path_m >= 0:
        raise ValueError(f"max_path_m must be >= 0, got {max_path_m}")

    def path(t: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.diff(t[:, :, :2], axis=1), axis=-1).sum(axis=1)

    return (path(human) <= max_path_m) & (path(copies) <= max_path_m)


def build_dataset(
    data: str | Path | list[str | Path],
    *,
    replay: OrcaReplayConfig | None = None,
    copy_sampling: str = "as_recorded",
    label_polarity: str = "paper",
    loader_kwargs: dict[str, Any] | None = None,
    log=None,
    drop_stationary_pairs_m: float | None = DROP_STATIONARY_PAIRS_M_DEFAULT,
    tracklet_stride: int | None = None,
) -> TrackletDataset:
    """Build the offline data set from recordings.

    Args:
        data: a recording file, a directory of recordings (``*.txt`` ETH/UCY, ``*.csv``
            THOR-Magni) or a list of files.
        replay: ORCA copy parameters (:class:`OrcaReplayConfig`).
        copy_sampling: ``"as_recorded"`` (default) or ``"simulated"`` (module docstring).
        label_polarity: ``"paper"`` (humans 1) or ``"reference"`` (humans 0).
        loader_kwargs: extra keyword arguments for the recording loaders (e.g. ``min_points``).
        log: optional callable receiving one line of text per scene.
        drop_stationary_pairs_m: remove human/copy tracklet pairs that both move at most this
            far (module docstring); ``None`` or 0 keeps all.
        tracklet_stride: points between the starts of consecutive tracklets of a track
            (module docstring); ``None`` (default) = 16, the paper's non-overlapping tracklets.

    Raises:
        RecordingError: a recording is missing, malformed or yields no trajectory.
    """
    if label_polarity not in LABEL_POLARITIES:
        raise ValueError(
            f"unknown label_polarity {label_polarity!r}; valid: {list(LABEL_POLARITIES)}"
        )
    replay = replay or OrcaReplayConfig()
    if isinstance(data, (str, Path)):
        files = recording_files(data)
    else:
        files = [Path(p) for p in data]
        if not files:
            raise RecordingError("no recordings given")
    human_label = 1 if label_polarity == "paper" else 0
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    names: list[str] = []
    per_scene: dict[str, dict[str, int]] = {}
    for scene_id, path in enumerate(files):
        scene = load_scene(path, **(loader_kwargs or {}))
        if scene.name in names:
            raise RecordingError(f"two recordings are named {scene.name!r}; rename one")
        human, copies, ids = scene_tracklets(scene, replay, copy_sampling, tracklet_stride)
        n_dropped = 0
        if drop_stationary_pairs_m:
            standing = stationary_pairs(human, copies, drop_stationary_pairs_m)
            n_dropped = int(standing.sum())
            human, copies, ids = human[~standing], copies[~standing], ids[~standing]
            if len(human) == 0:
                raise RecordingError(
                    f"{path}: every tracklet pair is stationary "
                    f"(drop_stationary_pairs_m={drop_stationary_pairs_m})"
                )
        tracklets = np.concatenate([human, copies]).astype(np.float32)
        labels = np.concatenate(
            [np.full(len(human), human_label), np.full(len(copies), 1 - human_label)]
        ).astype(np.int8)
        parts.append((tracklets, labels, np.full(len(labels), scene_id, np.int32), np.tile(ids, 2)))
        names.append(scene.name)
        per_scene[scene.name] = {
            "tracks": len(scene.tracks),
            "skipped_short": scene.n_skipped_short,
            "social": int((labels == 1).sum()),
            "non_social": int((labels == 0).sum()),
            "dropped_stationary_pairs": n_dropped,
        }
        if log is not None:
            c = per_scene[scene.name]
            line = (
                f"{scene.name}: {c['tracks']} tracks ({c['skipped_short']} too short, skipped), "
                f"social {c['social']}, non-social {c['non_social']}"
            )
            if drop_stationary_pairs_m:
                line += f", {n_dropped} stationary pairs dropped"
            log(line)
    info = {
        "replay": json.loads(json.dumps(dataclasses.asdict(replay))),  # tuples -> lists
        "copy_sampling": copy_sampling,
        "label_polarity": label_polarity,
        "loader_kwargs": loader_kwargs or {},
        "drop_stationary_pairs_m": drop_stationary_pairs_m,
        "tracklet_stride": tracklet_stride,
        "scenes": per_scene,
    }
    tracklets, labels, scene_ids, track_ids = (np.concatenate(a) for a in zip(*parts, strict=True))
    return TrackletDataset(
        tracklets, labels, scene_ids, track_ids.astype(np.int32), tuple(names), info
    )
