"""A crowd motion model for SARL's observation-only lookahead.

The privileged lookahead (``query_env``) moves each human at the velocity the env's own human
policy chose for the coming step. :class:`CrowdMotionModel` predicts that velocity from the
observations alone (the humans' and the robot's positions and velocities, as the observation
holds them; no goal, no env) and is updated online from the episode's own observations.

**Candidates.** The model is a small family of predictors of the velocity ``v'`` a human will
walk at in the coming step of ``Δt``:

* constant velocity, ``v' = v``;
* social-force predictors (Helbing & Molnár 1995 with the velocity-dependent repulsion of
  Moussaïd et al. 2009, the form ``pysocialforce`` uses), one per
  (τ, A_h, robot factor k) of the grid in :class:`MotionModelConfig`:
  ``v' = v + Δt·((u − v)/τ + A_h·F_h + k·A_h·F_r)``, capped at ``max_speed_multiplier·|u|``.
  ``F_h`` sums the unit-strength repulsion of every other human the observation shows, ``F_r``
  the robot's (:func:`repulsion`), ``u`` is the human's intended velocity;
* optionally (off unless :attr:`MotionModelConfig.orca_time_horizons_s` is set) ORCA
  predictors, one per (time horizon, preferred-velocity rule): one RVO2 update of the observed
  crowd by the project's Numba port (:func:`socnav_envs.humans.orca_kernel.orca_velocities`):
  every visible human at its observed position and velocity, radius + 1 cm (the env's pad),
  speed limit the fastest it has been seen walking in the episode, the robot as an agent at its
  observed position and velocity (preferred velocity: its velocity), and each human's
  preferred velocity inferred from its observed motion: ``"observed"`` its velocity,
  ``"fastest"`` its velocity's direction at that fastest speed (a human slowed by avoidance
  walks back up to its own speed).

**Intent.** A human's intended velocity ``u`` (where it wants to go, at what speed) is not in
the observation. Each social-force candidate infers it from the last observed step by inverting
its own equation: ``u = v_prev + τ·((v − v_prev)/Δt − A_h·F_h,prev − k·A_h·F_r,prev)`` (state
estimation, done frozen or online). A human seen for the first time is predicted at constant
velocity.

**Which candidate.** Each candidate carries a score, an exponentially weighted mean of its
one-step loss (m²/s², Huber's of the error e, quadratic up to ``huber_mps``):
``S ← ρ·S + (1 − ρ)·L(e)``, starting from its offline error
(:func:`fit_prior`, on ETH/UCY recordings: :attr:`MotionModelConfig.prior_errors`). The
prediction is the lowest-scored candidate's (first on ties). *Frozen* (``online=False``): the
scores stay at the offline ones, one fixed predictor. *Online*: every step adds the error of
the predictions made one step before, per visible human (one ``(obs_t, v_t+1)`` pair each), so
the model moves to the candidate that predicts this crowd — within an episode, a crowd that
changes (the context-shift scenarios) is followed with the forgetting factor ρ. All of it is
deterministic arithmetic on the observations.

**Episodes.** :meth:`CrowdMotionModel.reset` starts a new episode (SARL's ``reset``, which the
benchmark calls); a robot that jumps more than 3 steps' reach or a human faster than 6 m/s
between two observations also starts one (the rule of SOCSARL-OL's state buffer). The same
observation twice in a row (a repeated ``predict``) updates nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from socnav_envs.core.config import ConfigError, config_from_dict

#: A robot further than this many steps of ``max(v_pref, 0.5)·Δt`` from its previous position,
#: or a human faster than :data:`NEW_EPISODE_HUMAN_JUMP_MPS`, starts a new episode.
NEW_EPISODE_JUMP_STEPS = 3.0
NEW_EPISODE_HUMAN_JUMP_MPS = 6.0
#: The ORCA candidates' preferred-velocity rules (:attr:`MotionModelConfig.orca_preferred`).
ORCA_PREFERRED = ("observed", "fastest")
#: Added to each observed radius for the ORCA candidates, as the env's ORCA humans add it.
ORCA_RADIUS_PAD_M = 0.01


@dataclass(frozen=True)
class MotionModelConfig:
    """Parameters of :class:`CrowdMotionModel`.

    Attributes:
        relaxation_times_s: the grid of τ (s), each > 0.
        human_strengths_mps2: the grid of A_h (m/s²), each >= 0 (0: humans ignore each other).
        robot_factors: the grid of k (A_r = k·A_h), each >= 0 (0: humans ignore the robot).
            With no robot in the offline data, candidates that differ in k alone tie there and
            the first k wins: put the default guess first.
        interaction_gamma_m: range factor γ of the repulsion, B = γ·|D| (m), > 0.
        interaction_lambda_s_per_m: weight λ of the velocity difference in D (s/m), >= 0.
        interaction_n_per_m: angular sharpness n of the sideways component (1/m), >= 0.
        interaction_n_prime_per_m: angular sharpness n' of the component along D (1/m), >= 0.
        max_speed_multiplier: a prediction is capped at this times |u|, > 0.
        forgetting: ρ of the online scores, in [0, 1) (the weight of the past per step).
        huber_mps: the scores' loss is Huber's of the error e (m/s): e² up to this, then
            linear, ``c·(2e − c)``, so a rare jump (a human stopping at its goal, a contact)
            moves a score no more than a few ordinary errors do; > 0.
        margin_m: while a social-force candidate predicts, SARL's lookahead counts a
            candidate action that passes within this edge distance (m) of a human as a
            collision (a margin for a predicted, not known, crowd; constant velocity gets
            none) unless every candidate does (then only real overlaps count), >= 0.
        margin_min_robot_strength_mps2: the margin applies only while the predicting
            candidate's robot repulsion A_r = k·A_h is at least this (m/s²), >= 0; 0 (the
            default): under every social-force candidate. Among crowds that barely react to
            the robot (ORCA's humans), the online choice is constant velocity or a weak-A_r
            candidate, so a threshold keeps the margin where the prediction of a strong
            reaction is what a near pass relies on.
        time_step_s: Δt of the predictions (the env's control step), > 0.
        orca_time_horizons_s: the ORCA candidates' time horizons (s), each > 0; ``()`` (the
            default): no ORCA candidate.
        orca_preferred: the ORCA candidates' preferred-velocity rules, each ``"observed"``
            (the human's observed velocity) or ``"fastest"`` (its direction at the fastest speed
            it was seen walking in the episode); one candidate per (horizon, rule). No
            collision margin applies while an ORCA candidate predicts.
        orca_neighbor_dist_m: RVO2's neighbour distance (m) of the ORCA candidates, > 0.
        orca_max_neighbors: RVO2's ``maxNeighbors`` of the ORCA candidates, an int >= 1.
        prior_errors: the offline score of each candidate, constant velocity first, then the
            grid in (τ, A_h, k) order, then the ORCA candidates in (horizon, rule) order
            (:meth:`candidates`); ``None``: all zero (the first candidate, constant velocity,
            until online scores differ).
    """

    relaxation_times_s: tuple[float, ...] = (0.5, 1.0)
    human_strengths_mps2: tuple[float, ...] = (1.0, 2.5, 5.1)
    robot_factors: tuple[float, ...] = (1.0, 0.0, 0.5, 2.0)
    interaction_gamma_m: float = 0.35
    interaction_lambda_s_per_m: float = 2.0
    interaction_n_per_m: float = 2.0
    interaction_n_prime_per_m: float = 3.0
    max_speed_multiplier: float = 1.3
    forgetting: float = 0.8
    huber_mps: float = 0.1
    margin_m: float = 0.0
    margin_min_robot_strength_mps2: float = 0.0
    time_step_s: float = 0.25
    orca_time_horizons_s: tuple[float, ...] = ()
    orca_preferred: tuple[str, ...] = ("observed",)
    orca_neighbor_dist_m: float = 10.0
    orca_max_neighbors: int = 10
    prior_errors: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name, positive in (
            ("relaxation_times_s", True),
            ("human_strengths_mps2", False),
            ("robot_factors", False),
            ("orca_time_horizons_s", True),
        ):
            values = getattr(self, name)
            if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
                raise ConfigError(f"{name}={values!r} must be a non-empty list of numbers")
            values = tuple(values)
            if not values and name == "orca_time_horizons_s":
                object.__setattr__(self, name, ())
                continue
            if not values:
                raise ConfigError(f"{name}=() must hold at least one value")
            for v in values:
                if not _finite(v) or v < 0 or (positive and v == 0):
                    bound = "> 0" if positive else ">= 0"
                    raise ConfigError(f"{name} holds {v!r}; each value must be finite and {bound}")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        for name, strictly in (
            ("interaction_gamma_m", True),
            ("interaction_lambda_s_per_m", False),
            ("interaction_n_per_m", False),
            ("interaction_n_prime_per_m", False),
            ("margin_m", False),
            ("margin_min_robot_strength_mps2", False),
            ("max_speed_multiplier", True),
            ("huber_mps", True),
            ("time_step_s", True),
            ("orca_neighbor_dist_m", True),
        ):
            v = getattr(self, name)
            if not _finite(v) or v < 0 or (strictly and v == 0):
                bound = "> 0" if strictly else ">= 0"
                raise ConfigError(f"{name}={v!r} must be finite and {bound}")
        if not _finite(self.forgetting) or not 0.0 <= self.forgetting < 1.0:
            raise ConfigError(f"forgetting={self.forgetting!r} must be in [0, 1)")
        rules = self.orca_preferred
        if isinstance(rules, (str, bytes)) or not isinstance(rules, Sequence) or not rules:
            raise ConfigError(
                f"orca_preferred={rules!r} must be a non-empty list of {list(ORCA_PREFERRED)}"
            )
        for r in rules:
            if r not in ORCA_PREFERRED:
                raise ConfigError(
                    f"orca_preferred holds {r!r}; each must be one of {list(ORCA_PREFERRED)}"
                )
        object.__setattr__(self, "orca_preferred", tuple(rules))
        k = self.orca_max_neighbors
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ConfigError(f"orca_max_neighbors={k!r} must be an int >= 1")
        if self.prior_errors is not None:
            prior = self.prior_errors
            if isinstance(prior, (str, bytes)) or not isinstance(prior, Sequence):
                raise ConfigError(f"prior_errors={prior!r} must be a list of numbers or None")
            n = self.num_candidates
            if len(prior) != n:
                raise ConfigError(
                    f"prior_errors holds {len(prior)} values; the grid has {n} candidates "
                    "(constant velocity + relaxation_times_s x human_strengths_mps2 x "
                    "robot_factors + orca_time_horizons_s x orca_preferred)"
                )
            for v in prior:
                if not _finite(v) or v < 0:
                    raise ConfigError(f"prior_errors holds {v!r}; each must be finite and >= 0")
            object.__setattr__(self, "prior_errors", tuple(float(v) for v in prior))

    @property
    def num_social_force(self) -> int:
        """The social-force grid's size."""
        grid = len(self.relaxation_times_s) * len(self.human_strengths_mps2)
        return grid * len(self.robot_factors)

    @property
    def num_candidates(self) -> int:
        """Constant velocity plus the social-force grid plus the ORCA candidates."""
        orca = len(self.orca_time_horizons_s) * len(self.orca_preferred)
        return 1 + self.num_social_force + orca

    def candidates(self) -> list[tuple[float, float, float] | tuple[str, float, str] | None]:
        """``None`` (constant velocity), then (τ, A_h, A_r) of each social-force candidate, then
        ``("orca", time horizon, rule)`` of each ORCA candidate."""
        out: list = [None]
        for tau in self.relaxation_times_s:
            for a_h in self.human_strengths_mps2:
                for k in self.robot_factors:
                    out.append((tau, a_h, k * a_h))
        for horizon in self.orca_time_horizons_s:
            for rule in self.orca_preferred:
                out.append(("orca", horizon, rule))
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-able fields (tuples as lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> MotionModelConfig:
        """Build from a mapping (a checkpoint's ``motion_model``), rejecting unknown keys."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"motion_model={values!r} must be a JSON object")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ConfigError(f"unknown motion_model key(s) {unknown}; allowed: {sorted(names)}")
        items = {k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()}
        return config_from_dict(cls, items)


def _finite(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _unit(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norms = np.sqrt(vectors[..., 0] ** 2 + vectors[..., 1] ** 2)
    safe = np.where(norms > 0.0, norms, 1.0)[..., None]
    return np.where(norms[..., None] > 0.0, vectors / safe, 0.0), norms


def repulsion(
    positions: np.ndarray,
    velocities: np.ndarray,
    source_positions: np.ndarray,
    source_velocities: np.ndarray,
    config: MotionModelConfig,
    exclude_self: bool,
) -> np.ndarray:
    """Unit-strength repulsion (n, 2) on n humans from m sources (Moussaïd et al. 2009).

    With ``e = unit(p − p_src)``, ``D = λ·(v_src − v) + e``, ``t = unit(D)``, ``B = γ·|D|`` and
    θ the angle from e to t (wrapped into (−π, π]), a source adds
    ``exp(−d/B − (n'Bθ)²)·t − sign(θ)·exp(−d/B − (nBθ)²)·normal(t)`` (d: centre distance).

    Args:
        positions, velocities: (n, 2) the humans acted on.
        source_positions, source_velocities: (m, 2) the sources.
        config: γ, λ, n, n'.
        exclude_self: sources are the humans themselves (m = n): no force on oneself.
    """
    e, d = _unit(positions[:, None, :] - source_positions[None, :, :])
    interaction = (
        config.interaction_lambda_s_per_m * (source_velocities[None, :, :] - velocities[:, None, :])
        + e
    )
    t, length = _unit(interaction)
    theta = np.arctan2(t[..., 1], t[..., 0]) - np.arctan2(e[..., 1], e[..., 0])
    theta = np.pi - np.mod(np.pi - theta, 2.0 * np.pi)
    b = np.maximum(config.interaction_gamma_m * length, 1e-9)
    decay = -d / b
    along = np.exp(decay - (config.interaction_n_prime_per_m * b * theta) ** 2)
    sideways = -np.sign(theta) * np.exp(decay - (config.interaction_n_per_m * b * theta) ** 2)
    normal = np.stack([-t[..., 1], t[..., 0]], axis=-1)
    pair = along[..., None] * t + sideways[..., None] * normal
    if exclude_self:
        k = np.arange(len(positions))
        pair[k, k] = 0.0
    return pair.sum(axis=1)


class _Track:
    """One env's episode state: the previous observation, per-candidate intents and scores."""

    def __init__(self, prior: np.ndarray) -> None:
        self.prior = prior
        self.reset()

    def reset(self) -> None:
        self.scores = self.prior.copy()
        self.prev: tuple[np.ndarray, ...] | None = None  # robot, p, v, mask, fh, fr
        self.fastest: np.ndarray | None = None  # (N,) each slot's fastest observed speed
        self.intent: np.ndarray | None = None  # (C, N, 2)
        self.known: np.ndarray | None = None  # (N,) intent inferred
        self.pred: np.ndarray | None = None  # (C, N, 2) last step's predictions
        self.best = 0  # the candidate the last prediction came from
        self.updates = 0


class CrowdMotionModel:
    """Predicts each visible human's velocity for the coming step from observations alone.

    Args:
        config: the candidate grid, its offline scores and the online forgetting factor.
        online: update the candidates' scores from the episode's observations (else frozen
            at the offline scores).

    Attributes:
        last_choice: (B,) index of the candidate each observation's prediction came from, at
            the last :meth:`step` (0: constant velocity; :meth:`MotionModelConfig.candidates`).
        last_margin_m: (B,) the lookahead's collision margin for each observation at the last
            :meth:`step` (:attr:`MotionModelConfig.margin_m` under a social-force candidate
            whose robot repulsion reaches ``margin_min_robot_strength_mps2``, else 0).
        choice_counts: how often each candidate predicted, over every :meth:`step` since
            construction (for the record of an evaluation).
        episodes_detected: new episodes found from a jump in the observations.
        error_sum: (C,) each candidate's summed one-step loss (Huber, m²/s²) over every
            human-step pair seen (frozen or online), ``error_count`` pairs;
            ``chosen_error_sum`` the same for the predictions actually returned.
    """

    information = "observations"

    def __init__(self, config: MotionModelConfig | None = None, online: bool = True) -> None:
        self.config = MotionModelConfig() if config is None else config
        if not isinstance(self.config, MotionModelConfig):
            raise TypeError(f"config={config!r} must be a MotionModelConfig")
        self.online = bool(online)
        cands = self.config.candidates()
        c = len(cands)
        n_sf = 1 + self.config.num_social_force  # constant velocity + the social-force grid
        self._cv = np.array([cand is None for cand in cands])
        self._orca_cands = [cand for cand in cands[n_sf:]]
        self._orca = np.arange(c) >= n_sf
        params = np.array([cand or (1.0, 0.0, 0.0) for cand in cands[:n_sf]], float)
        self._tau, self._a_h, self._a_r = params[:, 0], params[:, 1], params[:, 2]
        self._a_r_all = np.concatenate([self._a_r, np.zeros(c - n_sf)])
        self._orca_params: dict[float, np.ndarray] = {
            h: np.array(
                [self.config.orca_neighbor_dist_m, h, h, self.config.time_step_s], np.float32
            )
            for h in self.config.orca_time_horizons_s
        }
        prior = self.config.prior_errors
        self._prior = np.zeros(c) if prior is None else np.asarray(prior, float)
        self._tracks: list[_Track] = []
        self.last_choice = np.zeros(0, dtype=np.int64)
        self.last_margin_m = np.zeros(0)
        self.error_sum = np.zeros(c)
        self.chosen_error_sum = 0.0
        self.error_count = 0
        self.choice_counts = np.zeros(c, dtype=np.int64)
        self.episodes_detected = 0

    @property
    def num_candidates(self) -> int:
        return len(self._cv)

    def scores(self, index: int = 0) -> np.ndarray:
        """The candidates' current scores (m²/s²) of env ``index`` (a copy)."""
        return self._track(index).scores.copy()

    def reset(self) -> None:
        """Start a new episode in every env: scores back to the offline ones, history dropped."""
        for track in self._tracks:
            track.reset()

    def _track(self, i: int) -> _Track:
        while len(self._tracks) <= i:
            self._tracks.append(_Track(self._prior))
        return self._tracks[i]

    def step(self, batch: Mapping[str, np.ndarray]) -> np.ndarray:
        """Observe a parsed batch of observations and predict (B, N, 2) velocities.

        Args:
            batch: ``robot`` (B, 9), ``humans`` (B, N, 5), ``mask`` (B, N), as
                :func:`~socnav_agents.common.preprocessing.parse_observation` gives them.

        Returns:
            Each slot's predicted velocity for the coming step (m/s, float64); padded slots
            get their observed row's velocity.

        Raises:
            ValueError: a non-finite row of a real human or of the robot.
        """
        robot = np.asarray(batch["robot"], dtype=np.float64)
        humans = np.asarray(batch["humans"], dtype=np.float64)
        mask = np.asarray(batch["mask"]).astype(bool)
        b = robot.shape[0]
        out = humans[..., 2:4].copy()
        choice = np.zeros(b, dtype=np.int64)
        for i in range(b):
            rows = humans[i][mask[i], 0:5]
            if not (np.isfinite(robot[i, 0:5]).all() and np.isfinite(rows).all()):
                raise ValueError(
                    f"observation {i} holds a non-finite robot or human row; the motion model "
                    "predicts from finite positions and velocities only"
                )
            out[i], choice[i] = self._step_one(self._track(i), robot[i], humans[i], mask[i])
        self.last_choice = choice
        weak = self._a_r_all[choice] < self.config.margin_min_robot_strength_mps2
        none = self._cv[choice] | self._orca[choice] | weak
        self.last_margin_m = np.where(none, 0.0, self.config.margin_m)
        np.add.at(self.choice_counts, choice, 1)
        return out

    def _step_one(self, track: _Track, robot, humans, mask) -> tuple[np.ndarray, int]:
        cfg = self.config
        dt = cfg.time_step_s
        p, v = humans[:, 0:2], humans[:, 2:4]
        n = len(p)
        prev = track.prev
        if prev is not None:
            if prev[1].shape != p.shape or self._jumped(prev, robot, p, mask):
                self.episodes_detected += 1
                track.reset()
                prev = None
            elif (
                np.array_equal(prev[0], robot)
                and np.array_equal(prev[1], p)
                and (np.array_equal(prev[3], mask))
            ):
                return self._predict(track, robot, humans, prev[4], prev[5], mask)  # the same
        fh = np.zeros((n, 2))
        fr = np.zeros((n, 2))
        idx = np.flatnonzero(mask)
        if len(idx):
            pv, vv = p[idx], v[idx]
            fh[idx] = repulsion(pv, vv, pv, vv, cfg, exclude_self=True)
            fr[idx] = repulsion(pv, vv, robot[None, 0:2], robot[None, 2:4], cfg, False)
        speed = np.sqrt((v**2).sum(-1))
        if prev is None:
            track.intent = np.repeat(v[None], len(self._tau), axis=0)
            track.known = np.zeros(n, dtype=bool)
            track.fastest = np.where(mask, speed, 0.0)
        else:
            _, _, pvel, pmask, pfh, pfr = prev
            both = mask & pmask
            seen = both & track.known
            if track.pred is not None and seen.any():
                err = np.sqrt(((track.pred[:, seen] - v[None, seen]) ** 2).sum(-1))  # (C, h)
                c = cfg.huber_mps
                sq_each = np.where(err <= c, err**2, c * (2.0 * err - c))
                self.error_sum += sq_each.sum(-1)
                self.chosen_error_sum += float(sq_each[track.best].sum())
                self.error_count += int(seen.sum())
                if self.online:
                    rho = cfg.forgetting
                    track.scores = rho * track.scores + (1.0 - rho) * sq_each.mean(-1)
                    track.updates += 1
            # Each candidate's intent from its own equation, inverted over the last step.
            accel = (v - pvel) / dt
            push = self._a_h[:, None, None] * pfh[None] + self._a_r[:, None, None] * pfr[None]
            implied = pvel[None] + self._tau[:, None, None] * (accel[None] - push)
            track.intent = np.where(both[None, :, None], implied, v[None])
            track.known = both
            track.fastest = np.where(mask, np.maximum(track.fastest, speed), track.fastest)
        track.prev = (robot.copy(), p.copy(), v.copy(), mask.copy(), fh, fr)
        return self._predict(track, robot, humans, fh, fr, mask)

    def _orca_predictions(self, track: _Track, robot, humans, mask) -> np.ndarray:
        """(K, N, 2) each ORCA candidate's velocities: one RVO2 update of the observed crowd.

        Calls the compiled update unchecked (:func:`socnav_envs.humans.orca_jit.
        orca_velocities`, what the checked :func:`~socnav_envs.humans.orca_kernel.
        orca_velocities` runs after its argument checks), with the arrays built here: float32
        rows of the finite observation, a fresh ``arange`` order per call, the empty obstacle
        set."""
        from socnav_envs.humans import orca_jit, orca_kernel  # imports numba

        cfg = self.config
        v = humans[:, 2:4]
        out = np.repeat(v[None], len(self._orca_cands), axis=0)
        idx = np.flatnonzero(mask)
        if not len(idx):
            return out
        h = len(idx)
        pos = np.concatenate([humans[idx, 0:2], robot[None, 0:2]]).astype(np.float32)
        vel = np.concatenate([v[idx], robot[None, 2:4]]).astype(np.float32)
        radii = np.concatenate([humans[idx, 4], robot[4:5]]) + ORCA_RADIUS_PAD_M
        fastest = track.fastest[idx]
        max_speeds = np.concatenate([fastest, [10.0]]).astype(np.float32)
        unit, speed = _unit(v[idx])
        prefs = {
            "observed": vel,
            "fastest": np.concatenate(
                [np.where(speed[:, None] > 0, unit * fastest[:, None], 0.0), robot[None, 2:4]]
            ).astype(np.float32),
        }
        targets = np.arange(h, dtype=np.int64)
        no_obstacles = _NO_OBSTACLES[0]
        if no_obstacles is None:
            no_obstacles = _NO_OBSTACLES[0] = orca_kernel.build_obstacles(())
        radii32 = radii.astype(np.float32)
        max_neighbors = int(cfg.orca_max_neighbors)
        o = no_obstacles
        for k, (_, horizon, rule) in enumerate(self._orca_cands):
            new = orca_jit.orca_velocities(
                pos, vel, prefs[rule], radii32, max_speeds, np.arange(h + 1, dtype=np.int64),
                targets, self._orca_params[horizon], max_neighbors, o.vertices, o.links, o.tree,
                o.root,
            ).astype(np.float64)  # fmt: skip
            finite = np.isfinite(new).all(-1)  # RVO2 gives NaN for agents on the same spot
            out[k, idx] = np.where(finite[:, None], new, v[idx])
        return out

    def _predict(self, track: _Track, robot, humans, fh, fr, mask) -> tuple[np.ndarray, int]:
        cfg = self.config
        v = humans[:, 2:4]
        u = track.intent
        accel = (u - v[None]) / self._tau[:, None, None]
        accel = accel + self._a_h[:, None, None] * fh[None] + self._a_r[:, None, None] * fr[None]
        pred = v[None] + cfg.time_step_s * accel
        speed = np.sqrt((pred**2).sum(-1))
        cap = cfg.max_speed_multiplier * np.sqrt((u**2).sum(-1))
        factor = np.where(speed > cap, cap / np.where(speed > 0, speed, 1.0), 1.0)
        pred = pred * factor[..., None]
        pred[self._cv[: len(pred)]] = v[None]
        if self._orca_cands:
            pred = np.concatenate([pred, self._orca_predictions(track, robot, humans, mask)])
        pred[:, ~track.known] = v[~track.known]  # first sight: constant velocity
        track.pred = pred
        best = int(np.argmin(track.scores))
        track.best = best
        out = np.where(mask[:, None], pred[best], v)
        return out, best

    def _jumped(self, prev, robot, p, mask) -> bool:
        dt = self.config.time_step_s
        reach = NEW_EPISODE_JUMP_STEPS * max(float(robot[7]), 0.5) * dt
        if math.hypot(*(robot[0:2] - prev[0][0:2])) > reach:
            return True
        both = mask & prev[3]
        moved = np.sqrt(((p[both] - prev[1][both]) ** 2).sum(-1))
        return bool(np.any(moved > NEW_EPISODE_HUMAN_JUMP_MPS * dt))


#: The empty obstacle set of the ORCA candidates (built on first use, numba imported then).
_NO_OBSTACLES: list = [None]


def fit_prior(
    recordings: Sequence[str] = ("biwi_eth", "biwi_hotel", "crowds_zara01", "students003"),
    config: MotionModelConfig | None = None,
    window_steps: int = 40,
) -> tuple[MotionModelConfig, dict[str, Any]]:
    """The offline initialisation: each candidate's mean one-step loss (Huber) on recorded
    pedestrians (ETH/UCY), as ``config``'s ``prior_errors``.

    Each recording (a shipped scene name or a file in the ETH/UCY format, read by
    :func:`socnav_envs.replay.scene.load_recording`) is resampled to Δt and cut into windows of
    ``window_steps``; in each, every pedestrian present gets a slot, its velocity is its last
    step's displacement over Δt (what the env's observation holds), and the model steps
    through the window with no robot (one placed out of reach), online, from zero scores. A
    pedestrian's one-step pair counts once it has been seen for two steps.

    Returns:
        ``(config with prior_errors, summary)``; the summary holds the pair count and every
        candidate's error per recording and over all.

    Raises:
        ValueError: ``window_steps`` < 3 or no one-step pair in the recordings.
    """
    from socnav_envs.replay.scene import load_recording

    base = MotionModelConfig() if config is None else config
    if isinstance(window_steps, bool) or not isinstance(window_steps, int) or window_steps < 3:
        raise ValueError(f"window_steps={window_steps!r} must be an int >= 3")
    base = MotionModelConfig(**{**base.to_dict(), "prior_errors": None})
    dt = base.time_step_s
    total = np.zeros(base.num_candidates)
    count = 0
    per: dict[str, Any] = {}
    for name in recordings:
        rec = load_recording(name)
        tracks = rec.tracks(dt)
        last = max(t.last_step for t in tracks)
        model = CrowdMotionModel(base, online=True)
        for start in range(0, last + 1, window_steps):
            stop = start + window_steps
            inside = [t for t in tracks if t.first_step < stop and t.last_step >= start]
            if not inside:
                continue
            model.reset()
            n = len(inside)
            for k in range(start, min(stop, last + 1)):
                humans = np.zeros((1, n, 5))
                mask = np.zeros((1, n), dtype=bool)
                humans[0, :, 4] = 0.3
                for j, t in enumerate(inside):
                    s = k - t.first_step
                    if 1 <= s < len(t.positions):
                        mask[0, j] = True
                        humans[0, j, 0:2] = t.positions[s]
                        humans[0, j, 2:4] = (t.positions[s] - t.positions[s - 1]) / dt
                robot = np.array([[1e6, 1e6, 0.0, 0.0, 0.3, 1e6, 1e6, 1.0, 0.0]])
                model.step({"robot": robot, "humans": humans, "mask": mask})
        per[str(name)] = {
            "pairs": int(model.error_count),
            "errors": (model.error_sum / max(model.error_count, 1)).round(6).tolist(),
        }
        total += model.error_sum
        count += model.error_count
    if count == 0:
        raise ValueError(f"no one-step pair of a pedestrian in {list(recordings)}")
    errors = total / count
    fitted = MotionModelConfig(**{**base.to_dict(), "prior_errors": errors.round(6).tolist()})
    summary = {
        "recordings": [str(r) for r in recordings],
        "window_steps": window_steps,
        "pairs": int(count),
        "errors": errors.round(6).tolist(),
        "chosen": int(np.argmin(errors)),
        "per_recording": per,
    }
    return fitted, summary
