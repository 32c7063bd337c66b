"""Partial observability: what an agent's sensor detects of the bodies around it.

:class:`SensorConfig` (the env option ``sensor=``) limits the observation to the bodies an
agent could detect: within a range, inside a field of view centred on the agent's heading, not
hidden behind a wall or a nearer body, and with Gaussian noise on what it reports and a random
drop-out of detections. :class:`Sensor` applies it to one state.

Geometry (every rule is on body centres, the sensor at the agent's centre ``o``, heading θ):

* *range*: body i at centre ``p_i`` is in range when ``|p_i − o| <= range_m``;
* *field of view*: when the angle between ``p_i − o`` and the heading, wrapped to (−π, π],
  has ``|angle| <= fov_rad / 2`` (``fov_rad = 2π``: all round);
* *occlusion* (``occlusion=True``): the sight line, the segment ``o → p_i``, is blocked

  - by a wall — it meets (touching counts) one of the obstacles' segments: a wall (2
    vertices) or an edge of a polygon (its closing edge included), as
    :class:`~socnav_envs.core.world.World` builds them; a wall parallel to the sight line
    (zero thickness seen edge-on) does not block it;
  - by a nearer body j (``|p_j − o| < |p_i − o|``, j present): the segment passes strictly
    inside j's disc (its distance to ``p_j`` is ``< r_j``; a tangent line does not block).
    Every other body in the observation occludes, detected or not (in the multi-robot env
    the other robots too); absent bodies (``Episode.human_present`` False) do not.

A body visible by these rules is then *missed* with probability ``dropout_prob`` (independently
per body and step), and a detected one is reported at its position plus N(0, σ_p²) noise on x
and on y and its velocity plus N(0, σ_v²) on each component.

Randomness: one ``sensor_seed`` per episode (:meth:`Sensor.episode_seed`, derived from the
env's generator after the episode's reset without advancing it, so the crowd, the next
episodes and every other draw are identical with the sensor on or off), and per observation a
generator ``numpy.random.default_rng([sensor_seed, step, agent])`` (``step``: the control step
whose end the observation shows, 0 at reset; ``agent``: the observing agent's body index). An
observation is therefore a pure function of the state, the seed, the step and the agent:
``peek([a])`` equals ``step(a)`` bit for bit and a peek draws nothing from the env. Each
generator draws, for every candidate body in order, drop-out uniforms (m,), then position noise
(m, 2), then velocity noise (m, 2), whatever the config (so changing σ leaves the drop-outs
alike).

Nothing here imports gymnasium or pygame.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from socnav_envs.core.config_base import ConfigError

#: The largest field of view (rad): all round.
FULL_FOV_RAD = 2.0 * math.pi
#: The largest noise σ (m, m/s) a sensor takes.
MAX_NOISE = 10.0
_NO_SEGMENTS = np.zeros((0, 2, 2))
#: NumPy's PCG64 (the generator ``np.random.default_rng`` and gymnasium's seeding give): its LCG
#: multiplier, and the output of one step (numpy/random/src/pcg64: XSL-RR of the 128-bit state).
_PCG64_MULT = 0x2360ED051FC65DA44385DF649FCCF645
_MASK_128, _MASK_64 = (1 << 128) - 1, (1 << 64) - 1


def _pcg64_next_raw(bit_generator: np.random.PCG64) -> int:
    """The next ``random_raw()`` of a PCG64 without advancing it: the state's next LCG step
    and its XSL-RR output in Python integers (what a copy's ``random_raw()`` returns, at a
    twentieth of ``copy.deepcopy``'s cost)."""
    state = bit_generator.state["state"]
    s = (state["state"] * _PCG64_MULT + state["inc"]) & _MASK_128
    hi = s >> 64
    x, r = hi ^ (s & _MASK_64), hi >> 58
    return ((x >> r) | (x << (64 - r))) & _MASK_64


def _check_number(name: str, value, low: float, high: float, *, low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"sensor {name}={value!r} must be a number")
    value = float(value)
    bad_low = value <= low if low_open else value < low
    if math.isnan(value) or bad_low or value > high:
        lo = "(" if low_open else "["
        raise ConfigError(f"sensor {name}={value!r} must be in {lo}{low:g}, {high:g}]")


@dataclass(frozen=True)
class SensorConfig:
    """The robot's sensor (the env option ``sensor=``; ``None``: it sees everything exactly).

    Attributes:
        range_m: detection range from the agent's centre to a body's centre (> 0; ``inf``,
            the default: unlimited).
        fov_rad: field of view centred on the agent's heading θ (the observation's ``theta``
            entry), in (0, 2π]; 2π (default): all round.
        occlusion: whether walls (the env's ``obstacles``) and nearer bodies hide what lies
            behind them (default ``False``; the rule is in the module docstring).
        position_noise_m: σ of the Gaussian noise on each reported position coordinate, in
            [0, 10].
        velocity_noise_mps: σ of the Gaussian noise on each reported velocity component, in
            [0, 10].
        dropout_prob: probability that a visible body is missed in a step, in [0, 1).
    """

    range_m: float = math.inf
    fov_rad: float = FULL_FOV_RAD
    occlusion: bool = False
    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    dropout_prob: float = 0.0

    def __post_init__(self) -> None:
        _check_number("range_m", self.range_m, 0.0, math.inf, low_open=True)
        _check_number("fov_rad", self.fov_rad, 0.0, FULL_FOV_RAD, low_open=True)
        if not isinstance(self.occlusion, bool):
            raise ConfigError(f"sensor occlusion={self.occlusion!r} must be True or False")
        # σ <= 10 keeps every noisy row far inside the observation's ±1e4 bound.
        _check_number("position_noise_m", self.position_noise_m, 0.0, MAX_NOISE)
        _check_number("velocity_noise_mps", self.velocity_noise_mps, 0.0, MAX_NOISE)
        _check_number("dropout_prob", self.dropout_prob, 0.0, 1.0)
        if self.dropout_prob == 1.0:
            raise ConfigError("sensor dropout_prob=1.0 must be < 1 (the sensor would see nothing)")
        for name in ("range_m", "fov_rad", "position_noise_m", "velocity_noise_mps"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "dropout_prob", float(self.dropout_prob))


def sensor_config(value) -> SensorConfig | None:
    """``EnvConfig.sensor`` normalised: ``None``, a :class:`SensorConfig` or a dict of its
    fields (unknown keys raise :class:`ConfigError` listing the valid ones)."""
    if value is None or isinstance(value, SensorConfig):
        return value
    if isinstance(value, Mapping):
        from socnav_envs.core.config_base import config_from_dict

        return config_from_dict(SensorConfig, dict(value))
    raise ConfigError(f"sensor={value!r} must be a SensorConfig, a dict of its fields or None")


def wall_segments(obstacles) -> np.ndarray:
    """The (S, 2, 2) segments of static obstacles, as the world collides with them: a
    2-vertex obstacle is one wall, a polygon of k ≥ 3 vertices its k edges (closed)."""
    segments = []
    for poly in obstacles:
        poly = np.asarray(poly, dtype=np.float64)
        k = len(poly)
        for i in range(k if k > 2 else 1):
            segments.append((poly[i], poly[(i + 1) % k]))
    return np.array(segments, dtype=np.float64).reshape(-1, 2, 2) if segments else _NO_SEGMENTS


def blocked_by_walls(origin: np.ndarray, targets: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(m,) bool: whether the segment ``origin → targets[i]`` meets any wall segment
    (touching counts; a wall parallel to it does not block)."""
    if len(segments) == 0 or len(targets) == 0:
        return np.zeros(len(targets), dtype=bool)
    d = targets - origin  # (m, 2) sight lines
    c = segments[:, 0] - origin  # (S, 2) wall starts relative to the origin
    e = segments[:, 1] - segments[:, 0]  # (S, 2) wall directions
    # origin + t d = wall start + u e  ->  t (d × e) = c × e,  u (d × e) = c × d.
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # (m, S)
    t_num = c[None, :, 0] * e[None, :, 1] - c[None, :, 1] * e[None, :, 0]
    u_num = c[None, :, 0] * d[:, None, 1] - c[None, :, 1] * d[:, None, 0]
    sign = np.sign(denom)
    t, u, a = t_num * sign, u_num * sign, np.abs(denom)
    hit = (a > 0) & (t >= 0) & (t <= a) & (u >= 0) & (u <= a)
    return hit.any(axis=1)


def blocked_by_bodies(
    origin: np.ndarray, targets: np.ndarray, radii: np.ndarray, occluders: np.ndarray
) -> np.ndarray:
    """(m,) bool: whether the segment ``origin → targets[i]`` passes strictly inside the disc
    of a nearer body j ≠ i with ``occluders[j]`` True."""
    m = len(targets)
    if m < 2:
        return np.zeros(m, dtype=bool)
    d = targets - origin  # (m, 2)
    x, y = d[:, 0], d[:, 1]
    dist2 = x * x + y * y
    dots = x[:, None] * x[None, :] + y[:, None] * y[None, :]  # <d_i, d_j> (no BLAS call)
    # The point of segment i nearest centre j is s d_i, s = clip(<d_i, d_j> / |d_i|², 0, 1);
    # the gap d_j − s d_i is taken per component (no cancellation of large squares).
    s = dots / np.maximum(dist2, 1e-300)[:, None]
    np.clip(s, 0.0, 1.0, out=s)
    gx = x[None, :] - s * x[:, None]
    gy = y[None, :] - s * y[:, None]
    gap2 = gx * gx + gy * gy
    # j hides i: j nearer (so j != i), an occluder, and the segment inside its disc.
    hide = (gap2 < radii[None, :] ** 2) & (dist2[None, :] < dist2[:, None]) & occluders[None, :]
    return hide.any(axis=1)


class Detection(NamedTuple):
    """What a sensor reports of m candidate bodies.

    Attributes:
        visible: (m,) bool, detected this step (geometry, then drop-out).
        positions: (m, 2) reported positions (noisy where detected; true elsewhere).
        velocities: (m, 2) reported velocities (likewise).
    """

    visible: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray


class Sensor:
    """A :class:`SensorConfig` bound to the env's static walls.

    Args:
        config: the sensor.
        obstacles: the env's obstacles (polygons / walls); used when ``config.occlusion``.
    """

    def __init__(self, config: SensorConfig, obstacles=()) -> None:
        if not isinstance(config, SensorConfig):
            raise TypeError(f"config must be a SensorConfig, got {type(config).__name__}")
        self.config = config
        self.segments = wall_segments(obstacles) if config.occlusion else _NO_SEGMENTS
        self._noisy = config.position_noise_m > 0 or config.velocity_noise_mps > 0
        self._cache: tuple | None = None  # the last observation's draws, see _draws

    @staticmethod
    def episode_seed(rng: np.random.Generator) -> int:
        """This episode's sensor seed: the next 64 random bits of ``rng``'s stream, read from
        a copy (``rng`` itself does not advance). Call it after the episode's reset."""
        bit_generator = rng.bit_generator
        if type(bit_generator) is np.random.PCG64:
            return _pcg64_next_raw(bit_generator)
        return int(copy.deepcopy(bit_generator).random_raw())

    def geometric(
        self,
        origin: np.ndarray,
        heading: float,
        positions: np.ndarray,
        radii: np.ndarray,
        present: np.ndarray,
    ) -> np.ndarray:
        """(m,) bool: the present candidates in range, in the field of view and (with
        ``occlusion``) not hidden (the module docstring's rules; no drop-out)."""
        cfg = self.config
        d = positions - origin
        dist2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        seen = present.copy()
        if cfg.range_m < math.inf:
            seen &= dist2 <= cfg.range_m * cfg.range_m
        if cfg.fov_rad < FULL_FOV_RAD:
            angle = np.arctan2(d[:, 1], d[:, 0]) - heading
            angle = np.pi - np.mod(np.pi - angle, 2.0 * np.pi)  # wrapped to (−π, π]
            seen &= np.abs(angle) <= 0.5 * cfg.fov_rad
        if cfg.occlusion and seen.any():
            seen &= ~blocked_by_walls(origin, positions, self.segments)
            seen &= ~blocked_by_bodies(origin, positions, radii, present)
        return seen

    def detect(
        self,
        seed: int,
        step: int,
        agent: int,
        origin: np.ndarray,
        heading: float,
        positions: np.ndarray,
        velocities: np.ndarray,
        radii: np.ndarray,
        present: np.ndarray,
    ) -> Detection:
        """Detect m candidate bodies from an agent at ``origin`` heading ``heading`` (rad).

        Args:
            seed: the episode's sensor seed (:meth:`episode_seed`).
            step: the control step the state ends (0 at reset).
            agent: the observing agent's body index.
            origin: (2,) the agent's centre.
            heading: its heading θ.
            positions: (m, 2) true positions of the candidates.
            velocities: (m, 2) their true velocities.
            radii: (m,) their radii.
            present: (m,) bool, candidates in the scene (absent ones are never detected and
                hide nothing).
        """
        positions = np.asarray(positions, dtype=np.float64)
        velocities = np.asarray(velocities, dtype=np.float64)
        m = len(positions)
        visible = self.geometric(origin, float(heading), positions, radii, present)
        keep, position_noise, velocity_noise = self._draws(seed, step, agent, m)
        visible &= keep
        if self._noisy:
            positions = positions + position_noise
            velocities = velocities + velocity_noise
        return Detection(visible, positions, velocities)

    def _draws(self, seed: int, step: int, agent: int, m: int):
        """The drop-out keep flags (m,) and the scaled noise (m, 2) × 2 of one observation,
        from ``default_rng([seed, step, agent])``; the last key's are kept (read-only), so
        the candidates of one ``peek``, which share the key, draw once."""
        key = (seed, step, agent, m)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        cfg = self.config
        rng = np.random.default_rng([seed, step, agent])
        keep = rng.random(m) >= cfg.dropout_prob
        if self._noisy:
            position_noise = cfg.position_noise_m * rng.standard_normal((m, 2))
            velocity_noise = cfg.velocity_noise_mps * rng.standard_normal((m, 2))
        else:
            position_noise = velocity_noise = None
        draws = (keep, position_noise, velocity_noise)
        for a in draws:
            if a is not None:
                a.flags.writeable = False
        self._cache = (key, draws)
        return draws
