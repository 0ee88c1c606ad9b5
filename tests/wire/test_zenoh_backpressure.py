"""BLOCK backpressure holds a publisher while its subscriber is busy, without losing the session.

Zenoh closes a transport whose BLOCK put has waited ``wait_before_close`` (its default 5 s),
and what the queues and sockets held is lost: the 30-minute soak saw actors' sessions drop
and reopen while the learner paused. `ZenohConfig.block_close_after_ms` (60 s) is the fix;
the control run with zenoh's 5 s shows the failure is real on this machine.
"""
from __future__ import annotations

import socket
import time

import pytest

from minesar.wire.session import ZenohConfig, declare_publisher, open_session, spawn_context

STALL_S = 6.5       # longer than zenoh's default wait_before_close, shorter than the lease (10 s)
PUBLISH_S = 9.0
PAYLOAD = 200_000


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _subscriber(port: int, ready, pub_done, out) -> None:
    s = open_session(ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"]))
    got = [0]
    alive: list[str] = []

    def on_data(sample) -> None:
        got[0] += 1
        if got[0] == 50:
            time.sleep(STALL_S)  # a learner busy with an update while its ingest queue is full

    s.declare_subscriber("bp/data", on_data)
    s.liveliness().declare_subscriber("bp/alive/**", lambda smp: alive.append(str(smp.kind)))
    ready.set()
    pub_done.wait(PUBLISH_S + STALL_S + 30.0)  # the publisher waited 2 s after its last put
    time.sleep(1.0)                             # and its token's DELETE arrives
    out.put(("sub", got[0], alive))
    s.close()


def _publisher(port: int, close_after_ms: int, pub_done, out) -> None:
    import zenoh
    s = open_session(ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"], block_close_after_ms=close_after_ms))
    token = s.liveliness().declare_token("bp/alive/p")
    pub = declare_publisher(s, "bp/data")  # BLOCK + RELIABLE
    assert pub.congestion_control == zenoh.CongestionControl.BLOCK
    time.sleep(1.0)
    sent, longest = 0, 0.0
    t0 = time.monotonic()
    while time.monotonic() - t0 < PUBLISH_S:
        t = time.monotonic()
        pub.put(bytes(PAYLOAD))
        longest = max(longest, time.monotonic() - t)
        sent += 1
    time.sleep(2.0)
    out.put(("pub", sent, longest))
    token.undeclare()
    pub_done.set()
    s.close()


def _start(close_after_ms: int):
    """One subscriber and one publisher on their own port; the two scenarios run side by side
    (both mostly wait on the stall), which halves the module's wall clock."""
    ctx = spawn_context()
    port, ready, pub_done, out = _free_port(), ctx.Event(), ctx.Event(), ctx.Queue()
    sub = ctx.Process(target=_subscriber, args=(port, ready, pub_done, out), daemon=True)
    sub.start()
    assert ready.wait(15.0), "subscriber did not start"
    pub = ctx.Process(target=_publisher, args=(port, close_after_ms, pub_done, out), daemon=True)
    pub.start()
    # the events go back too: a child rebuilds them from their names, which vanish with the
    # parent's objects (start() drops its own reference to the args)
    return (pub, sub), out, (ready, pub_done)


def _collect(procs, out, _events) -> tuple[int, float, int, list[str]]:
    res = {}
    for _ in range(2):
        tag, *rest = out.get(timeout=PUBLISH_S + STALL_S + 30.0)
        res[tag] = rest
    for p in procs:
        p.join(timeout=10)
        if p.is_alive():
            p.kill()
    (sent, longest), (got, alive) = res["pub"], res["sub"]
    return sent, longest, got, alive


ZENOH_DEFAULT_CLOSE_MS = 5_000  # zenoh's own wait_before_close


@pytest.fixture(scope="module")
def stalled_runs() -> dict[str, tuple[int, float, int, list[str]]]:
    started = {"ours": _start(ZenohConfig().block_close_after_ms), "zenoh": _start(ZENOH_DEFAULT_CLOSE_MS)}
    return {name: _collect(*run) for name, run in started.items()}


def test_default_block_close_keeps_the_session_and_every_message(stalled_runs):
    assert ZenohConfig().settings()["transport/link/tx/queue/congestion_control/block/wait_before_close"] == 60_000_000
    sent, longest, got, alive = stalled_runs["ours"]
    assert longest > 5.0, "the stall did not hold the publisher: the test proves nothing"
    assert got == sent, f"{sent - got} of {sent} messages lost"
    # one token for the whole run (its DELETE is the publisher's own undeclare at the end)
    assert alive.count("SampleKind.PUT") == 1, f"the publisher's session was closed and reopened: {alive}"


def test_control_zenohs_default_closes_the_session_and_loses_messages(stalled_runs):
    sent, longest, got, alive = stalled_runs["zenoh"]
    assert longest == pytest.approx(ZENOH_DEFAULT_CLOSE_MS / 1000, abs=1.0)
    assert alive.count("SampleKind.PUT") >= 2 and got < sent  # closed, reopened, messages lost


def test_block_close_after_must_be_positive():
    with pytest.raises(ValueError, match="block_close_after_ms"):
        ZenohConfig(block_close_after_ms=0).settings()
    assert "transport/link/tx/queue/congestion_control/block/wait_before_close" not in \
        ZenohConfig(block_close_after_ms=None).settings()


def _stalled_subscriber(port: int, ready, out) -> None:
    s = open_session(ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"]))
    got: list[bytes] = []

    def on_data(sample) -> None:
        if not got:
            time.sleep(2.0)  # every later put waits in the publisher's queue meanwhile
        got.append(sample.payload.to_bytes()[:4])

    s.declare_subscriber("bp/copy", on_data)
    ready.set()
    time.sleep(7.0)
    out.put(got)
    s.close()


def _overwriting_publisher(port: int) -> None:
    import ctypes
    import sys
    s = open_session(ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"]))
    pub = declare_publisher(s, "bp/copy")
    time.sleep(1.0)
    for i in range(5):
        payload = bytes([i]) * 20_000
        pub.put(payload)
        # what the bytes object held is overwritten once put returned (CPython layout: the data
        # ends one NUL byte before the object does)
        ctypes.memset(id(payload) + sys.getsizeof(payload) - len(payload) - 1, 0xEE, 4)
        assert payload[:4] == b"\xee" * 4
    time.sleep(4.0)
    s.close()


def test_put_copies_the_payload_before_it_returns():
    """The premise of the undecodable-payload analysis (docs/distributed.md): what a put sends
    no longer depends on the Python object once put has returned, even while the message still
    waits in the queue behind a stalled subscriber. Holding payloads after put cannot help."""
    ctx = spawn_context()
    port, ready, out = _free_port(), ctx.Event(), ctx.Queue()
    sub = ctx.Process(target=_stalled_subscriber, args=(port, ready, out), daemon=True)
    sub.start()
    assert ready.wait(15.0)
    pub = ctx.Process(target=_overwriting_publisher, args=(port,), daemon=True)
    pub.start()
    pub.join(timeout=30)
    got = out.get(timeout=30)
    sub.join(timeout=10)
    assert got == [bytes([i]) * 4 for i in range(5)]
