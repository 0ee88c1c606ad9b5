"""PEP 517 backend of minesar-bridge: stage the repository's bridge modules, then setuptools.

The bridge's sources live once, in the repository (``deploy/``, ``minesar/``). A setuptools
build in ``bridge/`` cannot take single files from the folder above, and the full packages
would drag in modules that import torch or pymunk. So each build copies the files listed in
``modules.txt`` (and this folder's pyproject.toml, README.md, modules.txt and this file) into a
temporary folder and runs ``setuptools.build_meta`` there. In that staged folder (and in an
sdist made from it) the sources sit beside this file, and the build goes straight to setuptools.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

from setuptools import build_meta as _setuptools

HERE = Path(__file__).resolve().parent
OWN_FILES = ("pyproject.toml", "README.md", "modules.txt", "bridge_backend.py")


def modules(listing: Path = HERE / "modules.txt") -> list[str]:
    """The source files the wheel holds, as paths from the repository root."""
    lines = (line.split("#", 1)[0].strip() for line in listing.read_text().splitlines())
    return [line for line in lines if line]


def _staged() -> bool:
    return all((HERE / m).is_file() for m in modules())


@contextlib.contextmanager
def _build_dir() -> Iterator[Path]:
    """The folder setuptools runs in: this one when the sources are here, else a staged copy."""
    if _staged():
        yield HERE
        return
    root = HERE.parent
    missing = [m for m in modules() if not (root / m).is_file()]
    if missing:
        raise FileNotFoundError(
            f"minesar-bridge: {', '.join(missing)} not found under {root}; build from a checkout of the "
            "repository (pip >= 21.3 builds a local folder in place; older pips copy bridge/ alone)")
    with tempfile.TemporaryDirectory(prefix="minesar-bridge-") as tmp:
        stage = Path(tmp)
        for name in OWN_FILES:
            shutil.copy2(HERE / name, stage / name)
        (stage / "MANIFEST.in").write_text("include " + " ".join(OWN_FILES) + "\n")
        for m in modules():
            (stage / m).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / m, stage / m)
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
