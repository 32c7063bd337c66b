"""Episode fingerprints: a SHA-256 over everything that seven env configurations emit.

    python benchmarks/episode_hashes.py                      # print the table
    python benchmarks/episode_hashes.py --check docs/benchmarks/episode_hashes.json
    python benchmarks/episode_hashes.py --write docs/benchmarks/episode_hashes.json
    python benchmarks/episode_hashes.py --write docs/benchmarks/episode_hashes.json \
        --keep-other-platforms

A refactor of the simulator or the envs that claims "episodes are bit-identical" checks it here:
each configuration runs ``--episodes`` seeded episodes and hashes every observation, reward,
flag and info (floats by their exact bytes), and for the ``peek`` configurations also each
step's lookahead of 8 random candidate actions. The actions head for the agent's goal at full
speed (so goals are reached, routes advance and context shifts fire), one in ten is a seeded
random action (so contacts and collisions happen too).

The file holds one record per platform: the library versions (Python, NumPy, pymunk, pyrvo,
Numba), the machine and the SIMD level NumPy dispatches to (:func:`platform_info`), with that
platform's fingerprints. The social-force configurations' bytes depend on the SIMD level
(NumPy's AVX-512 ``exp``/``arctan2``/``tanh`` kernels round differently from the scalar ones);
the ORCA-only ones do not (:func:`simd_dependent`). ``--check`` (:func:`compare`) compares
every configuration's counts (steps, outcomes) with every record, and its bytes with the record
of this platform; on a platform with no record it says so, and still compares the bytes of the
SIMD-independent configurations with a record of the same library versions. It exits 1 naming
every configuration that differs. ``--write`` replaces this platform's record; the others are
dropped (an episode change makes them stale) unless ``--keep-other-platforms``, which keeps
them only if they agree with this run wherever they can be compared.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import json
import os
import platform
import sys
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_envs import multi_robot_v0
from socnav_envs.files import atomic_write_text

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

#: name -> (env id or "multi_robot", keywords, whether to hash a peek of 8 actions each step)
CONFIGS: dict[str, tuple[str, dict, bool]] = {
    "circle-orca-dict": ("CircleCrossing-v0", {"num_humans": 5}, False),
    "circle-orca-peek": (
        "CircleCrossing-v0",
        {"num_humans": 10, "robot_visible": False, "time_limit_per_goal_s": 9.0},
        True,
    ),
    "square-sf-flat-continuous": (
        "SquareCrossing-v0",
        {
            "num_humans": (5, 10),
            "human_policy": "social_force",
            "observation": "flat",
            "action_type": "continuous",
            "obstacles": (((1.0, 0.5), (3.0, 0.5), (3.0, 0.8), (1.0, 0.8)),),
        },
        False,
    ),
    "long-mixed-unicycle-shift": (
        "LongMultiGoal-v0",
        {
            "num_humans": 8,
            "human_policy": {"orca": 0.5, "social_force": 0.3, "linear": 0.2},
            "world": {"kinematics": "unicycle"},
            "progress_reward": 0.1,
            "route": "circle",
            "context_shift": ({"from_goal": 1, "human_policy": "social_force"},),
        },
        True,
    ),
    "multi-robot-orca": (
        "multi_robot",
        {"num_robots": 3, "num_humans": 3, "time_limit_per_goal_s": 5.0},
        False,
    ),
    "multi-robot-learnable-sf": (
        "multi_robot",
        {"num_robots": 2, "num_humans": 4, "learnable_humans": 2, "human_policy": "social_force"},
        False,
    ),
    # Groups of social-force humans (coherence, repulsion, gaze terms; np.tanh softens the
    # coherence): NumPy's AVX2 tanh rounds differently from its baseline one.
    "group-crossing-sf": ("GroupCrossing-v0", {"human_policy": "social_force"}, False),
}


class _Hasher:
    def __init__(self) -> None:
        self.h = hashlib.sha256()
        self.outcomes = {"success": 0, "collision": 0, "timeout": 0, "goals": 0}

    def tally(self, info: dict) -> None:
        """Count an ended agent's outcome (so the table shows what the episodes exercised)."""
        metrics = info.get("metrics")
        if metrics is not None:
            for key in ("success", "collision", "timeout"):
                self.outcomes[key] += bool(metrics[key])
            self.outcomes["goals"] += metrics["goals_reached"]

    def add(self, value) -> None:
        if isinstance(value, dict):
            for k in sorted(value, key=str):
                self.h.update(repr(k).encode())
                self.add(value[k])
        elif isinstance(value, (list, tuple)):
            self.h.update(b"[")
            for v in value:
                self.add(v)
            self.h.update(b"]")
        elif isinstance(value, np.ndarray):
            self.h.update(str(value.dtype).encode() + repr(value.shape).encode())
            self.h.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, (float, np.floating)):
            self.h.update(float(value).hex().encode())
        else:
            self.h.update(repr(value).encode())


RANDOM_ACTION_P = 0.1


def _towards_goal(space: gym.Space, robot_row: np.ndarray, peek=None):
    """Full speed towards the goal: the (vx, vy) Box action, the holonomic Discrete(80) action
    nearest the goal's bearing, or (unicycle, via ``peek``) the action ending nearest it."""
    px, py, _, _, _, gx, gy, v_pref, _ = (float(v) for v in robot_row)
    bearing = np.arctan2(gy - py, gx - px)
    if isinstance(space, gym.spaces.Box):
        return np.array([np.cos(bearing), np.sin(bearing)], dtype=np.float32) * v_pref
    if space.n == 80:
        return 4 * 16 + int(round(bearing / (2 * np.pi / 16))) % 16
    nxt = peek(np.arange(space.n))[0]
    rows = nxt["robot"] if isinstance(nxt, dict) else nxt[:, :9]
    return int(np.argmin(np.hypot(rows[:, 0] - gx, rows[:, 1] - gy)))


def _robot_row(obs) -> np.ndarray:
    return obs["robot"] if isinstance(obs, dict) else obs[:9]


def _single(env_id: str, kwargs: dict, peek: bool, episodes: int, hasher: _Hasher) -> int:
    env = gym.make(env_id, **kwargs)
    base = env.unwrapped
    steps = 0
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        env.action_space.seed(seed)
        rng = np.random.default_rng(seed)
        hasher.add((obs, info))
        done = False
        while not done:
            if peek:
                batch = [env.action_space.sample() for _ in range(8)]
                hasher.add(base.peek(np.array(batch)))
            if rng.random() < RANDOM_ACTION_P:
                action = env.action_space.sample()
            else:
                action = _towards_goal(env.action_space, _robot_row(obs), base.peek)
            obs, reward, terminated, truncated, info = env.step(action)
            hasher.add((obs, reward, terminated, truncated, info))
            hasher.tally(info)
            done = terminated or truncated
            steps += 1
    env.close()
    return steps


def _multi(kwargs: dict, episodes: int, hasher: _Hasher) -> int:
    env = multi_robot_v0.parallel_env(**kwargs)
    steps = 0
    for seed in range(episodes):
        obs, infos = env.reset(seed=seed)
        for k, agent in enumerate(env.possible_agents):
            env.action_space(agent).seed(seed * 100 + k)
        rng = np.random.default_rng(seed)
        hasher.add((obs, infos, env.state()))
        while env.agents:
            actions = {
                a: env.action_space(a).sample()
                if rng.random() < RANDOM_ACTION_P
                else _towards_goal(env.action_space(a), _robot_row(obs[a]))
                for a in env.agents
            }
            out = env.step(actions)
            obs = out[0]
            for info in out[4].values():
                hasher.tally(info)
            hasher.add((out, env.state()))
            steps += 1
    env.close()
    return steps


def fingerprints(episodes: int) -> dict[str, dict]:
    """``{config: {"sha256", "episodes", "steps", "success", "collision", "timeout",
    "goals"}}`` for every configuration (outcomes counted per ended agent)."""
    result = {}
    for name, (env_id, kwargs, peek) in CONFIGS.items():
        hasher = _Hasher()
        if env_id == "multi_robot":
            steps = _multi(kwargs, episodes, hasher)
        else:
            steps = _single(env_id, kwargs, peek, episodes, hasher)
        result[name] = {
            "sha256": hasher.h.hexdigest(),
            "episodes": episodes,
            "steps": steps,
            **hasher.outcomes,
        }
    return result


#: The file format: ``{"format": 2, "episodes": E, "platforms": [{"platform": {...},
#: "fingerprints": {config: {...}}}, ...]}``.
FORMAT = 2
#: The outcome counts of a configuration, compared on every platform.
COUNT_KEYS = ("episodes", "steps", "success", "collision", "timeout", "goals")
#: The libraries whose versions a platform record holds (their code computes every episode).
LIBRARIES = ("numpy", "pymunk", "pyrvo", "numba")
#: SIMD levels, highest first, for the platform's readable ``simd.highest`` entry (x86, Arm).
SIMD_LEVELS = (
    "AVX512_SPR", "AVX512_ICL", "AVX512_SKX", "AVX512F", "AVX2", "AVX", "SSE42", "SSE41",
    "SSE3", "SSE2", "SVE", "ASIMD", "NEON",
)  # fmt: skip


def simd_dependent(name: str) -> bool:
    """Whether configuration ``name``'s bytes depend on the CPU's SIMD level: those with
    social-force humans (anywhere in their keywords: crowd, mixture or context shift) call
    NumPy's float64 ``exp`` and ``arctan2`` (AVX-512 kernels that round differently from the
    baseline ones) and, with groups, ``tanh`` (its AVX2 kernel already differs). The ORCA-only
    configurations' floats come from RVO2 or the numba kernel (compiled without fastmath) and
    from arithmetic that is correctly rounded at every SIMD width.

    Raises:
        KeyError: ``name`` is not one of :data:`CONFIGS`.
    """
    _, kwargs, _ = CONFIGS[name]
    return "social_force" in repr(kwargs)


def _numpy_simd() -> dict:
    """NumPy's SIMD state: its compiled baseline, the dispatch targets it found on this CPU
    (what its kernels run; ``NPY_DISABLE_CPU_FEATURES`` takes targets out) and the highest
    CPU feature of :data:`SIMD_LEVELS` present."""
    try:
        from numpy._core import _multiarray_umath as umath  # NumPy >= 2
    except ImportError:  # pragma: no cover - NumPy 1.x
        from numpy.core import _multiarray_umath as umath
    features = umath.__cpu_features__
    return {
        "highest": next((level for level in SIMD_LEVELS if features.get(level)), "none"),
        "numpy_baseline": list(umath.__cpu_baseline__),
        "numpy_dispatch": [t for t in umath.__cpu_dispatch__ if features.get(t)],
    }


def platform_info() -> dict:
    """This process's platform: ``python``, the versions of :data:`LIBRARIES`, ``machine``
    and ``simd`` (:func:`_numpy_simd`). Every entry must equal a record's for the bytes of a
    SIMD-dependent configuration to be compared with it; ``simd`` aside, for the others."""
    info = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            info[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            info[name] = "not installed"
    info["machine"] = platform.machine()
    info["simd"] = _numpy_simd()
    return info


def _platform_differences(a: dict, b: dict, *, ignore_simd: bool = False) -> list[str]:
    """``"key: a_value != b_value"`` for each platform entry in which ``a`` and ``b`` differ."""
    keys = sorted(set(a) | set(b))
    return [
        f"{k}: {a.get(k)!r} != {b.get(k)!r}"
        for k in keys
        if a.get(k) != b.get(k) and not (ignore_simd and k == "simd")
    ]


@dataclass
class Comparison:
    """What :func:`compare` compared and found.

    Attributes:
        differs: one line per configuration whose counts or bytes differ, or that is missing.
        bytes_checked: configurations whose bytes were compared (and are equal unless named in
            ``differs``).
        counts_only: configurations whose counts alone could be compared on this platform.
        note: why some bytes were not compared (no record for this platform, with the
            differences from the closest record), or None when every byte was.
    """

    differs: list[str] = field(default_factory=list)
    bytes_checked: list[str] = field(default_factory=list)
    counts_only: list[str] = field(default_factory=list)
    note: str | None = None


def read_document(path: Path) -> dict:
    """The fingerprint file at ``path``, validated.

    Raises:
        ValueError: the file is not this format (the format-1 file, one flat table with no
            platform, must be rewritten with ``--write``) or has no platform record.
    """
    document = json.loads(Path(path).read_text())
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        found = document.get("format", 1) if isinstance(document, dict) else type(document)
        raise ValueError(
            f"{path}: fingerprint file format {found!r}, expected {FORMAT} (one record per "
            "platform); rewrite it with --write"
        )
    if not document.get("platforms"):
        raise ValueError(f"{path}: no platform record in 'platforms'")
    return document


def compare(result: dict[str, dict], here: dict, document: dict) -> Comparison:
    """Compare this run's ``result`` (:func:`fingerprints`) on platform ``here``
    (:func:`platform_info`) with a fingerprint ``document`` (:func:`read_document`).

    Counts (:data:`COUNT_KEYS`) are compared with every record. Bytes: every configuration's
    with the record whose platform equals ``here``; without one, only the SIMD-independent
    configurations' (:func:`simd_dependent`), with a record equal to ``here`` but for
    ``simd``, and ``note`` says which bytes went unchecked and why.
    """
    out = Comparison()
    records = document["platforms"]
    names = sorted(set(result) | {n for r in records for n in r["fingerprints"]})
    exact = next((r for r in records if r["platform"] == here), None)
    same_libraries = next(
        (r for r in records if not _platform_differences(r["platform"], here, ignore_simd=True)),
        None,
    )
    for name in names:
        mine = result.get(name)
        if mine is None:
            out.differs.append(f"{name}: in the file, not in this run")
            continue
        for k, record in enumerate(records):
            theirs = record["fingerprints"].get(name)
            if theirs is None:
                out.differs.append(f"{name}: not in the file's record {k}")
                continue
            counts = {c: mine[c] for c in COUNT_KEYS}
            expected = {c: theirs.get(c) for c in COUNT_KEYS}
            if counts != expected:
                out.differs.append(f"{name}: counts {counts} != record {k}'s {expected}")
        reference = exact or (same_libraries if not simd_dependent(name) else None)
        if reference is None:
            out.counts_only.append(name)
            continue
        out.bytes_checked.append(name)
        theirs = reference["fingerprints"].get(name)
        if theirs is not None and theirs["sha256"] != mine["sha256"]:
            out.differs.append(f"{name}: sha256 {mine['sha256']} != {theirs['sha256']}")
    if exact is None:
        closest = min(records, key=lambda r: len(_platform_differences(r["platform"], here)))
        why = "; ".join(_platform_differences(here, closest["platform"]))
        out.note = (
            f"no fingerprint record for this platform (here vs the closest record: {why}): "
            f"bytes not compared for {', '.join(out.counts_only) or 'none'} (counts only); "
            f"bytes compared for {', '.join(out.bytes_checked) or 'none'}"
        )
    return out


def write_document(path: Path, result: dict[str, dict], episodes: int, keep_others: bool) -> None:
    """Write this platform's record of ``result`` to ``path`` (atomically).

    With ``keep_others`` the file's records of other platforms stay, if they agree with
    ``result`` wherever they can be compared (counts; SIMD-independent bytes where the
    library versions are equal); without it, this platform's record is the only one.

    Raises:
        ValueError: a record to keep disagrees with this run (the episodes changed: rewrite
            without ``keep_others``), or was made with another episode count.
    """
    here = platform_info()
    others = []
    if keep_others and Path(path).exists():
        document = read_document(path)
        if document["episodes"] != episodes:
            raise ValueError(
                f"{path} holds {document['episodes']} episodes per configuration, this run "
                f"{episodes}: its records cannot be kept"
            )
        for record in document["platforms"]:
            if record["platform"] == here:
                continue
            check = compare(result, here, {"platforms": [record]})
            if check.differs:
                raise ValueError(
                    f"{path}: the record of platform {record['platform']} disagrees with this "
                    f"run ({'; '.join(check.differs)}): the episodes changed, so every "
                    "platform's record is stale; rewrite without --keep-other-platforms"
                )
            others.append(record)
    document = {
        "format": FORMAT,
        "episodes": episodes,
        "platforms": [*others, {"platform": here, "fingerprints": result}],
    }
    atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6, help="episodes per configuration")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", type=Path, help="write this platform's record to this file")
    group.add_argument("--check", type=Path, help="compare with this file (exit 1 if not)")
    parser.add_argument(
        "--keep-other-platforms",
        action="store_true",
        help="with --write: keep the other platforms' records (if they agree with this run)",
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} must be >= 1")
    if args.keep_other_platforms and not args.write:
        parser.error("--keep-other-platforms goes with --write")
    here = platform_info()
    result = fingerprints(args.episodes)
    print(f"platform: {json.dumps(here)}")
    print(
        "| configuration | episodes | steps | success | collision | timeout | goals | sha256 |"
        " SIMD-dependent |\n|---|---:|---:|---:|---:|---:|---:|---|---|"
    )
    for name, r in result.items():
        print(
            f"| {name} | {r['episodes']} | {r['steps']} | {r['success']} | {r['collision']} | "
            f"{r['timeout']} | {r['goals']} | `{r['sha256'][:16]}` | "
            f"{'yes' if simd_dependent(name) else 'no'} |"
        )
    if args.write:
        try:
            write_document(args.write, result, args.episodes, args.keep_other_platforms)
        except ValueError as error:
            print(f"not written: {error}", file=sys.stderr)
            return 1
        print(f"wrote {args.write}")
    if args.check:
        try:
            document = read_document(args.check)
        except ValueError as error:
            print(f"cannot check: {error}", file=sys.stderr)
            return 2
        if document["episodes"] != args.episodes:
            parser.error(f"--episodes={args.episodes}, the file has {document['episodes']}")
        check = compare(result, here, document)
        for line in check.differs:
            print(f"DIFFERS: {line}", file=sys.stderr)
        if check.note:
            print(f"NOTE: {check.note}", file=sys.stderr)
        if check.differs:
            return 1
        print(
            f"all {len(result)} configurations agree with {args.check}: counts of all, "
            f"bytes of {len(check.bytes_checked)}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
