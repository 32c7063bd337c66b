"""The benchmark runner: any policy against SOCSARL-OL on the paper's protocol.

>>> from socnav_agents.benchmark import run_benchmark
>>> results = run_benchmark(["my_pkg.nav:make_policy", "socsarl-ol"], scenarios=["quick"])

Command line: ``socnav-bench --help`` (docs/benchmark.md).
"""

from socnav_agents.benchmark.bench import check_policy, load_results, reanalyse, run_benchmark
from socnav_agents.benchmark.policy_specs import (
    BUILTIN_POLICIES,
    DEFAULT_POLICIES,
    REFERENCE_POLICY,
    BenchPolicy,
    PolicyError,
    PolicySpec,
    build_policy,
    parse_policy_spec,
)
from socnav_agents.benchmark.runner import run_episodes
from socnav_agents.benchmark.schema import METRIC_KEYS, SOCIAL_METRICS
from socnav_agents.benchmark.stats import (
    bootstrap_mean_interval,
    mcnemar_exact,
    paired_metric_test,
    paired_test,
    summarize,
    wilcoxon_signed_rank,
    wilson_interval,
)
from socnav_agents.benchmark.suite import (
    SCENARIO_GROUPS,
    SCENARIOS,
    BenchmarkScenario,
    get_scenarios,
)

__all__ = [
    "BUILTIN_POLICIES",
    "DEFAULT_POLICIES",
    "METRIC_KEYS",
    "REFERENCE_POLICY",
    "SCENARIOS",
    "SCENARIO_GROUPS",
    "SOCIAL_METRICS",
    "BenchPolicy",
    "PolicyError",
    "PolicySpec",
    "BenchmarkScenario",
    "bootstrap_mean_interval",
    "build_policy",
    "check_policy",
    "get_scenarios",
    "load_results",
    "mcnemar_exact",
    "paired_metric_test",
    "paired_test",
    "parse_policy_spec",
    "reanalyse",
    "run_benchmark",
    "run_episodes",
    "summarize",
    "wilcoxon_signed_rank",
    "wilson_interval",
]
