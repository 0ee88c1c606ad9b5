"""metrics.jsonl: one JSON object per line, appended by one writer, read by many.

The learner (``learner.core``), SB3's SAC (``experiments.train_sac``) and the benchmarks write
rows with `append_row`; checkpoints, Table III, the plots, the soak and the benchmarks read them
with `read_rows`. One rule for everyone:

- A row is written with a single ``write`` of the whole line and its newline, then flushed, so
  a process killed mid-write leaves at most its last line cut.
- `read_rows` skips blank lines and drops the **last** line when it does not decode: it is a
  write in progress (the file is read while a learner runs) or one cut by a kill.
- A line **before** the last that does not decode, or any line that is not a JSON object, is
  damage nobody explains: `MetricsError` names the file and the line number.
- `append_row` to a file whose last line is cut (a run resumed after a kill) first removes the
  cut line (or only ends it, if it is a whole object cut just before its newline), so a cut
  line never ends up in the middle of the file.

Values: numpy scalars become Python numbers, non-finite floats become ``null`` (JSON has no NaN).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["MetricsError", "append_row", "read_rows", "to_jsonable"]


class MetricsError(ValueError):
    """A metrics.jsonl that is damaged somewhere other than a cut last line."""


def to_jsonable(x: Any) -> Any:
    """``x`` with numpy scalars as Python numbers and NaN/inf as None, containers recursively."""
    if isinstance(x, Mapping):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _end_cut_tail(f) -> None:
    """If ``f`` (opened r+b) does not end with a newline: end its last line when it is a whole
    JSON object (cut just before its newline), else truncate the cut line away."""
    end = f.seek(0, os.SEEK_END)
    if end == 0:
        return
    f.seek(end - 1)
    if f.read(1) == b"\n":
        return
    start, chunk = end, 4096
    while start > 0:  # find the start of the last line
        lo = max(0, start - chunk)
        f.seek(lo)
        nl = f.read(start - lo).rfind(b"\n")
        if nl >= 0:
            start = lo + nl + 1
            break
        start = lo
    f.seek(start)
    try:
        whole = isinstance(json.loads(f.read(end - start).decode("utf-8")), dict)
    except ValueError:
        whole = False
    if whole:
        f.seek(end)
        f.write(b"\n")
    else:
        f.truncate(start)


def append_row(path: str | Path, row: Mapping[str, Any]) -> None:
    """Append ``row`` as one line to ``path`` (created with its folder if missing)."""
    p = Path(path)
    line = (json.dumps(to_jsonable(row), allow_nan=False) + "\n").encode()
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "ab") as f:
        pass  # create it if missing
    with open(p, "r+b") as f:
        _end_cut_tail(f)
        f.seek(0, os.SEEK_END)
        f.write(line)
        f.flush()


def read_rows(path: str | Path, missing_ok: bool = True) -> list[dict[str, Any]]:
    """Every row of a metrics.jsonl, in order (rules in the module docstring).

    ``missing_ok``: a missing file is ``[]`` (a run that has not written yet); otherwise
    ``FileNotFoundError``. ``path`` may be a run folder: its ``metrics.jsonl`` is read."""
    p = Path(path)
    if p.is_dir():
        p = p / "metrics.jsonl"
    if not p.is_file():
        if missing_ok:
            return []
        raise FileNotFoundError(f"no metrics file: {p}")
    lines = p.read_bytes().decode("utf-8", errors="replace").split("\n")
    numbered = [(i + 1, s) for i, s in enumerate(lines) if s.strip()]
    rows: list[dict[str, Any]] = []
    for k, (lineno, text) in enumerate(numbered):
        try:
            row = json.loads(text)
        except ValueError as e:
            if k == len(numbered) - 1:
                break  # the last line: being written, or cut by a kill
            raise MetricsError(f"{p}: line {lineno} is not JSON ({e.msg} at column {e.colno}); "
                               "only the last line may be cut") from None
        if not isinstance(row, dict):
            raise MetricsError(f"{p}: line {lineno} is a JSON {type(row).__name__}, not an object")
        rows.append(row)
    return rows
