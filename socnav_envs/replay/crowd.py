"""The replay scenario and the crowd of one replay episode.

:class:`ReplayScenario` is the scenario registry's ``"replay"`` entry: it owns the
:class:`~socnav_envs.replay.scene.ReplayScene` and, per episode, draws a window and the robot's
route (:meth:`ReplayScenario.draw_replay`). :class:`ReplayCrowd` drives the humans of that
episode for the :class:`~socnav_envs.core.episode.Episode`:

* a recorded (non-reactive) pedestrian is a kinematic body of the world
  (:meth:`~socnav_envs.core.world.World.set_kinematic_humans`) moving at its recorded velocity,
  and after every step it is exactly where the interpolated recording puts it
  (:meth:`ReplayCrowd.settle`); pedestrians who have not entered yet or have left wait at
  their slot's parking place, off-stage, hidden (``Episode.human_present``);
* with ``reactive="orca"`` or ``"social_force"``, a present pedestrian whom the robot comes
  within ``reactive_radius_m`` of switches to that model for good (a dynamic body again),
  heading for the end of its recorded track; it leaves the scene when its recorded track ends.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from socnav_envs.core.config import EnvConfig
from socnav_envs.core.world import StepOutcome
from socnav_envs.humans import HUMAN_POLICIES, CrowdState, HumanPolicy
from socnav_envs.replay.config import ReplayConfig
from socnav_envs.replay.scene import ReplayScene, ReplayWindow, make_scene
from socnav_envs.scenarios.base import Scenario

#: Policy name of a pedestrian that follows the recording (the renderer's colour for it).
REPLAY = "replay"
#: Walking speed floor of a pedestrian switched to a reactive model (m/s): its mean recorded
#: speed, at least this.
MIN_REACTIVE_SPEED_MPS = 0.1


class ReplayScenario(Scenario):
    """Humans replayed from a recording; a straight robot route across their flow.

    Args:
        config: the env config (its ``replay`` field, or the defaults of
            :class:`~socnav_envs.replay.config.ReplayConfig`).
    """

    name = "replay"
    replays = True

    def __init__(self, config: EnvConfig) -> None:
        w = config.world
        super().__init__(w.human_radius_m, w.robot_radius_m, config.discomfort_dist_m)
        self.env_config = config
        self.replay_config = replay = config.replay or ReplayConfig()
        if config.context_shift:
            raise ValueError(
                "context_shift is not supported by the replay scenario (the recording drives "
                "the crowd; use replay={'reactive': ...} for humans that react)"
            )
        self.scene = _scene(config)
        if config.num_humans_range != (self.scene.num_slots,) * 2:
            raise ValueError(
                f"num_humans={config.num_humans!r}: the replay of {replay.recording!r} needs "
                f"exactly {self.scene.num_slots} human slots (ReplayCrowd-v0 sets num_humans)"
            )
        self.arena_half_size_m = self.scene.arena_half_size_m
        self._window: ReplayWindow | None = None

    @property
    def num_slots(self) -> int:
        """Human slots any episode needs (the env's ``num_humans``)."""
        return self.scene.num_slots

    def robot_route(self) -> tuple[np.ndarray, np.ndarray]:
        """The route of the last drawn episode (before any: a placeholder of the right
        length along y through the origin; every episode draws its own)."""
        if self._window is None:
            half = self.replay_config.path_length_m / 2
            return np.array([0.0, -half]), np.array([[0.0, half]])
        return self._window.robot_start.copy(), self._window.robot_goal[None].copy()

    def robot_routes(self, num_robots: int) -> list[tuple[np.ndarray, np.ndarray]]:
        if num_robots != 1:
            raise ValueError(f"the replay scenario has one robot; got num_robots={num_robots!r}")
        return [self.robot_route()]

    def draw_replay(self, rng: np.random.Generator) -> ReplayCrowd:
        """Draw an episode's window and route from ``rng``; its crowd."""
        self._window = self.scene.draw_window(rng)
        return ReplayCrowd(self._window, self.env_config, self.replay_config)

    def sample_humans(self, num_humans, rng, avoid_starts, avoid_goals):
        """The slots' positions and goals at the window's first step (draws nothing)."""
        if self._window is None:
            raise RuntimeError("draw_replay() before sample_humans()")
        if num_humans != self.num_slots:
            raise ValueError(
                f"num_humans={num_humans} but {self.replay_config.recording!r} needs "
                f"{self.num_slots} human slots"
            )
        return self._window.positions[0].copy(), self._window.goals[0].copy()

    def _sample_start(self, rng):
        raise TypeError("the replay scenario replays its crowd: it samples no human starts")

    def _sample_goal(self, start, rng):
        raise TypeError("the replay scenario replays its crowd: it samples no human goals")


def replay_values(values: dict[str, Any]) -> dict[str, Any]:
    """The env config values of a replay env with ``num_humans`` set to the scene's slot count
    (the most pedestrians present at once in any window, :class:`ReplayScene`).

    Raises:
        ValueError: a ``num_humans`` given that differs from the slot count.
    """
    probe = EnvConfig.from_dict({**values, "num_humans": 0})  # checks every other field
    slots = _scene(probe).num_slots
    given = values.get("num_humans", slots)
    if given != slots:
        raise ValueError(
            f"num_humans={given!r}: a replay env has one human slot per pedestrian present at "
            f"once, {slots} for this recording and window; leave num_humans out"
        )
    return {**values, "num_humans": slots}


def _scene(config: EnvConfig) -> ReplayScene:
    w = config.world
    steps = math.ceil(config.time_limit_per_goal_s / w.time_step_s - 1e-9)
    clearance = w.robot_radius_m + w.human_radius_m + config.discomfort_dist_m
    return make_scene(config.replay or ReplayConfig(), w.time_step_s, steps, clearance)


class ReplayCrowd:
    """The replayed crowd of one episode (see the module docstring).

    Attributes:
        window: the episode's :class:`~socnav_envs.replay.scene.ReplayWindow`.
        step: the control step the episode is at.
        reactive: (n,) bool, the slots whose pedestrian has switched to the reactive model.
        policies: the reactive model's policy on those slots (empty while nobody reacts).
    """

    def __init__(self, window: ReplayWindow, env_config: EnvConfig, config: ReplayConfig):
        self.window = window
        self.env_config = env_config
        self.config = config
        n = window.positions.shape[1]
        self.step = 0
        self.reactive = np.zeros(n, dtype=bool)
        self._reactive_pedestrian = np.full(n, -1, dtype=np.int64)
        #: (n,) bool, slots whose pedestrian is held back off-stage: its recorded entry would
        #: have overlapped a robot, so it enters once its recorded place is clear.
        self.held = np.zeros(n, dtype=bool)
        self.policies: list[HumanPolicy] = []

    @property
    def robot_route(self) -> tuple[np.ndarray, np.ndarray]:
        """Robot start (2,) and goals (1, 2)."""
        return self.window.robot_start.copy(), self.window.robot_goal[None].copy()

    @property
    def present(self) -> np.ndarray:
        """(n,) bool, which slots hold a pedestrian in the scene now (not held back)."""
        return self.window.present[self.step] & ~self.held

    @property
    def goals(self) -> np.ndarray:
        """(n, 2) the end of each occupant's recorded track now (parking place when empty)."""
        return self.window.goals[self.step].copy()

    @property
    def kinematic(self) -> np.ndarray:
        """(n,) bool, the slots the recording moves (everyone but reactive pedestrians)."""
        return ~self.reactive

    @property
    def policy_names(self) -> list[str]:
        model = self.config.reactive
        return [model if r else REPLAY for r in self.reactive.tolist()]

    def v_pref(self, default_mps: float) -> np.ndarray:
        """(n,) preferred speeds: a present occupant's mean recorded speed (at least
        ``MIN_REACTIVE_SPEED_MPS``), ``default_mps`` for empty slots; read-only."""
        w = self.window
        speed = np.where(
            w.present[self.step],
            np.maximum(w.mean_speed_mps[self.step], MIN_REACTIVE_SPEED_MPS),
            default_mps,
        )
        speed.flags.writeable = False
        return speed

    # ------------------------------------------------------------------------------ step
    def velocities(self, state: CrowdState) -> np.ndarray:
        """(n, 2) desired velocities for the coming step: recorded ones, the reactive model's
        for reactive pedestrians."""
        w = self.window
        vel = (
            w.velocities[self.step].copy()
            if self.step < w.num_steps
            else np.zeros((len(self.reactive), 2))
        )
        for policy in self.policies:
            vel[policy.indices] = policy.velocities(state)
        if not np.isfinite(vel).all():
            raise FloatingPointError("the reactive model returned a non-finite velocity")
        return vel

    def next_goals(self) -> np.ndarray:
        """(n, 2) the occupants' goals after the coming step."""
        return self.window.goals[min(self.step + 1, self.window.num_steps)].copy()

    def settle(
        self, outcome: StepOutcome, num_robots: int, radii: np.ndarray
    ) -> tuple[StepOutcome, np.ndarray]:
        """The world's outcome of the coming step with the crowd where the recording puts it,
        and which slots are in the scene after it.

        Recorded slots get the interpolated recording's position at the next step and the
        recorded velocity of the step (entering and leaving pedestrians are moved in and out
        of the parking place); reactive pedestrians keep the world's result while their
        recorded track lasts. A pedestrian whose entry (or a held-back pedestrian whose
        recorded place now) would overlap a robot stays parked, held back, and enters at the
        first step its recorded place is clear (a recording knows nothing of the robot: without
        this, someone appearing on top of it would count as its collision). The distance of
        those who enter counts in the robots' minimum distance of the step.
        """
        w = self.window
        k = self.step
        if k >= w.num_steps:
            raise RuntimeError(
                f"the replay window ({w.num_steps} steps) is over; the episode should have "
                "ended (window_length_s >= the time limit)"
            )
        R = num_robots
        keep = self.reactive & (w.pedestrian[k + 1] == self._reactive_pedestrian)
        recorded = ~keep
        positions = outcome.positions.copy()
        velocities = outcome.velocities.copy()
        positions[R:][recorded] = w.positions[k + 1][recorded]
        velocities[R:][recorded] = w.velocities[k][recorded]
        # A new occupant enters, or a held-back one tries again.
        entering = w.present[k + 1] & ((w.pedestrian[k] != w.pedestrian[k + 1]) | self.held)
        present = w.present[k + 1].copy()
        min_h = np.asarray(outcome.min_human_distance, dtype=np.float64)
        if entering.any():
            slots = np.flatnonzero(entering)
            d = positions[:R, None] - positions[None, R + slots]
            gaps = np.hypot(d[..., 0], d[..., 1]) - (radii[:R, None] + radii[None, R + slots])
            blocked = (gaps < 0).any(axis=0)
            held = slots[blocked]
            present[held] = False
            positions[R + held] = w.park[held]
            velocities[R + held] = 0.0
            if (~blocked).any():
                min_h = np.minimum(min_h, gaps[:, ~blocked].min(axis=1))
        return outcome._replace(
            positions=positions, velocities=velocities, min_human_distance=min_h
        ), present

    def commit(
        self, robot_positions: np.ndarray, human_positions: np.ndarray, present: np.ndarray
    ) -> bool:
        """Advance to the next step (``present``: the slots in the scene after it, as
        :meth:`settle` gave them), then :meth:`update`."""
        self.step += 1
        self.held = self.window.present[self.step] & ~present
        return self.update(robot_positions, human_positions)

    def update(self, robot_positions: np.ndarray, human_positions: np.ndarray) -> bool:
        """Switch present pedestrians within ``reactive_radius_m`` of a robot (centre to
        centre) to the reactive model, and return reactive slots whose pedestrian's recorded
        track has ended to the recording. Returns whether the set of reactive slots changed
        (the episode then rebuilds :attr:`policies` and the world's kinematic flags)."""
        w = self.window
        k = self.step
        lost = self.reactive & (w.pedestrian[k] != self._reactive_pedestrian)
        newly = np.zeros_like(lost)
        if self.config.reactive is not None:
            d = human_positions[:, None] - robot_positions[None]
            near = (np.hypot(d[..., 0], d[..., 1]) <= self.config.reactive_radius_m).any(axis=1)
            newly = self.present & ~self.reactive & near
        if not (lost.any() or newly.any()):
            return False
        self.reactive = (self.reactive & ~lost) | newly
        self._reactive_pedestrian = np.where(self.reactive, w.pedestrian[k], -1)
        return True

    def build_policies(self, state: CrowdState, rng: np.random.Generator) -> list[HumanPolicy]:
        """The reactive model's policy on the reactive slots (none while nobody reacts)."""
        idx = np.flatnonzero(self.reactive)
        if len(idx) == 0:
            self.policies = []
        else:
            policy = HUMAN_POLICIES[self.config.reactive](self.env_config)
            policy.reset(state, idx, rng)
            self.policies = [policy]
        return self.policies
