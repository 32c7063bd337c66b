"""The social-force human model (Helbing & Molnár 1995), as ``pysocialforce`` implements it.

Each human is pushed by three accelerations (per unit mass, m/s²), evaluated for all the humans
a policy drives at once with numpy broadcasting over (human, neighbour) pairs:

* **goal** — relaxation towards the preferred velocity ``v_pref * unit(goal - p)`` with time
  constant ``relaxation_time_s`` (``pysocialforce.forces.DesiredForce``);
* **neighbours** — the velocity-dependent "social" repulsion of Moussaïd et al. (2009)
  (``pysocialforce.forces.SocialForce``), from every other human in the state and, when they
  are visible, the robot and the extra agents (:meth:`CrowdState.visible_agents`);
* **obstacles** — an exponential repulsion summed over points sampled along every obstacle edge
  (``pysocialforce.forces.ObstacleForce``).

Humans that share a group id (``CrowdState.group_ids``) also feel the three group terms of
Moussaïd et al. (2010) in the variants ``pysocialforce.Simulator`` uses (``enable_group``):

* **coherence** — a softened pull towards the group's centre of mass
  (``pysocialforce.forces.GroupCoherenceForceAlt``);
* **repulsion** — a push away from every other member closer than a threshold
  (``pysocialforce.forces.GroupRepulsiveForce``);
* **gaze** — an acceleration along the walking direction that keeps a member abreast of the
  centre of mass of the others (``pysocialforce.forces.GroupGazeForceAlt``).

These are exactly the terms that ``pysocialforce.Simulator`` (1.1.2) switches on by default; its
elliptical ``PedRepulsiveForce`` and ``SpaceRepulsiveForce`` are commented out of the simulator
and are not implemented here. The defaults of :class:`SocialForceConfig` are the values
``pysocialforce`` applies by default. See ``docs/humans_social_force.md`` for the equations and
for how the two were compared.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from socnav_envs.core.config import ConfigError, config_from_dict
from socnav_envs.humans.base import CrowdState, HumanPolicy, stack_visible_agents

#: Implementations of the model (``SocialForceConfig.backend``).
SOCIAL_FORCE_BACKENDS = ("numpy", "numba")

#: Floor on the interaction range B = gamma * |D| (metres) so that ``d / B`` stays finite when
#: two bodies coincide and move alike (|D| = 0); pysocialforce divides by zero there.
MIN_INTERACTION_RANGE_M = 1e-9


@dataclass(frozen=True)
class SocialForceConfig:
    """Parameters of :class:`SocialForcePolicy`; the defaults are ``pysocialforce``'s.

    Attributes:
        relaxation_time_s: time constant of the goal force (``desired_force.relaxation_time``).
        goal_threshold_m: within this distance of its goal a human only brakes, the goal force
            becoming ``-v / relaxation_time_s`` (``desired_force.goal_threshold``).
        stop_distance_m: closer than this to its goal a human's desired velocity is zero (the
            "stop when arrived" rule of ``pysocialforce``'s ``PedState.step``). Scenarios that
            hand out a new goal only when a human is nearer than this would freeze it; set 0 to
            disable the rule.
        agent_strength_mps2: amplitude of the neighbour force (``social_force.factor``).
        interaction_lambda_s_per_m: weight of the velocity difference in the interaction vector
            ``D = lambda * (v_other - v_self) + unit(p_self - p_other)``
            (``social_force.lambda_importance``).
        interaction_gamma_m: range of the neighbour force, ``B = gamma * |D|``
            (``social_force.gamma``).
        interaction_n_per_m: angular sharpness of the sideways (turning) component
            (``social_force.n``).
        interaction_n_prime_per_m: angular sharpness of the component along ``D``
            (``social_force.n_prime``).
        wrap_interaction_angle: wrap the angle between ``D`` and the line of centres into
            (-pi, pi], as Moussaïd et al. define it. ``pysocialforce`` 1.1.2 takes the raw
            difference of two ``atan2`` values (range (-2 pi, 2 pi)), which switches the force
            off when the two directions straddle the negative x axis, so its crowds ignore
            each other (and the robot) for some headings of the world frame. The default
            ``True`` is the published model; ``False`` reproduces pysocialforce exactly (the
            validation test uses it).
        obstacle_strength_mps2: amplitude of the obstacle force per sampled point
            (``obstacle_force.factor``).
        obstacle_sigma_m: decay length of the obstacle force (``obstacle_force.sigma``).
        obstacle_threshold_m: obstacle points whose edge distance is at least this plus the
            human's radius are ignored (``obstacle_force.threshold``, used as pysocialforce does).
        obstacle_resolution_per_m: points sampled per metre of obstacle edge (``scene.resolution``);
            each edge gets ``max(2, int(length * resolution))`` points including both ends. The
            obstacle force is a sum over points, so its strength scales with this.
        max_speed_multiplier: desired speeds are capped at this times ``v_pref``
            (``scene.max_speed_multiplier``).
        group_coherence_factor_per_s2: factor of the group coherence term
            ``k * (c - p) * (tanh(|c - p| - (s - 1) / 2) + 1) / 2`` (c: the group's centre of
            mass, s: its size). ``pysocialforce`` applies 1.0: its ``GroupCoherenceForceAlt``
            reads a config section ``group_coherence_force_alt`` that its default config does
            not have (the ``group_coherence_force`` factor 3.0 belongs to the paper variant,
            which its simulator does not use).
        soften_coherence_by_distance: the softening factor of the coherence term reads the
            distance ``|c - p|`` to the centre of mass, as ``GroupCoherenceForceAlt`` intends
            (the default). ``pysocialforce`` 1.1.2 computes that distance with
            ``stateutils.speeds``, which reads columns 2:4 of the (k, 2) offsets, an empty
            slice, so its distance is always 0 and the factor the constant
            ``(1 - tanh((s - 1) / 2)) / 2``: ``False`` reproduces that exactly (the validation
            test uses it).
        group_repulsion_factor_per_s2: factor of the group repulsion term
            ``k * sum(p - p_j)`` over the other members j within the threshold
            (``group_repulsive_force.factor``).
        group_repulsion_threshold_m: members whose centres are farther apart than this do not
            repel each other (``group_repulsive_force.threshold``).
        group_gaze_strength_mps2: factor of the group gaze term
            ``k * ((c' - p) . e) / |g - p| * e`` (c': the centre of mass of the other members,
            e: the unit vector to the goal g). ``pysocialforce`` applies 1.0, for the same
            reason as the coherence factor (the ``group_gaze_force`` factor 4.0 and its
            ``fov_phi`` belong to the variant its simulator does not use).
        backend: the implementation, ``"numpy"`` (the default, the reference: NumPy
            broadcasting over (human, neighbour) pairs) or ``"numba"`` (the same model as one
            compiled scalar loop per human, :mod:`socnav_envs.humans.social_force_jit`, B crowds
            per call in the native vector env; not bit-identical to NumPy, see
            ``docs/humans_social_force.md`` for the measured bound). ``numba`` is imported only
            when it is used.
    """

    relaxation_time_s: float = 0.5
    goal_threshold_m: float = 0.2
    stop_distance_m: float = 0.5
    agent_strength_mps2: float = 5.1
    interaction_lambda_s_per_m: float = 2.0
    interaction_gamma_m: float = 0.35
    interaction_n_per_m: float = 2.0
    interaction_n_prime_per_m: float = 3.0
    wrap_interaction_angle: bool = True
    obstacle_strength_mps2: float = 10.0
    obstacle_sigma_m: float = 0.2
    obstacle_threshold_m: float = 3.0
    obstacle_resolution_per_m: float = 10.0
    max_speed_multiplier: float = 1.3
    group_coherence_factor_per_s2: float = 1.0
    soften_coherence_by_distance: bool = True
    group_repulsion_factor_per_s2: float = 1.0
    group_repulsion_threshold_m: float = 0.55
    group_gaze_strength_mps2: float = 1.0
    backend: str = "numpy"

    def __post_init__(self) -> None:
        if self.backend not in SOCIAL_FORCE_BACKENDS:
            raise ConfigError(
                f"backend={self.backend!r} is not valid; allowed: "
                f"{', '.join(map(repr, SOCIAL_FORCE_BACKENDS))}"
            )
        strictly_positive = (
            "relaxation_time_s",
            "interaction_gamma_m",
            "obstacle_sigma_m",
            "obstacle_resolution_per_m",
        )
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "backend":
                continue
            if f.name in ("wrap_interaction_angle", "soften_coherence_by_distance"):
                if not isinstance(value, bool):
                    raise ConfigError(f"{f.name}={value!r} must be True or False")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{f.name}={value!r} must be a finite number")
            if (
                not math.isfinite(value)
                or value < 0
                or (value == 0 and f.name in strictly_positive)
            ):
                bound = "> 0" if f.name in strictly_positive else ">= 0"
                raise ConfigError(f"{f.name}={value!r} must be finite and {bound}")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> SocialForceConfig:
        """Build from a mapping (e.g. ``EnvConfig.social_force``), rejecting unknown keys."""
        return config_from_dict(cls, values)


def _norm(vectors: np.ndarray) -> np.ndarray:
    """Lengths of 2-D vectors (..., 2): ``np.linalg.norm(vectors, axis=-1)`` bit for bit (its
    ``sqrt(add.reduce(x * x))``, whose two-term sum is ``x² + y²``) without its axis-reduction
    overhead, which dominates on the batched (world, human, neighbour) arrays."""
    x, y = vectors[..., 0], vectors[..., 1]
    return np.sqrt(x * x + y * y)


def _same(x: np.ndarray) -> np.ndarray:
    return x


def _normalize(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors and norms along the last axis; zero vectors map to zero (never NaN)."""
    norms = _norm(vectors)
    safe = np.where(norms > 0.0, norms, 1.0)[..., None]
    return np.where(norms[..., None] > 0.0, vectors / safe, 0.0), norms


def _left_normal(vectors: np.ndarray) -> np.ndarray:
    """Each 2-D vector rotated by +90 degrees."""
    return np.stack([-vectors[..., 1], vectors[..., 0]], axis=-1)


def _num_visible(state: CrowdState) -> int:
    """``len(state.visible_agents()[2])`` without building the arrays."""
    return int(state.robot_visible) + len(state.extra_agents_radii)


def _same_obstacles(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def obstacle_points(obstacles: tuple[np.ndarray, ...], resolution_per_m: float) -> np.ndarray:
    """Points sampled along the edges of the obstacles, shape (p, 2).

    A (2, 2) obstacle is one segment; a (k, 2) obstacle with k > 2 is a closed polygon (k edges);
    a (1, 2) obstacle is a single point. Each edge is sampled like ``pysocialforce.scene.EnvState``
    samples a line: ``int(length * resolution_per_m)`` evenly spaced points including both ends,
    but at least 2, where pysocialforce gives edges shorter than ``2 / resolution_per_m`` one
    point or none.
    """
    points = [np.zeros((0, 2))]
    for obstacle in obstacles:
        vertices = np.asarray(obstacle, dtype=np.float64).reshape(-1, 2)
        if len(vertices) == 1:
            points.append(vertices)
            continue
        ends = np.roll(vertices, -1, axis=0)
        if len(vertices) == 2:  # a wall segment is not closed
            vertices, ends = vertices[:1], ends[:1]
        for start, end in zip(vertices, ends, strict=True):
            samples = max(2, int(np.linalg.norm(start - end) * resolution_per_m))
            xs = np.linspace(start[0], end[0], samples)
            ys = np.linspace(start[1], end[1], samples)
            points.append(np.stack([xs, ys], axis=-1))
    return np.concatenate(points, axis=0)


class SocialForcePolicy(HumanPolicy):
    """Humans driven by the social-force model, vectorised over humans.

    :meth:`velocities` adds up the goal, neighbour and obstacle accelerations at the state (and
    the group terms of :meth:`group_forces` when ``state.group_ids`` is not empty), takes one
    semi-implicit Euler step of length ``state.time_step_s`` from the current velocities
    (``v + dt * F``, exactly ``pysocialforce``'s ``PedState.step`` with ``step_width = dt``), caps
    the speed at ``max_speed_multiplier * v_pref`` and zeroes it within ``stop_distance_m`` of the
    goal. The world then integrates positions (``pysocialforce`` uses ``p += v * dt``).

    Args:
        config: model parameters; ``pysocialforce``'s defaults if omitted.
    """

    name = "social_force"

    def __init__(self, config: SocialForceConfig | None = None) -> None:
        config = SocialForceConfig() if config is None else config
        if not isinstance(config, SocialForceConfig):
            raise TypeError(f"config={config!r} must be a SocialForceConfig")
        #: (an equal config shared by the policies that have one: :meth:`batch` groups them by
        #: identity, without comparing their fields every step)
        self.config = _shared_config(config)
        self.indices = np.zeros(0, dtype=np.int64)

    def velocities(self, state: CrowdState) -> np.ndarray:
        if self.indices.size == 0:
            return np.zeros((0, 2))
        if self.config.backend == "numba":
            return _kernel_crowd(self, state)
        agent_pos, agent_vel, _ = state.visible_agents()
        return self._desired(
            state.positions,
            state.velocities,
            state.goals,
            state.v_pref,
            state.radii,
            agent_pos.reshape(-1, 2),
            agent_vel.reshape(-1, 2),
            state.obstacles,
            state.time_step_s,
            state.group_ids,
        )

    @staticmethod
    def can_batch(policies: Sequence[HumanPolicy], states: Sequence[CrowdState]) -> bool:
        """Whether :meth:`batch_velocities` takes these (one per crowd): social-force policies
        of one config driving the same humans of crowds of one shape, seeing as many agents,
        among the same obstacles, at one time step, all with groups or all without."""
        first, state = policies[0], states[0]
        if not isinstance(first, SocialForcePolicy) or first.indices.size == 0:
            return False
        n = state.num_humans
        everyone = first._own(n) is _same
        shape = (n, _num_visible(state))
        grouped = state.group_ids.size > 0
        return all(
            isinstance(p, SocialForcePolicy)
            and (p.config is first.config or p.config == first.config)
            and (
                (everyone and p._own(n) is _same)
                or (not everyone and np.array_equal(p.indices, first.indices))
            )
            and (s.num_humans, _num_visible(s)) == shape
            and s.time_step_s == state.time_step_s
            and (s.group_ids.size > 0) == grouped
            and (s.obstacles is state.obstacles or _same_obstacles(s.obstacles, state.obstacles))
            for p, s in zip(policies, states, strict=True)
        )

    @staticmethod
    def batch(policies: Sequence[SocialForcePolicy], states: Sequence[CrowdState]) -> list:
        """The desired velocities of many social-force policies, policy ``i`` on its own crowd
        ``states[i]``, as ``[p.velocities(s) for p, s in zip(policies, states)]`` gives them.

        ``"numba"`` policies of one config: one call of the compiled kernel for all their crowds
        (:func:`socnav_envs.humans.social_force_jit.batch_kernel`; any crowd sizes, mixed
        crowds included; bit for bit what each policy's :meth:`velocities` gives, which uses the
        same kernel). ``"numpy"`` policies that drive a whole crowd: one NumPy computation per
        group of crowds of one size that :meth:`can_batch` accepts (bit for bit, the same
        element-wise operations). Every other entry is ``None``: the caller calls
        :meth:`velocities`.
        """
        result: list = [None] * len(policies)
        groups: dict[tuple, list[int]] = {}
        by_config: dict[int, list[int]] = {}  # (a config object's group: hashed once a call)
        for i, (policy, state) in enumerate(zip(policies, states, strict=True)):
            n = state.num_humans
            if policy.indices.size == 0:
                continue
            cfg = policy.config
            if cfg.backend == "numba":
                members = by_config.get(id(cfg))
                if members is None:
                    members = by_config[id(cfg)] = groups.setdefault(("numba", cfg), [])
                members.append(i)
            elif len(policy.indices) == n:
                groups.setdefault(("numpy", n), []).append(i)
        for (backend, _), members in groups.items():
            if len(members) < 2:
                continue
            ps = [policies[i] for i in members]
            ss = [states[i] for i in members]
            if backend == "numba":
                rows = _kernel_batch(ps, ss)
            elif ps[0].can_batch(ps, ss):
                rows = list(np.asarray(SocialForcePolicy.batch_velocities(ps, ss), np.float64))
            else:
                continue
            for i, vel in zip(members, rows, strict=True):
                result[i] = vel
        return result

    @staticmethod
    def batch_velocities(
        policies: Sequence[SocialForcePolicy], states: Sequence[CrowdState]
    ) -> np.ndarray:
        """Desired velocities (G, m, 2) of G crowds at once, policy g on state g (see
        :meth:`can_batch`); row g equals ``policies[g].velocities(states[g])`` bit for bit (the
        same element-wise operations, over one more leading axis)."""
        agents = [s.visible_agents() for s in states]
        state = states[0]
        return policies[0]._desired(
            np.stack([s.positions for s in states]),
            np.stack([s.velocities for s in states]),
            np.stack([s.goals for s in states]),
            np.stack([s.v_pref for s in states]),
            np.stack([s.radii for s in states]),
            np.stack([a[0].reshape(-1, 2) for a in agents]),
            np.stack([a[1].reshape(-1, 2) for a in agents]),
            state.obstacles,
            state.time_step_s,
            np.stack([s.group_ids for s in states]) if state.group_ids.size else state.group_ids,
        )

    def _desired(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        goals: np.ndarray,
        v_pref: np.ndarray,
        radii: np.ndarray,
        agent_positions: np.ndarray,
        agent_velocities: np.ndarray,
        obstacles: tuple[np.ndarray, ...],
        time_step_s: float,
        group_ids: np.ndarray,
    ) -> np.ndarray:
        """The desired velocities (..., m, 2) of the driven humans; every array may carry
        leading batch axes (one crowd per index).

        Args:
            positions: (..., n, 2) every human's centre.
            velocities: (..., n, 2) every human's velocity.
            goals: (..., n, 2) every human's goal.
            v_pref: (..., n) every human's preferred speed.
            radii: (..., n) every human's radius.
            agent_positions: (..., a, 2) the visible agents' centres.
            agent_velocities: (..., a, 2) their velocities.
            obstacles: the static obstacles (shared).
            time_step_s: the step length.
            group_ids: (..., n) every human's group (-1: alone), or empty: no groups.
        """
        own = self._own(positions.shape[-2])
        own_positions = own(positions)
        own_velocities = own(velocities)
        own_v_pref = own(v_pref[..., None])[..., 0]

        direction, goal_dist = _normalize(own(goals) - own_positions)
        force = (
            self.goal_force(own_velocities, direction, goal_dist, own_v_pref)
            + self.neighbour_force(positions, velocities, agent_positions, agent_velocities)
            + self.obstacle_force(own_positions, own(radii[..., None])[..., 0], obstacles)
        )
        if group_ids.size:
            coherence, repulsion, gaze = self.group_forces(
                positions, own_positions, direction, goal_dist, group_ids
            )
            force = force + coherence + repulsion + gaze
        desired = own_velocities + time_step_s * force

        max_speed = self.config.max_speed_multiplier * own_v_pref
        speed = _norm(desired)
        factor = np.minimum(1.0, max_speed / np.where(speed > 0.0, speed, 1.0))
        desired = desired * np.where(speed > 0.0, factor, 0.0)[..., None]
        desired[goal_dist < self.config.stop_distance_m] = 0.0
        return desired

    def _own(self, num_humans: int):
        """The rows of the driven humans, ``rows(x)`` for (..., n, k) arrays: ``x`` itself when
        the policy drives everyone in index order (no gather), else ``x[..., indices, :]``."""
        idx = self.indices
        cached = getattr(self, "_own_cache", None)
        if cached is None or cached[0] is not idx or cached[1] != num_humans:
            everyone = np.array_equal(idx, np.arange(num_humans))
            self._own_cache = cached = (idx, num_humans, everyone)
        if cached[2]:
            return _same
        return lambda x: x[..., idx, :]

    def goal_force(
        self,
        velocities: np.ndarray,
        direction: np.ndarray,
        goal_dist: np.ndarray,
        v_pref: np.ndarray,
    ) -> np.ndarray:
        """Relaxation towards ``v_pref * direction``, or braking within ``goal_threshold_m``
        (arrays (..., m, 2) and (..., m))."""
        far = (goal_dist > self.config.goal_threshold_m)[..., None]
        target = np.where(far, direction * v_pref[..., None], 0.0)
        return (target - velocities) / self.config.relaxation_time_s

    def neighbour_force(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        agent_positions: np.ndarray,
        agent_velocities: np.ndarray,
    ) -> np.ndarray:
        """Moussaïd et al.'s repulsion from every other human and every visible agent,
        (..., m, 2) for the driven humans, from every human's ``positions`` and ``velocities``
        (..., n, 2) and the visible agents' (..., a, 2).

        With ``e`` the unit vector from the other body to the driven human and ``t = unit(D)``
        for ``D = lambda * (v_other - v_self) + e`` (pysocialforce's signs), each pair adds
        ``exp(-d / B - (n' B theta)^2) t - sign(theta) exp(-d / B - (n B theta)^2) normal(t)``
        with ``B = gamma |D|`` and ``theta = angle(t) - angle(e)``; radii play no part.
        """
        cfg = self.config
        idx = self.indices
        own = self._own(positions.shape[-2])
        others_pos = np.concatenate([positions, agent_positions], axis=-2)
        others_vel = np.concatenate([velocities, agent_velocities], axis=-2)

        diff_direction, diff_length = _normalize(
            own(positions)[..., :, None, :] - others_pos[..., None, :, :]
        )
        vel_diff = others_vel[..., None, :, :] - own(velocities)[..., :, None, :]
        interaction = cfg.interaction_lambda_s_per_m * vel_diff + diff_direction
        interaction_direction, interaction_length = _normalize(interaction)

        theta = np.arctan2(interaction_direction[..., 1], interaction_direction[..., 0]) - (
            np.arctan2(diff_direction[..., 1], diff_direction[..., 0])
        )
        if cfg.wrap_interaction_angle:
            theta = np.pi - np.mod(np.pi - theta, 2.0 * np.pi)
        b = cfg.interaction_gamma_m * interaction_length
        decay = -1.0 * diff_length / np.maximum(b, MIN_INTERACTION_RANGE_M)
        along = np.exp(decay - np.square(cfg.interaction_n_prime_per_m * b * theta))
        sideways = -np.sign(theta) * np.exp(decay - np.square(cfg.interaction_n_per_m * b * theta))
        pair_force = along[..., None] * interaction_direction + sideways[..., None] * _left_normal(
            interaction_direction
        )
        pair_force[..., np.arange(len(idx)), idx, :] = 0.0  # no force on oneself
        if pair_force.ndim > 3:
            # Batched: the same sequential sum over the neighbours as np.sum over a non-last
            # axis, as adds of (..., m, 2) slices (np.sum's reduction overhead dominates here).
            total = pair_force[..., 0, :]
            for j in range(1, pair_force.shape[-2]):
                total = total + pair_force[..., j, :]
        else:
            total = np.sum(pair_force, axis=-2)
        return total * cfg.agent_strength_mps2

    def group_forces(
        self,
        positions: np.ndarray,
        own_positions: np.ndarray,
        direction: np.ndarray,
        goal_dist: np.ndarray,
        group_ids: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The coherence, repulsion and gaze accelerations (each (..., m, 2)) of the driven
        humans from their groups (``pysocialforce``'s ``GroupCoherenceForceAlt``,
        ``GroupRepulsiveForce`` and ``GroupGazeForceAlt``); zero for a human alone.

        Args:
            positions: (..., n, 2) every human's centre (members may be driven by any model).
            own_positions: (..., m, 2) the driven humans' centres.
            direction: (..., m, 2) their unit vectors to their goals (zero at the goal).
            goal_dist: (..., m) their distances to their goals.
            group_ids: (..., n) every human's group (-1: alone).

        For a driven human at p in a group G of size s with centre of mass c, and c' the
        centre of mass of the other members:

        * coherence ``k_c * (c - p) * (tanh(|c - p| - (s - 1) / 2) + 1) / 2``;
        * repulsion ``k_r * sum(p - p_j)`` over the members j != p with
          ``|p - p_j| <= group_repulsion_threshold_m``;
        * gaze ``k_g * ((c' - p) . e) / |g - p| * e`` with e the unit vector to the goal g
          (s >= 2; zero at the goal, where ``pysocialforce`` divides by zero).

        Member sums run over the humans in index order, one (..., m, 2) slice at a time, so a
        batch of crowds gives each crowd's own result bit for bit.
        """
        cfg = self.config
        n = positions.shape[-2]
        own = self._own(n)
        ids = group_ids.astype(np.int64, copy=False)
        own_ids = own(ids[..., None])[..., 0]  # (..., m)
        rows = np.arange(n) if own is _same else self.indices
        # same[..., i, j]: driven human i and human j are in one group (i's own row included).
        same = (own_ids[..., :, None] == ids[..., None, :]) & (own_ids >= 0)[..., :, None]
        others = same & (rows[:, None] != np.arange(n)[None, :])
        size = np.sum(same, axis=-1)  # (..., m) exact integer counts
        threshold = cfg.group_repulsion_threshold_m
        member_sum = np.zeros(own_positions.shape)
        others_sum = np.zeros(own_positions.shape)
        repulsion = np.zeros(own_positions.shape)
        for j in range(n):
            p_j = positions[..., j, :][..., None, :]  # (..., 1, 2)
            member_sum = member_sum + np.where(same[..., :, j, None], p_j, 0.0)
            others_sum = others_sum + np.where(others[..., :, j, None], p_j, 0.0)
            apart = own_positions - p_j
            near = others[..., :, j] & ~(_norm(apart) > threshold)
            repulsion = repulsion + np.where(near[..., None], apart, 0.0)

        grouped = size >= 1
        com = member_sum / np.where(grouped, size, 1)[..., None]
        to_com = np.where(grouped[..., None], com - own_positions, 0.0)
        distance = _norm(to_com) if cfg.soften_coherence_by_distance else 0.0
        soft = (np.tanh(distance - (size - 1) / 2) + 1) / 2
        coherence = to_com * soft[..., None] * cfg.group_coherence_factor_per_s2

        pair = size >= 2
        others_com = others_sum / np.where(pair, size - 1, 1)[..., None]
        com_direction, com_dist = _normalize(
            np.where(pair[..., None], others_com - own_positions, 0.0)
        )
        cosine = (
            direction[..., 0] * com_direction[..., 0] + direction[..., 1] * com_direction[..., 1]
        )
        moving = pair & (goal_dist > 0.0)
        amount = np.where(moving, com_dist * cosine / np.where(moving, goal_dist, 1.0), 0.0)
        gaze = amount[..., None] * direction * cfg.group_gaze_strength_mps2
        return coherence, repulsion * cfg.group_repulsion_factor_per_s2, gaze

    def obstacle_force(
        self, positions: np.ndarray, radii: np.ndarray, obstacles: tuple[np.ndarray, ...]
    ) -> np.ndarray:
        """Exponential repulsion summed over the points sampled along the obstacle edges,
        (..., m, 2) for ``positions`` (..., m, 2) and ``radii`` (..., m)."""
        cfg = self.config
        points = obstacle_points(obstacles, cfg.obstacle_resolution_per_m)
        if len(points) == 0:
            return np.zeros_like(positions)
        directions, dist = _normalize(positions[..., :, None, :] - points)
        dist = dist - radii[..., None]
        near = dist < cfg.obstacle_threshold_m + radii[..., None]
        weight = np.where(near, np.exp(-dist / cfg.obstacle_sigma_m), 0.0)
        return np.sum(directions * weight[..., None], axis=-2) * cfg.obstacle_strength_mps2


# ----------------------------------------------------------------- the numba backend

_NO_IDS = np.zeros(0, dtype=np.int64)


def kernel_params(config: SocialForceConfig) -> np.ndarray:
    """The compiled kernel's (19,) float64 parameter vector of a config
    (``social_force_jit.PARAM_FIELDS``: the flags as 1.0 / 0.0, then
    :data:`MIN_INTERACTION_RANGE_M`). Imports the kernel module (and numba): only the numba
    backend calls it."""
    from socnav_envs.humans import social_force_jit  # imports numba

    # Every field but the last (the floor, not a config field).
    values = [float(getattr(config, name)) for name in social_force_jit.PARAM_FIELDS[:-1]]
    return np.array([*values, MIN_INTERACTION_RANGE_M], dtype=np.float64)


def _points(policy, obstacles: tuple) -> np.ndarray:
    """The policy's obstacle points, computed once per obstacle set (kept on the policy)."""
    cached = getattr(policy, "_jit_points", None)
    if cached is None or cached[0] is not obstacles:
        points = obstacle_points(obstacles, policy.config.obstacle_resolution_per_m)
        cached = policy._jit_points = (obstacles, np.ascontiguousarray(points, np.float64))
    return cached[1]


def _f64(name: str, value, shape: tuple) -> np.ndarray:
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != len(shape) or any(s is not None and s != d for s, d in
                                        zip(shape, array.shape)):  # fmt: skip
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    return array


def kernel_velocities(
    config: SocialForceConfig,
    positions,
    velocities,
    goals,
    v_pref,
    radii,
    targets,
    agent_positions=None,
    agent_velocities=None,
    points=None,
    time_step_s: float = 0.25,
    group_ids=None,
) -> np.ndarray:
    """The desired velocities of the humans ``targets`` of one crowd by the compiled kernel
    (the ``"numba"`` backend's checked entry; ``config.backend`` is not read).

    Args:
        config: the model's parameters.
        positions: (n, 2) every human's centre.
        velocities: (n, 2) every human's velocity.
        goals: (n, 2) every human's goal (or way point).
        v_pref: (n,) every human's preferred speed.
        radii: (n,) every human's radius.
        targets: (k,) the driven humans (indices into the crowd).
        agent_positions: (a, 2) the visible agents' centres (default none).
        agent_velocities: (a, 2) their velocities.
        points: (p, 2) the obstacle points (default none).
        time_step_s: the step (> 0).
        group_ids: (n,) int group of each human (-1: alone), or None: no group terms.

    Returns:
        (k, 2) float64 desired velocities.

    Raises:
        ValueError: an array of the wrong shape, a target out of range, a non-finite input or a
            time step that is not > 0.
    """
    pos = _f64("positions", positions, (None, 2))
    n = len(pos)
    vel, gl = _f64("velocities", velocities, (n, 2)), _f64("goals", goals, (n, 2))
    vp, rd = _f64("v_pref", v_pref, (n,)), _f64("radii", radii, (n,))
    ap = _f64("agent_positions", np.zeros((0, 2)) if agent_positions is None
              else agent_positions, (None, 2))  # fmt: skip
    av = _f64("agent_velocities", np.zeros((0, 2)) if agent_velocities is None
              else agent_velocities, (len(ap), 2))  # fmt: skip
    pts = _f64("points", np.zeros((0, 2)) if points is None else points, (None, 2))
    tg = np.asarray(targets)
    if tg.ndim != 1 or not (tg.size == 0 or np.issubdtype(tg.dtype, np.integer)):
        raise ValueError(f"targets must be a 1-D integer array, got {tg!r}")
    tg = tg.astype(np.int64)
    bad = tg[(tg < 0) | (tg >= n)]
    if bad.size:
        raise ValueError(f"targets {bad.tolist()} out of range for {n} humans")
    if not (isinstance(time_step_s, (int, float)) and math.isfinite(time_step_s)
            and time_step_s > 0):  # fmt: skip
        raise ValueError(f"time_step_s={time_step_s!r} must be finite and > 0")
    for name, array in (("positions", pos), ("velocities", vel), ("goals", gl),
                        ("v_pref", vp), ("radii", rd), ("agent_positions", ap),
                        ("agent_velocities", av), ("points", pts)):  # fmt: skip
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} must be finite (got NaN or inf)")
    grouped = group_ids is not None
    ids = _NO_IDS
    if grouped:
        ids = np.asarray(group_ids)
        if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"group_ids must be an integer array of shape ({n},), got {ids!r}")
        ids = ids.astype(np.int64)
    from socnav_envs.humans import social_force_jit  # imports numba

    out = np.empty((len(tg), 2))
    social_force_jit.crowd_kernel(pos, vel, gl, vp, rd, ids, grouped, ap, av, pts,
                                  float(time_step_s), tg, kernel_params(config), out)  # fmt: skip
    return out


def _kernel_crowd(policy: SocialForcePolicy, state: CrowdState) -> np.ndarray:
    """``policy.velocities(state)`` with the compiled kernel (the policy's one-crowd path)."""
    from socnav_envs.humans import social_force_jit  # imports numba

    agent_pos, agent_vel, _ = state.visible_agents()
    params = getattr(policy, "_jit_params", None)
    if params is None:
        params = policy._jit_params = kernel_params(policy.config)
    idx = np.asarray(policy.indices, dtype=np.int64)
    out = np.empty((len(idx), 2))
    grouped = state.group_ids.size > 0
    social_force_jit.crowd_kernel(
        state.positions, state.velocities, state.goals, state.v_pref, state.radii,
        state.group_ids.astype(np.int64, copy=False) if grouped else _NO_IDS, grouped,
        agent_pos.reshape(-1, 2), agent_vel.reshape(-1, 2), _points(policy, state.obstacles),
        float(state.time_step_s), idx, params, out,
    )  # fmt: skip
    return out


#: One instance per distinct config value (:func:`_shared_config`).
_CONFIGS: dict[SocialForceConfig, SocialForceConfig] = {}


def _shared_config(config: SocialForceConfig) -> SocialForceConfig:
    """The instance of this config's value that the policies share (equal in every field)."""
    if len(_CONFIGS) >= 64:  # (a sweep over many configs: start again)
        _CONFIGS.clear()
    return _CONFIGS.setdefault(config, config)


def _kernel_batch(
    policies: Sequence[SocialForcePolicy], states: Sequence[CrowdState]
) -> list[np.ndarray]:
    """``[p.velocities(s) for p, s in zip(policies, states)]`` bit for bit, for ``"numba"``
    social-force policies of one config (any crowd sizes, agents, obstacles, steps and groups)
    in one call of the compiled kernel."""
    from socnav_envs.humans import social_force_jit  # imports numba

    agent_pos, agent_vel, agent_count = stack_visible_agents(states)
    points = [_points(p, s.obstacles) for p, s in zip(policies, states)]
    idx = [p.indices for p in policies]
    counts = np.cumsum
    grouped = np.array([s.group_ids.size > 0 for s in states])
    sizes = [len(s.positions) for s in states]
    total = sum(sizes)
    if grouped.all():
        ids = np.concatenate([s.group_ids for s in states]).astype(np.int64, copy=False)
    elif not grouped.any():  # never read
        ids = np.full(total, -1, dtype=np.int64)
    else:
        ids = np.concatenate(
            [s.group_ids if g else np.full(s.num_humans, -1) for s, g in zip(states, grouped)]
        ).astype(np.int64, copy=False)
    out = social_force_jit.batch_kernel(
        np.concatenate([s.positions for s in states]),
        np.concatenate([s.velocities for s in states]),
        np.concatenate([s.goals for s in states]),
        np.concatenate([s.v_pref for s in states]),
        np.concatenate([s.radii for s in states]),
        ids,
        grouped,
        counts([0, *sizes], dtype=np.int64),
        agent_pos,
        agent_vel,
        counts([0, *agent_count], dtype=np.int64),
        np.concatenate(points),
        counts([0, *map(len, points)], dtype=np.int64),
        np.array([s.time_step_s for s in states], dtype=np.float64),
        np.concatenate(idx).astype(np.int64),
        counts([0, *map(len, idx)], dtype=np.int64),
        kernel_params(policies[0].config),
    )
    bounds = counts([0, *map(len, idx)]).tolist()
    return [out[t0:t1] for t0, t1 in zip(bounds[:-1], bounds[1:])]
