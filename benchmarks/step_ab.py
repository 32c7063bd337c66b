"""Per-step cost of the env at this checkout against an earlier revision, in one command.

    python benchmarks/step_ab.py --base 06f77b0            # prints the table
    python benchmarks/step_ab.py --base 06f77b0 --write docs/benchmarks/step_ab.md

For refactors that must not slow the env down. The earlier revision is checked out into a
temporary ``git worktree``; the two trees are then measured in alternation (``--rounds``
processes each, so machine noise hits both alike), each process importing its own tree's
``socnav_envs``. A measurement: a seeded episode a few steps in (free flight, no contact) is
pickled, and on each of ``--calls`` fresh copies one untimed step is followed by four timed
ones (``time.perf_counter``); the table gives the 10th percentile and the median of the
per-step times, per round, and the ratio of the best 10th percentiles.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = (("orca", 5), ("orca", 10), ("social_force", 10))

#: Run in a child process whose ``sys.path`` starts with one tree.
CHILD = r"""
import json, pickle, sys, time
import gymnasium as gym
import socnav_envs

calls = int(sys.argv[1])
out = {"file": socnav_envs.__file__}
for policy, n in json.loads(sys.argv[2]):
    env = gym.make(
        "socnav_envs:CircleCrossing-v0", num_humans=n, human_policy=policy, robot_visible=False
    ).unwrapped
    env.reset(seed=0)
    for _ in range(3):
        env.step(60)
    snapshot = pickle.dumps(env)
    times = []
    for _ in range(calls):
        copy = pickle.loads(snapshot)
        copy.step(60)
        t0 = time.perf_counter()
        for _ in range(4):
            copy.step(60)
        times.append((time.perf_counter() - t0) / 4 * 1e6)
    times.sort()
    out[f"{policy}-{n}"] = [times[len(times) // 10], times[len(times) // 2]]
print(json.dumps(out))
"""


def _measure(tree: Path, calls: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(calls), json.dumps(CONFIGS)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    result = json.loads(done.stdout.strip().splitlines()[-1])
    expected = tree / "socnav_envs" / "__init__.py"
    if Path(result.pop("file")).resolve() != expected.resolve():
        raise RuntimeError(f"the child imported socnav_envs from outside {tree}")
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the earlier revision (any git rev)")
    parser.add_argument("--rounds", type=int, default=3, help="processes per tree (alternated)")
    parser.add_argument("--calls", type=int, default=1500, help="measured copies per config")
    parser.add_argument("--write", type=Path, help="also write the table to this Markdown file")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.calls < 10:
        parser.error(f"--rounds={args.rounds} must be >= 1 and --calls={args.calls} >= 10")
    rev = subprocess.run(
        ["git", "rev-parse", "--short", args.base], cwd=ROOT, capture_output=True, text=True
    )
    if rev.returncode:
        parser.error(f"--base={args.base!r} is not a revision of this repository")
    base_rev = rev.stdout.strip()
    head_rev = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        base_tree = Path(tmp) / "base"
        subprocess.run(
            ["git", "worktree", "add", "--detach", "-q", str(base_tree), base_rev],
            cwd=ROOT,
            check=True,
        )
        try:
            runs = {"this checkout": [], f"base {base_rev}": []}
            for k in range(args.rounds):
                print(f"round {k + 1}/{args.rounds} ...", file=sys.stderr, flush=True)
                runs["this checkout"].append(_measure(ROOT, args.calls))
                runs[f"base {base_rev}"].append(_measure(base_tree, args.calls))
        finally:
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(base_tree)], cwd=ROOT, check=False
            )
    names = [f"{p}-{n}" for p, n in CONFIGS]
    lines = [
        f"Per-step time (µs) of `CircleCrossing-v0` (robot invisible, free-flight steps), "
        f"this checkout (HEAD {head_rev}, working tree) vs base {base_rev}, "
        f"{args.rounds} alternated rounds × {args.calls} copies; p10 / median per round.",
        "",
        "| tree | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for tree, results in runs.items():
        cells = [
            ", ".join(f"{r[name][0]:.1f} / {r[name][1]:.1f}" for r in results) for name in names
        ]
        lines.append(f"| {tree} | " + " | ".join(cells) + " |")
    best = {
        tree: {name: min(r[name][0] for r in results) for name in names}
        for tree, results in runs.items()
    }
    head, base = best["this checkout"], best[f"base {base_rev}"]
    lines.append(
        "| best p10 ratio (checkout / base) | "
        + " | ".join(f"{head[n] / base[n]:.3f}" for n in names)
        + " |"
    )
    table = "\n".join(lines) + "\n"
    print(table)
    if args.write:
        command = " ".join(["python benchmarks/step_ab.py", *(argv or sys.argv[1:])])
        text = f"# Env step: this checkout against a base revision\n\n`{command}`\n\n{table}"
        with tempfile.NamedTemporaryFile("w", dir=args.write.parent, delete=False) as f:
            f.write(text)
        os.replace(f.name, args.write)
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
