"""Hostile peers against a real learner service and a real actor over Zenoh (issue 18, item 4).

One learner (`LearnerService`, small nets, small bounds) and one actor (`actors.actor`) train on
loopback for the whole module (scouting off, every session in a spawned process). Each case
starts one attacker process, bounded in time and count, and then checks that the learner is
still up, its RSS grew less than a bound, its counters name the reason, and training goes on
(new updates after the attack). The floods are scaled down to fit the test's time (the
full-size flood of 2.5 GB is `experiments/flood.py`).
"""
from __future__ import annotations

import json
import logging
import socket
import time
from pathlib import Path

import psutil
import pytest

from minesar.wire.session import spawn_context

pytestmark = pytest.mark.timeout(200)
RUN = "hostile"
GRACE_S = 2.0
BOUNDS = dict(held_max_bytes=8 * 2**20, held_max_actors=16, max_actors=32, status_max_actors=32,
              unknown_actor_grace_s=GRACE_S)
RSS_SLACK_MB = 120.0  # allocator and zenoh buffers on top of the bounds: far below the floods' size


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- the system under attack
def _learner(port: int, run_dir: str, log_path: str, seconds: float) -> None:
    import dataclasses

    import torch
    torch.set_num_threads(1)
    logging.basicConfig(filename=log_path, level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from learner.config import default_config
    from learner.service import LearnerService, ServiceOptions
    base = default_config()
    # paper-sized nets (weights ~0.6 MB, so a stalled subscriber fills its socket in seconds), tiny buffers
    agents = {a: dataclasses.replace(c, buffer_size=256, batch_size=128, num_epoch=1, time_horizon=32,
                                     curiosity_enabled=False) for a, c in base.agents.items()}
    cfg = dataclasses.replace(base, agents=agents, max_policy_lag=1000)
    svc = LearnerService(cfg, run_dir, ServiceOptions(listen=f"tcp/127.0.0.1:{port}", run_id=RUN, quiet=True,
                                                      tensorboard=False, **BOUNDS))
    svc.run(max_wall_s=seconds)


def _actor(port: int) -> None:
    from actors.actor import ActorOptions, actor_main
    actor_main(ActorOptions(actor_id="good-0", run_id=RUN, connect=[f"tcp/127.0.0.1:{port}"], envs=2, horizon=32,
                            steps_per_version=0, status_every_s=0.5))


class System:
    def __init__(self, tmp: Path) -> None:
        self.port = _free_port()
        self.ep = f"tcp/127.0.0.1:{self.port}"
        self.run_dir = tmp / "run"
        self.log = tmp / "learner.log"
        ctx = spawn_context()
        self.learner = ctx.Process(target=_learner, args=(self.port, str(self.run_dir), str(self.log), 170.0),
                                   daemon=True)
        self.learner.start()
        self.actor = ctx.Process(target=_actor, args=(self.port,), daemon=True)
        self.actor.start()
        self.proc = psutil.Process(self.learner.pid)

    def lines(self) -> list[dict]:
        f = self.run_dir / "metrics.jsonl"
        if not f.exists():
            return []
        out = []
        for x in f.read_text().splitlines():
            try:
                out.append(json.loads(x))
            except ValueError:  # a line being written
                pass
        return out

    def wait_updates(self, n: int, timeout: float = 40.0) -> dict:
        """Wait until ``n`` more updates than now; the last metrics line."""
        start = len(self.lines())
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            assert self.learner.is_alive(), "the learner died"
            lines = self.lines()
            if len(lines) >= start + n:
                return lines[-1]
            time.sleep(0.2)
        raise AssertionError(f"training stalled: {len(self.lines()) - start} of {n} updates in {timeout:.0f} s")

    def rss_mb(self) -> float:
        return self.proc.memory_info().rss / 1e6

    def attack(self, target, *args, timeout: float = 30.0) -> float:
        """Run one attacker to its end; the learner's peak RSS meanwhile (MB)."""
        p = spawn_context().Process(target=target, args=(self.ep, *args), daemon=True)
        self.case_start_mb = self.rss_mb()
        p.start()
        peak = self.rss_mb()
        end = time.monotonic() + timeout
        while p.is_alive() and time.monotonic() < end:
            peak = max(peak, self.rss_mb())
            time.sleep(0.05)
        if p.is_alive():
            p.kill()
            raise AssertionError(f"attacker {target.__name__} did not finish in {timeout:.0f} s")
        assert p.exitcode == 0, f"attacker {target.__name__} failed ({p.exitcode})"
        return max(peak, self.rss_mb())

    def wait_dropped(self, reason: str, at_least: int, timeout: float = 20.0) -> dict:
        """The last metrics line once ``reason`` counts ``at_least`` (the learner may still be
        reading its queue when the attacker is done)."""
        end = time.monotonic() + timeout
        while True:
            m = self.lines()[-1]
            n = m["dropped"]["by_reason"].get(reason, 0)
            if n >= at_least:
                return m
            if time.monotonic() > end:
                raise AssertionError(f"{reason}: {n} drops counted, want >= {at_least}: {m['dropped']['by_reason']}")
            time.sleep(0.3)

    def dropped(self) -> dict[str, int]:
        lines = self.lines()
        return dict(lines[-1]["dropped"]["by_reason"]) if lines else {}

    def stop(self) -> None:
        for p in (self.actor, self.learner):
            if p.is_alive():
                p.terminate()
        for p in (self.actor, self.learner):
            p.join(timeout=20)
            if p.is_alive():
                p.kill()


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    s = System(tmp_path_factory.mktemp("hostile"))
    try:
        s.wait_updates(3, timeout=90.0)
        s.baseline_mb = s.rss_mb()
        yield s
    finally:
        s.stop()


MODULE_RSS_BOUND_MB = 300.0  # all cases together, over the RSS after warm-up


def _check(system: System, peak_mb: float, bound_mb: float) -> dict:
    """Up, bounded (this case's growth, and all cases' together), still training: two updates after."""
    assert system.learner.is_alive(), "the learner died"
    assert peak_mb - system.case_start_mb < bound_mb, f"learner RSS {system.case_start_mb:.0f} -> {peak_mb:.0f} MB"
    assert peak_mb - system.baseline_mb < MODULE_RSS_BOUND_MB, \
        f"learner RSS {system.baseline_mb:.0f} MB after warm-up -> {peak_mb:.0f} MB"
    return system.wait_updates(2)


# ---------------------------------------------------------------- attackers (spawned)
def _session(ep: str):
    from minesar.wire.session import ZenohConfig, open_session, wait_connected
    s = open_session(ZenohConfig(connect=[ep]))
    assert wait_connected(s, 15.0), "no session"
    return s


def _segment(actor: str, t: int, run: str = RUN) -> bytes:
    import numpy as np

    from minesar.segment import Segment
    from minesar.sim.spec import ACTION_SPECS, OBS_DIM
    from minesar.wire import encode_segment
    d, a, z = OBS_DIM["uav"], ACTION_SPECS["uav"].dim, np.zeros
    seg = Segment("uav", z((t, d), np.float32), z((t, a), np.float32), z(t, np.float32), z(t, np.float32),
                  z(t, bool), z(t, bool), z((t, d), np.float32), policy_version=0, stage=1)
    return encode_segment(run, actor, seg)


def _put(s, key: str, data: bytes) -> None:
    import zenoh
    s.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)  # reliability: the session default (RELIABLE)


def flood_unknown_ids(ep: str, ids: int, per_id: int) -> None:
    from minesar.wire.topics import traj_key
    s = _session(ep)
    for r in range(per_id):
        for i in range(ids):
            _put(s, traj_key(RUN, "uav", f"x{i}"), _segment(f"x{i}", 512))  # ~150 KB, valid
    time.sleep(1.0)
    s.close()


def oversized(ep: str) -> None:
    from minesar.wire.messages import MAX_MESSAGE_BYTES
    from minesar.wire.topics import alive_key, traj_key
    s = _session(ep)
    tok = s.liveliness().declare_token(alive_key(RUN, "big-0"))  # a member: no hold, straight to the size check
    time.sleep(0.5)
    over = bytes(MAX_MESSAGE_BYTES["traj"] + 1024)
    for i in range(3):
        _put(s, traj_key(RUN, "uav", "big-0"), over)
        _put(s, traj_key(RUN, "uav", f"big-{i + 1}"), over)
    _put(s, traj_key(RUN, "uav", "big-0"), bytes(100 * 2**20))  # beyond zenoh's message bound on the learner
    time.sleep(1.0)
    tok.undeclare()
    s.close()


def slow_loris(ep: str, ready) -> None:
    """Subscribe to weights, then be frozen by the test (SIGSTOP: no thread reads the socket, as
    a hung host): the socket fills and the learner's BLOCK puts to it wait."""
    from minesar.wire.topics import weights_key
    s = _session(ep)
    s.declare_subscriber(weights_key(RUN), lambda sample: None)
    ready.set()
    time.sleep(120)


def distinct_keys(ep: str, n: int) -> None:
    from minesar.wire import encode_status
    s = _session(ep)
    seg = _segment("k0", 2)
    for i in range(n):
        _put(s, f"minesar/{RUN}/traj/uav/k{i}", seg)                # valid key, unknown id, wrong id in message
        _put(s, f"minesar/{RUN}/stats/k{i}", encode_status(RUN, f"k{i}", env_steps=1, episodes=0, sps=1.0,
                                                              policy_version=0))
        if i % 10 == 0:
            _put(s, f"minesar/{RUN}/traj/uav/k{i}/deeper", seg)     # not under the subscription: never delivered
    time.sleep(1.0)
    s.close()


def token_churn(ep: str, hz: float, seconds: float, held: int) -> None:
    from minesar.wire.topics import alive_key
    s = _session(ep)
    keep = [s.liveliness().declare_token(alive_key(RUN, f"h{i}")) for i in range(held)]  # beyond max_actors
    t0 = time.monotonic()
    i = 0
    while time.monotonic() - t0 < seconds:
        tok = s.liveliness().declare_token(alive_key(RUN, f"t{i}"))
        tok.undeclare()
        i += 1
        lag = t0 + i / hz - time.monotonic()
        if lag > 0:
            time.sleep(lag)
    time.sleep(1.0)
    for t in keep:
        t.undeclare()
    s.close()


def wrong_run(ep: str, n: int) -> None:
    from minesar.wire.topics import traj_key
    s = _session(ep)
    other = _segment("w0", 32, run="other")
    for i in range(n):
        _put(s, traj_key("other", "uav", "w0"), other)     # another run's key: not delivered to this learner
        _put(s, traj_key(RUN, "uav", "good-0"), other)     # this run's key, another run's message
    time.sleep(1.0)
    s.close()


def weights_flood(ep: str, n: int) -> None:
    from minesar.wire.topics import weights_key
    s = _session(ep)
    for i in range(n):
        _put(s, weights_key(RUN), b"\x00" * 4096)                  # not a frame
        _put(s, weights_key(RUN), bytes(65 * 2**20) if i == 0 else b"MSAR\x02\x02\x00\x00" + bytes(8))
    time.sleep(1.0)
    s.close()


# ---------------------------------------------------------------- cases
def test_flood_of_unknown_ids(system):
    before = system.dropped()
    ids, per_id = 200, 2                                   # 60 MB offered, 8 MiB may be held
    peak = system.attack(flood_unknown_ids, ids, per_id)
    time.sleep(GRACE_S + 1.0)
    m = _check(system, peak, 8 + RSS_SLACK_MB)
    d = m["dropped"]["by_reason"]
    assert d.get("held_ids", 0) > before.get("held_ids", 0) or d.get("held_bytes", 0) > before.get("held_bytes", 0)
    assert d.get("unknown_actor", 0) > before.get("unknown_actor", 0)  # what was held expired
    assert m["held_bytes"] <= BOUNDS["held_max_bytes"] and m["held_actors"] <= BOUNDS["held_max_actors"]
    assert "x1" not in m["per_actor_samples"]


def test_oversized_payloads(system):
    before = system.dropped()
    peak = system.attack(oversized)
    _check(system, peak, RSS_SLACK_MB)
    system.wait_dropped("too_large", before.get("too_large", 0) + 6)


def test_slow_loris_subscriber_on_weights(system):
    import signal
    seconds = 10.0
    ready = spawn_context().Event()
    loris = spawn_context().Process(target=slow_loris, args=(system.ep, ready), daemon=True)
    loris.start()
    try:
        assert ready.wait(30.0)
        time.sleep(1.0)
        n0 = len(system.lines())
        loris_ps = psutil.Process(loris.pid)
        system.case_start_mb = system.rss_mb()
        loris_ps.send_signal(signal.SIGSTOP)
        peak, end = system.rss_mb(), time.monotonic() + seconds
        while time.monotonic() < end:
            peak = max(peak, system.rss_mb())
            time.sleep(0.1)
        lines = system.lines()[n0:]
    finally:
        loris.kill()
        loris.join(10)
    during = len(lines)
    _check(system, peak, RSS_SLACK_MB)
    # with BLOCK on weights the learner stopped here: no update for 40 s after the freeze began
    assert during >= 5, f"only {during} updates while a subscriber was frozen for {seconds:.0f} s"
    assert max(x["weights_put_max_s"] for x in lines) < 1.0
    versions = [x["actor_status"].get("good-0", {}).get("policy_version", -1) for x in lines]
    assert versions[-1] - versions[0] >= 3, f"the good actor's policy did not follow: {versions}"


def test_ten_thousand_distinct_key_suffixes(system):
    peak = system.attack(distinct_keys, 10_000, timeout=60.0)
    _check(system, peak, RSS_SLACK_MB)
    m = system.wait_dropped("status_ids", 1)
    d = m["dropped"]
    assert len(d["by_sender"]) <= 1025          # DropCounter's sender cap (+ "<other>")
    assert len(m["actor_status"]) <= BOUNDS["status_max_actors"]
    assert m["held_actors"] <= BOUNDS["held_max_actors"]


def test_liveliness_tokens_at_one_kilohertz(system):
    peak = system.attack(token_churn, 1000.0, 3.0, BOUNDS["max_actors"] + 8, timeout=40.0)
    _check(system, peak, RSS_SLACK_MB)
    m = system.wait_dropped("too_many_actors", 8)
    assert m["actors_alive"] <= BOUNDS["max_actors"]
    assert "good-0" in m["actors"]
    joined = system.log.read_text().count(" joined")
    assert joined < 400, f"{joined} join lines for ~3,000 tokens: the membership log is not bounded"


def test_wrong_run_keys(system):
    before = system.dropped()
    peak = system.attack(wrong_run, 200)
    _check(system, peak, RSS_SLACK_MB)
    m = system.wait_dropped("run_id", before.get("run_id", 0) + 200)  # this run's key, another run's message
    assert not any(k.startswith("other") for k in m["dropped"]["by_sender"])


def test_weights_from_a_peer_never_reach_the_actors(system):
    """The actors connect to the learner only, and a Zenoh peer does not forward between peers:
    weights put by a third party on the learner's session reach no actor (its drop count stays)."""
    peak = system.attack(weights_flood, 50)
    m = _check(system, peak, RSS_SLACK_MB)
    time.sleep(1.5)  # two of the actor's status periods
    assert system.lines()[-1]["actor_status"]["good-0"]["bad_weights"] == 0
    assert m["actor_status"]["good-0"]["bad_weights"] == 0


class _Payload:
    def __init__(self, b: bytes) -> None:
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b

    def __len__(self) -> int:
        return len(self.b)


def test_actor_facing_a_flood_of_weights_keeps_one_good_message(caplog):
    """An actor's weights callback under 10,000 junk, damaged and oversized messages (as a
    compromised learner or a routed topology could send): none replaces the good message
    waiting, each is counted by reason, and the log stays at a few lines."""
    from types import SimpleNamespace

    from actors.actor import Actor, ActorOptions
    from tests.wire.test_wire_messages import make_agents
    from minesar.wire import encode_weights
    from minesar.wire.messages import MAX_MESSAGE_BYTES
    good = encode_weights(RUN, 3, 1, make_agents())
    damaged = bytearray(good)
    damaged[len(good) // 2] ^= 8
    actor = Actor(ActorOptions(actor_id="a-0", run_id=RUN, connect=[]))
    actor._on_weights(SimpleNamespace(payload=_Payload(good)))
    junk = [b"\x00" * 4096, bytes(damaged), good[:100], b"MSAR\x02\x02\x00\x00" + bytes(8)]
    with caplog.at_level(logging.WARNING, "minesar.actor"):
        for i in range(10_000):
            actor._on_weights(SimpleNamespace(payload=_Payload(junk[i % len(junk)])))

    class Huge(_Payload):
        def __len__(self) -> int:
            return MAX_MESSAGE_BYTES["weights"] + 1

        def to_bytes(self) -> bytes:
            raise AssertionError("an oversized payload must not be copied")
    actor._on_weights(SimpleNamespace(payload=Huge(b"")))
    assert actor._pending == good
    assert actor.bad_weights == 10_001
    assert actor.bad_weights_by_reason == {"header": 5_000, "checksum": 5_000, "too_large": 1}
    assert len([r for r in caplog.records if r.name == "minesar.actor"]) <= 3


def test_the_drop_log_stayed_small(system):
    """Over every case above: a few lines per reason per minute, not a line per sender."""
    text = system.log.read_text()
    assert text.count("dropped message from") < 200, text.count("dropped message from")
