"""No import runs upwards (docs/design.md#wire-protocol, the layering).

A call runs structure_node, fluid_node <- inflatables <- coordinator. The numerical packages
import nothing of the coordinator (their node entry points pass their component class to
``inflatables.wire.node.node_main``), and the transport imports none of the three.

Every ``.py`` file of a package is parsed (not imported), so an import inside a function
counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FORBIDDEN = {
    "structure_node": {"coordinator"},
    "fluid_node": {"coordinator"},
    "inflatables": {"coordinator", "structure_node", "fluid_node"},
}
"""Per package, the top-level packages none of its modules may import."""


def imported_packages(path: Path, package: str) -> dict[str, int]:
    """Top-level packages that the module at ``path`` imports, with a line of each.

    Relative imports resolve to ``package``; ``importlib.import_module("x...")`` and
    ``__import__("x...")`` with a literal name count too.
    """
    found: dict[str, int] = {}
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [package if node.level else node.module or ""]
        elif (
            isinstance(node, ast.Call)
            and (
                (isinstance(node.func, ast.Name) and node.func.id == "__import__")
                or (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
            )
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names = [node.args[0].value]
        for name in names:
            found.setdefault(name.split(".")[0], node.lineno)
    return found


def modules(package: str) -> list[Path]:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"no modules found in {package}/"
    return files


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_runs_upwards(package: str) -> None:
    upwards = [
        f"{path.relative_to(ROOT)}:{line} imports {name}"
        for path in modules(package)
        for name, line in imported_packages(path, package).items()
        if name in FORBIDDEN[package]
    ]
    assert upwards == []


def test_the_nodes_name_their_component_for_the_generic_node_main() -> None:
    """Each numerical package's node entry point uses inflatables.wire.node.node_main."""
    for package in ("structure_node", "fluid_node"):
        assert "inflatables" in imported_packages(ROOT / package / "node.py", package)


def test_the_check_sees_an_upward_import(tmp_path: Path) -> None:
    module = tmp_path / "bad.py"
    module.write_text(
        "from . import solver\n"
        "def f():\n"
        "    from coordinator.scene import load_scene\n"
        "    import importlib; importlib.import_module('fluid_node.models')\n"
    )
    assert imported_packages(module, "structure_node") == {
        "structure_node": 1,
        "coordinator": 3,
        "importlib": 4,
        "fluid_node": 4,
    }
