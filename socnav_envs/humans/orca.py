"""ORCA humans through ``pyrvo`` (RVO2).

ONE ``RVOSimulator`` per episode holds every human (whatever policy drives it, so ORCA humans
avoid all of them), the robot when it is visible, and any extra visible agents, plus the static
obstacles. Each step the simulator's agent positions and velocities are overwritten from the
world state, so its result depends on the state alone (no drift from pymunk contacts, and a pure
function as the :class:`HumanPolicy` contract requires). CrowdNav instead builds a new simulator
per human per step, which makes a step cost quadratic in the crowd size.
"""

from __future__ import annotations

import numpy as np
import pyrvo

from socnav_envs.core.config import OrcaConfig
from socnav_envs.humans.base import CrowdState, HumanPolicy
from socnav_envs.humans.simple import goal_velocity

#: Added to each agent's radius, as in CrowdNav, so ORCA keeps a sliver of clearance.
RADIUS_PAD_M = 0.01


class OrcaPolicy(HumanPolicy):
    """Optimal Reciprocal Collision Avoidance (van den Berg et al., 2011) for humans.

    Args:
        config: ORCA parameters (CrowdNav defaults).
    """

    name = "orca"

    def __init__(self, config: OrcaConfig | None = None) -> None:
        self.config = config or OrcaConfig()
        self.sim: pyrvo.RVOSimulator | None = None

    def reset(self, state: CrowdState, indices: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(state, indices, rng)
        cfg = self.config
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(state.time_step_s)
        sim.set_agent_defaults(
            cfg.neighbor_dist_m,
            cfg.max_neighbors,
            cfg.time_horizon_s,
            cfg.time_horizon_obst_s,
            0.3,
            1.0,
        )
        for p, r, v in zip(state.positions, state.radii, state.v_pref):
            self._add(sim, p, r, v)
        agent_pos, _, agent_radii = state.visible_agents()
        for p, r in zip(agent_pos, agent_radii):
            # Robots' max speed only bounds ORCA's (ignored) robot velocity.
            self._add(sim, p, r, 10.0)
        for poly in state.obstacles:
            sim.add_obstacle([(float(x), float(y)) for x, y in poly])
        if state.obstacles:
            sim.process_obstacles()
        self.sim = sim
        self._num_agents = state.num_humans + len(agent_pos)

    def _add(self, sim: pyrvo.RVOSimulator, p, radius: float, max_speed: float) -> None:
        cfg = self.config
        sim.add_agent(
            (float(p[0]), float(p[1])),
            cfg.neighbor_dist_m,
            cfg.max_neighbors,
            cfg.time_horizon_s,
            cfg.time_horizon_obst_s,
            float(radius) + RADIUS_PAD_M + cfg.safety_space_m,
            float(max_speed),
        )

    def velocities(self, state: CrowdState) -> np.ndarray:
        sim = self.sim
        if sim is None:
            raise RuntimeError("OrcaPolicy.velocities called before reset")
        agent_pos, agent_vel, _ = state.visible_agents()
        n = state.num_humans
        if n + len(agent_pos) != self._num_agents:
            raise ValueError(
                f"crowd changed size since reset: {n + len(agent_pos)} agents, "
                f"expected {self._num_agents}"
            )
        pref = state.velocities.copy()
        pref[self.indices] = goal_velocity(
            state.positions[self.indices],
            state.goals[self.indices],
            state.v_pref[self.indices],
            state.time_step_s,
        )
        positions = np.vstack([state.positions, agent_pos]).tolist()
        velocities = np.vstack([state.velocities, agent_vel]).tolist()
        prefs = np.vstack([pref, agent_vel]).tolist()
        for i in range(self._num_agents):
            sim.set_agent_position(i, tuple(positions[i]))
            sim.set_agent_velocity(i, tuple(velocities[i]))
            sim.set_agent_pref_velocity(i, tuple(prefs[i]))
        sim.do_step()
        out = np.empty((len(self.indices), 2))
        for k, i in enumerate(self.indices.tolist()):
            v = sim.get_agent_velocity(i)
            out[k, 0] = v.x
            out[k, 1] = v.y
        return out
