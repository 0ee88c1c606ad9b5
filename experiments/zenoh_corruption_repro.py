"""Try to reproduce the damaged Zenoh payloads of the soaks, small enough for an upstream report.

What the soaks saw (docs/distributed.md): with eclipse-zenoh 1.10.2 (Python), trajectory
payloads of ~19 KB put with BLOCK congestion control and RELIABLE reliability, a subscriber
that stalls for seconds at a time (a learner busy with an update while its ingest queue is
full), publishers SIGKILLed now and then: some payloads arrived with their first 24 bytes
replaced (8 zero bytes, a heap pointer, a size: a freed glibc chunk); the rest intact.

This script: ``--publishers`` processes put payloads of ``--size`` bytes (a sequence number
and a CRC32C of the rest in the first 16 bytes, random bytes after) at ``--rate`` messages/s
each, BLOCK + RELIABLE, to one subscriber that copies each payload (``to_bytes``) in its
callback and, at random, stalls in the callback for 0.5..``--max-stall`` s; every
``--kill-every`` s one publisher is SIGKILLed and restarted (and with ``--restart-every`` the
subscriber too). All on 127.0.0.1, scouting off,
sessions in spawned processes. At the end it reports corrupt / total, how many of the
corrupt ones differ only in the first 24 bytes, the zenoh version and the settings, and
keeps the first few damaged payloads (``--keep DIR``).

    .venv/bin/python experiments/zenoh_corruption_repro.py --minutes 5
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import struct
import sys
import time
import zlib
from pathlib import Path

HEAD = struct.Struct("<QII")  # publisher id + sequence (Q), payload length (I), CRC32 of bytes 16.. (I)
HEAD_BYTES = 16


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pattern(size: int) -> bytes:
    """The bytes after the header: a fixed pattern, so a receiver can tell which bytes changed."""
    return bytes((i * 131 + 7) & 0xFF for i in range(size))[HEAD_BYTES:]


def _publisher(port: int, pub: int, size: int, rate: float, seed: int) -> None:
    from minesar.wire.session import ZenohConfig, declare_publisher, open_session, wait_connected
    s = open_session(ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"]))
    wait_connected(s, 15.0)
    p = declare_publisher(s, f"repro/data/p{pub}")  # BLOCK + RELIABLE, block wait_before_close 60 s
    body = _pattern(size)
    crc = zlib.crc32(body)
    t0, seq = time.monotonic(), 0
    while True:
        seq += 1
        p.put(HEAD.pack((pub << 40) | seq, size, crc) + body)
        lag = t0 + seq / rate - time.monotonic()
        if lag > 0:
            time.sleep(lag)


def _subscriber(port: int, size: int, max_stall: float, stall_p: float, keep: str | None, out,
                seconds: float) -> None:
    from minesar.wire.session import ZenohConfig, open_session
    s = open_session(ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"]))
    rng = random.Random(7)
    st = {"total": 0, "corrupt": 0, "corrupt_only_first_24": 0, "stalls": 0, "stalled_s": 0.0, "examples": []}
    pattern = {size: _pattern(size)}

    def on_data(sample) -> None:
        data = sample.payload.to_bytes()
        st["total"] += 1
        size = len(data)
        tail_ok = size > 24 and data[24:] == pattern.get(size, b"")[24 - HEAD_BYTES:]
        ok = size >= HEAD_BYTES and HEAD.unpack_from(data)[1] == size and tail_ok and \
            zlib.crc32(data[HEAD_BYTES:]) == HEAD.unpack_from(data)[2]
        if not ok:
            st["corrupt"] += 1
            if tail_ok:
                st["corrupt_only_first_24"] += 1  # the soaks' damage: bytes 0..23 only
            if len(st["examples"]) < 8:
                st["examples"].append({"key": str(sample.key_expr), "len": size, "head32": data[:32].hex()})
                if keep:
                    Path(keep).mkdir(parents=True, exist_ok=True)
                    (Path(keep) / f"corrupt-{st['corrupt']}.bin").write_bytes(data)
        if rng.random() < stall_p:
            d = rng.uniform(0.5, max_stall)
            st["stalls"] += 1
            st["stalled_s"] += d
            time.sleep(d)  # a learner in an update with a full ingest queue

    s.declare_subscriber("repro/data/*", on_data)
    end = time.monotonic() + seconds
    while time.monotonic() < end:  # the counts so far, every second: a SIGKILLed subscriber keeps them
        time.sleep(1.0)
        out.put(("stats", os.getpid(), dict(st, examples=list(st["examples"]))))
    s.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=5.0, help="how long to try (default 5)")
    p.add_argument("--publishers", type=int, default=3)
    p.add_argument("--size", type=int, default=19_436, help="payload bytes (default 19,436: a T=64 segment)")
    p.add_argument("--rate", type=float, default=150.0, help="messages/s per publisher (default 150)")
    p.add_argument("--max-stall", type=float, default=6.0, help="longest subscriber stall, s (default 6)")
    p.add_argument("--stall-p", type=float, default=0.002, help="chance of a stall per message (default 0.002)")
    p.add_argument("--kill-every", type=float, default=20.0, help="SIGKILL+restart one publisher every S s (0: never)")
    p.add_argument("--restart-every", type=float, default=0.0,
                   help="SIGKILL+restart the subscriber every S s, as the soak's learner restart (0: never)")
    p.add_argument("--keep", default=None, help="folder for the first damaged payloads")
    p.add_argument("--out", type=Path, default=None, help="write the result as JSON here")
    args = p.parse_args(argv)
    if args.size < 64 or args.publishers < 1 or args.minutes <= 0:
        p.error("--size >= 64, --publishers >= 1, --minutes > 0")
    from minesar.wire.session import spawn_context
    ctx = spawn_context()
    port = _free_port()
    seconds = args.minutes * 60
    out = ctx.Queue()
    def start_sub():
        p = ctx.Process(target=_subscriber, args=(port, args.size, args.max_stall, args.stall_p, args.keep, out,
                                                  seconds + 5), daemon=True)
        p.start()
        return p

    sub = start_sub()
    sub_restarts = 0
    next_restart = time.monotonic() + args.restart_every if args.restart_every else float("inf")
    time.sleep(3.0)
    pubs = {}
    seed = 0

    def start(i: int) -> None:
        nonlocal seed
        seed += 1
        pubs[i] = ctx.Process(target=_publisher, args=(port, i, args.size, args.rate, seed), daemon=True)
        pubs[i].start()

    for i in range(args.publishers):
        start(i)
    t0 = time.monotonic()
    kills = 0
    next_kill = t0 + args.kill_every if args.kill_every else float("inf")
    while time.monotonic() - t0 < seconds:
        time.sleep(1.0)
        if time.monotonic() >= next_kill:
            i = kills % args.publishers
            os.kill(pubs[i].pid, signal.SIGKILL)
            pubs[i].join(5)
            start(i)
            kills += 1
            next_kill += args.kill_every
        if time.monotonic() >= next_restart:  # as the soak's learner restart: SIGKILL, then a new one
            os.kill(sub.pid, signal.SIGKILL)
            sub.join(5)
            sub = start_sub()
            sub_restarts += 1
            next_restart += args.restart_every
        done = int(time.monotonic() - t0)
        if done % 60 == 0:
            print(f"{done // 60} / {args.minutes:g} min, {kills} kills", flush=True)
    for pr in pubs.values():
        pr.kill()
    time.sleep(2.0)
    sub.kill()
    sub.join(10)
    last: dict[int, dict] = {}
    while True:
        try:
            _, pid, snap = out.get(timeout=2.0)
        except Exception:  # queue.Empty: all read
            break
        last[pid] = snap
    st = {"total": 0, "corrupt": 0, "corrupt_only_first_24": 0, "stalls": 0, "stalled_s": 0.0, "examples": []}
    for snap in last.values():
        for k in ("total", "corrupt", "corrupt_only_first_24", "stalls", "stalled_s"):
            st[k] += snap[k]
        st["examples"] += snap["examples"]
    from importlib.metadata import version
    st["zenoh"] = version("eclipse-zenoh")
    st["subscriber_restarts"] = sub_restarts
    st.update({"minutes": args.minutes, "publishers": args.publishers, "size": args.size, "rate": args.rate,
               "max_stall_s": args.max_stall, "stall_p": args.stall_p, "kill_every_s": args.kill_every,
               "restart_every_s": args.restart_every, "kills": kills, "python": sys.version.split()[0]})
    print(json.dumps(st, indent=1))
    print(f"\nzenoh {st['zenoh']}: {st['corrupt']} corrupt of {st['total']} payloads "
          f"({st['corrupt_only_first_24']} damaged in the first 24 bytes only); {st['stalls']} stalls "
          f"({st['stalled_s']:.0f} s), {kills} publisher kills")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(st, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
