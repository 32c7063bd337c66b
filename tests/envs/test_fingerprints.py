"""The episode fingerprints (benchmarks/episode_hashes.py) in the default suite.

Every configuration runs its seeded episodes (about 4 s in all) and is compared with
docs/benchmarks/episode_hashes.json: the counts (steps, outcomes) always, the bytes where the
file holds a record of this platform (library versions and NumPy's SIMD dispatch). On another
platform the test warns (FingerprintPlatformWarning, in pytest's warnings summary) naming what
differs and which bytes went unchecked, and still compares the bytes of the configurations
that do not depend on the SIMD level (the ORCA-only ones) when the library versions match.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "docs" / "benchmarks" / "episode_hashes.json"


def _load_episode_hashes():
    spec = importlib.util.spec_from_file_location(
        "episode_hashes", ROOT / "benchmarks" / "episode_hashes.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("episode_hashes", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


eh = _load_episode_hashes()

SOCIAL_FORCE_CONFIGS = {
    "square-sf-flat-continuous",
    "long-mixed-unicycle-shift",
    "multi-robot-learnable-sf",
    "group-crossing-sf",
}
ORCA_ONLY_CONFIGS = {"circle-orca-dict", "circle-orca-peek", "multi-robot-orca"}


class FingerprintPlatformWarning(UserWarning):
    """This platform has no fingerprint record: some bytes were not compared."""


@pytest.fixture(scope="module")
def document() -> dict:
    return eh.read_document(RECORD)


@pytest.fixture(scope="module")
def result(document) -> dict:
    return eh.fingerprints(document["episodes"])


def test_episodes_match_the_recorded_fingerprints(result, document):
    check = eh.compare(result, eh.platform_info(), document)
    if check.note:
        warnings.warn(FingerprintPlatformWarning(check.note), stacklevel=1)
    assert not check.differs, "\n".join(check.differs)
    assert set(check.bytes_checked) | set(check.counts_only) == set(eh.CONFIGS)
    # Every configuration ran real episodes that ended in real outcomes.
    for name, r in result.items():
        ended = r["success"] + r["collision"] + r["timeout"]
        assert r["steps"] > r["episodes"] and ended >= r["episodes"], (name, r)


def test_the_record_holds_every_configuration_on_every_platform(document):
    assert document["platforms"], "no platform record"
    for record in document["platforms"]:
        assert set(record["fingerprints"]) == set(eh.CONFIGS)
        assert set(record["platform"]) == {"python", "machine", "simd", *eh.LIBRARIES}
    # The records are of one code state: they agree wherever they can be compared (counts
    # everywhere, bytes of the SIMD-independent configurations where the libraries match).
    first = document["platforms"][0]
    for other in document["platforms"][1:]:
        check = eh.compare(first["fingerprints"], first["platform"], {"platforms": [other]})
        assert not check.differs, check.differs


def test_simd_dependent_configurations_are_the_social_force_ones():
    assert {n for n in eh.CONFIGS if eh.simd_dependent(n)} == SOCIAL_FORCE_CONFIGS
    assert {n for n in eh.CONFIGS if not eh.simd_dependent(n)} == ORCA_ONLY_CONFIGS
    with pytest.raises(KeyError):
        eh.simd_dependent("no-such-config")


# ---- compare() on hand-built records ------------------------------------------------------

HERE = {
    "python": "3.11.7",
    "numpy": "2.4.6",
    "pymunk": "7.4.0",
    "pyrvo": "0.4.3",
    "numba": "0.68.1",
    "machine": "x86_64",
    "simd": {"highest": "AVX2", "numpy_baseline": ["X86_V2"], "numpy_dispatch": ["X86_V3"]},
}


def _fingerprint(sha: str, steps: int = 100, collision: int = 2) -> dict:
    return {
        "sha256": sha,
        "episodes": 6,
        "steps": steps,
        "success": 4,
        "collision": collision,
        "timeout": 0,
        "goals": 4,
    }


RUN = {name: _fingerprint(f"sha-{name}") for name in eh.CONFIGS}


def _doc(platform: dict, fingerprints: dict) -> dict:
    record = {"platform": platform, "fingerprints": fingerprints}
    return {"format": 2, "episodes": 6, "platforms": [record]}


def test_compare_on_the_recorded_platform_checks_every_byte():
    assert eh.compare(RUN, HERE, _doc(HERE, RUN)).differs == []
    changed = copy.deepcopy(RUN)
    changed["square-sf-flat-continuous"]["sha256"] = "other"
    check = eh.compare(changed, HERE, _doc(HERE, RUN))
    assert sorted(check.bytes_checked) == sorted(eh.CONFIGS)
    assert check.counts_only == [] and check.note is None
    assert check.differs == [
        "square-sf-flat-continuous: sha256 other != sha-square-sf-flat-continuous"
    ]


def test_compare_on_another_simd_level_checks_the_simd_independent_bytes_and_says_so():
    simd = {**HERE["simd"], "highest": "AVX512F", "numpy_dispatch": ["X86_V3", "X86_V4"]}
    avx512 = {**HERE, "simd": simd}
    changed = copy.deepcopy(RUN)
    for name in SOCIAL_FORCE_CONFIGS:  # other bytes, same counts: what AVX-512 does
        changed[name]["sha256"] = "avx512-bytes"
    check = eh.compare(changed, HERE, _doc(avx512, RUN))
    assert check.differs == []
    assert set(check.bytes_checked) == ORCA_ONLY_CONFIGS
    assert set(check.counts_only) == SOCIAL_FORCE_CONFIGS
    assert "no fingerprint record for this platform" in check.note
    assert "X86_V4" in check.note and "square-sf-flat-continuous" in check.note
    # An ORCA-only configuration's bytes are still compared there ...
    changed["circle-orca-dict"]["sha256"] = "other"
    assert eh.compare(changed, HERE, _doc(avx512, RUN)).differs == [
        "circle-orca-dict: sha256 other != sha-circle-orca-dict"
    ]
    # ... and every configuration's counts.
    changed = copy.deepcopy(RUN)
    changed["multi-robot-learnable-sf"]["collision"] = 3
    (line,) = eh.compare(changed, HERE, _doc(avx512, RUN)).differs
    assert line.startswith("multi-robot-learnable-sf: counts") and "'collision': 3" in line


def test_compare_with_other_library_versions_checks_counts_only():
    older = {**HERE, "numpy": "2.2.6"}
    changed = copy.deepcopy(RUN)
    changed["circle-orca-peek"]["sha256"] = "other"
    check = eh.compare(changed, HERE, _doc(older, RUN))
    assert check.differs == [] and check.bytes_checked == []
    assert set(check.counts_only) == set(eh.CONFIGS)
    assert "numpy: '2.4.6' != '2.2.6'" in check.note


def test_compare_names_missing_configurations():
    partial = {k: v for k, v in RUN.items() if k != "multi-robot-orca"}
    assert eh.compare(partial, HERE, _doc(HERE, RUN)).differs == [
        "multi-robot-orca: in the file, not in this run"
    ]
    assert eh.compare(RUN, HERE, _doc(HERE, partial)).differs == [
        "multi-robot-orca: not in the file's record 0"
    ]


def test_read_document_refuses_the_old_flat_format(tmp_path):
    old = tmp_path / "old.json"
    old.write_text(json.dumps(RUN))
    with pytest.raises(ValueError, match="format 1, expected 2"):
        eh.read_document(old)
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"format": 2, "episodes": 6, "platforms": []}))
    with pytest.raises(ValueError, match="no platform record"):
        eh.read_document(empty)


def test_write_keeps_other_platforms_only_when_they_agree(tmp_path, result, document):
    here = eh.platform_info()
    other = {**here, "simd": {**here["simd"], "numpy_dispatch": ["X86_V3", "X86_V4"]}}
    path = tmp_path / "hashes.json"
    path.write_text(json.dumps(_doc(other, result) | {"episodes": document["episodes"]}))
    eh.write_document(path, result, document["episodes"], keep_others=True)
    written = eh.read_document(path)
    assert [r["platform"] for r in written["platforms"]] == [other, here]
    # Without the flag this platform's record is the only one.
    eh.write_document(path, result, document["episodes"], keep_others=False)
    assert [r["platform"] for r in eh.read_document(path)["platforms"]] == [here]
    # A record whose counts disagree is stale: refused, the file left as it was.
    stale = copy.deepcopy(result)
    stale["circle-orca-dict"]["steps"] += 1
    path.write_text(json.dumps(_doc(other, stale) | {"episodes": document["episodes"]}))
    before = path.read_text()
    with pytest.raises(ValueError, match="circle-orca-dict: counts"):
        eh.write_document(path, result, document["episodes"], keep_others=True)
    assert path.read_text() == before


def _simd_in_subprocess(disable: str | None, cwd: Path) -> dict:
    script = str(ROOT / "benchmarks" / "episode_hashes.py")
    code = (
        "import importlib.util, json, sys\n"
        f"spec = importlib.util.spec_from_file_location('eh', {script!r})\n"
        "m = importlib.util.module_from_spec(spec); sys.modules['eh'] = m\n"
        "spec.loader.exec_module(m); print(json.dumps(m.platform_info()['simd']))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    if disable is not None:
        env["NPY_DISABLE_CPU_FEATURES"] = disable
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=cwd,
        timeout=120, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_platform_info_follows_numpys_dispatch(tmp_path):
    """NPY_DISABLE_CPU_FEATURES takes NumPy's dispatch targets out: the record sees it."""
    here = eh.platform_info()
    assert here["machine"] and here["python"] == ".".join(map(str, sys.version_info[:3]))
    full = _simd_in_subprocess(None, tmp_path)
    none = _simd_in_subprocess(" ".join(full["numpy_dispatch"]), tmp_path)
    assert none["numpy_dispatch"] == [] and none["numpy_baseline"] == full["numpy_baseline"]
    assert none["highest"] == full["highest"]  # the CPU's features, not NumPy's choice
