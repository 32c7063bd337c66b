"""Recorded human trajectories: ETH/UCY and THOR-Magni loaders, resampled to 0.25 s.

Both loaders return a :class:`Scene`: the per-pedestrian tracks of one recording, each split at
gaps in its observations and linearly interpolated onto the scene's common 0.25 s grid (time
``k Δt`` after the scene's first observation), strictly inside each track's observed span (never
extrapolated). Tracks shorter than one tracklet (16 points = 3.75 s of span) are skipped and
counted; a file that yields no track at all is an error.

ETH/UCY (``*.txt``): one row per observation, ``frame  pedestrian_id  x_m  y_m``, rows sorted by
frame, read and checked by the project's one ETH/UCY reader,
:func:`socnav_envs.replay.recording.read_recording` (errors name the file and line: a row
without 4 columns, a value that is not a finite number, a frame or id that is not a whole
number, rows out of frame order, a pedestrian twice in one frame, frames off the common step).
Annotated frames are ``frame_period_s = 0.4 s`` apart; the frame-number step between
annotations is found from the data (the common step of the distinct frames: 10 in all the
shipped files, but not assumed).

THOR-Magni (``*.csv``, the public Zenodo release): optional metadata rows (``KEY,value,...``)
followed by a header row that starts with ``Frame`` and contains ``Time`` (seconds), then one row
per motion-capture frame at 100 Hz. Bodies have columns ``<body> Centroid_X``/``Centroid_Y``
(6-DoF export) or markers ``<body> - <k> X``/``Y`` (3-D export, averaged over tracked markers
like thor-magni-tools' "restoration"), or plain ``<body> X``/``<body> Y``; values in millimetres,
empty or ``NaN`` when untracked. Only bodies whose name starts with one of ``body_prefixes``
(default ``("Helmet",)``: the participants) are used; positions are converted to metres.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from socnav_agents.social.tracklets import TIME_STEP_S, TRACKLET_LENGTH
from socnav_envs.replay.recording import RecordingError, read_recording, resample_segment

ETH_UCY_FRAME_PERIOD_S = 0.4
"""Time between annotated ETH/UCY frames (2.5 Hz)."""
ETH_UCY_MAX_GAP_S = 0.6
"""A pedestrian's track is split where consecutive annotations are more than 0.6 s apart,
i.e. at any missing annotation (nominal spacing 0.4 s)."""
THOR_MAGNI_RATE_HZ = 100.0
THOR_MAGNI_MAX_GAP_S = 0.5
"""THOR-Magni tracks are split at untracked runs longer than 0.5 s; shorter marker dropouts
are bridged by the linear interpolation."""
MM_PER_M = 1000.0
SCENE_SUFFIXES = {".txt": "eth_ucy", ".csv": "thor_magni"}
"""File suffix → loader used by :func:`load_scene`."""


@dataclasses.dataclass(frozen=True)
class Track:
    """One pedestrian's continuous trajectory on the scene's 0.25 s grid.

    Attributes:
        person_id: the pedestrian's id in the file, with ``#<segment>`` appended when the
            pedestrian's observations were split at gaps.
        start_step: index of the first point on the scene grid (time ``start_step · Δt``).
        positions: ``(n, 2)`` positions in metres at grid steps ``start_step ... start_step+n-1``.
        recorded_times_s: scene times of the raw observations the track was interpolated from
            (used to put the ORCA copies through the same resampling).
    """

    person_id: str
    start_step: int
    positions: np.ndarray
    recorded_times_s: np.ndarray

    @property
    def end_step(self) -> int:
        """One past the last grid step."""
        return self.start_step + len(self.positions)


@dataclasses.dataclass(frozen=True)
class Scene:
    """The tracks of one recording.

    Attributes:
        name: file stem (e.g. ``"biwi_eth"``).
        source: path of the file.
        time_step_s: grid period Δt.
        recording_period_s: nominal time between raw observations (0.4 s, 0.01 s).
        tracks: usable tracks (at least ``min_points`` grid points each).
        n_skipped_short: tracks dropped for being shorter than ``min_points``.
    """

    name: str
    source: str
    time_step_s: float
    recording_period_s: float
    tracks: tuple[Track, ...]
    n_skipped_short: int


def _split_at_gaps(times_s: np.ndarray, max_gap_s: float) -> list[slice]:
    breaks = np.flatnonzero(np.diff(times_s) > max_gap_s + 1e-9) + 1
    bounds = [0, *breaks.tolist(), len(times_s)]
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def tracks_from_observations(
    person_ids: list[str],
    observations: list[tuple[np.ndarray, np.ndarray]],
    *,
    max_gap_s: float,
    time_step_s: float = TIME_STEP_S,
    min_points: int = TRACKLET_LENGTH,
) -> tuple[list[Track], int]:
    """Split each person's ``(times_s, positions)`` at gaps and resample the pieces.

    Returns:
        ``(tracks, n_skipped_short)``.
    """
    tracks: list[Track] = []
    skipped = 0
    for person, (times, positions) in zip(person_ids, observations, strict=True):
        pieces = _split_at_gaps(times, max_gap_s)
        for index, piece in enumerate(pieces):
            start, resampled = resample_segment(times[piece], positions[piece], time_step_s)
            if len(resampled) < min_points:
                skipped += 1
                continue
            pid = person if len(pieces) == 1 else f"{person}#{index}"
            tracks.append(Track(pid, start, resampled, times[piece].copy()))
    return tracks, skipped


def _require_file(path: Path) -> None:
    if not path.exists():
        raise RecordingError(f"recording not found: {path}")
    if not path.is_file():
        raise RecordingError(f"not a file: {path}")


def _scene(
    path: Path,
    person_ids: list[str],
    observations: list[tuple[np.ndarray, np.ndarray]],
    period_s: float,
    **resampling: float,
) -> Scene:
    """The :class:`Scene` of ``path``'s observations (:func:`tracks_from_observations` with
    ``resampling``: ``max_gap_s``, ``time_step_s``, ``min_points``); no usable track is an error.
    """
    tracks, skipped = tracks_from_observations(person_ids, observations, **resampling)
    if not tracks:
        min_points, time_step_s = resampling["min_points"], resampling["time_step_s"]
        raise RecordingError(
            f"{path}: no trajectory has at least {min_points} points at {time_step_s} s "
            f"({(min_points - 1) * time_step_s:.2f} s observed without a gap); "
            f"{skipped} trajectory piece(s) were too short"
        )
    return Scene(path.stem, str(path), resampling["time_step_s"], period_s, tuple(tracks), skipped)


def load_eth_ucy(
    path: str | Path,
    *,
    frame_period_s: float = ETH_UCY_FRAME_PERIOD_S,
    max_gap_s: float = ETH_UCY_MAX_GAP_S,
    time_step_s: float = TIME_STEP_S,
    min_points: int = TRACKLET_LENGTH,
) -> Scene:
    """Load an ETH/UCY ``frame  ped_id  x  y`` file as a :class:`Scene`.

    The file is read and checked by :func:`~socnav_envs.replay.recording.read_recording` (the
    replay env's reader); each pedestrian's observations are then split at gaps and resampled
    (:func:`tracks_from_observations`).

    Args:
        path: the ``.txt`` file.
        frame_period_s: seconds between annotated frames (0.4).
        max_gap_s: split a pedestrian's track where annotations are more than this apart.
        time_step_s: output grid period (0.25).
        min_points: shorter tracks are skipped (16, one tracklet).

    Raises:
        RecordingError: missing file, anything :func:`~socnav_envs.replay.recording.read_recording`
            refuses (named by file and line), or no usable track.
    """
    path = Path(path)
    _require_file(path)
    recording = read_recording(path, sample_period_s=frame_period_s)
    pedestrians = recording.pedestrians()
    return _scene(
        path,
        [str(pid) for pid, _, _ in pedestrians],
        [(times, positions) for _, times, positions in pedestrians],
        frame_period_s,
        max_gap_s=max_gap_s,
        time_step_s=time_step_s,
        min_points=min_points,
    )


def _thor_columns(header: list[str], prefixes: tuple[str, ...]) -> dict[str, list[tuple]]:
    """Body name → list of (x column, y column) index pairs, in order of preference."""
    index = {name.strip(): i for i, name in enumerate(header)}
    bodies: dict[str, list[tuple[int, int]]] = {}
    for name in index:
        body = name.split(" ")[0]
        if not body.startswith(prefixes) or body in bodies:
            continue
        centroid = (f"{body} Centroid_X", f"{body} Centroid_Y")
        plain = (f"{body} X", f"{body} Y")
        if all(c in index for c in centroid):
            bodies[body] = [(index[centroid[0]], index[centroid[1]])]
        elif all(c in index for c in plain):
            bodies[body] = [(index[plain[0]], index[plain[1]])]
        else:
            markers = []
            for column in index:
                if column.startswith(f"{body} - ") and column.endswith(" X"):
                    y_column = column[:-2] + " Y"
                    if y_column in index:
                        markers.append((index[column], index[y_column]))
            if markers:
                bodies[body] = markers
    return bodies


def _parse_cell(text: str, where: str) -> float:
    text = text.strip()
    if text == "" or text.lower() == "nan":
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise RecordingError(f"{where}: non-numeric value {text!r}") from None
    if math.isinf(value):
        raise RecordingError(f"{where}: infinite value {text!r}")
    return value


def load_thor_magni(
    path: str | Path,
    *,
    body_prefixes: tuple[str, ...] = ("Helmet",),
    max_gap_s: float = THOR_MAGNI_MAX_GAP_S,
    rate_hz: float = THOR_MAGNI_RATE_HZ,
    time_step_s: float = TIME_STEP_S,
    min_points: int = TRACKLET_LENGTH,
) -> Scene:
    """Load a THOR-Magni CSV (layout in the module docstring) as a :class:`Scene`.

    Args:
        path: the ``.csv`` file.
        body_prefixes: bodies to load (participants' helmets by default).
        max_gap_s: split a track at untracked runs longer than this.
        rate_hz: frame rate, used only when the file has no ``Time`` column (``Frame / rate``).
        time_step_s: output grid period (0.25).
        min_points: shorter tracks are skipped (16).

    Raises:
        RecordingError: missing file, no ``Frame`` header row, no ``Time``/``Frame`` column,
            no body columns, rows of the wrong length, non-numeric values, or no usable track.
    """
    path = Path(path)
    _require_file(path)
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    header_at = next((i for i, r in enumerate(rows) if r and r[0].strip() == "Frame"), None)
    if header_at is None:
        raise RecordingError(
            f"{path}: no header row starting with 'Frame' (THOR-Magni layout: metadata rows, "
            "then 'Frame,Time,<body> Centroid_X,...')"
        )
    header = [h.strip() for h in rows[header_at]]
    bodies = _thor_columns(header, tuple(body_prefixes))
    if not bodies:
        raise RecordingError(
            f"{path}: no position columns for bodies starting with {list(body_prefixes)} "
            "(expected '<body> Centroid_X'/'Centroid_Y', '<body> X'/'Y' or '<body> - <k> X'/'Y')"
        )
    time_column = header.index("Time") if "Time" in header else None
    body_names = sorted(bodies)
    columns = sorted({c for b in body_names for pair in bodies[b] for c in pair})
    times: list[float] = []
    values: list[list[float]] = []
    for row_no, row in enumerate(rows[header_at + 1 :], start=header_at + 2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise RecordingError(
                f"{path}:{row_no}: {len(row)} columns, the header has {len(header)}"
            )
        where = f"{path}:{row_no}"
        if time_column is not None:
            t = _parse_cell(row[time_column], f"{where} (Time)")
        else:
            t = _parse_cell(row[0], f"{where} (Frame)") / rate_hz
        if math.isnan(t):
            raise RecordingError(f"{where}: missing time stamp")
        times.append(t)
        values.append([_parse_cell(row[c], f"{where} ({header[c]})") for c in columns])
    if not times:
        raise RecordingError(f"{path}: no data rows after the header")
    t_all = np.asarray(times)
    if np.any(np.diff(t_all) <= 0):
        raise RecordingError(f"{path}: time stamps are not strictly increasing")
    table = np.asarray(values) / MM_PER_M
    col_of = {c: i for i, c in enumerate(columns)}
    person_ids, observations = [], []
    for body in body_names:
        xs = np.stack([table[:, col_of[x]] for x, _ in bodies[body]], axis=1)
        ys = np.stack([table[:, col_of[y]] for _, y in bodies[body]], axis=1)
        tracked = np.isfinite(xs) & np.isfinite(ys)
        count = tracked.sum(axis=1)
        ok = count > 0
        if not ok.any():
            continue
        x = np.where(tracked, xs, 0.0).sum(axis=1)[ok] / count[ok]
        y = np.where(tracked, ys, 0.0).sum(axis=1)[ok] / count[ok]
        person_ids.append(body)
        observations.append((t_all[ok] - t_all[0], np.stack([x, y], axis=1)))
    return _scene(
        path,
        person_ids,
        observations,
        1.0 / rate_hz,
        max_gap_s=max_gap_s,
        time_step_s=time_step_s,
        min_points=min_points,
    )


def load_scene(path: str | Path, **kwargs) -> Scene:
    """Load one recording, choosing the loader by suffix (``.txt`` ETH/UCY, ``.csv`` THOR)."""
    path = Path(path)
    _require_file(path)
    kind = SCENE_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise RecordingError(
            f"{path}: unknown recording type {path.suffix!r}; valid: {sorted(SCENE_SUFFIXES)}"
        )
    loader = load_eth_ucy if kind == "eth_ucy" else load_thor_magni
    return loader(path, **kwargs)


def recording_files(path: str | Path) -> list[Path]:
    """The recordings at ``path``: the file itself, or a directory's ``*.txt``/``*.csv``."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"data path not found: {path}")
    if path.is_file():
        return [path]
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in SCENE_SUFFIXES)
    if not files:
        raise RecordingError(
            f"{path}: no recordings (files ending in {sorted(SCENE_SUFFIXES)}) in this directory"
        )
    return files
