"""The benchmark's record schema, derived from the env's :class:`EpisodeMetrics` (one source).

A leaf module (it imports nothing of the benchmark package): the runner, the statistics, the
tables and the loader read their columns from here, so a field added to ``EpisodeMetrics``
reaches ``results.json``, ``results.csv``, ``episodes.csv`` and the tables with no edit here.

How each metric is summarised per policy x scenario (:data:`AGGREGATES`):

* ``bool`` fields (success, collision, timeout): rates with a Wilson interval;
* ``time_s``, ``extra_distance_ratio``, ``path_length_m``: means over the successful episodes
  (as the paper averages them);
* ``min_time_to_collision_s``: the **median** over all episodes, ``inf`` included (an episode
  where no human was ever on a collision course has an infinite TTC; a mean would be ``inf`` as
  soon as one is), with the fraction of episodes whose TTC is finite;
* every other number: the mean over all episodes.

A value of ``None`` (a metric not defined for the episode: the extra-distance ratio of a
failure, the counterfactual delays when the env's ``counterfactual_metrics`` is off) is left
out of its metric's statistics; ``missing`` counts such episodes. In a mean, a non-finite value
(``inf``, e.g. the minimum distance of an episode with no human in it) is left out too and
counted in ``infinite``; the median keeps it.
"""

from __future__ import annotations

import dataclasses
import hashlib

from socnav_envs.core.metrics import EpisodeMetrics

_FIELDS = dataclasses.fields(EpisodeMetrics)
#: Every field of ``EpisodeMetrics``, in its order: the metric columns of every record.
METRIC_KEYS: tuple[str, ...] = tuple(f.name for f in _FIELDS)
#: The episode flags (``bool`` fields): summarised as rates, paired-tested with McNemar.
RATE_METRICS: tuple[str, ...] = tuple(f.name for f in _FIELDS if f.type in ("bool", bool))
#: Route bookkeeping, recorded per episode but not summarised.
UNSUMMARISED = ("goals_reached", "num_goals")
#: Means over the successful episodes only.
OVER_SUCCESS = ("time_s", "extra_distance_ratio", "path_length_m")
#: Summarised by their median (``inf`` allowed) and their fraction of finite values.
MEDIAN_METRICS = ("min_time_to_collision_s",)
#: Per-episode keys the runner adds after the metrics: the steps, and the online retrains of a
#: policy that adapts (``None`` for one that does not).
EXTRA_KEYS = ("steps", "retrains")
#: One record: its identity, the metrics, the extras (the columns of ``episodes.csv``).
RECORD_KEYS: tuple[str, ...] = ("scenario", "policy", "seed", *METRIC_KEYS, *EXTRA_KEYS)

#: The metrics the paper's tables show (main table and "Other metrics").
CLASSIC_METRICS = (
    *RATE_METRICS,
    "time_s",
    "extra_distance_ratio",
    "path_length_m",
    "discomfort_frequency",
    "min_distance_m",
)


def _aggregates() -> dict[str, tuple[str, str]]:
    # the paper's means first, in the order of the earlier releases' tables, then the rest
    first = ("time_s", "extra_distance_ratio", "path_length_m", "discomfort_frequency")
    keys = [k for k in first if k in METRIC_KEYS]
    keys += [k for k in METRIC_KEYS if k not in keys]
    out: dict[str, tuple[str, str]] = {}
    for key in keys:
        if key in RATE_METRICS or key in UNSUMMARISED:
            continue
        stat = "median" if key in MEDIAN_METRICS else "mean"
        out[key] = (stat, "success" if key in OVER_SUCCESS else "all")
        if key == "min_distance_m":
            out["retrains"] = ("mean", "all")
    out.setdefault("retrains", ("mean", "all"))
    return out


#: Non-rate metric -> (statistic, episodes it is over): ``("mean" | "median", "all" | "success")``.
AGGREGATES: dict[str, tuple[str, str]] = _aggregates()
#: The social-navigation metrics: every summarised metric beyond the paper's (personal-space
#: cost, intrusions, TTC, jerk, path irregularity, speed, group intrusions, the humans'
#: counterfactual delay and extra path, ...): their own table and paired tests.
SOCIAL_METRICS: tuple[str, ...] = tuple(
    k for k in AGGREGATES if k not in CLASSIC_METRICS and k not in EXTRA_KEYS
)
#: Metrics paired-tested against the reference with the Wilcoxon signed-rank test.
PAIRED_CONTINUOUS: tuple[str, ...] = SOCIAL_METRICS


def metrics_digest(keys: tuple[str, ...] | list[str] = METRIC_KEYS) -> str:
    """A short digest of a metric list (recorded in ``run.json``; a resume compares it)."""
    return hashlib.sha256(",".join(keys).encode()).hexdigest()[:12]


#: Column titles of the tables (units in brackets); a metric without one shows its key.
TITLES = {
    "personal_space_cost": "personal-space cost",
    "intrusion_frequency": "intrusion frequency",
    "min_time_to_collision_s": "min TTC (s), median",
    "mean_jerk_mps3": "jerk (m/s³)",
    "path_irregularity_rad": "path irregularity (rad)",
    "mean_speed_mps": "speed (m/s)",
    "group_intrusions": "group intrusions",
    "human_delay_s": "human delay (s)",
    "human_extra_path_m": "human extra path (m)",
}


def title(key: str) -> str:
    """The column title of ``key`` in the tables."""
    return TITLES.get(key, key)
