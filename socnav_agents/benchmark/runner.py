"""Run episodes in parallel: local processes or Ray, with identical results.

Each episode is a pure function of (policy spec, scenario, seed): the env is reset with the seed
(bit-identical across processes), the policy is ``reset()`` at the episode start and torch, if
the policy uses it, runs on one thread. A task is one episode; a worker builds one env and one
policy instance per policy x scenario and reuses them across its tasks, so a task costs little
beyond its episode. Records are sorted by (scenario, policy, seed) at the end, so neither the
worker count nor the backend nor the completion order changes anything.

Failures are isolated per policy x scenario (a *cell*): an episode whose policy raises, returns
an action outside the action space or takes longer than ``step_timeout_s`` for one call fails
its cell. The cell keeps its episodes before the failing seed, skips those after it, and every
other cell runs on. When several episodes of a cell fail (in parallel), the lowest failing seed
counts and the episodes above it are dropped, so what is kept does not depend on timing.
"""

from __future__ import annotations

import math
import numbers
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from socnav_agents.benchmark.backends import run_local, run_ray
from socnav_agents.benchmark.interrupts import Interrupted, critical
from socnav_agents.benchmark.policy_specs import BenchPolicy, PolicyError, PolicySpec, build_policy
from socnav_agents.benchmark.schema import METRIC_KEYS, RATE_METRICS
from socnav_agents.benchmark.suite import BenchmarkScenario

BACKENDS = ("local", "ray")
#: A policy call (one ``act``, or ``reset``) taking longer than this fails its cell.
DEFAULT_STEP_TIMEOUT_S = 60.0
#: Failure kinds: the policy could not be built in the worker, returned an action outside the
#: action space, took longer than the step timeout, or raised.
FAILURE_KINDS = ("build", "invalid_action", "timeout", "exception")


@dataclass(frozen=True)
class Task:
    """One episode: ``policy`` in ``scenario`` from ``seed``; policy calls longer than
    ``step_timeout_s`` (``None``: no limit) fail it."""

    policy: PolicySpec
    scenario: BenchmarkScenario
    seed: int
    step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S

    @property
    def cell(self) -> tuple[str, str]:
        return (self.scenario.name, self.policy.label)

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.scenario.name, self.policy.label, self.seed)


@dataclass(frozen=True)
class Outcome:
    """What a task sends back: its ``record`` or its ``failure`` (with the traceback), the CPU
    time (s) the worker spent on it and the worker's pid."""

    record: dict[str, Any] | None
    failure: dict[str, Any] | None
    cpu_s: float
    pid: int


class StepTimeout(Exception):
    """A policy call took longer than the step timeout."""


class EpisodeFailures(RuntimeError):
    """Cells failed and the caller of :func:`run_episodes` asked for no ``failures`` list.

    Attributes:
        records: the episodes that were kept (the other cells complete).
        failures: one dict per failed cell (policy, scenario, seed, kind, error, traceback).
    """

    def __init__(self, records: list[dict], failures: list[dict]) -> None:
        self.records, self.failures = records, failures
        what = "; ".join(describe(f) for f in failures)
        super().__init__(
            f"{len(failures)} policy x scenario cell(s) failed: {what} (the other cells "
            "completed; pass failures=[] to get their results)"
        )


def describe(failure: dict[str, Any]) -> str:
    """``policy 'p', scenario 's', seed 7: ZeroDivisionError: boom``."""
    return (
        f"policy {failure['policy']!r}, scenario {failure['scenario']!r}, seed "
        f"{failure['seed']}: {failure['error']}"
    )


_CACHE: dict[tuple[str, str, str, bool], tuple[Any, BenchPolicy]] = {}


def limit_torch_threads() -> None:
    """One intra-op thread for torch, if it is imported (same results in every worker)."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def _cache_key(spec: PolicySpec, scenario: BenchmarkScenario) -> tuple[str, str, str, bool]:
    return (spec.spec, scenario.name, scenario.fingerprint, spec.allow_pickle)


def _policy_for(spec: PolicySpec, scenario: BenchmarkScenario) -> tuple[Any, BenchPolicy]:
    key = _cache_key(spec, scenario)
    if key not in _CACHE:
        env = scenario.make_env()
        try:
            _CACHE[key] = (env, build_policy(spec, env, scenario.name))
        except BaseException:
            env.close()
            raise
        limit_torch_threads()
    return _CACHE[key]


def metric_values(metrics: dict[str, Any]) -> dict[str, Any]:
    """The :data:`METRIC_KEYS` of an env's ``info["metrics"]`` as plain values, the rate
    metrics (success, collision, timeout) as bools: an episode record's metrics."""
    rec = {k: _plain(metrics.get(k)) for k in METRIC_KEYS}
    for k in RATE_METRICS:
        rec[k] = bool(rec[k])
    return rec


def _plain(value: Any) -> Any:
    """A metric as a plain JSON value (NumPy scalars unwrapped, numbers as float)."""
    if value is None or isinstance(value, bool | str):
        return value
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, bool | int):
        return value
    return float(value)


class StepTimer:
    """SIGALRM after ``seconds`` of one policy call, raising :class:`StepTimeout` in it.

    A no-op without a limit, off the main thread or where ``signal.setitimer`` is missing
    (Windows). Used as a context manager around an episode; ``arm(where)`` before each call,
    ``disarm()`` after it.
    """

    def __init__(self, seconds: float | None) -> None:
        main = threading.current_thread() is threading.main_thread()
        usable = hasattr(signal, "setitimer") and main
        self.seconds = float(seconds) if seconds and usable else None
        self.where = ""
        self._old: Any = None

    def __enter__(self) -> StepTimer:
        if self.seconds:
            self._old = signal.signal(signal.SIGALRM, self._fire)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.seconds:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old)

    def _fire(self, signum: int, frame: Any) -> None:
        raise StepTimeout(
            f"the policy returned nothing within {self.seconds:g} s {self.where} "
            "(the step timeout, socnav-bench --step-timeout)"
        )

    def arm(self, where: str) -> None:
        if self.seconds:
            self.where = where
            signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def disarm(self) -> None:
        if self.seconds:
            signal.setitimer(signal.ITIMER_REAL, 0)


def start_episode(policy: BenchPolicy, env: Any, seed: int, timer: StepTimer) -> Any:
    """The start of every benchmark episode: ``policy.reset()`` (timed), then
    ``env.reset(seed=seed)``; returns the first observation."""
    timer.arm("in reset()")
    try:
        policy.reset()
    finally:
        timer.disarm()
    obs, _ = env.reset(seed=seed)
    return obs


def timed_act(policy: BenchPolicy, obs: Any, timer: StepTimer, step: int) -> Any:
    """``policy.act(obs)`` under the step timer (``step``: 1-based, for the message)."""
    timer.arm(f"at step {step}")
    try:
        return policy.act(obs)
    finally:
        timer.disarm()


def first_action(
    policy: BenchPolicy, env: Any, seed: int, step_timeout_s: float | None = None
) -> Any:
    """The first action of the episode :func:`run_episode` would run from ``seed`` (the same
    start, the same timer): the benchmark's pre-check of a policy.

    Raises:
        StepTimeout: ``policy.reset()`` or the action took longer than ``step_timeout_s``.
        PolicyError: an action outside the env's action space.
    """
    with StepTimer(step_timeout_s) as timer:
        return timed_act(policy, start_episode(policy, env, seed, timer), timer, 1)


def run_episode(
    policy: BenchPolicy, env: Any, seed: int, step_timeout_s: float | None = None
) -> dict[str, Any]:
    """One episode from ``env.reset(seed=seed)`` to its end; the env's metrics plus ``steps``
    and ``retrains``: the online retrains of a policy that adapts (SOCSARL-OL's
    ``adaptation_events`` during the episode), ``None`` for one that does not.

    Raises:
        StepTimeout: ``policy.reset()`` or one ``policy.act`` took longer than ``step_timeout_s``.
        PolicyError: an action outside the env's action space.
    """
    events = getattr(policy.obj, "adaptation_events", None)
    before = len(events) if events is not None else 0
    with StepTimer(step_timeout_s) as timer:
        obs = start_episode(policy, env, seed, timer)
        steps = 0
        while True:
            action = timed_act(policy, obs, timer, steps + 1)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            if terminated or truncated:
                break
    rec = metric_values(info["metrics"])
    rec["steps"] = steps
    events = getattr(policy.obj, "adaptation_events", None)
    rec["retrains"] = len(events) - before if events is not None else None
    return rec


def run_task(task: Task) -> Outcome:
    """Run one episode (in a worker or in-process); a failure comes back as data, with the
    traceback into the policy's code, never as an exception."""
    start = time.process_time()
    limit_torch_threads()
    stage = "build"
    try:
        env, policy = _policy_for(task.policy, task.scenario)
        stage = "episode"
        rec = run_episode(policy, env, task.seed, task.step_timeout_s)
    except Exception as e:
        dropped = _CACHE.pop(_cache_key(task.policy, task.scenario), None)
        if dropped is not None:  # a policy stopped mid-call is not trusted again
            dropped[0].close()
        if stage == "build":
            kind = "build"
        elif isinstance(e, StepTimeout):
            kind = "timeout"
        else:
            kind = "invalid_action" if isinstance(e, PolicyError) else "exception"
        failure = {
            "scenario": task.scenario.name,
            "policy": task.policy.label,
            "seed": task.seed,
            "kind": kind,
            "error": f"{type(e).__name__}: {e}",
            "traceback": traceback.format_exc(),
        }
        return Outcome(None, failure, time.process_time() - start, os.getpid())
    record = {"scenario": task.scenario.name, "policy": task.policy.label, "seed": task.seed}
    return Outcome({**record, **rec}, None, time.process_time() - start, os.getpid())


def make_tasks(
    policies: Sequence[PolicySpec],
    scenarios: Sequence[BenchmarkScenario],
    episodes: int | None,
    workers: int | None = None,
    step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S,
) -> list[Task]:
    """One task per episode: longest routes first (better load balance), then policy x seed.

    ``workers`` is not used (tasks were chunks of seeds sized by it; the per-worker cache of
    envs and policies makes one-episode tasks cheap).
    """
    tasks = []
    for scen in sorted(scenarios, key=lambda s: -s.route_m):
        seeds = scen.seeds(episodes)
        for spec in policies:
            tasks.extend(Task(spec, scen, seed, step_timeout_s) for seed in seeds)
    return tasks


class RunState:
    """The finished episodes and failed cells of a run (live or read back from a journal).

    Adding outcomes is order-independent: a cell's failure is its lowest failing seed.
    """

    def __init__(self) -> None:
        self.records: dict[tuple[str, str, int], dict[str, Any]] = {}
        self.failures: dict[tuple[str, str], dict[str, Any]] = {}
        self.cpu_s: dict[tuple[str, str, int], float] = {}

    def add(self, key: tuple[str, str, int], outcome: Outcome) -> None:
        self.cpu_s[key] = outcome.cpu_s
        if outcome.failure is None:
            self.records.setdefault(key, outcome.record)
            return
        old = self.failures.get(key[:2])
        if old is None or key[2] < old["seed"]:
            self.failures[key[:2]] = outcome.failure

    def skip(self, task: Task) -> bool:
        """The task's cell failed at this seed or a lower one."""
        failed = self.failures.get(task.cell)
        return failed is not None and task.seed >= failed["seed"]

    def needs(self, task: Task) -> bool:
        return task.key not in self.records and not self.skip(task)

    def kept(self) -> list[dict[str, Any]]:
        """The records, less those of a failed cell above its failing seed (unsorted)."""
        out = []
        for (scen, pol, seed), rec in self.records.items():
            failed = self.failures.get((scen, pol))
            if failed is None or seed < failed["seed"]:
                out.append(rec)
        return out

    def sorted_records(self, scenarios: Iterable[str], policies: Iterable[str]) -> list[dict]:
        order = {name: i for i, name in enumerate(scenarios)}
        porder = {label: i for i, label in enumerate(policies)}
        recs = self.kept()
        recs.sort(key=lambda r: (order[r["scenario"]], porder[r["policy"]], r["seed"]))
        return recs

    def sorted_failures(self, scenarios: Iterable[str], policies: Iterable[str]) -> list[dict]:
        order = {name: i for i, name in enumerate(scenarios)}
        porder = {label: i for i, label in enumerate(policies)}
        return [
            self.failures[cell]
            for cell in sorted(self.failures, key=lambda c: (order[c[0]], porder[c[1]]))
        ]


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def progress_bar(total: int, enabled: bool, desc: str, unit: str = "ep"):
    """A tqdm bar (``enabled=False``: a silent one)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not enabled, desc=desc, unit=unit, smoothing=0.1)


def run_tasks(
    tasks: Sequence[Task],
    state: RunState,
    workers: int,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    on_outcome: Callable[[Task, Outcome], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> None:
    """Run the ``tasks`` that ``state`` still needs, adding their outcomes to it.

    ``on_outcome(task, outcome)`` (the journal) runs in the main process for each, before the
    outcome enters ``state``, with SIGINT/SIGTERM held in between. A failure is logged with
    ``log`` and skips the cell's later seeds.

    Raises:
        Interrupted: SIGINT/SIGTERM (or a KeyboardInterrupt); the workers are stopped and the
            exception carries ``state``.
    """
    todo = [t for t in tasks if state.needs(t)]
    if not todo:
        return
    with progress_bar(len(todo), progress, "episodes") as bar:

        def on_done(task: Task, outcome: Outcome) -> None:
            first = outcome.failure is not None and task.cell not in state.failures
            with critical():
                if on_outcome is not None:
                    on_outcome(task, outcome)
                state.add(task.key, outcome)
            if first and log is not None:  # one line per cell (a lower seed may replace it)
                log(f"failed: {describe(outcome.failure)}; skipping the cell's later seeds")
            bar.update(1)
            bar.set_postfix_str(f"{task.policy.label} @ {task.scenario.name}", refresh=False)

        def skip(task: Task) -> bool:
            if state.skip(task):
                bar.update(1)
                return True
            return False

        try:
            if backend == "ray":
                run_ray(run_task, todo, workers, address, on_done, skip)
            else:
                run_local(run_task, todo, min(workers, len(todo)), on_done, skip)
        except KeyboardInterrupt as e:  # Interrupted, or a Ctrl-C without catch_signals
            signum = e.signum if isinstance(e, Interrupted) else signal.SIGINT
            raise Interrupted(signum, state) from None


def run_episodes(
    policies: Sequence[PolicySpec],
    scenarios: Sequence[BenchmarkScenario],
    episodes: int | None = None,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    cpu_times: list[float] | None = None,
    failures: list[dict[str, Any]] | None = None,
    step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S,
) -> list[dict[str, Any]]:
    """Every episode of every policy x scenario, sorted by (scenario, policy, seed).

    Args:
        policies: parsed specs (labels must be unique).
        scenarios: the scenarios.
        episodes: episodes per scenario (the first seeds of each); ``None``: the scenario's own.
        workers: processes (``local``) or CPUs of a local Ray cluster; default all cores.
        backend: ``"local"`` or ``"ray"``.
        address: address of an existing Ray cluster (``ray`` backend only).
        progress: show a tqdm bar with ETA.
        cpu_times: if given, receives the CPU time (s) of every episode run, in the worker that
            ran it (their sum is the run's cost independent of what else the machine was doing).
        failures: if given, receives the failed cells (see the module docstring; their episodes
            before the failing seed are in the result); if ``None``, a failure raises
            :class:`EpisodeFailures` after every other cell completed.
        step_timeout_s: the limit of one policy call (``None`` or 0: none).

    Raises:
        Interrupted: SIGINT/SIGTERM; ``.state`` holds what finished.
    """
    check_backend(backend)
    labels = [p.label for p in policies]
    if len(set(labels)) != len(labels):
        raise ValueError(f"policy labels must be unique, got {labels} (use LABEL=SPEC)")
    workers = check_workers(workers)
    step_timeout_s = check_step_timeout(step_timeout_s)
    state = RunState()
    tasks = make_tasks(policies, scenarios, episodes, workers, step_timeout_s)
    run_tasks(tasks, state, workers, backend, address, progress)
    names = [s.name for s in scenarios]
    if cpu_times is not None:
        cpu_times.extend(state.cpu_s[t.key] for t in tasks if t.key in state.cpu_s)
    records = state.sorted_records(names, labels)
    failed = state.sorted_failures(names, labels)
    if failures is not None:
        failures.extend(failed)
    elif failed:
        raise EpisodeFailures(records, failed)
    return records


def check_backend(backend: str) -> str:
    """``backend`` if it is one of :data:`BACKENDS`, else a ``ValueError`` naming them."""
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is not valid; allowed: {', '.join(BACKENDS)}")
    return backend


def check_workers(workers: int | None) -> int:
    """``workers`` as an int >= 1 (``None``: :func:`default_workers`), else a ``ValueError``."""
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ValueError(f"workers must be an int >= 1 (or None: all cores), got {workers!r}")
    return int(workers)


def check_step_timeout(seconds: float | None) -> float | None:
    """``seconds`` as a float > 0, or ``None`` (no limit) for ``None`` or 0."""
    if seconds is None or seconds == 0:
        return None
    number = isinstance(seconds, int | float) and not isinstance(seconds, bool)
    if not number or not 0 < seconds < math.inf:
        raise ValueError(
            f"step_timeout_s must be a number of seconds > 0 (or 0: none), got {seconds!r}"
        )
    return float(seconds)
