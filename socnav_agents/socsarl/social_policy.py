"""SOCSARL and SOCSARL-OL: a value-based base policy plus the social module S.

:class:`SocialNavigationPolicy` wraps any base policy that exposes ``action_values(obs)``
(SARL's :class:`~socnav_agents.sarl.value_policy.SarlPolicy`, or the
:class:`~socnav_agents.sarl.SARL` model) and keeps SB3's ``predict`` API. At every step it

1. appends the observed robot and human positions to the episode's state buffer;
2. (SOCSARL-OL only) runs online context learning — snapshot every 16 steps, accuracy check
   every 3 robot tracklets, retrain of S when it is wrong
   (:class:`~socnav_agents.social.online.OnlineContextLearner`);
3. asks the base for every candidate's Q(s, a) and velocity (one batched lookahead), builds the
   candidate tracklets T(a) — the last 11 observed robot states plus 5 points predicted at
   v_a — and combines Q and λ·S(T(a)) by one of two rules (:data:`COMBINATIONS`):

   * ``"trust_region"`` (default): S only chooses among the candidates whose Q lies within δ
     of the best, ``argmax_{a ∈ E} Q(s, a) + λ·S(T(a))`` with
     ``E = {a : Q(s, a) ≥ max_b Q(s, b) − δ}`` (δ = ``trust_region_delta``, 0.002 by default:
     measured on the protocol, docs/social.md). S is scored on E only.
   * ``"paper"``: the spec's literal rule, ``argmax_a Q(s, a) + λ·S(T(a))`` over every
     candidate. With a working S, λ·S spans ~0.55 across the candidates and SARL's Q
     0.02–0.04, so S picks most actions and the robot walks off (docs/results.md).

Before 11 robot states exist the social term is 0 and the action is the base's.

Three options of the combination-rule ablation (off by default, docs/results.md
"SOCSARL-OL: the combination rule on the social metrics"): ``social_gate_radius_m`` lets the
social term act only when a human is within r of the robot or of a candidate's predicted path
(else the choice is the base's), ``trust_region_spread_fraction`` widens the trust region to a
fraction of Q's spread, and ``personal_space_weight`` adds −w·PS(a), the largest
personal-space cost of the candidate's predicted points against the humans walked on at
constant velocity (:func:`~socnav_agents.socsarl.scoring.path_personal_space`) — a term that
sees the humans, which S does not. Measured: none makes SOCSARL-OL better than SARL on the
social metrics without costing success somewhere, so the defaults leave them off.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np
import torch

from socnav_agents.common.blas import one_blas_thread
from socnav_agents.common.checkpoints import CheckpointError
from socnav_agents.common.predictor import ObservationPredictor
from socnav_agents.common.preprocessing import env_config
from socnav_agents.social.network import OUTPUT_MODES, SocialModule, load_bundled_social_module
from socnav_agents.social.online import (
    AdaptationCheck,
    AdaptationEvent,
    AdaptationSettings,
    OnlineContextLearner,
    StateBuffer,
)
from socnav_agents.social.tracklets import (
    OBSERVED_POINTS,
    PREDICTED_POINTS,
    SOCIAL_RHO_THRESHOLD,
    TIME_STEP_S,
    TRACKLET_LENGTH,
    candidate_tracklets,
)
from socnav_agents.socsarl.checkpoint import SarlBase, read_policy, save_policy
from socnav_agents.socsarl.scoring import humans_within, path_personal_space
from socnav_envs.core.kinematics import RobotKinematics

INFERENCE = ("numpy", "torch")
#: The combination rules of Q and λ·S (see the module docstring).
COMBINATIONS = ("trust_region", "paper")
#: δ of the default trust region (docs/social.md: measured on the protocol's long routes).
TRUST_REGION_DELTA = 0.002
#: A robot farther than this many steps' reach (v_pref · Δt) from its previous observed
#: position is in a new episode (SocialNavigationPolicy, Episodes).
NEW_EPISODE_JUMP_STEPS = 3.0
#: So is a human (a slot real in both observations) that moved faster than this (m/s): a
#: walker's 1-1.3 m/s times 4 and more; humans are placed afresh at every reset.
NEW_EPISODE_HUMAN_JUMP_MPS = 6.0


class SocialNavigationPolicy(ObservationPredictor):
    """A base policy's Q plus λ·S(T(a)); SOCSARL (fixed S) or SOCSARL-OL (online S).

    Args:
        base: the navigation policy. Either exposes ``lookahead(obs, env)`` (SarlPolicy: gives
            candidate velocities and Q in one pass), is a model with such a ``.policy`` (SARL),
            or only ``action_values(obs) -> (actions, q)``; then the candidate velocities come
            from ``kinematics`` (default: the holonomic robot of the env's action table).
        social_module: network S (copied; the caller's module is never modified). Default: the
            bundled module.
        online: True = SOCSARL-OL (online context learning), False = SOCSARL (fixed S).
        social_weight: λ (0.6, reference).
        combination: ``"trust_region"`` (default: S chooses only among the candidates whose Q
            is within ``trust_region_delta`` of the best) or ``"paper"`` (the literal
            ``argmax Q + λ·S`` over every candidate). See :data:`COMBINATIONS`.
        trust_region_delta: δ of the trust region, in Q's units (≥ 0; 0 = SARL's choice up to
            exact ties). Ignored by ``"paper"``.
        output: ``"probability"`` or ``"binary"`` S output in the combination; ``None`` keeps
            the module's own (the bundled module: probability).
        carry_over: keep S's adapted weights across episodes (default: restore the initial
            weights at every episode start).
        tracklet_length: points per tracklet and steps between snapshots (16).
        observed_points: observed robot states in a candidate tracklet (11); the remaining
            ``tracklet_length − observed_points`` are predicted at the candidate velocity.
        check_every: M, robot tracklets between accuracy checks (3).
        humans_factor: N = factor × (real humans in the observation) tracklets checked (3).
        accuracy_threshold: retrain when binary accuracy < this (0.5).
        rho_threshold: ρ-label rule, social iff ρ ≥ this (0.9).
        retrain_lr: retrain learning rate (0.001).
        retrain_optimizer: ``"rmsprop"`` (paper), ``"adam"`` or ``"sgd"``.
        retrain_epochs: passes over the retrain set (1).
        retrain_batch_size: ``None`` = the whole set per step (reference: one gradient step on
            the whole set); an int = shuffled mini-batches.
        orca_fallback_radius_m: the reference code's switch: when set and no real human is
            within this centre distance (reference: 2 m), act with plain ORCA. ``None`` (default)
            = off. The state buffer and online learning keep running while ORCA acts.
        trust_region_spread_fraction: f ∈ [0, 1]: the trust region's width is
            ``max(δ, f · (max_a Q − min_a Q))`` per step, δ growing with the spread of Q (which
            jumps near people). 0 (default) = δ alone.
        social_gate_radius_m: when set (> 0, m), the social term (λ·S and the personal-space
            term) acts only at steps where a real human is within this centre distance of the
            robot, or of a candidate's predicted point at the same step (humans at constant
            velocity; :func:`~socnav_agents.socsarl.scoring.humans_within`); at other steps the
            choice is the base's. ``None`` (default) = S acts at every step.
        personal_space_weight: w ≥ 0 of the term −w·PS(a) added to λ·S(T(a)) among the
            candidates the rule chooses from, PS(a) ∈ [0, 1] the largest Kirby personal-space
            cost of the candidate's predicted robot points (the tracklet's predicted part)
            against the humans walked on at their observed velocity
            (:func:`~socnav_agents.socsarl.scoring.path_personal_space`; not in the spec: a
            term that sees the humans, for the ablation). 0 (default) = off. Acts from the
            first step (it needs no history).
        time_step_s: Δt of the tracklets, must equal the env's control step (0.25 s).
        kinematics: :class:`RobotKinematics` giving candidate velocities for bases without
            ``lookahead``; its discrete actions must be the base's ``actions``.
        env: the env, for ``query_env`` bases and the ORCA fallback's configuration.
        inference: S's forward pass at action selection, ``"numpy"`` (default, computes the 11
            shared observed points once) or ``"torch"`` (:meth:`SocialModule.score`).
        num_threads: torch threads during ``predict`` and retrains (1: small forwards are much
            slower multi-threaded on a busy machine); ``None`` leaves torch's setting.
        seed: seed of the torch.Generator used by the retrain (mini-batch order).
        logger: optional SB3 ``Logger``; each retrain records ``social/*`` keys.
        sarl_base: where the base SARL came from (:class:`~socnav_agents.socsarl.checkpoint.
            SarlBase`; :func:`~socnav_agents.socsarl.pretrained.load_socsarl` and :meth:`load`
            pass it): what :meth:`save` records. ``None``: a base :meth:`save` cannot name
            (``save(path, sarl_path=...)`` then names it).

    Attributes:
        adaptation_events: every :class:`AdaptationEvent` (retrain) since construction, over all
            episodes (each carries its ``episode`` index).
        adaptation_checks: every :class:`AdaptationCheck` (accuracy check).
        social_module: the live S (adapted online with ``online=True``).
        last_social_term: (B, A) λ·S(T(a)) added at the last ``predict`` (zeros before 11 states
            and, with the trust region, outside it: S is not scored there).
        last_base_q: (B, A) the base's Q(s, a) at the last ``predict``.
        last_eligible: (B, A) bool, the candidates the rule chose among (all with ``"paper"``):
            the choice was ``last_actions[argmax(where(last_eligible, last_base_q +
            last_social_term, -inf))]`` (before the ORCA fallback).
        last_actions: (A,) the candidate actions of the last ``predict``.
        last_gate_open: (B,) bool, where the social term was allowed to act at the last
            ``predict`` (all True without ``social_gate_radius_m``).
        episodes_detected: new episodes that ``predict`` detected by itself (see below).

    **Episodes.** Call :meth:`reset` (or pass ``episode_start``) at every episode start; the
    benchmark runner does. A caller that does not is caught by the observation itself, since
    bodies do not teleport within an episode: the robot moves at most ``v_pref · Δt`` per step
    and a human (one slot, real in both observations: the env keeps a human in its slot) at
    walking speed, while a reset places them afresh. A robot more than
    :data:`NEW_EPISODE_JUMP_STEPS` such steps (v_pref at least 0.5 m/s) from its previous
    position, or a human faster than :data:`NEW_EPISODE_HUMAN_JUMP_MPS`, starts a new episode:
    ``predict`` resets first (SOCSARL-OL: every tracklet dropped, S restored unless
    ``carry_over``; SOCSARL: that env's history) and counts it in :attr:`episodes_detected`.
    The humans matter on the loop routes (``LongMultiGoal-v0`` ends where it starts). A new
    episode in which the robot and every human start within that reach of where they were is
    not detected (an empty crowd on a loop route, or a robot that never moved on a fixed-start
    scenario): only ``reset()`` is certain.
    """

    def __init__(
        self,
        base: Any,
        social_module: SocialModule | None = None,
        online: bool = True,
        social_weight: float = 0.6,
        *,
        combination: str = "trust_region",
        trust_region_delta: float = TRUST_REGION_DELTA,
        output: str | None = None,
        carry_over: bool = False,
        tracklet_length: int = TRACKLET_LENGTH,
        observed_points: int = OBSERVED_POINTS,
        check_every: int = 3,
        humans_factor: int = 3,
        accuracy_threshold: float = 0.5,
        rho_threshold: float = SOCIAL_RHO_THRESHOLD,
        retrain_lr: float = 1e-3,
        retrain_optimizer: str = "rmsprop",
        retrain_epochs: int = 1,
        retrain_batch_size: int | None = None,
        orca_fallback_radius_m: float | None = None,
        trust_region_spread_fraction: float = 0.0,
        social_gate_radius_m: float | None = None,
        personal_space_weight: float = 0.0,
        time_step_s: float = TIME_STEP_S,
        kinematics: RobotKinematics | None = None,
        env: Any = None,
        inference: str = "numpy",
        num_threads: int | None = 1,
        seed: int = 0,
        logger: Any = None,
        sarl_base: SarlBase | None = None,
    ) -> None:
        if inference not in INFERENCE:
            raise ValueError(f"inference={inference!r} is not valid; allowed: {list(INFERENCE)}")
        if output is not None and output not in OUTPUT_MODES:
            raise ValueError(f"output={output!r} is not valid; allowed: {list(OUTPUT_MODES)}")
        if not np.isfinite(social_weight):
            raise ValueError(f"social_weight must be finite, got {social_weight}")
        if combination not in COMBINATIONS:
            raise ValueError(
                f"combination={combination!r} is not valid; allowed: {list(COMBINATIONS)}"
            )
        if not (np.isfinite(trust_region_delta) and trust_region_delta >= 0):
            raise ValueError(
                f"trust_region_delta must be finite and >= 0, got {trust_region_delta}"
            )
        if num_threads is not None and (
            isinstance(num_threads, bool)
            or not isinstance(num_threads, (int, np.integer))
            or num_threads < 1
        ):
            raise ValueError(f"num_threads must be None or an int >= 1, got {num_threads!r}")
        if not 1 <= observed_points < tracklet_length:
            raise ValueError(
                f"observed_points must be in [1, tracklet_length), got {observed_points} "
                f"with tracklet_length={tracklet_length}"
            )
        if orca_fallback_radius_m is not None and not orca_fallback_radius_m > 0:
            raise ValueError(
                f"orca_fallback_radius_m must be > 0 or None, got {orca_fallback_radius_m}"
            )
        fraction = trust_region_spread_fraction
        if not (np.isfinite(fraction) and 0 <= fraction <= 1):
            raise ValueError(
                "trust_region_spread_fraction must be in [0, 1], got "
                f"{trust_region_spread_fraction}"
            )
        if social_gate_radius_m is not None and not (
            np.isfinite(social_gate_radius_m) and social_gate_radius_m > 0
        ):
            raise ValueError(
                f"social_gate_radius_m must be a finite distance > 0 (m) or None, got "
                f"{social_gate_radius_m}"
            )
        if not (np.isfinite(personal_space_weight) and personal_space_weight >= 0):
            raise ValueError(
                f"personal_space_weight must be finite and >= 0, got {personal_space_weight}"
            )
        env_dt = env_time_step(env)
        if env_dt is not None and abs(env_dt - float(time_step_s)) > 1e-9:
            raise ValueError(
                f"the env steps every {env_dt} s but tracklets are sampled every {time_step_s} s"
            )
        self.base = base
        self._lookahead, self._policy = self._resolve_base(base)
        # A SarlPolicy base looks ahead on the batch predict has already checked.
        self._lookahead_batch = (
            getattr(self._policy, "lookahead_batch", None) if self._lookahead is not None else None
        )
        base_dt = getattr(self._policy, "time_step_s", None)
        if base_dt is not None and abs(float(base_dt) - float(time_step_s)) > 1e-9:
            raise ValueError(
                f"the base policy steps every {base_dt} s but tracklets are sampled every "
                f"{time_step_s} s; the social module needs one state per tracklet point"
            )
        module = social_module if social_module is not None else load_bundled_social_module()
        module = copy.deepcopy(module)
        if output is not None:
            module.config = dataclasses.replace(module.config, output=output)
        module.eval()
        self.social_module = module
        self.online = bool(online)
        self.social_weight = float(social_weight)
        self.combination = combination
        self.trust_region_delta = float(trust_region_delta)
        self.trust_region_spread_fraction = float(trust_region_spread_fraction)
        self.output = module.config.output
        self.carry_over = bool(carry_over)
        self.tracklet_length = int(tracklet_length)
        self.observed_points = int(observed_points)
        self.predicted_points = self.tracklet_length - self.observed_points
        self.orca_fallback_radius_m = orca_fallback_radius_m
        self.social_gate_radius_m = (
            None if social_gate_radius_m is None else float(social_gate_radius_m)
        )
        self.personal_space_weight = float(personal_space_weight)
        self.time_step_s = float(time_step_s)
        self.kinematics = kinematics
        self.env = env
        self.inference = inference
        self.num_threads = None if num_threads is None else int(num_threads)
        self.seed = int(seed)
        self.logger = logger
        settings = AdaptationSettings(
            tracklet_length=self.tracklet_length,
            check_every=check_every,
            humans_factor=humans_factor,
            accuracy_threshold=accuracy_threshold,
            rho_threshold=rho_threshold,
            lr=retrain_lr,
            optimizer=retrain_optimizer,
            epochs=retrain_epochs,
            batch_size=retrain_batch_size,
            carry_over=carry_over,
            time_step_s=time_step_s,
            seed=seed,
            num_threads=num_threads,
        )
        self.learner = OnlineContextLearner(module, settings, logger=logger)
        from socnav_agents.socsarl.scoring import NumpySocialScorer

        self._scorer = NumpySocialScorer(module)
        self._buffers: list[StateBuffer] = []
        self._orca = None
        self._kinematics_cache: dict[tuple, RobotKinematics] = {}
        self.last_social_term: np.ndarray | None = None
        self.last_base_q: np.ndarray | None = None
        self.last_eligible: np.ndarray | None = None
        self.last_actions: np.ndarray | None = None
        self.last_used_orca: np.ndarray | None = None
        self.last_gate_open: np.ndarray | None = None
        self.num_timesteps = 0
        self.episodes_detected = 0
        if sarl_base is not None and not isinstance(sarl_base, SarlBase):
            raise TypeError(f"sarl_base must be a SarlBase or None, got {sarl_base!r}")
        #: The base's SARL checkpoint, for save().
        self.sarl_base = sarl_base

    # ------------------------------------------------------------------ base plumbing
    @staticmethod
    def _resolve_base(base: Any):
        if hasattr(base, "lookahead"):
            return base.lookahead, base
        policy = getattr(base, "policy", None)
        if policy is not None and hasattr(policy, "lookahead"):
            return policy.lookahead, policy
        if hasattr(base, "action_values"):
            return None, base
        raise TypeError(
            f"{type(base).__name__} cannot be wrapped: the base policy must expose "
            "action_values(obs) -> (actions, q) (or lookahead(obs, env), as SarlPolicy does)"
        )

    @property
    def information(self) -> str:
        """The base's (``"privileged"`` over a ``query_env`` SARL, else ``"observations"``; S and
        its online learner see only observations): the benchmark's mark."""
        return getattr(self.base, "information", "observations")

    @property
    def adaptation_events(self) -> list[AdaptationEvent]:
        return self.learner.events

    @property
    def adaptation_checks(self) -> list[AdaptationCheck]:
        return self.learner.checks

    @property
    def history_lengths(self) -> list[int]:
        """The states held per env of the batch (S scores candidates once a history holds
        ``observed_points`` of them; a reset or a detected episode start empties it)."""
        return [len(buffer) for buffer in self._buffers]

    @property
    def initial_state(self) -> dict[str, torch.Tensor]:
        """S's weights at construction (restored at every episode start unless carry_over)."""
        return self.learner.initial_state

    def _base_env(self, env: Any) -> Any:
        if env is not None:
            return env
        if self.env is not None:
            return self.env
        return getattr(self.base, "env", None)

    def _values(self, obs: Any, batch: dict[str, np.ndarray], env: Any):
        """(actions (A,), q (B, A), velocities (B, A, 2)) of the base."""
        if self._lookahead_batch is not None:
            la = self._lookahead_batch(batch, self._base_env(env))
            return la.actions, np.array(la.q_values, dtype=np.float64), la.velocities
        if self._lookahead is not None:
            la = self._lookahead(obs, self._base_env(env))
            return la.actions, np.array(la.q_values, dtype=np.float64), la.velocities
        actions, q = self.base.action_values(obs)
        q = np.array(q, dtype=np.float64).reshape(len(batch["robot"]), -1)
        velocities = np.stack([self._candidate_velocities(r, actions) for r in batch["robot"]])
        return np.asarray(actions), q, velocities

    def _candidate_velocities(self, robot: np.ndarray, actions: np.ndarray) -> np.ndarray:
        kin = self.kinematics
        if kin is None:
            key = (float(robot[7]),)
            kin = self._kinematics_cache.get(key)
            if kin is None:
                kin = RobotKinematics("holonomic", "discrete", float(robot[7]), self.time_step_s)
                self._kinematics_cache[key] = kin
        vel, _ = kin.action_velocities(np.asarray(actions), float(robot[8]))
        return vel

    # ------------------------------------------------------------------ episodes
    def reset(self) -> None:
        """Start a new episode: clear the state and tracklet buffers; restore S's initial
        weights unless ``carry_over``. The benchmark runner calls it at every episode start;
        ``predict(..., episode_start=...)`` calls it too."""
        for buffer in self._buffers:
            buffer.clear()
        self.learner.reset()

    def _new_episode(
        self, buffer: StateBuffer, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray
    ) -> bool:
        """Whether the robot or a human jumped out of the previous step's reach: a new episode
        the caller did not announce (class docstring, Episodes)."""
        last = buffer.last_entry()
        if last is None:
            return False
        last_robot, last_humans, last_mask = last
        reach_m = NEW_EPISODE_JUMP_STEPS * max(float(robot[7]), 0.5) * self.time_step_s
        if np.hypot(*(np.asarray(robot[0:2], dtype=np.float64) - last_robot)) > reach_m:
            return True
        humans = np.asarray(humans, dtype=np.float64)[:, 0:2]
        if humans.shape != last_humans.shape:
            return True  # another env's layout
        both = np.asarray(mask, dtype=bool) & last_mask
        moved = np.hypot(*(humans[both] - last_humans[both]).T)
        return bool(np.any(moved > NEW_EPISODE_HUMAN_JUMP_MPS * self.time_step_s))

    def _buffer(self, i: int) -> StateBuffer:
        while len(self._buffers) <= i:
            self._buffers.append(StateBuffer(self.time_step_s, self.tracklet_length + 1))
        return self._buffers[i]

    # ------------------------------------------------------------------ acting
    def candidate_tracklets(self, buffer: StateBuffer | int, velocities: np.ndarray) -> np.ndarray:
        """T(a) for every candidate velocity (A, 2): (A, tracklet_length, 4), world frame.

        Args:
            buffer: a state buffer, or the env index of one of this policy's buffers.
            velocities: candidate robot velocities (m/s, world frame).
        """
        if isinstance(buffer, (int, np.integer)):
            buffer = self._buffer(int(buffer))
        history = buffer.robot_history(self.observed_points)
        if self.predicted_points == PREDICTED_POINTS and self.observed_points == OBSERVED_POINTS:
            return candidate_tracklets(history, velocities, self.time_step_s)
        return _candidate_tracklets(history, velocities, self.predicted_points, self.time_step_s)

    def social_term(self, buffer: StateBuffer, velocities: np.ndarray) -> np.ndarray:
        """λ·S(T(a)) for every candidate velocity (A, 2) of one robot; 0 before 11 states."""
        if len(buffer) < self.observed_points or len(velocities) == 0:
            return np.zeros(len(velocities))
        tracklets = self.candidate_tracklets(buffer, velocities)
        if self.inference == "numpy":
            k = self.observed_points
            with one_blas_thread():
                scores = self._scorer.score_candidates(tracklets[0, :k], tracklets[:, k:])
        else:
            scores = self.social_module.score(tracklets)
        return self.social_weight * scores.astype(np.float64)

    def personal_space_term(
        self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray, velocities: np.ndarray
    ) -> np.ndarray:
        """−w·PS(a) for every candidate velocity (A, 2) of one robot (zeros when w = 0).

        Args:
            robot: (9,) the robot's observation row; humans: (N, 5); mask: (N,).
            velocities: candidate robot velocities (m/s, world frame).
        """
        if self.personal_space_weight == 0.0:
            return np.zeros(len(velocities))
        cost = path_personal_space(
            robot[0:2], velocities, humans, mask, self.predicted_points, self.time_step_s
        )
        return -self.personal_space_weight * cost

    def gate_open(
        self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray, velocities: np.ndarray
    ) -> bool:
        """Whether the social term may act at this step (always without a gate radius)."""
        if self.social_gate_radius_m is None:
            return True
        return humans_within(
            robot[0:2],
            velocities,
            humans,
            mask,
            self.social_gate_radius_m,
            self.predicted_points,
            self.time_step_s,
        )

    def eligible(self, q: np.ndarray) -> np.ndarray:
        """(B, A) bool: the candidates the combination rule chooses among, from Q (B, A).

        ``"paper"``: every candidate; ``"trust_region"``: ``Q ≥ max Q − δ`` per row (with
        ``trust_region_spread_fraction`` f > 0: ``Q ≥ max Q − max(δ, f · (max Q − min Q))``).
        """
        if self.combination == "paper":
            return np.ones(q.shape, dtype=bool)
        best = q.max(axis=-1, keepdims=True)
        if self.trust_region_spread_fraction > 0.0:
            spread = best - q.min(axis=-1, keepdims=True)
            width = np.maximum(self.trust_region_delta, self.trust_region_spread_fraction * spread)
            return q >= best - width
        return q >= best - self.trust_region_delta

    def _orca_action(self, obs_i: dict[str, np.ndarray]):
        if self._orca is None:
            from socnav_agents.baselines.reactive import ORCAPolicy

            self._orca = ORCAPolicy(self._base_env(None))
        return self._orca.predict(obs_i)[0]

    def _predict_batch(self, observation, batch, episode_start, deterministic, env) -> np.ndarray:
        """The combined choice (:attr:`combination`) per row of the checked batch; ``predict``
        (:class:`~socnav_agents.common.predictor.ObservationPredictor`) returns it as SB3's
        ``(action, state)``, ``state`` passed through (the policy keeps its own per-episode
        state).

        Args:
            observation: as given to ``predict``. Online learning adapts one module per policy,
                so ``online=True`` takes one env at a time.
            batch: the checked batch.
            episode_start: bool or (B,) bools; where true, the episode restarts (``reset``)
                before acting.
            deterministic: accepted for API compatibility; the policy is greedy.
            env: the env that produced ``observation`` (``query_env`` bases, ORCA fallback).
        """
        b = len(batch["robot"])
        if self.online and b != 1:
            raise ValueError(
                f"online=True adapts one social module per policy and takes one env at a time; "
                f"got a batch of {b} observations (use one policy per env, or online=False)"
            )
        if episode_start is not None and np.any(np.asarray(episode_start, dtype=bool)):
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool), (b,))
            if self.online:
                self.reset()
            else:
                for i in np.flatnonzero(starts):
                    self._buffer(int(i)).clear()
        previous_threads = torch.get_num_threads()
        if self.num_threads is not None and previous_threads != self.num_threads:
            torch.set_num_threads(self.num_threads)
        try:
            for i in range(b):
                buffer = self._buffer(i)
                mask = batch["mask"][i]
                if self._new_episode(buffer, batch["robot"][i], batch["humans"][i], mask):
                    self.episodes_detected += 1
                    if self.online:
                        self.reset()
                    else:
                        buffer.clear()
                buffer.append(batch["robot"][i, 0:2], batch["humans"][i, :, 0:2], mask)
                if self.online:
                    self.learner.after_step(buffer, int(mask.sum()))
            actions, q, velocities = self._values(observation, batch, env)
            if not np.isfinite(q).all():
                raise FloatingPointError(
                    f"the base policy returned non-finite Q values ({int((~np.isfinite(q)).sum())}"
                    f" of {q.size}); check its weights and the observation"
                )
            eligible = self.eligible(q)
            term = np.zeros_like(q)
            gate = np.ones(b, dtype=bool)
            for i in range(b):
                e = eligible[i]
                if not (e.all() or e.sum() > 1):  # one eligible candidate: S cannot change it
                    continue
                pick = slice(None) if e.all() else e
                row = (batch["robot"][i], batch["humans"][i], batch["mask"][i])
                if not self.gate_open(*row, velocities[i][pick]):
                    gate[i] = False
                    continue
                term[i, pick] = self.social_term(self._buffer(i), velocities[i][pick])
                if self.personal_space_weight > 0.0:
                    term[i, pick] += self.personal_space_term(*row, velocities[i][pick])
            choice = actions[np.argmax(np.where(eligible, q + term, -np.inf), axis=-1)]
        finally:
            if self.num_threads is not None and previous_threads != self.num_threads:
                torch.set_num_threads(previous_threads)
        self.last_social_term = term
        self.last_base_q = q
        self.last_eligible = eligible
        self.last_gate_open = gate
        self.last_actions = actions
        self.num_timesteps += b
        if self.orca_fallback_radius_m is not None:
            choice = self._apply_orca_fallback(batch, choice)
        return choice

    def _apply_orca_fallback(self, batch: dict[str, np.ndarray], choice: np.ndarray):
        out = list(choice)
        used = np.zeros(len(out), dtype=bool)
        for i in range(len(out)):
            rel = batch["humans"][i, :, 0:2] - batch["robot"][i, None, 0:2]
            near = np.linalg.norm(rel, axis=1) <= self.orca_fallback_radius_m
            if not np.any(near & batch["mask"][i]):
                obs_i = {k: v[i] for k, v in batch.items()}
                out[i] = self._orca_action(obs_i)
                used[i] = True
        self.last_used_orca = used
        return np.array(out)

    # ------------------------------------------------------------------ save / load
    def save(self, path: Any, sarl_path: Any = None) -> Any:
        """Write a pickle-free checkpoint at stem ``path`` (options, S, the base's SARL
        checkpoint); see :mod:`socnav_agents.socsarl.checkpoint`. Returns ``path.json``."""
        return save_policy(self, path, sarl_path)

    @classmethod
    def load(cls, path: Any, env: Any = None, **overrides: Any) -> SocialNavigationPolicy:
        """The policy saved by :meth:`save` at stem ``path`` (``overrides`` replace options).

        Composes :func:`~socnav_agents.socsarl.checkpoint.read_policy` (the format: options,
        base, S, all checked) with :func:`load_sarl_base` and the constructor.

        Raises:
            CheckpointError: the checkpoint is missing, damaged or foreign, its base SARL is
                missing, or its options are invalid; the message names the file.
        """
        saved = read_policy(path, overrides)
        try:
            base = load_sarl_base(saved.base, env)
        except FileNotFoundError as e:
            raise CheckpointError(f"{saved.path}: the base SARL is missing: {e}") from e
        try:
            return cls(base, saved.social_module, env=env, sarl_base=saved.base, **saved.options)
        except (TypeError, ValueError) as e:
            raise CheckpointError(f"{saved.path}: invalid options: {e}") from e

    def __repr__(self) -> str:
        kind = "SOCSARL-OL" if self.online else "SOCSARL"
        return (
            f"SocialNavigationPolicy({kind}, base={type(self.base).__name__}, "
            f"social_weight={self.social_weight}, combination={self.combination!r}, "
            f"output={self.output!r})"
        )


def _candidate_tracklets(
    history: np.ndarray, velocities: np.ndarray, predicted: int, dt: float
) -> np.ndarray:
    """Candidate tracklets for a non-default observed/predicted split (same rule)."""
    a = len(velocities)
    out = np.empty((a, len(history) + predicted, 4))
    out[:, : len(history)] = history
    steps = np.arange(1, predicted + 1) * dt
    out[:, len(history) :, :2] = history[-1, :2] + steps[None, :, None] * velocities[:, None]
    out[:, len(history) :, 2:] = velocities[:, None]
    return out


def load_sarl_base(base: SarlBase, env: Any = None) -> Any:
    """The SARL that ``base`` names (the bundled one for ``base.path is None``), attached to
    ``env`` when given.

    Raises:
        FileNotFoundError: the SARL weights are missing, saying what to ship or pass.
        CheckpointError: the weights are damaged or do not fit (from the SARL loader).
    """
    from socnav_agents.sarl.pretrained import load_sarl

    try:
        return load_sarl(base.path, env=env, **base.kwargs)
    except FileNotFoundError as exc:
        raise FileNotFoundError(
            f"SOCSARL needs SARL weights and they are missing ({exc}). Ship the bundled "
            "socnav_agents/pretrained/sarl.{json,safetensors} (see examples/train_sarl.py) or "
            "pass sarl_path= to a trained checkpoint"
        ) from exc


def env_time_step(env: Any) -> float | None:
    """The control step of a socnav env (``None`` if not one)."""
    cfg = env_config(env)
    return None if cfg is None else cfg.world.time_step_s
