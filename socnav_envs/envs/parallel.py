"""The multi-robot crowd-navigation env (PettingZoo ``ParallelEnv``) on the same simulator.

The R = k face of the episode core :class:`~socnav_envs.core.episode.Episode`, of which
:class:`~socnav_envs.envs.socnav_env.SocNavEnv` is the R = 1 face: the same world, crowd,
route progress, rewards and metrics; this module adds only the agents, their spaces,
observations and infos. With ``num_robots=1`` an episode is bit-identical to the single-robot
env's.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from socnav_envs.core.config import ConfigError, EnvConfig, config_values
from socnav_envs.core.episode import Episode, Transition
from socnav_envs.core.progress import RouteProgress
from socnav_envs.core.sensor import Sensor
from socnav_envs.envs.render_mixin import RenderMixin
from socnav_envs.observations import OBS_BOUND, action_space, agent_observation, dict_space
from socnav_envs.scenarios import scenario_name

#: Columns of one body's row in :meth:`MultiRobotEnv.state`.
STATE_FIELDS = ("px", "py", "vx", "vy", "radius", "gx", "gy", "is_robot", "is_agent")
#: The env's own keywords (every other keyword is an :class:`EnvConfig` field).
OWN_KWARGS = ("num_robots", "learnable_humans", "config", "render_mode")
#: Most robots in one world: every robot's observation holds every other body, so a step costs
#: R x (R + humans) rows (and the built-in arenas cannot place more than a few dozen bodies);
#: a typo such as ``num_robots=10**6`` fails here instead of in a MemoryError.
MAX_ROBOTS = 100


class MultiRobotEnv(RenderMixin, ParallelEnv):
    """Several robots, each its own agent, cross a crowd of simulated humans.

    ## Description
    ``num_robots`` robots (agents ``robot_0`` … ``robot_{R-1}``) share one world with the crowd.
    Robot 0 has the single-robot env's route ((0, −4) → (0, 4), or the multi-goal route);
    robot k has it rotated by 2πk/R about the arena centre, so the robots cross the crowd and
    each other. Humans (ORCA, social force, linear or static, alone or mixed) perceive every
    robot (``robot_visible``). The physics, human models, scenarios, rewards and metrics are
    the single-robot env's own code (:class:`~socnav_envs.envs.socnav_env.SocNavEnv`).
    With ``learnable_humans`` some or all humans become agents too (``human_0`` …), driven by
    actions instead of a human model; scripted humans avoid them like any other human.

    ## Action Space
    Robots: the single-robot env's (``Discrete(80)`` holonomic, ``Discrete(81)`` unicycle, or
    the continuous Boxes). Learnable humans: holonomic at the human preferred speed (the same
    ``Discrete(80)`` / Box as a holonomic robot when both speeds are 1 m/s). Actions of agents
    that have already left are ignored; a missing action of a live agent, an unknown agent
    name or an action outside the space raises ``ValueError``.

    ## Observation Space
    Per agent, the single-robot format over N = num_robots − 1 + max humans crowd slots plus a
    type flag. ``Dict`` (default):

    | key | shape | content (units) |
    |---|---|---|
    | ``robot`` | (9,) | this agent: px, py, vx, vy, radius, gx, gy, v_pref, θ (m, m/s, rad) |
    | ``humans`` | (N, 5) | every other body: px, py, vx, vy, radius (zeros when padded) |
    | ``mask`` | (N,) | 1 for a real entry, 0 for padding |
    | ``is_robot`` | (N,) | 1 where the entry is another robot, 0 for a human |

    A robot sees the other robots first (in index order), then every human; a learnable human
    sees every robot, then the other humans. Agents that have left stay in the world (at rest)
    and in the others' observations. ``robot``, ``humans`` and ``mask`` are exactly the
    single-agent format, so :func:`socnav_envs.observations.joint_state` applies unchanged.
    ``observation="flat"``: ``Box(9 + 7N)`` = robot, humans (row-major), mask, is_robot.
    With ``sensor=`` (:class:`~socnav_envs.core.sensor.SensorConfig`) each agent observes
    through its own sensor, from its centre along its heading, every other body (robots too) a
    candidate and an occluder; an unseen entry is padding (mask, row and ``is_robot`` 0), and
    ``info[agent]["num_visible"]`` counts the entries shown. Humans not in the scene
    (``Episode.human_present``) are hidden with the sensor off too.

    ## Rewards
    Each agent gets the single-robot reward (``reward="paper"`` or ``"crowdnav"``) for its own
    step: collision (touching a human, robot or obstacle), goal (d_plan/d_real of its segment)
    and discomfort (d_min < d_c, with d_min its minimum edge-to-edge distance to any other body,
    robots included). Learnable humans get the same terms towards their own goals. Terms in
    ``info[agent]["rewards"]``.

    ## Starting State
    Robots at rest at their route starts, heading to their first goals; the scenario places the
    humans away from every robot start and first goal. A learnable human's route is its sampled
    goal, then back to its start and so on (when ``humans_return``), as many goals as the robot
    route has (so it keeps walking as long as the robots); otherwise its one goal.

    ## Episode End
    An agent *terminates* when it collides or reaches its last goal and *truncates* at the time
    limit (25 s per route goal); it then leaves ``agents`` (and stays in the world at rest,
    still an obstacle). The episode ends when all agents have left. ``info[agent]`` holds the
    single-agent step entries (``min_distance_m``, ``collision``, ``reached_goal``,
    ``goal_index``, ``time_s``, ``rewards``), robots also ``collided_with_robot``; when the agent
    leaves, ``metrics`` (the single-agent metrics) and ``is_success``. :meth:`state` is the
    global view for centralised critics: one row per body (robots, then humans, padded to the
    maximum) of :data:`STATE_FIELDS`, flattened.

    ## Stepping
    ``step(actions)`` simulates the agents' transition (``episode.simulate``) and commits it
    with ``commit_step(transition)``, the public commit step it shares in shape with
    :class:`~socnav_envs.envs.socnav_env.SocNavEnv` (same returns as ``step``; a transition
    that is stale or lacks a live agent's step raises ``ValueError``). Once every agent has
    left, ``needs_reset`` is true and ``step`` / ``commit_step`` raise ``RuntimeError`` until
    ``reset``.

    ## Arguments
    ``scenario`` (``"circle"`` (default), ``"square"``, ``"long_multi_goal"``, or the
    Gymnasium family's names), ``num_robots`` (default 3), ``learnable_humans`` (``False``,
    ``True`` = every human, or a count k: humans 0..k−1 are agents, the rest follow
    ``human_policy``), every other :class:`~socnav_envs.core.config.EnvConfig` field as a
    keyword (``num_humans``, ``human_policy``, ``robot_visible``, ``observation``, …) or
    ``config=``; then ``render_mode`` (``"rgb_array"`` or ``"human"``).

    ## Version History
    * v0: initial release.
    """

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 4,
        "name": "multi_robot_v0",
        "is_parallelizable": True,
    }

    def __init__(
        self,
        num_robots: int = 3,
        learnable_humans: bool | int = False,
        config: EnvConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_robots, bool) or not isinstance(num_robots, numbers.Integral):
            raise ValueError(f"num_robots={num_robots!r} must be an int >= 1")
        num_robots = int(num_robots)  # numpy integers are ints
        if num_robots < 1:
            raise ValueError(f"num_robots={num_robots!r} must be an int >= 1")
        if num_robots > MAX_ROBOTS:
            raise ValueError(
                f"num_robots={num_robots!r} exceeds {MAX_ROBOTS}, the most robots in one world "
                "(every robot observes every other body: R x (R + humans) rows per step; see "
                "MAX_ROBOTS)"
            )
        values = config_values(config, kwargs)
        config_keys = sorted(f.name for f in dataclasses.fields(EnvConfig))
        unknown = sorted(set(values) - set(config_keys))
        if unknown:
            raise ConfigError(
                f"unknown MultiRobotEnv keyword(s) {unknown}; valid keys: "
                f"{', '.join(OWN_KWARGS)}, and the EnvConfig keys {', '.join(config_keys)}"
            )
        values["scenario"] = scenario_name(values.get("scenario", "circle"))
        self.config = cfg = EnvConfig.from_dict(values)
        if cfg.context_shift:
            raise ValueError(
                "context_shift is a single-robot option (phases follow the robot's route goals); "
                "the multi-robot env takes context_shift=() only"
            )
        self._set_render_mode(render_mode)
        self.num_robots = num_robots
        low, high = cfg.num_humans_range
        if learnable_humans is True:
            max_learnable = high
        elif learnable_humans is False:
            max_learnable = 0
        elif isinstance(learnable_humans, int) and 0 <= learnable_humans <= low:
            max_learnable = learnable_humans
        else:
            raise ValueError(
                f"learnable_humans={learnable_humans!r} must be True, False or a count in "
                f"[0, {low}] (the smallest number of humans)"
            )
        self.max_learnable = max_learnable
        self.learnable_humans = learnable_humans
        self.episode = ep = Episode(cfg, num_robots, max_learnable)
        self.world, self.scenario, self.routes = ep.world, ep.scenario, ep.routes
        self.possible_agents = [f"robot_{i}" for i in range(num_robots)] + [
            f"human_{j}" for j in range(max_learnable)
        ]
        #: Tracked body (index into the world and the episode's progress) of each agent.
        self._body = {a: b for b, a in enumerate(self.possible_agents)}
        self.num_slots = n = max(num_robots - 1 + cfg.max_humans, 1)
        self._observation_spaces = {a: self._obs_space(n) for a in self.possible_agents}
        self._action_spaces = {
            a: action_space(ep.kinematics(self._body[a])) for a in self.possible_agents
        }
        self.state_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, ((num_robots + cfg.max_humans) * len(STATE_FIELDS),), np.float32
        )
        self.agents: list[str] = []
        self.progress: dict[str, RouteProgress] = {}
        self.np_random, _ = seeding.np_random(None)
        #: Every agent's sensor (``None``: each observes every present body exactly).
        # Its walls: the config's obstacles and the scenario's (the world holds both).
        self.sensor = None if cfg.sensor is None else Sensor(cfg.sensor, self.world.obstacles)
        self._sensor_seed = 0
        #: Per agent, the bodies its last observation shows ((bodies − 1,) bool, the order of
        #: its ``humans`` rows).
        self.visible: dict[str, np.ndarray] = {}
        self._needs_reset = True

    def _obs_space(self, n: int) -> spaces.Space:
        base = dict_space(n)
        if self.config.observation == "dict":
            return spaces.Dict({**base.spaces, "is_robot": spaces.MultiBinary(n)})
        return spaces.Box(-OBS_BOUND, OBS_BOUND, (9 + 7 * n,), np.float32)

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    @property
    def num_learnable(self) -> int:
        """Learnable humans in the current episode."""
        return self.episode.num_learnable

    # ------------------------------------------------------------------------------ reset
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        ep = self.episode
        ep.reset(self.np_random, options, self.learnable_humans)
        if self.sensor is not None:  # after the crowd's draws, without advancing np_random
            self._sensor_seed = Sensor.episode_seed(self.np_random)
        self.agents = self.possible_agents[: ep.num_tracked]
        self.progress = dict(zip(self.agents, ep.progress))
        self.last_rewards = dict.fromkeys(self.agents, 0.0)
        self._needs_reset = False
        self.visible = {}
        obs = {a: self._observation(a) for a in self.agents}
        info = {"num_humans": ep.num_humans, "human_policies": tuple(ep.human_policy_names)}
        infos = {a: dict(info) for a in self.agents}
        if self.sensor is not None:
            for a in self.agents:
                infos[a]["num_visible"] = int(self.visible[a].sum())
        if self.render_mode == "human":
            self.render()
        return obs, infos

    # ------------------------------------------------------------------------------ state
    def _observation(self, agent: str):
        """``agent``'s observation of the current state (through its sensor, if any); the
        bodies it shows go to :attr:`visible`."""
        ep = self.episode
        w = ep.world
        b = self._body[agent]
        positions, velocities = w.positions, w.velocities
        visible = None
        if self.sensor is not None or not ep.human_present.all():
            # Robots and learnable humans are always in the scene; the crowd per human_present.
            present = np.concatenate([np.ones(self.num_robots, dtype=bool), ep.human_present])
            visible = present = np.delete(present, b)
            if self.sensor is not None:
                others = np.delete(np.arange(len(positions)), b)
                seen = self.sensor.detect(
                    self._sensor_seed, ep.steps, b, positions[b], w.robot_headings[b],
                    positions[others], velocities[others], w.radii[others], present,
                )  # fmt: skip
                visible = seen.visible
                positions, velocities = positions.copy(), velocities.copy()
                positions[others], velocities[others] = seen.positions, seen.velocities
            self.visible[agent] = visible
        return agent_observation(
            self.config.observation,
            self.num_slots,
            b,
            self.num_robots,
            positions,
            velocities,
            w.radii,
            self.progress[agent].goal(),
            ep.v_pref(b),
            w.robot_headings[b],
            visible=visible,
        )

    def state(self) -> np.ndarray:
        """Global view: per body (robots, then humans) px, py, vx, vy, radius, gx, gy,
        is_robot, is_agent (1 while a live agent), padded with zero rows, flattened."""
        if not self.progress:
            raise RuntimeError("call reset() before state()")
        w = self.world
        R = self.num_robots
        m = len(w.positions)
        rows = np.zeros((R + self.config.max_humans, len(STATE_FIELDS)), dtype=np.float32)
        rows[:m, 0:2] = w.positions
        rows[:m, 2:4] = w.velocities
        rows[:m, 4] = w.radii
        rows[R:m, 5:7] = self.episode.human_goals
        for agent, progress in self.progress.items():
            rows[self._body[agent], 5:7] = progress.goal()
        rows[:R, 7] = 1.0
        for agent in self.agents:
            rows[self._body[agent], 8] = 1.0
        return rows.reshape(-1)

    # ------------------------------------------------------------------------------ step
    def _check_actions(self, actions: Mapping[str, Any]) -> None:
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions)}")
        unknown = sorted(set(actions) - set(self.possible_agents))
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown}; agents: {self.possible_agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}; live: {self.agents}")

    @property
    def needs_reset(self) -> bool:
        """Whether the env must be reset before it steps again: before the first
        :meth:`reset`, and once every agent has left, until the next reset."""
        return self._needs_reset

    def step(self, actions: Mapping[str, Any]):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        self._check_actions(actions)
        ep, w = self.episode, self.world
        T = ep.num_tracked  # robots and learnable humans: the world's tracked bodies
        velocities = np.zeros((T, 2))
        headings = w.robot_headings.copy()
        live = [False] * T
        for agent in self.agents:
            b = self._body[agent]
            try:
                vel, heading = ep.kinematics(b).action_velocities(
                    actions[agent], headings[b], single=True
                )
            except ValueError as e:
                raise ValueError(f"{agent}: {e}") from e
            velocities[b], headings[b] = vel[0], heading[0]
            live[b] = True
        (tr,) = ep.simulate(velocities[None], headings[None], live)
        return self.commit_step(tr)

    def commit_step(self, transition: Transition):
        """Commit one simulated transition of the current state and return what ``step``
        returns for it: ``(observations, rewards, terminated, truncated, infos)``, dicts over
        the agents that were live before it (``step(actions)`` is ``commit_step(t)`` for the
        transition ``t`` of the actions; :class:`SocNavEnv`'s ``commit_step`` is the same
        step of the one-robot face). Agents that end leave :attr:`agents`; once none is
        left the env needs a reset.

        Raises:
            RuntimeError: the env needs a reset.
            ValueError: the transition has no step for a live agent, or is not one of the
                current state (stale, or already committed).
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before step() or commit_step()")
        ep = self.episode
        steps = transition.agents
        missing = [
            a for a in self.agents if len(steps) != ep.num_tracked or steps[self._body[a]] is None
        ]
        if missing:
            raise ValueError(
                f"the transition has no step for live agent(s) {missing}: simulate it with "
                f"every live agent (live: {self.agents})"
            )
        ep.commit(transition)
        outcome = transition.outcome
        obs, rewards, terminated, truncated, infos = {}, {}, {}, {}, {}
        for agent in self.agents:
            b = self._body[agent]
            step = transition.agents[b]
            obs[agent] = self._observation(agent)
            rewards[agent] = step.reward
            terminated[agent] = step.terminated
            truncated[agent] = step.truncated
            info = RouteProgress.info(step)
            if self.sensor is not None:
                info["num_visible"] = int(self.visible[agent].sum())
            if b < self.num_robots:
                # With learnable humans the world tracks them like robots: then this flag means
                # "touched another robot or a learnable human".
                info["collided_with_robot"] = bool(outcome.collided_with_robot[b])
            if step.terminated or step.truncated:
                metrics = ep.metrics(b)
                info["metrics"] = metrics
                info["is_success"] = metrics["success"]
            infos[agent] = info
        self.last_rewards = rewards
        self.agents = [a for a in self.agents if not (terminated[a] or truncated[a])]
        if not self.agents:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminated, truncated, infos

    def episode_metrics(self) -> dict[str, dict[str, Any]]:
        """Every agent's metrics so far (complete once the agent has left)."""
        return {a: self.episode.metrics(self._body[a]) for a in self.progress}

    # ------------------------------------------------------------------------------ render
    def render_state(self):
        """The :class:`~socnav_envs.rendering.state.RenderState` of the current frame."""
        from socnav_envs.rendering.state import RenderState

        robots = [f"robot_{i}" for i in range(self.num_robots)]
        live = len(self.agents)
        sensor = {}
        if self.sensor is not None:
            # A human is drawn as detected when some robot's last observation shows it.
            R, n = self.num_robots, self.episode.num_humans
            detected = np.zeros(n, dtype=bool)
            for a in robots:
                b = self._body[a]
                detected |= np.insert(self.visible[a], b, False)[R:]
            cfg = self.sensor.config
            sensor = {
                "sensor_range_m": cfg.range_m,
                "sensor_fov_rad": cfg.fov_rad,
                "human_detected": detected,
            }
        return RenderState(
            **self._scene_fields(),
            **sensor,
            robot_routes=tuple(
                np.vstack([self.progress[a].route_start[None], self.progress[a].route_goals])
                for a in robots
            ),
            robot_goal_index=np.array([self.progress[a].goal_index for a in robots]),
            robot_collided=np.array([self.progress[a].collided for a in robots]),
            robot_names=tuple(robots),
            text={
                "agents": f"{live}/{len(self.progress)} active",
                "reward": " ".join(f"{self.last_rewards.get(a, 0.0):+.2f}" for a in robots),
            },
        )


def record_episode(
    env: MultiRobotEnv,
    path: str | os.PathLike,
    policy: Callable[[str, Any], Any] | None = None,
    seed: int | None = None,
    max_steps: int = 1000,
    fps: float | None = None,
) -> dict[str, Any]:
    """Run one episode of a ``render_mode="rgb_array"`` env and write its frames to ``path``.

    Args:
        env: the parallel env.
        path: ``.mp4`` or ``.gif`` (needs the ``video`` extra).
        policy: ``policy(agent, observation) -> action``; random actions when ``None``.
        seed: reset seed (also seeds the random actions).
        max_steps: stop after this many steps.
        fps: frames per second (default: the env's ``render_fps``).

    Returns:
        ``{"path", "frames", "steps", "metrics"}`` (metrics per agent).
    """
    from socnav_envs.rendering.video import write_video

    if env.render_mode != "rgb_array":
        raise ValueError(f"record_episode needs render_mode='rgb_array', got {env.render_mode!r}")
    obs, _ = env.reset(seed=seed)
    if policy is None:
        for k, agent in enumerate(env.possible_agents):
            env.action_space(agent).seed(None if seed is None else seed + k)
    frames = [env.render()]
    steps = 0
    while env.agents and steps < max_steps:
        actions = {
            a: env.action_space(a).sample() if policy is None else policy(a, obs[a])
            for a in env.agents
        }
        obs, *_ = env.step(actions)
        frames.append(env.render())
        steps += 1
    out = write_video(frames, path, fps=fps or env.metadata["render_fps"])
    return {"path": out, "frames": len(frames), "steps": steps, "metrics": env.episode_metrics()}
