"""The house rules (docs/design.md#layout), checked on the source as text.

- no import circle between the project's modules;
- no module imports a private name (``_x``) of another module;
- no import by a name built at run time (``import_module(f"...")``);
- no module longer than :data:`MAX_LINES` lines, but those listed in :data:`LONGER`, each
  with its reason.

Every ``.py`` file of the project's packages is parsed, not imported, so an import inside a
function counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PACKAGES = ("inflatables", "structure_node", "fluid_node", "coordinator")

MAX_LINES = 600
"""Longest module accepted."""

LONGER: dict[str, str] = {}
"""Modules allowed past MAX_LINES, with why (none today)."""


def module_name(path: Path, root: Path) -> str:
    """``pkg/sub/mod.py`` -> ``pkg.sub.mod``; ``pkg/__init__.py`` -> ``pkg``."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def sources(root: Path, packages: tuple[str, ...]) -> dict[str, tuple[Path, ast.Module]]:
    """Every module of ``packages`` under ``root``: name -> (path, parsed tree)."""
    found = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            found[module_name(path, root)] = (path, ast.parse(path.read_text(), str(path)))
    return found


def _absolute(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The module an ``ImportFrom`` names, relative imports resolved."""
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(modules: dict[str, tuple[Path, ast.Module]]) -> dict[str, dict[str, list]]:
    """Per module: the project's modules it imports -> [(line, names taken)].

    ``from a import b`` imports the module ``a.b`` when there is one, else ``a`` (taking
    the name ``b``).
    """
    graph: dict[str, dict[str, list]] = {name: {} for name in modules}
    for name, (path, tree) in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name in modules:
                        graph[name].setdefault(alias.name, []).append((node.lineno, ()))
            elif isinstance(node, ast.ImportFrom):
                source = _absolute(name, is_package, node)
                for alias in node.names:
                    target = f"{source}.{alias.name}"
                    if target in modules:
                        graph[name].setdefault(target, []).append((node.lineno, ()))
                    elif source in modules:
                        graph[name].setdefault(source, []).append((node.lineno, (alias.name,)))
    return graph


def circles(graph: dict[str, dict[str, list]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for successor in graph[node]:
            if successor == node:
                continue
            if successor not in index:
                visit(successor)
                low[node] = min(low[node], low[successor])
            elif successor in on_stack:
                low[node] = min(low[node], index[successor])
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

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(found)


def private_imports(graph: dict[str, dict[str, list]]) -> list[str]:
    """``module:line takes _name from other`` for every private name taken across modules."""
    return [
        f"{module}:{line} takes {taken} from {source}"
        for module, targets in graph.items()
        for source, uses in targets.items()
        if source != module
        for line, names in uses
        for taken in names
        if taken.startswith("_") and not taken.startswith("__")
    ]


def built_imports(modules: dict[str, tuple[Path, ast.Module]]) -> list[str]:
    """``module:line`` of every ``import_module`` / ``__import__`` whose name is not a
    literal string."""
    found = []
    for name, (_, tree) in modules.items():
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and (
                    (isinstance(node.func, ast.Name) and node.func.id == "__import__")
                    or (isinstance(node.func, ast.Attribute)
                        and node.func.attr == "import_module")
                )
                and not (node.args and isinstance(node.args[0], ast.Constant))
            ):
                found.append(f"{name}:{node.lineno}")
    return found


def long_modules(modules: dict[str, tuple[Path, ast.Module]], root: Path) -> list[str]:
    """``path: lines`` of every module over MAX_LINES that LONGER does not list."""
    found = []
    for path, _ in modules.values():
        where = path.relative_to(root).as_posix()
        lines = len(path.read_text().splitlines())
        if lines > MAX_LINES and where not in LONGER:
            found.append(f"{where}: {lines} lines")
    return sorted(found)


MODULES = sources(ROOT, PACKAGES)
GRAPH = imports(MODULES)


def test_no_import_circles() -> None:
    assert circles(GRAPH) == []


def test_no_module_imports_a_private_name_of_another() -> None:
    assert private_imports(GRAPH) == []


def test_no_import_by_a_name_built_at_run_time() -> None:
    assert built_imports(MODULES) == []


def test_no_module_is_longer_than_the_limit() -> None:
    assert long_modules(MODULES, ROOT) == []
    assert all((ROOT / path).exists() for path in LONGER), "LONGER lists a missing module"


def _package(tmp_path: Path, files: dict[str, str]) -> dict[str, tuple[Path, ast.Module]]:
    for relative, text in files.items():
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return sources(tmp_path, ("pkg",))


def test_the_checks_see_a_circle_a_private_import_a_built_import_and_a_long_module(
    tmp_path: Path,
) -> None:
    modules = _package(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from .b import _helper\n",
        "pkg/b.py": "def f():\n    from pkg import c\n",
        "pkg/c.py": "import pkg.a\nimport importlib\nimportlib.import_module(f'pkg.{x}')\n",
        "pkg/d.py": "from pkg.a import thing\n" + "x = 1\n" * MAX_LINES,
        "pkg/sub/__init__.py": "from .. import d\nfrom . import e\n",
        "pkg/sub/e.py": "from ..a import __doc__\n",
    })
    graph = imports(modules)
    assert circles(graph) == [["pkg.a", "pkg.b", "pkg.c"]]
    assert private_imports(graph) == ["pkg.a:1 takes _helper from pkg.b"]
    assert built_imports(modules) == ["pkg.c:3"]
    assert long_modules(modules, tmp_path) == [f"pkg/d.py: {MAX_LINES + 1} lines"]
    assert set(graph["pkg.sub"]) == {"pkg.d", "pkg.sub.e"}
    assert set(graph["pkg.sub.e"]) == {"pkg.a"}
