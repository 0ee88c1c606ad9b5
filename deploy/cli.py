"""What the deploy command lines share."""
from __future__ import annotations

import signal
from typing import Any


def stop_on_signals(target: Any) -> None:
    """SIGINT / SIGTERM set ``target.stop``: loops finish their tick, write their summary, exit 0."""
    def _stop(signum, frame):  # noqa: ARG001
        target.stop = True
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
