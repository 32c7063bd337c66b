"""A recording made ready to replay: tracks on the controller grid, slots, windows, the route.

:class:`ReplayScene` holds one recording resampled to the controller rate, in the env's frame
(the recording's own frame shifted so that the centre of its bounding box is the origin, which
is where the renderer looks). It knows how many human slots any window needs, draws an
episode's window and robot route (:meth:`ReplayScene.draw_window`), and cuts the window into
dense per-slot arrays (:class:`ReplayWindow`).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from socnav_envs.replay.config import ReplayConfig
from socnav_envs.replay.recording import Recording, RecordingError, Track, parse_recording

#: Shipped scenes (``socnav_envs/data/replay/<name>.txt``), cut from ETH/UCY.
SCENES = ("biwi_eth", "biwi_hotel", "crowds_zara01", "students003")
#: Parked pedestrians wait this far beyond the scene's extent (m), 2 m apart, off-stage.
PARK_DISTANCE_M = 50.0
PARK_SPACING_M = 2.0
#: The route rule's parameters (docs/replay.md): busy-cell size, averaging and flow radii,
#: the speed below which a sample does not count towards the flow, the clearance window.
BUSY_CELL_M = 1.0
BUSY_RADIUS_M = 2.0
FLOW_RADIUS_M = 3.0
FLOW_MIN_SPEED_MPS = 0.3
START_CLEAR_S = 1.0
ROUTE_SHIFTS_M = (0.0, 0.5, -0.5, 1.0, -1.0, 1.5, -1.5, 2.0, -2.0, 2.5, -2.5, 3.0, -3.0)
MAX_WINDOW_DRAWS = 100
_TOL = 1e-9


def scene_source(recording: str) -> tuple[str, str]:
    """``(name, text)`` of a shipped scene name or a file path."""
    if recording in SCENES:
        data = resources.files("socnav_envs").joinpath("data", "replay", f"{recording}.txt")
        return recording, data.read_text(encoding="utf-8")
    path = Path(recording)
    if not path.is_file():
        raise FileNotFoundError(
            f"recording={recording!r} is neither a shipped scene ({', '.join(SCENES)}) nor an "
            "existing file"
        )
    try:
        return path.name, path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise RecordingError(f"{path.name}: not a text file ({err})") from None


@dataclass(frozen=True)
class ReplayWindow:
    """One episode's window of a scene, per step k = 0..K and human slot i = 0..n-1.

    Attributes:
        start_step: the window's first controller step in the recording.
        positions: (K + 1, n, 2) where each slot is (its pedestrian, or its parking place).
        present: (K + 1, n) bool, a pedestrian occupies the slot.
        pedestrian: (K + 1, n) int, the slot's pedestrian id (-1: none).
        goals: (K + 1, n, 2) the end of the occupant's track (the parking place when none).
        velocities: (K, n, 2) the recorded velocity over step k → k + 1 (zero unless the same
            pedestrian holds the slot at both ends).
        mean_speed_mps: (K + 1, n) the occupant's mean recorded speed over its whole track.
        robot_start, robot_goal: (2,) the robot's straight route.
        park: (n, 2) each slot's parking place, off-stage.
    """

    start_step: int
    positions: np.ndarray
    present: np.ndarray
    pedestrian: np.ndarray
    goals: np.ndarray
    velocities: np.ndarray
    mean_speed_mps: np.ndarray
    robot_start: np.ndarray
    robot_goal: np.ndarray
    park: np.ndarray

    @property
    def num_steps(self) -> int:
        return len(self.velocities)


class ReplayScene:
    """A recording resampled to the controller grid, with its window bounds and slot count.

    Args:
        recording: the checked recording.
        config: the replay configuration (window, route length).
        time_step_s: the controller step Δt.
        episode_steps: control steps of an episode (its time limit / Δt); the window must hold
            them.
        clearance_m: the distance the robot's start keeps from every pedestrian present in the
            window's first ``START_CLEAR_S``.
    """

    def __init__(
        self,
        recording: Recording,
        config: ReplayConfig,
        time_step_s: float,
        episode_steps: int,
        clearance_m: float,
    ) -> None:
        self.recording = recording
        self.clearance_m = clearance_m
        self.config = config
        self.time_step_s = dt = time_step_s
        tracks = recording.tracks(dt)
        if not tracks:
            raise ValueError(f"{recording.name}: no pedestrian lasts a controller step")
        low, high = recording.positions.min(axis=0), recording.positions.max(axis=0)
        #: The recording's coordinates of the env's origin (env = recording − origin_m).
        self.origin_m = (low + high) / 2
        self.half_extent_m = float(np.max((high - low) / 2))
        self.tracks = [
            Track(t.pedestrian_id, t.first_step, t.positions - self.origin_m) for t in tracks
        ]
        self.first = np.array([t.first_step for t in self.tracks])
        self.last = np.array([t.last_step for t in self.tracks])
        self.total_steps = int(self.last.max()) + 1
        self.window_steps = K = math.ceil(config.window_length_s / dt - _TOL)
        if K < episode_steps:
            raise ValueError(
                f"window_length_s={config.window_length_s} is shorter than the episode's time "
                f"limit ({episode_steps * dt:g} s): the recording must cover every step"
            )
        latest = self.total_steps - 1 - K
        if latest < 0:
            raise ValueError(
                f"{recording.name} lasts {(self.total_steps - 1) * dt:g} s on the controller "
                f"grid; a window of {config.window_length_s:g} s does not fit"
            )
        if config.window_start_s is None:
            self.start_range = (0, latest)
        else:
            k0 = config.window_start_s / dt
            if abs(k0 - round(k0)) > _TOL or round(k0) > latest:
                raise ValueError(
                    f"window_start_s={config.window_start_s!r} must be a multiple of Δt = {dt:g} "
                    f"s in [0, {latest * dt:g}] (the recording lasts "
                    f"{(self.total_steps - 1) * dt:g} s)"
                )
            self.start_range = (round(k0), round(k0))
        self.num_slots = self._slots_needed()
        self.arena_half_size_m = self.half_extent_m + 1.0
        self.mean_speed_mps = np.array([_mean_speed(t.positions, dt) for t in self.tracks])

    def _slots_needed(self) -> int:
        """The most pedestrians that hold a slot at once in any window of the window set.

        A pedestrian holds its slot from its first step until one step after its last (a slot
        stays empty for a step before the next pedestrian takes it, so that an observed slot
        never jumps from one person to another), so this is the most of these intervals that
        overlap at one step (what greedy slot allocation in order of entry needs).
        """
        lo, hi = self.start_range[0], self.start_range[1] + self.window_steps
        count = np.zeros(self.total_steps + 2, dtype=np.int64)
        first = np.clip(self.first, lo, hi + 1)
        end = np.clip(self.last + 2, lo, hi + 1)  # exclusive end of the held interval
        keep = end > first
        np.add.at(count, first[keep], 1)
        np.add.at(count, end[keep], -1)
        return int(np.cumsum(count)[lo : hi + 1].max(initial=0))

    def park_positions(self) -> np.ndarray:
        """(n, 2) off-stage parking places of the slots."""
        x = self.half_extent_m + PARK_DISTANCE_M + PARK_SPACING_M * np.arange(self.num_slots)
        return np.stack([x, np.zeros(self.num_slots)], axis=1)

    # ------------------------------------------------------------------------------ windows
    def window(self, start_step: int, rng_sign: float) -> ReplayWindow | None:
        """The window starting at ``start_step`` with the robot's route, or ``None`` when no
        route start is clear (see :meth:`route`). ``rng_sign`` in [0, 1) picks the direction
        of travel (< 0.5: the first of the two)."""
        K, n, dt = self.window_steps, self.num_slots, self.time_step_s
        park = self.park_positions()
        positions = np.repeat(park[None], K + 1, axis=0)
        goals = positions.copy()
        present = np.zeros((K + 1, n), dtype=bool)
        pedestrian = np.full((K + 1, n), -1, dtype=np.int64)
        speed = np.zeros((K + 1, n))
        end = start_step + K
        inside = np.flatnonzero((self.last >= start_step) & (self.first <= end))
        order = inside[np.lexsort((self.tracks_ids[inside], self.first[inside]))]
        free_from = np.zeros(n, dtype=np.int64)  # window step from which a slot is free
        for j in order.tolist():
            track = self.tracks[j]
            a, b = max(track.first_step, start_step), min(track.last_step, end)
            slot = int(np.flatnonzero(free_from <= a - start_step)[0])
            free_from[slot] = b - start_step + 2
            rows = slice(a - start_step, b - start_step + 1)
            positions[rows, slot] = track.positions[a - track.first_step : b - track.first_step + 1]
            goals[rows, slot] = track.positions[-1]
            present[rows, slot] = True
            pedestrian[rows, slot] = track.pedestrian_id
            speed[rows, slot] = self.mean_speed_mps[j]
        same = (pedestrian[1:] == pedestrian[:-1]) & present[1:] & present[:-1]
        velocities = np.where(same[..., None], (positions[1:] - positions[:-1]) / dt, 0.0)
        route = self.route(positions, present, velocities, rng_sign)
        if route is None:
            return None
        return ReplayWindow(
            start_step, positions, present, pedestrian, goals, velocities, speed, *route,
            park=self.park_positions(),
        )  # fmt: skip

    @functools.cached_property
    def tracks_ids(self) -> np.ndarray:
        return np.array([t.pedestrian_id for t in self.tracks])

    def draw_window(self, rng: np.random.Generator) -> ReplayWindow:
        """An episode's window: the start drawn from ``rng`` (uniform over the controller steps
        at which a window fits; fixed when ``window_start_s`` is), then the route direction.

        A window whose route start cannot be kept clear is drawn again (up to
        ``MAX_WINDOW_DRAWS`` times).
        """
        lo, hi = self.start_range
        for _ in range(1 if lo == hi else MAX_WINDOW_DRAWS):
            start = int(rng.integers(lo, hi + 1)) if hi > lo else lo
            window = self.window(start, float(rng.random()))
            if window is not None:
                return window
        raise ValueError(
            f"{self.recording.name}: no robot start clear of the pedestrians found in "
            f"{'the fixed window' if lo == hi else f'{MAX_WINDOW_DRAWS} drawn windows'}; try "
            "another window_start_s or a shorter path_length_m"
        )

    def route(
        self,
        positions: np.ndarray,
        present: np.ndarray,
        velocities: np.ndarray,
        sign_draw: float,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The robot's straight route across the window's dominant flow (docs/replay.md).

        1. The busy point c: the mean of the pedestrian positions over the window that lie
           within ``BUSY_RADIUS_M`` of the centre of the ``BUSY_CELL_M`` grid cell holding the
           most of them.
        2. The flow axis f = (cos θ, sin θ): the principal axis of Σ v vᵀ, θ = ½ atan2(2 Sxy,
           Sxx − Syy), over the recorded step velocities faster than ``FLOW_MIN_SPEED_MPS``
           within ``FLOW_RADIUS_M`` of c (sign-free: a two-way flow is one axis); all moving
           samples when none is near; x if nobody moves (θ = 0).
        3. The route: start c − s·(L/2)·u and goal c + s·(L/2)·u, u = f rotated by +90°, L =
           ``path_length_m``, s = ±1 from the draw; if a pedestrian present in the first
           ``START_CLEAR_S`` is within the clearance of the start, the segment is shifted
           along f by the offsets of ``ROUTE_SHIFTS_M``, then the other direction is tried.
        """
        samples = positions[present]
        if len(samples) == 0:
            c = np.zeros(2)
        else:
            cells = np.floor(samples / BUSY_CELL_M).astype(np.int64)
            keys, counts = np.unique(cells, axis=0, return_counts=True)
            centre = (keys[np.argmax(counts)] + 0.5) * BUSY_CELL_M
            near = np.hypot(*(samples - centre).T) <= BUSY_RADIUS_M
            c = samples[near].mean(axis=0)
        step_pos = positions[:-1]
        moving = np.hypot(velocities[..., 0], velocities[..., 1]) > FLOW_MIN_SPEED_MPS
        close = np.hypot(*(step_pos - c).transpose(2, 0, 1)) <= FLOW_RADIUS_M
        v = velocities[moving & close]
        if len(v) == 0:
            v = velocities[moving]
        # The principal axis of Σ v vᵀ in closed form (no sign or BLAS ambiguity): the angle
        # θ = atan2(2 Sxy, Sxx − Syy) / 2, in (−π/2, π/2]; x when nobody moves.
        sxx, syy, sxy = (v[:, 0] ** 2).sum(), (v[:, 1] ** 2).sum(), (v[:, 0] * v[:, 1]).sum()
        theta = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
        f = np.array([math.cos(theta), math.sin(theta)])
        u = np.array([-f[1], f[0]])
        half = self.config.path_length_m / 2
        first_rows = math.ceil(START_CLEAR_S / self.time_step_s - _TOL) + 1
        early = positions[:first_rows][present[:first_rows]]
        signs = (1.0, -1.0) if sign_draw < 0.5 else (-1.0, 1.0)
        for s in signs:
            for shift in ROUTE_SHIFTS_M:
                start = c - s * half * u + shift * f
                if len(early) == 0 or np.hypot(*(early - start).T).min() >= self.clearance_m:
                    return start, c + s * half * u + shift * f
        return None


def _mean_speed(positions: np.ndarray, dt: float) -> float:
    """Mean speed over a track: its path length over its duration (0 for a single point)."""
    if len(positions) < 2:
        return 0.0
    steps = np.diff(positions, axis=0)
    return float(np.hypot(steps[:, 0], steps[:, 1]).sum() / ((len(positions) - 1) * dt))


@functools.lru_cache(maxsize=16)
def _cached_recording(name: str, text: str, sample_period_s: float) -> Recording:
    return parse_recording(text, name=name, sample_period_s=sample_period_s)


def load_recording(recording: str | os.PathLike, sample_period_s: float = 0.4) -> Recording:
    """A shipped scene by name, or any file in the ETH/UCY format by path, checked (parsed once
    per process for the same content)."""
    name, text = scene_source(os.fspath(recording))
    return _cached_recording(name, text, float(sample_period_s))


def make_scene(
    config: ReplayConfig, time_step_s: float, episode_steps: int, clearance_m: float
) -> ReplayScene:
    """The :class:`ReplayScene` of a replay configuration."""
    recording = load_recording(config.recording, config.sample_period_s)
    return ReplayScene(recording, config, time_step_s, episode_steps, clearance_m)
