"""Execute the videos: one mp4 per policy x scenario, beside the episodes.

The top level (:mod:`socnav_agents.benchmark.bench`) calls :func:`render_videos` once the
episodes are analysed: it picks each cell's representative episode
(:func:`~socnav_agents.benchmark.stats.representative_seed`, the median-time success), renders
it again in a fresh env with ``render_mode="rgb_array"`` on local processes, and checks that the
rendered episode is the benchmarked one (same metrics). What it returns is the ``videos`` list
of ``results.json``; writing it is :mod:`socnav_agents.benchmark.outputs`' job.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from socnav_agents.benchmark.backends import run_local
from socnav_agents.benchmark.policy_specs import PolicySpec, build_policy
from socnav_agents.benchmark.runner import limit_torch_threads, metric_values, progress_bar
from socnav_agents.benchmark.schema import METRIC_KEYS
from socnav_agents.benchmark.stats import representative_seed
from socnav_agents.benchmark.suite import BenchmarkScenario

#: Videos stop after this many steps (100 s at 4 fps): a 68 m success fits, a timeout is cut.
VIDEO_MAX_STEPS = 400
#: The videos' folder inside the run's output folder.
VIDEO_DIR = "videos"


@dataclass(frozen=True)
class VideoTask:
    """Record one episode of ``policy`` in ``scenario`` with ``seed`` to ``path``."""

    policy: PolicySpec
    scenario: BenchmarkScenario
    seed: int
    path: str


def record_video(task: VideoTask) -> dict[str, Any]:
    """Render one episode to ``task.path`` (a fresh env with ``render_mode="rgb_array"``);
    returns the episode's metrics (to check that the video shows the benchmarked episode), or
    ``{"cut": True, "frames": n}`` for an episode cut at :data:`VIDEO_MAX_STEPS`."""
    from socnav_envs.rendering import record_episode

    limit_torch_threads()
    env = task.scenario.make_env(render_mode="rgb_array")
    try:
        policy = build_policy(task.policy, env, task.scenario.name)
        policy.reset()
        info = record_episode(
            env, task.path, policy=policy.act, seed=task.seed, max_steps=VIDEO_MAX_STEPS
        )
    finally:
        env.close()
    if "metrics" not in info:  # cut at VIDEO_MAX_STEPS
        return {"cut": True, "frames": info["frames"]}
    return {"cut": False, **metric_values(info["metrics"])}


def record_videos(
    tasks: Sequence[VideoTask], workers: int, progress: bool = True
) -> list[dict[str, Any]]:
    """Render ``tasks`` on local processes (also with the Ray backend: the files are local)."""
    if not tasks:
        return []
    with progress_bar(len(tasks), progress, "videos", "video") as bar:
        return run_local(
            record_video, list(tasks), min(workers, len(tasks)), lambda t, r: bar.update(1)
        )


def video_name(label: str, scenario: str) -> str:
    """``<label>__<scenario>.mp4``, the label's characters other than ``[A-Za-z0-9-_.]`` as
    ``_``."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
    return f"{safe}__{scenario}.mp4"


def plan_videos(
    out: Path,
    specs: Sequence[PolicySpec],
    scens: Sequence[BenchmarkScenario],
    records: Sequence[dict[str, Any]],
    skip: Collection[tuple[str, str]] = frozenset(),
) -> tuple[list[VideoTask], list[dict[str, Any]], list[dict[str, Any]]]:
    """``(tasks, entries, episodes)``: one video per cell with an episode (none for the cells
    in ``skip``, the failed ones), its ``results.json`` entry (path relative to ``out``) and
    the benchmarked episode it must replay."""
    tasks, entries, expected = [], [], []
    for scen in scens:
        for spec in specs:
            eps = [r for r in records if r["scenario"] == scen.name and r["policy"] == spec.label]
            if not eps or (scen.name, spec.label) in skip:
                continue
            seed, why = representative_seed(eps)
            expected.append(next(r for r in eps if r["seed"] == seed))
            path = out / VIDEO_DIR / video_name(spec.label, scen.name)
            tasks.append(VideoTask(spec, scen, seed, str(path)))
            entries.append(
                {
                    "policy": spec.label,
                    "scenario": scen.name,
                    "seed": seed,
                    "why": why,
                    "path": str(path.relative_to(out)),
                }
            )
    return tasks, entries, expected


def render_videos(
    out: Path,
    specs: Sequence[PolicySpec],
    scens: Sequence[BenchmarkScenario],
    records: Sequence[dict[str, Any]],
    workers: int,
    progress: bool,
    skip: Collection[tuple[str, str]] = frozenset(),
) -> list[dict[str, Any]]:
    """Plan and record the videos into ``out/videos/``; returns the ``videos`` entries, each
    with ``cut_at_step`` (``None``: the whole episode) and ``matches_episode`` (warns when the
    rendered episode differs from the benchmarked one: a policy that is not deterministic).
    Without imageio: a warning and no videos."""
    try:
        import imageio  # noqa: F401
    except ImportError:
        warnings.warn('no videos: imageio is missing (pip install "socnav[video]")', stacklevel=2)
        return []
    tasks, entries, expected = plan_videos(out, specs, scens, records, skip)
    if tasks:
        (out / VIDEO_DIR).mkdir(parents=True, exist_ok=True)
    shown = record_videos(tasks, workers, progress)
    for entry, got, want in zip(entries, shown, expected):
        entry["cut_at_step"] = got["frames"] - 1 if got["cut"] else None
        # the rendered env must replay the benchmarked episode exactly
        entry["matches_episode"] = got["cut"] or all(got[k] == want[k] for k in METRIC_KEYS)
        if not entry["matches_episode"]:
            warnings.warn(
                f"the video of {entry['policy']} @ {entry['scenario']} (seed {entry['seed']}) "
                "differs from the benchmarked episode: is the policy deterministic?",
                stacklevel=2,
            )
    return entries
