"""What a run was trained with, beyond its trainer config: the environment options and the
versions of the code, so a run's files alone show how it was made.

Imports neither torch nor zenoh (versions come from the installed distributions' metadata),
so every process, and ``minesar.sim`` users, can call it.
"""
from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

# distribution names whose versions change results or the wire
DISTRIBUTIONS: dict[str, str] = {"minesar": "minesar", "torch": "torch", "pymunk": "pymunk",
                                 "zenoh": "eclipse-zenoh", "numpy": "numpy", "pymavlink": "pymavlink"}


def versions() -> dict[str, str]:
    """Installed versions of the project and the libraries training depends on, the Python
    version, and the git commit of the source tree (``+dirty`` with uncommitted changes)."""
    out: dict[str, str] = {}
    for key, dist in DISTRIBUTIONS.items():
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[key] = "not installed"
    out["python"] = platform.python_version()
    out["git_commit"] = _git_commit()
    return out


def _git_commit() -> str:
    root = Path(__file__).resolve().parents[1]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5).stdout.strip()
        if not sha:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
