"""Baseline robot policies: ORCA (RVO2 through ``pyrvo``), the social-force model and
straight-to-goal.

Each computes a desired world-frame velocity from the observation alone and turn it into an
action of the env's own action space:

* ``action_type="continuous"`` (holonomic): the exact velocity, through
  :func:`socnav_envs.core.kinematics.disc_to_square`;
* ``action_type="discrete"``: the discrete action whose velocity is nearest (Euclidean) to the
  desired one, among :meth:`RobotKinematics.all_discrete_velocities` of the current heading.

A batch of observations is computed row by row (:meth:`RobotPolicy.desired_velocities`), except
ORCA's on the ``"numba"`` backend (the default), which computes every row's RVO2 step in one
compiled call, and the discrete holonomic actions, chosen for every row at once (one table).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyrvo

from socnav_agents.common.predictor import ObservationPredictor
from socnav_agents.common.preprocessing import env_config
from socnav_envs.core.config import EnvConfig, OrcaConfig
from socnav_envs.core.kinematics import RobotKinematics, disc_to_square
from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.orca import RADIUS_PAD_M
from socnav_envs.humans.simple import goal_velocity
from socnav_envs.humans.social_force import SocialForceConfig, SocialForcePolicy
from socnav_envs.scenarios import static_obstacles


class RobotPolicy(ObservationPredictor):
    """Base of the baselines: desired velocity -> action of the env's action space.

    Args:
        env: a socnav env (or ``VecEnv``) to read the configuration from; or ``None`` and
            ``config`` / defaults.
        config: an :class:`EnvConfig` (used when ``env`` is ``None``).
    """

    #: What the policy acts on (the benchmark's mark): the observation, plus the static map of
    #: the env's config (walls, known to a robot), never the simulator's humans.
    information = "observations"

    def __init__(self, env: Any = None, config: EnvConfig | None = None) -> None:
        cfg = env_config(env) or config or EnvConfig()
        self.config = cfg
        w = cfg.world
        self.time_step_s = w.time_step_s
        self.kinematics = RobotKinematics(
            w.kinematics,
            cfg.action_type,
            w.robot_v_pref_mps,
            w.time_step_s,
            w.unicycle_max_rotation_rad,
        )
        self._discrete = RobotKinematics(
            w.kinematics,
            "discrete",
            w.robot_v_pref_mps,
            w.time_step_s,
            w.unicycle_max_rotation_rad,
        )

    def desired_velocity(self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray):
        """World-frame velocity (2,) for one observation (robot (9,), humans (N, 5), mask)."""
        raise NotImplementedError

    def velocity_to_action(self, velocity: np.ndarray, heading: float):
        v_pref = self.kinematics.v_pref
        if self.config.action_type == "discrete":
            vel, _ = self._discrete.all_discrete_velocities(heading)
            return int(np.argmin(np.sum((vel - velocity) ** 2, axis=1)))
        speed = float(np.linalg.norm(velocity))
        if speed > v_pref:
            velocity = velocity * (v_pref / speed)
            speed = v_pref
        if self.kinematics.kinematics == "holonomic":
            return (disc_to_square(velocity / v_pref) * v_pref).astype(np.float32)
        w_max = self.kinematics.max_angular_speed
        turn = np.arctan2(velocity[1], velocity[0]) - heading if speed > 0 else 0.0
        turn = (turn + np.pi) % (2 * np.pi) - np.pi
        omega = float(np.clip(turn / self.time_step_s, -w_max, w_max))
        return np.array([speed, omega], dtype=np.float32)

    def desired_velocities(self, batch: dict[str, np.ndarray]) -> np.ndarray:
        """World-frame velocities (B, 2) of a checked batch (``robot`` (B, 9), ``humans``
        (B, N, 5), bool ``mask`` (B, N)): :meth:`desired_velocity` of each row."""
        rows = zip(batch["robot"], batch["humans"], batch["mask"])
        return np.array([self.desired_velocity(r, h, m) for r, h, m in rows], dtype=np.float64)

    def velocities_to_actions(self, velocities: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """:meth:`velocity_to_action` of each row (velocities (B, 2), headings (B,)); discrete
        holonomic actions (whose table does not depend on the heading) for all rows at once:
        the same squared distances ``(vx - ax)**2 + (vy - ay)**2`` to each action's velocity
        and the same first-nearest choice as one row at a time."""
        if self.config.action_type == "discrete" and self._discrete.kinematics == "holonomic":
            table, _ = self._discrete.all_discrete_velocities(0.0)
            distance = np.sum((table[None, :, :] - velocities[:, None, :]) ** 2, axis=2)
            return np.argmin(distance, axis=1)
        actions = [self.velocity_to_action(v, float(h)) for v, h in zip(velocities, headings)]
        return np.array(actions)

    def _predict_batch(self, observation, batch, episode_start, deterministic, env) -> np.ndarray:
        """One action per row of the checked batch (SB3's ``predict``, batched in, batched out,
        from :class:`~socnav_agents.common.predictor.ObservationPredictor`); ``episode_start``,
        ``deterministic`` and ``env`` are accepted for the built-ins' common signature and
        ignored (observation-only, deterministic)."""
        velocities = self.desired_velocities(batch)
        return self.velocities_to_actions(velocities, batch["robot"][:, 8])


class GoalSeekingPolicy(RobotPolicy):
    """Straight to the current goal at v_pref, ignoring the crowd."""

    def desired_velocity(self, robot, humans, mask):
        return goal_velocity(robot[None, 0:2], robot[None, 5:7], robot[None, 7], self.time_step_s)[
            0
        ]


class ORCAPolicy(RobotPolicy):
    """The robot driven by ORCA, as CrowdNav's ``orca`` robot policy.

    Each observation is one new RVO2 simulator holding the robot (preferred velocity straight to
    its goal at v_pref) and the observed humans (preferred velocity = observed velocity), with
    the human ORCA model's parameters and radius padding
    (:data:`socnav_envs.humans.orca.RADIUS_PAD_M`) and the env's static obstacles (its config's
    and its scenario's walls, :func:`~socnav_envs.scenarios.static_obstacles`); its step gives
    the robot's new velocity. ``orca.backend`` picks how: ``"numba"`` (the default) steps every
    observation of a batch in one call of the compiled RVO2 port
    (:func:`socnav_envs.humans.orca_kernel.orca_velocities_batch`, bit-identical to ``pyrvo``),
    ``"pyrvo"`` builds a ``pyrvo`` simulator per observation (:meth:`desired_velocity`, the
    reference); both give the same velocities, bit for bit.

    Args:
        env: as :class:`RobotPolicy`.
        config: as :class:`RobotPolicy`.
        orca: ORCA parameters (default: the env's ``orca`` config, CrowdNav's values).
        safety_space_m: extra radius around the robot.
    """

    def __init__(
        self,
        env: Any = None,
        config: EnvConfig | None = None,
        orca: OrcaConfig | None = None,
        safety_space_m: float = 0.0,
    ) -> None:
        super().__init__(env, config)
        self.orca = orca or self.config.orca
        self.safety_space_m = float(safety_space_m)
        self._obstacles = static_obstacles(self.config)
        self._kernel: tuple | None = None  # (params, obstacles, {B: packed obstacles})

    def desired_velocities(self, batch: dict[str, np.ndarray]) -> np.ndarray:
        """The robot's new velocity (B, 2) for each row of a checked batch: with the ``"numba"``
        backend one call of the compiled RVO2 step over B simulators (world b: the robot, then
        row b's observed humans in slot order, each agent's float64 inputs computed as
        :meth:`desired_velocity` computes them and rounded to RVO2's float32), else
        :meth:`desired_velocity` of each row."""
        if self.orca.backend != "numba":
            return super().desired_velocities(batch)
        from socnav_envs.humans import orca_kernel  # imports numba (on first use only)

        if self._kernel is None:
            o = self.orca
            params = [o.neighbor_dist_m, o.time_horizon_s, o.time_horizon_obst_s, self.time_step_s]
            obstacles = orca_kernel.build_obstacles(self._obstacles)
            self._kernel = (np.array(params, dtype=np.float32), obstacles, {})
        params, obstacles, packs = self._kernel
        robot, humans, mask = batch["robot"], batch["humans"], batch["mask"]
        b = len(robot)
        seen = humans[mask]  # every row's observed humans, row after row, in slot order
        agent_start = np.zeros(b + 1, dtype=np.int64)
        np.cumsum(np.count_nonzero(mask, axis=1) + 1, out=agent_start[1:])
        robot_rows = agent_start[:-1]
        human_rows = np.ones(agent_start[-1], dtype=bool)
        human_rows[robot_rows] = False
        pos = np.empty((agent_start[-1], 2), dtype=np.float32)
        vel = np.empty_like(pos)
        pref = np.empty_like(pos)
        radii = np.empty(agent_start[-1], dtype=np.float32)
        max_speeds = np.empty_like(radii)
        pos[robot_rows], pos[human_rows] = robot[:, 0:2], seen[:, 0:2]
        vel[robot_rows], vel[human_rows] = robot[:, 2:4], seen[:, 2:4]
        goal = goal_velocity(robot[:, 0:2], robot[:, 5:7], robot[:, 7], self.time_step_s)
        pref[robot_rows], pref[human_rows] = goal, seen[:, 2:4]
        radii[robot_rows] = (robot[:, 4] + self.safety_space_m) + RADIUS_PAD_M
        radii[human_rows] = seen[:, 4] + RADIUS_PAD_M
        max_speeds[robot_rows] = robot[:, 7]
        max_speeds[human_rows] = np.maximum(np.hypot(seen[:, 2], seen[:, 3]), 1.0)
        # A new simulator per row: RVO2's k-d tree order starts as the agents' own order.
        order = np.arange(agent_start[-1], dtype=np.int64)
        order -= np.repeat(robot_rows, np.diff(agent_start))
        if b not in packs:
            packs[b] = orca_kernel.pack_obstacles([obstacles] * b)
        out = orca_kernel.orca_velocities_batch(
            pos, vel, pref, radii, max_speeds, order, agent_start, np.zeros(b, dtype=np.int64),
            np.arange(b + 1, dtype=np.int64), params, self.orca.max_neighbors, packs[b],
        )  # fmt: skip
        return out.astype(np.float64)

    def desired_velocity(self, robot, humans, mask):
        o = self.orca
        dt = self.time_step_s
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(dt)
        sim.set_agent_defaults(
            o.neighbor_dist_m, o.max_neighbors, o.time_horizon_s, o.time_horizon_obst_s, 0.3, 1.0
        )
        pref = goal_velocity(robot[None, 0:2], robot[None, 5:7], robot[None, 7], dt)[0]
        agents = [(robot[0:2], robot[2:4], pref, robot[4] + self.safety_space_m, robot[7])]
        for h in humans[mask]:
            agents.append((h[0:2], h[2:4], h[2:4], h[4], max(float(np.hypot(h[2], h[3])), 1.0)))
        for p, v, pv, r, vmax in agents:
            i = sim.add_agent(
                (float(p[0]), float(p[1])),
                o.neighbor_dist_m,
                o.max_neighbors,
                o.time_horizon_s,
                o.time_horizon_obst_s,
                float(r) + RADIUS_PAD_M,
                float(vmax),
            )
            sim.set_agent_velocity(i, (float(v[0]), float(v[1])))
            sim.set_agent_pref_velocity(i, (float(pv[0]), float(pv[1])))
        for poly in self._obstacles:
            sim.add_obstacle([(float(x), float(y)) for x, y in poly])
        if self._obstacles:
            sim.process_obstacles()
        sim.do_step()
        v = sim.get_agent_velocity(0)
        return np.array([v.x, v.y], dtype=np.float64)


#: The robot's own social-force settings over the env's: it heads for its goal at full speed
#: until the goal counts as reached (the human model's braking radius and its "stop when
#: arrived" rule would freeze the robot outside the goal's 0.3 m radius), and never wants to go
#: faster than v_pref (its action space's limit).
ROBOT_SOCIAL_FORCE = {"goal_threshold_m": 0.0, "stop_distance_m": 0.0, "max_speed_multiplier": 1.0}


class SocialForceRobotPolicy(RobotPolicy):
    """The robot driven by the social-force model (Helbing & Molnár 1995, with Moussaïd et al.
    2009's pedestrian interaction), the env's human model applied to the robot.

    Each call builds a :class:`~socnav_envs.humans.base.CrowdState` of the robot and the
    observed humans and asks :class:`~socnav_envs.humans.social_force.SocialForcePolicy` for the
    robot's desired velocity: relaxation towards v_pref · unit(goal − p), repulsion from every
    observed human (positions and velocities from the observation) and from the static
    obstacles of the env (its config's and its scenario's walls,
    :func:`~socnav_envs.scenarios.static_obstacles`), one step ``v + Δt·F``. The model's
    parameters are the env's ``social_force`` config with :data:`ROBOT_SOCIAL_FORCE` on top.
    Observation-only (plus the static map, as ORCA's).

    Args:
        env: as :class:`RobotPolicy`.
        config: as :class:`RobotPolicy`.
    """

    def __init__(self, env: Any = None, config: EnvConfig | None = None) -> None:
        super().__init__(env, config)
        sf = SocialForceConfig.from_dict({**self.config.social_force, **ROBOT_SOCIAL_FORCE})
        self._model = SocialForcePolicy(sf)
        self._model.indices = np.zeros(1, dtype=np.int64)
        self._obstacles = static_obstacles(self.config)

    def desired_velocity(self, robot, humans, mask):
        crowd = np.asarray(humans, dtype=np.float64)[np.asarray(mask, dtype=bool)]
        robot = np.asarray(robot, dtype=np.float64)
        positions = np.vstack([robot[None, 0:2], crowd[:, 0:2]])
        w = self.config.world
        state = CrowdState(
            positions=positions,
            velocities=np.vstack([robot[None, 2:4], crowd[:, 2:4]]),
            # Only the robot's goal enters its force; the humans' rows are placeholders.
            goals=np.vstack([robot[None, 5:7], crowd[:, 0:2]]),
            radii=np.concatenate([[robot[4]], crowd[:, 4]]),
            v_pref=np.concatenate([[robot[7]], np.full(len(crowd), w.human_v_pref_mps)]),
            robot_position=robot[0:2],
            robot_velocity=robot[2:4],
            robot_radius=float(robot[4]),
            robot_visible=False,  # the robot is row 0 of the crowd itself
            obstacles=self._obstacles,
            time_step_s=self.time_step_s,
        )
        return np.asarray(self._model.velocities(state), dtype=np.float64)[0]
