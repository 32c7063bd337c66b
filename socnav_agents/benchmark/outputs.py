"""The run's outputs: the ``results.json`` payload, the tables, plots and report, and reading an
earlier run back (:func:`load_results`, :func:`reanalyse`).

This is the write end of the pipeline (plan -> execute -> journal -> analyse -> write): it
writes what it is given (the episodes, the ``videos`` entries of
:mod:`socnav_agents.benchmark.videos`) and never runs an episode or a video itself.
"""

from __future__ import annotations

import math
import os
import platform
import sys
from pathlib import Path
from typing import Any

from socnav_agents.benchmark import report, report_html
from socnav_agents.benchmark.policy_specs import INFORMATION, REFERENCE_POLICY
from socnav_agents.benchmark.schema import METRIC_KEYS, RATE_METRICS
from socnav_agents.benchmark.stats import summarize
from socnav_agents.common.jsonfiles import read_json

#: The keys of a failure in ``results.json`` (the traceback goes to ``failures.log``).
FAILURE_KEYS = ("scenario", "policy", "seed", "kind", "error")


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("numpy", "torch", "gymnasium", "pymunk", "pyrvo", "stable_baselines3", "ray"):
        if name in sys.modules:
            try:
                out[name] = version(name.replace("_", "-"))
            except PackageNotFoundError:
                out[name] = getattr(sys.modules[name], "__version__", "?")
    return out


def analyse(records, labels: list[str], names: list[str], reference: str | None, log):
    """Summary rows, paired tests and the note on a missing reference (or ``None``)."""
    note = None
    if reference is not None and reference not in labels:
        note = (
            f"The reference {reference!r} is not in this run, so there are no paired tests: add it "
            f"to --policies, or pick one of {labels} with --reference."
        )
        log(f"note: {note}")
    rows, paired = summarize(records, labels, names, reference)
    return rows, paired, note


def build_payload(
    specs, scens, episodes, records, failures, reference, log, partial=None
) -> dict[str, Any]:
    """``results.json`` without its ``run`` record: the episodes, their statistics, the failed
    cells and, for an interrupted run, ``partial`` (else ``None``)."""
    labels = [s.label for s in specs]
    rows, paired, note = analyse(records, labels, [s.name for s in scens], reference, log)
    scen_defs = {s.name: {**s.to_dict(), "episodes_run": len(s.seeds(episodes))} for s in scens}
    return {
        "version": report.RESULTS_VERSION,
        "reference": reference if note is None else None,
        "reference_note": note,
        "policies": [
            {
                "label": s.label,
                "display": s.display,
                "spec": s.spec,
                "kind": s.kind,
                "information": s.information or "observations",
            }
            for s in specs
        ],
        "scenarios": scen_defs,
        "summary": rows,
        "paired": paired,
        "episodes": records,
        "failures": [{k: f[k] for k in FAILURE_KEYS} for f in failures],
        "partial": partial,
        "videos": [],
    }


def information(payload: dict[str, Any]) -> dict[str, str]:
    """Policy label -> what it acts on (``"observations"`` for runs that predate the mark)."""
    return {p["label"]: p.get("information") or "observations" for p in payload["policies"]}


def privileged(payload: dict[str, Any]) -> list[str]:
    """The labels of the privileged policies of ``payload``."""
    return [label for label, what in information(payload).items() if what == "privileged"]


def write_numbers(out: Path, payload: dict[str, Any]) -> None:
    """results.json, results.csv, episodes.csv and results.md of ``payload`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    report.write_json(out / "results.json", payload)
    report.write_csvs(
        out, payload["summary"], payload["paired"], payload["episodes"], information(payload)
    )
    md = markdown(payload)
    report.atomic_write_text(out / "results.md", md)
    # the tables only: plots or pictures in the folder may be an earlier run's until redrawn
    write_report(out, payload, md=md, plots=False, pictures=None)


def markdown(payload: dict[str, Any]) -> str:
    """The text of ``results.md`` of ``payload``."""
    return report.markdown_table(
        payload["summary"],
        payload["paired"],
        payload["scenarios"],
        payload["reference"],
        payload["reference_note"],
        failures=payload.get("failures"),
        partial=payload.get("partial"),
        privileged=privileged(payload),
        policies=payload["policies"],
    )


def write_report(
    out: Path,
    payload: dict[str, Any],
    md: str | None = None,
    plots: bool = True,
    pictures: tuple[Path, ...] | None = (),
) -> Path:
    """``out/report.html``: the tables, the videos of ``payload`` and, with ``plots``, the plots
    in ``out``; the scenario pictures of ``out/scenarios`` and the ``pictures`` folders
    (``None``: no pictures)."""
    marked = privileged(payload)
    labels = {p["label"]: report.display(p["label"], marked) for p in payload["policies"]}
    folders = () if pictures is None else (out / report_html.PICTURE_DIR, *pictures)
    page = report_html.render_report(
        payload,
        md if md is not None else markdown(payload),
        labels,
        plots=[out / p for p in (report.PLOT_SUCCESS, report.PLOT_TIME)] if plots else (),
        pictures=folders,
    )
    return report_html.write_report(out, page)


def write_pictures(out: Path, scens) -> None:
    """Each scenario's picture in ``out/scenarios/`` (see :mod:`report_html`)."""
    report_html.write_pictures(out, scens)


def write_plots(out: Path, payload: dict[str, Any]) -> None:
    labels = [p["label"] for p in payload["policies"]]
    names = list(payload["scenarios"])
    marked = privileged(payload)
    report.plot_rates(out / report.PLOT_SUCCESS, payload["summary"], labels, names, marked)
    report.plot_time_distance(out / report.PLOT_TIME, payload["summary"], labels, names, marked)


_FLAGS = RATE_METRICS


def _valid_metric(key: str, value: Any) -> bool:
    """An episode flag is a bool; every other metric a number (not a bool) or None."""
    if key in _FLAGS:
        return isinstance(value, bool)
    if value is None:
        return True
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    return number and not math.isnan(value)


def load_results(path: str | Path) -> dict[str, Any]:
    """An earlier run's ``results.json`` (or the folder holding it), checked.

    Raises:
        ValueError: a missing or unreadable file, another results version, or content that is
            not a benchmark run's (missing keys, episodes of unknown policies or scenarios).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    missing = f"no benchmark results at {path}"
    payload = read_json(path, ValueError, missing, f"{path} is not a readable results.json")
    if not isinstance(payload, dict) or payload.get("version") not in report.READABLE_VERSIONS:
        found = payload.get("version") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(
            f"{path}: results version {found!r}, this socnav reads versions "
            f"{', '.join(map(str, report.READABLE_VERSIONS))}"
        )
    keys = ("policies", "scenarios", "episodes", "videos", "run")
    missing = [k for k in keys if k not in payload]
    if missing:
        raise ValueError(f"{path}: not a benchmark run's results, missing {missing}")
    shapes = {"policies": list, "scenarios": dict, "episodes": list, "videos": list}
    wrong = [k for k, kind in shapes.items() if not isinstance(payload[k], kind)]
    if wrong:
        raise ValueError(f"{path}: {wrong} must be {[shapes[k].__name__ for k in wrong]}")
    labels = {p.get("label") for p in payload["policies"] if isinstance(p, dict)}
    for p in payload["policies"]:
        what = p.get("information") if isinstance(p, dict) else None
        if what is not None and what not in INFORMATION:
            raise ValueError(
                f"{path}: policy {p.get('label')!r} has information={what!r}; expected one of "
                f"{list(INFORMATION)}"
            )
    needed = {"scenario", "policy", "seed", *RATE_METRICS}
    episodes = payload["episodes"]
    # a run of an older socnav records fewer metrics: the same ones in every episode
    recorded = [k for k in METRIC_KEYS if episodes and k in episodes[0]]
    for i, ep in enumerate(episodes):
        if not isinstance(ep, dict) or not needed <= ep.keys():
            have = sorted(ep) if isinstance(ep, dict) else type(ep).__name__
            raise ValueError(f"{path}: episode {i} lacks {sorted(needed)} (has {have})")
        if [k for k in METRIC_KEYS if k in ep] != recorded:
            raise ValueError(
                f"{path}: episode {i} records the metrics {[k for k in METRIC_KEYS if k in ep]}, "
                f"episode 0 {recorded}: the episodes of one run record the same metrics"
            )
        if ep["policy"] not in labels or ep["scenario"] not in payload["scenarios"]:
            raise ValueError(
                f"{path}: episode {i} is of policy {ep['policy']!r} @ {ep['scenario']!r}, which "
                f"the run does not list (policies {sorted(labels)})"
            )
        for key in (*recorded, *(("retrains",) if "retrains" in ep else ())):
            ep[key] = report.decode_number(ep[key])
            if not _valid_metric(key, ep[key]):
                allowed = "true or false" if key in _FLAGS else 'a number, "inf" or null'
                raise ValueError(f"{path}: episode {i} has {key}={ep[key]!r}; expected {allowed}")
    payload["metrics_not_recorded"] = [k for k in METRIC_KEYS if k not in recorded]
    for ep in episodes:  # metrics the run did not record: no value (left out of the statistics)
        for key in payload["metrics_not_recorded"]:
            ep[key] = None
    if not all(isinstance(v, dict) and isinstance(v.get("path"), str) for v in payload["videos"]):
        raise ValueError(f"{path}: every entry of 'videos' needs a 'path' string")
    return payload


def reanalyse(
    results: str | Path,
    reference: str | None = REFERENCE_POLICY,
    out_dir: str | Path | None = None,
    plots: bool = True,
    command: str | None = None,
    log=print,
) -> dict[str, Any]:
    """Recompute the statistics of an earlier run from its episodes, without running any.

    For another ``reference`` of the paired tests, or the tables and plots of a newer socnav.
    The episodes, scenarios, policies and ``run`` record are kept; the summary, the paired tests
    and every output file are rewritten, in ``out_dir`` (default: the run's own folder).

    Args:
        results: the run's folder or its ``results.json`` (checked by :func:`load_results`).
        reference: label of the policy the others are paired-tested against.
        out_dir: where to write; the run's videos stay where they are (their paths in
            ``results.json`` are made relative to ``out_dir``).
        plots: write the PNG plots.
        command: the command line, recorded in ``results.json`` under ``reanalysis``.
    """
    source = Path(results)
    source_dir = source if source.is_dir() else source.parent
    payload = load_results(source)
    missing = payload.pop("metrics_not_recorded")
    if missing:
        log(f"note: {source} does not record {missing} (an older socnav); they show no values")
    labels = [p["label"] for p in payload["policies"]]
    records = payload["episodes"]
    rows, paired, note = analyse(records, labels, list(payload["scenarios"]), reference, log)
    out = Path(out_dir) if out_dir is not None else source_dir
    for video in payload["videos"]:
        video["path"] = os.path.relpath(source_dir / video["path"], out)
    payload.update(
        version=report.RESULTS_VERSION,  # rewritten in this socnav's format
        summary=rows,
        paired=paired,
        reference=reference if note is None else None,
        reference_note=note,
        reanalysis={"source": str(source), "command": command, "versions": versions()},
    )
    write_numbers(out, payload)
    if plots:
        write_plots(out, payload)
    write_report(out, payload, plots=plots, pictures=(source_dir / report_html.PICTURE_DIR,))
    return payload
