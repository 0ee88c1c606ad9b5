"""One progress line per update on the terminal (and nothing when quiet)."""
from __future__ import annotations

import math
import sys
import time
from typing import Any


def _pct(x: Any) -> str:
    return "  -  " if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:4.0f}%"


def _num(x: Any) -> str:
    return "    -" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:8.0f}"


class ProgressPrinter:
    def __init__(self, quiet: bool = False, every_s: float = 2.0, stream=None) -> None:
        self.quiet, self.every_s = quiet, every_s
        self.stream = stream or sys.stdout
        self._last = 0.0

    def update(self, m: dict[str, Any], alive: int | None = None, force: bool = False) -> None:
        if self.quiet:
            return
        if "eval/success_rate" in m:  # a periodic evaluation finished: always said
            print(f"** eval at env step {m['eval/env_steps']:,} (v{m['eval/version']}, {m['eval/wall_s']:.0f} s of "
                  f"training): {m['eval/episodes']} episodes on the evaluation layout, success "
                  f"{_pct(m['eval/success_rate']).strip()}, UAV arrival {_pct(m['eval/uav_arrival_rate']).strip()}, "
                  f"collisions {_pct(m['eval/collision_rate']).strip()}", file=self.stream, flush=True)
        now = time.monotonic()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        line = (f"[{m['wall_s']:7.0f}s] steps {m['env_steps']:>10,} | {m['samples_per_s']:6.0f}/s | v{m['version']:<5} "
                f"stage {m['stage']} ({m['stage_counter']:>2}) | uav ret {_num(m.get('uav/mean_return'))} "
                f"arr {_pct(m.get('uav/arrival_rate'))} col {_pct(m.get('uav/collision_rate'))}")
        if m["stage"] == 2:
            line += f" | ugv ret {_num(m.get('ugv/mean_return'))} success {_pct(m.get('ugv/success_rate'))}"
        if alive is not None:
            line += f" | actors {alive}"
        print(line, file=self.stream, flush=True)

    def note(self, text: str) -> None:
        if not self.quiet:
            print(f"** {text}", file=self.stream, flush=True)

    def close(self) -> None:
        pass
