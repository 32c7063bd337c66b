"""``run_benchmark``: policies x scenarios -> episodes -> statistics -> output folder."""

from __future__ import annotations

import platform
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from socnav_agents.benchmark import report
from socnav_agents.benchmark.policies import (
    DEFAULT_POLICIES,
    FALLBACK_POLICY,
    REFERENCE_POLICY,
    PolicyError,
    PolicySpec,
    build_policy,
    parse_policy_spec,
)
from socnav_agents.benchmark.runner import (
    METRIC_KEYS,
    VideoTask,
    default_workers,
    limit_torch_threads,
    record_videos,
    run_episodes,
)
from socnav_agents.benchmark.scenarios import Scenario, get_scenarios
from socnav_agents.benchmark.stats import summarize


def check_policy(spec: PolicySpec, scenario: Scenario) -> None:
    """Build ``spec`` for ``scenario`` and check its first action (fails fast, before workers).

    Raises:
        PolicyError: the policy cannot be built, or its action does not fit the action space.
    """
    env = scenario.make_env()
    try:
        policy = build_policy(spec, env, scenario.name)
        policy.reset()
        obs, _ = env.reset(seed=scenario.base_seed)
        policy.act(obs)
    finally:
        env.close()
        limit_torch_threads()


def resolve_policies(
    specs: Sequence[str] | None, scenario: Scenario, log=print
) -> list[PolicySpec]:
    """Parse and check the specs; ``None`` means :data:`DEFAULT_POLICIES`, of which those that
    cannot be built (weights or modules not there yet) are skipped with a warning, and then
    :data:`FALLBACK_POLICY` is added as a floor."""
    defaults = specs is None
    parsed = [parse_policy_spec(s) for s in (DEFAULT_POLICIES if defaults else specs)]
    if not parsed:
        raise PolicyError("no policy given")
    out = []
    for spec in parsed:
        try:
            check_policy(spec, scenario)
        except PolicyError as e:
            if not defaults:
                raise
            log(f"warning: skipping default policy {spec.label!r}: {e}")
            continue
        out.append(spec)
    if defaults and len(out) < len(parsed) and FALLBACK_POLICY not in [s.label for s in out]:
        spec = parse_policy_spec(FALLBACK_POLICY)
        check_policy(spec, scenario)
        log(f"note: adding {FALLBACK_POLICY!r} as a floor while default policies are missing")
        out.append(spec)
    if not out:
        raise PolicyError(
            f"none of the default policies {list(DEFAULT_POLICIES)} can be built; name some with "
            "--policies (e.g. --policies orca goal-seeking)"
        )
    return out


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("numpy", "torch", "gymnasium", "pymunk", "pyrvo", "stable_baselines3", "ray"):
        if name in sys.modules:
            try:
                out[name] = version(name.replace("_", "-"))
            except PackageNotFoundError:
                out[name] = getattr(sys.modules[name], "__version__", "?")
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
    log=print,
) -> dict[str, Any]:
    """Run the benchmark and write its output folder.

    Args:
        policies: policy specs (see :mod:`socnav_agents.benchmark.policies`); ``None``: the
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

    Returns:
        The content of ``results.json``.
    """
    t0 = time.perf_counter()
    scens = get_scenarios(scenarios)
    specs = resolve_policies(policies, scens[0], log=log)
    labels = [s.label for s in specs]
    workers = default_workers() if workers is None else int(workers)
    records = run_episodes(specs, scens, episodes, workers, backend, address, progress)
    if reference is not None and reference not in labels:
        note = (
            f"The reference {reference!r} is not in this run, so there are no paired tests: add it "
            f"to --policies, or pick one of {labels} with --reference."
        )
        log(f"note: {note}")
    else:
        note = None
    rows, paired = summarize(records, labels, [s.name for s in scens], reference)
    scen_defs = {s.name: {**s.to_dict(), "episodes_run": len(s.seeds(episodes))} for s in scens}
    payload: dict[str, Any] = {
        "version": report.RESULTS_VERSION,
        "reference": reference if note is None else None,
        "reference_note": note,
        "policies": [
            {"label": s.label, "display": s.display, "spec": s.spec, "kind": s.kind} for s in specs
        ],
        "scenarios": scen_defs,
        "summary": rows,
        "paired": paired,
        "episodes": records,
        "videos": [],
    }
    payload["run"] = {
        "command": command,
        "backend": backend,
        "workers": workers,
        "episodes_wall_time_s": round(time.perf_counter() - t0, 2),
        "versions": _versions(),
    }
    if out_dir is not None:
        # The numbers first (a failing video or plot must not lose them), then the extras.
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        report.write_json(out / "results.json", payload)
        report.write_csvs(out, rows, paired, records)
        md = report.markdown_table(rows, paired, scen_defs, payload["reference"], note)
        report.atomic_write_text(out / "results.md", md)
        if videos:
            payload["videos"] = _videos(out, specs, scens, records, workers, progress)
        if plots:
            names = [s.name for s in scens]
            report.plot_rates(out / report.PLOT_SUCCESS, rows, labels, names)
            report.plot_time_distance(out / report.PLOT_TIME, rows, labels, names)
    payload["run"]["wall_time_s"] = round(time.perf_counter() - t0, 2)
    if out_dir is not None:
        report.write_json(Path(out_dir) / "results.json", payload)
    return payload


def _videos(out: Path, specs, scens, records, workers: int, progress: bool) -> list[dict]:
    try:
        import imageio  # noqa: F401
    except ImportError:
        warnings.warn('no videos: imageio is missing (pip install "socnav[video]")', stacklevel=2)
        return []
    tasks, meta, expected = [], [], []
    for scen in scens:
        for spec in specs:
            eps = [r for r in records if r["scenario"] == scen.name and r["policy"] == spec.label]
            seed, why = report.representative_seed(eps)
            expected.append(next(r for r in eps if r["seed"] == seed))
            safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in spec.label)
            path = out / "videos" / f"{safe}__{scen.name}.mp4"
            path.parent.mkdir(parents=True, exist_ok=True)
            tasks.append(VideoTask(spec, scen, seed, str(path)))
            meta.append(
                {
                    "policy": spec.label,
                    "scenario": scen.name,
                    "seed": seed,
                    "why": why,
                    "path": str(path.relative_to(out)),
                }
            )
    shown = record_videos(tasks, workers, progress)
    for m, got, want in zip(meta, shown, expected):
        m["cut_at_step"] = got["frames"] - 1 if got["cut"] else None
        # the rendered env must replay the benchmarked episode exactly
        m["matches_episode"] = got["cut"] or all(got[k] == want[k] for k in METRIC_KEYS)
        if not m["matches_episode"]:
            warnings.warn(
                f"the video of {m['policy']} @ {m['scenario']} (seed {m['seed']}) differs from "
                "the benchmarked episode: is the policy deterministic?",
                stacklevel=2,
            )
    return meta
