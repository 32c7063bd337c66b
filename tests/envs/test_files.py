"""Atomic writes: all or nothing, no temp file left behind."""

import os

import pytest

from socnav_envs.files import atomic_path, atomic_write_text


def test_replaces_on_success_and_creates_folders(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    atomic_write_text(target, "one")
    atomic_write_text(target, "two")
    assert target.read_text() == "two"
    assert [p.name for p in target.parent.iterdir()] == ["out.json"]


def test_failure_keeps_the_old_file_and_no_temp(tmp_path):
    target = tmp_path / "out.mp4"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        assert tmp.suffix == ".mp4" and tmp.parent == tmp_path  # writers can sniff the suffix
        tmp.write_text("half")
        raise RuntimeError("writer crashed")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]


def test_written_file_has_the_mode_of_a_plain_open(tmp_path):
    # mkstemp's temp file is owner-only (0o600); the result must be what open() would give.
    old = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "report.html", "x")
        assert path.stat().st_mode & 0o777 == 0o644
        path.chmod(0o640)  # an existing file keeps its own mode
        atomic_write_text(path, "y")
        assert path.stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old)
