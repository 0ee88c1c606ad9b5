"""What a run was trained with, beyond its trainer config: the environment options and the
versions of the code, so a run's files alone show how it was made.

Imports neither torch nor zenoh (versions come from the installed distributions' metadata),
so every process, and ``minesar.sim`` users, can call it.
"""
from __future__ import annotations

import inspect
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


def randomization_ranges() -> dict[str, list[float]]:
    """The ranges `minesar.sim.layout.random_layout` draws from (its defaults, used by
    ``randomize_layout``), read from its signature so they cannot drift from the code."""
    from minesar.sim.layout import random_layout
    sig = inspect.signature(random_layout)
    return {name: [float(x) for x in p.default] for name, p in sig.parameters.items()
            if isinstance(p.default, tuple)}


def env_provenance(layout: str | None, randomize_layout: bool, randomize_obstacles: bool = False,
                   vehicle_randomization: dict | None = None, randomize_mine: bool = False) -> dict[str, Any]:
    """The environment options of a run: layout, domain randomisation and its ranges, and the
    vehicle randomisation's ranges (None: the nominal vehicle)."""
    d: dict[str, Any] = {"layout": layout, "randomize_layout": bool(randomize_layout),
                         "randomize_obstacles": bool(randomize_obstacles),
                         "vehicle_randomization": dict(vehicle_randomization) if vehicle_randomization else None}
    if randomize_layout:
        d["randomization_ranges"] = randomization_ranges()
    d["randomize_mine"] = bool(randomize_mine)
    if randomize_mine:
        from minesar.sim.layout import random_mine
        d["randomization_ranges"] = {n: p.default for n, p in inspect.signature(random_mine).parameters.items()
                                     if isinstance(p.default, tuple)}
    if randomize_obstacles:
        from minesar.sim.layout import jitter_layout
        d["randomization_ranges"] = {n: p.default for n, p in inspect.signature(jitter_layout).parameters.items()
                                     if p.default is not inspect.Parameter.empty and p.default is not None}
    return d
