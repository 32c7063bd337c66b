"""The episode core: one episode of R ≥ 1 tracked agents crossing a crowd.

:class:`Episode` owns everything an episode is made of — the scenario and the agents' routes,
the :class:`~socnav_envs.core.world.World`, the crowd (its starts and goals, human policies,
context phases and walk-back), each tracked agent's :class:`~socnav_envs.core.progress.
RouteProgress`, the episode clock and the render trail. Its step is split in two:

* :meth:`Episode.simulate` computes the :class:`Transition` of one or more candidate velocity
  commands from the current state without changing anything (the envs' ``step`` and ``peek``,
  and anything that wants to look ahead);
* :meth:`Episode.commit` applies one of them.

The envs are faces of it: :class:`~socnav_envs.envs.socnav_env.SocNavEnv` is the R = 1 face
(one robot, candidate batches for ``peek``), :class:`~socnav_envs.envs.parallel.MultiRobotEnv`
the R = k face (robots and learnable humans as agents); each adds only its spaces, its
observations and its info. Tracked agents are the world's first bodies: robots ``0..R-1``,
then learnable humans ``R..R+L-1``; the crowd is every human (learnable ones first), of whom the
scripted ones (``L..``) are driven by human policies.

Nothing here imports gymnasium, pettingzoo, pygame or torch.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from socnav_envs.core.checks import all_finite
from socnav_envs.core.config import EnvConfig
from socnav_envs.core.kinematics import RobotKinematics
from socnav_envs.core.progress import AgentStep, RouteProgress
from socnav_envs.core.social_metrics import Counterfactual, CrowdRecord, agent_crowd_metrics
from socnav_envs.core.world import StepOutcome, World
from socnav_envs.core.worlds import simulate_worlds
from socnav_envs.humans import (
    HUMAN_POLICIES,
    CrowdArrays,
    CrowdState,
    HumanPolicy,
    assign_policies,
    check_policy_name,
)
from socnav_envs.scenarios import Scenario, make_scenario, static_obstacles
from socnav_envs.scenarios.groups import sample_grouped_humans

#: Body positions kept for the renderer's motion trails (the last this many steps).
TRAIL_LENGTH = 12
#: Policy name of learnable humans (the renderer's colour for them).
LEARNED = "learned"
_NO_XY = np.zeros((0, 2))
_NO_XY.flags.writeable = False
_NO_RADII = np.zeros(0)
_NO_RADII.flags.writeable = False
_NO_IDS = np.zeros(0, dtype=np.int64)
_NO_IDS.flags.writeable = False


class Transition(NamedTuple):
    """Everything one control step changes, computed without touching the episode.

    Attributes:
        outcome: the world's integration of the step.
        human_starts, human_goals: (n, 2) crowd starts and goals after the step (walk-back).
        agents: one :class:`AgentStep` per tracked agent, ``None`` for an agent that has left.
        time_s: episode time at the end of the step.
        human_present: (n,) bool, which humans are in the scene after the step (``None``:
            unchanged, the episode's ``human_present``; a replayed crowd's entries and exits).
    """

    outcome: StepOutcome
    human_starts: np.ndarray
    human_goals: np.ndarray
    agents: tuple[AgentStep | None, ...]
    time_s: float
    human_present: np.ndarray | None = None


# ---------------------------------------------------------------------------------- crowd
def sample_num_humans(cfg: EnvConfig, rng: np.random.Generator, options: dict | None) -> int:
    """This episode's crowd size: drawn from ``cfg.num_humans`` (inclusive range), or
    ``options["num_humans"]`` when given (it must lie in the range)."""
    low, high = cfg.num_humans_range
    num_humans = int(rng.integers(low, high + 1)) if high > low else low
    if options and "num_humans" in options:
        num_humans = int(options["num_humans"])
        if not low <= num_humans <= high:
            raise ValueError(
                f"options['num_humans']={num_humans} is outside num_humans={cfg.num_humans}"
            )
    return num_humans


def build_policies(
    cfg: EnvConfig,
    names: Sequence[str],
    state: CrowdState,
    rng: np.random.Generator,
    offset: int = 0,
) -> list[HumanPolicy]:
    """One policy per distinct name (first-seen order), reset on the humans it drives.

    ``names[i]`` drives crowd human ``offset + i`` (humans before ``offset`` are driven by
    someone else, e.g. learnable humans).
    """
    policies = []
    distinct = dict.fromkeys(names)
    for name in distinct:
        if len(distinct) == 1:  # (one model drives everyone: the same int64 indices)
            idx = np.arange(offset, offset + len(names))
        else:
            idx = np.array([offset + i for i, n in enumerate(names) if n == name])
        policy = HUMAN_POLICIES[name](cfg)
        policy.reset(state, idx, rng)
        policies.append(policy)
    return policies


def desired_velocities(
    policies: Sequence[HumanPolicy],
    state: CrowdState | Callable[[], CrowdState],
    crowd: CrowdArrays | None = None,
    found: dict[int, tuple[np.ndarray, bool]] | None = None,
) -> np.ndarray:
    """Desired velocities (n, 2) of the crowd; rows no policy drives stay zero.

    Args:
        policies: the crowd's policies.
        state: the :class:`~socnav_envs.humans.CrowdState`, or (with ``crowd``) a function
            that builds it (called once, only if a policy needs the state).
        crowd: the same crowd as the world's arrays: each policy is offered them first
            (:meth:`~socnav_envs.humans.HumanPolicy.checked_crowd_velocities`; ORCA's
            ``numba`` backend computes from them, no state built).
        found: ``{policy slot: (rows, finite)}`` already computed (a batch over episodes).

    Raises:
        FloatingPointError: a policy returned a non-finite velocity.
    """
    n = crowd.num_humans if crowd is not None else state.num_humans
    whole = len(policies) == 1 and len(policies[0].indices) == n  # one model drives everyone
    vel = None if whole else np.zeros((n, 2))
    finite = True
    for k, policy in enumerate(policies):
        rows = found.get(k) if found else None
        if rows is None and crowd is not None:
            rows = policy.checked_crowd_velocities(crowd)
        if rows is None:
            if not isinstance(state, CrowdState):
                state = state()
            rows = policy.checked_velocities(state)
        got, ok = rows
        finite = finite and ok
        if whole:
            vel = got
        else:
            vel[policy.indices] = got
    if not finite:
        raise FloatingPointError("a human policy returned a non-finite velocity")
    return vel


def walk_back(
    enabled: bool,
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    radii: np.ndarray,
    compiled: bool = False,
    scratch: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Humans within one radius of their goal swap start and goal (when ``enabled``).

    Returns the input arrays themselves when nobody turns, new arrays otherwise.
    ``compiled``: the arrival test and the swap in compiled calls
    (:func:`socnav_envs.core.walk_back_jit.arrived` and ``swap``, imports numba) instead of
    :func:`arrived_humans`' and :func:`turn_back`'s NumPy calls; the same mask and arrays bit
    for bit (tested). ``scratch``: an (n,) bool array the compiled test may write its mask into
    (the caller's buffer, read by nothing else; default a new one).
    """
    if not enabled or len(positions) == 0:
        return starts, goals
    if compiled:
        jit = _WALK_JIT[0] or _load_walk_jit()
        arrived = np.empty(len(positions), dtype=bool) if scratch is None else scratch
        if not jit.arrived(positions, goals, radii, arrived):
            return starts, goals
        return _swapped(arrived, starts, goals, compiled)
    return turn_back(arrived_humans(positions, goals, radii), starts, goals)


def _swapped(
    arrived: np.ndarray, starts: np.ndarray, goals: np.ndarray, compiled: bool
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`turn_back` of a crowd where someone arrived: compiled, the swap of
    :mod:`~socnav_envs.core.walk_back_jit` on copies (the same arrays bit for bit)."""
    if not compiled:
        return turn_back(arrived, starts, goals)
    new_starts, new_goals = starts.copy(), goals.copy()
    (_WALK_JIT[0] or _load_walk_jit()).swap(arrived, new_starts, new_goals)
    return new_starts, new_goals


#: :mod:`socnav_envs.core.walk_back_jit` once a compiled walk-back has imported it (numba).
_WALK_JIT: list = [None]


def _load_walk_jit():
    from socnav_envs.core import walk_back_jit  # imports numba

    _WALK_JIT[0] = walk_back_jit
    return walk_back_jit


def arrived_humans(positions: np.ndarray, goals: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Which humans are within one radius of their goal: (..., n) bool for positions and goals
    (..., n, 2) and radii (..., n), element by element (the same bytes for a crowd alone or
    within a stack of crowds)."""
    d = positions - goals
    return np.hypot(d[..., 0], d[..., 1]) < radii


def turn_back(
    arrived: np.ndarray, starts: np.ndarray, goals: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The walk-back of the ``arrived`` humans ((n,) bool): start and goal swapped (new arrays),
    or the inputs themselves when nobody arrived."""
    if not np.count_nonzero(arrived):  # (a third of ``arrived.any()``'s cost on a small mask)
        return starts, goals
    new_starts, new_goals = starts.copy(), goals.copy()
    new_starts[arrived], new_goals[arrived] = goals[arrived], starts[arrived]
    return new_starts, new_goals


# ---------------------------------------------------------------------------------- episode
class Episode:
    """One episode of ``num_robots`` robots (and up to ``max_learnable`` learnable humans).

    Construction validates everything an episode will need (scenario, every human policy's
    config, the context phases) so that a bad config fails at once, not at the first reset.

    Args:
        config: the env config.
        num_robots: robots R ≥ 1, each on the scenario's route rotated by 2πk/R.
        max_learnable: learnable humans per episode at most (0: none).

    Attributes (after :meth:`reset`): ``world``, ``progress`` (one
    :class:`~socnav_envs.core.progress.RouteProgress` per tracked agent), ``human_starts``,
    ``human_goals``, ``human_group_ids``, ``human_present``, ``human_policy_names``,
    ``robot_visible``, ``context_phase``,
    ``replay`` (the replayed crowd of a replay scenario, else ``None``),
    ``num_learnable``, ``num_humans``, ``time_s``, ``steps``, ``trail``, ``record`` (the
    bodies' states after each step, for the metrics), ``context_switches``.
    """

    #: True in the counterfactual replay of the metrics: humans never see the robots.
    robots_absent = False

    def __init__(self, config: EnvConfig, num_robots: int = 1, max_learnable: int = 0) -> None:
        self.config = cfg = config
        self.num_robots = num_robots
        self.max_learnable = max_learnable
        self.scenario = make_scenario(cfg)
        self.routes = self.scenario.robot_routes(num_robots)
        assign_policies(cfg.human_policy, cfg.max_humans, np.random.default_rng(0))
        for factory in HUMAN_POLICIES.values():
            factory(cfg)  # fail now on a bad policy name or any policy's config
        self._check_context_shift()
        w = cfg.world
        self.robot_kinematics = RobotKinematics(
            w.kinematics, cfg.action_type, w.robot_v_pref_mps, w.time_step_s,
            w.unicycle_max_rotation_rad,
        )  # fmt: skip
        #: Learnable humans move holonomically at the human preferred speed.
        self.human_kinematics = RobotKinematics(
            "holonomic", cfg.action_type, w.human_v_pref_mps, w.time_step_s
        )
        # (the compiled one-command step unless the config asks for no numba: ORCA by pyrvo)
        self.world = World(
            cfg.world, static_obstacles(cfg, self.scenario), compiled=cfg.orca.backend == "numba"
        )
        self.progress: list[RouteProgress] = []
        #: (routes, starts, first goals, headings) of :meth:`_route_arrays`.
        self._routes_cache: tuple | None = None
        #: (world radii, tracked agents, their radii as floats, the crowd's) of _split_radii.
        self._radii_parts: tuple | None = None
        #: The replayed crowd of a replay scenario's episode (``socnav_envs.replay``), else None.
        self.replay = None

    def _check_context_shift(self) -> None:
        """Every phase names a known human model and a goal of the route."""
        num_goals = len(self.routes[0][1])
        for phase in self.config.context_shift:
            if phase.human_policy is not None:
                check_policy_name(phase.human_policy)
            if phase.from_goal >= num_goals:
                raise ValueError(
                    f"context_shift phase from_goal={phase.from_goal} is past the route's last "
                    f"goal (the route has {num_goals} goal(s): from_goal in 0..{num_goals - 1})"
                )

    @property
    def num_tracked(self) -> int:
        """Tracked agents this episode: robots, then learnable humans."""
        return self.num_robots + self.num_learnable

    def kinematics(self, agent: int) -> RobotKinematics:
        """The action-to-velocity map of tracked agent ``agent``."""
        return self.robot_kinematics if agent < self.num_robots else self.human_kinematics

    def v_pref(self, agent: int) -> float:
        """Preferred speed (m/s) of tracked agent ``agent``."""
        w = self.config.world
        return w.robot_v_pref_mps if agent < self.num_robots else w.human_v_pref_mps

    # ------------------------------------------------------------------------------ reset
    def reset(
        self,
        rng: np.random.Generator,
        options: dict | None = None,
        learnable_humans: bool | int = False,
    ) -> None:
        """Start a new episode, drawing everything random from ``rng`` (kept for the context
        switches of the episode).

        Args:
            rng: the env's generator.
            options: ``{"num_humans": n}`` fixes the crowd size (within ``num_humans``).
            learnable_humans: ``True``: every human is a tracked agent; otherwise
                ``max_learnable`` of them are.
        """
        cfg = self.config
        self._rng = rng
        #: The reset's generator and arguments, kept for the counterfactual replay.
        self._replay_args = None
        if cfg.counterfactual_metrics and not self.robots_absent:
            self._replay_args = (copy.deepcopy(rng), options, learnable_humans)
        self._counterfactual: Counterfactual | None = None
        #: (step, goal index, generator copy) of each context switch after the reset.
        self.context_switches: list[tuple[int, int, np.random.Generator]] = []
        R = self.num_robots
        self.num_humans = num_humans = sample_num_humans(cfg, rng, options)
        self.num_learnable = L = num_humans if learnable_humans is True else self.max_learnable
        # A replay scenario draws its window first: the robot's route comes with it.
        self.replay = self.scenario.draw_replay(rng) if self.scenario.replays else None
        if self.replay is not None:
            if L:
                raise ValueError("a replayed crowd has no learnable humans")
            self.routes = [self.replay.robot_route]
        starts, first_goals, headings = self._route_arrays()
        #: Group of each human (humans of one group walk together; -1: walks alone).
        self.human_group_ids = np.full(num_humans, -1, dtype=np.int64)
        if cfg.groups is None:
            self.human_starts, self.human_goals = self.scenario.sample_humans(
                num_humans, rng, starts, first_goals
            )
        else:  # the crowd walks partly in groups (scenarios/groups.py)
            self.human_starts, self.human_goals, self.human_group_ids = sample_grouped_humans(
                self.scenario, cfg.groups, num_humans, rng, starts, first_goals
            )
        self._scenario_v_pref = self._scenario_speeds(num_humans, rng)
        #: Whether each human is in the scene now (a replayed pedestrian who has not entered yet
        #: or has left is parked off-stage and hidden from observations).
        self.human_present = (
            np.ones(num_humans, dtype=bool) if self.replay is None else self.replay.present
        )
        if L:
            human_headings = np.arctan2(*(self.human_goals[:L] - self.human_starts[:L]).T[::-1])
            tracked = np.vstack([starts, self.human_starts[:L]])
            headings = np.concatenate([headings, human_headings])
        else:  # (vstack's and concatenate's arrays with no learnable rows: float64 copies)
            tracked, headings = starts.astype(np.float64), np.array(headings, dtype=np.float64)
        wc = cfg.world
        self.world.reset(
            tracked,
            headings,
            self.human_starts[L:],
            # (np.concatenate of the two np.full: the same values and dtype)
            robot_radii=np.array([wc.robot_radius_m] * R + [wc.human_radius_m] * L),
            kinematic_humans=None if self.replay is None else self.replay.kinematic,
        )
        if isinstance(cfg.human_policy, tuple):
            self._scripted_names = list(cfg.human_policy[L:])
        else:
            self._scripted_names = assign_policies(cfg.human_policy, num_humans - L, rng)
        limit = cfg.time_limit_per_goal_s
        self.progress = [RouteProgress(s, g, limit * len(g)) for s, g in self.routes]
        num_goals = len(self.routes[0][1])
        for j in range(L):
            s, g = self.human_starts[j].copy(), self.human_goals[j].copy()
            goals = np.array([g, s] * num_goals)[:num_goals] if cfg.humans_return else g[None]
            self.progress.append(RouteProgress(s, goals, limit * num_goals))
        self._enter_context(0)
        self.time_s = 0.0
        self.steps = 0
        w = self.world
        row = self._trail_row(w.positions)
        self.trail: deque[np.ndarray] = deque([row], maxlen=TRAIL_LENGTH)
        # Without a replay the record keeps the trail's row and the fixed presence mask, as
        # commit does (nothing changes them).
        fixed = self.replay is None
        self.record = CrowdRecord(
            row, w.velocities, self.human_present, self.human_goals, kept=(fixed, fixed)
        )

    def _route_arrays(self) -> tuple[np.ndarray, np.ndarray, list[float]]:
        """The robots' starts (R, 2), first goals (R, 2) and initial headings (rad, towards
        the first goal) of ``self.routes``, computed once per routes list (the scenario's
        fixed routes: once per env; a replay's: at each reset). Read-only: the callers copy."""
        cached = self._routes_cache
        if cached is None or cached[0] is not self.routes:
            routes = self.routes
            starts = np.array([s for s, _ in routes])
            first_goals = np.array([g[0] for _, g in routes])
            headings = [float(np.arctan2(*(g[0] - s)[::-1])) for s, g in routes]
            starts.flags.writeable = first_goals.flags.writeable = False
            self._routes_cache = cached = (routes, starts, first_goals, headings)
        return cached[1], cached[2], cached[3]

    # ------------------------------------------------------------------------------ crowd
    def _enter_context(self, goal_index: int) -> None:
        """Set the crowd's context for robot 0's goal ``goal_index`` (``config.context_at``)
        and build the human policies on the current state (at reset, and where a
        ``context_shift`` phase starts)."""
        cfg = self.config
        policy, v_pref, visible = cfg.context_at(goal_index)
        scripted = self._scripted_names if policy is None else [policy] * len(self._scripted_names)
        L = self.num_learnable
        self.human_policy_names = [LEARNED] * L + list(scripted)
        speeds = self._scenario_v_pref
        if speeds is not None and not any(
            p.from_goal <= goal_index and p.human_v_pref_mps is not None for p in cfg.context_shift
        ):
            self._human_v_pref = speeds.copy()  # the scenario's speeds (no phase overrides them)
        else:
            self._human_v_pref = np.full(self.num_humans, v_pref)
        self._human_v_pref.flags.writeable = False
        self.robot_visible = visible and not self.robots_absent
        self.context_phase = sum(p.from_goal <= goal_index for p in cfg.context_shift) - 1
        self._human_velocities: np.ndarray | None = None
        if self.replay is not None:  # the recording drives the crowd (socnav_envs/replay)
            R = self.num_robots
            if not self.robots_absent:  # (the robot-free replay of the metrics: nobody reacts)
                self.replay.update(self.world.positions[:R], self.world.positions[R:])
            self._replay_policies()
            return
        self._policies = build_policies(cfg, scripted, self.crowd_state(), self._rng, offset=L)

    def _trail_row(self, positions: np.ndarray) -> np.ndarray:
        """Body positions for the render trail; absent humans NaN (no trail is drawn)."""
        row = positions.copy()
        if self.replay is not None:  # (only a replayed crowd has absent humans)
            row[self.num_robots :][~self.human_present] = np.nan
        return row

    def _replay_policies(self) -> None:
        """A replayed crowd's names, speeds, kinematic bodies and reactive policies now."""
        replay = self.replay
        self.human_policy_names = replay.policy_names
        self._human_v_pref = replay.v_pref(self.config.world.human_v_pref_mps)
        self.world.set_kinematic_humans(replay.kinematic)
        self._policies = replay.build_policies(self.crowd_state(), self._rng)

    def _scenario_speeds(self, num_humans: int, rng: np.random.Generator) -> np.ndarray | None:
        """The scenario's per-human preferred speeds (``Scenario.human_speeds``), checked."""
        speeds = self.scenario.human_speeds(num_humans, rng)
        if speeds is None:
            return None
        speeds = np.asarray(speeds, dtype=np.float64)
        if speeds.shape != (num_humans,) or not all_finite(speeds) or (speeds <= 0).any():
            raise ValueError(
                f"scenario {self.scenario.name!r}: human_speeds must be {num_humans} finite "
                f"speeds > 0 (m/s), got {speeds!r}"
            )
        return speeds

    @property
    def human_policies(self) -> tuple[HumanPolicy, ...]:
        """The policies driving the scripted crowd now (one per model, each with the
        ``indices`` of the humans it drives; a replayed crowd's reactive ones, if any)."""
        return tuple(self._policies)

    @property
    def human_v_pref(self) -> np.ndarray:
        """(n,) every human's preferred speed now (m/s; read-only)."""
        return self._human_v_pref

    def crowd_state(self) -> CrowdState:
        """What the human policies see now: every human (learnable ones first), robot 0 and,
        when the robots are visible, the other robots.

        The fields that do not move (radii, preferred speeds, visibility, obstacles, groups)
        are built once and kept while the arrays they come from are the same objects (a new
        episode, a context phase or a replay's new speeds replace them)."""
        w = self.world
        R = self.num_robots
        visible = self.robot_visible
        others = visible and R > 1
        key = getattr(self, "_crowd_constant", None)
        if (
            key is None
            or key[0] is not w.radii
            or key[1] is not self._human_v_pref
            or key[2] != visible
            or key[3] is not self.human_group_ids
        ):
            constant = CrowdState.constant_parts(
                radii=w.radii[R:],
                v_pref=self._human_v_pref,
                robot_radius=float(w.radii[0]),
                robot_visible=visible,
                obstacles=w.obstacles,
                time_step_s=self.config.world.time_step_s,
                extra_agents_radii=w.radii[1:R] if others else _NO_RADII,
                # Empty (no group terms at all) unless someone walks in a group.
                group_ids=self.human_group_ids if self.config.groups is not None else _NO_IDS,
            )
            key = (w.radii, self._human_v_pref, visible, self.human_group_ids, constant)
            self._crowd_constant = key
        pos, vel = w.positions, w.velocities
        humans = pos[R:]
        return CrowdState.assemble(
            key[4],
            humans,
            vel[R:],
            # Where each human heads now: its goal, or a scenario's way point round a wall.
            self.scenario.human_targets(humans, self.human_goals),
            pos[0],
            vel[0],
            pos[1:R] if others else _NO_XY,
            vel[1:R] if others else _NO_XY,
        )

    def crowd_arrays(self) -> CrowdArrays:
        """What the human policies see now (:meth:`crowd_state`) as the world's arrays, for the
        models that read only those (:class:`~socnav_envs.humans.CrowdArrays`: every body,
        the humans from row R on, the robots as the agents when they are visible)."""
        w = self.world
        R = self.num_robots
        pos = w.positions
        goals = self.human_goals
        if type(self.scenario).human_targets is not Scenario.human_targets:  # (else: goals)
            goals = self.scenario.human_targets(pos[R:], goals)
        return CrowdArrays(
            pos, w.velocities, R, R if self.robot_visible else 0, goals, self._human_v_pref,
            self.config.world.time_step_s,
        )  # fmt: skip

    def human_velocities(self) -> np.ndarray:
        """Desired velocities (n, 2) of every human for the coming step (zero rows for learnable
        humans; cached until the state changes)."""
        if self._human_velocities is None:
            if self.replay is not None:
                self._human_velocities = self.replay.velocities(self.crowd_state())
            else:
                self._human_velocities = desired_velocities(
                    self._policies, self.crowd_state, self.crowd_arrays()
                )
        return self._human_velocities

    # ------------------------------------------------------------------------------ step
    def simulate(
        self,
        velocities: np.ndarray,
        headings: np.ndarray,
        live: Sequence[bool] | None = None,
    ) -> list[Transition]:
        """The transitions of B candidate commands of the tracked agents, from the current state
        (nothing changes).

        Args:
            velocities: (B, T, 2) commanded velocity of each tracked agent per candidate.
            headings: (B, T) their headings at the end of the step.
            live: per tracked agent, whether it is still in the episode (an agent that has left
                gets no :class:`AgentStep`, its command should be zero); default all.
        """
        L = self.num_learnable
        human_velocities = self.human_velocities()
        outcomes = self.world.simulate(
            velocities, human_velocities[L:] if L else human_velocities, headings
        )
        return self.transitions(outcomes, live)

    def transitions(
        self,
        outcomes: Sequence[StepOutcome],
        live: Sequence[bool] | None = None,
    ) -> list[Transition]:
        """The transitions of world outcomes of the current state (the second half of
        :meth:`simulate`: route progress, reward, walk-back; nothing changes).

        Args:
            outcomes: the world's integration of each candidate step.
            live: as in :meth:`simulate`.
        """
        cfg = self.config
        w = self.world
        R, L = self.num_robots, self.num_learnable
        T = R + L
        radii = w.radii
        replay = self.replay
        time_s = self.time_s + cfg.world.time_step_s
        progress = self.progress
        agent_radii, crowd_radii, scratch = self._split_radii(radii, T)
        before = w.positions
        # Walk-back applies to the scripted humans; learnable ones follow their routes.
        turn = cfg.humans_return and replay is None
        starts, goals = (self.human_starts[L:], self.human_goals[L:]) if L else (
            self.human_starts, self.human_goals
        )  # fmt: skip
        result = []
        for outcome in outcomes:
            present = None
            if replay is not None:  # the crowd where the recording puts it
                outcome, present = replay.settle(outcome, R, radii)
            pos = outcome.positions
            # (the agents' entries as Python scalars in one call each: the same values as
            # float() / bool() of each element, min() of the two distances as before)
            collided = outcome.collided.tolist()
            d_human = outcome.min_human_distance.tolist()
            d_robot = outcome.min_robot_distance.tolist()
            steps = []
            for b in range(T):
                steps.append(
                    progress[b].advance(
                        cfg,
                        before[b].tolist(),
                        pos[b].tolist(),
                        agent_radii[b],
                        collided[b],
                        min(d_human[b], d_robot[b]),
                        time_s,
                    )
                    if live is None or live[b]
                    else None
                )
            new_starts, new_goals = walk_back(
                turn, pos[T:], starts, goals, crowd_radii, w.compiled, scratch
            )
            if replay is not None:
                new_goals = replay.next_goals()
            if L:
                new_starts = np.concatenate([self.human_starts[:L], new_starts])
                new_goals = np.concatenate([self.human_goals[:L], new_goals])
            result.append(Transition(outcome, new_starts, new_goals, tuple(steps), time_s, present))
        return result

    def _split_radii(self, radii: np.ndarray, T: int) -> tuple[list[float], np.ndarray, np.ndarray]:
        """The tracked agents' radii as Python floats, the scripted crowd's (n,) array and an
        (n,) bool buffer for the walk-back's mask, of the world's ``radii`` (kept while the
        world holds the same array: a new episode's world makes a new one)."""
        cached = self._radii_parts
        if cached is None or cached[0] is not radii or cached[1] != T:
            crowd = radii[T:]
            cached = (radii, T, radii[:T].tolist(), crowd, np.empty(len(crowd), dtype=bool))
            self._radii_parts = cached
        return cached[2], cached[3], cached[4]

    def commit(self, transition: Transition) -> None:
        """Apply one transition of :meth:`simulate` (then the crowd context may switch).

        Raises:
            ValueError: the transition does not start from the current state (it ends at
                another time than one step from now: stale, or already committed).
        """
        out, human_starts, human_goals, agents, time_s, present = transition
        if time_s != self.time_s + self.config.world.time_step_s:
            raise ValueError(
                f"transition ending at t={time_s!r} s is not one of the current "
                f"state (t={self.time_s!r} s): commit a transition simulated from the current "
                "state, once"
            )
        R = self.num_robots
        positions = out.positions
        self.world.commit(out)
        self.human_starts, self.human_goals = human_starts, human_goals
        replay = self.replay
        # Without a replay the trail's row is a plain copy of the positions that nothing
        # changes afterwards: the agents' paths and the record keep it (views, no copies).
        row = positions.copy() if replay is None else None
        for b, step in enumerate(agents):
            if step is None:
                continue
            progress = self.progress[b]
            if row is None:
                progress.commit(step, positions[b])
            else:
                progress.commit(step, row[b], kept=True)
            if b >= R:  # the crowd sees a learnable human's current goal
                self.human_goals[b - R] = progress.goal()
        if replay is not None:  # pedestrians enter, leave, may switch to reacting
            robots = positions[:0] if self.robots_absent else positions[:R]
            if replay.commit(robots, positions[R:], present):
                self._replay_policies()
            entered = np.flatnonzero(replay.present & ~self.human_present)
            for trail_row in self.trail:  # a slot's new pedestrian starts a trail of its own
                trail_row[R + entered] = np.nan
            self.human_present = replay.present
        self.time_s = time_s
        self.steps += 1
        self._human_velocities = None
        if replay is None:  # the row and the fixed presence mask kept, the velocities copied
            self.trail.append(row)
            self.record.append(row, out.velocities, self.human_present, kept=(True, True))
        else:  # (a replay marks absent humans NaN in the trail and changes who is present)
            self.trail.append(self._trail_row(positions))
            self.record.append(positions, out.velocities, self.human_present)
        robot = agents[0]
        if robot is not None and robot.reached_goal:
            if any(p.from_goal == robot.goal_index for p in self.config.context_shift):
                if self._replay_args is not None:
                    self.context_switches.append(
                        (self.steps, robot.goal_index, copy.deepcopy(self._rng))
                    )
                self._enter_context(robot.goal_index)

    @property
    def counterfactual(self) -> Counterfactual:
        """This episode re-simulated without its robots (``counterfactual_metrics`` only)."""
        if self._replay_args is None:
            raise RuntimeError("the counterfactual replay needs counterfactual_metrics=True")
        if self._counterfactual is None:
            self._counterfactual = Counterfactual(self, *self._replay_args)
        return self._counterfactual

    def metrics(self, agent: int = 0) -> dict:
        """Episode metrics of tracked agent ``agent`` so far (complete once it has left)."""
        progress = self.progress[agent]
        steps = len(progress.path) - 1
        # The record's stacks serve both: the crowd metrics and the agent's track (its path's
        # values, row for row: the same arrays the path keeps or copies).
        stacks = self.record.arrays(steps + 1)
        crowd = agent_crowd_metrics(self, agent, steps, stacks)
        # (the robot-free replay of the counterfactual parks its robots in its record)
        path = None if self.robots_absent else stacks[0][:, agent]
        return progress.metrics(self.config, crowd, path=path)


def simulate_episodes(
    episodes: Sequence[Episode], velocities: np.ndarray, headings: np.ndarray
) -> list[Transition]:
    """The transition of one command per episode, for many episodes at once (nothing changes).

    ``simulate_episodes(eps, v, h)[i]`` is ``eps[i].simulate(v[i][None], h[i][None])[0]`` bit for
    bit; the vector env steps its worlds with it. Each human model's share of the crowds gets
    its desired velocities in as few calls as the model offers (ORCA's ``"numba"`` backend: one
    compiled call for every world; social force: one NumPy computation per group of alike
    crowds, or one compiled call with its ``"numba"`` backend; ``"pyrvo"``: one RVO2
    simulator per world), the worlds their pair checks and free flight
    (:func:`~socnav_envs.core.worlds.simulate_worlds`), and the route progress, reward and
    walk-back of the episodes of one shape together (their inputs in one stack, the arrivals
    in one test; each agent's :meth:`~socnav_envs.core.progress.RouteProgress.advance` its
    own); an episode with a replayed crowd or learnable humans computes its own
    (:meth:`Episode.transitions`).

    Args:
        episodes: E episodes (any configs, any crowd sizes).
        velocities: (E, T, 2) commanded velocity of each episode's tracked agents.
        headings: (E, T) their headings at the end of the step.
    """
    _batch_human_velocities(episodes)
    crowd = []
    for ep in episodes:
        hv = ep.human_velocities()
        crowd.append(hv[ep.num_learnable :] if ep.num_learnable else hv)
    outcomes = simulate_worlds([ep.world for ep in episodes], velocities, crowd, headings)
    result = _plain_transitions(episodes, outcomes)
    for e, (ep, out) in enumerate(zip(episodes, outcomes)):
        if result[e] is None:  # (a replayed crowd or learnable humans: the episode's own)
            result[e] = ep.transitions([out])[0]
    return result


def _plain_transitions(
    episodes: Sequence[Episode], outcomes: Sequence[StepOutcome]
) -> list[Transition | None]:
    """Each episode's :meth:`Episode.transitions` of its outcome, bit for bit, computed for all
    episodes of one shape at once where that is the same computation: the episodes without a
    replayed crowd or learnable humans (``None`` for the others: they compute their own).

    Per group of equal shape (bodies, robots, compiled world, ``humans_return``) the agents'
    centres before and after, radii, contact flags and distances come out of one stack and one
    ``tolist`` each instead of a few NumPy calls per world, and the walk-back's arrival test
    runs once over all crowds (compiled: :func:`~socnav_envs.core.walk_back_jit.arrived` over
    the crowds' rows one after another, else :func:`arrived_humans` over the stack: the same
    element operations as each crowd alone); each agent's step is its own
    :meth:`~socnav_envs.core.progress.RouteProgress.advance`, and only crowds where someone
    arrived get new ``(starts, goals)`` arrays (the values of ``walk_back``'s swap).
    """
    result: list[Transition | None] = [None] * len(episodes)
    groups: dict[tuple, list[int]] = {}
    for e, ep in enumerate(episodes):
        if ep.replay is None and not ep.num_learnable:
            w = ep.world
            key = (len(w.radii), ep.num_robots, w.compiled, ep.config.humans_return)
            groups.setdefault(key, []).append(e)
    for (m, T, compiled, turn), members in groups.items():
        eps = [episodes[e] for e in members]
        outs = [outcomes[e] for e in members]
        G, n = len(members), m - T
        # (np.concatenate of the rows and a reshape: the stack at a third of np.array's cost)
        before = np.concatenate([ep.world.positions for ep in eps]).reshape(G, m, 2)
        after = np.concatenate([out.positions for out in outs]).reshape(G, m, 2)
        radii = np.concatenate([ep.world.radii for ep in eps]).reshape(G, m)
        # (as Python scalars: the values of float() / bool() of each element)
        collided = np.concatenate([out.collided for out in outs]).tolist()
        d_human = np.concatenate([out.min_human_distance for out in outs]).tolist()
        d_robot = np.concatenate([out.min_robot_distance for out in outs]).tolist()
        agents_before, agents_after = before[:, :T].tolist(), after[:, :T].tolist()
        agent_radii = radii[:, :T].tolist()
        turned = None
        if turn and n:
            goals = np.concatenate([ep.human_goals for ep in eps]).reshape(G, n, 2)
            if compiled:  # the G crowds' rows as one crowd of G * n humans
                arrived = np.empty((G, n), dtype=bool)
                jit = _WALK_JIT[0] or _load_walk_jit()
                crowd_radii = radii[:, T:].reshape(G * n)
                crowd = after[:, T:].reshape(G * n, 2)
                if jit.arrived(crowd, goals.reshape(G * n, 2), crowd_radii, arrived.reshape(-1)):
                    turned = arrived.any(axis=1).tolist()
            else:
                arrived = arrived_humans(after[:, T:], goals, radii[:, T:])
                turned = arrived.any(axis=1).tolist()
        for g, (e, ep, out) in enumerate(zip(members, eps, outs)):
            cfg = ep.config
            time_s = ep.time_s + cfg.world.time_step_s
            progress = ep.progress
            steps = []
            for b in range(T):
                k = g * T + b
                steps.append(
                    progress[b].advance(
                        cfg,
                        agents_before[g][b],
                        agents_after[g][b],
                        agent_radii[g][b],
                        collided[k],
                        min(d_human[k], d_robot[k]),
                        time_s,
                    )
                )
            starts, goals_now = ep.human_starts, ep.human_goals
            if turned is not None and turned[g]:
                starts, goals_now = _swapped(arrived[g], starts, goals_now, compiled)
            result[e] = Transition(out, starts, goals_now, tuple(steps), time_s)
    return result


def _batch_human_velocities(episodes: Sequence[Episode]) -> None:
    """Fill the desired-velocity cache of the episodes' crowds, each human model's share of all
    crowds in as few computations as it offers (bit for bit what each episode computes alone).

    A policy class with a ``checked_crowd_batch(policies, crowds)`` static method (ORCA: one
    kernel call for all its ``"numba"`` policies, reading the worlds' arrays in place) gets
    every one of its policies of these episodes at once from the episodes'
    :meth:`Episode.crowd_arrays`, mixed crowds included; a class with ``batch(policies,
    states)`` (social force: one call per group of alike crowds, or one kernel call for all
    its ``"numba"`` policies) the same from their crowd states, which are built only for the
    episodes that have such a policy. ``None`` entries, and the policies of other models,
    compute their own (:func:`desired_velocities`). The rows a batch returns without saying
    that they are finite are checked. Replayed crowds and episodes whose cache is filled are
    left alone.
    """
    pending = [ep for ep in episodes if ep._human_velocities is None and ep.replay is None]
    if len(pending) < 2:
        return
    crowds = [ep.crowd_arrays() for ep in pending]
    jobs: dict[type, list[tuple[int, int]]] = {}
    for e, ep in enumerate(pending):
        for k, policy in enumerate(ep._policies):
            kind = type(policy)
            members = jobs.get(kind)
            if members is None:
                if not hasattr(kind, "checked_crowd_batch") and not hasattr(kind, "batch"):
                    continue
                members = jobs[kind] = []
            members.append((e, k))
    states: list[CrowdState | None] = [None] * len(pending)
    #: per episode, {policy slot: (rows, finite)} of the batched computations
    found: list[dict[int, tuple[np.ndarray, bool]] | None] = [None] * len(pending)
    for kind, members in jobs.items():
        if len(members) < 2:
            continue
        policies = [pending[e]._policies[k] for e, k in members]
        crowd_batch = getattr(kind, "checked_crowd_batch", None)
        if crowd_batch is not None:
            rows, finite = crowd_batch(policies, [crowds[e] for e, _ in members])
        else:
            for e, _ in members:
                if states[e] is None:
                    states[e] = pending[e].crowd_state()
            rows = [
                None if vel is None else np.asarray(vel, dtype=np.float64).reshape(-1, 2)
                for vel in kind.batch(policies, [states[e] for e, _ in members])
            ]
            finite = all_finite(*(vel for vel in rows if vel is not None))
        if not finite:  # (before any cache is filled)
            raise FloatingPointError("a human policy returned a non-finite velocity")
        for (e, k), vel in zip(members, rows, strict=True):
            if vel is not None:
                if found[e] is None:
                    found[e] = {}
                found[e][k] = (vel, True)
    if not any(found):
        return
    filled = [
        desired_velocities(ep._policies, states[e] or ep.crowd_state, crowd, found[e])
        for e, (ep, crowd) in enumerate(zip(pending, crowds))
    ]  # (an error leaves every cache unfilled)
    for ep, vel in zip(pending, filled):
        ep._human_velocities = vel
