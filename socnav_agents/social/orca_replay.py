"""Non-social copies: ORCA agents replaying recorded humans (SOCSARL-OL spec, section 3).

For every recorded human ``i`` of a scene, an ORCA agent (RVO2 via ``pyrvo``) starts at the
human's first position (with the human's first velocity) and is steered to *intermediate
goals*: every 16 steps (4 s) its goal becomes the position the human reaches 16 steps later (the
human's last position near the end of the track). Meanwhile it avoids the **other recorded
humans**, which are moved along their recordings (position and velocity set every step; they do
not react to the copy). The copy runs for as many steps as the human's track, so both yield the
same number of tracklets.

One simulator per scene, "worlds" side by side:
    RVO2 has no per-agent neighbour filter: in one simulator every copy would also avoid the
    other copies (and its own original), which is not the method. Instead each copy lives in its
    own *world*: a translated copy of the scene holding the copy and the recorded humans that
    share its time span. Worlds are laid out on a grid far enough apart (``> neighbor_dist`` plus
    the scene's extent) that no agent ever sees another world, so each copy avoids exactly the
    other recorded humans, all in **one** simulator and one ``do_step`` per time step. A world is
    created when its copy starts and its slot on the grid is reused when the copy ends (agents
    cannot be removed from RVO2: finished agents are parked far away and stop being updated),
    which keeps coordinates small (RVO2 computes in 32-bit floats). Recorded humans get
    ``max_neighbors = 0`` (their own ORCA solution is never used, so they skip the neighbour
    search); only copies search. A recorded human that is not present at a step (before its
    track starts or after it ends) is parked outside every world.

Preferred velocity of a copy, option ``preferred_speed``:
    * ``"constant"`` (default): the ORCA humans of CrowdNav, whose fork is the authors' code base
      (the paper does not state the copies' speed): speed ``v_pref_mps`` = 1 m/s towards the
      goal, slowing down inside the last metre (``(goal - p) · v_pref / max(|goal - p|, 1 m)``),
      RVO2 speed limit ``v_pref``. A copy that is faster than its human waits near each goal; a
      slower one lags behind and cuts towards the next goal.
    * ``"sampled"``: as ``"constant"``, but each copy draws its own preferred speed (and speed
      limit, unless ``max_speed_mps`` is set) uniformly from ``v_pref_range_mps`` — (0.5, 1.5)
      m/s, CrowdNav's ``randomize_attributes`` range — with ``numpy.random.default_rng(seed)``,
      one draw per track in track order. Copies then no longer share one speed.
    * ``"match"``: towards the current goal at the speed that reaches it when the human did,
      ``|goal - p| / time_left``, limited to ``max_speed_mps`` (2 m/s by default). The copy then
      passes through the same way-points at the same times as the human and differs only in
      *how* it gets there (a much harder classification problem, see docs/social.md).

Defaults of the ORCA parameters are CrowdNav's (neighbor_dist 10 m, max_neighbors 10, time
horizons 5 s, radius 0.3 m).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pyrvo

from socnav_agents.social.recordings import Scene, Track
from socnav_agents.social.tracklets import TRACKLET_LENGTH, finite_difference_velocities
from socnav_envs.core.config import config_from_dict

PREFERRED_SPEEDS = ("constant", "sampled", "match")
MATCH_MAX_SPEED_MPS = 2.0


@dataclasses.dataclass(frozen=True)
class OrcaReplayConfig:
    """Parameters of the ORCA copies.

    Attributes:
        goal_interval_steps: steps between goal updates and the look-ahead of each goal (16 =
            4 s at 0.25 s).
        neighbor_dist_m: RVO2 neighbour distance.
        max_neighbors: RVO2 maximum neighbours considered by a copy.
        time_horizon_s: RVO2 time horizon for agents.
        time_horizon_obst_s: RVO2 time horizon for obstacles (none are used).
        radius_m: radius of the copy and of every recorded human.
        max_speed_mps: RVO2 speed limit of the copy; ``None``: ``v_pref_mps`` in ``"constant"``
            mode (CrowdNav), 2 m/s in ``"match"`` mode.
        preferred_speed: ``"constant"`` or ``"match"`` (module docstring).
        v_pref_mps: the preferred speed in ``"constant"`` mode.
        v_pref_range_mps: ``(low, high)`` of the uniform preferred speed in ``"sampled"`` mode.
        seed: seed of the ``"sampled"`` speeds.
    """

    goal_interval_steps: int = TRACKLET_LENGTH
    neighbor_dist_m: float = 10.0
    max_neighbors: int = 10
    time_horizon_s: float = 5.0
    time_horizon_obst_s: float = 5.0
    radius_m: float = 0.3
    max_speed_mps: float | None = None
    preferred_speed: str = "constant"
    v_pref_mps: float = 1.0
    v_pref_range_mps: tuple[float, float] = (0.5, 1.5)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.preferred_speed not in PREFERRED_SPEEDS:
            raise ValueError(
                f"unknown preferred_speed {self.preferred_speed!r}; valid: {list(PREFERRED_SPEEDS)}"
            )
        if self.goal_interval_steps < 1 or self.max_neighbors < 0:
            raise ValueError("goal_interval_steps must be >= 1 and max_neighbors >= 0")
        for name in ("neighbor_dist_m", "time_horizon_s", "time_horizon_obst_s", "radius_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.v_pref_mps > 0 or (
            self.max_speed_mps is not None and not self.max_speed_mps > 0
        ):
            raise ValueError("max_speed_mps and v_pref_mps must be positive")
        low, high = (float(v) for v in self.v_pref_range_mps)
        if not 0 < low <= high:
            raise ValueError(f"v_pref_range_mps must be 0 < low <= high, got {(low, high)}")
        object.__setattr__(self, "v_pref_range_mps", (low, high))

    @property
    def speed_limit_mps(self) -> float:
        """The RVO2 speed limit actually used."""
        if self.max_speed_mps is not None:
            return self.max_speed_mps
        if self.preferred_speed == "sampled":
            return self.v_pref_range_mps[1]
        return self.v_pref_mps if self.preferred_speed == "constant" else MATCH_MAX_SPEED_MPS

    def copy_speeds_mps(self, n_tracks: int) -> np.ndarray:
        """Preferred speed of each of ``n_tracks`` copies (one draw per track in sampled mode)."""
        if self.preferred_speed == "sampled":
            low, high = self.v_pref_range_mps
            return np.random.default_rng(self.seed).uniform(low, high, size=n_tracks)
        return np.full(n_tracks, self.v_pref_mps)

    @classmethod
    def from_dict(cls, data: dict) -> OrcaReplayConfig:
        return config_from_dict(cls, data)


@dataclasses.dataclass
class _World:
    copy_index: int  # track index of the replayed human
    slot: tuple[float, float]  # offset of this world
    copy_agent: int
    members: list[tuple[int, int]]  # (track index, agent id) of the recorded humans
    parked: dict[int, bool]  # agent id -> currently parked
    positions: np.ndarray  # (n, 2) recorded copy positions (scene frame)


def _goal_step(step: int, n: int, interval: int) -> int:
    """Track-relative index of the goal in force at track-relative ``step``."""
    return min((step // interval + 1) * interval, n - 1)


def replay_scene(scene: Scene, config: OrcaReplayConfig | None = None) -> list[np.ndarray]:
    """Simulate one ORCA copy per track of ``scene`` (module docstring).

    Args:
        scene: the recorded scene (tracks on the 0.25 s grid).
        config: ORCA parameters (default :class:`OrcaReplayConfig`).

    Returns:
        One ``(n_i, 2)`` array of copy positions per track, on the same grid steps as the track.
    """
    config = config or OrcaReplayConfig()
    dt = scene.time_step_s
    tracks: tuple[Track, ...] = scene.tracks
    velocities = [finite_difference_velocities(t.positions, dt) for t in tracks]
    v_prefs = config.copy_speeds_mps(len(tracks))
    sampled = config.preferred_speed == "sampled"
    all_xy = np.concatenate([t.positions for t in tracks])
    low, high = all_xy.min(axis=0), all_xy.max(axis=0)
    centre = (low + high) / 2
    # A world spans the scene (plus a copy's possible drift) and a neighbour-distance margin.
    spacing = float(np.max(high - low)) + 4 * config.neighbor_dist_m + 20.0
    park_origin = np.array([-1e5, -1e5])

    sim = pyrvo.RVOSimulator()
    sim.set_time_step(dt)
    sim.set_agent_defaults(
        config.neighbor_dist_m,
        config.max_neighbors,
        config.time_horizon_s,
        config.time_horizon_obst_s,
        config.radius_m,
        config.speed_limit_mps,
    )
    n_parked = 0

    def park_position() -> tuple[float, float]:
        # Distinct far-away spots (copies never search there; recorded agents never search).
        nonlocal n_parked
        n_parked += 1
        return (float(park_origin[0] - 3.0 * n_parked), float(park_origin[1]))

    starts: dict[int, list[int]] = {}
    for i, track in enumerate(tracks):
        starts.setdefault(track.start_step, []).append(i)
    first_step = min(t.start_step for t in tracks)
    last_step = max(t.end_step for t in tracks)
    free_slots: list[tuple[float, float]] = []
    n_slots = 0
    worlds: list[_World] = []
    results: list[np.ndarray | None] = [None] * len(tracks)

    def new_slot() -> tuple[float, float]:
        nonlocal n_slots
        if free_slots:
            return free_slots.pop()
        # Fill a square grid ring by ring (keeps coordinates near the origin).
        k = n_slots
        n_slots += 1
        side = math.isqrt(k)
        if k < side * side + side:
            col, row = side, k - side * side
        else:
            col, row = k - side * side - side, side
        return (col * spacing, row * spacing)

    def to_world(point: np.ndarray, slot: tuple[float, float]) -> tuple[float, float]:
        return (float(point[0] - centre[0] + slot[0]), float(point[1] - centre[1] + slot[1]))

    for step in range(first_step, last_step):
        # 1. Start the worlds of copies whose human starts now.
        for i in starts.get(step, []):
            track = tracks[i]
            slot = new_slot()
            copy_agent = sim.add_agent(to_world(track.positions[0], slot))
            if sampled:
                limit = config.max_speed_mps if config.max_speed_mps is not None else v_prefs[i]
                sim.set_agent_max_speed(copy_agent, float(limit))
            sim.set_agent_velocity(
                copy_agent, (float(velocities[i][0, 0]), float(velocities[i][0, 1]))
            )
            members = []
            parked = {}
            for j, other in enumerate(tracks):
                if (
                    j == i
                    or other.end_step <= track.start_step
                    or other.start_step >= track.end_step
                ):
                    continue
                agent = sim.add_agent(park_position())
                sim.set_agent_max_neighbors(agent, 0)
                members.append((j, agent))
                parked[agent] = True
            positions = np.empty((len(track.positions), 2))
            positions[0] = track.positions[0]
            worlds.append(_World(i, slot, copy_agent, members, parked, positions))

        # 2. Update the recorded humans and the copies' preferred velocities.
        for world in worlds:
            track = tracks[world.copy_index]
            local = step - track.start_step
            for j, agent in world.members:
                other = tracks[j]
                if other.start_step <= step < other.end_step:
                    k = step - other.start_step
                    sim.set_agent_position(agent, to_world(other.positions[k], world.slot))
                    sim.set_agent_velocity(
                        agent, (float(velocities[j][k, 0]), float(velocities[j][k, 1]))
                    )
                    world.parked[agent] = False
                elif not world.parked[agent]:
                    sim.set_agent_position(agent, park_position())
                    sim.set_agent_velocity(agent, (0.0, 0.0))
                    world.parked[agent] = True
            n = len(track.positions)
            goal = track.positions[_goal_step(local, n, config.goal_interval_steps)]
            here = world.positions[local]
            offset = goal - here
            distance = float(np.hypot(*offset))
            if config.preferred_speed == "match":
                due = _goal_step(local, n, config.goal_interval_steps)
                time_left = max(due - local, 1) * scene.time_step_s
                speed = min(distance / time_left, config.speed_limit_mps)
                pref = offset / distance * speed if distance > 1e-9 else np.zeros(2)
            else:
                pref = offset * float(v_prefs[world.copy_index]) / max(distance, 1.0)
            sim.set_agent_pref_velocity(world.copy_agent, (float(pref[0]), float(pref[1])))

        sim.do_step()

        # 3. Record the copies and retire the finished worlds.
        still_running = []
        for world in worlds:
            track = tracks[world.copy_index]
            local = step + 1 - track.start_step
            if local < len(track.positions):
                p = sim.get_agent_position(world.copy_agent)
                world.positions[local] = (
                    p.x - world.slot[0] + centre[0],
                    p.y - world.slot[1] + centre[1],
                )
                still_running.append(world)
                continue
            results[world.copy_index] = world.positions
            for agent in [world.copy_agent, *(a for _, a in world.members)]:
                sim.set_agent_position(agent, park_position())
                sim.set_agent_velocity(agent, (0.0, 0.0))
                sim.set_agent_pref_velocity(agent, (0.0, 0.0))
                sim.set_agent_max_neighbors(agent, 0)
            free_slots.append(world.slot)
        worlds = still_running

    for world in worlds:  # tracks ending on the last step
        results[world.copy_index] = world.positions
    for i, track in enumerate(tracks):  # single-point tracks never step
        if results[i] is None:
            results[i] = track.positions[:1].copy()
    out = [np.asarray(r) for r in results]
    for r in out:
        if not np.all(np.isfinite(r)):
            raise RuntimeError(f"ORCA replay of scene {scene.name!r} produced non-finite positions")
    return out
