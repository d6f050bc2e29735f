"""The package's floors, read from the source (AST): imports run one way and never in a circle.

- The extension (everything under ``torchrl_raps/`` but ``torchrl_raps/training/``) never imports
  the harness ``torchrl_raps.training``, at module level or inside a function.
- The module graph (module -> the modules it imports, of this package) has no cycle.
- The floors inside the extension: the contract imports nothing of the package; primitives no
  transforms, envs, modules or objectives; the suite adapters no primitives or transforms; modules
  no envs or transforms; objectives no transforms, envs or primitives.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "torchrl_raps"
HARNESS = f"{PACKAGE}.training"

#: module (or package prefix) -> the packages it must not import.
FLOORS = {
    f"{PACKAGE}.contract": (PACKAGE,),
    f"{PACKAGE}.primitives": (
        f"{PACKAGE}.transforms",
        f"{PACKAGE}.envs",
        f"{PACKAGE}.modules",
        f"{PACKAGE}.objectives",
    ),
    # a suite adapter knows nothing of primitives, nor of the assembly that joins it to them
    **{
        f"{PACKAGE}.envs.{adapter}": (
            f"{PACKAGE}.primitives",
            f"{PACKAGE}.transforms",
            f"{PACKAGE}.envs.make",
            f"{PACKAGE}.envs.stack",
        )
        for adapter in (
            "metaworld",
            "metaworld_fast",
            "robosuite",
            "robosuite_sim",
            "kitchen",
            "toy",
        )
    },
    f"{PACKAGE}.modules": (f"{PACKAGE}.envs", f"{PACKAGE}.transforms"),
    f"{PACKAGE}.objectives": (f"{PACKAGE}.transforms", f"{PACKAGE}.envs", f"{PACKAGE}.primitives"),
}


# ---------------------------------------------------------------------- the checker
def module_name(path: Path, root: Path = ROOT) -> str:
    """``torchrl_raps/envs/make.py`` -> ``torchrl_raps.envs.make`` (a package: its ``__init__``)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(source: str, module: str, is_package: bool, known: set[str]) -> dict[str, int]:
    """The package's modules ``source`` imports anywhere (functions included), with a line each.

    ``from a.b import c`` names the module ``a.b.c`` when there is one, else ``a.b`` (the module,
    or the package's ``__init__``); relative imports are resolved against ``module``.
    """
    found: dict[str, int] = {}
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                child = f"{base}.{alias.name}"
                targets.append(child if child in known else base)
        for target in targets:
            if target == PACKAGE or target.startswith(PACKAGE + "."):
                while target not in known and "." in target:
                    target = target.rpartition(".")[0]
                if target != module:
                    found.setdefault(target, node.lineno)
    return found


def import_graph(root: Path = ROOT) -> dict[str, dict[str, int]]:
    """``module -> {imported module: line}`` over every ``.py`` under ``root/torchrl_raps``."""
    files = sorted((root / PACKAGE).rglob("*.py"))
    known = {module_name(f, root) for f in files}
    return {
        module_name(f, root): imports_of(
            f.read_text(), module_name(f, root), f.name == "__init__.py", known
        )
        for f in files
    }


def find_cycle(graph: dict[str, dict[str, int]] | dict[str, list[str]]) -> list[str] | None:
    """One cycle of the graph as ``[a, b, ..., a]``, or ``None`` (a depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def floor_violations(graph: dict[str, dict[str, int]]) -> list[str]:
    """``"a imports b (line n)"`` for each import that runs up a floor."""
    broken = []
    for module, imported in sorted(graph.items()):
        forbidden = [
            banned
            for floor, banned_list in FLOORS.items()
            if _within(module, floor)
            for banned in banned_list
        ]
        if not _within(module, HARNESS):
            forbidden.append(HARNESS)
        for target, line in sorted(imported.items()):
            if any(_within(target, banned) for banned in forbidden):
                broken.append(f"{module} imports {target} (line {line})")
    return broken


# ---------------------------------------------------------------------- the checker on toy graphs
def test_the_cycle_finder_reports_the_circle_and_passes_a_tree():
    circle = {"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}
    assert find_cycle(circle) == ["a", "b", "c", "a"]
    assert find_cycle({"a": ["b", "c"], "b": ["c"], "c": []}) is None
    assert find_cycle({"a": ["a"]}) == ["a", "a"]


def test_the_import_reader_resolves_relative_and_from_imports_and_sees_into_functions(tmp_path):
    files = {
        "__init__.py": "from torchrl_raps.envs import make_env\n",
        "envs/__init__.py": "from .make import make_env\n",
        "envs/make.py": "def f():\n    from ..training import workers\n",
        "training/__init__.py": "",
        "training/workers.py": "import torchrl_raps.envs.make\n",
    }
    for name, text in files.items():
        (tmp_path / PACKAGE / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / PACKAGE / name).write_text(text)
    graph = import_graph(tmp_path)
    assert graph[PACKAGE] == {f"{PACKAGE}.envs": 1}
    assert graph[f"{PACKAGE}.envs"] == {f"{PACKAGE}.envs.make": 1}
    assert graph[f"{PACKAGE}.envs.make"] == {f"{PACKAGE}.training.workers": 2}
    assert find_cycle(graph) == [
        f"{PACKAGE}.envs.make",
        f"{PACKAGE}.training.workers",
        f"{PACKAGE}.envs.make",
    ]
    assert floor_violations(graph) == [
        f"{PACKAGE}.envs.make imports {PACKAGE}.training.workers (line 2)"
    ]


# ---------------------------------------------------------------------- the package itself
GRAPH = import_graph()


def test_the_graph_covers_the_package():
    assert {f"{PACKAGE}.contract", f"{PACKAGE}.envs.make", f"{HARNESS}.workers"} <= set(GRAPH)
    assert f"{PACKAGE}.contract" in GRAPH[f"{PACKAGE}.envs.make"]


def test_the_extension_never_imports_the_harness():
    offending = [
        f"{module} imports {target} (line {line})"
        for module, imported in sorted(GRAPH.items())
        if not _within(module, HARNESS)
        for target, line in imported.items()
        if _within(target, HARNESS)
    ]
    assert not offending, "the extension must not import torchrl_raps.training:\n" + "\n".join(
        offending
    )


def test_the_package_has_no_import_cycle():
    cycle = find_cycle(GRAPH)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("floor", sorted(FLOORS))
def test_each_floor_imports_nothing_above_it(floor):
    broken = [v for v in floor_violations(GRAPH) if _within(v.split()[0], floor)]
    assert not broken, "\n".join(broken)
