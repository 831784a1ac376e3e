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


def test_the_oracle_loads_nothing_of_the_safety_layer() -> None:
    """The judge of the safety suite shares no code with the layer it judges: importing the oracle
    (and everything it imports, transitively) loads no module of ``safety/``."""
    import subprocess
    import sys

    code = (
        "import sys; import imrl_ctrl.scenario.oracle; "
        "print(sorted(m for m in sys.modules if m == 'safety' or m.startswith('safety.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout
    # and the check can fail: the runner does load the layer
    code_runner = code.replace("imrl_ctrl.scenario.oracle", "imrl_ctrl.scenario.runner")
    out = subprocess.run([sys.executable, "-c", code_runner], capture_output=True, text=True, check=True, cwd=ROOT)
    assert "safety.pipeline" in out.stdout
