"""The packages' import structure, read from the source with ``ast`` (nothing is imported).

An edge ``a -> b`` is an ``import`` of ``b`` anywhere in ``a``: at module level or inside a
function (a lazy import is still a dependency); imports under ``if TYPE_CHECKING:`` are
annotations only and do not count. ``from pkg import name`` counts ``pkg.name`` when that is a
module, else ``pkg``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("socnav_envs", "socnav_agents")

#: The benchmark package's layers, bottom first (docs/benchmark.md, "Layout"): a module imports
#: only modules of lower layers, so the walk from ``run_benchmark`` (in ``bench``) only goes
#: down and never returns to a module it left.
BENCHMARK_LAYERS = (
    ("schema", "interrupts"),  # the record schema (from EpisodeMetrics); signal handling
    ("suite", "policy_specs", "stats", "journal", "backends"),  # plan, analyse, journal, pools
    ("runner",),  # execute: episodes
    ("videos", "report", "report_html"),  # execute: videos; write: tables, plots, the page
    ("outputs",),  # write: results.json and the output folder; read an earlier run back
    ("bench",),  # the top: plan -> execute -> journal -> analyse -> write
    ("cli", "__init__"),  # entry points: the command line, the package's public names
    ("__main__",),  # python -m socnav_agents.benchmark (the command line)
)


def _modules(packages=PACKAGES) -> dict[str, tuple[Path, bool]]:
    """Dotted name -> (file, is a package ``__init__``)."""
    out = {}
    for pkg in packages:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            out[".".join(parts[:-1] if is_pkg else parts)] = (f, is_pkg)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST):
    """Every Import/ImportFrom node, skipping ``if TYPE_CHECKING:`` bodies."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def import_graph(packages=PACKAGES) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` it imports."""
    mods = _modules(packages)

    def owner(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, (path, is_pkg) in mods.items():
        package = name if is_pkg else name.rpartition(".")[0]
        deps = set()
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                deps.update(owner(a.name) for a in node.names)
                continue
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            for alias in node.names:
                full = f"{source}.{alias.name}"
                deps.add(full if full in mods else owner(source))
        deps.discard(None)
        deps.discard(name)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_the_cycle_finder_finds_a_hand_built_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e2"}, "e2": set()}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_graph_reads_lazy_imports_and_skips_type_checking():
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import socnav_envs.core.world\n"
        "def f():\n    from socnav_envs.core import metrics\n"
    )
    names = [getattr(n, "module", None) or n.names[0].name for n in _imports(tree)]
    assert sorted(names) == ["socnav_envs.core", "typing"]
    graph = import_graph()
    # socsarl's policy composes the checkpoint format (a lazy SARL import, a top-level one)
    assert {"socnav_agents.socsarl.checkpoint", "socnav_agents.sarl.pretrained"} <= graph[
        "socnav_agents.socsarl.social_policy"
    ]


def test_no_import_cycle_in_either_package():
    found = cycles(import_graph())
    assert found == [], f"import cycles (each a set of modules importing each other): {found}"


def test_the_socsarl_checkpoint_is_a_format_layer():
    deps = import_graph()["socnav_agents.socsarl.checkpoint"]
    assert not {d for d in deps if d.startswith("socnav_agents.socsarl")}, deps


def test_benchmark_is_layered_as_documented():
    graph = import_graph()
    prefix = "socnav_agents.benchmark"
    layer = {}
    for i, names in enumerate(BENCHMARK_LAYERS):
        for name in names:
            layer[prefix if name == "__init__" else f"{prefix}.{name}"] = i
    modules = {m for m in graph if m == prefix or m.startswith(prefix + ".")}
    assert modules == set(layer), f"modules not in a layer: {sorted(modules - set(layer))}"
    upward = [
        (m, d)
        for m in sorted(modules)
        for d in sorted(graph[m])
        if d in layer and layer[d] >= layer[m]
    ]
    assert upward == [], f"imports that do not go down a layer: {upward}"
    # the record schema is a leaf: derived from EpisodeMetrics, nothing else of the benchmark
    assert {d for d in graph[f"{prefix}.schema"] if d.startswith("socnav")} == {
        "socnav_envs.core.metrics"
    }


def test_the_walk_from_run_benchmark_never_returns():
    """Every path of imports from ``bench`` visits each module once and ends at a leaf: the
    modules below ``bench`` form a DAG that never leads back up to ``bench`` or ``outputs``."""
    graph = import_graph()
    prefix = "socnav_agents.benchmark"
    below = set()
    todo = [f"{prefix}.bench"]
    while todo:
        for dep in graph[todo.pop()]:
            if dep.startswith(prefix) and dep not in below:
                below.add(dep)
                todo.append(dep)
    assert f"{prefix}.bench" not in below
    # the videos are executed beside the episodes and called by the top, not by the writer
    assert f"{prefix}.runner" not in graph[f"{prefix}.outputs"]
    assert f"{prefix}.videos" not in graph[f"{prefix}.outputs"]
    assert f"{prefix}.videos" in graph[f"{prefix}.bench"]
