"""Algorithm 1's stage switch as a pure class (DESIGN section 7).

UAV env steps are counted in windows of ``window``. When a window completes, it is good
if at least one UAV episode finished in it and their mean return is >= ``threshold``:
a good window increments ``counter``, any other window (no finished episode included)
resets it to 0. When ``counter`` reaches ``count`` the stage becomes 2, permanently.
``single_stage=True`` starts (and stays) in stage 2: the "train both at once" baseline.

An ``observe()`` call may span several windows (a big batch of steps). Its returns are
attributed to the window that is open when the call arrives, i.e. the first window its
steps fall into; windows that the call then completes in full saw no finished episode
and reset the counter, and a window the call leaves open starts empty. This keeps the
rule "a window is judged by the episodes reported while it was open" and never invents
episodes for windows that did not report any.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping


class StageController:
    def __init__(self, window: int = 10000, threshold: float = 5000.0, count: int = 50, single_stage: bool = False) -> None:
        if window < 1 or count < 1:
            raise ValueError(f"StageController: window={window} and count={count} must be >= 1")
        self.window = int(window)
        self.threshold = float(threshold)
        self.count = int(count)
        self.single_stage = bool(single_stage)
        self._stage = 2 if single_stage else 1
        self._counter = 0
        self._window_steps = 0
        self._ret_sum = 0.0
        self._ret_n = 0
        self.windows_completed = 0
        self.last_window_mean: float | None = None  # mean return of the last completed window (None: no episode)
        self.total_steps = 0

    @property
    def stage(self) -> int:
        return self._stage

    @property
    def counter(self) -> int:
        return self._counter

    def observe(self, uav_env_steps: int, finished_uav_returns: Iterable[float]) -> bool:
        """Account ``uav_env_steps`` new UAV env steps and the returns of UAV episodes that
        finished in them. Returns True when this call moved the run into stage 2."""
        if uav_env_steps < 0:
            raise ValueError(f"observe: uav_env_steps={uav_env_steps} < 0")
        returns = [float(r) for r in finished_uav_returns]
        self._ret_sum += sum(returns)
        self._ret_n += len(returns)
        before = self._stage
        remaining = int(uav_env_steps)
        self.total_steps += remaining
        while remaining > 0:
            take = min(remaining, self.window - self._window_steps)
            self._window_steps += take
            remaining -= take
            if self._window_steps == self.window:
                self._close_window()
        return before == 1 and self._stage == 2

    def _close_window(self) -> None:
        mean = self._ret_sum / self._ret_n if self._ret_n else None
        self._counter = self._counter + 1 if mean is not None and mean >= self.threshold else 0
        if self._counter >= self.count:
            self._stage = 2
        self.last_window_mean = mean
        self.windows_completed += 1
        self._window_steps, self._ret_sum, self._ret_n = 0, 0.0, 0

    def state_dict(self) -> dict[str, Any]:
        return {
            "window": self.window, "threshold": self.threshold, "count": self.count,
            "single_stage": self.single_stage, "stage": self._stage, "counter": self._counter,
            "window_steps": self._window_steps, "ret_sum": self._ret_sum, "ret_n": self._ret_n,
            "windows_completed": self.windows_completed, "last_window_mean": self.last_window_mean,
            "total_steps": self.total_steps,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore progress. Window/threshold/count keep this object's (config) values, so a
        resumed run may change them; stage and counter continue."""
        self._stage = max(int(state["stage"]), 2 if self.single_stage else 1)
        self._counter = int(state["counter"])
        self._window_steps = min(int(state["window_steps"]), self.window - 1)
        self._ret_sum = float(state["ret_sum"])
        self._ret_n = int(state["ret_n"])
        self.windows_completed = int(state["windows_completed"])
        lwm = state.get("last_window_mean")
        self.last_window_mean = None if lwm is None else float(lwm)
        self.total_steps = int(state.get("total_steps", 0))
