"""ORCA humans through ``pyrvo`` (RVO2).

ONE ``RVOSimulator`` per episode holds every human (whatever policy drives it, so ORCA humans
avoid all of them), the robot when it is visible, and any extra visible agents, plus the static
obstacles. Each step the simulator's agent positions and velocities are overwritten from the
world state, so its result depends on the state alone (no drift from pymunk contacts, and a pure
function as the :class:`HumanPolicy` contract requires). CrowdNav instead builds a new simulator
per human per step, which makes a step cost quadratic in the crowd size.

With ``OrcaConfig(backend="numba")`` no simulator is built: the same update runs in
:mod:`socnav_envs.humans.orca_kernel` (RVO2 ported to Numba, bit-identical to ``pyrvo``), on
the same state, with RVO2's k-d tree agent order carried from step to step as the simulator
carries it. ``numba`` is imported only then.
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
        self.sim: pyrvo.RVOSimulator | _KernelSim | None = None

    def reset(self, state: CrowdState, indices: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(state, indices, rng)
        self.sim = self._build(state)

    def _build(self, state: CrowdState) -> pyrvo.RVOSimulator | _KernelSim:
        cfg = self.config
        if cfg.backend == "numba":
            sim = _KernelSim(cfg, state)
            self._num_agents = sim.num_agents
            return sim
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
        if isinstance(sim, _KernelSim):
            return sim.velocities(state, idx, agent_pos, agent_vel)
        pref = _preferred_velocities(state, idx)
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


def _preferred_velocities(state: CrowdState, idx: np.ndarray) -> np.ndarray:
    """The humans' preferred velocities: towards the goal for the driven humans ``idx``, the
    current velocity for the others."""
    if len(idx) == state.num_humans:  # ORCA drives the whole crowd: no gather/scatter
        return goal_velocity(state.positions, state.goals, state.v_pref, state.time_step_s)
    pref = state.velocities.copy()
    pref[idx] = goal_velocity(
        state.positions[idx], state.goals[idx], state.v_pref[idx], state.time_step_s
    )
    return pref


class _KernelSim:
    """What an RVO2 simulator holds, as the compiled kernel's arrays (float32 as RVO2 stores
    them): the agents' radii and speed limits, the parameters and the processed obstacles, all
    fixed when it is built, and RVO2's k-d tree agent order, carried between steps."""

    def __init__(self, cfg: OrcaConfig, state: CrowdState) -> None:
        from socnav_envs.humans import orca_jit, orca_kernel  # import numba

        self._kernel = orca_jit.crowd_velocities
        _, _, agent_radii = state.visible_agents()
        # The same float64 sums as the pyrvo path (radius + pad + safety), then RVO2's float.
        radii = [float(r) + RADIUS_PAD_M + cfg.safety_space_m for r in state.radii]
        radii += [float(r) + RADIUS_PAD_M + cfg.safety_space_m for r in agent_radii]
        self.radii = np.array(radii, dtype=np.float32)
        speeds = [float(v) for v in state.v_pref] + [10.0] * len(agent_radii)
        self.max_speeds = np.array(speeds, dtype=np.float32)
        self.num_agents = len(radii)
        self.order = np.arange(self.num_agents, dtype=np.int64)
        self._buffers = np.empty((3, self.num_agents, 2), dtype=np.float32)
        self.params = np.array(
            [cfg.neighbor_dist_m, cfg.time_horizon_s, cfg.time_horizon_obst_s, state.time_step_s],
            dtype=np.float32,
        )
        self.max_neighbors = int(cfg.max_neighbors)
        obstacles = orca_kernel.build_obstacles(state.obstacles if state.obstacles else ())
        self.obstacles = (obstacles.vertices, obstacles.links, obstacles.tree, obstacles.root)

    def velocities(
        self, state: CrowdState, idx: np.ndarray, agent_pos: np.ndarray, agent_vel: np.ndarray
    ) -> np.ndarray:
        return self._kernel(
            state.positions, state.velocities, _preferred_velocities(state, idx), agent_pos,
            agent_vel, self._buffers, self.radii, self.max_speeds, self.order, idx, self.params,
            self.max_neighbors, *self.obstacles,
        )  # fmt: skip
