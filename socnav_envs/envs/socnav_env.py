"""The single-robot crowd-navigation env that every registered scenario shares."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from socnav_envs.core.config import EnvConfig, config_values
from socnav_envs.core.episode import Episode, Transition
from socnav_envs.core.progress import RouteProgress
from socnav_envs.core.sensor import Sensor
from socnav_envs.envs.render_mixin import RenderMixin
from socnav_envs.observations import (
    ObservationView,
    action_space,
    dict_space,
    flat_space,
    robot_observation,
    stack_observations,
)
from socnav_envs.scenarios import scenario_defaults


class SocNavEnv(RenderMixin, gym.Env):
    """A robot crosses a crowd of simulated humans to reach its goal(s).

    ## Description
    The robot (a disc of radius 0.3 m, preferred speed 1 m/s) starts at (0, −4) and must reach
    its goal — (0, 4) in the crossing scenarios, or each goal of a multi-goal route in turn —
    without touching any human. Humans are discs driven by ORCA (``pyrvo``), the social-force
    model, straight-line walkers or static, alone or mixed; they see the robot unless
    ``robot_visible=False``. Robot and humans are pymunk bodies, so contacts are resolved
    physically and nobody passes through anybody. The control step is Δt = 0.25 s.

    ## Action Space
    ``action_type="discrete"`` (default), holonomic robot: ``Discrete(80)``, action
    ``a = (k − 1)·16 + j`` moves at speed ``v_k = (e^(k/5) − 1)/(e − 1)·v_pref`` (k = 1..5) and
    world-frame heading ``2πj/16``. Unicycle robot (``world={"kinematics": "unicycle"}``):
    ``Discrete(81)``, the same speeds × 16 rotations in [−π/4, π/4] plus stop (80).
    ``action_type="continuous"``: ``Box([-v_pref]*2, [v_pref]*2)`` giving (vx, vy) in m/s, the
    square mapped onto the disc of radius v_pref by radial scaling (holonomic), or
    ``Box([0, −π], [v_pref, π])`` giving (v, ω) (unicycle). Actions outside the space raise
    ``ValueError``.

    ## Observation Space
    ``Dict`` (default) — N is the maximum number of humans:

    | key | shape | content (units) |
    |---|---|---|
    | ``robot`` | (9,) | px, py, vx, vy, radius, gx, gy, v_pref, θ (m, m/s, rad); g = current goal |
    | ``humans`` | (N, 5) | px, py, vx, vy, radius per human (m, m/s); zeros in padded slots |
    | ``mask`` | (N,) | 1 for an observed human, 0 for padding or an unseen human |

    (N = max(1, max humans): a crowd-free env keeps one padded slot.) Human i is in slot i.
    A human the robot does not see — outside its sensor (``sensor=``, below), or not in the
    scene (``Episode.human_present``, a replayed pedestrian off-stage) — has mask 0 and a zero
    row.

    ``observation="flat"``: ``Box(9 + 6N)`` = robot, humans (row-major), mask. The SARL joint
    state is :func:`socnav_envs.observations.joint_state`.

    ## Rewards
    ``reward="paper"`` (default), exclusive cases: −0.25 on collision; d_plan/d_real on reaching
    a goal (straight-line segment length over distance travelled on it, ≤ 1); −0.1 + d_min/2
    when the minimum edge-to-edge robot–human distance over the step d_min < d_c = 0.2 m; else 0.
    ``reward="crowdnav"``: −0.25, +1, (d_min − d_c)·0.5·Δt. The terms are in
    ``info["rewards"]`` (``collision``, ``goal``, ``discomfort``). Optional shaping
    ``progress_reward=k`` (default 0, off) adds a ``progress`` term k·(d_goal before − d_goal
    after), distances to the goal the robot heads for at the start of the step.

    ## Starting State
    Robot at (0, −4), heading to its first goal, at rest. Humans (``num_humans``, or a count
    drawn from an inclusive ``(low, high)`` range each episode) are placed by the scenario:
    circle crossing — on a radius-4 m circle with ±0.5 m uniform noise, goal at the antipode;
    square crossing — in the left or right half of a 10 m square, goal in the other half.
    Starts keep 0.8 m apart (and from the robot's start), goals likewise. The interaction
    scenarios (``FrontalApproach-v0`` … ``ParallelTraffic-v0``, docs/scenarios.md) bring their
    own route, walls, placement and defaults (``socnav_envs.scenarios.scenario_defaults``: the
    fields a caller leaves out).

    ## Episode End
    *Terminated*: the robot collided (contact with a human or obstacle), or reached its last
    goal (within one robot radius). *Truncated*: the time limit, 25 s per route goal, ran out.
    ``info`` holds, every step, ``min_distance_m``, ``collision``, ``goal_index``,
    ``reached_goal``, ``time_s`` and ``rewards``; at the end ``metrics`` (success, collision,
    timeout, time_s, path_length_m, extra_distance_ratio, discomfort_frequency, min_distance_m,
    goals_reached, num_goals; and the social-navigation metrics over the states after each step,
    present humans only: personal_space_cost (mean of the largest Kirby asymmetric Gaussian
    cost, σ_front = max(2v, 0.5) m), intrusion_frequency (steps with a human within 0.45 m edge
    to edge), min_time_to_collision_s (constant velocity; ``inf``: never on a collision course),
    mean_jerk_mps3, path_irregularity_rad, mean_speed_mps, group_intrusions, and
    human_delay_s / human_extra_path_m, the humans' extra time and path to their first goals
    against the same seeded episode re-simulated without the robot, with
    ``counterfactual_metrics=True``, else ``None``; docs/envs.md) and ``is_success``.

    ## Arguments
    Every field of :class:`~socnav_envs.core.config.EnvConfig` as a keyword (``num_humans``,
    ``human_policy``, ``robot_visible``, ``humans_return``, ``observation``, ``action_type``,
    ``reward``, ``progress_reward``, ``discomfort_dist_m``, ``time_limit_per_goal_s``,
    ``circle_radius_m``, ``square_width_m``, ``start_noise_m``, ``route``, ``crowd``,
    ``obstacles``, ``context_shift``, ``world``,
    ``orca``, ``social_force``, ``counterfactual_metrics``, ``sensor``, ``groups``), or
    ``config=EnvConfig(...)``; then ``render_mode``
    (``"rgb_array"`` or ``"human"``). Unknown keys and invalid values raise ``ValueError``.
    ``groups={"sizes": (2, 3), "fraction": 0.5}`` (social-force, linear or static humans) spawns
    part of the crowd in groups that start abreast and share a goal; the social force's group
    terms keep them together (``Episode.human_group_ids``; docs/humans_social_force.md).

    ## Partial observability
    ``sensor=`` (a :class:`~socnav_envs.core.sensor.SensorConfig` or a dict of its fields;
    ``None``, the default: every present human observed exactly): ``range_m`` (robot centre to
    human centre, default ``inf``), ``fov_rad`` (≤ 2π, centred on θ), ``occlusion`` (the sight
    line robot → human centre blocked by an obstacle segment or passing strictly inside a
    nearer body's disc), ``position_noise_m`` and ``velocity_noise_mps`` (Gaussian σ on the
    reported rows) and ``dropout_prob`` (a visible human missed per step). ``info`` then holds
    ``num_visible`` (humans in the observation) at reset and every step. The sensor's draws
    come from ``default_rng([sensor_seed, step, 0])`` with ``sensor_seed`` read from a copy of
    ``np_random`` after the reset: the crowd is identical with the sensor on or off, and
    ``peek([a])`` equals ``step(a)`` bit for bit (docs/envs.md, "Partial observability").

    ## Context shift
    ``context_shift=[{"from_goal": k, "human_policy": ..., "human_v_pref_mps": ...,
    "robot_visible": ...}, ...]`` (:class:`~socnav_envs.core.config.ContextPhase`) changes the
    crowd's behaviour during the episode: from the step on which the robot reaches goal k − 1
    (so while it heads for goal k), every human switches to the given model, walking speed
    and/or awareness of the robot; fields a phase leaves out keep their value. The human
    policies are rebuilt on the current state at the switch (positions, velocities and goals
    carry over). ``info["context_phase"]`` is the index of the phase in force (−1 before the
    first one). The benchmark's ``route68-shift-*`` scenarios use it per lap.

    ## Lookahead
    ``env.unwrapped.peek(actions)`` steps a batch of candidate actions from the current state
    and returns their next observations, rewards, terminated and truncated flags, and infos,
    leaving the env unchanged; ``peek([a])`` equals ``step(a)`` bit for bit.

    ## Stepping
    ``step(a)`` simulates the action's transition (``episode.simulate``) and commits it with
    ``commit_step(transition) -> (obs, reward, terminated, truncated, info)``, the one public
    commit step: the native vector env simulates all its worlds at once
    (:func:`~socnav_envs.core.episode.simulate_episodes`) and commits each world's transition
    through it, so a world steps exactly as a single env. Once an episode has ended,
    ``needs_reset`` is true and ``step``, ``peek`` and ``commit_step`` raise ``RuntimeError``
    until ``reset``; the state stays readable (``human_step_velocities``, ``query_state``). A
    transition that is not one of the current state (stale, or already committed) raises
    ``ValueError``.

    ## State
    The episode itself is ``env.unwrapped.episode``, an
    :class:`~socnav_envs.core.episode.Episode` (world, crowd, route progress, clock); the env
    is its one-robot face and adds the spaces, the observation and the info. ``env.progress``
    is the robot's :class:`~socnav_envs.core.progress.RouteProgress` (route, goal index,
    path), ``env.world`` the :class:`~socnav_envs.core.world.World`.

    ## Version History
    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}
    #: Scenario fixed by a registered subclass (``None``: taken from the config).
    scenario_name: str | None = None

    def __init__(
        self,
        config: EnvConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        values = config_values(config, kwargs)
        if self.scenario_name is not None:
            if values.get("scenario", self.scenario_name) != self.scenario_name:
                raise ValueError(
                    f"{type(self).__name__} is the {self.scenario_name!r} scenario; "
                    f"got scenario={values['scenario']!r} (use SocNavEnv for another)"
                )
            values["scenario"] = self.scenario_name
        # The scenario's own defaults (crowd size, time limit, ...) for the fields not given.
        values = {**scenario_defaults(values.get("scenario", EnvConfig.scenario)), **values}
        self.config = cfg = EnvConfig.from_dict(values)
        self._set_render_mode(render_mode)
        self.episode = Episode(cfg)
        self.world, self.scenario = self.episode.world, self.episode.scenario
        self.kinematics = self.episode.robot_kinematics
        self.action_space = action_space(self.kinematics)
        # At least one (padded) slot, so that a crowd-free env still has a valid Dict space.
        self.num_slots = n = max(cfg.max_humans, 1)
        self.observation_space = dict_space(n) if cfg.observation == "dict" else flat_space(n)
        #: The robot's sensor (``None``: it observes every present human exactly).
        # Its walls: the config's obstacles and the scenario's (the world holds both).
        self.sensor = None if cfg.sensor is None else Sensor(cfg.sensor, self.world.obstacles)
        self._sensor_seed = 0
        #: Humans the last committed observation shows (``None`` before a reset).
        self.visible_humans: np.ndarray | None = None
        self._needs_reset = True

    @property
    def progress(self) -> RouteProgress:
        """The robot's route progress this episode (route, goal index, path, reach points)."""
        if not self.episode.progress:
            raise RuntimeError("call reset() before reading progress")
        return self.episode.progress[0]

    # ------------------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        ep = self.episode
        ep.reset(self.np_random, options)
        if self.sensor is not None:  # after the crowd's draws, without advancing np_random
            self._sensor_seed = Sensor.episode_seed(self.np_random)
        self.last_reward = 0.0
        self._needs_reset = False
        w = self.world
        obs, self.visible_humans = self._observation(
            w.positions, w.velocities, 0, w.robot_headings[0], 0
        )
        info = {"num_humans": ep.num_humans, "human_policies": tuple(ep.human_policy_names)}
        if self.sensor is not None:
            info["num_visible"] = int(self.visible_humans.sum())
        if self.config.context_shift:
            info["context_phase"] = ep.context_phase
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _observation(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        goal_index: int,
        theta,
        step: int,
        present: np.ndarray | None = None,
    ):
        """Observation of a state and the humans it shows ((n,) bool); the arguments are
        :meth:`_view`'s."""
        view, visible = self._view(positions, velocities, goal_index, theta, step, present)
        return self._build_observation(view), visible

    def _build_observation(self, view: ObservationView):
        """The observation of a view (:func:`~socnav_envs.observations.robot_observation`;
        compiled when the world's step is, the same bytes)."""
        return robot_observation(
            self.config.observation, self.num_slots, *view, compiled=self.world.compiled
        )

    def _view(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        goal_index: int,
        theta,
        step: int,
        present: np.ndarray | None = None,
    ) -> tuple[ObservationView, np.ndarray]:
        """What the robot sees of a state (the inputs of its observation) and the humans it
        shows ((n,) bool). ``theta``: the unicycle's heading, or for a holonomic robot its last
        direction of motion; ``step``: the control step whose end the state is (the sensor's
        draws depend on it); ``present``: the humans in the scene then (default: now,
        ``Episode.human_present``)."""
        cfg = self.config
        ep = self.episode
        present = ep.human_present if present is None else present
        radii = self.world.radii
        if self.sensor is not None:
            seen = self.sensor.detect(
                self._sensor_seed, step, 0, positions[0], theta,
                positions[1:], velocities[1:], radii[1:], present,
            )  # fmt: skip
            visible = shown = seen.visible
            positions = np.concatenate([positions[:1], seen.positions])
            velocities = np.concatenate([velocities[:1], seen.velocities])
        else:
            # Everyone is there unless a replay crowd parks someone (the cheapest full check).
            visible = present
            shown = None if np.count_nonzero(present) == len(present) else present
        view = ObservationView(
            positions,
            velocities,
            radii,
            ep.progress[0].goal(goal_index),
            cfg.world.robot_v_pref_mps,
            theta,
            shown,
        )
        return view, visible

    # ------------------------------------------------------------------------------ step
    def _transitions(self, actions, single: bool = False) -> list[Transition]:
        """The transitions of a batch of candidate actions (``single``: exactly one action of
        the action space's own shape, as ``step`` takes)."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step() or peek()")
        vel, headings = self.kinematics.action_velocities(
            actions, self.world.robot_headings[0], single=single
        )
        return self.episode.simulate(vel[:, None, :], headings[:, None])

    def _candidate_observation(self, tr: Transition, step: int):
        """The observation after transition ``tr`` (ending control step ``step``) and the
        humans it shows; changes nothing."""
        view, visible = self._candidate_view(tr, step)
        return self._build_observation(view), visible

    def _candidate_view(self, tr: Transition, step: int) -> tuple[ObservationView, np.ndarray]:
        """:meth:`_candidate_observation`'s inputs (the view) instead of the observation."""
        out = tr.outcome
        return self._view(
            out.positions, out.velocities, tr.agents[0].goal_index, out.robot_headings[0], step,
            tr.human_present,
        )  # fmt: skip

    def step(self, action) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        (tr,) = self._transitions(action, single=True)
        return self.commit_step(tr)

    @property
    def needs_reset(self) -> bool:
        """Whether the env must be reset before it steps again: before the first
        :meth:`reset`, and once an episode has ended (terminated or truncated) until the next
        reset. :meth:`step`, :meth:`peek` and :meth:`commit_step` raise ``RuntimeError`` then;
        the state stays readable (:meth:`query_state`) once an episode has begun."""
        return self._needs_reset

    def commit_step(
        self, transition: Transition, observe: bool = True
    ) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Commit one simulated transition of the current state and return what ``step``
        returns for it.

        ``step(a)`` is ``commit_step(t)`` for the transition ``t`` of action ``a``; a batched
        driver (the native vector env) simulates many episodes' transitions at once
        (:func:`~socnav_envs.core.episode.simulate_episodes` on :attr:`episode`) and commits
        each world's through this method, so every face of the episode takes the same path.

        Args:
            transition: a :class:`~socnav_envs.core.episode.Transition` of :attr:`episode`'s
                current state (``episode.simulate``, ``simulate_episodes``).
            observe: ``False`` returns the observation's inputs, an
                :class:`~socnav_envs.observations.ObservationView`, in the observation's place
                (``robot_observation(layout, num_slots, *view)`` is the observation; the
                vector env builds all its worlds' at once with
                :func:`~socnav_envs.observations.stack_robot_observations`).

        Returns:
            ``(observation, reward, terminated, truncated, info)``, exactly as :meth:`step`.
            Once the episode has ended the env :attr:`needs_reset`.

        Raises:
            RuntimeError: the env needs a reset (:attr:`needs_reset`).
            ValueError: the transition is not one of the current state (a stale one, or one
                already committed).
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before step() or commit_step()")
        robot = transition.agents[0]
        self.episode.commit(transition)
        self.last_reward = robot.reward
        obs, self.visible_humans = self._candidate_view(transition, self.episode.steps)
        if observe:
            obs = self._build_observation(obs)
        info = self._step_info(robot)
        if robot.terminated or robot.truncated:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return obs, robot.reward, robot.terminated, robot.truncated, info

    def _step_info(self, robot) -> dict[str, Any]:
        """The ``info`` of a committed step whose robot share is ``robot`` (an ``AgentStep``)."""
        info = RouteProgress.info(robot)
        if self.config.context_shift:
            info["context_phase"] = self.episode.context_phase
        if self.sensor is not None:
            info["num_visible"] = int(self.visible_humans.sum())
        if robot.terminated or robot.truncated:
            metrics = self.episode_metrics()
            info["metrics"] = metrics
            info["is_success"] = metrics["success"]
        return info

    def episode_metrics(self) -> dict[str, Any]:
        """Metrics of the episode so far (complete once it has ended); changes nothing."""
        return self.episode.metrics(0)

    def peek(self, actions: Sequence | np.ndarray):
        """Step each candidate action from the current state without changing the env.

        Humans move by their real policies (their desired velocities do not depend on the
        robot's next action, only on its current state), and contacts are resolved as in
        :meth:`step`.

        Args:
            actions: a batch of B actions (ints for discrete spaces, (B, 2) for continuous).

        Returns:
            ``(observations, rewards, terminated, truncated, infos)``: observations stacked
            along a leading batch axis (a dict of arrays, or a (B, D) array for ``"flat"``),
            float64 (B,) rewards, bool (B,) flags and a list of B info dicts.

        Raises:
            ValueError: an empty batch (B = 0).
        """
        if np.size(actions) == 0:
            raise ValueError(
                f"peek needs at least one candidate action, got an empty batch {actions!r}"
            )
        transitions = self._transitions(actions)
        step = self.episode.steps + 1
        seen = [self._candidate_observation(tr, step) for tr in transitions]
        obs = stack_observations([o for o, _ in seen], self.config.observation)
        robots = [t.agents[0] for t in transitions]
        infos = [RouteProgress.info(r) for r in robots]
        if self.sensor is not None:
            for info, (_, visible) in zip(infos, seen):
                info["num_visible"] = int(visible.sum())
        return (
            obs,
            np.array([r.reward for r in robots]),
            np.array([r.terminated for r in robots]),
            np.array([r.truncated for r in robots]),
            infos,
        )

    def human_step_velocities(self) -> np.ndarray:
        """The velocities (num_slots, 2) at which the humans will move in the coming step
        unless something touches: their policies' desired velocities for the current state,
        the very ones ``step`` and ``peek`` use (computed once per state), in the
        observation's human slots (zero rows for padded slots). Changes nothing; SARL's
        ``query_env`` lookahead moves the humans with them (CrowdNav's ``query_env``).
        Readable from the first reset on, also once the episode has ended (a vector env's
        world that waits for its next-step autoreset is still looked at)."""
        if not self.episode.progress:
            raise RuntimeError("call reset() before human_step_velocities()")
        velocities = self.episode.human_velocities()
        out = np.zeros((self.num_slots, 2))
        out[: len(velocities)] = velocities
        return out

    def query_state(self) -> dict[str, Any]:
        """What a privileged (``query_env``) lookahead reads of the current state, in one call
        (one round trip from a subprocess): ``velocities`` (:meth:`human_step_velocities`),
        ``robot`` (4,) float32 px, py, vx, vy of the robot, ``humans`` (num_slots, 4) float32
        px, py, vx, vy of each slot's human (zero rows for padded slots), ``shown`` (num_slots,)
        bool the slots the current observation holds (:attr:`visible_humans`), and ``noise``:
        the sensor's σ of the shown rows, ``(position_noise_m, velocity_noise_mps)`` (0, 0
        without a sensor: the rows are these world rows rounded to float32). SARL checks with
        it that an observation comes from this state. Changes nothing."""
        velocities = self.human_step_velocities()
        w, n = self.world, self.num_slots
        humans = np.zeros((n, 4), dtype=np.float32)
        k = len(w.positions) - 1
        humans[:k, 0:2] = w.positions[1:]
        humans[:k, 2:4] = w.velocities[1:]
        shown = np.zeros(n, dtype=bool)
        shown[:k] = self.visible_humans
        sensor = self.config.sensor
        noise = (0.0, 0.0)
        if sensor is not None:
            noise = (sensor.position_noise_m, sensor.velocity_noise_mps)
        robot = np.array([*w.positions[0], *w.velocities[0]], dtype=np.float32)
        return {
            "velocities": velocities,
            "robot": robot,
            "humans": humans,
            "shown": shown,
            "noise": noise,
        }

    # ------------------------------------------------------------------------------ render
    def _sensor_fields(self) -> dict[str, Any]:
        """The :class:`RenderState` fields of the sensor (none when it is off)."""
        if self.sensor is None:
            return {}
        cfg = self.sensor.config
        return {
            "sensor_range_m": cfg.range_m,
            "sensor_fov_rad": cfg.fov_rad,
            "human_detected": self.visible_humans[self.episode.human_present],
        }

    def render_state(self):
        """The :class:`~socnav_envs.rendering.state.RenderState` of the current frame."""
        from socnav_envs.rendering.state import RenderState

        progress = self.progress
        d_min = progress.step_min_distances[-1] if progress.step_min_distances else float("inf")
        num_goals = progress.num_goals
        return RenderState(
            **self._scene_fields(),
            **self._sensor_fields(),
            robot_routes=(np.vstack([progress.route_start[None], progress.route_goals]),),
            robot_goal_index=np.array([progress.goal_index]),
            robot_collided=np.array([progress.collided]),
            robot_names=("robot",),
            text={
                "reward": f"{self.last_reward:+.3f}",
                "min dist": "-" if not np.isfinite(d_min) else f"{d_min:.2f} m",
                "goal": f"{min(progress.goal_index + 1, num_goals)}/{num_goals}",
            },
        )
