"""The shape of the package: no import cycles among calib's modules, no swallowed exceptions."""

from __future__ import annotations

import ast
from pathlib import Path

import calib

ROOT = Path(calib.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = ["calib", *path.relative_to(ROOT).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the calib modules it imports (at any level of the file, functions included).

    ``from pkg import mod`` depends on the module ``pkg.mod``; a module's own parent packages,
    which Python imports before it, are not dependencies.
    """
    mods = _modules()

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    head = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(head + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            for target in targets:
                dep = resolve(target) if target.startswith("calib") else None
                if dep and dep != name and not name.startswith(dep + "."):
                    deps.add(dep)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles_among_calib_modules():
    graph = import_graph()
    assert len(graph) > 50
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_layers_keep_their_direction():
    graph = import_graph()
    below = {m for m in graph if m.startswith(("calib.plant", "calib.control", "calib.optim"))}
    upper = ("calib.dataset", "calib.embed", "calib.calibrate", "calib.validate", "calib.report", "calib.pipeline")
    assert not [(m, d) for m in below for d in graph[m] if d.startswith(upper)]
    # The report renders stored results: it never reaches the optimisers, the plant or the model's code.
    report = {m for m in graph if m.startswith("calib.report")}
    assert not [(m, d) for m in report for d in graph[m]
                if d.startswith(("calib.optim", "calib.plant", "calib.embed.autoencoder", "calib.embed.fit"))]


def test_no_swallowed_exceptions():
    """``except Exception: pass`` hides failures; a failure is data or an error, never nothing."""
    found = []
    for name, path in _modules().items():
        if name == "calib.plant.session":
            continue  # issue 15 rewrites the FMU session (its three are listed there)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ExceptHandler) and all(isinstance(s, ast.Pass) for s in node.body):
                broad = node.type is None or (isinstance(node.type, ast.Name) and node.type.id in ("Exception", "BaseException"))
                if broad:
                    found.append(f"{name}:{node.lineno}")
    assert found == []
