"""Output files: ``results.json``, ``results.csv``, ``episodes.csv``, ``results.md`` and plots.

Every file is written to a temporary file in the output folder and renamed into place, so a
reader sees either the previous complete file or the new complete one.

Non-finite numbers: ``results.json`` is strict JSON, so NaN (no value: an interval of fewer than
two values, the rate of no episode) is written ``null`` and an infinity (a time to collision
that never came) the string ``"inf"`` (``"-inf"``); :func:`decode_number` reads it back. The
CSVs write ``inf`` (``float("inf")`` reads it) and leave ``None`` and NaN empty; the tables
write ``∞`` and ``–``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from socnav_agents.benchmark.policy_specs import DISPLAY_NAMES, PRIVILEGED_MARK
from socnav_agents.benchmark.schema import PAIRED_CONTINUOUS, RECORD_KEYS, SOCIAL_METRICS, title
from socnav_agents.benchmark.stats import MEAN_METRICS, MEDIAN_METRICS, RATE_METRICS
from socnav_envs.files import atomic_write_bytes, atomic_write_text

#: The format of ``results.json``: 2 adds the social metrics, ``information`` per policy and
#: infinities as ``"inf"`` (version 1 wrote them ``null``).
RESULTS_VERSION = 2
#: The versions :func:`socnav_agents.benchmark.outputs.load_results` reads (a version-1 run's
#: metrics that it does not record show no values).
READABLE_VERSIONS = (1, 2)
PLOT_SUCCESS = "bench_success_collision.png"
PLOT_TIME = "bench_time_vs_extra_distance.png"

__all__ = ["atomic_write_bytes", "atomic_write_text"]  # re-exported for bench.py


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _strict_numbers(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, dict):
        return {k: _strict_numbers(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_strict_numbers(v) for v in obj]
    return obj


def decode_number(value: Any) -> Any:
    """A number of ``results.json`` as written: ``"inf"`` / ``"-inf"`` -> ``±inf``."""
    if value == "inf":
        return math.inf
    if value == "-inf":
        return -math.inf
    return value


def write_json(path: Path, payload: dict[str, Any]) -> Path:
    """Strict JSON (NaN -> null, ±inf -> "inf" / "-inf")."""
    text = json.dumps(_strict_numbers(payload), indent=1, default=_json_default, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def summary_columns() -> list[str]:
    """The columns of ``results.csv``."""
    cols = ["scenario", "policy", "information", "episodes"]
    for k in RATE_METRICS:
        cols += [k, f"{k}_ci_low", f"{k}_ci_high"]
    for k in MEAN_METRICS:
        cols += [k, f"{k}_ci_low", f"{k}_ci_high", f"{k}_n", f"{k}_missing"]
    for k in MEDIAN_METRICS:
        cols += [k, f"{k}_ci_low", f"{k}_ci_high", f"{k}_n", f"{k}_missing"]
        cols += [f"{k}_finite_fraction"]
    cols.append("reference")
    for k in ("success", "collision"):
        cols += [f"{k}_b", f"{k}_c", f"{k}_diff", f"{k}_p", f"{k}_p_holm"]
    for k in PAIRED_CONTINUOUS:
        cols += [f"{k}_pairs", f"{k}_diff", f"{k}_p", f"{k}_p_holm"]
    return cols


def _fmt_csv(v: Any) -> Any:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return repr(v)  # inf -> "inf"
    return v


def _summary_line(r: dict, p: dict | None, information: str) -> list[Any]:
    line = [r["scenario"], r["policy"], information, r["episodes"]]
    for k in RATE_METRICS:
        line += [r[k]["rate"], *r[k]["ci95"]]
    for k in MEAN_METRICS:
        m = r.get(k) or {"mean": None, "ci95": [None, None], "n": 0}
        line += [m["mean"], *m["ci95"], m["n"], m.get("missing")]
    for k in MEDIAN_METRICS:
        m = r[k]
        line += [m["median"], *m["ci95"], m["n"], m["missing"], m["finite_fraction"]]
    if p is None:
        return line + [""] * (1 + 10 + 4 * len(PAIRED_CONTINUOUS))
    line.append(p["reference"])
    for k in ("success", "collision"):
        m = p[k]
        line += [m["b"], m["c"], m["difference"], m["p_value"], m.get("p_holm")]
    for k in PAIRED_CONTINUOUS:
        m = p[k]
        line += [m["n"], m["difference"], m["p_value"], m.get("p_holm")]
    return line


def write_csvs(
    out: Path,
    rows: Sequence[dict],
    paired: Sequence[dict],
    episodes,
    information: dict[str, str] | None = None,
) -> None:
    """``results.csv`` (one row per scenario x policy) and ``episodes.csv`` (one per episode);
    ``information``: label -> what the policy acts on (default observations)."""
    information = information or {}
    pmap = {(p["scenario"], p["policy"]): p for p in paired}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(summary_columns())
    for r in rows:
        p = pmap.get((r["scenario"], r["policy"]))
        line = _summary_line(r, p, information.get(r["policy"], "observations"))
        w.writerow([_fmt_csv(v) for v in line])
    atomic_write_text(out / "results.csv", buf.getvalue())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RECORD_KEYS)
    for e in episodes:  # runs before "retrains" was recorded have no such key
        w.writerow([_fmt_csv(e.get(c)) for c in RECORD_KEYS])
    atomic_write_text(out / "episodes.csv", buf.getvalue())


def _rate(m: dict) -> str:
    if m["rate"] is None or not math.isfinite(m["rate"]):
        return "–"
    lo, hi = m["ci95"]
    return f"{m['rate']:.2f} [{lo:.2f}, {hi:.2f}]"


def format_mean(m: dict, digits: int = 2, show_n: bool = False) -> str:
    """A mean entry of :func:`~socnav_agents.benchmark.stats.summarize_group` as its table
    cell: ``mean [lo, hi]``, ``mean (1 episode)`` without an interval, ``–`` without a value;
    with ``show_n``, `` (n = k)`` when values were left out (None, inf)."""
    left_out = show_n and (m.get("missing") or m.get("infinite"))
    if not m["n"] or m["mean"] is None or not math.isfinite(m["mean"]):
        return "– (n = 0)" if left_out else "–"
    lo, hi = m["ci95"]
    if lo is None or not (math.isfinite(lo) and math.isfinite(hi)):  # one value: no interval
        return f"{m['mean']:.{digits}f} (1 episode)"
    text = f"{m['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
    return f"{text} (n = {m['n']})" if left_out else text


def _num(x: float | None, digits: int) -> str:
    if x is None or math.isnan(x):
        return "–"
    return ("∞" if x > 0 else "-∞") if math.isinf(x) else f"{x:.{digits}f}"


def _median(m: dict, digits: int = 2) -> str:
    """``median [lo, hi]; finite k %`` (``∞`` where the time to collision never came)."""
    if not m["n"]:
        return "–"
    lo, hi = m["ci95"]
    text = _num(m["median"], digits)
    if lo is not None and not math.isnan(lo):
        text += f" [{_num(lo, digits)}, {_num(hi, digits)}]"
    return f"{text}; finite {100 * m['finite_fraction']:.0f} %"


def format_stat(m: dict, digits: int = 3) -> str:
    """A social metric's table cell: its median (with the finite fraction) or its mean, with the
    counts left out (:func:`format_mean` with ``show_n``)."""
    return _median(m, 2) if "median" in m else format_mean(m, digits, show_n=True)


def _p(p: float) -> str:
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def _p_holm(test: dict) -> str:
    return "–" if test.get("p_holm") is None else _p(test["p_holm"])


def _diff(d: float | None) -> str:
    if d is None or math.isnan(d):
        return "–"
    return ("+∞" if d > 0 else "-∞") if math.isinf(d) else f"{d:+.3f}"


def _cell_text(text: str, limit: int = 160) -> str:
    """One line of a table cell: no pipes or newlines, at most ``limit`` characters."""
    text = " ".join(str(text).split()).replace("|", "\\|")
    return text if len(text) <= limit else text[: limit - 1] + "…"


def display(label: str, privileged: Sequence[str] = ()) -> str:
    """The table name of a policy: its display name, marked if it is privileged."""
    text = DISPLAY_NAMES.get(label, label)
    return f"{text} {PRIVILEGED_MARK}" if label in privileged else text


def privileged_note(privileged: Sequence[str]) -> list[str]:
    """The footnote of the mark (nothing when no policy is privileged)."""
    if not privileged:
        return []
    return [
        f"{PRIVILEGED_MARK} privileged: the policy uses the simulator's human model or future "
        "states (e.g. SARL's `query_env` lookahead), which a real robot does not have; the other "
        "policies act on the observation alone.",
        "",
    ]


def _metric_table_head(intro: str, keys: Sequence[str]) -> list[str]:
    """A blank line, ``intro``, a blank line and the header of a scenario x method table with
    one column per metric of ``keys``."""
    return [
        "",
        intro,
        "",
        "| scenario | method | " + " | ".join(title(k) for k in keys) + " |",
        "|---|---|" + "---|" * len(keys),
    ]


def social_table(rows: Sequence[dict], name) -> list[str]:
    """The "Social metrics" section: mean [95 % interval] per policy x scenario (the minimum
    time to collision: median, with its fraction of finite values)."""
    keys = [k for k in SOCIAL_METRICS if rows and k in rows[0]]
    if not keys:
        return []
    lines = [
        "",
        "## Social metrics",
        *_metric_table_head(
            "Means over all episodes with their 95 % bootstrap interval; the minimum time to "
            "collision is the median over all episodes (∞: no human ever on a collision course) "
            "with the fraction of episodes where it is finite. An episode without a value (e.g. "
            "the humans' counterfactual delay when the scenario does not compute it) is left "
            "out; (n = k) then gives the episodes counted.",
            keys,
        ),
    ]
    for r in rows:
        cells = " | ".join(format_stat(r[k]) for k in keys)
        lines.append(f"| {r['scenario']} | {name(r['policy'])} | {cells} |")
    return lines


def social_paired_table(paired: Sequence[dict], name) -> list[str]:
    """Wilcoxon signed-rank tests of the social metrics: difference (Holm-adjusted p)."""
    keys = [k for k in PAIRED_CONTINUOUS if paired and k in paired[0]]
    if not keys:
        return []
    lines = _metric_table_head(
        "Social metrics: two-sided Wilcoxon signed-rank tests on the seeds where both policies "
        "have a value; each cell is the difference method − reference (mean of the paired "
        "differences; for the time to collision their median) and, in brackets, the p-value "
        "adjusted (Holm) over this run's scenarios, per method and metric.",
        keys,
    )
    for p in paired:
        cells = []
        for k in keys:
            t = p[k]
            cells.append("–" if not t["n"] else f"{_diff(t['difference'])} ({_p_holm(t)})")
        lines.append(f"| {p['scenario']} | {name(p['policy'])} | {' | '.join(cells)} |")
    return lines


def partial_banner(partial: dict) -> list[str]:
    """The warning at the top of an interrupted run's results.md."""
    resume = partial.get("resume")
    return [
        f"> **Partial results**: the run was interrupted ({partial['signal']}) after "
        f"{partial['episodes_done']} of {partial['episodes_total']} episodes; the rows count "
        "only the episodes that finished." + (f" Continue it with `{resume}`." if resume else ""),
        "",
    ]


def failed_section(failures: Sequence[dict], privileged: Sequence[str] = ()) -> list[str]:
    """The "Failed" section: one row per failed policy x scenario."""
    lines = [
        "## Failed",
        "",
        "These policy × scenario cells stopped at the episode below: it failed (the policy raised, "
        "returned an action outside the action space or exceeded the step timeout), its later "
        "seeds were skipped, and the rows above count only the episodes before it. Every other "
        "cell ran in full. Tracebacks: `failures.log`.",
        "",
        "| scenario | method | seed | failure | error |",
        "|---|---|---|---|---|",
    ]
    for f in failures:
        lines.append(
            f"| {f['scenario']} | {display(f['policy'], privileged)} | {f['seed']} | "
            f"{f['kind']} | {_cell_text(f['error'])} |"
        )
    return [*lines, ""]


def markdown_table(
    rows: Sequence[dict],
    paired: Sequence[dict],
    scenarios: dict[str, dict],
    reference: str | None,
    reference_note: str | None = None,
    failures: Sequence[dict] | None = None,
    partial: dict | None = None,
    privileged: Sequence[str] = (),
    policies: Sequence[dict] = (),
) -> str:
    """The paper's table layout (scenario | method | success | collision | time | extra distance),
    the failed cells, then the other metrics, the social metrics and the paired tests; an
    interrupted run (``partial``) is marked as such at the top; the labels in ``privileged``
    (policies that use the simulator's human model) carry :data:`PRIVILEGED_MARK`."""
    name = lambda p: display(p, privileged)  # noqa: E731
    failed = {(f["scenario"], f["policy"]) for f in failures or ()}
    lines = [
        "# Benchmark results" + (" (partial)" if partial else ""),
        "",
        *(partial_banner(partial) if partial else []),
        "Values are rates or means with their 95 % interval (Wilson for rates, bootstrap for "
        "means). Time, extra-distance ratio (d_plan / d_real) and path length are over successful "
        "episodes; discomfort frequency and minimum distance over all episodes.",
        "",
        *privileged_note(privileged),
        "| scenario | method | success | collision | time (s) | extra-distance ratio |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        mark = " (failed)" if (r["scenario"], r["policy"]) in failed else ""
        lines.append(
            f"| {r['scenario']} | {name(r['policy'])}{mark} | {_rate(r['success'])} | "
            f"{_rate(r['collision'])} | {format_mean(r['time_s'])} | "
            f"{format_mean(r['extra_distance_ratio'], 3)} |"
        )
    lines.append("")
    if failures:
        lines += failed_section(failures, privileged)
    lines += [
        "## Other metrics",
        "",
        "| scenario | method | episodes | timeout | path length (m) | discomfort frequency | "
        "min distance (m) | retrains / episode |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        retrains = r.get("retrains")  # summaries of older runs have none
        lines.append(
            f"| {r['scenario']} | {name(r['policy'])} | {r['episodes']} | {_rate(r['timeout'])} | "
            f"{format_mean(r['path_length_m'])} | {format_mean(r['discomfort_frequency'], 3)} | "
            f"{format_mean(r['min_distance_m'])} | {format_mean(retrains) if retrains else '–'} |"
        )
    lines += social_table(rows, name)
    lines += ["", f"## Paired tests against {name(reference) if reference else 'a reference'}", ""]
    if paired:
        lines += [
            "Exact McNemar tests on the same seeds. b: episodes only the reference succeeded "
            "(collided), c: only the method; difference = method − reference rate. Holm: the "
            "p-value adjusted (Holm) over this run's scenarios, per method and metric.",
            "",
            "| scenario | method | success b / c | success difference | success p | "
            "success p (Holm) | collision b / c | collision difference | collision p | "
            "collision p (Holm) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for p in paired:
            s, c = p["success"], p["collision"]
            lines.append(
                f"| {p['scenario']} | {name(p['policy'])} | {s['b']} / {s['c']} | "
                f"{_diff(s['difference'])} | {_p(s['p_value'])} | {_p_holm(s)} | "
                f"{c['b']} / {c['c']} | {_diff(c['difference'])} | {_p(c['p_value'])} | "
                f"{_p_holm(c)} |"
            )
        lines += social_paired_table(paired, name)
    else:
        lines.append(reference_note or "No paired tests.")
    if policies:
        lines += [
            "",
            "## Policies",
            "",
            "| method | spec | kind | acts on |",
            "|---|---|---|---|",
        ]
        for p in policies:
            what = p.get("information") or "observations"
            lines.append(
                f"| {name(p['label'])} | `{_cell_text(p['spec'])}` | {p['kind']} | "
                f"{'privileged information' if what == 'privileged' else 'observations'} |"
            )
    lines += ["", "## Scenarios", ""]
    for s in scenarios.values():
        lines.append(f"* `{s['name']}`: {s['description']} (`{s['env_id']}`, seeds {s['seeds']})")
    return "\n".join(lines) + "\n"


def _style(policies: Sequence[str]):
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {p: cmap(i % 10) for i, p in enumerate(policies)}


def error_bars(value, lo, hi):
    """Error-bar lengths from an interval, never negative (a bootstrap interval of constant
    values can sit 1 ulp above the mean), zero where there is no interval (one value)."""
    import numpy as np

    v, lo, hi = (np.asarray(a, dtype=float) for a in (value, lo, hi))
    return [np.nan_to_num(np.maximum(v - lo, 0.0)), np.nan_to_num(np.maximum(hi - v, 0.0))]


def plot_rates(path: Path, rows: Sequence[dict], policies, scenarios, privileged=()) -> Path:
    """Success and collision rates with Wilson intervals, grouped by scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    colors = _style(policies)
    by = {(r["scenario"], r["policy"]): r for r in rows}
    x = np.arange(len(scenarios))
    width = 0.8 / max(1, len(policies))
    fig, axes = plt.subplots(2, 1, figsize=(max(6.0, 1.4 * len(scenarios) + 2), 6.5), sharex=True)
    for ax, key in zip(axes, ("success", "collision")):
        for j, pol in enumerate(policies):
            vals = [by[(s, pol)][key] for s in scenarios]
            rate = np.array([v["rate"] for v in vals], dtype=float)
            lo = np.array([v["ci95"][0] for v in vals], dtype=float)
            hi = np.array([v["ci95"][1] for v in vals], dtype=float)
            ax.bar(
                x + (j - (len(policies) - 1) / 2) * width,
                rate,
                width,
                yerr=error_bars(rate, lo, hi),
                capsize=2,
                color=colors[pol],
                label=display(pol, privileged),
            )
        ax.set_ylabel(f"{key} rate")
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.suptitle("Success and collision rates (95 % Wilson intervals)", fontsize=11)
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.955),
        ncol=min(5, len(policies)),
        fontsize=8,
    )
    axes[1].set_xticks(x, scenarios, rotation=30, ha="right", fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.91))
    return _save(fig, path)


def plot_time_distance(
    path: Path, rows: Sequence[dict], policies, scenarios, privileged=()
) -> Path:
    """Mean time vs. extra-distance ratio of successful episodes, one panel per scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = _style(policies)
    by = {(r["scenario"], r["policy"]): r for r in rows}
    n = len(scenarios)
    cols = min(3, n)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.4 * nrows), squeeze=False)
    for ax, scen in zip(axes.flat, scenarios):
        for pol in policies:
            r = by[(scen, pol)]
            t, d = r["time_s"], r["extra_distance_ratio"]
            if not t["n"]:
                continue
            ax.errorbar(
                d["mean"],
                t["mean"],
                xerr=error_bars([d["mean"]], [d["ci95"][0]], [d["ci95"][1]]),
                yerr=error_bars([t["mean"]], [t["ci95"][0]], [t["ci95"][1]]),
                fmt="o",
                capsize=2,
                color=colors[pol],
                label=display(pol, privileged),
            )
        if not any(by[(scen, pol)]["time_s"]["n"] for pol in policies):
            ax.text(0.5, 0.5, "no successful episode", ha="center", transform=ax.transAxes)
        ax.set_title(scen, fontsize=9)
        ax.set_xlabel("extra-distance ratio d_plan / d_real")
        ax.set_ylabel("time of successes (s)")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="upper center", ncol=min(5, len(labels)), fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
