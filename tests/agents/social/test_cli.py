"""``python -m socnav_agents.social``: parsing, build/train/evaluate on fixtures, clean errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from socnav_agents.social.cli import REPO_ROOT, build_parser, main, provenance_path
from socnav_agents.social.datasets import build_dataset
from socnav_agents.social.network import load_social_module
from socnav_agents.social.training import evaluate_social_module

DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parents[3]


def test_parser_knows_every_command():
    parser = build_parser()
    args = parser.parse_args(["train", "--data", "d", "--out", "w.safetensors", "--epochs", "3"])
    assert (args.command, args.epochs, args.batch_size, args.lr, args.optimizer) == (
        "train",
        3,
        32,
        1e-3,
        "rmsprop",
    )
    assert args.val_fraction == 0.3 and args.preset == "paper"
    args = parser.parse_args(["evaluate", "--data", "d", "--json"])
    assert args.weights is None and args.json
    for command in (["build", "--data", "d", "--out", "x.npz"], ["loso", "--data", "d"]):
        assert parser.parse_args(command).command == command[0]
    with pytest.raises(SystemExit):
        parser.parse_args(["fly"])


def test_evaluate_json_with_bundled_module_subprocess():
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "socnav_agents.social", "evaluate"]
        + ["--data", str(DATA / "eth_small.txt"), "--json"],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert set(result) == {"accuracy", "n_tracklets", "per_file"}
    # the command reports what the API computes on the same recording (default options)
    expected = evaluate_social_module(load_social_module(), build_dataset(DATA / "eth_small.txt"))
    assert result["n_tracklets"] == 8 and result["accuracy"] == expected["accuracy"]
    assert set(result["per_file"]) == {"eth_small"}


def test_build_train_evaluate_in_process(tmp_path, capsys):
    npz = tmp_path / "ds.npz"
    assert main(["build", "--data", str(DATA / "eth_small.txt"), "--out", str(npz)]) == 0
    out = capsys.readouterr().out
    assert "eth_small" in out and "social" in out and npz.is_file()
    weights = tmp_path / "w.safetensors"
    argv = ["train", "--data", str(npz), "--out", str(weights), "--epochs", "2", "--no-progress"]
    assert main(argv) == 0
    assert weights.is_file() and weights.with_suffix(".json").is_file()
    capsys.readouterr()
    argv = ["evaluate", "--data", str(npz), "--weights", str(weights), "--json"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["n_tracklets"] == 8


def test_train_records_the_data_path_relative_to_the_repo(tmp_path, capsys):
    weights = tmp_path / "w.safetensors"
    argv = ["train", "--data", str(DATA.resolve() / "eth_small.txt"), "--out", str(weights)]
    assert main([*argv, "--epochs", "1", "--no-progress"]) == 0
    capsys.readouterr()
    record = json.loads(weights.with_suffix(".json").read_text())["metadata"]
    assert record["data"] == "tests/agents/social/data/eth_small.txt"


def test_provenance_path_is_never_absolute(tmp_path):
    assert REPO_ROOT == REPO
    root = tmp_path / "work" / "main"
    root.mkdir(parents=True)
    (root / "pyproject.toml").write_text("")
    shared = tmp_path / "work" / "shared" / "data" / "eth_ucy"
    assert provenance_path(shared, root) == "../shared/data/eth_ucy"
    assert provenance_path(root / "tests" / "x.txt", root) == "tests/x.txt"
    assert provenance_path(tmp_path / "elsewhere" / "x.txt", root) == "x.txt"
    assert provenance_path(shared, tmp_path / "not_a_checkout") == "eth_ucy"


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["evaluate", "--data", str(DATA / "eth_bad_columns.txt")],
            "eth_bad_columns.txt, line 2: expected 4 columns",
        ),
        (["evaluate", "--data", str(DATA / "eth_too_short.txt")], "too short"),
        (["evaluate", "--data", str(DATA / "nothing_here.txt")], "not found"),
        (
            ["evaluate", "--data", str(DATA / "eth_small.txt"), "--weights", "no.safetensors"],
            "not found",
        ),
        (["train", "--data", str(DATA / "eth_small.txt"), "--out", "w.pt"], ".safetensors"),
    ],
)
def test_bad_input_gives_clean_error(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
