"""SARL's learning curve in demonstrations: the bundled recipe with 500 ... 3 000 of them.

    python examples/sarl_demonstrations.py --out docs/img/sarl_demonstrations

The bundled SARL is the imitation warm start alone (``examples/train_sarl.py`` defaults:
CrowdNav's reward, the ``query_env`` lookahead, ``--timesteps 0``), so its learning curve is a
curve in the number of ORCA demonstrations it imitates. For each count this trains the recipe
(seed 0, ``train_sarl.py --il-episodes N``, no test episodes) and measures it on the validation
seeds of the CrowdNav test setting (5 ORCA humans, robot visible, seeds 1 000 000+, the
screening episodes of ``examples/sarl_targets.py --screen``). Writes ``OUT.json`` (the figures,
the commands) and ``OUT.png``; the test seeds are never touched.
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
from pathlib import Path

import sarl_targets  # examples/: the measurement's env and seeds
import torch
import train_sarl  # examples/: the recipe

from socnav_agents.common.evaluation import evaluate_policy_metrics
from socnav_agents.sarl.pretrained import load_sarl
from socnav_envs.files import atomic_write_bytes, atomic_write_text


def measure(count: int, episodes: int, seed: int, workdir: Path) -> dict:
    stem = workdir / f"sarl_{count}"
    argv = ["--out", str(stem), "--il-episodes", str(count), "--seed", str(seed)]
    argv += ["--test-episodes", "0", "--eval-episodes", "20", "--curve", ""]
    t0 = time.time()
    train_sarl.main(argv)
    train_s = time.time() - t0
    env, first = sarl_targets.make_env_and_seed("crowdnav-test", screen=True)
    m = evaluate_policy_metrics(load_sarl(stem), env, episodes, seed=first)
    m.update(demonstrations=count, train_wall_s=round(train_s, 1), first_seed=first)
    m["command"] = "python examples/train_sarl.py " + " ".join(argv)
    print(json.dumps(m), flush=True)
    return m


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [r["demonstrations"] for r in rows]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax.plot(n, [r["success"] for r in rows], "o-", label="success")
    ax.plot(n, [r["collision"] for r in rows], "s-", label="collision")
    ax.plot(n, [r["timeout"] for r in rows], "^-", label="timeout")
    ax.set_xlabel("ORCA demonstrations imitated")
    ax.set_ylabel(f"rate ({rows[0]['episodes']} validation episodes)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax2.plot(n, [r["time_s"] for r in rows], "o-", color="tab:green")
    ax2.set_xlabel("ORCA demonstrations imitated")
    ax2.set_ylabel("time to goal (s, successes)", color="tab:green")
    ax2.axhline(9.2, color="tab:green", ls=":", lw=1)
    ax2.grid(alpha=0.3)
    ax3 = ax2.twinx()
    ax3.plot(n, [r["extra_distance_ratio"] for r in rows], "^-", color="tab:purple")
    ax3.axhline(0.92, color="tab:purple", ls=":", lw=1)
    ax3.set_ylabel("extra-distance ratio (successes)", color="tab:purple")
    fig.suptitle("SARL, bundled recipe: CrowdNav test setting, validation seeds (dotted: targets)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="output stem (.json and .png)")
    p.add_argument("--counts", type=int, nargs="+", default=[500, 1000, 1500, 2000, 3000])
    p.add_argument("--episodes", type=int, default=500, help="validation episodes per count")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if any(c < 1 for c in args.counts) or args.episodes < 1:
        p.error("--counts and --episodes must be >= 1")
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [measure(c, args.episodes, args.seed, Path(tmp)) for c in sorted(args.counts)]
    out = args.out.with_suffix(".json")
    atomic_write_text(out, json.dumps({"rows": rows}, indent=1) + "\n")
    plot(rows, args.out.with_suffix(".png"))
    print(f"wrote {out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
