"""Small helpers shared by the benchmark scripts: a Markdown table, printed and written, and
the bare RVO2 loop that several speed tables are measured against."""

from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

import pyrvo

from socnav_envs.files import atomic_write_text


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def machine_line() -> str:
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC"
    )


def write_report(path: Path, text: str) -> None:
    """Write atomically (temp file in the same folder, then rename)."""
    atomic_write_text(path, text)


def bare_pyrvo_s_per_step(num_humans: int, steps: int, clock) -> float:
    """Seconds per world-step (by ``clock``) of a bare RVO2 loop on ``num_humans`` + 1 agents
    (the visible robot) on a radius-4 m circle: set each preferred velocity, step, read each
    velocity — the floor the env's ORCA step is compared with."""
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(0.25)
    sim.set_agent_defaults(10.0, 10, 5.0, 5.0, 0.31, 1.0)
    n = num_humans + 1  # + the visible robot
    for i in range(n):
        a = 2 * math.pi * i / n
        sim.add_agent((4 * math.cos(a), 4 * math.sin(a)))
    t0 = clock()
    for _ in range(steps):
        for i in range(n):
            p = sim.get_agent_position(i)
            sim.set_agent_pref_velocity(i, (-p.x / 4, -p.y / 4))
        sim.do_step()
        for i in range(n):
            sim.get_agent_velocity(i)
    return (clock() - t0) / steps


def cold_and_warm_outputs(code: str, *args: str) -> tuple[str, str]:
    """The stdout of ``python -c code *args`` run twice in fresh processes sharing a new, empty
    ``NUMBA_CACHE_DIR``: *cold* (Numba compiles and writes the cache), then *warm* (it loads
    the cache the first run wrote)."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        run = [sys.executable, "-c", code, *args]
        cold = subprocess.run(run, env=env, check=True, capture_output=True, text=True).stdout
        warm = subprocess.run(run, env=env, check=True, capture_output=True, text=True).stdout
    return cold, warm
