"""A receiver's RSS while sender sessions come and go, with zenoh's shared memory on and off
(issue 18, item 3: the learner grew with every actor restart).

A subscriber session listens on 127.0.0.1; ``--cycles`` times a sender session connects,
declares a liveliness token, queries a 627 KB reply (as an actor fetches weights), publishes
19,436-byte messages (a T=64 segment's size) for ``--cycle-s`` seconds and is SIGKILLed (as the
soak kills actors). The subscriber's RSS is read after each cycle and past the lease. Run
twice in one process tree: with ``transport/shared_memory/enabled`` as zenoh's default (true
in 1.10.2) and off (MineSAR's ``ZenohConfig`` default since issue 18). Scouting off; sessions in
spawned processes.

    .venv/bin/python experiments/zenoh_session_churn.py --out docs/results/zenoh/session-churn.json
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import time
from importlib.metadata import version
from pathlib import Path

from minesar.wire.session import ZenohConfig, declare_publisher, open_session, spawn_context, wait_connected

REPLY_BYTES = 627_000
MESSAGE_BYTES = 19_436


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _receiver(port: int, shm: bool | None, ready, seconds: float) -> None:
    s = open_session(ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"], shared_memory=shm))
    s.declare_subscriber("churn/data/*", lambda sample: sample.payload.to_bytes())
    reply = bytes(REPLY_BYTES)
    s.declare_queryable("churn/weights", lambda q: q.reply("churn/weights", reply))
    ready.set()
    time.sleep(seconds)


def _sender(port: int, shm: bool | None, i: int) -> None:
    s = open_session(ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"], shared_memory=shm))
    wait_connected(s, 10.0)
    s.liveliness().declare_token(f"churn/alive/s{i}")
    for _ in s.get("churn/weights", timeout=3.0):
        pass
    pub = declare_publisher(s, f"churn/data/s{i}")
    data = bytes(MESSAGE_BYTES)
    while True:
        pub.put(data)
        time.sleep(0.002)


def run(shm: bool | None, cycles: int, cycle_s: float) -> dict:
    import psutil
    ctx = spawn_context()
    port, ready = _free_port(), ctx.Event()
    rx = ctx.Process(target=_receiver, args=(port, shm, ready, cycles * (cycle_s + 2) + 60), daemon=True)
    rx.start()
    if not ready.wait(30):
        raise RuntimeError("receiver did not start")
    ps = psutil.Process(rx.pid)
    rss = [ps.memory_info().rss / 1e6]
    try:
        for i in range(cycles):
            tx = ctx.Process(target=_sender, args=(port, shm, i), daemon=True)
            tx.start()
            time.sleep(cycle_s)
            os.kill(tx.pid, signal.SIGKILL)
            tx.join(5)
            time.sleep(0.5)
            rss.append(ps.memory_info().rss / 1e6)
            print(f"  shared memory {shm}: cycle {i + 1}/{cycles}, receiver RSS {rss[-1]:.0f} MB", flush=True)
        time.sleep(12.0)  # past the 10 s lease: what is still held is not waiting for a timeout
        rss.append(ps.memory_info().rss / 1e6)
    finally:
        rx.kill()
        rx.join(5)
    per = (rss[-1] - rss[1]) / max(cycles - 1, 1)
    return {"shared_memory": "zenoh default" if shm is None else shm, "rss_mb": [round(x, 1) for x in rss],
            "growth_mb": round(rss[-1] - rss[1], 1), "growth_per_session_mb": round(per, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cycles", type=int, default=6, help="sender sessions, one after another (default 6)")
    p.add_argument("--cycle-s", type=float, default=3.0, help="seconds each sender publishes (default 3)")
    p.add_argument("--out", type=Path, default=None, help="write the result as JSON here")
    args = p.parse_args(argv)
    if args.cycles < 2 or args.cycle_s <= 0:
        p.error("--cycles >= 2 and --cycle-s > 0")
    res = {"zenoh": version("eclipse-zenoh"), "cycles": args.cycles, "cycle_s": args.cycle_s,
           "reply_bytes": REPLY_BYTES, "message_bytes": MESSAGE_BYTES,
           "growth is": "RSS after the lease minus RSS after the first cycle", "runs": []}
    for shm in (None, False):
        res["runs"].append(run(shm, args.cycles, args.cycle_s))
    print(json.dumps(res, indent=1))
    for r in res["runs"]:
        print(f"shared memory {r['shared_memory']}: receiver +{r['growth_mb']:.0f} MB over {args.cycles - 1} "
              f"sender sessions after the first ({r['growth_per_session_mb']:.1f} MB each)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
