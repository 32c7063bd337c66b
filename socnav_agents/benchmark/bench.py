"""``run_benchmark``: policies x scenarios -> episodes -> statistics -> output folder.

The top of the pipeline, and the only module that calls each stage: **plan** (the specs and
scenarios resolved and pre-checked into a :class:`RunPlan`, ``run.json``), **execute**
(:func:`~socnav_agents.benchmark.runner.run_tasks`, on the :class:`Execution` settings),
**journal** (each outcome appended to ``journal.jsonl``), **analyse** (the statistics, in
:func:`~socnav_agents.benchmark.outputs.build_payload`), **write** (the tables first, then the
videos executed by :mod:`socnav_agents.benchmark.videos`, the plots and the report). No stage
calls back into one above it (docs/benchmark.md, "Layout").

A run with an output folder is crash-safe: ``run.json`` (its definition) is written first and
every finished episode is appended to ``journal.jsonl`` as it completes (see
:mod:`socnav_agents.benchmark.journal`). SIGINT/SIGTERM stop the workers, write the tables of
what finished (marked partial) and raise :class:`Interrupted`; :func:`resume_benchmark` runs
the missing episodes and writes what an uninterrupted run would have. A policy that fails
(raises, returns an invalid action, exceeds the step timeout) fails only its policy x scenario
cell: ``results.json`` lists it under ``failures``, ``failures.log`` has its traceback.
"""

from __future__ import annotations

import dataclasses
import shlex
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from socnav_agents.benchmark import outputs, report, videos
from socnav_agents.benchmark.interrupts import Interrupted, catch_signals
from socnav_agents.benchmark.journal import (
    FAILURES_LOG,
    JOURNAL_FILE,
    Journal,
    ResumeError,
    append_failure_log,
    file_digest,
    new_run_id,
    policy_entry,
    read_journal,
    read_run,
    spec_files,
    write_failures_log,
    write_run,
)
from socnav_agents.benchmark.outputs import load_results, reanalyse  # noqa: F401 (public)
from socnav_agents.benchmark.policy_specs import (
    DEFAULT_POLICIES,
    FALLBACK_POLICY,
    REFERENCE_POLICY,
    PolicyError,
    PolicySpec,
    build_policy,
    parse_policy_spec,
)
from socnav_agents.benchmark.runner import (
    DEFAULT_STEP_TIMEOUT_S,
    Outcome,
    RunState,
    Task,
    check_backend,
    check_step_timeout,
    check_workers,
    first_action,
    limit_torch_threads,
    make_tasks,
    run_tasks,
)
from socnav_agents.benchmark.schema import METRIC_KEYS
from socnav_agents.benchmark.suite import BenchmarkScenario, get_scenarios

#: ``resume_benchmark(step_timeout_s=KEEP)``: the run's own step timeout.
KEEP = "keep"


class PolicyCrashed(PolicyError):
    """A policy that builds but raised (or hung) on its first action in the pre-check: the run
    goes on and its cells fail with the traceback (see :func:`resolve_policies`).
    ``information``: what the built policy declared it acts on."""

    information = "observations"


@dataclass(frozen=True)
class RunPlan:
    """What a run is: the definition written to ``run.json`` and what it resolved to.

    Attributes:
        record: the ``run.json`` content (run id, command, policy entries, scenario
            definitions, episodes, seed offset, reference, videos, plots, step timeout,
            metric keys; ``resumed_by`` after a resume).
        policies: the checked specs, in the run's order.
        scenarios: the scenarios, seeds shifted by the run's offset.
        out_dir: the output folder (``None``: write nothing).
        fresh: a new run (``False``: a resume, which reads the journal first).
    """

    record: dict[str, Any]
    policies: tuple[PolicySpec, ...]
    scenarios: tuple[BenchmarkScenario, ...]
    out_dir: Path | None
    fresh: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "policies", tuple(self.policies))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        if self.out_dir is not None:
            object.__setattr__(self, "out_dir", Path(self.out_dir))


@dataclass(frozen=True)
class Execution:
    """How a run executes (not part of its results): ``workers`` (checked, >= 1), ``backend``
    (``"local"`` or ``"ray"``), a Ray ``address``, tqdm ``progress`` bars, ``log`` for the
    status lines, and ``started`` (``time.perf_counter()`` at the call, for the wall times)."""

    workers: int
    backend: str
    address: str | None
    progress: bool
    log: Callable[[str], None]
    started: float

    @classmethod
    def checked(
        cls,
        workers: int | None,
        backend: str,
        address: str | None,
        progress: bool,
        log: Callable[[str], None],
        started: float,
    ) -> Execution:
        """The settings with ``workers`` and ``backend`` checked (``ValueError`` naming them)."""
        backend = check_backend(backend)
        return cls(check_workers(workers), backend, address, progress, log, started)


def check_policy(
    spec: PolicySpec,
    scenario: BenchmarkScenario,
    step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S,
) -> str:
    """Build ``spec`` for ``scenario`` and check its first action (fails fast, before workers);
    returns what the policy acts on (``"observations"`` or ``"privileged"``).

    Raises:
        PolicyError: the policy cannot be built, or its action does not fit the action space.
        PolicyCrashed: it raised, or took longer than ``step_timeout_s``, on its first action.
    """
    env = scenario.make_env()
    try:
        policy = build_policy(spec, env, scenario.name)
        try:  # the start of run_episode's episode from the scenario's first seed
            first_action(policy, env, scenario.base_seed, check_step_timeout(step_timeout_s))
        except PolicyError:
            raise
        except Exception as e:
            crashed = PolicyCrashed(
                f"policy {spec.label!r} failed on its first action in scenario "
                f"{scenario.name!r}, seed {scenario.base_seed}: {type(e).__name__}: {e}"
            )
            crashed.information = policy.information
            raise crashed from e
        return policy.information
    finally:
        env.close()
        limit_torch_threads()


def resolve_policies(
    specs: Sequence[str] | None,
    scenario: BenchmarkScenario,
    log=print,
    step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S,
    allow_pickle: bool = False,
) -> list[PolicySpec]:
    """Parse and check the specs; ``None`` means :data:`DEFAULT_POLICIES`, of which those that
    cannot be built (weights or modules not there yet) are skipped with a warning, and then
    :data:`FALLBACK_POLICY` is added as a floor. A policy that builds but crashes on its first
    action stays in (with a warning): its cells will fail, the others run. Two specs with one
    label raise :class:`PolicyError` (their rows would merge). ``allow_pickle`` is set on every
    spec (:attr:`PolicySpec.allow_pickle`)."""
    defaults = specs is None
    texts = list(DEFAULT_POLICIES if defaults else specs)
    parsed = [dataclasses.replace(parse_policy_spec(s), allow_pickle=allow_pickle) for s in texts]
    if not parsed:
        raise PolicyError("no policy given")
    labels = [s.label for s in parsed]
    for label in labels:
        if labels.count(label) > 1:
            given = [t for t, s in zip(texts, parsed) if s.label == label]
            raise PolicyError(
                f"policy label {label!r} is given twice ({' and '.join(map(repr, given))}): a "
                "label names its policy's rows in the results, so each must be unique (name "
                "them with LABEL=SPEC)"
            )
    out = []
    for spec in parsed:
        try:
            information = check_policy(spec, scenario, step_timeout_s)
        except PolicyCrashed as e:
            log(f"warning: {e}; its cells will be marked failed")
            information = e.information
        except PolicyError as e:
            if not defaults:
                raise
            log(f"warning: skipping default policy {spec.label!r}: {e}")
            continue
        out.append(dataclasses.replace(spec, information=information))
    if defaults and len(out) < len(parsed) and FALLBACK_POLICY not in [s.label for s in out]:
        spec = dataclasses.replace(parse_policy_spec(FALLBACK_POLICY), allow_pickle=allow_pickle)
        spec = dataclasses.replace(spec, information=check_policy(spec, scenario, step_timeout_s))
        log(f"note: adding {FALLBACK_POLICY!r} as a floor while default policies are missing")
        out.append(spec)
    if not out:
        raise PolicyError(
            f"none of the default policies {list(DEFAULT_POLICIES)} can be built; name some with "
            "--policies (e.g. --policies orca goal-seeking)"
        )
    return out


def run_benchmark(
    policies: Sequence[str] | None = None,
    scenarios: Sequence[str] | None = None,
    episodes: int | None = None,
    out_dir: str | Path | None = "results/bench",
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    reference: str | None = REFERENCE_POLICY,
    videos: bool = True,
    plots: bool = True,
    progress: bool = True,
    command: str | None = None,
    seed_offset: int = 0,
    log=print,
    step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S,
    allow_pickle: bool = False,
) -> dict[str, Any]:
    """Run the benchmark and write its output folder.

    Args:
        policies: policy specs (see :mod:`socnav_agents.benchmark.policy_specs`); ``None``: the
            defaults that are available.
        scenarios: scenario or group names (``None``: every scenario).
        episodes: episodes per scenario (the first seeds); ``None``: each scenario's own (250).
        out_dir: output folder (``None``: write nothing, just return the results).
        workers: local processes or Ray CPUs (default: all cores).
        backend: ``"local"`` or ``"ray"``.
        address: an existing Ray cluster's address.
        reference: label of the policy the others are paired-tested against.
        videos: render one mp4 per policy x scenario (the median-time success).
        plots: write the PNG plots.
        progress: tqdm progress bars.
        command: the command line, recorded in ``results.json``.
        seed_offset: run seeds ``base_seed + seed_offset + k`` instead of the protocol's
            (``base_seed + k``): a screening set disjoint from the published episodes, so that
            options are not tuned on the benchmark's own seeds. ``results.json`` records each
            scenario's shifted ``base_seed`` and fingerprint.
        step_timeout_s: a policy call (one action, or ``reset``) taking longer fails its
            policy x scenario (``None`` or 0: no limit).

        allow_pickle: load ``sb3:`` models with SB3's own loader, which unpickles (warns;
            only for files you trust; ``socnav-bench --allow-pickle``). Default: pickle-free.

    Returns:
        The content of ``results.json``; its ``failures`` lists the failed cells.

    Raises:
        ValueError: a bad argument (``backend``, ``workers``, ``episodes``, ...), before
            anything runs or is written; :class:`PolicyError` (a ``ValueError``) for a policy
            spec that cannot be built or a label given twice.
        Interrupted: SIGINT/SIGTERM; the partial tables are written first (``.payload``), and
            ``.resume`` is the command that continues the run (``None`` without ``out_dir``).
    """
    how = Execution.checked(workers, backend, address, progress, log, time.perf_counter())
    check_allow_pickle(allow_pickle)
    with catch_signals():
        scens = shift_seeds(get_scenarios(scenarios), seed_offset)
        for s in scens:
            s.seeds(episodes)  # a bad count fails before anything is written
        step_timeout_s = check_step_timeout(step_timeout_s)
        specs = resolve_policies(policies, scens[0], log, step_timeout_s, allow_pickle)
        run = {
            "run_id": new_run_id(),
            "command": command,
            "policies": [policy_entry(s.label, s.spec, s.kind, s.information) for s in specs],
            "scenarios": {s.name: s.to_dict() for s in scens},
            "episodes": episodes,
            "seed_offset": seed_offset,
            "reference": reference,
            "videos": bool(videos),
            "plots": bool(plots),
            "step_timeout_s": step_timeout_s,
            "metric_keys": list(METRIC_KEYS),
        }
        return _run(RunPlan(run, specs, scens, out_dir, fresh=True), how)


def resume_benchmark(
    folder: str | Path,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    command: str | None = None,
    log=print,
    step_timeout_s: float | None | str = KEEP,
    allow_pickle: bool = False,
) -> dict[str, Any]:
    """Continue the run in ``folder``: run the episodes its journal lacks, then write what an
    uninterrupted run writes (``results.json`` identical but for the run's times and commands).

    Args:
        folder: the run's output folder (``run.json`` and ``journal.jsonl``).
        workers: as :func:`run_benchmark` (not part of the results).
        backend: as :func:`run_benchmark` (not part of the results).
        address: as :func:`run_benchmark` (not part of the results).
        progress: as :func:`run_benchmark` (not part of the results).
        command: this command line, recorded in ``run.resumed_by``.
        log: where status and warning lines go (default ``print``).
        step_timeout_s: :data:`KEEP` (the run's), or another limit for the episodes still to run.
        allow_pickle: as :func:`run_benchmark` (not part of the results).

    Raises:
        ResumeError: no run there, or a scenario or policy file that changed since it started.
        PolicyError: a policy that cannot be built any more.
        Interrupted: as :func:`run_benchmark`.
    """
    how = Execution.checked(workers, backend, address, progress, log, time.perf_counter())
    check_allow_pickle(allow_pickle)
    with catch_signals():
        out = Path(folder)
        run = read_run(out)
        scens, specs = _resumable(run, out, log, allow_pickle)
        if step_timeout_s != KEEP:
            run = {**run, "step_timeout_s": check_step_timeout(step_timeout_s)}
        run["resumed_by"] = [*run.get("resumed_by", []), command]
        return _run(RunPlan(run, specs, scens, out, fresh=False), how)


def resume_command(out: Path, allow_pickle: bool = False) -> str:
    flags = " --allow-pickle" if allow_pickle else ""
    return f"socnav-bench --resume {shlex.quote(str(out))}{flags}"


def check_allow_pickle(allow_pickle: bool) -> bool:
    """``allow_pickle`` if it is a bool, else a ``ValueError`` (a switch that runs code)."""
    if not isinstance(allow_pickle, bool):
        raise ValueError(f"allow_pickle={allow_pickle!r} must be True or False")
    return allow_pickle


def _resumable(
    run: dict[str, Any], out: Path, log, allow_pickle: bool = False
) -> tuple[list[BenchmarkScenario], list[PolicySpec]]:
    """The run's scenarios and policies, as they resolve today; refused where they changed."""
    check_metric_keys(run.get("metric_keys"), out)
    names = list(run["scenarios"])
    try:
        scens = shift_seeds(get_scenarios(names), run["seed_offset"])
    except ValueError as e:
        raise ResumeError(f"cannot resume {out}: {e}") from None
    for s in scens:
        was = run["scenarios"][s.name].get("fingerprint")
        if s.fingerprint != was:
            raise ResumeError(
                f"cannot resume {out}: scenario {s.name!r} changed since the run started "
                f"(fingerprint {was} in {out / 'run.json'}, {s.fingerprint} now), so new episodes "
                "would not be comparable; start a new run"
            )
    specs = []
    for entry in run["policies"]:
        label, spec = entry["label"], entry["spec"]
        try:
            parsed = parse_policy_spec(spec)
        except PolicyError as e:
            raise ResumeError(f"cannot resume {out}: policy {label!r}: {e}") from None
        if (parsed.spec, parsed.kind) != (spec, entry["kind"]):
            raise ResumeError(
                f"cannot resume {out}: policy {label!r} was {entry['kind']} {spec!r}, it now "
                f"resolves to {parsed.kind} {parsed.spec!r}; start a new run"
            )
        path = spec_files(spec, entry["kind"])
        if path and entry.get("file_sha256") and file_digest(path) != entry["file_sha256"]:
            raise ResumeError(
                f"cannot resume {out}: the file of policy {label!r}, {path}, changed since the "
                "run started (SHA-256 differs from run.json), so the episodes would mix two "
                "versions of the policy; start a new run"
            )
        specs.append(dataclasses.replace(parsed, label=label, allow_pickle=allow_pickle))
    checked = []
    for spec in specs:
        try:
            information = check_policy(spec, scens[0], run.get("step_timeout_s"))
        except PolicyCrashed as e:
            log(f"warning: {e}")
            information = e.information
        checked.append(dataclasses.replace(spec, information=information))
    return scens, checked


def check_metric_keys(keys: Sequence[str] | None, out: Path, what: str = "run.json") -> None:
    """Refuse to resume a run whose episodes record other metrics than this socnav's
    (``keys``: the run's; ``None``: a run from before they were recorded, checked per entry)."""
    if keys is None or list(keys) == list(METRIC_KEYS):
        return
    added = [k for k in METRIC_KEYS if k not in keys]
    removed = [k for k in keys if k not in METRIC_KEYS]
    raise ResumeError(
        f"cannot resume {out}: its episodes ({what}) record the metrics {list(keys)}, this "
        f"socnav records {list(METRIC_KEYS)} (new: {added}, gone: {removed}), so old and new "
        "episodes would mix two record layouts; start a new run (socnav-bench --reanalyse "
        "reads the finished episodes as they are)"
    )


def _restore(state: RunState, tasks: Sequence[Task], path: Path, run_id: str) -> int:
    """Read the journal into ``state``; returns the number of entries used."""
    known = {t.key for t in tasks}
    used = 0
    for entry in read_journal(path, run_id):
        kind = entry["kind"]
        body = entry[kind]
        key = (body.get("scenario"), body.get("policy"), body.get("seed"))
        if kind == "episode" and key in known and not set(METRIC_KEYS) <= body.keys():
            # a journal of an older socnav (its run.json has no metric_keys)
            check_metric_keys([k for k in body if k in METRIC_KEYS], path.parent, path.name)
        ok = key in known and (kind == "failure" or set(METRIC_KEYS) <= body.keys())
        if not ok:
            warnings.warn(
                f"{path}: skipped an entry that is no episode of this run: {key}", stacklevel=3
            )
            continue
        cpu = entry.get("cpu_s", 0.0)
        pid = entry.get("pid", 0)
        if kind == "episode":
            state.add(key, Outcome(body, None, cpu, pid))
        else:
            state.add(key, Outcome(None, body, cpu, pid))
        used += 1
    return used


def _run(plan: RunPlan, how: Execution) -> dict[str, Any]:
    """Run (or continue) ``plan`` and write its outputs; the shared body of run and resume."""
    run, specs, scens = plan.record, plan.policies, plan.scenarios
    out, fresh = plan.out_dir, plan.fresh
    workers, backend, log, t0 = how.workers, how.backend, how.log, how.started
    pickled = any(s.allow_pickle for s in specs)  # a resume must allow it again
    episodes = run["episodes"]
    labels, names = [s.label for s in specs], [s.name for s in scens]
    tasks = make_tasks(specs, scens, episodes, workers, run["step_timeout_s"])
    state = RunState()
    journal = None
    restored = 0
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if fresh:  # an empty journal first: a stale one never meets the new run.json
            journal = Journal(out / JOURNAL_FILE, run["run_id"], fresh=True)
            write_run(out, run)
            (out / FAILURES_LOG).unlink(missing_ok=True)
        else:
            restored = _restore(state, tasks, out / JOURNAL_FILE, run["run_id"])
            journal = Journal(out / JOURNAL_FILE, run["run_id"], fresh=False)
            left = sum(state.needs(t) for t in tasks)
            log(f"resuming {out}: {restored} episodes from the journal, {left} to run")

    def on_outcome(task: Task, outcome: Outcome) -> None:
        meta = {"cpu_s": outcome.cpu_s, "pid": outcome.pid}
        if outcome.failure is None:
            journal.append("episode", outcome.record, **meta)
        else:
            journal.append("failure", outcome.failure, **meta)
            append_failure_log(out, outcome.failure)

    def payload_of(partial=None) -> dict[str, Any]:
        records = state.sorted_records(names, labels)
        failures = state.sorted_failures(names, labels)
        payload = outputs.build_payload(
            specs, scens, episodes, records, failures, run["reference"], log, partial
        )
        payload["run"] = {
            "command": run["command"],
            **({"resumed_by": run["resumed_by"]} if run.get("resumed_by") else {}),
            "backend": backend,
            "workers": workers,
            "episodes_wall_time_s": round(time.perf_counter() - t0, 2),
            # CPU time of the workers on the episodes: the run's cost whatever else ran beside it
            "episodes_cpu_time_s": round(sum(state.cpu_s.values()), 2),
            "step_timeout_s": run["step_timeout_s"],
            "versions": outputs.versions(),
        }
        return payload

    try:
        run_tasks(
            tasks,
            state,
            workers,
            backend,
            how.address,
            how.progress,
            on_outcome if journal else None,
            log,
        )
    except Interrupted as e:
        done, total = len(state.kept()), len(tasks)
        e.resume = resume_command(out, pickled) if out is not None else None
        partial = {"signal": e.name, "episodes_done": done, "episodes_total": total}
        e.payload = payload_of({**partial, "resume": e.resume})
        if out is not None:
            outputs.write_numbers(out, e.payload)
            write_failures_log(out, state.sorted_failures(names, labels))
        raise
    except BaseException:
        if out is not None and state.records:
            log(
                f"note: the {len(state.records)} finished episodes are kept in "
                f"{out / JOURNAL_FILE}; continue with: {resume_command(out, pickled)}"
            )
        raise
    finally:
        if journal is not None:
            journal.close()
    payload = payload_of()
    if out is not None:
        # The numbers first (a failing video or plot must not lose them), then the extras.
        failed = set(state.failures)
        outputs.write_numbers(out, payload)
        write_failures_log(out, state.sorted_failures(names, labels))
        try:
            if run["videos"]:
                payload["videos"] = videos.render_videos(
                    out, specs, scens, payload["episodes"], workers, how.progress, failed
                )
            if run["plots"]:
                outputs.write_plots(out, payload)
            outputs.write_pictures(out, scens)
            outputs.write_report(out, payload, plots=run["plots"])
        except Interrupted as e:  # the numbers are complete; a resume renders the rest
            e.resume = resume_command(out, pickled)
            e.payload = payload
            raise
    payload["run"]["wall_time_s"] = round(time.perf_counter() - t0, 2)
    if out is not None:
        report.write_json(out / "results.json", payload)
    return payload


def shift_seeds(scens: list[BenchmarkScenario], offset: int) -> list[BenchmarkScenario]:
    """The scenarios with their seeds moved by ``offset`` (>= 0; 0: the protocol's seeds)."""
    if isinstance(offset, bool) or not isinstance(offset, int) or offset < 0:
        raise ValueError(f"seed_offset must be an int >= 0, got {offset!r}")
    if offset == 0:
        return scens
    return [dataclasses.replace(s, base_seed=s.base_seed + offset) for s in scens]
