"""The layering rules, read from the source (every import, at module level or inside a function):

- ``minesar``, ``learner``, ``actors`` and ``deploy`` never import ``experiments``;
- ``actors``, ``learner`` and ``deploy`` import ``minesar`` and never each other;
- ``minesar`` imports none of the four;
- ``minesar.sim`` imports neither torch nor zenoh.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("minesar", "learner", "actors", "deploy")


def imported_modules(path: Path) -> set[str]:
    """Top-level names of every module ``path`` imports (absolute imports; relative ones stay inside)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
              in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            out.add(node.args[0].value.split(".")[0])
    return out


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _violations(package: str, forbidden: set[str]) -> list[str]:
    return [f"{f.relative_to(ROOT)} imports {sorted(imported_modules(f) & forbidden)}"
            for f in _files(package) if imported_modules(f) & forbidden]


@pytest.mark.parametrize("package", PACKAGES)
def test_no_package_imports_experiments(package):
    assert _files(package), package
    assert _violations(package, {"experiments"}) == []


@pytest.mark.parametrize("package", ("learner", "actors", "deploy"))
def test_actors_learner_deploy_never_import_each_other(package):
    assert _violations(package, {"learner", "actors", "deploy"} - {package}) == []


def test_minesar_imports_none_of_the_others():
    assert _violations("minesar", {"learner", "actors", "deploy", "experiments"}) == []


def test_sim_imports_neither_torch_nor_zenoh():
    assert _violations("minesar/sim", {"torch", "zenoh"}) == []


def test_the_scan_sees_every_kind_of_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import os.path\nfrom experiments.table3 import main\nfrom . import x\n"
                 "def g():\n    import learner.core\n    importlib.import_module('deploy.fly')\n")
    assert imported_modules(f) == {"os", "experiments", "learner", "deploy"}
