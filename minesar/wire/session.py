"""Zenoh sessions and QoS for MineSAR (the only module of minesar.wire importing zenoh).

Fork safety: a Zenoh session owns runtime threads and sockets and does not survive
``fork``. Open sessions only in processes started with the ``spawn`` context
(`spawn_context()`), never in a parent that later forks workers, and never use a
session inherited through fork.

Payloads: a sample's payload (and a reply's ``ok.payload``) is ``zenoh.ZBytes``:
call ``.to_bytes()`` (or use `payload_bytes`) before handing it to a decoder.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import time
from dataclasses import dataclass, field
from typing import Any, Iterable

import zenoh

MODES = ("peer", "client", "router")


@dataclass
class ZenohConfig:
    """What a MineSAR process needs from Zenoh.

    The learner listens (``listen=["tcp/127.0.0.1:7447"]``); actors connect
    (``connect=["tcp/HOST:7447"]``). With ``listen`` empty the session listens nowhere
    (zenoh's peer default would be ``tcp/[::]:0``, every interface).

    Authentication (zenoh usrpwd): a listener sets ``auth_dictionary_file`` (lines of
    ``user:password`` it accepts); a connecting node gives its own credentials as
    ``user``/``password`` or as ``auth_credentials_file`` (one ``user:password`` line,
    read when the session opens, so the password stays off command lines and out of
    config dumps). TLS: endpoints ``tls/HOST:PORT``; ``tls_root_ca`` verifies the other
    side; ``tls_cert``/``tls_key`` are this node's certificate and key (used to listen,
    and to connect when ``mtls``); ``mtls`` makes a listener require client certificates.
    ``overrides`` are raw ``insert_json5`` pairs (key -> JSON value) applied last.
    """

    mode: str = "peer"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    gossip: bool | None = False          # None: zenoh's default
    auth_dictionary_file: str | None = None
    auth_credentials_file: str | None = None
    user: str | None = None
    password: str | None = field(default=None, repr=False)
    tls_root_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    mtls: bool = False
    connect_timeout_ms: int | None = None       # zenoh "connect/timeout_ms" (-1: forever)
    connect_exit_on_failure: bool | None = None  # zenoh "connect/exit_on_failure"
    lease_ms: int | None = None                 # zenoh "transport/link/tx/lease"
    # Off: zenoh 1.10.2's shared-memory transport optimisation (on by default: messages over 3 KB
    # between peers on one host go through a 16 MiB pool of the sender) leaves ~20 MB in the
    # receiver for every sender session that published, never freed when the sender goes: the
    # learner grew by ~20 MB per actor restart (the soaks' MB/min). Measured in docs/distributed.md
    # ("Memory over time"); experiments/zenoh_session_churn.py. None: zenoh's default.
    shared_memory: bool | None = False          # zenoh "transport/shared_memory/enabled"
    # How long a BLOCK put may wait for room before zenoh closes the whole transport (its
    # default, 5 s, is shorter than a busy learner's pause on 2 cores: the 30-minute soak saw
    # actors' sessions closed and reopened, and what their queues and sockets held lost).
    # BLOCK is how MineSAR holds an actor while the learner catches up, so allow a minute; a
    # dead peer is still noticed by the lease (10 s) and by TCP.
    block_close_after_ms: int | None = 60_000   # zenoh ".../congestion_control/block/wait_before_close"
    # The largest message zenoh reassembles from fragments (its default, 1 GiB, is memory a peer
    # can make a receiver allocate per message before any MineSAR check runs). None: zenoh's.
    rx_max_message_bytes: int | None = None     # zenoh "transport/link/rx/max_message_size"
    max_sessions: int | None = None             # zenoh "transport/unicast/max_sessions" (default 1000)
    overrides: dict[str, Any] = field(default_factory=dict)

    def settings(self) -> dict[str, Any]:
        """The ``insert_json5`` key/value pairs this config stands for (password included)."""
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode {self.mode!r} not in {MODES}")
        s: dict[str, Any] = {
            "mode": self.mode,
            "listen/endpoints": list(self.listen),
            "connect/endpoints": list(self.connect),
            "scouting/multicast/enabled": bool(self.multicast_scouting),
        }
        if self.gossip is not None:
            s["scouting/gossip/enabled"] = bool(self.gossip)
        user, password = self.user, self.password
        if self.auth_credentials_file:
            user, password = read_credentials(self.auth_credentials_file)
        if (user is None) != (password is None):
            raise ValueError("zenoh usrpwd auth needs both user and password")
        if user is not None:
            s["transport/auth/usrpwd/user"] = user
            s["transport/auth/usrpwd/password"] = password
        if self.auth_dictionary_file:
            _need_file(self.auth_dictionary_file, "auth_dictionary_file")
            s["transport/auth/usrpwd/dictionary_file"] = self.auth_dictionary_file
        tls = "transport/link/tls/"
        if self.tls_root_ca:
            s[tls + "root_ca_certificate"] = _need_file(self.tls_root_ca, "tls_root_ca")
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ValueError("TLS needs both tls_cert and tls_key")
        if self.tls_cert:
            _need_file(self.tls_cert, "tls_cert")
            _need_file(self.tls_key, "tls_key")  # type: ignore[arg-type]
            s[tls + "listen_certificate"] = self.tls_cert
            s[tls + "listen_private_key"] = self.tls_key
            if self.mtls:
                s[tls + "connect_certificate"] = self.tls_cert
                s[tls + "connect_private_key"] = self.tls_key
        if self.mtls:
            if not (self.tls_root_ca and self.tls_cert):
                raise ValueError("mTLS needs tls_root_ca, tls_cert and tls_key")
            s[tls + "enable_mtls"] = True
        if self.connect_timeout_ms is not None:
            s["connect/timeout_ms"] = int(self.connect_timeout_ms)
        if self.connect_exit_on_failure is not None:
            s["connect/exit_on_failure"] = bool(self.connect_exit_on_failure)
        if self.lease_ms is not None:
            s["transport/link/tx/lease"] = int(self.lease_ms)
        if self.block_close_after_ms is not None:
            if self.block_close_after_ms <= 0:
                raise ValueError(f"block_close_after_ms: must be > 0, got {self.block_close_after_ms}")
            s["transport/link/tx/queue/congestion_control/block/wait_before_close"] = int(self.block_close_after_ms) * 1000
        if self.rx_max_message_bytes is not None:
            if self.rx_max_message_bytes <= 0:
                raise ValueError(f"rx_max_message_bytes: must be > 0, got {self.rx_max_message_bytes}")
            s["transport/link/rx/max_message_size"] = int(self.rx_max_message_bytes)
        if self.max_sessions is not None:
            if self.max_sessions <= 0:
                raise ValueError(f"max_sessions: must be > 0, got {self.max_sessions}")
            s["transport/unicast/max_sessions"] = int(self.max_sessions)
        if self.shared_memory is not None:
            s["transport/shared_memory/enabled"] = bool(self.shared_memory)
        s.update(self.overrides)
        return s


def _need_file(path: str, what: str) -> str:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{what}: no file {path!r}")
    return path


def read_credentials(path: str) -> tuple[str, str]:
    """Read ``user:password`` from the first non-empty, non-comment line of ``path``."""
    with open(_need_file(path, "auth_credentials_file"), encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if line and not line.startswith("#"):
                user, sep, password = line.partition(":")
                if not sep or not user or not password:
                    break
                return user, password
    raise ValueError(f"{path}: want a line 'user:password'")


def build_config(cfg: ZenohConfig) -> zenoh.Config:
    """A ``zenoh.Config`` built from the defaults plus ``cfg.settings()``."""
    zc = zenoh.Config()
    for key, value in cfg.settings().items():
        zc.insert_json5(key, json.dumps(value))
    return zc


def open_session(cfg: ZenohConfig) -> zenoh.Session:
    """Open a session (only in a ``spawn``-started process; see the module doc)."""
    return zenoh.open(build_config(cfg))


def spawn_context() -> multiprocessing.context.SpawnContext:
    """The multiprocessing context every process that opens a session must come from."""
    return multiprocessing.get_context("spawn")


def declare_publisher(session: zenoh.Session, key: str, reliable: bool = True, *,
                      express: bool = False, priority: zenoh.Priority | None = None,
                      latest_only: bool = False) -> zenoh.Publisher:
    """A publisher with explicit QoS.

    ``reliable=True`` (trajectories): ``CongestionControl.BLOCK`` and
    ``Reliability.RELIABLE`` (zenoh-python's DEFAULT is DROP, which loses large
    fragmented messages under load). ``reliable=False`` (stats): DROP + BEST_EFFORT.
    ``latest_only=True`` (weights: each message replaces the last, to many subscribers):
    RELIABLE but DROP where one subscriber's queue is full, so a subscriber that stops reading
    (a frozen host) cannot hold the put, and with it every other subscriber and the caller,
    for ``block_close_after_ms``; what it missed, the next message or a query gives it.
    """
    if latest_only:
        cc, rel = zenoh.CongestionControl.DROP, zenoh.Reliability.RELIABLE
    elif reliable:
        cc, rel = zenoh.CongestionControl.BLOCK, zenoh.Reliability.RELIABLE
    else:
        cc, rel = zenoh.CongestionControl.DROP, zenoh.Reliability.BEST_EFFORT
    kw: dict[str, Any] = {"congestion_control": cc, "reliability": rel, "express": express}
    if priority is not None:
        kw["priority"] = priority
    # put copies the payload into zenoh's memory before it returns (zenoh-python's ZBytes from
    # bytes; tests/wire/test_zenoh_backpressure.py), so nothing needs to keep the bytes alive after it
    return session.declare_publisher(key, **kw)


def payload_bytes(sample_or_zbytes: Any) -> bytes:
    """``bytes`` of a ``Sample``'s payload, a ``Reply``'s ok payload, or a ``ZBytes``."""
    obj = sample_or_zbytes
    if isinstance(obj, zenoh.Reply):
        if obj.ok is None:
            raise ValueError("zenoh reply is an error")
        obj = obj.ok
    if isinstance(obj, zenoh.Sample):
        obj = obj.payload
    if isinstance(obj, zenoh.ZBytes):
        return obj.to_bytes()
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj)
    raise TypeError(f"no payload in {type(obj).__name__}")


def reply_bytes(query: zenoh.Query, key: str, data: bytes) -> None:
    """Answer a query (the learner's latest weights: ``LearnerService._on_query``) the one way
    MineSAR replies: ``CongestionControl.DROP``, set here rather than left to zenoh's default.

    DROP, not BLOCK: a querier that stops reading (a frozen host) must not hold the learner's
    Zenoh thread; an actor that misses a reply asks again after its pacing wait, as it does for
    weights puts, which are DROP too (docs/distributed.md, *Bounds*). A reply has no reliability
    setting of its own in zenoh: it travels on the transport the query came in on (reliable).
    """
    query.reply(key, data, congestion_control=zenoh.CongestionControl.DROP)


def get_latest(session: zenoh.Session, key: str, timeout: float = 5.0) -> bytes | None:
    """Query ``key`` (e.g. ``weights_key(run_id)``) and return the first ok reply's bytes,
    or ``None`` when nothing answers within ``timeout`` seconds."""
    replies: Iterable[zenoh.Reply] = session.get(
        key, timeout=timeout, congestion_control=zenoh.CongestionControl.BLOCK,
        target=zenoh.QueryTarget.BEST_MATCHING)
    for reply in replies:
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
    return None


def wait_connected(session: zenoh.Session, timeout: float = 5.0, poll: float = 0.02) -> bool:
    """True once the session has a transport to any peer or router, False after ``timeout``.

    In peer mode a failed connect (e.g. wrong usrpwd credentials) does not make
    ``open_session`` fail: the session opens and keeps retrying, unconnected.
    """
    end = time.monotonic() + timeout
    while True:
        info = session.info
        if info.peers_zid() or info.routers_zid():
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(poll)


def wait_matching(publisher: zenoh.Publisher, timeout: float = 5.0, poll: float = 0.02) -> bool:
    """True once a subscriber matches ``publisher``, False after ``timeout``."""
    end = time.monotonic() + timeout
    while True:
        if publisher.matching_status.matching:
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(poll)
