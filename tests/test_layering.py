"""The design card's layering: greybox imports no other package of ours; fitting and control_design import greybox only;
the CLI module is the composition root."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"greybox", "fitting", "control_design"}
ALLOWED = {"greybox": {"greybox"}, "fitting": {"greybox", "fitting"}, "control_design": {"greybox", "control_design"}}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & OURS


@pytest.mark.parametrize("package", sorted(OURS))
def test_imports_follow_the_layers(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        if path == ROOT / "greybox" / "cli.py":
            continue
        wrong = imported_packages(path) - ALLOWED[package]
        assert not wrong, f"{path.relative_to(ROOT)} imports {sorted(wrong)}"


def test_model_files_are_never_evaluated():
    for path in sorted((ROOT / "greybox").rglob("*.py")):
        tree = ast.parse(path.read_text())
        calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        assert not calls & {"eval", "exec", "compile"}, path
