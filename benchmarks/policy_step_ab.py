"""Per-step CPU cost of benchmark policies at this checkout against an earlier revision, side by
side in one process, with a check that every episode is the same.

    python benchmarks/policy_step_ab.py --base 7ccec2c                     # protocol, 2 episodes
    python benchmarks/policy_step_ab.py --base 7ccec2c --agents-only -p sarl -s circle-sf-v0 -n 4

The base revision is checked out into a temporary ``git worktree``. Both trees' packages are
imported into this process (each side's modules are swapped into ``sys.modules`` while it
builds or runs), and for every policy x scenario the two sides run the same seeds in
alternation (the first one a warm-up, not counted), so machine noise hits both alike. Per env
step it measures the CPU time (``time.process_time``) of the policy's action (the benchmark's
``BenchPolicy.act``) and of the action plus the env step, and compares the actions of the two
sides' episodes. ``--agents-only`` runs this checkout's ``socnav_agents`` on the base revision's
``socnav_envs``, so that only the agents' change is measured.

With ``--protocol-steps`` (default: the env steps per policy of the full protocol run in
docs/results.md) it prints the protocol's CPU time estimated from the measured cost per step
(an estimate from the measured episodes, not a run).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("socnav_agents", "socnav_envs")
#: Env steps per policy of the full protocol run (docs/results.md, "Wall time").
PROTOCOL_STEPS = {"socsarl-ol": 447_561, "socsarl": 447_701, "sarl": 445_803, "orca": 309_557}


class Sides:
    """Two source trees whose packages live in one process, one in ``sys.modules`` at a time."""

    def __init__(self, roots: dict[str, Path]) -> None:
        self.roots = roots
        self.modules: dict[str, dict] = {name: {} for name in roots}
        self.current: str | None = None

    def use(self, name: str) -> None:
        if self.current == name:
            return
        ours = [k for k in sys.modules if k.split(".")[0] in PACKAGES]
        if self.current is not None:
            self.modules[self.current].update({k: sys.modules[k] for k in ours})
            sys.path.remove(str(self.roots[self.current]))
        for k in ours:
            del sys.modules[k]
        sys.modules.update(self.modules[name])
        sys.path.insert(0, str(self.roots[name]))
        self.current = name

    def imports(self, name: str):
        self.use(name)
        from socnav_agents.benchmark import policy_specs, runner, suite

        if not Path(suite.__file__).is_relative_to(self.roots[name]):
            raise RuntimeError(f"{name} imported {suite.__file__}, not from {self.roots[name]}")
        return suite, policy_specs, runner


def episode(policy, env, seed: int) -> tuple[int, list[int], float, float]:
    """Steps, actions, CPU s of the actions and of actions + env steps."""
    policy.reset()
    obs, _ = env.reset(seed=seed)
    actions, act_s, step_s = [], 0.0, 0.0
    while True:
        t0 = time.process_time()
        action = policy.act(obs)
        t1 = time.process_time()
        obs, _, terminated, truncated, _ = env.step(action)
        t2 = time.process_time()
        act_s += t1 - t0
        step_s += t2 - t0
        actions.append(int(action))
        if terminated or truncated:
            return len(actions), actions, act_s, step_s


def measure(sides: Sides, policies, scenarios, episodes: int) -> list[dict]:
    rows = []
    for policy in policies:
        for scenario in scenarios:
            built = {}
            for name in sides.roots:
                suite, specs, runner = sides.imports(name)
                sc = suite.get_scenarios([scenario])[0]
                env = sc.make_env()
                built[name] = (sc, env, specs.build_policy(specs.parse_policy_spec(policy), env))
                runner.limit_torch_threads()
            seeds = built["new"][0].seeds(episodes + 1)
            row = dict(policy=policy, scenario=scenario, episodes=episodes, steps=0, same=True)
            for key in ("old_act_s", "new_act_s", "old_step_s", "new_step_s"):
                row[key] = 0.0
            for i, seed in enumerate(seeds):
                results = {}
                for name in ("old", "new") if i % 2 else ("new", "old"):
                    sides.use(name)
                    _, env, bench_policy = built[name]
                    results[name] = episode(bench_policy, env, seed)
                    if i:  # the first seed warms up
                        row[f"{name}_act_s"] += results[name][2]
                        row[f"{name}_step_s"] += results[name][3]
                row["same"] &= results["old"][:2] == results["new"][:2]
                if i:
                    row["steps"] += results["new"][0]
            rows.append(row)
            print(_row_line(row), flush=True)
    return rows


def _row_line(r: dict) -> str:
    s = r["steps"]
    return (
        f"{r['policy']:11s} {r['scenario']:24s} steps {s:5d}  act ms/step "
        f"{1e3 * r['old_act_s'] / s:.3f} -> {1e3 * r['new_act_s'] / s:.3f}  act+step "
        f"{1e3 * r['old_step_s'] / s:.3f} -> {1e3 * r['new_step_s'] / s:.3f}  "
        f"same episodes {r['same']}"
    )


def summary(rows: list[dict], protocol_steps: dict[str, int]) -> str:
    lines = [
        "| policy | env steps | act (ms / step) | act + env step (ms / step) |",
        "|---|---|---|---|",
    ]
    old_total = new_total = 0.0
    estimated = []
    for policy in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == policy]
        steps = sum(r["steps"] for r in mine)
        t = {k: sum(r[k] for r in mine) / steps * 1e3 for k in mine[0] if k.endswith("_s")}
        lines.append(
            f"| {policy} | {steps} | {t['old_act_s']:.2f} → {t['new_act_s']:.2f} "
            f"({t['new_act_s'] / t['old_act_s']:.2f}×) | {t['old_step_s']:.2f} → "
            f"{t['new_step_s']:.2f} ({t['new_step_s'] / t['old_step_s']:.2f}×) |"
        )
        if policy in protocol_steps:
            estimated.append(policy)
            old_total += protocol_steps[policy] * t["old_step_s"] / 1e3
            new_total += protocol_steps[policy] * t["new_step_s"] / 1e3
    lines.append("")
    lines.append(f"every episode the same on both sides: {all(r['same'] for r in rows)}")
    if old_total:
        lines.append(
            f"protocol CPU estimated from these costs ({', '.join(estimated)}): "
            f"{old_total:.0f} s -> {new_total:.0f} s ({new_total / old_total:.3f}x)"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="the revision to compare with")
    parser.add_argument("-p", "--policies", nargs="+", default=list(PROTOCOL_STEPS))
    parser.add_argument("-s", "--scenarios", nargs="+", default=["protocol"])
    parser.add_argument("-n", "--episodes", type=int, default=2, help="measured, per scenario")
    parser.add_argument("--agents-only", action="store_true")
    parser.add_argument("--json", type=Path, help="write the rows here")
    parser.add_argument(
        "--protocol-steps",
        default=",".join(f"{k}={v}" for k, v in PROTOCOL_STEPS.items()),
        help="policy=steps,... for the estimate ('' for none)",
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    steps = dict(
        (k, int(v)) for k, v in (item.split("=") for item in args.protocol_steps.split(",") if item)
    )
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        git = ["git", "-C", str(ROOT)]
        subprocess.run([*git, "worktree", "add", "--detach", str(base), args.base], check=True)
        try:
            new = ROOT
            if args.agents_only:  # this checkout's agents on the base revision's envs
                new = Path(tmp) / "new"
                new.mkdir()
                (new / "socnav_agents").symlink_to(ROOT / "socnav_agents")
                (new / "socnav_envs").symlink_to(base / "socnav_envs")
            sides = Sides({"old": base, "new": new})
            suite = sides.imports("new")[0]
            scenarios = [s.name for s in suite.get_scenarios(args.scenarios)]
            rows = measure(sides, args.policies, scenarios, args.episodes)
        finally:
            subprocess.run([*git, "worktree", "remove", "--force", str(base)], check=False)
    if args.json:
        tmp_json = args.json.with_suffix(".tmp")
        tmp_json.write_text(json.dumps(rows, indent=1))
        tmp_json.replace(args.json)
    print(summary(rows, steps))
    return 0 if all(r["same"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
