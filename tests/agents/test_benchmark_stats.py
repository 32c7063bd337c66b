"""Confidence intervals and paired tests of the benchmark on hand-made inputs."""

import math

import numpy as np
import pytest
from scipy import stats

from socnav_agents.benchmark.stats import (
    bootstrap_mean_interval,
    mcnemar_exact,
    paired_test,
    summarize,
    summarize_group,
    wilson_interval,
)


@pytest.mark.parametrize("k,n", [(8, 10), (0, 20), (20, 20), (1, 3), (128, 250)])
def test_wilson_matches_scipy(k, n):
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-12)
    assert hi == pytest.approx(ref.high, abs=1e-12)


def test_wilson_known_value_and_edge_cases():
    assert wilson_interval(8, 10) == pytest.approx((0.49016247, 0.94331785), abs=1e-8)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="within"):
        wilson_interval(11, 10)


@pytest.mark.parametrize("b,c", [(1, 9), (5, 5), (0, 7), (3, 12), (40, 25)])
def test_mcnemar_exact_matches_binomial_test(b, c):
    ref = stats.binomtest(min(b, c), b + c, 0.5).pvalue
    assert mcnemar_exact(b, c) == pytest.approx(ref, rel=1e-12)


def test_mcnemar_known_values():
    assert mcnemar_exact(1, 9) == 0.021484375  # 2 * 11 / 1024
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(5, 5) == 1.0


def test_bootstrap_interval():
    assert bootstrap_mean_interval([3.0] * 10) == (3.0, 3.0)
    assert all(math.isnan(v) for v in bootstrap_mean_interval([2.5]))  # one value: none
    assert all(math.isnan(v) for v in bootstrap_mean_interval([]))
    x = np.random.default_rng(1).normal(10.0, 2.0, size=200)
    lo, hi = bootstrap_mean_interval(x)
    assert bootstrap_mean_interval(x) == (lo, hi)  # seeded: reproducible
    assert lo < x.mean() < hi
    # the normal-theory interval of the mean, mean ± 1.96 s / sqrt(n), agrees to ~5 %
    half = 1.959964 * x.std(ddof=1) / np.sqrt(x.size)
    assert lo == pytest.approx(x.mean() - half, abs=0.05 * half + 0.02)
    assert hi == pytest.approx(x.mean() + half, abs=0.05 * half + 0.02)
    ref = stats.bootstrap((x,), np.mean, method="percentile", n_resamples=2000, random_state=0)
    assert lo == pytest.approx(ref.confidence_interval.low, abs=0.1)
    assert hi == pytest.approx(ref.confidence_interval.high, abs=0.1)


def _ep(seed, success, collision=False, time_s=10.0, policy="a", scenario="s"):
    return {
        "scenario": scenario,
        "policy": policy,
        "seed": seed,
        "success": success,
        "collision": collision,
        "timeout": not (success or collision),
        "time_s": time_s,
        "path_length_m": 8.0,
        "extra_distance_ratio": 0.9 if success else None,
        "discomfort_frequency": 0.1,
        "min_distance_m": 0.3,
    }


def test_paired_test_counts_discordant_pairs_on_common_seeds():
    ref = [_ep(s, ok) for s, ok in enumerate([1, 1, 1, 0, 0, 1])]
    other = [_ep(s, ok) for s, ok in enumerate([1, 0, 0, 1, 0, 1, 1])]  # seed 6: unpaired
    t = paired_test(ref, other)
    assert (t["n"], t["b"], t["c"]) == (6, 2, 1)
    assert t["difference"] == pytest.approx(-1 / 6)
    assert t["p_value"] == pytest.approx(1.0)


def test_summarize_group_and_reference():
    eps = [_ep(0, True, time_s=8.0), _ep(1, True, time_s=12.0), _ep(2, False, collision=True)]
    g = summarize_group(eps)
    assert g["success"]["rate"] == pytest.approx(2 / 3) and g["success"]["count"] == 2
    assert g["collision"]["count"] == 1 and g["timeout"]["count"] == 0
    assert g["time_s"]["mean"] == 10.0 and g["time_s"]["n"] == 2  # over successes only
    assert g["extra_distance_ratio"]["mean"] == pytest.approx(0.9)
    assert g["discomfort_frequency"]["n"] == 3  # over all episodes
    both = eps + [_ep(s, True, policy="ref") for s in range(3)]
    rows, paired = summarize(both, ["a", "ref"], ["s"], reference="ref")
    assert [r["policy"] for r in rows] == ["a", "ref"]
    assert len(paired) == 1 and paired[0]["success"]["b"] == 1
    _, none = summarize(both, ["a", "ref"], ["s"], reference="socsarl-ol")
    assert none == []


def test_a_mean_over_one_episode_has_no_interval_in_the_report():
    from socnav_agents.benchmark.report import format_mean

    one = summarize_group([_ep(0, True, time_s=81.25), _ep(1, False, collision=True)])["time_s"]
    assert one["n"] == 1 and all(math.isnan(v) for v in one["ci95"])
    assert format_mean(one) == "81.25 (1 episode)"
    two = summarize_group([_ep(0, True, time_s=8.0), _ep(1, True, time_s=12.0)])["time_s"]
    assert format_mean(two).startswith("10.00 [")
    assert format_mean(summarize_group([_ep(0, False, collision=True)])["time_s"]) == "–"


def test_error_bars_are_never_negative():
    from socnav_agents.benchmark.report import error_bars

    lo, hi = error_bars([7.75, 0.5], [7.750000000000001, 0.4], [7.75, 0.7])
    assert lo.tolist() == [0.0, pytest.approx(0.1)] and hi.tolist() == [0.0, pytest.approx(0.2)]
    assert [b.tolist() for b in error_bars([81.25], [math.nan], [math.nan])] == [[0.0], [0.0]]
    assert bootstrap_mean_interval([0.1 + 0.2] * 7) == (0.1 + 0.2, 0.1 + 0.2)


def test_holm_adjustment_known_values():
    from socnav_agents.benchmark.stats import holm_adjust

    # by hand: sorted 0.005, 0.01, 0.03, 0.04 -> 4 x, 3 x, 2 x, 1 x, then running maxima
    p = [0.01, 0.04, 0.03, 0.005]
    np.testing.assert_allclose(holm_adjust(p), [0.03, 0.06, 0.06, 0.02])
    assert holm_adjust([0.5, 0.9]) == [1.0, 1.0] and holm_adjust([]) == []
    assert holm_adjust([0.2]) == [0.2]


def test_summarize_adds_holm_over_the_scenarios_of_each_policy():
    from socnav_agents.benchmark.stats import summarize

    eps = []
    for scen, wins in (("a", 12), ("b", 3)):
        for seed in range(30):
            eps.append(
                {
                    "scenario": scen,
                    "policy": "ref",
                    "seed": seed,
                    "success": True,
                    "collision": False,
                    "timeout": False,
                }
            )
            eps.append(
                {
                    "scenario": scen,
                    "policy": "x",
                    "seed": seed,
                    "success": seed >= wins,
                    "collision": seed < wins,
                    "timeout": False,
                }
            )
    for e in eps:
        e.update(
            {
                k: None
                for k in (
                    "time_s",
                    "extra_distance_ratio",
                    "path_length_m",
                    "discomfort_frequency",
                    "min_distance_m",
                )
            }
        )
    _, paired = summarize(eps, ["ref", "x"], ["a", "b"], "ref")
    raw = [p["success"]["p_value"] for p in paired]
    holm = [p["success"]["p_holm"] for p in paired]
    assert raw[0] < raw[1] and holm[0] == min(1.0, 2 * raw[0]) and holm[1] == max(holm[0], raw[1])


@pytest.mark.parametrize(
    "d",
    [
        [0.3, -1.2, 2.5, 0.7, 1.1, -0.4, 0.9, 1.8],
        [1.0, 1.0, -1.0, 2.0, 2.0, 0.0, 3.0, -2.0, 0.5],  # ties and a zero
        [5.0, 4.0, 3.0],
    ],
)
def test_wilcoxon_signed_rank_matches_scipy(d):
    from socnav_agents.benchmark.stats import wilcoxon_signed_rank

    w_plus, p = wilcoxon_signed_rank(d)
    ref = stats.wilcoxon(d, zero_method="wilcox", correction=False, method="approx")
    nz = np.asarray(d)[np.asarray(d) != 0]
    assert w_plus + stats.rankdata(np.abs(nz))[nz < 0].sum() == len(nz) * (len(nz) + 1) / 2
    assert min(w_plus, len(nz) * (len(nz) + 1) / 2 - w_plus) == pytest.approx(ref.statistic)
    assert p == pytest.approx(ref.pvalue, rel=1e-12)
    assert wilcoxon_signed_rank([0.0, 0.0]) == (0.0, 1.0)  # no difference: p = 1
    with pytest.raises(ValueError, match="NaN"):
        wilcoxon_signed_rank([1.0, math.nan])


def _social(seed, policy, ttc, cost, delay=None, success=True):
    return {
        **_ep(seed, success, policy=policy),
        "min_time_to_collision_s": ttc,
        "personal_space_cost": cost,
        "human_delay_s": delay,
    }


def test_ttc_is_a_median_with_its_finite_fraction_and_none_is_left_out():
    from socnav_agents.benchmark.report import format_stat

    inf = math.inf
    eps = [_social(s, "a", t, 0.1 * s) for s, t in enumerate([2.0, inf, 1.0, inf, inf])]
    eps[0]["personal_space_cost"] = None
    g = summarize_group(eps)
    ttc = g["min_time_to_collision_s"]
    # sorted: 1, 2, inf, inf, inf -> the (lower) median is inf; 2 of 5 finite
    assert ttc["median"] == inf and ttc["finite"] == 2 and ttc["finite_fraction"] == 0.4
    assert ttc["n"] == 5 and ttc["missing"] == 0
    assert format_stat(ttc).startswith("∞ [") and format_stat(ttc).endswith("finite 40 %")
    cost = g["personal_space_cost"]
    assert cost["n"] == 4 and cost["missing"] == 1  # None excluded, counted
    assert cost["mean"] == pytest.approx((0.1 + 0.2 + 0.3 + 0.4) / 4)
    assert format_stat(cost).endswith("(n = 4)")
    delay = g["human_delay_s"]  # never computed: no value, the count says so
    assert delay["n"] == 0 and delay["missing"] == 5 and format_stat(delay) == "– (n = 0)"
    g = summarize_group([_social(s, "a", t, 0.1) for s, t in enumerate([3.0, 1.0, 2.0, inf])])
    assert g["min_time_to_collision_s"]["median"] == 2.0  # lower median of 1, 2, 3, inf
    # an infinite value is left out of a mean and counted
    g = summarize_group(
        [{**_social(0, "a", 1.0, 0.1), "min_distance_m": inf}, _social(1, "a", 1.0, 0.1)]
    )
    assert g["min_distance_m"]["mean"] == 0.3 and g["min_distance_m"]["infinite"] == 1


def test_social_metrics_are_paired_tested_and_holm_adjusted():
    inf = math.inf
    eps = []
    for scen, shift in (("s1", 0.05), ("s2", 0.0)):
        for seed in range(12):
            ref_cost = 0.1 + 0.01 * seed
            eps.append(
                {**_social(seed, "ref", inf if seed % 3 else 2.0, ref_cost), "scenario": scen}
            )
            other = {**_social(seed, "x", inf, ref_cost + shift * (1 + seed % 2)), "scenario": scen}
            eps.append(other)
    eps[-1]["personal_space_cost"] = None  # seed 11 of s2 unpaired for this metric
    _, paired = summarize(eps, ["ref", "x"], ["s1", "s2"], "ref")
    s1, s2 = paired
    t = s1["personal_space_cost"]
    assert t["n"] == 12 and t["w_plus"] == 78.0  # every difference positive: W+ = 12*13/2
    costs = [0.1 + 0.01 * s for s in range(12)]  # the same floats as above
    d = np.array([(c + 0.05 * (1 + s % 2)) - c for s, c in enumerate(costs)])
    ref = stats.wilcoxon(d, correction=False, method="approx")
    assert t["p_value"] == pytest.approx(ref.pvalue) and t["difference"] == pytest.approx(d.mean())
    assert s2["personal_space_cost"]["n"] == 11 and s2["personal_space_cost"]["p_value"] == 1.0
    holm = [p["personal_space_cost"]["p_holm"] for p in paired]
    assert holm == [min(1.0, 2 * t["p_value"]), 1.0]
    # TTC: inf - inf counts as no difference; x is inf where ref was 2.0 (seeds 0, 3, 6, 9)
    ttc = s1["min_time_to_collision_s"]
    assert ttc["n"] == 12 and ttc["w_plus"] == pytest.approx(4 * 2.5)  # 4 tied +inf diffs
    assert ttc["difference"] == 0.0  # the lower median of 8 zeros and 4 infinities
    delay = s1["human_delay_s"]  # no values: no pairs, no difference, p = 1
    assert (delay["n"], delay["p_value"], delay["p_holm"]) == (0, 1.0, 1.0)
    assert math.isnan(delay["difference"])
