"""Confidence intervals, paired tests and the per policy x scenario summary.

* Rates (success, collision, timeout): Wilson score interval, 95 %.
* Means (time, extra-distance ratio, path length, discomfort, minimum distance, online
  retrains per episode, the social metrics): percentile bootstrap of the mean, 95 %, 2 000
  resamples from a fixed seed (so the intervals, like everything else in the results, are a
  pure function of the episodes). The minimum time to collision: its median, with a bootstrap
  interval of the median and the fraction of finite values. Which episodes each metric is over,
  and how ``None`` and ``inf`` are treated: :mod:`socnav_agents.benchmark.schema`.
* Paired comparison with the reference policy (SOCSARL-OL by default) on the same seeds: exact
  McNemar test (two-sided binomial test on the discordant pairs) for success and for collision;
  for each social metric the Wilcoxon signed-rank test (two-sided, normal approximation with
  the tie correction, zero differences dropped) on the seeds where both values exist; each
  with its Holm adjustment over the scenarios of the run (per policy and metric).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from socnav_agents.benchmark.schema import AGGREGATES, PAIRED_CONTINUOUS, RATE_METRICS

Z_95 = 1.959963984540054  # the 0.975 quantile of the standard normal
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0

#: Mean metrics -> which episodes they average over ("success" or "all").
MEAN_METRICS = {k: over for k, (stat, over) in AGGREGATES.items() if stat == "mean"}
#: Median metrics -> which episodes they are over.
MEDIAN_METRICS = {k: over for k, (stat, over) in AGGREGATES.items() if stat == "median"}


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate; ``(nan, nan)`` for ``n == 0``."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} must be within [0, n={n}]")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def bootstrap_mean_interval(
    values: Sequence[float],
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    level: float = 0.95,
    statistic: str = "mean",
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (or, ``statistic="median"``, of the median,
    which may be ``inf``); ``(nan, nan)`` for fewer than two values (one value gives no
    interval: resampling it would claim a zero-width one), ``(x, x)`` for constant values."""
    if statistic not in ("mean", "median"):
        raise ValueError(f"statistic={statistic!r}; allowed: 'mean', 'median'")
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return (math.nan, math.nan)
    if np.all(x == x[0]):  # constant values (no resampling round-off)
        return (float(x[0]), float(x[0]))
    rng = np.random.default_rng(seed)
    sample = x[rng.integers(0, x.size, size=(resamples, x.size))]
    if statistic == "mean":
        stats = sample.mean(axis=1)
    else:  # the lower median (an order statistic: no inf - inf in an average of two)
        stats = np.sort(sample, axis=1)[:, (x.size - 1) // 2]
    # "lower" for the median: an interpolation between inf and a number would be nan
    method = "linear" if statistic == "mean" else "lower"
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2], method=method)
    return (float(lo), float(hi))


def lower_median(values: Sequence[float]) -> float:
    """The lower median (``inf`` allowed); ``nan`` for no values."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    return float(x[(x.size - 1) // 2]) if x.size else math.nan


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts ``b`` and ``c``.

    ``b``: pairs where only the first policy succeeded, ``c``: only the second. Under the null both
    are equally likely, so ``min(b, c)`` is Binomial(b + c, 1/2); p = min(1, 2 P[X <= min(b, c)]).
    """
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def _values(pool: Sequence[dict[str, Any]], key: str) -> tuple[list[float], int]:
    """The non-``None`` values of ``key`` in ``pool`` and the count of ``None`` ones."""
    vals = [float(e[key]) for e in pool if e.get(key) is not None]
    return vals, len(pool) - len(vals)


def summarize_group(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Rates, means and medians (each with its 95 % interval) over one policy x scenario's
    episodes.

    A mean entry is ``{"mean", "n", "ci95", "over", "missing", "infinite"}``: ``n`` values used,
    ``missing`` episodes of its pool without a value (``None``), ``infinite`` with a non-finite
    one (both left out). A median entry is ``{"median", "n", "ci95", "over", "missing",
    "finite", "finite_fraction"}`` (``inf`` values kept in the median).
    """
    n = len(episodes)
    out: dict[str, Any] = {"episodes": n}
    for key in RATE_METRICS:
        k = sum(bool(e[key]) for e in episodes)
        lo, hi = wilson_interval(k, n)
        out[key] = {"rate": k / n if n else math.nan, "count": k, "ci95": [lo, hi]}
    succ = [e for e in episodes if e["success"]]
    for key, over in MEAN_METRICS.items():
        vals, missing = _values(succ if over == "success" else episodes, key)
        finite = [v for v in vals if math.isfinite(v)]
        out[key] = {
            **_located("mean", _mean(finite), finite, over, missing),
            "infinite": len(vals) - len(finite),
        }
    for key, over in MEDIAN_METRICS.items():
        vals, missing = _values(succ if over == "success" else episodes, key)
        if any(math.isnan(v) for v in vals):
            raise ValueError(f"{key} has a NaN value: a metric is a number, inf or None")
        finite = sum(math.isfinite(v) for v in vals)
        out[key] = {
            **_located("median", lower_median(vals), vals, over, missing),
            "finite": finite,
            "finite_fraction": finite / len(vals) if vals else math.nan,
        }
    return out


def paired_test(
    reference: Sequence[dict[str, Any]], other: Sequence[dict[str, Any]], key: str = "success"
) -> dict[str, Any]:
    """Exact McNemar test of ``key`` between two policies on the seeds both ran.

    Returns:
        ``n`` (pairs), ``b`` (only the reference has ``key``), ``c`` (only the other),
        ``difference`` (other rate − reference rate over the pairs) and ``p_value``.
    """
    ref = {e["seed"]: bool(e[key]) for e in reference}
    oth = {e["seed"]: bool(e[key]) for e in other}
    seeds = sorted(set(ref) & set(oth))
    b = sum(ref[s] and not oth[s] for s in seeds)
    c = sum(oth[s] and not ref[s] for s in seeds)
    n = len(seeds)
    return {
        "n": n,
        "b": b,
        "c": c,
        "difference": (c - b) / n if n else math.nan,
        "p_value": mcnemar_exact(b, c),
    }


def _ranks(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Average ranks (1-based) of ``x`` (``inf`` ranks last) and the sizes of its tie groups."""
    order = np.argsort(x, kind="stable")
    xs = x[order]
    ranks = np.empty(x.size, dtype=np.float64)
    sizes = []
    i = 0
    while i < x.size:
        j = i
        while j + 1 < x.size and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2 + 1
        sizes.append(j - i + 1)
        i = j + 1
    return ranks, np.asarray(sizes, dtype=np.float64)


def wilcoxon_signed_rank(differences: Sequence[float]) -> tuple[float, float]:
    """Two-sided Wilcoxon signed-rank test of paired differences; ``(W+, p)``.

    Zero differences are dropped (Wilcoxon's method); ties get average ranks and the variance
    its tie correction; the p-value is the normal approximation without continuity correction
    (``scipy.stats.wilcoxon(d, zero_method="wilcox", correction=False, method="approx")``).
    An infinite difference ranks above every finite one. No non-zero difference: ``p = 1``.
    """
    d = np.asarray(differences, dtype=np.float64)
    if np.any(np.isnan(d)):
        raise ValueError("a paired difference is NaN")
    d = d[d != 0]
    m = d.size
    if m == 0:
        return 0.0, 1.0
    ranks, ties = _ranks(np.abs(d))
    w_plus = float(ranks[d > 0].sum())
    mean = m * (m + 1) / 4
    var = m * (m + 1) * (2 * m + 1) / 24 - float(np.sum(ties**3 - ties)) / 48
    if var <= 0:
        return w_plus, 1.0
    z = (w_plus - mean) / math.sqrt(var)
    return w_plus, min(1.0, math.erfc(abs(z) / math.sqrt(2)))


def paired_metric_test(
    reference: Sequence[dict[str, Any]], other: Sequence[dict[str, Any]], key: str
) -> dict[str, Any]:
    """Wilcoxon signed-rank test of a continuous metric between two policies on the same seeds.

    Pairs: the seeds both ran where both values exist (not ``None``), and, for a metric over
    successes (:data:`MEAN_METRICS`), where both succeeded. A difference of two equal
    infinities is 0.

    Returns:
        ``n`` (pairs), ``w_plus`` (rank sum of the positive differences, other − reference),
        ``difference`` (mean of the finite paired differences for a mean metric, the lower
        median of the paired differences for a median one; ``nan`` without pairs) and
        ``p_value``.
    """
    stat, over = AGGREGATES[key]
    ok = (lambda e: e["success"]) if over == "success" else (lambda e: True)  # noqa: E731
    ref = {e["seed"]: e[key] for e in reference if e.get(key) is not None and ok(e)}
    oth = {e["seed"]: e[key] for e in other if e.get(key) is not None and ok(e)}
    seeds = sorted(set(ref) & set(oth))
    diffs = []
    for s in seeds:
        a, b = float(ref[s]), float(oth[s])
        diffs.append(0.0 if a == b else b - a)  # inf == inf: 0, not nan
    w_plus, p = wilcoxon_signed_rank(diffs)
    if stat == "median":
        difference = lower_median(diffs)
    else:
        finite = [x for x in diffs if math.isfinite(x)]
        difference = _mean(finite)
    return {"n": len(seeds), "w_plus": w_plus, "difference": difference, "p_value": p}


def holm_adjust(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (same order as given).

    The i-th smallest of m p-values becomes ``max_{j <= i} min(1, (m - j + 1) p_(j))``: reject
    where the adjusted value is below the level, with the family-wise error rate at that level.
    """
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    out = [math.nan] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        out[i] = running
    return out


def summarize(
    episodes: Iterable[dict[str, Any]],
    policies: Sequence[str],
    scenarios: Sequence[str],
    reference: str | None,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Summary rows (one per scenario x policy, in that order) and paired tests vs ``reference``.

    The paired tests are empty when ``reference`` is ``None`` or not among ``policies``.
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for e in episodes:
        groups.setdefault((e["scenario"], e["policy"]), []).append(e)
    rows, paired = [], []
    for scen in scenarios:
        for pol in policies:
            eps = groups.get((scen, pol), [])
            rows.append({"scenario": scen, "policy": pol, **summarize_group(eps)})
            if reference in policies and pol != reference:
                ref = groups.get((scen, reference), [])
                paired.append(
                    {
                        "scenario": scen,
                        "policy": pol,
                        "reference": reference,
                        "success": paired_test(ref, eps, "success"),
                        "collision": paired_test(ref, eps, "collision"),
                        **{k: paired_metric_test(ref, eps, k) for k in PAIRED_CONTINUOUS},
                    }
                )
    # Holm over the scenarios of each policy, for each metric separately.
    for pol in policies:
        family = [p for p in paired if p["policy"] == pol]
        for key in ("success", "collision", *PAIRED_CONTINUOUS):
            adjusted = holm_adjust([p[key]["p_value"] for p in family])
            for p, q in zip(family, adjusted):
                p[key]["p_holm"] = q
    return rows, paired


def _located(
    statistic: str, value: float, sample: Sequence[float], over: str, missing: int
) -> dict[str, Any]:
    """A location statistic's entry: ``{statistic: value, "n", "ci95" (the bootstrap interval
    of that statistic over ``sample``), "over", "missing"}``, in that order."""
    lo, hi = bootstrap_mean_interval(sample, statistic=statistic)
    return {statistic: value, "n": len(sample), "ci95": [lo, hi], "over": over, "missing": missing}


def representative_seed(episodes: Sequence[dict]) -> tuple[int, str]:
    """The seed of the median-time success (lower median, then lowest seed), else the first
    episode; and why it was chosen."""
    succ = sorted((e["time_s"], e["seed"]) for e in episodes if e["success"])
    if succ:
        return succ[(len(succ) - 1) // 2][1], "median-time success"
    return min(e["seed"] for e in episodes), "first episode (no success)"
