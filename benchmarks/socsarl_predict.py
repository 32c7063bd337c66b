"""SOCSARL / SOCSARL-OL ``predict`` latency and the cost of one online retrain of S.

    python benchmarks/socsarl_predict.py [--humans 10] [--passes 5] [--out FILE.md]

All in this process, one torch thread, on the same recorded observations (LongMultiGoal-v0,
ORCA humans, a bundled-SARL rollout), the policies interleaved step by step so that the load of
a shared machine hits them alike: plain SARL ``predict`` (the baseline), SOCSARL (fixed S)
with S in NumPy and in torch, and SOCSARL-OL. Only steps with a full 11-state history are
timed (before that the social term is skipped). Steps of SOCSARL-OL that retrained are
reported apart. The retrain rows time one retrain (the reference's one gradient step on the
whole set) at the data-set sizes the loop produces with that many humans: 3 robot + 3·N human
tracklets at the first check, and larger buffers when earlier checks passed. Prints a Markdown
table and writes it to ``--out``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _table import markdown_table, write_report  # noqa: E402

import socnav_envs  # noqa: F401,E402
from socnav_agents import load_pretrained  # noqa: E402
from socnav_agents.social.online import OnlineContextLearner  # noqa: E402
from socnav_agents.social.tracklets import cut_tracklets  # noqa: E402


def record(model, humans: int, steps: int, seed: int) -> list[dict]:
    env = gym.make("LongMultiGoal-v0", num_humans=humans)
    obs, _ = env.reset(seed=seed)
    out = []
    while len(out) < steps:
        out.append({k: np.array(v) for k, v in obs.items()})
        obs, _, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + len(out))
            break
    return out


def time_policies(policies: dict, observations, passes: int, warmup: int = 11):
    """Per policy: median / p90 ms of predict over steps >= warmup, and retrain-step times.

    The policies take turns on every observation (each keeps its own episode state).
    """
    normal = {name: [] for name in policies}
    retrains = {name: [] for name in policies}
    for _ in range(passes):
        for policy in policies.values():
            if hasattr(policy, "reset"):
                policy.reset()
        for t, obs in enumerate(observations):
            for name, policy in policies.items():
                n_events = len(getattr(policy, "adaptation_events", ()))
                start = time.perf_counter()
                policy.predict(obs, deterministic=True)
                elapsed = (time.perf_counter() - start) * 1e3
                if len(getattr(policy, "adaptation_events", ())) > n_events:
                    retrains[name].append(elapsed)
                elif t >= warmup:
                    normal[name].append(elapsed)
    return {
        name: (np.median(v), np.percentile(v, 90), retrains[name]) for name, v in normal.items()
    }


def time_retrain(module, humans: int, n_human: int, n_robot: int, repeats: int) -> float:
    """Median ms of one retrain on n_human + n_robot tracklets (random-walk tracklets)."""
    rng = np.random.default_rng(0)
    times = []
    for _ in range(repeats):
        learner = OnlineContextLearner(module)
        for _ in range(n_robot):
            walk = np.cumsum(rng.normal(0.1, 0.05, size=(16, 2)), axis=0)
            learner.robot_tracklets.append(cut_tracklets(walk)[0])
        for _ in range(n_human):
            walk = np.cumsum(rng.normal(0.1, 0.08, size=(16, 2)), axis=0)
            learner.human_tracklets.append(cut_tracklets(walk)[0])
        checked = np.stack(learner.human_tracklets[-3 * humans :])
        labels = np.ones(len(checked), dtype=np.int64)
        event = learner.retrain(48, checked, labels, 0.0)
        times.append(event.duration_s * 1e3)
        learner.restore_initial_weights()
    return float(np.median(times))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--humans", type=int, default=10)
    parser.add_argument("--steps", type=int, default=60, help="recorded observations")
    parser.add_argument("--passes", type=int, default=5, help="replays of the recording")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/socsarl_predict.md"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    sarl = load_pretrained("sarl")
    observations = record(sarl, args.humans, args.steps, args.seed)
    sarl_torch = load_pretrained("sarl")
    sarl_torch.policy.inference = "torch"
    socsarl_torch = load_pretrained("socsarl", inference="torch")
    socsarl_torch.base.policy.inference = "torch"
    policies = {
        "SARL (baseline)": sarl,
        "SOCSARL": load_pretrained("socsarl"),
        "SOCSARL-OL": load_pretrained("socsarl-ol"),
        "SARL, torch value net": sarl_torch,
        "SOCSARL, torch value net + torch S": socsarl_torch,
    }
    results = time_policies(policies, observations, args.passes)
    rows, retrain_at_step = [], []
    base_ms = results["SARL (baseline)"][0]
    for name, (median, p90, retrains) in results.items():
        retrain_at_step += retrains
        overhead = "" if name == "SARL (baseline)" else f"{median - base_ms:+.3f}"
        rows.append([name, f"{median:.3f}", f"{p90:.3f}", overhead])
    module = load_pretrained("social_module")
    h = args.humans
    sizes = [(3 * h, 3), (9 * h, 9), (30 * h, 30)]  # first check; 3rd check; ~10 checks passed
    retrain_rows = [
        [f"{nh} human + {nr} robot = {nh + nr}", f"{time_retrain(module, h, nh, nr, 7):.2f}"]
        for nh, nr in sizes
    ]

    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    table = markdown_table(
        ["policy", "predict median (ms)", "p90 (ms)", "overhead vs SARL (ms)"], rows
    )
    retrain_table = markdown_table(
        ["retrain set (tracklets)", "one retrain (ms, median)"], rows=retrain_rows
    )
    seen = (
        f"SOCSARL-OL retrained {len(retrain_at_step)} time(s) during the replays; those steps took "
        + ", ".join(f"{x:.1f}" for x in retrain_at_step)
        + " ms."
        if retrain_at_step
        else "SOCSARL-OL did not retrain during the replays (the bundled S passed every check)."
    )
    text = (
        "# SOCSARL / SOCSARL-OL predict latency and retrain cost\n\n"
        f"Generated by `python benchmarks/socsarl_predict.py` (bundled `sarl` and `social_module` "
        f"weights, LongMultiGoal-v0 with {h} ORCA humans, {len(observations)} recorded "
        f"observations replayed {args.passes} times, one torch thread, steps with ≥ 11 states "
        "only; everything in the same process). Rows without a note run the defaults: value net "
        "and S in NumPy (one BLAS thread). Target: SOCSARL-OL `predict` ≤ 3 ms at 10 humans.\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, torch {torch.__version__}, numpy {np.__version__}, "
        f"load average {load} at the end of the run.\n\n"
        f"{table}\n\n{retrain_table}\n\n{seen}\n\n"
        "The retrain runs synchronously inside `predict` at the step of a failed check (at most "
        "once every 3 × 16 = 48 steps = 12 s); its cost grows with the buffered data, which is "
        "cleared after every retrain.\n"
    )
    print(text)
    write_report(args.out, text)


if __name__ == "__main__":
    main()
