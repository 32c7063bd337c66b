"""Pedestrian recordings in the ETH/UCY format, read and resampled to the controller rate.

The format (the ``raw/all_data`` files of the trajectory-prediction literature): one row per
observation, ``frame  pedestrian_id  x_m  y_m``, separated by tabs or spaces, rows sorted by
frame. Annotated frames lie on one common step (10 video frames in ETH/UCY) that is one sample
period apart (0.4 s, 2.5 Hz); positions are metres in a world frame. Blank lines and lines
starting with ``#`` are skipped.

:func:`read_recording` checks every row and names the file and line of anything wrong; the
file is only parsed as numbers, never executed. :meth:`Recording.tracks` interpolates each
pedestrian linearly to the controller times ``k·Δt`` (Δt = 0.25 s by default) counted from the
recording's first frame (:func:`resample_segment`, one pedestrian's piece);
:meth:`Recording.pedestrians` gives each pedestrian's raw observations.

This is the one ETH/UCY reader of the project: the social module's loader
(``socnav_agents.social.recordings.load_eth_ucy``) reads through it too.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Time between two annotated frames of ETH/UCY (every 10 video frames at 25 fps), seconds.
SAMPLE_PERIOD_S = 0.4
COLUMNS = ("frame", "pedestrian_id", "x_m", "y_m")
#: Tolerance (in controller steps) for a sample time that falls on a controller time.
_STEP_TOL = 1e-9


class RecordingError(ValueError):
    """A recording that is missing, does not follow its format (the message names the file and
    line) or yields no usable trajectory."""


@dataclass(frozen=True)
class Track:
    """One pedestrian resampled to the controller rate.

    Attributes:
        pedestrian_id: the id of the recording.
        first_step: controller step k (time k·Δt after the recording's first frame) of the
            first position.
        positions: (k, 2) positions at steps ``first_step .. first_step + k - 1`` (m).
    """

    pedestrian_id: int
    first_step: int
    positions: np.ndarray

    @property
    def last_step(self) -> int:
        return self.first_step + len(self.positions) - 1


@dataclass(frozen=True)
class Recording:
    """A checked recording: every observation as arrays, rows sorted by frame.

    Attributes:
        name: where it came from (a file name or a scene name), for messages.
        frames: (r,) frame numbers (ints); ``ids``: (r,) pedestrian ids (ints);
            ``positions``: (r, 2) metres.
        frame_step: the common step between annotated frames.
        sample_period_s: seconds between two annotated frames.
    """

    name: str
    frames: np.ndarray
    ids: np.ndarray
    positions: np.ndarray
    frame_step: int
    sample_period_s: float = SAMPLE_PERIOD_S

    @property
    def sample_times_s(self) -> np.ndarray:
        """(r,) time of each observation after the first frame, seconds."""
        return (self.frames - self.frames[0]) / self.frame_step * self.sample_period_s

    @property
    def duration_s(self) -> float:
        return float((self.frames[-1] - self.frames[0]) / self.frame_step * self.sample_period_s)

    def pedestrians(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """Every pedestrian's observations, ordered by id: ``(id, times_s, positions)``.

        ``times_s`` (k,) are the pedestrian's :attr:`sample_times_s` in frame order and
        ``positions`` (k, 2) its positions at those times (m), fresh arrays.
        """
        order = np.lexsort((self.frames, self.ids))
        ids, times, xy = self.ids[order], self.sample_times_s[order], self.positions[order]
        bounds = np.flatnonzero(np.diff(ids)) + 1
        return [
            (int(ids[rows[0]]), times[rows], xy[rows])
            for rows in np.split(np.arange(len(ids)), bounds)
        ]

    def tracks(self, time_step_s: float) -> list[Track]:
        """Every pedestrian's track, linearly interpolated to the controller times k·Δt.

        A pedestrian is resampled on the controller steps between its first and its last
        observation (inclusive, :func:`resample_segment`); across a gap in its observations the
        interpolation is linear too. A pedestrian seen at a single instant that falls between
        controller steps has no track. Tracks are ordered by pedestrian id.
        """
        if not (isinstance(time_step_s, (int, float)) and math.isfinite(time_step_s)) or (
            time_step_s <= 0
        ):
            raise ValueError(f"time_step_s={time_step_s!r} must be a finite number > 0")
        tracks = []
        for pid, times, xy in self.pedestrians():
            first, positions = resample_segment(times, xy, time_step_s)
            if len(positions):
                tracks.append(Track(pid, first, positions))
        return tracks


def resample_segment(
    times_s: np.ndarray, positions: np.ndarray, time_step_s: float
) -> tuple[int, np.ndarray]:
    """Linear interpolation of one pedestrian's observations onto the times ``k · time_step_s``.

    Only the times inside ``[times_s[0], times_s[-1]]`` are produced (no extrapolation; a time
    within 1e-9 steps of an end counts as on it, and the ends are taken exactly).

    Args:
        times_s: (m,) increasing observation times, seconds.
        positions: (m, 2) positions at those times.
        time_step_s: the grid period Δt.

    Returns:
        ``(first_step, resampled)``: the first grid step k and the (n, 2) positions at steps
        ``first_step .. first_step + n - 1`` (``n`` may be 0).
    """
    first = math.ceil(times_s[0] / time_step_s - _STEP_TOL)
    last = math.floor(times_s[-1] / time_step_s + _STEP_TOL)
    if last < first:
        return first, np.zeros((0, 2))
    steps_t = np.arange(first, last + 1) * time_step_s
    steps_t = np.clip(steps_t, times_s[0], times_s[-1])  # the ends exactly on the samples
    resampled = np.stack([np.interp(steps_t, times_s, positions[:, d]) for d in (0, 1)], axis=1)
    return first, resampled


def _number(text: str, column: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise RecordingError(f"{where}: column {column!r} is not a number: {text!r}") from None
    if not math.isfinite(value):
        raise RecordingError(f"{where}: column {column!r} must be finite, got {text!r}")
    return value


def _integer(value: float, column: str, where: str) -> int:
    if value != int(value):
        raise RecordingError(f"{where}: column {column!r} must be a whole number, got {value!r}")
    return int(value)


def parse_recording(
    text: str, name: str = "<recording>", sample_period_s: float = SAMPLE_PERIOD_S
) -> Recording:
    """Check and parse the text of a recording (see the module docstring for the format).

    Raises:
        RecordingError: naming ``name``, the line and what is wrong: a row without exactly 4
            columns, a value that is not a finite number, a frame or id that is not a whole
            number, a negative pedestrian id, rows out of frame order, a pedestrian listed
            twice in one frame, frames off the common step, or fewer than two distinct frames.
    """
    if not (isinstance(sample_period_s, (int, float)) and math.isfinite(sample_period_s)) or (
        sample_period_s <= 0
    ):
        raise ValueError(f"sample_period_s={sample_period_s!r} must be a finite number > 0")
    frames, ids, xs, ys, lines = [], [], [], [], []
    last_frame = -math.inf
    seen: set[int] = set()
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        where = f"{name}, line {number}"
        fields = stripped.split()
        if len(fields) != 4:
            raise RecordingError(
                f"{where}: expected 4 columns ({' '.join(COLUMNS)}), got {len(fields)}: "
                f"{stripped!r}"
            )
        frame_v, id_v, x, y = (_number(f, c, where) for f, c in zip(fields, COLUMNS))
        frame = _integer(frame_v, "frame", where)
        pid = _integer(id_v, "pedestrian_id", where)
        if pid < 0:
            raise RecordingError(f"{where}: pedestrian_id must be >= 0, got {pid}")
        if frame < last_frame:
            raise RecordingError(
                f"{where}: frame {frame} comes after frame {last_frame}; rows must be sorted "
                "by frame"
            )
        if frame != last_frame:
            seen = set()
        if pid in seen:
            raise RecordingError(f"{where}: pedestrian {pid} appears twice in frame {frame}")
        seen.add(pid)
        last_frame = frame
        frames.append(frame)
        ids.append(pid)
        xs.append(x)
        ys.append(y)
        lines.append(number)
    if not frames:
        raise RecordingError(f"{name}: no observations (expected rows of {' '.join(COLUMNS)})")
    frame_arr = np.array(frames, dtype=np.int64)
    distinct = np.unique(frame_arr)
    if len(distinct) < 2:
        raise RecordingError(
            f"{name}: needs at least two distinct frames to know the sample step, got "
            f"{len(distinct)}"
        )
    step = int(np.gcd.reduce(np.diff(distinct)))
    gaps = np.diff(distinct)
    if step != int(gaps.min()):
        # Frames on several steps with no common one of them (e.g. 0, 10, 25): name the first
        # frame that is off the smallest step.
        smallest = int(gaps.min())
        bad = distinct[np.flatnonzero((distinct - distinct[0]) % smallest)[0]]
        line = lines[frames.index(int(bad))]
        raise RecordingError(
            f"{name}, line {line}: frame {int(bad)} is not on the common frame step "
            f"{smallest} from frame {int(distinct[0])} (annotated frames must be evenly spaced)"
        )
    return Recording(
        name=name,
        frames=frame_arr,
        ids=np.array(ids, dtype=np.int64),
        positions=np.stack([np.array(xs), np.array(ys)], axis=1),
        frame_step=step,
        sample_period_s=float(sample_period_s),
    )


def read_recording(path: str | os.PathLike, sample_period_s: float = SAMPLE_PERIOD_S) -> Recording:
    """Read and check a recording file (see :func:`parse_recording`).

    Raises:
        FileNotFoundError: no such file.
        RecordingError: the file does not follow the format (its name and line are given).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"recording {str(path)!r} does not exist or is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise RecordingError(f"{path.name}: not a text file ({err})") from None
    return parse_recording(text, name=path.name, sample_period_s=sample_period_s)
