"""Make nested python/numpy state loadable with ``torch.load(weights_only=True)``.

Policy files and checkpoints are plain dicts of tensors, numbers, strings, lists and
tuples, so loading one never unpickles arbitrary objects. numpy arrays are carried as
``{"__ndarray__": tensor}`` (bit-exact, dtype kept) and restored by ``from_safe``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

_ND = "__ndarray__"


def to_safe(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError("to_safe: object arrays are not serialisable")
        return {_ND: torch.from_numpy(np.array(obj, copy=True))}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: to_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [to_safe(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(to_safe(v) for v in obj)
    return obj


def from_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        if len(obj) == 1 and _ND in obj:
            return obj[_ND].numpy().copy()
        return {k: from_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_safe(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(from_safe(v) for v in obj)
    return obj


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """``torch.save`` to a temp file in the same folder, fsync, then rename over ``path``."""
    import os

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def safe_torch_load(path: str | Path) -> Any:
    return torch.load(Path(path), map_location="cpu", weights_only=True)
