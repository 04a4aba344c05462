"""The layout of docs/development.md holds: which package may import which, every import counted (lazy ones inside
functions and ``TYPE_CHECKING`` blocks included), so that the console never needs the robot's package and back."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

NEVER: dict[str, tuple[str, ...]] = {
    "common": ("robot_edge", "console", "kit", "recording", "viewer", "tetra"),
    "kit": ("robot_edge", "console", "recording", "viewer", "tetra"),
    "recording": ("robot_edge", "console", "viewer", "tetra"),
    "console": ("robot_edge", "tetra"),
    "robot_edge": ("console", "viewer", "tetra"),
    "viewer": ("robot_edge", "console", "tetra"),
    "pilot": ("robot_edge", "viewer", "tetra"),
}
"""package -> the packages no module of it may import (docs/development.md, "Layout")."""


def imports_of(path: Path) -> set[str]:
    """Every absolute module ``path`` imports, at the top or inside a function (relative imports stay inside)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)  # `from robot_edge import x`
    return found


def _under(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def forbidden_imports(package_dir: Path, forbidden: tuple[str, ...]) -> list[str]:
    """``file imports module`` for every import of a ``forbidden`` package by a module under ``package_dir``."""
    return [
        f"{f.relative_to(package_dir.parent)} imports {m}"
        for f in sorted(package_dir.rglob("*.py"))
        for m in sorted(imports_of(f))
        if any(_under(m, p) for p in forbidden)
    ]


@pytest.mark.parametrize("package", sorted(NEVER))
def test_no_package_imports_what_the_layout_forbids(package: str) -> None:
    assert sorted((ROOT / package).rglob("*.py")), f"no {package}/ package"
    bad = forbidden_imports(ROOT / package, NEVER[package])
    assert not bad, "\n".join(bad)


def test_the_check_sees_lazy_and_type_checking_imports(tmp_path: Path) -> None:
    """The oracle itself: imports inside a function or a TYPE_CHECKING block are found (console/report.py once
    imported robot_edge.recording inside a function), and an allowed import is not reported."""
    package = tmp_path / "console"
    package.mkdir()
    (package / "m.py").write_text(
        "from typing import TYPE_CHECKING\nimport common.keys\n"
        "if TYPE_CHECKING:\n    from robot_edge.transport import EdgeTransport\n"
        "def f():\n    from robot_edge import recording\n"
    )
    assert forbidden_imports(package, NEVER["console"]) == [
        "console/m.py imports robot_edge",
        "console/m.py imports robot_edge.recording",
        "console/m.py imports robot_edge.transport",
        "console/m.py imports robot_edge.transport.EdgeTransport",
    ]
    (package / "m.py").write_text("import common.keys\nfrom recording import Recorder\n")
    assert forbidden_imports(package, NEVER["console"]) == []
