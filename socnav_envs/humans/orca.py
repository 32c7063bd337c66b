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
        self.sim = self._build(state)

    def _build(self, state: CrowdState) -> pyrvo.RVOSimulator:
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
        self._num_agents = state.num_humans + len(agent_pos)
        return sim

    def __getstate__(self) -> dict:
        # The RVO simulator is not picklable; it holds nothing that the state does not, so it
        # is rebuilt from the next state it sees.
        return {k: v for k, v in self.__dict__.items() if k != "sim"}

    def __setstate__(self, values: dict) -> None:
        self.__dict__.update(values)
        self.sim = None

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
        if not hasattr(self, "indices"):
            raise RuntimeError("OrcaPolicy.velocities called before reset")
        if self.sim is None:
            self.sim = self._build(state)
        sim = self.sim
        agent_pos, agent_vel, _ = state.visible_agents()
        n = state.num_humans
        if n + len(agent_pos) != self._num_agents:
            raise ValueError(
                f"crowd changed size since reset: {n + len(agent_pos)} agents, "
                f"expected {self._num_agents}"
            )
        idx = self.indices
        if len(idx) == n:  # ORCA drives the whole crowd (the common case): no gather/scatter
            pref = goal_velocity(state.positions, state.goals, state.v_pref, state.time_step_s)
        else:
            pref = state.velocities.copy()
            pref[idx] = goal_velocity(
                state.positions[idx], state.goals[idx], state.v_pref[idx], state.time_step_s
            )
        set_position, set_velocity = sim.set_agent_position, sim.set_agent_velocity
        set_pref = sim.set_agent_pref_velocity
        # pyrvo takes [x, y] lists directly (cheaper than building tuples).
        rows = zip(state.positions.tolist(), state.velocities.tolist(), pref.tolist())
        for i, (p, v, pv) in enumerate(rows):
            set_position(i, p)
            set_velocity(i, v)
            set_pref(i, pv)
        for k, (p, v) in enumerate(zip(agent_pos.tolist(), agent_vel.tolist()), start=n):
            set_position(k, p)
            set_velocity(k, v)
            set_pref(k, v)
        sim.do_step()
        rows = map(pyrvo.Vector2.to_tuple, map(sim.get_agent_velocity, idx.tolist()))
        return np.array(list(rows), dtype=np.float64).reshape(len(idx), 2)
