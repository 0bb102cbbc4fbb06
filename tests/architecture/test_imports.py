"""The house: imports flow one way between simpact's packages, and no module imports itself round a circle.

The layers, lowest first (a package may import only from lower layers; packages of one layer are independent):
errors (and _version) <- core (with _optional) <- actions <- sim <- {vlm, worlds} <- {offline, perception, lab, robot}
<- planning <- bench <- cli.
Function-level imports count as much as top-level ones: a lazy import is still an arrow.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import simpact

ROOT = Path(simpact.__file__).parent
LAYERS: dict[str, int] = {
    "errors": -1,
    "_version": -1,
    "_optional": 0,
    "core": 0,
    "actions": 1,
    "sim": 2,
    "vlm": 3,
    "worlds": 3,
    "offline": 4,
    "perception": 4,
    "lab": 4,
    "robot": 4,
    "planning": 5,
    "bench": 6,
    "cli": 7,
    "__init__": 7,
    "__main__": 7,
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def arrows(source: str, mod: str, modules: set[str]) -> set[str]:
    """The simpact modules that the module ``mod`` with this ``source`` imports, anywhere in the file:
    ``from simpact.a import b`` names simpact.a (and simpact.a.b if it is a module), ``from simpact import x``
    names simpact.x if it is a module and the package root otherwise, ``import simpact`` the package root."""
    deps: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "simpact":
                names = [f"simpact.{a.name}" if f"simpact.{a.name}" in modules else "simpact" for a in node.names]
            else:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        deps |= {n for n in names if (n == "simpact" or n.startswith("simpact.")) and n in modules and n != mod}
    return deps


def _imports() -> dict[str, set[str]]:
    """Module -> the simpact modules it imports (anywhere in the file), resolved to existing modules."""
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    return {mod: arrows(path.read_text(encoding="utf-8"), mod, set(files)) for mod, path in files.items()}


def test_an_import_of_the_package_root_is_an_arrow_to_the_top_layer():
    """``from simpact import X`` (X not a module) and ``import simpact`` point at the package root, layer 7."""
    modules = {"simpact", "simpact.lab", "simpact.bench.provenance"}
    assert arrows("from simpact import __version__", "simpact.bench.provenance", modules) == {"simpact"}
    assert arrows("import simpact", "simpact.bench.provenance", modules) == {"simpact"}
    assert arrows("from simpact import lab", "simpact.bench.provenance", modules) == {"simpact.lab"}
    assert _package("simpact") == "__init__" and LAYERS["__init__"] > LAYERS["bench"]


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
                cycles.append(stack[stack.index(d) :] + [d])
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


def unused_definitions(sources: dict[str, str], defining: dict[str, str]) -> list[str]:
    """Module-level functions, classes and constants of ``defining`` (name -> source) that no file of
    ``sources`` mentions except where they are defined (a decorated one counts as used: its decorator
    registers it)."""
    words: dict[str, int] = {}
    for text in sources.values():
        for w in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text):
            words[w] = words.get(w, 0) + 1
    out = []
    for name, text in defining.items():
        for node in ast.parse(text).body:
            targets: list[str] = []
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                targets = [] if node.decorator_list else [node.name]  # a decorator registers it: used
            elif isinstance(node, ast.Assign):
                targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                targets = [node.target.id]
            out += [f"{name}:{node.lineno} {t}" for t in targets if not t.startswith("__") and words.get(t, 0) <= 1]
    return out


def test_no_module_level_definition_goes_unused():
    """Every function, class and constant defined at a module's top level in src/ is used somewhere (src, tests,
    benchmarks, scripts, or an entry point in pyproject.toml): dead code is removed, not kept."""
    repo = ROOT.parents[1]
    files = [p for d in ("src", "tests", "benchmarks", "scripts") for p in (repo / d).rglob("*.py")]
    sources = {str(p): p.read_text(encoding="utf-8") for p in files}
    sources["pyproject.toml"] = (repo / "pyproject.toml").read_text(encoding="utf-8")
    defining = {str(p.relative_to(repo)): p.read_text(encoding="utf-8") for p in ROOT.rglob("*.py")}
    assert not unused_definitions(sources, defining), unused_definitions(sources, defining)


def test_the_unused_definition_finder_sees_a_dead_constant():
    """A constant defined and never read is reported; one read elsewhere is not."""
    defining = {"m.py": "DEAD = 1\nLIVE = 2\n"}
    assert unused_definitions({**defining, "n.py": "print(LIVE)"}, defining) == ["m.py:1 DEAD"]
