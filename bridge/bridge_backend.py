"""PEP 517 backend of minesar-bridge: stage what ``deploy/fly.py`` imports, then setuptools.

The bridge's sources live once, in the repository (``deploy/``, ``minesar/``). A setuptools
build in ``bridge/`` cannot take single files from the folder above, and the whole packages
would drag in modules that import torch or pymunk. So each build follows the imports of
``deploy/fly.py`` through the repository's files (every ``import`` statement, at any depth,
function-level ones included, read with ``ast``; ``if TYPE_CHECKING:`` blocks skipped), copies
those files with their packages' ``__init__.py`` into a temporary folder, and runs
``setuptools.build_meta`` there. Nobody keeps a list: a module the bridge starts to import
travels with it. An import of anything but the standard library and ``ALLOWED`` (the
distribution's dependencies) refuses the build, naming the file, so torch, pymunk, zenoh or
PettingZoo never reach a companion computer by accident.

In the staged folder (and in an sdist made from it) the sources sit beside this file, and the
build goes straight to setuptools.
"""
from __future__ import annotations

import ast
import contextlib
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator

from setuptools import build_meta as _setuptools

HERE = Path(__file__).resolve().parent
ENTRY = "deploy/fly.py"
PROJECT = ("deploy", "minesar", "learner", "actors", "experiments")  # the repository's top-level packages
ALLOWED = ("numpy", "onnxruntime", "pymavlink")  # = [project] dependencies (tests/deploy/test_bridge_install.py)
OWN_FILES = ("pyproject.toml", "README.md", "bridge_backend.py")


class BridgeImportError(RuntimeError):
    """The bridge's code imports something a companion computer must not need."""


def _imports(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from (n for stmt in node.orelse for n in _imports(ast.Module([stmt], [])))
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        yield from _imports(node)


def _module_file(root: Path, dotted: str) -> str | None:
    path = dotted.replace(".", "/")
    for rel in (f"{path}.py", f"{path}/__init__.py"):
        if (root / rel).is_file():
            return rel
    return None


def closure(root: Path, entry: str = ENTRY, allowed: tuple[str, ...] = ALLOWED) -> list[str]:
    """The repository files (paths from ``root``) that ``entry`` imports, directly or not, with
    the ``__init__.py`` of every package on the way. BridgeImportError names the first file that
    imports a module outside the standard library, ``allowed`` and the repository, or a module of
    the repository that does not exist."""
    todo, seen = [entry], set()
    while todo:
        rel = todo.pop()
        if rel in seen:
            continue
        seen.add(rel)
        parts = rel.split("/")
        todo += [f for i in range(1, len(parts)) if (f := "/".join(parts[:i]) + "/__init__.py") != rel
                 and (root / f).is_file()]
        package = parts[:-1]  # what a relative import starts from (for __init__.py, the package itself)
        for node in _imports(ast.parse((root / rel).read_text(), rel)):
            if isinstance(node, ast.Import):
                wanted = [(a.name, False) for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    up = package[:len(package) - node.level + 1]
                    base = ".".join([*up, *([base] if base else [])])
                wanted = [(base, False)] + [(f"{base}.{a.name}", True) for a in node.names]
            for dotted, maybe_attribute in wanted:
                top = dotted.split(".")[0]
                if top == "__future__" or top in sys.stdlib_module_names:
                    continue
                if top not in PROJECT:
                    if top not in allowed:
                        raise BridgeImportError(
                            f"{rel} imports {dotted!r}: the bridge may import only the standard library, "
                            f"{', '.join(allowed)} and this repository's modules (make the import lazy, outside "
                            f"the bridge's path, or add the distribution to bridge/pyproject.toml and ALLOWED)")
                    continue
                found = _module_file(root, dotted)
                if found is None and not maybe_attribute:
                    raise BridgeImportError(f"{rel} imports {dotted!r}, which is not a file under {root}")
                if found is not None:
                    todo.append(found)
    return sorted(seen)


def _staged() -> bool:
    return (HERE / ENTRY).is_file()


@contextlib.contextmanager
def _build_dir() -> Iterator[Path]:
    """The folder setuptools runs in: this one when the sources are here, else a staged copy."""
    if _staged():
        yield HERE
        return
    root = HERE.parent
    if not (root / ENTRY).is_file():
        raise FileNotFoundError(
            f"minesar-bridge: {ENTRY} not found under {root}; build from a checkout of the repository "
            "(pip >= 21.3 builds a local folder in place; older pips copy bridge/ alone)")
    files = closure(root)
    with tempfile.TemporaryDirectory(prefix="minesar-bridge-") as tmp:
        stage = Path(tmp)
        for name in OWN_FILES:
            shutil.copy2(HERE / name, stage / name)
        (stage / "MANIFEST.in").write_text("include " + " ".join(OWN_FILES) + "\n")
        for rel in files:
            (stage / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / rel, stage / rel)
        yield stage


@contextlib.contextmanager
def _in(folder: Path) -> Iterator[None]:
    old = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(old)


def _absolute(directory: str) -> str:
    return str(Path(directory).resolve())


def get_requires_for_build_wheel(config_settings: dict[str, Any] | None = None) -> list[str]:
    with _build_dir() as d, _in(d):
        return _setuptools.get_requires_for_build_wheel(config_settings)


def get_requires_for_build_sdist(config_settings: dict[str, Any] | None = None) -> list[str]:
    with _build_dir() as d, _in(d):
        return _setuptools.get_requires_for_build_sdist(config_settings)


def build_wheel(wheel_directory: str, config_settings: dict[str, Any] | None = None,
                metadata_directory: str | None = None) -> str:
    out = _absolute(wheel_directory)
    with _build_dir() as d, _in(d):
        return _setuptools.build_wheel(out, config_settings)


def build_sdist(sdist_directory: str, config_settings: dict[str, Any] | None = None) -> str:
    out = _absolute(sdist_directory)
    with _build_dir() as d, _in(d):
        return _setuptools.build_sdist(out, config_settings)
