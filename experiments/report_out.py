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
