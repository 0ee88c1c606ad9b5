"""Process layout defaults that follow the machine (stdlib only: the actor supervisor and
the CLIs read it before importing torch)."""
from __future__ import annotations

import os


def default_layout(cpus: int | None = None) -> tuple[int, int]:
    """``(processes, envs_per_process)`` for envs on a machine with ``cpus`` cores (default:
    this one's), the defaults of ``python -m actors`` and ``python -m learner --local``.

    One core is left to the learner's updates and every other core runs one process.
    Measured on 2 cores (docs/distributed.md): one process of 16 envs beats 2 x 8 and 4 x 4,
    because each extra process only time-shares the same cores and adds its own inference
    and messaging. With several processes, 8 envs each keeps a round of segments within
    the policy lag the learner accepts.
    """
    if cpus is None:  # the cores this process may use (a container or taskset may allow fewer)
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = cpus
    procs = max(1, n - 1)
    return procs, (16 if procs == 1 else 8)
