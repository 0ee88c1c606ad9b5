"""What every benchmark does with its report: print it and, with ``--out``, keep it in a file."""
from __future__ import annotations

from pathlib import Path


def emit_report(lines: list[str], out: str | None) -> int:
    """Print the report, write it to ``out`` when given; the script's exit code (0)."""
    report = "\n".join(lines)
    print(report)
    if out:
        Path(out).write_text(report + "\n")
    return 0


def replace_marked(text: str, name: str, body: str) -> str:
    """``text`` with what lies between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` replaced by
    ``body`` (a generated table in a hand-written document); ValueError naming the markers when
    they are missing."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < i:
        raise ValueError(f"no {begin} ... {end} block")
    return f"{text[:i + len(begin)]}\n{body}{end}{text[j + len(end):]}"
