"""Command line of the social module: ``python -m socnav_agents.social <command>``.

Commands:
    build     recordings → tracklet data set (``.npz``), prints social/non-social counts per file
    train     data set or recordings → weights (``.safetensors`` + ``.json``)
    evaluate  accuracy of a module (default: the bundled one) on a data set or recordings
    loso      leave-one-scene-out accuracy table

``--data`` accepts a recording (``.txt`` ETH/UCY, ``.csv`` THOR-Magni), a directory of them, or a
data set written by ``build`` (``.npz``). Bad input exits with status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

from socnav_agents.common.optim import OPTIMIZERS
from socnav_agents.social.datasets import (
    COPY_SAMPLINGS,
    DROP_STATIONARY_PAIRS_M_DEFAULT,
    LABEL_POLARITIES,
    DatasetError,
    TrackletDataset,
    build_dataset,
    load_dataset,
)
from socnav_agents.social.network import (
    PRESETS,
    PRETRAINED_WEIGHTS,
    ROTATIONS,
    CheckpointError,
    SocialModuleConfig,
    load_social_module,
    save_social_module,
)
from socnav_agents.social.orca_replay import PREFERRED_SPEEDS, OrcaReplayConfig
from socnav_agents.social.recordings import RecordingError
from socnav_agents.social.training import (
    AUGMENT_REFLECTION_DEFAULT,
    KEEP_BEST_DEFAULT,
    LR_SCHEDULE_DEFAULT,
    LR_SCHEDULES,
    SPLITS,
    STANDARDIZE_INPUTS_DEFAULT,
    TrainSettings,
    evaluate_social_module,
    leave_one_scene_out,
    train_social_module,
)

PROG = "python -m socnav_agents.social"
TRAINING_SWITCHES = (
    (
        "--standardize-inputs",
        STANDARDIZE_INPUTS_DEFAULT,
        "fixed input scale from the training split, stored with the weights",
    ),
    (
        "--keep-best",
        KEEP_BEST_DEFAULT,
        "keep the epoch with the best validation accuracy (else the last)",
    ),
    (
        "--augment-reflection",
        AUGMENT_REFLECTION_DEFAULT,
        "mirror training tracklets with probability 1/2 (not in the paper)",
    ),
)
"""The training on/off options, ``(flag, default, help)``: each is ``--flag`` / ``--no-flag``."""
REPO_ROOT = Path(__file__).resolve().parents[2]
"""The checkout this package runs from (when it is one: it holds ``pyproject.toml``)."""


def provenance_path(path: str | Path, root: Path = REPO_ROOT) -> str:
    """How a data path is recorded in a module's sidecar: no machine's absolute path.

    Relative to the repository root ``root`` (POSIX separators) when the path lies inside the
    checkout or beside it (under its parent, e.g. ``../shared/data/eth_ucy``, where the shared
    data lives); otherwise, or when ``root`` is not a checkout (an installed package), only the
    file or folder name.
    """
    resolved = Path(os.path.abspath(path))
    root = Path(os.path.abspath(root))
    if (root / "pyproject.toml").is_file() and resolved.is_relative_to(root.parent):
        return Path(os.path.relpath(resolved, root)).as_posix()
    return resolved.name


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _add_data_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data", required=True, type=Path, help="recording file, directory of recordings, or .npz"
    )
    group = parser.add_argument_group("data set build (ignored for .npz input)")
    defaults = OrcaReplayConfig()
    group.add_argument("--copy-sampling", choices=COPY_SAMPLINGS, default="as_recorded")
    group.add_argument("--label-polarity", choices=LABEL_POLARITIES, default="paper")
    group.add_argument(
        "--preferred-speed", choices=PREFERRED_SPEEDS, default=defaults.preferred_speed
    )
    group.add_argument(
        "--max-speed", type=float, default=None, help="m/s (default: v_pref / 2 m/s in match)"
    )
    group.add_argument(
        "--v-pref", type=float, default=defaults.v_pref_mps, help="m/s, constant mode"
    )
    group.add_argument(
        "--v-pref-range",
        type=float,
        nargs=2,
        metavar=("LOW", "HIGH"),
        default=list(defaults.v_pref_range_mps),
        help="m/s, uniform per copy in sampled mode",
    )
    group.add_argument(
        "--replay-seed", type=int, default=defaults.seed, help="seed of the sampled speeds"
    )
    group.add_argument(
        "--drop-stationary-pairs",
        type=float,
        default=DROP_STATIONARY_PAIRS_M_DEFAULT or 0.0,
        metavar="M",
        help="drop human/copy tracklet pairs that both move <= M metres (0: keep all)",
    )
    group.add_argument(
        "--tracklet-stride",
        type=int,
        default=None,
        metavar="N",
        help="points between tracklet starts (default 16: non-overlapping, the paper); "
        "< 16 overlaps, for training data only",
    )
    group.add_argument("--neighbor-dist", type=float, default=defaults.neighbor_dist_m, help="m")
    group.add_argument("--max-neighbors", type=int, default=defaults.max_neighbors)
    group.add_argument("--time-horizon", type=float, default=defaults.time_horizon_s, help="s")
    group.add_argument("--radius", type=float, default=defaults.radius_m, help="m")


def _add_training_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("training (paper values by default)")
    group.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    group.add_argument(
        "--rotation",
        choices=list(ROTATIONS),
        default="none",
        help="also rotate each tracklet to its observed heading (default none: the spec)",
    )
    group.add_argument("--epochs", type=int, default=50)
    group.add_argument("--batch-size", type=int, default=32)
    group.add_argument("--lr", type=float, default=1e-3)
    group.add_argument("--optimizer", choices=sorted(OPTIMIZERS), default="rmsprop")
    group.add_argument("--val-fraction", type=float, default=0.3)
    group.add_argument("--split", choices=SPLITS, default="tracklet")
    group.add_argument("--seed", type=int, default=0)
    group.add_argument("--threads", type=int, default=1, help="torch threads while training")
    group.add_argument(
        "--augment-rotation", action="store_true", help="random rotations (not in the paper)"
    )
    for flag, default, text in TRAINING_SWITCHES:
        group.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=text)
    group.add_argument(
        "--lr-schedule",
        choices=LR_SCHEDULES,
        default=LR_SCHEDULE_DEFAULT,
        help="constant (the paper) or cosine decay to 0 over the run",
    )
    group.add_argument("--weight-decay", type=float, default=0.0, help="L2 (default 0)")
    group.add_argument(
        "--label-smoothing", type=float, default=0.0, help="epsilon in [0, 0.5) (default 0)"
    )
    group.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _dataset(args: argparse.Namespace, log=None) -> TrackletDataset:
    if args.data.suffix.lower() == ".npz":
        return load_dataset(args.data)
    replay = OrcaReplayConfig(
        neighbor_dist_m=args.neighbor_dist,
        max_neighbors=args.max_neighbors,
        time_horizon_s=args.time_horizon,
        radius_m=args.radius,
        max_speed_mps=args.max_speed,
        preferred_speed=args.preferred_speed,
        v_pref_mps=args.v_pref,
        v_pref_range_mps=tuple(args.v_pref_range),
        seed=args.replay_seed,
    )
    return build_dataset(
        args.data,
        replay=replay,
        copy_sampling=args.copy_sampling,
        label_polarity=args.label_polarity,
        log=log,
        drop_stationary_pairs_m=args.drop_stationary_pairs or None,
        tracklet_stride=args.tracklet_stride,
    )


def train_keywords(args: argparse.Namespace) -> dict:
    """The keywords of :func:`~socnav_agents.social.training.train_social_module` that parsed
    ``train``/``loso`` options give; the training options are named after the
    :class:`~socnav_agents.social.training.TrainSettings` fields."""
    fields = dataclasses.fields(TrainSettings)
    return {
        "config": SocialModuleConfig.from_preset(args.preset, rotation=args.rotation),
        "settings": TrainSettings(**{f.name: getattr(args, f.name) for f in fields}),
        "num_threads": args.threads,
        "progress": not args.no_progress,
    }


def _print_counts(dataset: TrackletDataset) -> None:
    counts = dataset.counts()
    width = max(len(n) for n in counts) if counts else 5
    print(f"{'file':<{width}}  {'social':>7}  {'non-social':>10}")
    for name, c in counts.items():
        print(f"{name:<{width}}  {c['social']:>7}  {c['non_social']:>10}")
    total_s = sum(c["social"] for c in counts.values())
    total_n = sum(c["non_social"] for c in counts.values())
    print(f"{'total':<{width}}  {total_s:>7}  {total_n:>10}")


def _cmd_build(args: argparse.Namespace) -> int:
    dataset = _dataset(args, log=_stderr)
    path = dataset.save(args.out)
    _print_counts(dataset)
    print(f"wrote {len(dataset)} tracklets to {path}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    if args.out.suffix != ".safetensors":
        raise ValueError(f"--out must end in .safetensors, got {args.out}")
    dataset = _dataset(args, log=_stderr)
    _print_counts(dataset)
    module, history = train_social_module(dataset, log=print, **train_keywords(args))
    record = {
        "data": provenance_path(args.data),
        "build": {k: v for k, v in dataset.info.items() if k != "scenes"},
        "counts": dataset.counts(),
        "settings": history.settings,
        "n_train": history.n_train,
        "n_val": history.n_val,
        "final_val_accuracy": history.final_val_accuracy,
        "best_epoch": history.best_epoch,
        "last_val_accuracy": history.last_val_accuracy,
        "wall_time_s": round(history.wall_time_s, 1),
    }
    path = save_social_module(module, args.out, metadata=record)
    print(
        f"trained on {history.n_train} tracklets, validated on {history.n_val}; "
        f"val accuracy {history.final_val_accuracy} (epoch {history.best_epoch}; last epoch "
        f"{history.last_val_accuracy}); wall time {history.wall_time_s:.1f} s"
    )
    print(f"wrote {path} and {path.with_suffix('.json')}")
    if args.history is not None:
        args.history.write_text(json.dumps({**record, "epochs": history.epochs}, indent=2) + "\n")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    weights = args.weights if args.weights is not None else PRETRAINED_WEIGHTS
    module = load_social_module(weights)
    dataset = _dataset(args, log=None if args.json else _stderr)
    result = evaluate_social_module(module, dataset)
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
    else:
        print(f"weights: {weights}")
        for name, r in result["per_file"].items():
            print(f"{name:<20} accuracy {r['accuracy']:.4f}  ({r['n_tracklets']} tracklets)")
        print(f"{'all':<20} accuracy {result['accuracy']:.4f}  ({result['n_tracklets']} tracklets)")
    return 0


def _cmd_loso(args: argparse.Namespace) -> int:
    dataset = _dataset(args, log=_stderr)
    test_dataset = None
    if args.test_data is not None:
        if args.test_data.suffix.lower() != ".npz":
            raise ValueError(
                f"--test-data must be a data set (.npz) from build, got {args.test_data}"
            )
        test_dataset = load_dataset(args.test_data)
        missing = sorted(set(dataset.scene_names) - set(test_dataset.scene_names))
        if missing:
            raise ValueError(f"--test-data lacks the scene(s) {missing}")
    results = leave_one_scene_out(
        dataset,
        log=_stderr,
        test_dataset=test_dataset,
        scenes=args.held_out,
        **train_keywords(args),
    )
    if args.json:
        print(json.dumps(results, indent=2, sort_keys=True))
        return 0
    print(f"{'held-out scene':<20} {'accuracy':>8} {'tracklets':>9} {'val acc':>8} {'time s':>7}")
    for name, r in results.items():
        print(
            f"{name:<20} {r['accuracy']:>8.4f} {r['n_tracklets']:>9d} "
            f"{r['val_accuracy'] or float('nan'):>8.4f} {r['wall_time_s']:>7.1f}"
        )
    mean = sum(r["accuracy"] for r in results.values()) / len(results)
    print(f"{'mean':<20} {mean:>8.4f}")
    if test_dataset is not None:
        print(f"(held-out scenes from {args.test_data}; as in --data:)")
        for name, r in results.items():
            print(f"{name:<20} {r['accuracy_own_data']:>8.4f} {r['n_tracklets_own_data']:>9d}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="SOCSARL-OL social module, offline part"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="command")

    p = sub.add_parser("build", help="build a tracklet data set (.npz) from recordings")
    _add_data_options(p)
    p.add_argument("--out", required=True, type=Path, help="output .npz")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("train", help="train the social module")
    _add_data_options(p)
    _add_training_options(p)
    p.add_argument("--out", required=True, type=Path, help="output .safetensors (+ .json)")
    p.add_argument("--history", type=Path, default=None, help="write the training record (JSON)")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="accuracy of a social module")
    _add_data_options(p)
    p.add_argument("--weights", type=Path, default=None, help="default: the bundled module")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("loso", help="leave-one-scene-out accuracy")
    _add_data_options(p)
    _add_training_options(p)
    p.add_argument(
        "--test-data",
        type=Path,
        default=None,
        help="take each held-out scene from this .npz (e.g. built without dropping pairs)",
    )
    p.add_argument("--held-out", nargs="+", default=None, metavar="SCENE", help="only these folds")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_loso)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (RecordingError, DatasetError, CheckpointError, ValueError, OSError) as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return 2
