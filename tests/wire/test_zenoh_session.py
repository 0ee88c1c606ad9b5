"""minesar.wire.session over real Zenoh sessions on loopback.

Every session lives in a process started with the spawn context (a Zenoh session
does not survive fork); this pytest process only orchestrates through queues.
Multicast scouting is off, endpoints are tcp/tls on 127.0.0.1 with free ports,
and every wait is bounded.
"""
from __future__ import annotations

import os
import queue
import shutil
import signal
import socket
import subprocess
import time
import traceback

import numpy as np
import pytest
import zenoh

from minesar.segment import EpisodeStat, Segment
from minesar.sim.spec import ACTION_SPECS, OBS_DIM
from minesar.wire import (
    AgentWeights,
    ObsNorm,
    decode_segment,
    decode_status,
    decode_weights,
    encode_segment,
    encode_status,
    encode_weights,
    topics,
)
from minesar.wire.messages import net_layout
from minesar.wire.session import (
    ZenohConfig,
    build_config,
    declare_publisher,
    get_latest,
    open_session,
    payload_bytes,
    reply_bytes,
    spawn_context,
    wait_connected,
    wait_matching,
)

RUN = "zt-run"
CHILD_DEADLINE = 20.0   # a child exits on its own after this long, whatever happens
WAIT = 10.0             # the longest the parent waits for one expected event


# ------------------------------------------------------------------ shared builders
def make_segment(t: int, agent: str = "uav", seed: int = 0) -> Segment:
    rng = np.random.default_rng(seed)
    d, spec = OBS_DIM[agent], ACTION_SPECS[agent]
    acts = (rng.uniform(-1, 1, (t, spec.dim)).astype(np.float32) if spec.is_continuous
            else rng.integers(0, spec.dim, t))
    return Segment(agent, rng.standard_normal((t, d)).astype(np.float32), acts,
                   rng.standard_normal(t).astype(np.float32), rng.standard_normal(t).astype(np.float32),
                   rng.random(t) < 0.01, rng.random(t) < 0.01, rng.standard_normal((t, d)).astype(np.float32),
                   policy_version=5, stage=1, episodes=[EpisodeStat(agent, 3.0, 40, False, True, False, False)])


def make_weights(version: int) -> bytes:
    rng = np.random.default_rng(version)
    d = OBS_DIM["uav"]
    kw = {"obs_dim": d, "action_kind": "continuous", "action_dim": ACTION_SPECS["uav"].dim, "hidden": 64,
          "layers": 2}
    net = {k: rng.standard_normal(shape).astype(np.float32) for k, shape in net_layout("uav", kw).items()}
    net["value_head.bias"] = np.full(2, version, np.float32)
    w = AgentWeights(net=net, net_kwargs=kw,
                     obs_norm=ObsNorm(np.zeros(d, np.float32), np.ones(d, np.float32), float(version)))
    return encode_weights(RUN, version, 1, {"uav": w})


# ------------------------------------------------------------------ child processes
def _child(role: str, name: str, cfg: dict, args: dict, out, cmd) -> None:
    def put(tag, *payload):
        out.put((name, tag, *payload))
    try:
        ROLES[role](ZenohConfig(**cfg), args, put, cmd)
    except BaseException:
        put("error", traceback.format_exc())


def _poll_cmd(cmd):
    try:
        return cmd.get_nowait()
    except queue.Empty:
        return None


def _role_learner(cfg, args, put, cmd):
    s = open_session(cfg)
    traj = s.declare_subscriber(topics.traj_sub_key(RUN))
    stats = s.declare_subscriber(topics.stats_sub_key(RUN))
    alive = s.liveliness().declare_subscriber(topics.alive_sub_key(RUN), history=True)
    wkey = topics.weights_key(RUN)
    queryable = s.declare_queryable(wkey)
    wpub = declare_publisher(s, wkey)
    latest = None
    put("ready")
    end = time.monotonic() + CHILD_DEADLINE
    while time.monotonic() < end:
        busy = False
        for sub, tag in ((traj, "traj"), (stats, "stats")):
            smp = sub.try_recv()
            if smp is not None:
                busy = True
                put(tag, str(smp.key_expr), payload_bytes(smp))
        smp = alive.try_recv()
        if smp is not None:
            busy = True
            kind = "put" if smp.kind == zenoh.SampleKind.PUT else "delete"
            put("alive", kind, topics.parse_actor_key(smp.key_expr, RUN, kind="alive"))
        q = queryable.try_recv()
        if q is not None:
            busy = True
            if latest is not None:
                reply_bytes(q, wkey, latest)
            put("query", latest is not None)
            del q  # finalises the query
        c = _poll_cmd(cmd)
        if c == "stop":
            break
        if c is not None:
            _, latest, wait = c
            matched = wait_matching(wpub, 5.0) if wait else wpub.matching_status.matching
            wpub.put(latest)
            put("published", matched)
        if not busy:
            time.sleep(0.005)
    s.close()


def _role_traj_actor(cfg, args, put, cmd):
    s = open_session(cfg)
    pub = declare_publisher(s, topics.traj_key(RUN, "uav", args["actor_id"]))
    put("qos", pub.congestion_control == zenoh.CongestionControl.BLOCK,
        pub.reliability == zenoh.Reliability.RELIABLE)
    matched = wait_matching(pub, 5.0)
    data = encode_segment(RUN, args["actor_id"], make_segment(args["t"]))
    pub.put(data)
    put("sent", matched, len(data))
    _wait_stop(cmd)
    s.close()


def _role_weights_actor(cfg, args, put, cmd):
    s = open_session(cfg)
    connected = wait_connected(s, 5.0)
    key = topics.weights_key(RUN)
    put("latest", connected, get_latest(s, key, timeout=5.0))
    sub = s.declare_subscriber(key)
    put("subscribed")
    end = time.monotonic() + CHILD_DEADLINE
    while time.monotonic() < end and _poll_cmd(cmd) != "stop":
        smp = sub.try_recv()
        if smp is None:
            time.sleep(0.005)
        else:
            put("weights", payload_bytes(smp))
    s.close()


def _role_alive_actor(cfg, args, put, cmd):
    s = open_session(cfg)
    token = s.liveliness().declare_token(topics.alive_key(RUN, args["actor_id"]))
    put("declared")
    _wait_stop(cmd)
    del token
    s.close()


def _role_status_actor(cfg, args, put, cmd):
    """Open (it may fail), wait for a link, publish one status, report what happened."""
    try:
        s = open_session(cfg)
    except Exception as e:  # zenoh.ZError
        put("open_failed", f"{type(e).__name__}: {e}")
        return
    connected = wait_connected(s, args.get("connect_wait", 5.0))
    pub = declare_publisher(s, topics.stats_key(RUN, args["actor_id"]))
    matched = wait_matching(pub, 3.0 if connected else 0.3)
    pub.put(encode_status(RUN, args["actor_id"], env_steps=10, episodes=1, sps=5.0, policy_version=0))
    put("status_sent", connected, matched)
    _wait_stop(cmd, 3.0)
    s.close()


def _wait_stop(cmd, limit: float = CHILD_DEADLINE) -> None:
    try:
        cmd.get(timeout=limit)
    except queue.Empty:
        pass


ROLES = {"learner": _role_learner, "traj_actor": _role_traj_actor, "weights_actor": _role_weights_actor,
         "alive_actor": _role_alive_actor, "status_actor": _role_status_actor}


# ------------------------------------------------------------------ parent side
def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Harness:
    def __init__(self) -> None:
        self.ctx = spawn_context()
        self.procs: dict[str, tuple] = {}   # name -> (process, cmd queue, out queue)
        self.seen: list[tuple] = []

    def start(self, role: str, name: str, cfg: dict, **args):
        # One out queue per child: a child killed while its feeder thread holds a shared
        # queue's write lock would block every other writer forever.
        cmd, out = self.ctx.Queue(), self.ctx.Queue()
        p = self.ctx.Process(target=_child, args=(role, name, cfg, args, out, cmd), daemon=True)
        p.start()
        self.procs[name] = (p, cmd, out)
        return p

    def _poll(self, timeout: float):
        end = time.monotonic() + timeout
        while True:
            for _, _, out in self.procs.values():
                try:
                    return out.get_nowait()
                except queue.Empty:
                    pass
            if time.monotonic() >= end:
                raise queue.Empty
            time.sleep(0.005)

    def send(self, name: str, msg) -> None:
        self.procs[name][1].put(msg)

    def _get(self, timeout: float):
        item = self._poll(timeout)
        if item[1] == "error":
            pytest.fail(f"child {item[0]} failed:\n{item[2]}")
        self.seen.append(item)
        return item

    def expect(self, name: str, tag: str, timeout: float = WAIT) -> tuple:
        """The first not yet consumed item (name, tag, ...) within timeout."""
        for i, item in enumerate(self.seen):
            if item[0] == name and item[1] == tag:
                return self.seen.pop(i)[2:]
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                alive = {n: (p.is_alive(), p.exitcode) for n, (p, _, _) in self.procs.items()}
                pytest.fail(f"no {tag!r} from {name!r} within {timeout}s; saw {[s[:2] for s in self.seen]};"
                            f" (alive, exitcode): {alive}")
            try:
                item = self._get(min(left, 0.25))
            except queue.Empty:
                proc = self.procs[name][0] if name in self.procs else None
                if proc is not None and not proc.is_alive():
                    try:  # whatever it sent before exiting is already in the pipe
                        item = self._get(0.5)
                    except queue.Empty:
                        pytest.fail(f"child {name!r} exited ({proc.exitcode}) without sending {tag!r}")
                else:
                    continue
            if item[0] == name and item[1] == tag:
                self.seen.pop()
                return item[2:]

    def drain(self, seconds: float) -> list[tuple]:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self._get(left)
            except queue.Empty:
                pass
        return self.seen

    def close(self) -> None:
        for p, cmd, _ in self.procs.values():
            if p.is_alive():
                cmd.put("stop")
        end = time.monotonic() + 5.0
        while time.monotonic() < end and any(p.is_alive() for p, _, _ in self.procs.values()):
            try:  # keep draining so no child blocks flushing its queue at exit
                self._poll(0.05)
            except queue.Empty:
                pass
        for p, _, _ in self.procs.values():
            if p.is_alive():
                p.kill()
            p.join(2.0)


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.close()


def listen(port: int, **kw) -> dict:
    return dict(listen=[f"tcp/127.0.0.1:{port}"], **kw)


def connect(port: int, **kw) -> dict:
    return dict(connect=[f"tcp/127.0.0.1:{port}"], **kw)


# ------------------------------------------------------------------ config (no session)
def test_config_keys(tmp_path):
    d = tmp_path / "users.txt"
    d.write_text("alice:secret\n")
    cred = tmp_path / "me.txt"
    cred.write_text("# mine\nbob:pw:with:colons\n")
    cfg = ZenohConfig(mode="client", listen=[], connect=["tcp/10.0.0.1:7447"], auth_dictionary_file=str(d),
                      auth_credentials_file=str(cred), connect_timeout_ms=2000, lease_ms=3000)
    s = cfg.settings()
    assert s["mode"] == "client" and s["scouting/multicast/enabled"] is False
    assert s["scouting/gossip/enabled"] is False
    assert s["transport/auth/usrpwd/user"] == "bob" and s["transport/auth/usrpwd/password"] == "pw:with:colons"
    zc = build_config(cfg)
    import json
    get = lambda k: json.loads(zc.get_json(k))  # noqa: E731
    assert get("listen/endpoints") == [] and get("connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert get("scouting/multicast/enabled") is False
    assert get("transport/auth/usrpwd/dictionary_file") == str(d)
    assert get("transport/auth/usrpwd/user") == "bob"
    assert get("connect/timeout_ms") == 2000 and get("transport/link/tx/lease") == 3000
    assert "pw:with" not in repr(ZenohConfig(user="u", password="pw:with"))
    with pytest.raises(ValueError):
        ZenohConfig(user="u").settings()
    with pytest.raises(ValueError):
        ZenohConfig(mode="router2").settings()
    with pytest.raises(ValueError):
        ZenohConfig(tls_cert=str(d)).settings()
    with pytest.raises(ValueError):
        ZenohConfig(mtls=True).settings()
    with pytest.raises(FileNotFoundError):
        ZenohConfig(auth_dictionary_file=str(tmp_path / "none")).settings()
    assert spawn_context().get_start_method() == "spawn"


# ------------------------------------------------------------------ sessions
def test_large_traj_block_reliable(h):
    port = free_port()
    h.start("learner", "L", listen(port))
    h.expect("L", "ready")
    h.start("traj_actor", "A", connect(port), actor_id="actor-1", t=7000)
    assert h.expect("A", "qos") == (True, True)  # BLOCK, RELIABLE
    matched, size = h.expect("A", "sent")
    assert matched and size > 2_000_000
    key, data = h.expect("L", "traj")
    assert len(data) == size
    agent, actor_id = topics.parse_traj_key(key, RUN)
    aid, seg = decode_segment(data, RUN, actor_id=actor_id, agent=agent)
    want = make_segment(7000)
    assert (aid, seg.agent, len(seg), seg.policy_version) == ("actor-1", "uav", 7000, 5)
    for name in ("obs", "actions", "logp", "rewards", "terminated", "truncated", "next_obs"):
        assert getattr(seg, name).tobytes() == getattr(want, name).tobytes(), name
    assert seg.episodes == want.episodes


def test_latest_weights_queryable_for_late_actor(h):
    port = free_port()
    h.start("learner", "L", listen(port))
    h.expect("L", "ready")
    for v in (1, 2):  # published before any actor exists: nobody gets them live
        h.send("L", ("weights", make_weights(v), False))
        assert h.expect("L", "published") == (False,)
    h.start("weights_actor", "A", connect(port))
    connected, latest = h.expect("A", "latest")
    assert connected and latest is not None
    msg = decode_weights(latest, RUN)
    assert msg.version == 2 and msg.agents["uav"].net["value_head.bias"][0] == 2.0
    assert h.expect("L", "query") == (True,)
    h.expect("A", "subscribed")
    h.send("L", ("weights", make_weights(3), True))
    assert h.expect("L", "published") == (True,)
    (data,) = h.expect("A", "weights")
    assert data == make_weights(3)
    assert decode_weights(data, RUN).version == 3


def test_liveliness_token_disappears_on_sigkill(h):
    port = free_port()
    h.start("learner", "L", listen(port))
    h.expect("L", "ready")
    actor = h.start("alive_actor", "A", connect(port), actor_id="actor-7")
    h.expect("A", "declared")
    assert h.expect("L", "alive") == ("put", "actor-7")
    os.kill(actor.pid, signal.SIGKILL)
    t0 = time.monotonic()
    assert h.expect("L", "alive", timeout=12.0) == ("delete", "actor-7")
    assert time.monotonic() - t0 < 12.0


def test_usrpwd_auth(h, tmp_path):
    """zenoh 1.10: with a wrong or no password a *peer* still opens its session but gets
    no link (nothing is delivered); a *client* fails to open."""
    users = tmp_path / "users.txt"
    users.write_text("alice:s3cret\ncarol:pw2\n")
    cred = tmp_path / "carol.txt"
    cred.write_text("carol:pw2\n")
    port = free_port()
    h.start("learner", "L", listen(port, auth_dictionary_file=str(users)))
    h.expect("L", "ready")
    bad = {"bad-pw": connect(port, user="alice", password="wrong"),
           "no-pw": connect(port),
           "bad-user": connect(port, user="mallory", password="s3cret")}
    for actor_id, cfg in bad.items():
        h.start("status_actor", actor_id, cfg, actor_id=actor_id, connect_wait=1.0)
    h.start("status_actor", "bad-client", connect(port, mode="client", user="alice", password="nope"),
            actor_id="bad-client")
    h.start("status_actor", "good", connect(port, user="alice", password="s3cret"), actor_id="good")
    h.start("status_actor", "good-file", connect(port, auth_credentials_file=str(cred)), actor_id="good-file")
    h.start("status_actor", "good-client", connect(port, mode="client", user="alice", password="s3cret"),
            actor_id="good-client")
    for actor_id in ("good", "good-file", "good-client"):
        assert h.expect(actor_id, "status_sent") == (True, True), actor_id
    for actor_id in bad:
        assert h.expect(actor_id, "status_sent") == (False, False), actor_id
    (err,) = h.expect("bad-client", "open_failed")
    assert "Unable to connect" in err
    received = set()
    for _ in range(3):
        key, data = h.expect("L", "stats")
        received.add(decode_status(data, RUN, actor_id=topics.parse_actor_key(key, RUN)).actor_id)
    assert received == {"good", "good-file", "good-client"}
    h.drain(1.0)
    assert not [s for s in h.seen if s[0] == "L" and s[1] == "stats"], "an unauthenticated message arrived"


def _make_pki(d) -> dict:
    script = f"""
set -e
cd {d}
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout ca.key -out ca.pem \
  -days 2 -subj /CN=minesar-test-ca
for n in server client; do
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout $n.key -out $n.csr -subj /CN=localhost
  printf 'subjectAltName=DNS:localhost,IP:127.0.0.1\\nbasicConstraints=CA:FALSE\\nkeyUsage=digitalSignature\\nextendedKeyUsage=serverAuth,clientAuth\\n' > $n.ext
  openssl x509 -req -in $n.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out $n.pem -days 2 -extfile $n.ext
done
"""
    subprocess.run(["bash", "-c", script], check=True, capture_output=True, timeout=30)
    return {k: str(d / k) for k in ("ca.pem", "server.pem", "server.key", "client.pem", "client.key")}


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI to make test certificates")
def test_mtls(h, tmp_path):
    pki = _make_pki(tmp_path)
    port = free_port()
    ep = [f"tls/localhost:{port}"]
    h.start("learner", "L", dict(listen=ep, tls_root_ca=pki["ca.pem"], tls_cert=pki["server.pem"],
                                 tls_key=pki["server.key"], mtls=True))
    h.expect("L", "ready")
    h.start("status_actor", "good", dict(connect=ep, tls_root_ca=pki["ca.pem"], tls_cert=pki["client.pem"],
                                         tls_key=pki["client.key"], mtls=True), actor_id="good")
    h.start("status_actor", "no-cert", dict(connect=ep, tls_root_ca=pki["ca.pem"]), actor_id="no-cert",
            connect_wait=1.0)
    h.start("status_actor", "no-ca", dict(connect=ep), actor_id="no-ca", connect_wait=1.0)
    assert h.expect("good", "status_sent") == (True, True)
    assert h.expect("no-cert", "status_sent") == (False, False)
    assert h.expect("no-ca", "status_sent") == (False, False)
    key, data = h.expect("L", "stats")
    assert decode_status(data, RUN).actor_id == "good"
    h.drain(1.0)
    assert not [s for s in h.seen if s[0] == "L" and s[1] == "stats"]


def test_the_learner_answers_weights_queries_with_drop_through_reply_bytes() -> None:
    """The learner's weights queryable replies through ``reply_bytes`` with congestion control
    DROP set explicitly (a querier that stops reading must not hold its Zenoh thread); before
    it has weights it does not reply."""
    from types import SimpleNamespace

    from learner.service import LearnerService

    class Query:
        def __init__(self) -> None:
            self.replies: list = []

        def reply(self, key, payload, **kw) -> None:
            self.replies.append((key, payload, kw))

    q = Query()
    LearnerService._on_query(SimpleNamespace(_latest=b"weights", run_id=RUN), q)
    assert q.replies == [(topics.weights_key(RUN), b"weights", {"congestion_control": zenoh.CongestionControl.DROP})]
    assert q.replies[0][2]["congestion_control"] != zenoh.CongestionControl.BLOCK
    q = Query()
    LearnerService._on_query(SimpleNamespace(_latest=None, run_id=RUN), q)
    assert q.replies == []
