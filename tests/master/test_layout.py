"""The layout of ``master/`` that CONTRIBUTING.md states: no two modules import each other, directly or round a
circle (imports inside functions included), nor do two subpackages; nothing imports the CLI; no module is over
600 lines."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MASTER = ROOT / "master"


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module(p) for p in MASTER.rglob("*.py")}


def _imports(path: Path) -> set[str]:
    """The master modules that ``path`` imports anywhere in its text (functions and TYPE_CHECKING included)."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")
            if node.level:
                base = base[:len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            submodules = {f"{stem}.{a.name}" for a in node.names} & MODULES
            found |= submodules
            if len(submodules) < len(node.names):  # names defined in the module or package itself
                found.add(stem)
    return {m for m in found if m in MODULES and m != name and m != "master"}


GRAPH = {_module(p): _imports(p) for p in MASTER.rglob("*.py")}


def _room(module: str) -> str:
    """A subpackage's modules are one room (``master.studies``); each module of the core is a room of its own."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 2 or (MASTER / parts[-1]).is_dir() else module


ROOMS: dict[str, set[str]] = {}
for _m, _ns in GRAPH.items():
    ROOMS.setdefault(_room(_m), set()).update(_room(n) for n in _ns if _room(n) != _room(_m))


def test_the_graph_is_read_from_the_code():
    assert "master.studies.tune_fronts" in GRAPH["master.studies.tune_report"]
    assert "master.fmi" in GRAPH["master.fmi3"]
    assert "master.cosim" in GRAPH["master.studies.engine"]


def _circle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle of ``graph`` (node -> the nodes it imports) as its path, or None."""
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return path[path.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_circle_finder_finds_a_circle():
    assert _circle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _circle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_two_modules_import_each_other_round_a_circle():
    assert _circle(GRAPH) is None


def test_no_circle_between_the_subpackages_and_the_core_modules():
    assert _circle(ROOMS) is None
    assert not {r for r, ns in ROOMS.items() if "master.cli" in ns}, "nothing imports the CLI"


def test_no_module_over_600_lines():
    long = {_module(p): n for p in MASTER.rglob("*.py") if (n := len(p.read_text().splitlines())) > 600}
    assert not long
