"""The actor-learner system over Zenoh, as separate processes on loopback.

Each test starts `python -m learner` (service mode) and `python -m actors` with a tiny
config, and reads the learner's metrics.jsonl. Every wait is bounded.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
TINY = """
max_steps: {max_steps}
max_policy_lag: 4
checkpoint_every: 2
stage: {{window: {window}, threshold: {threshold}, count: {count}}}
agents:
  uav: {{buffer_size: 512, batch_size: 256, num_epoch: 1, time_horizon: 32, hidden_units: 32}}
  ugv: {{buffer_size: 512, batch_size: 256, num_epoch: 1, time_horizon: 32, hidden_units: 32}}
"""

pytestmark = pytest.mark.timeout(240)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class System:
    def __init__(self, tmp: Path, max_steps=200_000, window=10_000, threshold=5000.0, count=50):
        self.tmp = tmp
        self.port = free_port()
        self.ep = f"tcp/127.0.0.1:{self.port}"
        self.cfg = tmp / "tiny.yaml"
        self.cfg.write_text(TINY.format(max_steps=max_steps, window=window, threshold=threshold, count=count))
        self.runs = tmp / "runs"
        self.procs: list[subprocess.Popen] = []
        self.learner: subprocess.Popen | None = None

    def start_learner(self, *extra: str, resume: bool = False) -> subprocess.Popen:
        args = [PY, "-m", "learner", "--config", str(self.cfg), "--run-id", "t", "--runs-dir", str(self.runs),
                "--listen", self.ep, "--quiet", *extra] + (["--resume"] if resume else [])
        self.learner = subprocess.Popen(args, cwd=ROOT, stdout=open(self.tmp / "learner.log", "ab"),
                                        stderr=subprocess.STDOUT)
        self.procs.append(self.learner)
        return self.learner

    def start_actors(self, n=2, prefix="a", *extra: str, log="actors.log") -> subprocess.Popen:
        p = subprocess.Popen([PY, "-m", "actors", "--connect", self.ep, "--run-id", "t", "--num-actors", str(n),
                              "--envs-per-actor", "2", "--horizon", "32", "--actor-prefix", prefix,
                              "--status-every", "0.5", *extra],
                             cwd=ROOT, stdout=open(self.tmp / log, "ab"), stderr=subprocess.STDOUT)
        self.procs.append(p)
        return p

    def metrics(self) -> list[dict]:
        f = self.runs / "t" / "metrics.jsonl"
        if not f.is_file():
            return []
        return [json.loads(x) for x in f.read_text().splitlines() if x.strip()]

    def wait(self, pred, timeout=90.0, what="condition"):
        t = time.monotonic()
        while time.monotonic() - t < timeout:
            m = self.metrics()
            if m and pred(m):
                return m
            if self.learner is not None and self.learner.poll() is not None:
                break
            time.sleep(0.5)
        logs = "\n".join((self.tmp / f).read_text(errors="replace")[-3000:] for f in ("learner.log", "actors.log")
                         if (self.tmp / f).exists())
        raise AssertionError(f"timed out waiting for {what}\n{logs}")

    def seen_actors(self, lines: list[dict], alive_too: bool = True) -> set[str]:
        """Every actor the learner counted samples from (and, with alive_too, saw alive)."""
        seen: set[str] = set()
        for line in lines:
            seen |= set(line["per_actor_samples"]) | (set(line["actors"]) if alive_too else set())
        return seen

    def stop(self):
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture
def system(tmp_path):
    s = System(tmp_path)
    yield s
    s.stop()


def test_end_to_end_two_actors_and_stage_switch(tmp_path):
    sysm = System(tmp_path, window=256, threshold=-1e9, count=2)  # promote after two windows
    try:
        sysm.start_learner()
        sysm.start_actors(2, "e2e")
        # stage 2 is reached and both actors' samples reach the learner (on a loaded machine one
        # actor may start late, so this waits for both rather than checking one snapshot)
        m = sysm.wait(lambda m: len(m) >= 6 and m[-1]["stage"] == 2 and m[-1]["ugv_steps"] > 0
                      and {"e2e-0", "e2e-1"} <= sysm.seen_actors(m, alive_too=False),
                      what="stage 2 updates with samples from both actors")
        assert {"e2e-0", "e2e-1"} <= sysm.seen_actors(m, alive_too=False)
        assert m[-1]["actors_alive"] == 2
        # versions advance and every actor follows them (from its status messages)
        m = sysm.wait(lambda m: all(st["policy_version"] >= 3 for st in m[-1]["actor_status"].values())
                      and len(m[-1]["actor_status"]) == 2, what="actors at version >= 3")
        assert [x["version"] for x in m] == list(range(1, len(m) + 1))
        # Algorithm 1 (window 256, count 2): stage 2 after two windows of UAV steps, and for good
        stages = [x["stage"] for x in m]
        assert stages == sorted(stages) and m[-1]["stage"] == 2
        first2 = next(x for x in m if x["stage"] == 2)
        assert first2["uav_steps"] >= 2 * 256 and first2["stage_counter"] >= 2
    finally:
        sysm.stop()


def test_killed_actor_is_noticed_training_goes_on_and_it_rejoins(system):
    system.start_learner()
    sup = system.start_actors(2, "k")
    system.wait(lambda m: m[-1]["actors_alive"] == 2, what="two actors")
    # SIGKILL one actor process (a child of the supervisor, not its resource tracker)
    out = subprocess.run(["pgrep", "-P", str(sup.pid)], capture_output=True, text=True).stdout.split()
    actors = [int(p) for p in out if "resource_tracker" not in Path(f"/proc/{p}/cmdline").read_text(errors="ignore")]
    assert len(actors) == 2, "the supervisor has two actor children"
    os.kill(actors[0], signal.SIGKILL)
    v_kill = system.metrics()[-1]["version"]
    # liveliness notices the death, training goes on, the supervisor restarts it and it rejoins
    system.wait(lambda m: m[-1]["version"] >= v_kill + 3 and m[-1]["actors_alive"] == 2, what="rejoin")
    learner_log = (system.tmp / "learner.log").read_text()
    assert " left" in learner_log
    log = (system.tmp / "actors.log").read_text()
    assert "died" in log and "restart 1" in log
    assert learner_log.count("joined") >= 3


def test_learner_restart_with_resume_actors_reconnect(tmp_path):
    sysm = System(tmp_path, window=256, threshold=-1e9, count=2)
    try:
        sysm.start_learner()
        sysm.start_actors(2, "r")
        m = sysm.wait(lambda m: len(m) >= 4 and m[-1]["stage"] == 2, what="updates in stage 2")
        sysm.learner.send_signal(signal.SIGTERM)
        sysm.learner.wait(timeout=30)
        before = sysm.metrics()[-1]
        time.sleep(2.0)
        sysm.start_learner(resume=True)
        m = sysm.wait(lambda m: m[-1]["version"] >= before["version"] + 3 and m[-1]["actors_alive"] == 2,
                      what="training after the restart")
        after = [x for x in m if x["version"] > before["version"]]
        assert after[0]["env_steps"] > before["env_steps"]          # counters continue
        assert all(x["stage"] == 2 for x in after)                    # no stage lost
        assert after[0]["version"] == before["version"] + 1
        assert set(after[-1]["per_actor_samples"]) <= {"r-0", "r-1"}
    finally:
        sysm.stop()


_EVIL = r'''
import sys, time, numpy as np, msgpack
sys.path.insert(0, {root!r})
from minesar.wire.session import ZenohConfig, open_session, declare_publisher
from minesar.wire import encode_segment
from minesar.wire.topics import traj_key, alive_key
from minesar.segment import Segment
s = open_session(ZenohConfig(connect=[{ep!r}]))
tok = s.liveliness().declare_token(alive_key("t", "evil"))
time.sleep(1.5)
pub = declare_publisher(s, traj_key("t", "uav", "evil"))
T = 4
def seg(**kw):
    d = dict(agent="uav", obs=np.zeros((T, 34), np.float32), actions=np.zeros((T, 4), np.float32),
             logp=np.zeros(T, np.float32), rewards=np.zeros(T, np.float32), terminated=np.zeros(T, bool),
             truncated=np.zeros(T, bool), next_obs=np.zeros((T, 34), np.float32), policy_version=0, stage=1)
    d.update(kw); return Segment(**d)
good = encode_segment("t", "evil", seg())
bad = [b"\xc1garbage", good[: len(good) // 2], b"\x00" * (16 * 1024 * 1024 + 1024)]  # over our cap, under zenoh's
obj = msgpack.unpackb(good[16:], raw=False)
obj["arrays"] = dict(obj.get("arrays", {{}}))
def mutate(fn):
    from minesar.wire.frame import rewrite; return rewrite(good, fn)
def wrong_shape(o):
    a = o["arrays"]["obs"]; a["shape"] = [T, 33]; a["data"] = a["data"][: T * 33 * 4]
def nan(o):
    a = o["arrays"]["rewards"]; a["data"] = np.full(T, np.nan, np.float32).tobytes()
flipped = bytearray(good); flipped[-40] ^= 4  # one bit inside the arrays: valid msgpack, wrong CRC
bad += [mutate(wrong_shape), mutate(nan), mutate(lambda o: o.update(v=99)), bytes(flipped),
        good[16:]]  # the body alone: a schema-1 (unframed) message
for _ in range(3):
    for b in bad:
        pub.put(b)
    time.sleep(0.3)
stranger = declare_publisher(s, traj_key("t", "uav", "stranger"))  # no liveliness token
stranger.put(good)
time.sleep(2.0)
print("sent", len(bad))
'''


def test_malformed_messages_are_dropped_and_counted(system):
    system.start_learner()
    system.start_actors(1, "ok")
    system.wait(lambda m: len(m) >= 1, what="first update")
    script = system.tmp / "evil.py"
    script.write_text(_EVIL.format(root=str(ROOT), ep=system.ep))
    out = subprocess.run([PY, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert "sent" in out.stdout, out.stderr[-2000:]
    m = system.wait(lambda m: m[-1]["dropped"]["total"] >= 6 and "unknown_actor" in m[-1]["dropped"]["by_reason"],
                    what="drops counted")
    by_reason = m[-1]["dropped"]["by_reason"]
    for reason in ("header", "checksum", "too_large", "shape", "nonfinite", "schema_version", "unknown_actor"):
        assert by_reason.get(reason, 0) >= 1, (reason, by_reason)
    assert "evil" in m[-1]["dropped"]["by_sender"]
    assert system.learner.poll() is None, "the learner survives bad input"
    assert "evil" not in m[-1]["per_actor_samples"]


_MALLORY = r'''
import sys, time
sys.path.insert(0, {root!r})
from minesar.wire.security import zenoh_config
from minesar.wire.session import open_session, wait_connected
from minesar.wire import encode_status
s = open_session(zenoh_config(connect=[{ep!r}], auth_credentials={cred!r}))
assert wait_connected(s, 10.0), "mallory has no session"
s.liveliness().declare_token("minesar/t/alive/mallory-0")   # its own: allowed
s.liveliness().declare_token("minesar/t/alive/good-9")       # someone else's: refused
time.sleep(1.0)
for _ in range(5):
    s.put("minesar/t/traj/uav/good-0", b"\x00forged")        # speaking as the good actor
    s.put("minesar/t/stats/good-0", encode_status("t", "good-0", env_steps=987654321, episodes=0, sps=0.0,
                                                   policy_version=0))
    s.put("minesar/t/weights", b"\x00forged")
    s.put("minesar/t/traj/uav/mallory-0", b"\x00own")        # its own key: reaches the learner (a bad message)
    time.sleep(0.5)
print("mallory done")
'''


def test_wrong_credentials_are_refused_and_actors_are_confined_to_their_keys(system, tmp_path):
    users = tmp_path / "users.txt"
    users.write_text("good:s3cret\nmallory:pw-m\n")
    good = tmp_path / "good.txt"
    good.write_text("good:s3cret\n")
    bad = tmp_path / "bad.txt"
    bad.write_text("good:wrong\n")
    system.start_learner("--auth", str(users))
    system.start_actors(1, "good", "--auth", str(good))
    system.start_actors(1, "good-bad", "--auth", str(bad), log="bad.log")
    seen = system.seen_actors(system.wait(lambda m: len(m) >= 3, what="updates from the good actor"))
    assert "good-0" in seen and "good-bad-0" not in seen
    said = f"no session with {system.ep}: unreachable or credentials refused"
    end = time.monotonic() + 15
    while said not in (tmp_path / "bad.log").read_text() and time.monotonic() < end:
        time.sleep(0.5)
    assert said in (tmp_path / "bad.log").read_text()
    # an authenticated actor that forges another actor's keys is refused by Zenoh's access control
    cred = tmp_path / "mallory.txt"
    cred.write_text("mallory:pw-m\n")
    script = tmp_path / "mallory.py"
    script.write_text(_MALLORY.format(root=str(ROOT), ep=system.ep, cred=str(cred)))
    out = subprocess.run([PY, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert "mallory done" in out.stdout, out.stderr[-2000:]
    m = system.wait(lambda m: "mallory-0" in m[-1]["dropped"]["by_sender"], what="mallory's own bad message")
    assert "good-0" not in m[-1]["dropped"]["by_sender"], m[-1]["dropped"]
    assert all(line["actor_status"].get("good-0", {}).get("env_steps", 0) != 987654321 for line in m)
    assert not any("good-9" in line["actors"] for line in m)
    assert system.learner.poll() is None


@pytest.mark.skipif(__import__("shutil").which("openssl") is None, reason="needs the openssl CLI for test certificates")
def test_mtls_from_the_command_line(system, tmp_path):
    from tests.wire.test_zenoh_session import _make_pki
    pki = _make_pki(tmp_path)
    server = tmp_path / "server-tls.yaml"
    server.write_text(f"root_ca: {pki['ca.pem']}\ncert: {pki['server.pem']}\nkey: {pki['server.key']}\nmtls: true\n")
    client = tmp_path / "client-tls.yaml"
    client.write_text(f"root_ca: {pki['ca.pem']}\ncert: {pki['client.pem']}\nkey: {pki['client.key']}\nmtls: true\n")
    nocert = tmp_path / "nocert-tls.yaml"
    nocert.write_text(f"root_ca: {pki['ca.pem']}\n")
    system.ep = f"tls/localhost:{system.port}"
    system.start_learner("--tls", str(server))
    system.start_actors(1, "tlsok", "--tls", str(client))
    system.start_actors(1, "nocert", "--tls", str(nocert), log="nocert.log")
    seen = system.seen_actors(system.wait(lambda m: len(m) >= 3, what="updates over mTLS"))
    assert "tlsok-0" in seen and "nocert-0" not in seen


_POISONER = r'''
import sys, time, msgpack
sys.path.insert(0, {root!r})
import torch
from learner.config import default_config
from learner.ppo import AgentTrainer
from minesar.wire.policy_state import to_wire
from minesar.wire import encode_weights, decode_status
from minesar.wire.session import ZenohConfig, open_session, declare_publisher
cfg = default_config()
def weights(v):
    agents = {{}}
    for a in ("uav", "ugv"):
        ac = cfg.agents[a]; ac.hidden_units = 16; ac.curiosity_enabled = False
        agents[a] = to_wire(AgentTrainer(a, ac, cfg).policy_state(1))
    return encode_weights("t", v, 1, agents)
def poison(data, fn):
    from minesar.wire.frame import rewrite; return rewrite(data, fn)
def transpose(o):
    a = o["agents"]["uav"]["net"]["trunk.body.0.weight"]; a["shape"] = a["shape"][::-1]
# built before anything is served, so every answer goes out at once (an actor's query waits 2 s)
W1_BAD, W1, W3 = poison(weights(1), transpose), weights(1), weights(3)
W2_BAD = poison(weights(2), lambda o: o["agents"]["uav"]["net"].pop("log_std"))
queries = []
def on_query(q):
    queries.append(1)
    q.reply("minesar/t/weights", W1_BAD if len(queries) == 1 else W1)
status = []
s = open_session(ZenohConfig(listen=[{ep!r}]))
s.declare_queryable("minesar/t/weights", on_query)
s.declare_subscriber("minesar/t/traj/*/*", lambda smp: None)
s.declare_subscriber("minesar/t/stats/*", lambda smp: status.append(decode_status(smp.payload.to_bytes())))
pub = declare_publisher(s, "minesar/t/weights")
t0 = time.monotonic()
while not status and time.monotonic() - t0 < 40:
    time.sleep(0.2)
pub.put(W2_BAD)   # from the publisher
# the actor keeps only the newest message received: wait until it has dropped this one
t1 = time.monotonic()
while time.monotonic() - t1 < 30 and not (status and status[-1].extra.get("bad_weights") == 2):
    time.sleep(0.2)
pub.put(W3)
t2 = time.monotonic()
while time.monotonic() - t2 < 30 and not (status and status[-1].policy_version == 3):
    time.sleep(0.2)
last = status[-1]
print("RESULT", len(queries), last.policy_version, last.extra.get("bad_weights"), flush=True)
s.close()
'''


def test_poisoned_weights_from_queryable_and_publisher_are_dropped(tmp_path):
    """A real actor process: the first queryable answer and a published message carry weights
    that do not fit the network; the actor drops both, keeps going and adopts the next good one."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    script = tmp_path / "poisoner.py"
    script.write_text(_POISONER.format(root=str(ROOT), ep=ep))
    learner = subprocess.Popen([PY, str(script)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(1.0)
    log = open(tmp_path / "actor.log", "wb")
    actor = subprocess.Popen([PY, "-m", "actors", "--connect", ep, "--run-id", "t", "--num-actors", "1",
                              "--envs-per-actor", "1", "--horizon", "16", "--actor-prefix", "p", "--no-restart",
                              "--status-every", "0.5"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    try:
        out, _ = learner.communicate(timeout=130)
    finally:
        actor.send_signal(signal.SIGTERM)
        actor.wait(timeout=20)
    result = [line for line in out.splitlines() if line.startswith("RESULT")]
    assert result, out[-3000:] + (tmp_path / "actor.log").read_text()[-3000:]
    _, queries, version, bad = result[0].split()
    assert int(queries) >= 2 and int(version) == 3 and int(bad) == 2, result
    text = (tmp_path / "actor.log").read_text()
    assert "dropped a weights message (shape" in text and "(missing_tensor" in text
    assert "died" not in text and "Traceback" not in text


def test_actors_take_the_env_from_the_learner_and_contradicting_flags_are_refused(system):
    """The env travels with the run: an actor with no env flag steps the learner's env (here
    obstacles randomised, as the learner's flag says); one whose flag contradicts it exits 2
    with the difference named, and its supervisor does not restart it."""
    system.start_learner("--randomize-obstacles")
    system.start_actors(1, "ok")
    system.wait(lambda m: m[-1]["env_steps"] > 0 and m[-1].get("randomize_obstacles"), what="training")
    system.wait(lambda m: any(s.get("randomize_obstacles") and not s.get("randomize_mine")
                              for s in (m[-1].get("actor_status") or {}).values()),
                what="the actor's status to report the learner's env")
    refused = system.start_actors(1, "bad", "--no-randomize", log="bad.log")
    assert refused.wait(timeout=90) == 2
    log = (system.tmp / "bad.log").read_text()
    assert "contradict the learner's run" in log and "randomize='none'" in log and "'obstacles'" in log
    assert "restart 1" not in log
