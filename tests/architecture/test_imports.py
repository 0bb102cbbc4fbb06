"""The house: imports flow one way between simpact's packages, and no module imports itself round a circle.

The layers, lowest first (a package may import only from lower layers; packages of one layer are independent):
errors <- core (with _optional) <- actions <- sim <- {vlm, worlds} <- {offline, perception, lab, robot} <- planning
<- bench <- cli.
Function-level imports count as much as top-level ones: a lazy import is still an arrow.
"""

from __future__ import annotations

import ast
from pathlib import Path

import simpact

ROOT = Path(simpact.__file__).parent
LAYERS: dict[str, int] = {
    "errors": -1,
    "_optional": 0, "core": 0,
    "actions": 1,
    "sim": 2,
    "vlm": 3, "worlds": 3,
    "offline": 4, "perception": 4, "lab": 4, "robot": 4,
    "planning": 5,
    "bench": 6,
    "cli": 7, "__init__": 7, "__main__": 7,
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports() -> dict[str, set[str]]:
    """Module -> the simpact modules it imports (anywhere in the file), resolved to existing modules."""
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    out: dict[str, set[str]] = {}
    for mod, path in files.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for n in names:
                if n.startswith("simpact.") and n in files and n != mod:
                    deps.add(n)
        out[mod] = deps
    return out


def _package(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_every_package_has_a_layer():
    """A new top-level package must be placed in the house before it can be imported."""
    packages = {_package(m) for m in _imports()}
    assert packages <= set(LAYERS), f"place these in LAYERS: {sorted(packages - set(LAYERS))}"


def test_no_package_imports_a_package_of_its_own_or_a_higher_layer():
    """Every arrow between packages points down the house (cli -> ... -> core), never up or sideways."""
    bad = []
    for mod, deps in _imports().items():
        a = _package(mod)
        for dep in deps:
            b = _package(dep)
            if b != a and not LAYERS[b] < LAYERS[a]:
                bad.append(f"{mod} -> {dep} ({a}: layer {LAYERS[a]}, {b}: layer {LAYERS[b]})")
    assert not bad, "imports against the house's layers:\n" + "\n".join(sorted(bad))


def test_no_module_imports_itself_round_a_circle():
    """The module graph (function-level imports included, packages' __init__ re-exports excluded) is acyclic."""
    graph = {m: {d for d in deps if not _is_package(d)} for m, deps in _imports().items() if not _is_package(m)}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import circles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def _is_package(mod: str) -> bool:
    return (ROOT.parent / mod.replace(".", "/") / "__init__.py").exists()
