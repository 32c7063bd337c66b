"""ORCA humans: the ``pyrvo`` backend against the ``numba`` kernel, per world-step, side by side.

    python benchmarks/orca_kernel.py           # the table, written to docs/benchmarks/
    python benchmarks/orca_kernel.py --quick   # fewer rounds; do not write docs

For 5, 10 and 20 humans (CircleCrossing, visible robot) the crowd states of seeded episodes are
recorded once, then replayed, in rounds that alternate the measurements within one process:

* *pyrvo policy*: ``OrcaPolicy.velocities`` with ``backend="pyrvo"`` (the per-agent exchange
  with an RVO2 simulator, ``do_step``, reading the velocities back);
* *numba policy*: the same call with ``backend="numba"`` (float32 arrays in, one compiled call);
* *numba kernel*: :func:`~socnav_envs.humans.orca_kernel.orca_velocities` alone on prepared
  float32 arrays (what the policy adds is the conversion around it);
* *numba batch*: :func:`~socnav_envs.humans.orca_kernel.orca_velocities_batch` on 64
  recorded states as 64 worlds, per world (goal velocities and float32 conversion included);
* *bare pyrvo loop*: the floor of ``benchmarks/env_throughput.py``: one RVO2 simulator with the
  same number of agents, set preferred velocities, ``do_step``, read velocities;
* *env step*: a whole ``CircleCrossing-v0`` step (random actions, resets included) with each
  backend.

Each figure is the best round's mean (µs of the process's CPU time per world-step, so that
other jobs on a shared machine do not count). The cold and warm first-call times (wall time)
are measured in fresh processes: cold with an empty Numba cache (compiles), warm with the cache
the cold one wrote.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _table import (  # noqa: E402
    bare_pyrvo_s_per_step,
    cold_and_warm_outputs,
    machine_line,
    markdown_table,
    write_report,
)

import socnav_envs  # noqa: E402, F401  (registers the envs)
from socnav_envs.core.config import OrcaConfig  # noqa: E402
from socnav_envs.humans.orca import OrcaPolicy  # noqa: E402

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks" / "orca_kernel.md"
CROWDS = (5, 10, 20)
#: CPU time of this process: other jobs on a shared machine do not count (wall time would).
clock = time.process_time
BATCH_WORLDS = 64


def record_states(num_humans: int, count: int) -> list:
    """``count`` crowd states that ORCA policies of seeded random-action episodes were given,
    with the indices they drove, grouped per policy: ``[(first state, indices, [states])]``."""
    calls: dict[int, list] = {}
    # (the episode asks a policy through checked_velocities, which both backends answer,
    # once the policy declines the world's arrays: checked_crowd_velocities gives None)
    original = OrcaPolicy.checked_velocities
    arrays = OrcaPolicy.checked_crowd_velocities

    def recording(self, state):
        calls.setdefault(id(self), [self.indices.copy(), []])[1].append(state)
        return original(self, state)

    OrcaPolicy.checked_velocities = recording
    OrcaPolicy.checked_crowd_velocities = lambda self, crowd: None
    try:
        env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=num_humans)
        seed, total = 0, 0
        while total < count:
            env.reset(seed=seed)
            env.action_space.seed(seed)
            done = False
            while not done and total < count:
                *_, terminated, truncated, _ = env.step(env.action_space.sample())
                done = terminated or truncated
                total += 1
            seed += 1
        env.close()
    finally:
        OrcaPolicy.checked_velocities = original
        OrcaPolicy.checked_crowd_velocities = arrays
    return [(states[0], idx, states) for idx, states in calls.values()]


def policy_us(episodes: list, backend: str) -> float:
    """Mean µs of ``OrcaPolicy.velocities`` over the recorded states (one policy per episode)."""
    total, calls = 0.0, 0
    for first, idx, states in episodes:
        policy = OrcaPolicy(OrcaConfig(backend=backend))
        policy.reset(first, idx, np.random.default_rng(0))
        policy.velocities(first)  # not timed: builds the simulator
        t0 = clock()
        for state in states:
            policy.velocities(state)
        total += clock() - t0
        calls += len(states)
    return total / calls * 1e6


def kernel_us(episodes: list) -> float:
    """Mean µs of the bare compiled call (unchecked) on the recorded states' float32 arrays."""
    from socnav_envs.humans import orca_jit

    total, calls = 0.0, 0
    for first, idx, states in episodes:
        policy = OrcaPolicy(OrcaConfig(backend="numba"))
        policy.reset(first, idx, np.random.default_rng(0))
        sim = policy.sim
        f32 = np.float32
        prepared = []
        for s in states:
            agent_pos, agent_vel, _ = s.visible_agents()
            pref = np.concatenate([s.velocities, agent_vel])  # any preferred velocity will do
            pos = np.concatenate([s.positions, agent_pos]).astype(f32)
            vel = np.concatenate([s.velocities, agent_vel]).astype(f32)
            prepared.append((pos, vel, pref.astype(f32)))
        t0 = clock()
        for pos, vel, pref in prepared:
            orca_jit.orca_velocities(
                pos, vel, pref, sim.radii, sim.max_speeds, sim.order, idx, sim.params,
                sim.max_neighbors, sim.obstacle_arrays.vertices, sim.obstacle_arrays.links,
                sim.obstacle_arrays.tree, sim.obstacle_arrays.root,
            )  # fmt: skip
        total += clock() - t0
        calls += len(prepared)
    return total / calls * 1e6


def batch_us(episodes: list, worlds: int = BATCH_WORLDS, calls: int = 20) -> float:
    """µs per world of one (checked) ``orca_velocities_batch`` call over ``worlds`` recorded
    states (each its own world), with the goal velocities of all humans in one NumPy call and
    the float32 conversion of the batch included."""
    from socnav_envs.humans import orca_kernel
    from socnav_envs.humans.simple import goal_velocity

    picked = [(idx, s) for _, idx, states in episodes for s in states][:worlds]
    sims, pos, vel, goals, v_pref, human_rows = [], [], [], [], [], []
    start = 0
    for idx, s in picked:
        policy = OrcaPolicy(OrcaConfig(backend="numba"))
        policy.reset(s, idx, np.random.default_rng(0))
        sims.append(policy.sim)
        agent_pos, agent_vel, _ = s.visible_agents()
        pos.append(np.concatenate([s.positions, agent_pos]))
        vel.append(np.concatenate([s.velocities, agent_vel]))
        goals.append(s.goals)
        v_pref.append(s.v_pref)
        human_rows.append(start + np.arange(s.num_humans))
        start += len(pos[-1])
    pos64, vel64 = np.concatenate(pos), np.concatenate(vel)
    goals64, v_pref64 = np.concatenate(goals), np.concatenate(v_pref)
    rows = np.concatenate(human_rows)
    pref64 = vel64.copy()
    sizes = [len(p) for p in pos]
    agent_start = np.cumsum([0] + sizes, dtype=np.int64)
    targets = np.concatenate([np.arange(s.num_humans) for _, s in picked]).astype(np.int64)
    target_start = np.cumsum([0] + [s.num_humans for _, s in picked], dtype=np.int64)
    radii = np.concatenate([sim.radii for sim in sims])
    max_speeds = np.concatenate([sim.max_speeds for sim in sims])
    order = np.concatenate([sim.order for sim in sims])
    packed = orca_kernel.pack_obstacles([sim.obstacle_arrays for sim in sims])
    f32 = np.float32
    dt = picked[0][1].time_step_s

    def call():
        pref64[rows] = goal_velocity(pos64[rows], goals64, v_pref64, dt)
        orca_kernel.orca_velocities_batch(
            pos64.astype(f32), vel64.astype(f32), pref64.astype(f32), radii, max_speeds, order,
            agent_start, targets, target_start, sims[0].params, sims[0].max_neighbors, packed,
        )  # fmt: skip

    call()
    t0 = clock()
    for _ in range(calls):
        call()
    return (clock() - t0) / calls / len(picked) * 1e6


def bare_pyrvo_us(num_humans: int, steps: int) -> float:
    """``benchmarks/env_throughput.py``'s floor: one RVO2 simulator of the same agents."""
    return bare_pyrvo_s_per_step(num_humans, steps, clock) * 1e6


def env_step_us(num_humans: int, backend: str, steps: int) -> float:
    env = gym.make(
        "socnav_envs:CircleCrossing-v0", num_humans=num_humans, orca={"backend": backend}
    )
    env.reset(seed=0)
    env.action_space.seed(0)
    t0 = clock()
    for _ in range(steps):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    elapsed = clock() - t0
    env.close()
    return elapsed / steps * 1e6


#: The env configurations of the kernels table (10 humans): name -> (num_envs, keywords).
ENV_CASES = {
    "single env, ORCA, pyrvo": (1, {"orca": {"backend": "pyrvo"}}),
    "single env, ORCA, numba": (1, {"orca": {"backend": "numba"}}),
    "single env, social force, numpy": (1, {"human_policy": "social_force"}),
    "single env, social force, numba": (
        1, {"human_policy": "social_force", "social_force": {"backend": "numba"}}
    ),
    "vector N=64, ORCA, pyrvo": (64, {"orca": {"backend": "pyrvo"}}),
    "vector N=64, ORCA, numba": (64, {"orca": {"backend": "numba"}}),
    "vector N=64, social force, numpy": (64, {"human_policy": "social_force"}),
    "vector N=64, social force, numba": (
        64, {"human_policy": "social_force", "social_force": {"backend": "numba"}}
    ),
}  # fmt: skip


def _make(num_envs: int, kwargs: dict):
    if num_envs == 1:
        env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=10, **kwargs)
    else:
        env = gym.make_vec(
            "socnav_envs:CircleCrossing-v0", num_envs=num_envs,
            vectorization_mode="vector_entry_point", num_humans=10, **kwargs,
        )  # fmt: skip
    env.reset(seed=0)
    env.action_space.seed(0)
    return env


def world_step_us(env, num_envs: int, world_steps: int) -> float:
    """µs of CPU time per world-step of ``world_steps`` seeded random-action world-steps
    (single env: resets included; vector env: its autoreset)."""
    t0 = clock()
    if num_envs == 1:
        for _ in range(world_steps):
            *_, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
    else:
        for _ in range(max(1, world_steps // num_envs)):
            env.step(env.action_space.sample())
        world_steps = max(1, world_steps // num_envs) * num_envs
    return (clock() - t0) / world_steps * 1e6


def env_table(rounds: int, world_steps: int) -> tuple[list, float]:
    """The kernels in the envs: µs per world-step of every :data:`ENV_CASES` entry and of the
    bare pyrvo loop (10 humans), all built first and measured in turn in each round (best
    round kept), and each against the bare loop."""
    envs = {name: (n, _make(n, kw)) for name, (n, kw) in ENV_CASES.items()}
    for n, env in envs.values():  # compile / load the kernels, warm the caches
        world_step_us(env, n, 2 * n)
    best = dict.fromkeys([*envs, "bare"], math.inf)
    for _ in range(rounds):
        for name, (n, env) in envs.items():
            best[name] = min(best[name], world_step_us(env, n, world_steps))
        best["bare"] = min(best["bare"], bare_pyrvo_us(10, world_steps))
    rows = [[name, f"{best[name]:.1f}", f"{best[name] / best['bare']:.2f}x"] for name in envs]
    rows.append(["bare pyrvo loop (11 agents)", f"{best['bare']:.1f}", "1.00x"])
    return rows, best["bare"]


FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from socnav_envs.core.config import OrcaConfig
from socnav_envs.humans.base import CrowdState
from socnav_envs.humans.orca import OrcaPolicy
n = 10
state = CrowdState(
    positions=np.random.default_rng(0).uniform(-3, 3, (n, 2)), velocities=np.zeros((n, 2)),
    goals=np.zeros((n, 2)), radii=np.full(n, 0.3), v_pref=np.ones(n),
    robot_position=np.zeros(2), robot_velocity=np.zeros(2), robot_radius=0.3,
    robot_visible=True, obstacles=(np.array([[-4.0, -4.0], [4.0, -4.0]]),),
)
policy = OrcaPolicy(OrcaConfig(backend="numba"))
policy.reset(state, np.arange(n), np.random.default_rng(0))
t1 = time.perf_counter()
policy.velocities(state)
t2 = time.perf_counter()
print(f"{t2 - t1:.6f}")
"""


FIRST_STEP = """
import sys, time
import gymnasium as gym
import socnav_envs
kwargs = eval(sys.argv[1])
env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=10, **kwargs)
env.reset(seed=0)
t0 = time.perf_counter()
env.step(0)
print(f"{time.perf_counter() - t0:.6f}")
"""


def first_call_s(script: str = FIRST_CALL, *args: str) -> tuple[float, float]:
    """Seconds of the first call of a fresh process (``import numba``, the kernel's compile or
    cache load): with an empty cache, then with the cache it wrote."""
    cold, warm = cold_and_warm_outputs(script, *args)
    return float(cold), float(warm)


#: The first env step of a fresh process, per backend: label -> env keywords.
FIRST_STEPS = {
    "ORCA, numba": {"orca": {"backend": "numba"}},
    "social force, numba": {"human_policy": "social_force", "social_force": {"backend": "numba"}},
    "ORCA, pyrvo (no compile)": {"orca": {"backend": "pyrvo"}},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds; do not write docs")
    parser.add_argument("--rounds", type=int, default=5, help="rounds per figure (best kept)")
    parser.add_argument("--states", type=int, default=400, help="recorded states per crowd")
    parser.add_argument(
        "--world-steps", type=int, default=1024, help="world-steps per round in the env table"
    )
    args = parser.parse_args()
    rounds = 1 if args.quick else args.rounds
    states = 100 if args.quick else args.states
    cold, warm = first_call_s()
    print(f"first call: cold {cold:.2f} s, warm {warm:.3f} s", flush=True)
    first_steps = {}
    for label, kwargs in FIRST_STEPS.items():
        first_steps[label] = first_call_s(FIRST_STEP, repr(kwargs))
        print(f"first step {label}: cold {first_steps[label][0]:.2f} s, "
              f"warm {first_steps[label][1]:.3f} s", flush=True)  # fmt: skip
    env_rows, _ = env_table(rounds, 200 if args.quick else args.world_steps)
    env_md = markdown_table(["configuration (10 humans)", "µs per world-step",
                             "/ bare pyrvo loop"], env_rows)  # fmt: skip
    print(env_md, flush=True)
    rows = []
    warm_up = record_states(CROWDS[0], states)
    for backend in ("pyrvo", "numba"):  # the first measurements of a process run slow
        policy_us(warm_up, backend)
        env_step_us(CROWDS[0], backend, states)
    for n in CROWDS:
        episodes = record_states(n, states)
        keys = ("pyrvo", "numba", "kernel", "batch", "bare", "env_p", "env_n")
        best = {k: math.inf for k in keys}
        for _ in range(rounds):
            best["pyrvo"] = min(best["pyrvo"], policy_us(episodes, "pyrvo"))
            best["numba"] = min(best["numba"], policy_us(episodes, "numba"))
            best["kernel"] = min(best["kernel"], kernel_us(episodes))
            best["batch"] = min(best["batch"], batch_us(episodes))
            best["bare"] = min(best["bare"], bare_pyrvo_us(n, states * 2))
            best["env_p"] = min(best["env_p"], env_step_us(n, "pyrvo", states))
            best["env_n"] = min(best["env_n"], env_step_us(n, "numba", states))
        b = best
        rows.append(
            [
                n,
                f"{b['pyrvo']:.1f}",
                f"{b['numba']:.1f}",
                f"{b['kernel']:.1f}",
                f"{b['batch']:.1f}",
                f"{b['bare']:.1f}",
                f"{b['pyrvo'] / b['numba']:.2f}x",
                f"{b['numba'] / b['bare']:.2f}x",
                f"{b['batch'] / b['bare']:.2f}x",
                f"{b['env_p']:.0f}",
                f"{b['env_n']:.0f}",
                f"{b['env_p'] / b['env_n']:.2f}x",
            ]
        )
        print(rows[-1], flush=True)
    header = [
        "humans",
        "pyrvo policy µs",
        "numba policy µs",
        "numba kernel µs",
        f"numba batch µs/world (B={BATCH_WORLDS})",
        "bare pyrvo loop µs",
        "pyrvo / numba policy",
        "numba policy / bare pyrvo",
        "batch / bare pyrvo",
        "env step µs (pyrvo)",
        "env step µs (numba)",
        "env speed-up",
    ]
    table = markdown_table(header, rows)
    print(table)
    if args.quick:
        return
    text = (
        "# ORCA backends: pyrvo against the Numba kernel\n\n"
        f"`python benchmarks/orca_kernel.py` — {machine_line()}, "
        f"numpy {np.__version__}, pyrvo {_version('pyrvo')}, numba {_version('numba')}; "
        f"best of {rounds} rounds, µs of CPU time per world-step (one call for the whole crowd), "
        f"{states} recorded CircleCrossing states per crowd size (visible robot: "
        "humans + 1 agents); load average at the end of the run "
        f"{os.getloadavg()[0]:.1f} (other jobs on the machine).\n\n"
        f"{table}\n\n"
        "*pyrvo policy* / *numba policy*: `OrcaPolicy.velocities` with each backend on the same "
        "recorded states (bit-identical results); *numba kernel*: the compiled call alone on "
        "prepared float32 arrays; *numba batch*: `orca_velocities_batch` over "
        f"{BATCH_WORLDS} recorded states as {BATCH_WORLDS} worlds in one call, with the goal "
        "velocities of all their humans in one NumPy call and the float32 conversion, per "
        "world; *bare pyrvo loop*: one RVO2 simulator of the same agents, "
        "set preferred velocities, `do_step`, read velocities (the floor of "
        "`benchmarks/env_throughput.py`); *env step*: a whole `CircleCrossing-v0` step with "
        "random actions, resets included.\n\n"
        f"First `velocities` call of a fresh process with the numba backend (imports numba, "
        f"loads or compiles the kernel): **cold {cold:.1f} s** (empty Numba cache: compiles), "
        f"**warm {warm:.2f} s** (the on-disk cache of `@njit(cache=True)`, in the package's "
        "`__pycache__` or `NUMBA_CACHE_DIR`).\n\n"
        "## The kernels in the envs\n\n"
        f"{env_md}\n\n"
        "µs of CPU time per world-step, best of the rounds, all configurations built first and "
        "measured in turn in each round (seeded random actions; the single env's resets and the "
        "vector env's autoresets included; "
        f"{args.world_steps} world-steps per configuration and round). *vector N=64*: "
        "`gymnasium.make_vec(..., num_envs=64, vectorization_mode='vector_entry_point')`, whose "
        "step computes every world's ORCA crowd in one call of the batch kernel (numba), or "
        "every social-force crowd in one call of the social-force kernel (numba) or one NumPy "
        "computation (numpy), and every world's free-flight pair check in one compiled call.\n\n"
        "First env step of a fresh process (wall time; `import socnav_envs` imports no numba):\n\n"
        + "\n".join(
            f"* {label}: {c:.3f} s with an empty Numba cache, {w:.3f} s with the cache on disk"
            for label, (c, w) in first_steps.items()
        )
        + "\n"
    )
    write_report(DOC, text)
    print(f"wrote {DOC}")


def _version(name: str) -> str:
    from importlib.metadata import version

    return version(name)


if __name__ == "__main__":
    main()
