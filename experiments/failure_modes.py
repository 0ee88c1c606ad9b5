"""How stage 1 fails: each committed run's UAV curve classified as it ends, with a figure.

    .venv/bin/python -m experiments.failure_modes     # docs/results/learning/failure_modes.{md,png}

Reads every ``*.metrics.jsonl`` of the PPO runs on ``original`` in docs/results/table3/ and
docs/results/speed/ and classifies the run by its last 15 % of stage-1 rows (the UAV's training
episodes; at least 5 rows):

- **learns**: UAV arrival >= 0.8;
- **one branch**: arrival 0.25-0.65 and collisions <= 0.2: the UAV flies into the same branch every
  episode and finds the victim about half the time;
- **hover**: arrival < 0.15 and timeouts >= 0.5 (or, in the trimmed curves that kept no timeouts,
  a mean return within +-1500 of 0): it stays in the air, safe, until the time limit;
- **crashes**: arrival < 0.15 and collisions >= 0.5;
- **other**: anything else (still moving).

A run that learns but never entered stage 2 is also "never promoted" (when it was allowed to).
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path
from typing import Any

from minesar.metrics import read_rows

ROOT = Path(__file__).resolve().parents[1]
SOURCES = (ROOT / "docs" / "results" / "table3", ROOT / "docs" / "results" / "speed")
OUT = ROOT / "docs" / "results" / "learning"


def _mean(rows: list[dict[str, Any]], key: str) -> float | None:
    vals = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
    return statistics.fmean(vals) if vals else None


def classify(rows: list[dict[str, Any]]) -> dict[str, Any]:
    s1 = [r for r in rows if r.get("stage", 1) == 1]
    tail = s1[-max(5, len(s1) * 15 // 100):] if s1 else []
    arr, col, tout = (_mean(tail, f"uav/{k}") for k in ("arrival_rate", "collision_rate", "timeout_rate"))
    ret = _mean(tail, "uav/mean_return")
    promoted = any(r.get("stage") == 2 for r in rows)
    prov = next((r["provenance"] for r in rows if isinstance(r.get("provenance"), dict)), {})
    may_promote = bool((prov.get("stage") or {}).get("promote", True)) and not (prov.get("stage") or {}).get(
        "single_stage", False)
    if arr is None:
        mode = "other"
    elif arr >= 0.8:
        mode = "learns"
    elif 0.25 <= arr <= 0.65 and (col or 0) <= 0.2:
        mode = "one branch"
    elif arr < 0.15 and ((tout or 0) >= 0.5 or (tout is None and ret is not None and abs(ret) < 1500)):
        mode = "hover"
    elif arr < 0.15 and (col or 0) >= 0.5:
        mode = "crashes"
    else:
        mode = "other"
    return {"mode": mode, "return": ret, "arrival": arr, "collision": col, "timeout": tout, "promoted": promoted,
            "never_promoted": may_promote and not promoted, "stage1_env_steps": s1[-1]["env_steps"] if s1 else 0,
            "env_steps": rows[-1]["env_steps"] if rows else 0}


def runs() -> list[tuple[str, list[dict[str, Any]]]]:
    out = []
    for folder in SOURCES:
        for p in sorted(folder.glob("*.metrics.jsonl")):
            name = p.name.removesuffix(".metrics.jsonl")
            if name.startswith(("sac-", "single-")) or "hard" in name:
                continue  # PPO, two-stage, on original only
            out.append((f"{folder.name}/{name}", read_rows(p)))
    return out


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.0f}%"


def table(classified: list[tuple[str, dict[str, Any]]]) -> str:
    lines = ["| run | stage-1 env steps | UAV arrival (end) | collisions | timeouts | mode | stage 2 |",
             "|---|---|---|---|---|---|---|"]
    for name, c in classified:
        s2 = "yes" if c["promoted"] else ("never promoted" if c["never_promoted"] else "not allowed")
        lines.append(f"| {name} | {c['stage1_env_steps'] / 1e6:.2f} M | {_pct(c['arrival'])} | {_pct(c['collision'])} "
                     f"| {_pct(c['timeout'])} | {c['mode']} | {s2} |")
    counts = {m: sum(c["mode"] == m for _, c in classified) for m in ("learns", "one branch", "hover", "crashes", "other")}
    lines += ["", "Modes: " + ", ".join(f"{m} {n}" for m, n in counts.items()) + f" (of {len(classified)} runs)."]
    return "\n".join(lines)


def figure(data: list[tuple[str, list[dict[str, Any]], dict[str, Any]]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    modes = ("learns", "one branch", "hover")
    fig, axes = plt.subplots(1, len(modes), figsize=(13, 3.6), sharey=True)
    for ax, mode in zip(axes, modes):
        for name, rows, c in data:
            if c["mode"] != mode:
                continue
            s1 = [r for r in rows if r.get("stage", 1) == 1 and r.get("uav/arrival_rate") is not None]
            ax.plot([r["env_steps"] / 1e6 for r in s1], [r["uav/arrival_rate"] for r in s1], lw=1, label=name)
        ax.set_title(mode)
        ax.set_xlabel("env steps (M), stage 1")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    axes[0].set_ylabel("UAV arrival (training episodes)")
    fig.suptitle("Stage-1 failure modes of the paper's config on the fixed original layout")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.failure_modes", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(OUT), help="folder for failure_modes.md and .png (default: %(default)s)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = [(name, rows, classify(rows)) for name, rows in runs() if rows]
    if not data:
        print("error: no metrics found in " + ", ".join(map(str, SOURCES)), file=sys.stderr)
        return 2
    md = ("<!-- generated by python -m experiments.failure_modes; do not edit -->\n\n"
          + table([(n, c) for n, _, c in data]) + "\n")
    (out / "failure_modes.md").write_text(md)
    figure(data, out / "failure_modes.png")
    print(md)
    print(f"wrote {out / 'failure_modes.md'} and {out / 'failure_modes.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
