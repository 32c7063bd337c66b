"""The run's definition (``run.json``) and its journal of finished episodes (``journal.jsonl``).

``run.json`` is written atomically when a run starts: the policy specs (and a SHA-256 of the
files they load), the scenario definitions with their fingerprints, the episodes, the seed
offset, the reference, the videos/plots flags, the step timeout and the command. Everything
``socnav-bench --resume DIR`` needs to continue the run exactly.

``journal.jsonl`` gets one line per finished episode (its record) or failed one (the failure
and its traceback), appended by the main process as each completes, with one ``os.write`` on
an unbuffered descriptor (nothing to flush) and an ``fdatasync`` (``fsync`` where missing). A
line is the JSON of the entry with the ``sha256`` of its canonical JSON (sorted keys) added; a
crash leaves at most one torn last line, which :func:`read_journal` detects (bad JSON or
checksum) and skips with a warning, as it does a line of another run.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import uuid
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from socnav_envs.files import atomic_write_text

RUN_FILE = "run.json"
JOURNAL_FILE = "journal.jsonl"
FAILURES_LOG = "failures.log"
RUN_VERSION = 1


class ResumeError(ValueError):
    """A run folder that cannot be resumed (missing, unreadable or no longer matching)."""


def canonical(obj: Any) -> str:
    """Sorted keys, no spaces; floats as ``repr`` (exact round trip, NaN kept as ``NaN``)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def checksum(obj: Any) -> str:
    return hashlib.sha256(canonical(obj).encode("utf-8")).hexdigest()


def file_digest(path: str | os.PathLike) -> str | None:
    """SHA-256 of a file, ``None`` if it cannot be read."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def spec_files(spec: str, kind: str) -> str | None:
    """The file a policy spec loads (``file.py:factory``, ``sb3:ALGO:model.zip``), if any."""
    if kind == "sb3":
        return spec.split(":", 2)[2]
    if kind == "entry_point":
        target = spec.rpartition(":")[0]
        return target if target.endswith(".py") else None
    return None


def policy_entry(
    label: str, spec: str, kind: str, information: str | None = None
) -> dict[str, Any]:
    path = spec_files(spec, kind)
    return {
        "label": label,
        "spec": spec,
        "kind": kind,
        "file_sha256": file_digest(path) if path else None,
        "information": information,
    }


def new_run_id() -> str:
    return uuid.uuid4().hex


def write_run(out: Path, definition: dict[str, Any]) -> Path:
    """``out/run.json``, atomically."""
    text = json.dumps({"version": RUN_VERSION, **definition}, indent=1, allow_nan=False)
    return atomic_write_text(out / RUN_FILE, text + "\n")


def read_run(folder: str | os.PathLike) -> dict[str, Any]:
    """``folder/run.json``, checked for the keys a resume needs.

    Raises:
        ResumeError: no such file, not JSON, another version or missing keys.
    """
    path = Path(folder) / RUN_FILE
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ResumeError(
            f"no {RUN_FILE} in {folder}: not the output folder of a socnav-bench run (or one "
            "from before runs could be resumed)"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ResumeError(f"{path} is not a readable run definition: {e}") from None
    if not isinstance(run, dict) or run.get("version") != RUN_VERSION:
        found = run.get("version") if isinstance(run, dict) else type(run).__name__
        raise ResumeError(f"{path}: run version {found!r}, this socnav reads version {RUN_VERSION}")
    need = ("run_id", "policies", "scenarios", "episodes", "seed_offset", "reference")
    missing = [k for k in need if k not in run]
    if missing:
        raise ResumeError(f"{path}: missing {missing}")
    return run


class Journal:
    """Append-only, fsynced, checksummed lines in ``path``, tagged with the run's id.

    Args:
        path: the journal file.
        run_id: the id of the run in ``run.json``; every line carries it.
        fresh: start an empty journal (a new run) instead of appending (a resume). Appending
            first cuts a torn last line (a crash mid-write), so new lines start on their own.
    """

    def __init__(self, path: str | os.PathLike, run_id: str, fresh: bool) -> None:
        self.path = Path(path)
        self.run_id = run_id
        if fresh:
            atomic_write_text(self.path, "")
        else:
            _cut_torn_tail(self.path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def append(self, kind: str, body: dict[str, Any], **meta: Any) -> None:
        """One line: ``{"run_id", "kind", kind: body, **meta, "sha256"}`` in a single write."""
        entry = {"run_id": self.run_id, "kind": kind, kind: body, **meta}
        entry["sha256"] = checksum(entry)
        # in insertion order (a record read back has its fields in the order they were made)
        line = json.dumps(entry, separators=(",", ":"), allow_nan=True)
        data = (line + "\n").encode("utf-8")
        n = os.write(self._fd, data)
        if n != len(data):  # a full disk: the reader will skip the torn line
            raise OSError(f"short write to {self.path} ({n} of {len(data)} bytes)")
        (getattr(os, "fdatasync", None) or os.fsync)(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _cut_torn_tail(path: Path) -> None:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return
    if data and not data.endswith(b"\n"):
        keep = data.rfind(b"\n") + 1
        warnings.warn(
            f"{path}: dropping a torn last line ({len(data) - keep} bytes, a crash mid-write)",
            stacklevel=3,
        )
        with open(path, "r+b") as f:
            f.truncate(keep)
            f.flush()
            os.fsync(f.fileno())


def read_journal(path: str | os.PathLike, run_id: str) -> list[dict[str, Any]]:
    """The valid entries of ``path`` in file order; bad lines are skipped with one warning each
    (torn or corrupt: bad JSON or checksum; or a line of another run)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return []
    out = []
    for n, line in enumerate(raw.split(b"\n"), 1):
        if not line.strip():
            continue
        why = None
        try:
            entry = json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            entry, why = None, "not JSON (a torn or corrupt line)"
        if why is None and not isinstance(entry, dict):
            why = "not an entry"
        if why is None:
            digest = entry.pop("sha256", None)
            if digest != checksum(entry):
                why = "bad checksum (a corrupt line)"
            elif entry.get("run_id") != run_id:
                why = f"of another run ({entry.get('run_id')!r}, this is {run_id!r})"
            elif entry.get("kind") not in ("episode", "failure") or not isinstance(
                entry.get(entry.get("kind")), dict
            ):
                why = f"unknown kind {entry.get('kind')!r}"
        if why is not None:
            warnings.warn(f"{path}, line {n}: skipped, {why}", stacklevel=2)
            continue
        out.append(entry)
    return out


def write_failures_log(out: Path, failures: Sequence[dict[str, Any]]) -> Path | None:
    """``out/failures.log``: every failed cell's traceback (``None``, and any old log removed,
    when nothing failed)."""
    path = out / FAILURES_LOG
    if not failures:
        path.unlink(missing_ok=True)
        return None
    parts = []
    for f in failures:
        parts.append(
            f"=== policy {f['policy']!r} @ scenario {f['scenario']!r}, seed {f['seed']} "
            f"({f['kind']}) ===\n{f.get('traceback') or f['error']}".rstrip()
            + "\n"
        )
    return atomic_write_text(path, "\n".join(parts))


def append_failure_log(out: Path, failure: dict[str, Any]) -> None:
    """Add one failure to ``out/failures.log`` as it happens (rewritten in order at the end)."""
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    with open(out / FAILURES_LOG, "a", encoding="utf-8") as f:
        f.write(
            f"=== {stamp} policy {failure['policy']!r} @ scenario {failure['scenario']!r}, "
            f"seed {failure['seed']} ({failure['kind']}) ===\n"
            f"{(failure.get('traceback') or failure['error']).rstrip()}\n\n"
        )
