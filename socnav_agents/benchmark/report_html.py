"""``report.html``: the run on one self-contained page that opens from disk.

The page holds the tables of ``results.md`` (converted from it, so the two never differ), the
plots and each scenario's picture embedded as base64 PNGs, and one ``<video>`` per policy x
scenario linking the run's own ``videos/*.mp4`` by relative path. Inline CSS, no script, no
CDN, nothing fetched: it opens with a double click, with no server. Written atomically.
"""

from __future__ import annotations

import base64
import html
import io
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from socnav_envs.files import atomic_write_bytes, atomic_write_text

REPORT_FILE = "report.html"
#: Scenario pictures (the first frame of the scenario's first seed), in the output folder.
PICTURE_DIR = "scenarios"

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
  max-width: 1200px; padding: 0 1em; color: #222; background: #fff; }
h1 { border-bottom: 2px solid #346; padding-bottom: .2em; }
h2 { margin-top: 1.6em; color: #234; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: 13px; }
th, td { border: 1px solid #bbc; padding: 3px 7px; text-align: left; vertical-align: top; }
th { background: #e8edf4; }
tr:nth-child(even) td { background: #f6f8fb; }
code { background: #f0f2f5; padding: 0 3px; border-radius: 3px; }
blockquote { border-left: 4px solid #c93; margin: 1em 0; padding: .3em 1em; background: #fff7e6; }
.plots img { max-width: 100%; vertical-align: top; border: 1px solid #ddd; margin: .5em 0; }
.scenario { border: 1px solid #ccd; border-radius: 6px; padding: .6em 1em; margin: 1em 0; }
.media { display: flex; flex-wrap: wrap; gap: 12px; align-items: flex-start; }
figure { margin: 0; }
figure img.picture { width: 280px; height: 280px; border: 1px solid #999; }
video { width: 280px; height: 280px; background: #111; }
figcaption { font-size: 12px; max-width: 280px; }
.meta { font-size: 12px; color: #555; }
"""


def picture_path(out: Path, scenario: str) -> Path:
    """Where the picture of ``scenario`` is written in the output folder ``out``."""
    return out / PICTURE_DIR / f"{scenario}.png"


def png_bytes(frame: Any) -> bytes:
    """An RGB frame (H, W, 3) uint8 as PNG bytes (matplotlib's writer)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    buf = io.BytesIO()
    matplotlib.image.imsave(buf, frame, format="png")
    return buf.getvalue()


def write_pictures(out: Path, scenarios: Sequence[Any]) -> list[Path]:
    """Each scenario's picture: its env rendered (``rgb_array``) right after
    ``reset(seed=base_seed)``, the first frame of its first episode, as a PNG (atomic)."""
    paths = []
    for scen in scenarios:
        env = scen.make_env(render_mode="rgb_array")
        try:
            env.reset(seed=scen.base_seed)
            frame = env.render()
        finally:
            env.close()
        path = picture_path(out, scen.name)
        path.parent.mkdir(parents=True, exist_ok=True)
        paths.append(atomic_write_bytes(path, png_bytes(frame)))
    return paths


def _inline(text: str) -> str:
    """One line of markdown's inline syntax: code, bold, links; everything else escaped."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if len(part) >= 2 and part.startswith("`") and part.endswith("`"):
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        s = html.escape(part, quote=False)
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
        s = re.sub(
            r"\[([^\]]+)\]\(([^)\s]+)\)",
            lambda m: f'<a href="{html.escape(m.group(2))}">{m.group(1)}</a>',
            s,
        )
        out.append(s)
    return "".join(out)


def _cells(line: str) -> list[str]:
    body = line.strip()[1:-1] if line.strip().endswith("|") else line.strip()[1:]
    cells = re.split(r"(?<!\\)\|", body)
    return [c.strip().replace("\\|", "|") for c in cells]


def markdown_to_html(md: str) -> str:
    """The subset of markdown that ``results.md`` uses: ``#``/``##``/``###`` headings,
    pipe tables, ``*`` lists, ``>`` quotes, paragraphs and the inline code, bold and links."""
    lines = md.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        heading = re.match(r"^(#{1,3}) (.*)$", line)
        if heading:
            level = len(heading.group(1))
            out.append(f"<h{level}>{_inline(heading.group(2))}</h{level}>")
            i += 1
            continue
        if line.startswith("|"):
            block = []
            while i < len(lines) and lines[i].startswith("|"):
                block.append(lines[i])
                i += 1
            head, rows = _cells(block[0]), block[2:] if len(block) > 1 else []
            out.append("<table>")
            out.append("<tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head) + "</tr>")
            for row in rows:
                cells = "".join(f"<td>{_inline(c)}</td>" for c in _cells(row))
                out.append(f"<tr>{cells}</tr>")
            out.append("</table>")
            continue
        if line.startswith("* "):
            out.append("<ul>")
            while i < len(lines) and lines[i].startswith("* "):
                out.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            out.append("</ul>")
            continue
        if line.startswith(">"):
            quote = []
            while i < len(lines) and lines[i].startswith(">"):
                quote.append(lines[i].lstrip(">").strip())
                i += 1
            out.append(f"<blockquote>{_inline(' '.join(quote))}</blockquote>")
            continue
        para = []
        while i < len(lines) and lines[i].strip() and not re.match(r"^(#|\||\* |>)", lines[i]):
            para.append(lines[i].strip())
            i += 1
        out.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(out)


def _data_uri(path: Path) -> str | None:
    try:
        data = path.read_bytes()
    except OSError:
        return None
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _scenario_section(
    name: str, scen: dict, videos: Sequence[dict], labels: dict[str, str], pictures: Sequence[Path]
) -> list[str]:
    parts = [
        '<div class="scenario">',
        f"<h3>{html.escape(name)}</h3>",
        f'<p class="meta">{html.escape(scen.get("description", ""))} '
        f"(<code>{html.escape(scen.get('env_id', ''))}</code>, seeds "
        f"{html.escape(str(scen.get('seeds', '')))})</p>",
        '<div class="media">',
    ]
    uri = next((u for u in map(_data_uri, (d / f"{name}.png" for d in pictures)) if u), None)
    if uri:
        parts.append(
            f'<figure><img class="picture" alt="scenario {html.escape(name)}" src="{uri}">'
            f"<figcaption>the scenario: first frame of seed {scen.get('base_seed')}"
            "</figcaption></figure>"
        )
    for v in videos:
        cut = f", cut at step {v['cut_at_step']}" if v.get("cut_at_step") is not None else ""
        parts.append(
            f'<figure><video controls muted preload="metadata" '
            f'src="{html.escape(v["path"])}"></video>'
            f"<figcaption>{html.escape(labels.get(v['policy'], v['policy']))}: seed "
            f"{v['seed']} ({html.escape(v.get('why', ''))}{cut}) — "
            f'<a href="{html.escape(v["path"])}">mp4</a></figcaption></figure>'
        )
    if not uri and not videos:
        parts.append("<p>(no picture or video)</p>")
    parts += ["</div>", "</div>"]
    return parts


def render_report(
    payload: dict[str, Any],
    markdown: str,
    labels: dict[str, str],
    plots: Sequence[Path] = (),
    pictures: Sequence[Path] = (),
) -> str:
    """The page's HTML.

    Args:
        payload: the run's ``results.json`` content (scenarios, videos, run record).
        markdown: its ``results.md`` (the tables).
        labels: policy label -> the name shown (with the privileged mark).
        plots: PNG files to embed (missing ones are left out).
        pictures: folders holding the scenario pictures (``<scenario>.png``), searched in order.
    """
    run = payload.get("run") or {}
    title = "Benchmark results" + (" (partial)" if payload.get("partial") else "")
    body = [markdown_to_html(markdown)]
    images = [(p.name, _data_uri(p)) for p in plots]
    images = [(n, u) for n, u in images if u]
    if images:
        body.append('<h2>Plots</h2><div class="plots">')
        body += [f'<img alt="{html.escape(n)}" src="{u}">' for n, u in images]
        body.append("</div>")
    body.append("<h2>Scenarios and videos</h2>")
    body.append(
        "<p>Each scenario's first frame, then one episode per policy (the median-time success, "
        "else the first episode), replayed from its seed.</p>"
    )
    for name, scen in payload.get("scenarios", {}).items():
        vids = [v for v in payload.get("videos", []) if v.get("scenario") == name]
        body += _scenario_section(name, scen, vids, labels, pictures)
    meta = []
    if run.get("command"):
        meta.append(f"command: <code>{html.escape(str(run['command']))}</code>")
    if run.get("wall_time_s") is not None or run.get("episodes_wall_time_s") is not None:
        wall = run.get("wall_time_s", run.get("episodes_wall_time_s"))
        meta.append(f"wall time {wall} s, workers {run.get('workers')}")
    versions = run.get("versions") or {}
    if versions:
        listed = (f"{html.escape(k)} {html.escape(str(v))}" for k, v in versions.items())
        meta.append(", ".join(listed))
    body.append(
        '<p class="meta">Files of this run: <a href="results.json">results.json</a>, '
        '<a href="results.csv">results.csv</a>, <a href="episodes.csv">episodes.csv</a>, '
        '<a href="results.md">results.md</a>.'
        + ("<br>" + "<br>".join(meta) if meta else "")
        + "</p>"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def write_report(out: Path, page: str) -> Path:
    """``out/report.html`` holding ``page`` (:func:`render_report`'s HTML), written atomically."""
    return atomic_write_text(out / REPORT_FILE, page)
