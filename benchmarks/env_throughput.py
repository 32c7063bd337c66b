"""Env throughput: steps/s of the Gymnasium envs against the bare ``pyrvo`` floor.

For 5, 10, 20 and 50 humans, ORCA and social-force crowds: a single ``CircleCrossing-v0`` (no
wrappers beyond ``gymnasium.make``'s), a 2-env async vector env, and, in the same run, a bare
loop that only steps one ``pyrvo`` simulator holding the same agents (the floor any ORCA env
pays). The robot takes seeded random actions; episodes reset when they end.

The native vector env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``)
at N = 8, 32 and 128 worlds, 10 humans, beside one env and the bare RVO2 loop in the same run
(per-world steps/s); and PPO's training throughput (env steps/s of ``learn``, SB3's own work
included, one torch thread) on the SB3 adapter (``socnav_envs.sb3.make_vec_env``) against the
same PPO on SB3's ``DummyVecEnv`` of single envs.

First, the throughput targets side by side (:func:`targets_table`, 10 humans, process CPU time):
one env and the native vector env at N = 64 per world-step against the bare ``pyrvo`` loop,
ORCA humans with each ORCA backend (``orca={"backend": "pyrvo" | "numba"}``) and social-force
humans with each social-force backend the checkout has (``social_force={"backend": ...}``);
the first step's time in a fresh process with an empty and with a warm Numba cache
(:func:`first_step_s`); and ``import socnav_envs`` (:func:`import_s`).

Usage::

    python benchmarks/env_throughput.py            # full table -> docs/benchmarks/env_throughput.md
    python benchmarks/env_throughput.py --quick    # fewer steps, prints only
    python benchmarks/env_throughput.py --only-targets   # the targets table (prints only)
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from _table import (
    bare_pyrvo_s_per_step,
    cold_and_warm_outputs,
    machine_line,
    markdown_table,
    write_report,
)

OUT = Path(__file__).resolve().parents[1] / "docs" / "benchmarks" / "env_throughput.md"


def crowd_kwargs(num_humans: int, policy: str) -> dict:
    # 50 humans do not fit on the 4 m circle with 0.8 m spacing: widen it for that row.
    radius = 4.0 if num_humans <= 20 else 8.0
    return {"num_humans": num_humans, "human_policy": policy, "circle_radius_m": radius}


def env_rate(num_humans: int, policy: str, steps: int, seed: int = 0) -> float:
    env = gym.make("socnav_envs:CircleCrossing-v0", **crowd_kwargs(num_humans, policy))
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, env.action_space.n, steps)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def vector_rate(num_humans: int, policy: str, steps: int, num_envs: int = 2) -> float:
    envs = gym.make_vec(
        "socnav_envs:CircleCrossing-v0",
        num_envs=num_envs,
        vectorization_mode="async",
        **crowd_kwargs(num_humans, policy),
    )
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    batches = max(1, steps // num_envs)
    actions = rng.integers(0, 80, (batches, num_envs))
    t0 = time.perf_counter()
    for a in actions:
        envs.step(a)  # autoreset handles episode ends
    rate = batches * num_envs / (time.perf_counter() - t0)
    envs.close()
    return rate


VECTOR_SIZES = (8, 32, 128)


class Stepper:
    """One measured configuration, built once and stepped in timed chunks (seeded random
    actions, episodes reset as they end): a single env (``num_envs=None``) or the native vector
    env of ``num_envs`` worlds. ``chunk(steps)`` returns world-steps/s over about ``steps``
    world-steps."""

    def __init__(
        self,
        num_humans: int,
        policy: str,
        num_envs: int | None,
        seed: int = 0,
        clock=time.perf_counter,
        **extra,
    ):
        kwargs = {**crowd_kwargs(num_humans, policy), **extra}
        self.num_envs = num_envs
        self.clock = clock
        self.rng = np.random.default_rng(seed)
        if num_envs is None:
            self.env = gym.make("socnav_envs:CircleCrossing-v0", **kwargs)
        else:
            self.env = gym.make_vec(
                "socnav_envs:CircleCrossing-v0",
                num_envs=num_envs,
                vectorization_mode="vector_entry_point",
                **kwargs,
            )
        self.env.reset(seed=seed)

    def chunk(self, steps: int) -> float:
        env, clock = self.env, self.clock
        if self.num_envs is None:
            actions = self.rng.integers(0, 80, steps).tolist()
            t0 = clock()
            for a in actions:
                _, _, terminated, truncated, _ = env.step(a)
                if terminated or truncated:
                    env.reset()
            return steps / (clock() - t0)
        batches = max(4, steps // self.num_envs)
        actions = self.rng.integers(0, 80, (batches, self.num_envs))
        t0 = clock()
        for a in actions:
            env.step(a)  # autoreset (NEXT_STEP) handles episode ends
        return batches * self.num_envs / (clock() - t0)


class RvoStepper:
    """The bare RVO2 loop of :func:`pyrvo_floor` in timed chunks (``clock``: wall time by
    default, as the env steppers)."""

    def __init__(self, clock=time.perf_counter) -> None:
        self.clock = clock

    def chunk(self, steps: int) -> float:
        return 1.0 / bare_pyrvo_s_per_step(10, steps, self.clock)


#: The throughput targets (10 humans, per world-step, cost relative to the bare pyrvo loop).
TARGET_SINGLE_ORCA = 2.0
TARGET_VECTOR_ORCA = 0.4
TARGET_VECTOR_SF = 0.7
TARGET_FREE_FLIGHT_RATE = 100_000
TARGET_WORLDS = 64


def social_force_backends() -> tuple[str, ...]:
    """The social-force backends this checkout accepts (``SocialForceConfig.backend``): the
    NumPy model alone where the config has no ``backend`` field (before the numba kernel)."""
    from socnav_envs.humans import social_force

    return tuple(getattr(social_force, "SOCIAL_FORCE_BACKENDS", ("numpy",)))


def _backend_kwargs(policy: str, backend: str) -> dict:
    if policy == "orca":
        return {"orca": {"backend": backend}}
    return {} if social_force_backends() == ("numpy",) else {"social_force": {"backend": backend}}


def targets_table(steps: int, rounds: int) -> tuple[str, list[str]]:
    """The throughput targets, 10 humans, side by side in one process: one env and
    the native vector env of N = 64 worlds for each (human policy, backend), and the bare RVO2
    loop; every configuration built once, stepped in chunks of about ``steps`` world-steps,
    all in turn, ``rounds`` times, its best chunk kept. Rates are world-steps per second of
    the process's CPU time (other jobs on a shared machine do not count); cost = floor rate
    / rate. Returns the Markdown table and one verdict line per target."""
    clock = time.process_time
    n = 10
    configs = [("orca", b) for b in ("pyrvo", "numba")]
    configs += [("social_force", b) for b in social_force_backends()]
    steppers = {"pyrvo": RvoStepper(clock)}
    for policy, backend in configs:
        extra = _backend_kwargs(policy, backend)
        steppers[policy, backend, 1] = Stepper(n, policy, None, clock=clock, **extra)
        steppers[policy, backend, TARGET_WORLDS] = Stepper(
            n, policy, TARGET_WORLDS, clock=clock, **extra
        )
    for s in steppers.values():
        s.chunk(max(200, steps // 5))  # warm-up (and the JIT's compile or cache load)
    best = dict.fromkeys(steppers, 0.0)
    for _ in range(rounds):
        for key, s in steppers.items():
            best[key] = max(best[key], s.chunk(steps * 3 if key == "pyrvo" else steps))
    floor = best["pyrvo"]
    rows, verdicts = [], []
    for policy, backend in configs:
        one, vec = best[policy, backend, 1], best[policy, backend, TARGET_WORLDS]
        rows.append(
            [
                policy,
                backend,
                f"{one:,.0f}",
                f"{floor / one:.2f}x",
                f"{vec:,.0f}",
                f"{floor / vec:.2f}x",
                f"{vec / one:.1f}x",
            ]
        )
        print(rows[-1], flush=True)
        if policy == "orca":
            verdicts.append(
                _verdict(f"single env, ORCA ({backend})", floor / one, TARGET_SINGLE_ORCA)
            )
            verdicts.append(
                _verdict(f"vector N=64, ORCA ({backend})", floor / vec, TARGET_VECTOR_ORCA)
            )
            met = vec >= TARGET_FREE_FLIGHT_RATE
            verdicts.append(
                f"stretch, vector N=64 ORCA ({backend}) >= {TARGET_FREE_FLIGHT_RATE:,} "
                f"world-steps/s on one core: {vec:,.0f} (random actions, contacts included) "
                f"-> {'met' if met else 'not met'}"
            )
        else:
            verdicts.append(
                _verdict(f"vector N=64, social force ({backend})", floor / vec, TARGET_VECTOR_SF)
            )
    rows.append(["(bare pyrvo loop)", "-", f"{floor:,.0f}", "1.00x", "-", "-", "-"])
    header = [
        "human policy",
        "backend",
        "one env world-steps/s",
        "one env cost / pyrvo",
        f"vector N={TARGET_WORLDS} world-steps/s (per world)",
        f"vector N={TARGET_WORLDS} cost / pyrvo",
        "vector / one env",
    ]
    return markdown_table(header, rows), verdicts


def _verdict(what: str, cost: float, target: float) -> str:
    return (
        f"{what}: {cost:.2f}x the bare pyrvo loop (target <= {target}x) -> "
        f"{'met' if cost <= target else 'not met'}"
    )


FIRST_STEP = """
import time
t0 = time.perf_counter()
import gymnasium as gym
import socnav_envs
t1 = time.perf_counter()
kwargs = {kwargs!r}
if {num_envs} == 1:
    env = gym.make("socnav_envs:CircleCrossing-v0", **kwargs)
    action = 0
else:
    env = gym.make_vec("socnav_envs:CircleCrossing-v0", num_envs={num_envs},
                       vectorization_mode="vector_entry_point", **kwargs)
    action = [0] * {num_envs}
env.reset(seed=0)
t2 = time.perf_counter()
env.step(action)
t3 = time.perf_counter()
print(t3 - t2, t3 - t1)
"""


def first_step_s(kwargs: dict, num_envs: int) -> dict[str, tuple[float, float]]:
    """Wall seconds of the first ``step`` in a fresh process (after ``reset``; the JIT
    compiles or loads the kernels there), and of make + reset + first step: ``"cold"`` with
    an empty Numba cache, ``"warm"`` with the cache the cold run wrote."""
    code = FIRST_STEP.format(kwargs=kwargs, num_envs=num_envs)
    out = {}
    for name, stdout in zip(("cold", "warm"), cold_and_warm_outputs(code)):
        step, total = (float(v) for v in stdout.split()[-2:])
        out[name] = (step, total)
    return out


def import_s(repeats: int = 5) -> tuple[float, bool]:
    """The fastest of ``repeats`` fresh processes' ``import socnav_envs`` (wall seconds), and
    whether it imported numba."""
    code = (
        "import time, sys; t = time.perf_counter(); import socnav_envs; "
        "print(time.perf_counter() - t, 'numba' in sys.modules)"
    )
    times, numba = [], False
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, "-c", code], check=True, capture_output=True, text=True
        ).stdout.split()
        times.append(float(out[0]))
        numba = numba or out[1] == "True"
    return min(times), numba


def jit_table() -> str:
    """First-step times (cold and warm Numba cache) for each JIT configuration."""
    rows = []
    faces = [("orca", "numba")] + [
        ("social_force", b) for b in social_force_backends() if b == "numba"
    ]
    for policy, backend in faces:
        for worlds in (1, TARGET_WORLDS):
            kwargs = {**crowd_kwargs(10, policy), **_backend_kwargs(policy, backend)}
            t = first_step_s(kwargs, worlds)
            face = "one env" if worlds == 1 else f"vector N={worlds}"
            rows.append(
                [
                    f"{policy} ({backend})",
                    face,
                    f"{t['cold'][0]:.2f}",
                    f"{t['warm'][0]:.3f}",
                    f"{t['cold'][1]:.2f}",
                    f"{t['warm'][1]:.2f}",
                ]
            )
            print(rows[-1], flush=True)
    header = [
        "human policy (backend)",
        "face",
        "first step, cold cache (s)",
        "first step, warm cache (s)",
        "make + reset + first step, cold (s)",
        "the same, warm (s)",
    ]
    return markdown_table(header, rows)


def vector_table(steps: int, rounds: int) -> str:
    """One env, the native vector env at each of VECTOR_SIZES and the bare RVO2 loop, 10
    humans: every configuration is built once, then stepped in short chunks, all of them in
    turn, ``rounds`` times; each keeps its best chunk (the least disturbed by other jobs on a
    shared machine, and the same chance of a quiet moment for all)."""
    n = 10
    rows = []
    for policy in ("orca", "social_force"):
        steppers = {"one env": Stepper(n, policy, None)}
        for size in VECTOR_SIZES:
            steppers[f"N={size}"] = Stepper(n, policy, size)
        steppers["pyrvo"] = RvoStepper()
        for s in steppers.values():
            s.chunk(max(200, steps // 5))  # warm-up
        best = dict.fromkeys(steppers, 0.0)
        for _ in range(rounds):
            for key, s in steppers.items():
                best[key] = max(best[key], s.chunk(steps * 3 if key == "pyrvo" else steps))
        one, n32, floor = best["one env"], best["N=32"], best["pyrvo"]
        rows.append(
            [n, policy, f"{one:,.0f}"]
            + [f"{best[f'N={size}']:,.0f}" for size in VECTOR_SIZES]
            + [f"{n32 / one:.2f}x", f"{floor:,.0f}", f"{floor / n32:.2f}x"]
        )
        print(rows[-1], flush=True)
    header = (
        ["humans", "human policy", "one env steps/s"]
        + [f"vector N={size} (per world)" for size in VECTOR_SIZES]
        + ["N=32 / one env", "bare pyrvo steps/s", "N=32 cost / pyrvo cost"]
    )
    return markdown_table(header, rows)


PPO_KWARGS = {"num_humans": 10, "observation": "flat"}
#: The PPO table's crowds: 10 humans of one model, and the crowd of examples/train_ppo.py
#: (5-10 humans, each ORCA or social force), whose mixed crowds the vector env cannot batch.
PPO_CROWDS = {
    "10, orca": {"human_policy": "orca"},
    "10, social_force": {"human_policy": "social_force"},
    "5-10, half orca, half social_force (train_ppo.py's)": {
        "num_humans": (5, 10),
        "human_policy": {"orca": 0.5, "social_force": 0.5},
    },
}


class PpoRun:
    """The example's PPO (examples/train_ppo_flat.py: 2048-step rollouts, batch 256, 10 epochs,
    256x256 MLP, one torch thread) on the SB3 adapter of the native vector env (``adapter``) or
    on SB3's DummyVecEnv of single envs, learning in timed chunks of one rollout and update.
    ``chunk()`` returns env steps/s of ``learn`` and of its rollout phase
    (``collect_rollouts``: env steps, policy forward passes, buffer)."""

    def __init__(self, adapter: bool, crowd: dict, n_envs: int, seed: int = 0) -> None:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
        from stable_baselines3.common.vec_env import VecMonitor

        from socnav_envs.sb3 import make_vec_env

        torch.set_num_threads(1)
        env_id = "socnav_envs:CircleCrossing-v0"
        kwargs = {**PPO_KWARGS, **crowd}
        if adapter:
            venv = VecMonitor(make_vec_env(env_id, n_envs, seed=seed, **kwargs))
        else:  # SB3's make_vec_env wraps every env in a Monitor
            venv = sb3_make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=kwargs)
        self.model = model = PPO(
            "MlpPolicy",
            venv,
            n_steps=2048 // n_envs,
            batch_size=256,
            n_epochs=10,
            policy_kwargs={"net_arch": [256, 256]},
            seed=seed,
            device="cpu",
        )
        collect = model.collect_rollouts
        self.collect_s = 0.0

        def timed_collect(*args, **kwargs):
            t0 = time.perf_counter()
            out = collect(*args, **kwargs)
            self.collect_s += time.perf_counter() - t0
            return out

        model.collect_rollouts = timed_collect
        model.learn(2048)  # warm-up: first rollout and update

    def chunk(self) -> tuple[float, float]:
        steps = 2048
        self.collect_s = 0.0
        t0 = time.perf_counter()
        self.model.learn(steps, reset_num_timesteps=False)
        return steps / (time.perf_counter() - t0), steps / self.collect_s


def ppo_table(rounds: int, n_envs: int = 16) -> str:
    rows = []
    for policy, crowd in PPO_CROWDS.items():
        runs = {False: PpoRun(False, crowd, n_envs), True: PpoRun(True, crowd, n_envs)}
        best = {k: [0.0, 0.0] for k in runs}
        for _ in range(rounds):
            for adapter, run in runs.items():
                learn, rollout = run.chunk()
                best[adapter] = [max(best[adapter][0], learn), max(best[adapter][1], rollout)]
        for k, phase in enumerate(("`learn` (rollouts + updates)", "rollout phase alone")):
            dummy, native = best[False][k], best[True][k]
            row = [policy, phase, n_envs, f"{dummy:,.0f}", f"{native:,.0f}"]
            rows.append(row + [f"{native / dummy:.2f}x"])
            print(rows[-1], flush=True)
    header = ["humans", "PPO env steps/s", "envs", "DummyVecEnv", "adapter", "ratio"]
    return markdown_table(header, rows)


def pyrvo_floor(num_humans: int, steps: int) -> float:
    """World-steps/s of a bare RVO2 loop on the same agents: set prefs, step, read velocities."""
    return 1.0 / bare_pyrvo_s_per_step(num_humans, steps, time.perf_counter)


def _median_us(fn, calls: int) -> float:
    """Median cost of one ``fn()`` call in microseconds (robust to other jobs' hiccups)."""
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def step_breakdown(num_humans: int, calls: int = 2000) -> dict[str, float]:
    """Where one free-flight ORCA step goes (median µs), measured on one fixed state.

    The state is taken a few steps into a seeded episode, at a step that needs no contact
    resolution. ``human_velocities`` and ``world.simulate`` are pure functions of the state,
    so they are timed by calling them again and again (RVO2's ``do_step`` inside the former on
    its own); the whole ``step`` is timed on copies of the env unpickled from that state: four
    steps each after one untimed step (which rebuilds the copy's RVO2 simulator).
    """
    env = gym.make(
        "socnav_envs:CircleCrossing-v0",
        **crowd_kwargs(num_humans, "orca"),
        orca={"backend": "pyrvo"},  # it times RVO2's own do_step on the env's simulator
    ).unwrapped
    env.reset(seed=0)
    action = 60
    while True:
        env.step(action)
        rv, heading = env.kinematics.action_velocities(action, env.world.robot_headings[0])
        hv = env.episode.human_velocities()
        if not env.world.simulate(rv[:, None], hv, heading[:, None])[0].physics:
            break
    policy = env.episode._policies[0]

    def desired():
        env.episode._human_velocities = None
        env.episode.human_velocities()

    class TimedSimulator:
        """The env's RVO2 simulator, timing only its ``do_step`` (the other calls forward)."""

        def __init__(self, sim):
            self.sim, self.times = sim, []

        def __getattr__(self, name):
            return getattr(self.sim, name)

        def do_step(self):
            t0 = time.perf_counter()
            self.sim.do_step()
            self.times.append(time.perf_counter() - t0)

    orca_us = _median_us(desired, calls)
    policy.sim = timed = TimedSimulator(policy.sim)
    for _ in range(calls):
        desired()
    policy.sim = timed.sim
    simulate_us = _median_us(lambda: env.world.simulate(rv[:, None], hv, heading[:, None]), calls)
    env.episode._human_velocities = None  # the copies compute their crowd's velocities in the step
    snapshot = pickle.dumps(env)
    steps = []
    for _ in range(calls // 4):
        copy = pickle.loads(snapshot)
        copy.step(action)  # not timed: rebuilds the copy's RVO2 simulator, warms up
        for _ in range(4):
            t0 = time.perf_counter()
            copy.step(action)
            steps.append(time.perf_counter() - t0)
    return {
        "step": float(np.median(steps)) * 1e6,
        "rvo2": float(np.median(timed.times)) * 1e6,
        "orca": orca_us,
        "simulate": simulate_us,
    }


def contact_share(num_humans: int, steps: int) -> tuple[float, float]:
    """Fraction of random-action steps that need pymunk, and their mean cost (µs)."""
    from socnav_envs.core.world import World

    original = World._physics_step
    spent = [0, 0.0]

    def timed(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = original(self, *args, **kwargs)
        spent[0] += 1
        spent[1] += time.perf_counter() - t0
        return out

    World._physics_step = timed
    try:
        env_rate(num_humans, "orca", steps)
    finally:
        World._physics_step = original
    return spent[0] / steps, (spent[1] / spent[0] * 1e6 if spent[0] else 0.0)


def best_of(repeats: int, measure, *args) -> float:
    """The highest rate of ``repeats`` runs: the least disturbed by other jobs on the machine."""
    return max(measure(*args) for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps; do not write docs")
    parser.add_argument("--steps", type=int, default=3000, help="env steps per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (best is kept)")
    parser.add_argument(
        "--rounds", type=int, default=8, help="chunks per configuration (vector, PPO tables)"
    )
    parser.add_argument(
        "--only-vector", action="store_true", help="only the vector env and PPO tables"
    )
    parser.add_argument(
        "--only-targets", action="store_true", help="only the throughput targets (prints only)"
    )
    args = parser.parse_args()
    for flag in ("steps", "repeats", "rounds"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag}={getattr(args, flag)} must be >= 1")
    steps = 300 if args.quick else args.steps
    rounds = 1 if args.quick else args.rounds
    started = time.perf_counter()
    imported, imports_numba = import_s()
    print(f"import socnav_envs: {imported:.3f} s (numba imported: {imports_numba})", flush=True)
    jit = jit_table()
    print(jit)
    targets, verdicts = targets_table(steps // 3, rounds)
    print(targets)
    print("\n".join(verdicts))
    targets_load = os.getloadavg()[0]
    if args.only_targets:
        print(f"{time.perf_counter() - started:.0f} s")
        return
    vectors = vector_table(steps // 3, rounds)
    print(vectors)
    ppo = ppo_table(rounds)
    print(ppo)
    load = os.getloadavg()[0]  # other jobs on the machine during the two tables
    if args.only_vector:
        return
    rows = []
    for n in (5, 10, 20, 50):
        floor = best_of(args.repeats, pyrvo_floor, n, steps * 2)
        for policy in ("orca", "social_force"):
            k = max(200, steps * 10 // max(n, 10))
            single = best_of(args.repeats, env_rate, n, policy, k)
            vec = best_of(args.repeats, vector_rate, n, policy, k)
            ratio = f"{floor / single:.1f}x" if policy == "orca" else "-"
            rows.append([n, policy, f"{single:,.0f}", f"{vec:,.0f}", f"{floor:,.0f}", ratio])
            print(rows[-1], flush=True)
    header = [
        "humans",
        "human policy",
        "env steps/s",
        "2-env async vector steps/s",
        "bare pyrvo steps/s",
        "env cost / pyrvo cost",
    ]
    table = markdown_table(header, rows)
    print(table)
    parts = []
    step_breakdown(5, calls=200)  # warm-up: the first measurement of a process runs slow
    for n in (5, 10, 20):
        b = step_breakdown(n, calls=200 if args.quick else 2000)
        share, cost = contact_share(n, steps)
        rest = b["step"] - b["orca"] - b["simulate"]
        parts.append(
            [
                n,
                f"{b['step']:.0f}",
                f"{b['rvo2']:.0f}",
                f"{b['orca'] - b['rvo2']:.0f}",
                f"{b['simulate']:.0f}",
                f"{rest:.0f}",
                f"{share:.1%}",
                f"{cost:.0f}",
            ]
        )
        print(parts[-1], flush=True)
    breakdown = markdown_table(
        [
            "humans",
            "free-flight step (µs)",
            "RVO2 `do_step`",
            "ORCA sync (goal velocities, setters, read-back)",
            "`world.simulate` (pair check, outcome)",
            "rest (reward, walk-back, observation, bookkeeping)",
            "steps needing pymunk (random actions)",
            "µs per pymunk step",
        ],
        parts,
    )
    print(breakdown)
    if not args.quick:
        verdict_lines = "\n".join(f"* {v}" for v in verdicts)
        text = (
            "# Env throughput\n\n"
            "`python benchmarks/env_throughput.py` on this machine "
            f"({machine_line()}; the whole run took {time.perf_counter() - started:.0f} s).\n"
            "\n## Targets (10 humans)\n\n"
            f"{targets}\n\n{verdict_lines}\n\n"
            "World-steps per second of the process's CPU time (other jobs on the shared machine "
            "do not count), seeded random robot actions, resets included, `CircleCrossing-v0` "
            "with 10 humans (flat defaults otherwise): one `gymnasium.make` env, and the native "
            f"vector env (`gymnasium.make_vec(..., num_envs={TARGET_WORLDS}, "
            "vectorization_mode='vector_entry_point')`) per world, beside the bare RVO2 loop "
            "(one `pyrvo` simulator of the same 11 agents: set preferred velocities, step, read "
            "velocities). Every configuration is built once and stepped in chunks of about "
            f"{steps // 3:,} world-steps, all in turn, `--rounds` ({rounds}) times; each keeps "
            "its best chunk. *backend*: `orca={'backend': ...}` for ORCA humans (numba is the "
            "default), `social_force={'backend': ...}` for social-force humans where the "
            "checkout has that option (`numpy` alone otherwise). Targets: one env <= "
            f"{TARGET_SINGLE_ORCA}x the pyrvo loop with ORCA humans; N = {TARGET_WORLDS} <= "
            f"{TARGET_VECTOR_ORCA}x with ORCA humans and <= {TARGET_VECTOR_SF}x with "
            f"social-force humans; stretch >= {TARGET_FREE_FLIGHT_RATE:,} world-steps/s on one "
            "core for ORCA crowds in free flight (the rate above is of random actions, contact "
            f"steps included, so it is a lower bound). Load average (1 min) after this table: "
            f"{targets_load:.1f} on {os.cpu_count()} cores.\n\n"
            "### JIT warm-up and import\n\n"
            f"{jit}\n\n"
            "Wall time in a fresh process (`NUMBA_CACHE_DIR` a new temporary folder): *cold* "
            "with the cache empty (Numba compiles the kernels during the first step), *warm* "
            "in a second process with the cache the first one wrote (`@njit(cache=True)` "
            "loads them). The last two columns add `gymnasium.make`/`make_vec` and `reset`. "
            f"`import socnav_envs`: **{imported * 1000:.0f} ms** (fastest of 5 fresh "
            f"processes; numba imported: {'yes' if imports_numba else 'no'}).\n\n"
            "The training and protocol targets (`examples/train_ppo.py` >= 0.95 "
            "validation success on 3 seeds in <= 5 min each; the same for "
            "`examples/train_sarl.py`; the full protocol in <= 10 min) are trainings and "
            "benchmark runs, not throughput figures: they are measured and stated where those "
            "scripts are documented ([ppo.md](../ppo.md), [agents.md](../agents.md), "
            "[benchmark.md](../benchmark.md)).\n\n"
            "## Env steps/s by crowd size\n\n"
            f"{table}\n\n"
            "*env steps/s*: one `gymnasium.make('socnav_envs:CircleCrossing-v0')` env, seeded "
            "random robot actions, resets included. *bare pyrvo*: one RVO2 simulator with the "
            "same number of agents (humans + robot), setting preferred velocities, stepping and "
            "reading velocities — the floor of any ORCA crowd. The ratio is measured in the same "
            f"run. Each figure is the best of `--repeats` runs ({args.repeats}), the one least "
            "disturbed by other jobs (wall time). ORCA humans use the default backend (numba). "
            "Machines are shared: compare ratios, not absolute figures, across runs.\n"
            "\n## Where a step goes (ORCA humans with the pyrvo backend, one env)\n\n"
            f"{breakdown}\n\n"
            "Measured on one fixed free-flight state per crowd size (a few steps into seed 0): the "
            "whole unwrapped `step`, RVO2's own `do_step` on the env's simulator, the ORCA policy "
            "around it (the env's `human_velocities`, minus `do_step`), and `world.simulate`; the "
            "rest is the difference. The last two columns come from a random-action run as in "
            "the first table, timing every step that needed contact resolution.\n"
            "\n## The native vector env (10 humans)\n\n"
            f"{vectors}\n\n"
            "Per-world steps/s of `gymnasium.make_vec('socnav_envs:CircleCrossing-v0', "
            "num_envs=N, vectorization_mode='vector_entry_point')` with seeded random actions "
            "(autoreset included), beside one env and the bare RVO2 loop: each configuration "
            f"is built once and stepped in chunks of about {steps // 3:,} world-steps (wall "
            f"time), all in turn, `--rounds` ({rounds}) times, keeping its best chunk; default "
            "backends (ORCA: numba, social force: numpy). Targets: N = 32 at >= 3x "
            "one env with ORCA humans, >= 5x with social force. Load average (1 min) after "
            f"this and the PPO table: {load:.1f} on {os.cpu_count()} cores.\n"
            "\n## PPO training throughput\n\n"
            f"{ppo}\n\n"
            "Env steps/s of `PPO.learn` (rollouts and updates, one torch thread), and of its "
            "rollout phase alone (`collect_rollouts`), with the example's hyperparameters "
            "(examples/train_ppo_flat.py: 2048-step rollouts, batch 256, 10 epochs, 256x256 "
            "MLP), 16 envs of 10 humans (and of examples/train_ppo.py's mixed crowds of 5-10), "
            "flat observations: SB3's `DummyVecEnv` of single envs "
            "(its `make_vec_env`) against the adapter `socnav_envs.sb3.make_vec_env` "
            "(+ `VecMonitor`), same seed; each learns in chunks of one rollout and update, the "
            "two alternated `--rounds` times, best chunk kept. Target: >= 2x.\n"
        )
        write_report(OUT, text)
        print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
