"""``socnav-bench`` (also ``python -m socnav_agents.benchmark``): the benchmark's command line."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence

from socnav_agents.benchmark.interrupts import Interrupted, catch_signals
from socnav_agents.benchmark.policy_specs import (
    BUILTIN_POLICIES,
    DEFAULT_POLICIES,
    FALLBACK_POLICY,
    REFERENCE_POLICY,
    PolicyError,
)
from socnav_agents.benchmark.runner import DEFAULT_STEP_TIMEOUT_S
from socnav_agents.benchmark.suite import (
    EPISODES,
    QUICK_EPISODES,
    SCENARIO_GROUPS,
    format_scenario_list,
)

EPILOG = f"""\
policy specs ([LABEL=]SPEC):
  built-in names     {", ".join(BUILTIN_POLICIES)}
  entry point        package.module:factory  or  path/to/file.py:factory
                     (factory(env=...) or factory() -> object with predict(obs, deterministic=True)
                     or a callable obs -> action)
  SB3 model          sb3:ALGO:path/to/model.zip   e.g.  ppo=sb3:PPO:ppo_flat.zip

examples:
  socnav-bench --quick
  socnav-bench --policies mine=my_pkg.nav:make_policy socsarl-ol --scenarios paper
  socnav-bench --list
  socnav-bench --reanalyse results/bench --reference sarl
  socnav-bench --resume results/bench          # continue an interrupted run

exit status: 0 done; 2 error; 3 some policy x scenario cells failed (the others are reported;
tracebacks in OUT/failures.log); 130 / 143 interrupted by SIGINT / SIGTERM (partial tables
written; continue with --resume OUT)
"""
#: Exit status when some policy x scenario cells failed (the others completed).
EXIT_FAILED_CELLS = 3


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (``-n 0`` is an error, not "the default")."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="socnav-bench",
        description="Benchmark robot navigation policies against SOCSARL-OL on the paper's "
        "protocol (paired episodes, 95 % intervals, McNemar tests).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--policies",
        "-p",
        nargs="+",
        metavar="SPEC",
        default=None,
        help=f"policies to run (default: {' '.join(DEFAULT_POLICIES)}; defaults whose modules or "
        f"weights are missing are skipped with a warning, and {FALLBACK_POLICY} is added)",
    )
    p.add_argument(
        "--scenarios",
        "-s",
        nargs="+",
        metavar="NAME",
        default=None,
        help=f"scenario or group names (groups: {', '.join(SCENARIO_GROUPS)}; default: protocol "
        "(the paper's 12), or quick with --quick)",
    )
    p.add_argument(
        "--episodes",
        "-n",
        type=positive_int,
        default=None,
        help=f"episodes per scenario, the first seeds of each (default {EPISODES}; "
        f"{QUICK_EPISODES} with --quick)",
    )
    p.add_argument(
        "--seed-offset",
        type=int,
        default=0,
        metavar="K",
        help="run seeds base_seed + K + k instead of the protocol's base_seed + k: a screening "
        "set disjoint from the published episodes (e.g. 50000; default 0)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"short run: scenarios {' '.join(SCENARIO_GROUPS['quick'])}, "
        f"{QUICK_EPISODES} episodes each",
    )
    p.add_argument(
        "--out", "-o", default=None, help="output folder (default results/bench[-quick])"
    )
    p.add_argument(
        "--workers", "-j", type=positive_int, default=None, help="processes (default: all cores)"
    )
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument(
        "--address", default=None, help="address of an existing Ray cluster (--backend ray)"
    )
    p.add_argument(
        "--reference",
        default=REFERENCE_POLICY,
        help=f"label of the policy for the paired tests (default {REFERENCE_POLICY})",
    )
    p.add_argument("--no-video", action="store_true", help="skip the mp4s")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--allow-pickle",
        action="store_true",
        help="load sb3: zips with SB3's own loader, which runs code pickled in them (warns; "
        "only for files you trust); default: pickle-free",
    )
    p.add_argument(
        "--step-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help=f"a policy call (one action, or reset) taking longer fails its policy x scenario "
        f"(default {DEFAULT_STEP_TIMEOUT_S:g}; 0: no limit; with --resume: the run's own)",
    )
    p.add_argument(
        "--resume",
        metavar="DIR",
        default=None,
        help="continue the interrupted run in DIR (its run.json and journal.jsonl): run the "
        "missing episodes, then write what an uninterrupted run writes; takes only --workers, "
        "--backend, --address, --step-timeout, --no-progress and --allow-pickle",
    )
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument(
        "--reanalyse",
        metavar="DIR",
        default=None,
        help="run nothing: recompute the statistics, tables and plots of an earlier run's "
        "DIR/results.json (e.g. with another --reference), written to --out (default: DIR)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``socnav-bench``; returns the exit status."""
    try:
        with catch_signals():
            return _main(argv)
    except Interrupted as e:
        return _interrupted(e)
    except KeyboardInterrupt:  # before the handlers were in place
        print("socnav-bench: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list:
        print(format_scenario_list())
        return 0
    if args.address and args.backend != "ray":
        parser.error("--address needs --backend ray")
    if args.reanalyse is not None and args.resume is not None:
        parser.error("--reanalyse and --resume exclude each other")
    if args.reanalyse is not None:
        return _reanalyse(parser, args, argv)
    if args.resume is not None:
        return _resume(parser, args, argv)
    scenarios = args.scenarios or (["quick"] if args.quick else ["protocol"])
    episodes = (
        args.episodes if args.episodes is not None else (QUICK_EPISODES if args.quick else None)
    )
    out = args.out or ("results/bench-quick" if args.quick else "results/bench")
    command = _command(argv)
    from socnav_agents.benchmark.bench import run_benchmark

    try:
        payload = run_benchmark(
            policies=args.policies,
            scenarios=scenarios,
            episodes=episodes,
            out_dir=out,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            reference=args.reference,
            videos=not args.no_video,
            plots=not args.no_plots,
            progress=not args.no_progress,
            command=command,
            seed_offset=args.seed_offset,
            log=_log,
            step_timeout_s=(
                DEFAULT_STEP_TIMEOUT_S if args.step_timeout is None else args.step_timeout
            ),
            allow_pickle=args.allow_pickle,
        )
    except (PolicyError, ValueError, RuntimeError) as e:
        print(f"socnav-bench: error: {e}", file=sys.stderr)
        return 2
    return _finish(out, payload)


def _finish(out: str, payload: dict) -> int:
    """Print the table and what was written; the exit status (3 if cells failed)."""
    _print_table(out)
    print(
        f"wrote {out}/report.html, results.json, results.csv, episodes.csv, results.md, plots"
        f"{', videos/' if payload['videos'] else ''} in {payload['run']['wall_time_s']:.1f} s "
        f"(episodes: {payload['run']['episodes_wall_time_s']:.1f} s wall, "
        f"{payload['run']['episodes_cpu_time_s']:.1f} s CPU in the workers)"
    )
    failures = payload.get("failures") or []
    if not failures:
        return 0
    from socnav_agents.benchmark.runner import describe

    print(
        f"socnav-bench: {len(failures)} policy x scenario cell(s) failed (the others are "
        f"complete; see 'Failed' in {out}/results.md, tracebacks in {out}/failures.log):",
        file=sys.stderr,
    )
    for f in failures:
        print(f"  {describe(f)}", file=sys.stderr)
    return EXIT_FAILED_CELLS


def _interrupted(e: Interrupted) -> int:
    """The message of an interrupted run; 130 (SIGINT) or 143 (SIGTERM)."""
    partial = (e.payload or {}).get("partial")
    if e.payload is None:
        print(f"socnav-bench: interrupted ({e.name}) before any episode ran", file=sys.stderr)
    elif partial:
        print(
            f"socnav-bench: interrupted ({e.name}) after {partial['episodes_done']} of "
            f"{partial['episodes_total']} episodes; the partial tables (marked partial) are "
            "written, the finished episodes kept in the journal",
            file=sys.stderr,
        )
    else:
        print(
            f"socnav-bench: interrupted ({e.name}) while writing videos or plots; the episodes "
            "and tables are complete",
            file=sys.stderr,
        )
    if e.resume:
        print(f"continue with:\n  {e.resume}", file=sys.stderr)
    return e.exit_status


def _command(argv: Sequence[str] | None) -> str:
    argv_list = list(sys.argv[1:] if argv is None else argv)
    return "socnav-bench " + " ".join(shlex.quote(a) for a in argv_list)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr)


def _print_table(out: str) -> None:
    print(open(f"{out}/results.md", encoding="utf-8").read().split("\n## Other metrics")[0])


#: Whether each option was given (differs from its default), for the modes that refuse some.
_FLAG_GIVEN = {
    "--policies": lambda a: a.policies is not None,
    "--scenarios": lambda a: a.scenarios is not None,
    "--episodes": lambda a: a.episodes is not None,
    "--quick": lambda a: a.quick,
    "--workers": lambda a: a.workers is not None,
    "--backend": lambda a: a.backend != "local",
    "--no-video": lambda a: a.no_video,
    "--no-plots": lambda a: a.no_plots,
    "--seed-offset": lambda a: a.seed_offset != 0,
    "--step-timeout": lambda a: a.step_timeout is not None,
    "--reference": lambda a: a.reference != REFERENCE_POLICY,
    "--out": lambda a: a.out is not None,
}


def _flags_given(args: argparse.Namespace, flags: str) -> list[str]:
    """The options among ``flags`` (space-separated, in that order) that were given."""
    return [flag for flag in flags.split() if _FLAG_GIVEN[flag](args)]


def _refuse_flags(parser: argparse.ArgumentParser, args, flags: str, why: str) -> None:
    """``parser.error`` when any of ``flags`` was given: ``why.format(flags=<those given>)``."""
    given = _flags_given(args, flags)
    if given:
        parser.error(why.format(flags=", ".join(given)))


def _reanalyse(parser: argparse.ArgumentParser, args: argparse.Namespace, argv) -> int:
    """``--reanalyse DIR``: the statistics of an earlier run, recomputed; nothing is run."""
    _refuse_flags(
        parser,
        args,
        "--policies --scenarios --episodes --quick --workers --backend --no-video --seed-offset "
        "--step-timeout",
        "--reanalyse runs no episode, so {flags} cannot apply; it takes --reference, --out and "
        "--no-plots",
    )
    from socnav_agents.benchmark.bench import reanalyse

    out = args.out or args.reanalyse
    try:
        reanalyse(
            args.reanalyse,
            reference=args.reference,
            out_dir=out,
            plots=not args.no_plots,
            command=_command(argv),
            log=_log,
        )
    except ValueError as e:
        print(f"socnav-bench: error: {e}", file=sys.stderr)
        return 2
    _print_table(out)
    print(
        f"wrote {out}/report.html, results.json, results.csv, episodes.csv, results.md, plots "
        "(no run)"
    )
    return 0


def _resume(parser: argparse.ArgumentParser, args: argparse.Namespace, argv) -> int:
    """``--resume DIR``: the missing episodes of the run in DIR, then its outputs."""
    _refuse_flags(
        parser,
        args,
        "--policies --scenarios --episodes --quick --seed-offset --reference --no-video "
        "--no-plots --out",
        f"--resume continues the run defined in {args.resume}/run.json, so {{flags}} cannot be "
        "given with it; it takes --workers, --backend, --address, --step-timeout, --no-progress "
        "and --allow-pickle (start a new run to change the others)",
    )
    from socnav_agents.benchmark.bench import KEEP, resume_benchmark

    try:
        payload = resume_benchmark(
            args.resume,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            progress=not args.no_progress,
            command=_command(argv),
            log=_log,
            step_timeout_s=KEEP if args.step_timeout is None else args.step_timeout,
            allow_pickle=args.allow_pickle,
        )
    except (PolicyError, ValueError, RuntimeError) as e:
        print(f"socnav-bench: error: {e}", file=sys.stderr)
        return 2
    return _finish(args.resume, payload)


if __name__ == "__main__":
    sys.exit(main())
