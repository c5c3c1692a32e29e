"""The layers as contracts (pyproject.toml, [tool.importlinter]): a module imports only
its own layer or those below it, and no command imports another. import-linter reads
the real import graph of the package, in-function imports included."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import REPO

# lint-imports of the working folder, its cache off (it would write .import_linter_cache/)
LINT_IMPORTS = (
    "import sys; from importlinter.cli import lint_imports_command; "
    "sys.argv = ['lint-imports', '--no-cache']; lint_imports_command()"
)


def test_import_contracts_hold():
    pytest.importorskip("importlinter", reason="the dev extra's import-linter is not installed")
    # --no-cache: nothing written into the repository (.import_linter_cache/)
    run = subprocess.run(
        [sys.executable, "-c", LINT_IMPORTS], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "0 broken" in run.stdout


def test_a_broken_layer_is_caught(tmp_path):
    """The contract can fail: a copy of the package where the log layer imports the
    model layer breaks it."""
    pytest.importorskip("importlinter", reason="the dev extra's import-linter is not installed")
    import shutil

    pkg = tmp_path / "mhri_replay"
    shutil.copytree(
        REPO / "mhri_replay", pkg, ignore=shutil.ignore_patterns("*.mcap", "*.pt", "__pycache__")
    )
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    with open(pkg / "logs" / "chunks.py", "a") as f:
        f.write("\nfrom mhri_replay.model import network  # noqa: E402,F401\n")
    run = subprocess.run(
        [sys.executable, "-c", "import sys; sys.path.insert(0, '.');" + LINT_IMPORTS],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode != 0
    assert "mhri_replay.logs.chunks -> mhri_replay.model.network" in run.stdout


def import_graph(root) -> dict[str, set[str]]:
    """Module -> the modules of the tree it imports, anywhere in its file (in-function
    imports too): the package's modules by their dotted names, and the scripts of bench/
    and tests/ by their file names (they import each other by bare name)."""
    import ast

    mods: dict[str, object] = {}
    for f in (root / "mhri_replay").rglob("*.py"):
        parts = [p for p in f.relative_to(root).with_suffix("").parts if p != "__init__"]
        mods[".".join(parts)] = f
    for folder in ("bench", "tests"):
        for f in (root / folder).rglob("*.py"):
            mods.setdefault(f.stem, f)

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, f in mods.items():
        tree = ast.parse(f.read_text(encoding="utf-8"))
        package = mod if f.name == "__init__.py" else mod.rpartition(".")[0]
        deps: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, *([base] if base else [])])
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            deps |= {r for r in map(resolve, names) if r and r != mod}
        graph[mod] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(sorted(part))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle_in_the_whole_tree():
    """No cycle among the package's modules, the benchmarks and the tests' modules."""
    assert cycles(import_graph(REPO)) == []


def test_an_import_cycle_is_caught():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
