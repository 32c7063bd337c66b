"""Typed, frozen configuration for the simulator and the env family.

Every field carries its unit in its name. ``from_dict`` rejects unknown keys and invalid values
at construction time, naming the bad key or value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from socnav_envs.core.config_base import ConfigError, config_from_dict

if TYPE_CHECKING:  # their modules import socnav_envs.core.config_base; normalised lazily
    from socnav_envs.core.sensor import SensorConfig
    from socnav_envs.replay.config import ReplayConfig
    from socnav_envs.scenarios.groups import GroupConfig

KINEMATICS = ("holonomic", "unicycle")
ACTION_TYPES = ("discrete", "continuous")
OBSERVATION_TYPES = ("dict", "flat")
REWARD_TYPES = ("paper", "crowdnav")
#: How ORCA humans compute: "pyrvo" (RVO2's C++ through pyrvo, the reference) or "numba" (the
#: bit-identical compiled port, socnav_envs.humans.orca_kernel).
ORCA_BACKENDS = ("pyrvo", "numba")
#: Largest crowd (humans per episode). Every human is an observation slot and social force and
#: the contact checks are pairwise (N^2 per step): at 1000 humans a social-force step takes about
#: 0.35 s on one core, so bigger crowds are beyond what the env is for, and a typo such as
#: ``num_humans=10**9`` fails here with this message instead of in a MemoryError.
MAX_HUMANS = 1000


def _check_choice(name: str, value: Any, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise ConfigError(
            f"{name}={value!r} is not valid; allowed: {', '.join(map(repr, allowed))}"
        )


def _check_positive(name: str, value: Any, allow_zero: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name}={value!r} must be a finite number")
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name}={value!r} must be {bound}")


def config_values(config: Any, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The :class:`EnvConfig` field values an env was given: ``config=EnvConfig(...)``, a dict
    (keywords update it) or keywords alone; the values are not validated yet."""
    if isinstance(config, EnvConfig):
        if kwargs:
            raise ValueError("pass either config=EnvConfig(...) or keyword arguments, not both")
        return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    if isinstance(config, Mapping):
        return {**config, **kwargs}
    if config is None:
        return dict(kwargs)
    raise ValueError(f"config={config!r} must be an EnvConfig, a dict or None")


@dataclass(frozen=True)
class OrcaConfig:
    """ORCA (RVO2) parameters for human agents; defaults as CrowdNav.

    ``backend`` picks the implementation of the human ORCA policy: ``"numba"`` (default: RVO2's
    agent update ported to Numba, bit-identical to the shipped ``pyrvo``, every world of a
    native vector env in one compiled call; compiled on first use and cached on disk) or
    ``"pyrvo"`` (the reference: RVO2's C++ simulator through ``pyrvo``, one per episode; no
    compile, no ``numba`` import). Both give the same episodes byte for byte. It does not change
    the ORCA robot baseline, which always uses ``pyrvo``.
    """

    neighbor_dist_m: float = 10.0
    max_neighbors: int = 10
    time_horizon_s: float = 5.0
    time_horizon_obst_s: float = 5.0
    safety_space_m: float = 0.0
    backend: str = "numba"

    def __post_init__(self) -> None:
        _check_positive("neighbor_dist_m", self.neighbor_dist_m)
        if isinstance(self.max_neighbors, bool) or not isinstance(self.max_neighbors, int):
            raise ConfigError(f"max_neighbors={self.max_neighbors!r} must be an int")
        if self.max_neighbors < 1:
            raise ConfigError(f"max_neighbors={self.max_neighbors!r} must be >= 1")
        _check_positive("time_horizon_s", self.time_horizon_s)
        _check_positive("time_horizon_obst_s", self.time_horizon_obst_s)
        _check_positive("safety_space_m", self.safety_space_m, allow_zero=True)
        _check_choice("backend", self.backend, ORCA_BACKENDS)


@dataclass(frozen=True)
class WorldConfig:
    """Physical parameters of the simulated world.

    Attributes:
        time_step_s: control step Δt.
        robot_radius_m, robot_v_pref_mps: the robot disc.
        human_radius_m, human_v_pref_mps: every human disc.
        kinematics: ``"holonomic"`` (paper) or ``"unicycle"``.
        max_substep_travel_m: on steps where a robot may touch something, pymunk sub-steps so
            that the pair closes by at most this per sub-step (bounds the contact overlap).
        human_substep_travel_m: the same bound for human-human contacts.
        contact_margin_m: a step is integrated with sub-stepped physics when any pair of bodies
            could come closer than this edge-to-edge during it; otherwise motion is free flight.
        unicycle_max_rotation_rad: largest heading change per step for the unicycle robot.
    """

    time_step_s: float = 0.25
    robot_radius_m: float = 0.3
    robot_v_pref_mps: float = 1.0
    human_radius_m: float = 0.3
    human_v_pref_mps: float = 1.0
    kinematics: str = "holonomic"
    max_substep_travel_m: float = 0.01
    human_substep_travel_m: float = 0.05
    contact_margin_m: float = 0.001
    unicycle_max_rotation_rad: float = math.pi / 4

    def __post_init__(self) -> None:
        for name in (
            "time_step_s",
            "robot_radius_m",
            "robot_v_pref_mps",
            "human_radius_m",
            "human_v_pref_mps",
            "max_substep_travel_m",
            "human_substep_travel_m",
            "contact_margin_m",
            "unicycle_max_rotation_rad",
        ):
            _check_positive(name, getattr(self, name))
        _check_choice("kinematics", self.kinematics, KINEMATICS)


@dataclass(frozen=True, repr=False)
class ContextPhase:
    """A change of the crowd's behaviour during an episode (a context shift).

    The phase starts when the robot heads for route goal ``from_goal`` (0: from the start; k:
    right after goal k − 1 is reached) and lasts until the next phase. Each field it sets
    overrides the env's own value from then on; ``None`` keeps what was in force. Phases are
    cumulative: a later phase changes only the fields it sets.

    Attributes:
        from_goal: index of the route goal from which the phase holds (>= 0).
        human_policy: every human switches to this model (a registry name, e.g. ``"orca"``,
            ``"social_force"``, ``"linear"``, ``"static"``); ``None``: no change.
        human_v_pref_mps: every human's preferred walking speed from then on (> 0).
        robot_visible: whether humans perceive and avoid the robot from then on.
    """

    from_goal: int
    human_policy: str | None = None
    human_v_pref_mps: float | None = None
    robot_visible: bool | None = None

    def __repr__(self) -> str:
        fields = [f"from_goal={self.from_goal!r}"] + [
            f"{f.name}={getattr(self, f.name)!r}"
            for f in dataclasses.fields(self)[1:]
            if getattr(self, f.name) is not None
        ]
        return f"ContextPhase({', '.join(fields)})"

    def __post_init__(self) -> None:
        if isinstance(self.from_goal, bool) or not isinstance(self.from_goal, int):
            raise ConfigError(f"from_goal={self.from_goal!r} must be an int")
        if self.from_goal < 0:
            raise ConfigError(f"from_goal={self.from_goal!r} must be >= 0")
        if self.human_policy is not None and not isinstance(self.human_policy, str):
            raise ConfigError(f"human_policy={self.human_policy!r} must be a name or None")
        if self.human_v_pref_mps is not None:
            _check_positive("human_v_pref_mps", self.human_v_pref_mps)
        if self.robot_visible is not None and not isinstance(self.robot_visible, bool):
            raise ConfigError(f"robot_visible={self.robot_visible!r} must be True, False or None")
        if (
            self.human_policy is None
            and self.human_v_pref_mps is None
            and self.robot_visible is None
        ):
            raise ConfigError(
                f"context phase from goal {self.from_goal} changes nothing: set human_policy, "
                "human_v_pref_mps or robot_visible"
            )


def _context_phases(value: Any) -> tuple[ContextPhase, ...]:
    """``context_shift`` as a tuple of :class:`ContextPhase` (from phases or dicts), checked."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise ConfigError(
            f"context_shift={value!r} must be a sequence of ContextPhase or of dicts with keys "
            "from_goal, human_policy, human_v_pref_mps, robot_visible"
        )
    phases = []
    for item in value:
        if isinstance(item, Mapping):
            item = config_from_dict(ContextPhase, item)
        if not isinstance(item, ContextPhase):
            raise ConfigError(f"context_shift entry {item!r} must be a ContextPhase or a dict")
        phases.append(item)
    starts = [p.from_goal for p in phases]
    if starts != sorted(set(starts)):
        raise ConfigError(
            f"context_shift phases must start at strictly increasing goals, got from_goal={starts}"
        )
    return tuple(phases)


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of a :class:`~socnav_envs.envs.socnav_env.SocNavEnv`.

    Attributes:
        scenario: registry name of the scenario (see ``socnav_envs.scenarios.SCENARIOS``).
        num_humans: a fixed count, or an inclusive ``(low, high)`` range sampled per episode.
        human_policy: a registry name (``"orca"``, ``"social_force"``, ``"linear"``,
            ``"static"``), a mapping ``{name: fraction}`` for a mixture (fractions sum to 1), or
            a sequence of names, one per human (requires a fixed ``num_humans``).
        robot_visible: whether humans perceive and avoid the robot.
        humans_return: humans that reach their goal walk back to their start.
        observation: ``"dict"`` or ``"flat"`` (a Box for SB3 ``MlpPolicy``).
        action_type: ``"discrete"`` (80 holonomic / 81 unicycle actions) or ``"continuous"``.
        reward: ``"paper"`` (SOCSARL-OL) or ``"crowdnav"`` (original SARL).
        progress_reward: coefficient k of an optional shaping term, reported as
            ``info["rewards"]["progress"]``: k · (d_goal before − d_goal after) per step, with the
            distances to the goal the agent heads for at the start of the step. 0 (default)
            leaves the reward exactly the paper's / CrowdNav's; model-free learners (PPO) find
            the sparse goal reward much faster with k ≈ 1. The difference is undiscounted, so
            with γ < 1 it can change the optimal policy (docs/envs.md, "Rewards and metrics").
        discomfort_dist_m: comfortable distance d_c.
        time_limit_per_goal_s: episode time limit per robot goal.
        circle_radius_m: radius of the circle-crossing crowd.
        square_width_m: side of the square-crossing crowd.
        start_noise_m: full width w of the uniform noise added to x and to y of each
            circle-crossing start, each drawn from [−w/2, w/2) (default 1.0: ±0.5 m, CrowdNav's
            ``(rand − 0.5) · v_pref``).
        route: robot route of the multi-goal scenario, ``"center"`` (40 m) or ``"circle"`` (68 m).
        crowd: human crowd of the multi-goal scenario, ``"circle"`` or ``"square"``.
        obstacles: static polygons/segments, each a sequence of (x, y) vertices (2 = a wall).
        context_shift: :class:`ContextPhase` entries (or dicts of their fields): the crowd
            changes model, walking speed or awareness of the robot when the robot reaches given
            route goals. Empty (default): one context for the whole episode.
        world: :class:`WorldConfig` (or a dict of its fields).
        orca: :class:`OrcaConfig` (or a dict of its fields).
        social_force: a dict of ``SocialForceConfig`` fields.
        sensor: the robot's sensor, a :class:`~socnav_envs.core.sensor.SensorConfig` or a dict
            of its fields (range, field of view, occlusion, noise, drop-out); ``None``
            (default): every human is observed exactly.
        replay: the ``"replay"`` scenario's recording, window and reactive option, a
            :class:`~socnav_envs.replay.config.ReplayConfig` or a dict of its fields; ``None``
            (default): its defaults (other scenarios ignore it).
        counterfactual_metrics: also report ``human_delay_s`` and ``human_extra_path_m`` in
            the episode metrics: the episode re-simulated from the same seed without the robot
            (≈ 1.8× an episode's CPU time; ``None`` in the metrics when off, the default).
        groups: the crowd walks partly in groups, a
            :class:`~socnav_envs.scenarios.groups.GroupConfig` or a dict of its fields (sizes,
            fraction, member spacing); needs social-force (or linear / static) humans.
            ``None`` (default): everyone walks alone.
    """

    scenario: str = "circle_crossing"
    num_humans: int | tuple[int, int] = 5
    human_policy: str | Mapping[str, float] | tuple[str, ...] = "orca"
    robot_visible: bool = True
    humans_return: bool = True
    observation: str = "dict"
    action_type: str = "discrete"
    reward: str = "paper"
    progress_reward: float = 0.0
    discomfort_dist_m: float = 0.2
    time_limit_per_goal_s: float = 25.0
    circle_radius_m: float = 4.0
    square_width_m: float = 10.0
    start_noise_m: float = 1.0
    route: str = "center"
    crowd: str = "circle"
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()
    context_shift: tuple[ContextPhase, ...] = ()
    world: WorldConfig = field(default_factory=WorldConfig)
    orca: OrcaConfig = field(default_factory=OrcaConfig)
    social_force: Mapping[str, Any] = field(default_factory=dict)
    sensor: SensorConfig | None = None
    replay: ReplayConfig | None = None
    counterfactual_metrics: bool = False
    groups: GroupConfig | None = None

    def __post_init__(self) -> None:
        from socnav_envs.core.sensor import sensor_config

        object.__setattr__(self, "sensor", sensor_config(self.sensor))
        from socnav_envs.replay.config import replay_config

        object.__setattr__(self, "replay", replay_config(self.replay))
        # Normalise nested configs given as dicts (the gymnasium.make kwargs path).
        if isinstance(self.world, Mapping):
            object.__setattr__(self, "world", config_from_dict(WorldConfig, self.world))
        if isinstance(self.orca, Mapping):
            object.__setattr__(self, "orca", config_from_dict(OrcaConfig, self.orca))
        if not isinstance(self.world, WorldConfig):
            raise ConfigError(f"world={self.world!r} must be a WorldConfig or a dict")
        if not isinstance(self.orca, OrcaConfig):
            raise ConfigError(f"orca={self.orca!r} must be an OrcaConfig or a dict")
        if not isinstance(self.social_force, Mapping):
            raise ConfigError(f"social_force={self.social_force!r} must be a dict")
        object.__setattr__(self, "social_force", dict(self.social_force))
        low, high = self.num_humans_range
        if not isinstance(self.num_humans, int):  # numpy integers are ints
            n = self.num_humans
            n = int(n) if isinstance(n, numbers.Integral) else type(n)(int(v) for v in n)
            object.__setattr__(self, "num_humans", n)
        if low < 0 or high < low:
            raise ConfigError(
                f"num_humans={self.num_humans!r}: need 0 <= low <= high (an int or (low, high))"
            )
        if high > MAX_HUMANS:
            raise ConfigError(
                f"num_humans={self.num_humans!r} exceeds {MAX_HUMANS}, the largest crowd "
                "(every human is an observation slot and the crowd's forces are pairwise, N^2 "
                "per step; see MAX_HUMANS)"
            )
        if isinstance(self.human_policy, (list, tuple)):
            object.__setattr__(self, "human_policy", tuple(self.human_policy))
            if low != high or len(self.human_policy) != high:
                raise ConfigError(
                    f"human_policy lists {len(self.human_policy)} names; a per-human list needs a "
                    f"fixed num_humans of the same length (got num_humans={self.num_humans!r})"
                )
        elif isinstance(self.human_policy, Mapping):
            total = sum(self.human_policy.values())
            if any(not (0 <= f <= 1) for f in self.human_policy.values()) or abs(total - 1) > 1e-9:
                raise ConfigError(
                    f"human_policy mixture {dict(self.human_policy)!r}: fractions must be in "
                    f"[0, 1] and sum to 1 (sum is {total})"
                )
        elif not isinstance(self.human_policy, str):
            raise ConfigError(
                f"human_policy={self.human_policy!r} must be a name, a {{name: fraction}} dict "
                "or a list of names"
            )
        _check_choice("observation", self.observation, OBSERVATION_TYPES)
        _check_choice("action_type", self.action_type, ACTION_TYPES)
        _check_choice("reward", self.reward, REWARD_TYPES)
        _check_choice("route", self.route, ("center", "circle"))
        _check_choice("crowd", self.crowd, ("circle", "square"))
        for name in ("discomfort_dist_m", "time_limit_per_goal_s", "circle_radius_m"):
            _check_positive(name, getattr(self, name))
        _check_positive("square_width_m", self.square_width_m)
        _check_positive("start_noise_m", self.start_noise_m, allow_zero=True)
        _check_positive("progress_reward", self.progress_reward, allow_zero=True)
        for flag in ("robot_visible", "humans_return", "counterfactual_metrics"):
            if not isinstance(getattr(self, flag), bool):
                raise ConfigError(f"{flag}={getattr(self, flag)!r} must be True or False")
        obstacles = []
        for i, poly in enumerate(self.obstacles):
            verts = tuple((float(x), float(y)) for x, y in poly)
            if len(verts) < 2 or not all(math.isfinite(c) for v in verts for c in v):
                raise ConfigError(f"obstacles[{i}]={poly!r} must have >= 2 finite (x, y) vertices")
            obstacles.append(verts)
        object.__setattr__(self, "obstacles", tuple(obstacles))
        object.__setattr__(self, "context_shift", _context_phases(self.context_shift))
        from socnav_envs.scenarios.groups import check_groups, group_config

        object.__setattr__(self, "groups", group_config(self.groups))
        check_groups(self)

    @functools.cached_property
    def num_humans_range(self) -> tuple[int, int]:
        """Inclusive (low, high) number of humans (computed once: every reset asks)."""
        n = self.num_humans
        if isinstance(n, bool):
            raise ConfigError(f"num_humans={n!r} must be an int or a (low, high) pair")
        if isinstance(n, numbers.Integral):  # int or a numpy integer (not numpy's bool)
            return int(n), int(n)
        if (
            isinstance(n, (list, tuple))
            and len(n) == 2
            and all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in n)
        ):
            return int(n[0]), int(n[1])
        raise ConfigError(f"num_humans={n!r} must be an int or a (low, high) pair of ints")

    @property
    def max_humans(self) -> int:
        return self.num_humans_range[1]

    def context_at(self, goal_index: int) -> tuple[str | None, float, bool]:
        """The crowd's context while the robot heads for goal ``goal_index``:
        ``(human_policy or None = the configured assignment, human v_pref (m/s), robot_visible)``
        after every :attr:`context_shift` phase that has started."""
        policy, v_pref, visible = None, self.world.human_v_pref_mps, self.robot_visible
        for phase in self.context_shift:
            if phase.from_goal > goal_index:
                break
            policy = phase.human_policy if phase.human_policy is not None else policy
            v_pref = phase.human_v_pref_mps if phase.human_v_pref_mps is not None else v_pref
            visible = phase.robot_visible if phase.robot_visible is not None else visible
        return policy, v_pref, visible

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> EnvConfig:
        return config_from_dict(cls, values)
