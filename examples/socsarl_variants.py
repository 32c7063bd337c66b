"""SOCSARL-OL variants as ``socnav-bench`` entry points: one option switched per factory.

    socnav-bench -p sarl socsarl-ol ol-binary=examples/socsarl_variants.py:binary_output \\
        -s route40-circle-sf-v0 route68-circle-sf-v0 --reference sarl

The built-in ``socsarl-ol`` is the SOCSARL-OL paper's method with the measured
default combination, the trust region (δ = 0.002); ``socsarl-ol-paper`` is the literal rule.
Each factory here returns SOCSARL-OL with one option switched, so that a benchmark run measures
what that choice changes on the same paired episodes.

The released code's choices, on the literal rule (as the reference code combines):

* ``binary_output``: the social term is λ times S's rounded 0/1 class, as in the reference
  code, instead of λ times S's probability (the paper, the default).
* ``orca_fallback``: the reference code's switch to plain ORCA whenever no human is within
  2 m of the robot.
* ``unit_bug``: the reference code's unit bug — S trained on millimetres and run on metres.
  Its S is trained by this script (the bundled S's recipe, inputs × 1 000 while training, then
  run on metres), once, about 3 minutes on one core::

      python examples/socsarl_variants.py train-unit-bug      # -> results/social_unit_bug.*

The trust region's δ (the default's neighbours, for the ablation):

* ``delta_0_001``, ``delta_0_003``, ``delta_0_005``: δ = 0.001, 0.003, 0.005.

The online loop's spec-allowed options (default combination):

* ``check_every_1``: the accuracy check after every robot tracklet (M = 1 instead of 3).
* ``retrain_epochs_10``: 10 passes of mini-batches of 32 per retrain instead of one step on the
  whole set.

The combination-rule ablation on the social metrics (docs/results.md, "SOCSARL-OL: the
combination rule on the social metrics"; the bundled ``sarl`` and S, only the rule changes):

* ``gate2_d010``, ``gate2_d030``, ``gate2_d100``: S acts only when a human is within 2 m of
  the robot or of a candidate's predicted path (``social_gate_radius_m=2``), and there chooses
  in a wider trust region, δ = 0.01 / 0.03 / 0.1 (δ growing with the proximity of the nearest
  human, as a step).
* ``gate2_f010``: gated as above, the trust region a tenth of the spread of Q over the
  candidates (``trust_region_spread_fraction=0.1``).
* ``margin_0_02``, ``margin_0_05``: S as a bounded additive correction in Q's units: the
  literal rule ``argmax Q + λ·S`` with λ = 0.02 / 0.05, so S moves no candidate by more than
  λ.
* ``ps_d010``: no S (λ = 0); the personal-space term −w·PS(a) (w = 0.5, δ = 0.01): what a
  social term that sees the humans does, for comparison with S.
* ``s_ps_gate2_d010``: S and the personal-space term together (λ = 0.6, w = 0.6), gated at
  2 m, δ = 0.01.
* ``ps_soft_0_05``: no S; the personal-space term added over every candidate
  (literal rule, w = 0.05).

Screen (seeds the benchmark does not publish), then the tables the results page shows::

    socnav-bench -p sarl g010=examples/socsarl_variants.py:gate2_d010 ... \\
        -s circle-sf-v0 route40-circle-sf-v0 frontal-sf-v0 groups-sf-v0 corridor-sf-v0 \\
        replay-zara01-v0 \\
        -n 30 --seed-offset 50000 --reference sarl --no-video -j 1 -o results/screen-social
    python examples/socsarl_variants.py table results/screen-social

Two more commands serve the ablation: ``choices VARIANT --scenario NAME`` (how much room a
rule leaves S, :func:`choice_statistics`) and ``merge OUT --take RUN:LABELS ... --reference R``
(the episodes of policies from several runs of the same scenarios and seeds in one results
file, with the benchmark's statistics over them, :func:`merge_runs`: reuses the rows of a
deterministic policy run earlier).

(``carry_over=True`` is not offered here: it makes an episode depend on the episodes the same
worker ran before it, which the benchmark's paired, worker-count-independent design rules out.)
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from socnav_agents import load_pretrained

#: Where ``train-unit-bug`` writes the unit-bug S and ``unit_bug`` reads it (repo-relative; the
#: environment variable SOCNAV_UNIT_BUG_S overrides it).
UNIT_BUG_WEIGHTS = Path("results/social_unit_bug.safetensors")
#: ETH/UCY, relative to the repo root (the project's shared data).
ETH_UCY = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "eth_ucy"


def binary_output(env: Any = None) -> Any:
    """SOCSARL-OL, literal rule, with ``output="binary"`` (every other option the spec's)."""
    return load_pretrained("socsarl-ol", env=env, combination="paper", output="binary")


def orca_fallback(env: Any = None) -> Any:
    """SOCSARL-OL, literal rule, acting with plain ORCA when no human is within 2 m."""
    return load_pretrained("socsarl-ol", env=env, combination="paper", orca_fallback_radius_m=2.0)


def _trust_region(delta: float, env: Any) -> Any:
    return load_pretrained("socsarl-ol", env=env, trust_region_delta=delta)


def delta_0_001(env: Any = None) -> Any:
    """SOCSARL-OL with the trust region at δ = 0.001."""
    return _trust_region(0.001, env)


def delta_0_003(env: Any = None) -> Any:
    """SOCSARL-OL with the trust region at δ = 0.003."""
    return _trust_region(0.003, env)


def delta_0_005(env: Any = None) -> Any:
    """SOCSARL-OL with the trust region at δ = 0.005."""
    return _trust_region(0.005, env)


def check_every_1(env: Any = None) -> Any:
    """SOCSARL-OL checking S's accuracy after every robot tracklet (M = 1)."""
    return load_pretrained("socsarl-ol", env=env, check_every=1)


def retrain_epochs_10(env: Any = None) -> Any:
    """SOCSARL-OL retraining S for 10 epochs of mini-batches of 32."""
    return load_pretrained("socsarl-ol", env=env, retrain_epochs=10, retrain_batch_size=32)


def gate2_d010(env: Any = None) -> Any:
    """SOCSARL-OL whose S acts only within 2 m of a human, there with δ = 0.01."""
    return load_pretrained("socsarl-ol", env=env, social_gate_radius_m=2.0, trust_region_delta=0.01)


def gate2_d030(env: Any = None) -> Any:
    """SOCSARL-OL whose S acts only within 2 m of a human, there with δ = 0.03."""
    return load_pretrained("socsarl-ol", env=env, social_gate_radius_m=2.0, trust_region_delta=0.03)


def gate2_d100(env: Any = None) -> Any:
    """SOCSARL-OL whose S acts only within 2 m of a human, there with δ = 0.1."""
    return load_pretrained("socsarl-ol", env=env, social_gate_radius_m=2.0, trust_region_delta=0.1)


def gate2_f010(env: Any = None) -> Any:
    """SOCSARL-OL whose S acts only within 2 m of a human, there within a tenth of Q's spread."""
    return load_pretrained(
        "socsarl-ol", env=env, social_gate_radius_m=2.0, trust_region_spread_fraction=0.1
    )


def _margin(weight: float, env: Any) -> Any:
    return load_pretrained("socsarl-ol", env=env, combination="paper", social_weight=weight)


def margin_0_02(env: Any = None) -> Any:
    """SOCSARL-OL, literal rule with λ = 0.02: S a correction of at most 0.02 in Q's units."""
    return _margin(0.02, env)


def margin_0_05(env: Any = None) -> Any:
    """SOCSARL-OL, literal rule with λ = 0.05: S a correction of at most 0.05 in Q's units."""
    return _margin(0.05, env)


def ps_d010(env: Any = None) -> Any:
    """No S (λ = 0): SARL plus the personal-space term (w = 0.5) within δ = 0.01."""
    return load_pretrained(
        "socsarl-ol",
        env=env,
        social_weight=0.0,
        personal_space_weight=0.5,
        trust_region_delta=0.01,
    )


def s_ps_gate2_d010(env: Any = None) -> Any:
    """S (λ = 0.6) and the personal-space term (w = 0.6), gated at 2 m, δ = 0.01."""
    return load_pretrained(
        "socsarl-ol",
        env=env,
        personal_space_weight=0.6,
        social_gate_radius_m=2.0,
        trust_region_delta=0.01,
    )


def ps_soft_0_05(env: Any = None) -> Any:
    """No S: SARL's Q minus 0.05·PS(a) over every candidate (literal rule, λ = 0)."""
    return load_pretrained(
        "socsarl-ol",
        env=env,
        combination="paper",
        social_weight=0.0,
        personal_space_weight=0.05,
    )


def unit_bug(env: Any = None) -> Any:
    """SOCSARL-OL, literal rule, with the unit-bug S (trained on mm, run on m)."""
    path = Path(os.environ.get("SOCNAV_UNIT_BUG_S", UNIT_BUG_WEIGHTS))
    if not path.exists():
        raise FileNotFoundError(
            f"the unit-bug S is not at {path}; train it first with "
            f"`python examples/socsarl_variants.py train-unit-bug --out {path}`"
        )
    return load_pretrained("socsarl-ol", env=env, combination="paper", social_path=path)


def train_unit_bug(data: Path, out: Path, seed: int = 0, epochs: int = 50) -> Path:
    """Train S as the bundled module (docs/social.md, held-out recipe) but on inputs in mm, as
    the reference code did, and save it with input scale 1, so that it runs on metres."""
    import numpy as np
    import torch

    from socnav_agents.social import (
        SocialModule,
        SocialModuleConfig,
        build_dataset,
        save_social_module,
        train_social_module,
    )

    dataset = build_dataset(data, tracklet_stride=4)
    torch.manual_seed(seed)
    module = SocialModule(SocialModuleConfig.from_preset("paper", rotation="heading"))
    module.set_input_scale(np.full(4, 1e-3))  # the module sees x / 1e-3: millimetres
    module, history = train_social_module(
        dataset,
        module=module,
        split="track",
        keep_best=True,
        augment_reflection=True,
        seed=seed,
        epochs=epochs,
        progress=False,
        log=print,
    )
    module.set_input_scale(np.ones(4))  # deployed on metres: the unit bug
    record = {
        "purpose": "the reference code's unit bug: trained on mm, run on m",
        "script": "examples/socsarl_variants.py train-unit-bug",
        "data": "../shared/data/eth_ucy",
        "training_input_scale": 1e-3,
        "settings": history.settings,
        "final_val_accuracy": history.final_val_accuracy,
        "best_epoch": history.best_epoch,
        "wall_time_s": round(history.wall_time_s, 1),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    path = save_social_module(module, out, metadata=record)
    print(
        f"unit-bug S: validation accuracy {history.final_val_accuracy} on mm inputs (epoch "
        f"{history.best_epoch}), {history.wall_time_s:.0f} s; wrote {path}"
    )
    return path


#: The social metrics the ablation's verdict counts, with the direction that is better
#: (-1: lower is better, +1: higher is better).
VERDICT_METRICS = {
    "personal_space_cost": -1,
    "intrusion_frequency": -1,
    "min_time_to_collision_s": 1,
    "human_delay_s": -1,
    "human_extra_path_m": -1,
    "group_intrusions": -1,
}
#: An effect counts as one that matters when it is at least this fraction of the reference's
#: mean (the docs state this threshold beside the tables).
MATTERS_FRACTION = 0.05


def _direction(reference: list[dict], other: list[dict], key: str) -> int:
    """Sign of the Wilcoxon statistic W+ − m(m+1)/4 (other − reference), over the seeds where
    both values exist, as the benchmark's paired test pairs them (−1, 0 or +1)."""
    ref = {e["seed"]: e[key] for e in reference if e.get(key) is not None}
    oth = {e["seed"]: e[key] for e in other if e.get(key) is not None}
    diffs = []
    for seed in sorted(set(ref) & set(oth)):
        a, b = float(ref[seed]), float(oth[seed])
        diffs.append(0.0 if a == b else b - a)
    nonzero = [d for d in diffs if d != 0.0]
    if not nonzero:
        return 0
    ranks = _ranks([abs(d) for d in nonzero])
    w_plus = sum(r for r, d in zip(ranks, nonzero) if d > 0)
    m = len(nonzero)
    return (w_plus > m * (m + 1) / 4) - (w_plus < m * (m + 1) / 4)


def _ranks(values: list[float]) -> list[float]:
    """Average ranks (1-based) of ``values`` (inf ranks above every finite value)."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    ranks = [0.0] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        for k in range(i, j + 1):
            ranks[order[k]] = (i + j) / 2 + 1
        i = j + 1
    return ranks


def ablation_table(results_dir: Path, alpha: float = 0.05) -> str:
    """The ablation's tables (Markdown) from a ``socnav-bench`` run's ``results.json``.

    Per scenario and variant: success and collision rates with the paired McNemar b / c and
    its Holm-adjusted p, then per :data:`VERDICT_METRICS` metric the benchmark's paired
    difference (variant − reference: the mean of the finite differences, the lower median for
    the time to collision), its relative size against the reference's mean and the
    Holm-adjusted Wilcoxon p (the benchmark's own tests, Holm over the run's scenarios), marked
    ``+`` (significantly better) or ``−`` (significantly worse). Then per variant the counts
    the verdict uses: scenarios where it is significantly better on at least one metric with
    success not significantly lower; the same with an effect of at least
    :data:`MATTERS_FRACTION` of the reference's mean; scenarios where it is significantly
    worse on at least one; scenarios where success is significantly lower.
    """
    import json

    data = json.loads((Path(results_dir) / "results.json").read_text())
    reference = data["reference"]
    episodes: dict[tuple[str, str], list[dict]] = {}
    for e in data["episodes"]:
        episodes.setdefault((e["scenario"], e["policy"]), []).append(e)
    summary = {(r["scenario"], r["policy"]): r for r in data["summary"]}
    keys = [k for k in VERDICT_METRICS if any(k in p for p in data["paired"])]
    head = "| scenario | variant | success | b / c (p Holm) | collision | " + " | ".join(keys)
    lines = [head + " |", "|" + "---|" * (5 + len(keys))]
    counts: dict[str, dict[str, int]] = {}
    for p in data["paired"]:
        sc, pol = p["scenario"], p["policy"]
        ref_eps, eps = episodes[(sc, reference)], episodes[(sc, pol)]
        s, rs = summary[(sc, pol)], summary[(sc, reference)]
        success_lower = p["success"]["p_holm"] < alpha and p["success"]["difference"] < 0
        row = [
            sc,
            pol,
            f"{s['success']['rate']:.2f} ({rs['success']['rate']:.2f})",
            f"{p['success']['b']} / {p['success']['c']} ({p['success']['p_holm']:.3f})",
            f"{s['collision']['rate']:.2f} ({rs['collision']['rate']:.2f})",
        ]
        better = matters = worse = False
        for k in keys:
            if k not in p or p[k].get("difference") is None or p[k].get("p_holm") is None:
                row.append("–")  # not measured here (no counterfactual, no pairs)
                continue
            sign = _direction(ref_eps, eps, k)
            diff = float(p[k]["difference"])  # results.json may spell inf/nan as strings
            p_holm = p[k]["p_holm"]
            ref_mean = rs[k].get("mean")
            rel = diff / abs(ref_mean) if ref_mean else float("nan")
            good = sign == VERDICT_METRICS[k]
            mark = ""
            if p_holm < alpha and sign != 0:
                mark = " +" if good else " −"
                better |= good
                worse |= not good
                matters |= good and abs(rel) >= MATTERS_FRACTION
            rel_text = f", {100 * rel:+.0f} %" if rel == rel else ""
            row.append(f"{diff:+.4f}{rel_text} ({p_holm:.3f}){mark}")
        lines.append("| " + " | ".join(row) + " |")
        c = counts.setdefault(pol, {"better": 0, "matters": 0, "worse": 0, "success_lower": 0})
        c["better"] += int(better and not success_lower)
        c["matters"] += int(matters and not success_lower)
        c["worse"] += int(worse)
        c["success_lower"] += int(success_lower)
    lines += [
        "",
        "| variant | better on ≥ 1 metric, success not lower | same, effect ≥ "
        f"{100 * MATTERS_FRACTION:.0f} % | worse on ≥ 1 metric | success lower |",
        "|---|---|---|---|---|",
    ]
    for pol, c in counts.items():
        lines.append(
            f"| {pol} | {c['better']} | {c['matters']} | {c['worse']} | {c['success_lower']} |"
        )
    return "\n".join(lines)


def choice_statistics(factory: str, scenario: str, episodes: int, seed_offset: int) -> dict:
    """How much room a variant's rule leaves S, over greedy episodes of a benchmark scenario.

    Runs ``factory`` (a name of this module, or ``"socsarl-ol"``) on seeds ``base_seed +
    seed_offset + k`` and, at every step, reads the policy's ``last_base_q``,
    ``last_eligible``, ``last_social_term`` and ``last_gate_open``.

    Returns:
        steps; the fraction of steps where the rule chose among more than one candidate with
        the social term on; the median number of candidates chosen among then; the medians
        of Q's spread over all candidates and of the social term's spread over the chosen-among
        ones; the fraction of steps whose action differs from SARL's argmax Q.
    """
    import numpy as np

    from socnav_agents.benchmark.suite import SCENARIOS

    sc = SCENARIOS[scenario]
    env = sc.make_env()
    make = globals()[factory] if factory != "socsarl-ol" else None
    policy = make(env=env) if make else load_pretrained("socsarl-ol", env=env)
    steps = acting = changed = 0
    sizes, q_spread, s_spread = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=sc.base_seed + seed_offset + k)
        policy.reset()
        done = False
        while not done:
            action, _ = policy.predict(obs, env=env)
            q, e = policy.last_base_q[0], policy.last_eligible[0]
            term = policy.last_social_term[0]
            steps += 1
            q_spread.append(float(np.ptp(q)))
            changed += int(action != policy.last_actions[int(np.argmax(q))])
            if e.sum() > 1 and policy.last_gate_open[0] and np.any(term != 0.0):
                acting += 1
                sizes.append(int(e.sum()))
                s_spread.append(float(np.ptp(term[e])))
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    env.close()
    median = lambda x: float(np.median(x)) if x else float("nan")  # noqa: E731
    return {
        "steps": steps,
        "acting": acting / steps,
        "candidates": median(sizes),
        "q_spread": median(q_spread),
        "s_spread": median(s_spread),
        "changed": changed / steps,
    }


def merge_runs(
    out: Path,
    sources: list[tuple[Path, list[str]]],
    reference: str,
    scenarios: list[str] | None = None,
) -> dict:
    """One ``results.json`` of the episodes of some policies from several ``socnav-bench`` runs
    of the same scenarios and seeds, then the benchmark's own statistics over them.

    For reusing the rows of a deterministic policy (the privileged SARL) run earlier instead of
    running it again: the paired tests need both policies in one results file. Checked: every
    source is a readable benchmark run (:func:`socnav_agents.benchmark.load_results`); the
    sources define every scenario identically (env, arguments, seeds, fingerprint) and record
    the same metrics; every label taken exists in its source, is taken once, and has one
    episode per seed of the reference's seeds in every scenario. The episodes are copied as
    recorded; ``run`` names the sources; the statistics, tables and plots are the benchmark's
    :func:`~socnav_agents.benchmark.reanalyse` with ``reference``.

    Args:
        out: the folder to write (``results.json`` and what ``--reanalyse`` writes).
        sources: (run folder, labels to take from it) pairs.
        reference: the label of the paired tests' reference.
        scenarios: the scenarios to keep (each defined identically by every source); default:
            the first source's, which every other source must run too.

    Raises:
        ValueError: naming the source, scenario, label or seed that does not fit.
    """
    import json

    from socnav_agents.benchmark import load_results, reanalyse
    from socnav_envs.files import atomic_write_text

    raws, taken = [], {}
    for folder, labels in sources:
        load_results(folder)  # the benchmark's own checks of the file
        raw = json.loads((Path(folder) / "results.json").read_text())
        known = {p["label"] for p in raw["policies"]}
        for label in labels:
            if label not in known:
                raise ValueError(f"{folder}: no policy {label!r} (has {sorted(known)})")
            if label in taken:
                raise ValueError(f"policy {label!r} taken from both {taken[label]} and {folder}")
            taken[label] = folder
        raws.append((folder, labels, raw))
    if reference not in taken:
        raise ValueError(f"reference {reference!r} is not among the policies taken {list(taken)}")
    first_folder, _, first = raws[0]
    names = list(first["scenarios"]) if scenarios is None else list(scenarios)

    def definition(sc: dict) -> dict:
        return {k: sc.get(k) for k in ("env_id", "env_kwargs", "base_seed", "fingerprint")}

    def metric_keys(raw: dict) -> list[str]:
        return sorted(raw["episodes"][0]) if raw["episodes"] else []

    for folder, _, raw in raws:
        missing = [n for n in names if n not in raw["scenarios"]]
        if missing:
            raise ValueError(f"{folder} does not run the scenario(s) {missing}")
        for name in names:
            if definition(raw["scenarios"][name]) != definition(first["scenarios"][name]):
                raise ValueError(f"{folder} and {first_folder} define scenario {name!r} apart")
        if metric_keys(raw) != metric_keys(first):
            raise ValueError(f"{folder} and {first_folder} record different metrics")
    episodes, policies = [], []
    for _, labels, raw in raws:
        policies += [p for p in raw["policies"] if p["label"] in labels]
        episodes += [e for e in raw["episodes"] if e["policy"] in labels and e["scenario"] in names]
    seeds: dict[tuple[str, str], list[int]] = {}
    for e in episodes:
        seeds.setdefault((e["scenario"], e["policy"]), []).append(e["seed"])
    for name in names:
        want = sorted(seeds.get((name, reference), []))
        for label in taken:
            got = sorted(seeds.get((name, label), []))
            if got != want:
                raise ValueError(
                    f"{taken[label]}: policy {label!r} has {len(got)} episodes of {name!r}, the "
                    f"reference {len(want)}; the seeds must be the same"
                )
    payload = {
        **first,
        "scenarios": {n: first["scenarios"][n] for n in names},
        "policies": policies,
        "episodes": episodes,
        "videos": [],
        "summary": [],
        "paired": [],
        "run": {
            "merged_from": [
                {"source": str(f), "policies": labels, "command": raw["run"].get("command")}
                for f, labels, raw in raws
            ],
            "command": "python examples/socsarl_variants.py merge",
        },
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "results.json", json.dumps(payload, indent=1, allow_nan=True))
    return reanalyse(out, reference=reference, out_dir=out, plots=False, log=print)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train-unit-bug", help="train the unit-bug S used by unit_bug")
    t.add_argument("--data", type=Path, default=ETH_UCY, help="ETH/UCY folder")
    t.add_argument("--out", type=Path, default=UNIT_BUG_WEIGHTS)
    t.add_argument("--seed", type=int, default=0)
    tab = sub.add_parser("table", help="the ablation tables of a socnav-bench results folder")
    tab.add_argument("results", type=Path, help="a socnav-bench output folder (results.json)")
    c = sub.add_parser("choices", help="how much room a variant leaves S (choice_statistics)")
    c.add_argument("variant", help="a factory of this file, or socsarl-ol")
    c.add_argument("--scenario", default="frontal-sf-v0")
    c.add_argument("--episodes", type=int, default=5)
    c.add_argument("--seed-offset", type=int, default=50000)
    m = sub.add_parser("merge", help="one results file from several runs (merge_runs)")
    m.add_argument("out", type=Path)
    m.add_argument(
        "--take",
        action="append",
        required=True,
        metavar="RUN:LABEL[,LABEL]",
        help="a run folder and the policies to take from it (repeat per run)",
    )
    m.add_argument("--reference", required=True)
    m.add_argument("--scenarios", nargs="+", help="the scenarios to keep (default: all)")
    args = p.parse_args(argv)
    if args.command == "merge":
        sources = []
        for item in args.take:
            folder, sep, labels = item.rpartition(":")
            if not sep or not folder or not labels:
                p.error(f"--take {item!r}: expected RUN:LABEL[,LABEL]")
            sources.append((Path(folder), labels.split(",")))
        merge_runs(args.out, sources, args.reference, args.scenarios)
        print(f"wrote {args.out}/results.json and the benchmark's tables")
        return
    if args.command == "choices":
        stats = choice_statistics(args.variant, args.scenario, args.episodes, args.seed_offset)
        print(" ".join(f"{k}={v:.3g}" for k, v in stats.items()))
        return
    if args.command == "table":
        print(ablation_table(args.results))
        return
    train_unit_bug(args.data, args.out, args.seed)


if __name__ == "__main__":
    main()
