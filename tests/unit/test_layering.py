"""The one-way data flow of DESIGN.md: policies/ and safety/ never import imrl_ctrl nor each other."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = {"policies": {"imrl_ctrl", "safety"}, "safety": {"imrl_ctrl", "policies"}}


def _imported_top_levels(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_stay_one_way(package: str) -> None:
    files = sorted((ROOT / package).glob("*.py"))
    assert files, f"no modules found in {package}/"
    bad = {f.name: sorted(_imported_top_levels(f) & FORBIDDEN[package]) for f in files}
    assert {k: v for k, v in bad.items() if v} == {}
