"""Authorisation by key expression: the learner's Zenoh access control (from --auth).

A learner session built by `minesar.wire.security.zenoh_config` with a usrpwd dictionary
refuses, per user, every put, token and declaration outside that user's own keys. Each
session lives in a spawn-started process; endpoints are 127.0.0.1 with a free port.
"""
from __future__ import annotations

import queue
import socket
import time

import pytest

from minesar.wire.security import (access_control, actor_ids_allowed, read_dictionary_users,
                                   zenoh_config)
from minesar.wire.session import spawn_context

RUN = "acl"
pytestmark = pytest.mark.timeout(60)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _learner(endpoint: str, users_file: str, authorize: bool, out, stop) -> None:
    """Stands for the learner: observes everything that reaches it under minesar/**."""
    import zenoh
    from minesar.wire.session import declare_publisher, open_session
    s = open_session(zenoh_config(listen=[endpoint], auth_dictionary=users_file, authorize=authorize))
    s.declare_subscriber("minesar/**", lambda smp: out.put(("put", str(smp.key_expr), smp.payload.to_bytes())))
    s.liveliness().declare_subscriber(
        "minesar/**", lambda smp: out.put(("token", str(smp.key_expr), b"")
                                          if smp.kind == zenoh.SampleKind.PUT else ("gone", "", b"")), history=True)
    pub = declare_publisher(s, f"minesar/{RUN}/weights")
    s.declare_queryable(f"minesar/{RUN}/weights", lambda q: q.reply(f"minesar/{RUN}/weights", b"learner"))
    out.put(("ready", "", b""))
    t0 = time.monotonic()
    while not stop.is_set() and time.monotonic() - t0 < 40:
        pub.put(b"learner")
        # every queryable on weights that the learner can reach answers (its own says b"learner"):
        # a forged answer here is an actor's queryable and reply that the access control let in
        for r in s.get(f"minesar/{RUN}/weights", target=zenoh.QueryTarget.ALL, timeout=0.5):
            if r.ok is not None:
                out.put(("reply", str(r.ok.key_expr), r.ok.payload.to_bytes()))
        time.sleep(0.2)
    s.close()


def _actor(endpoint: str, cred_file: str, user: str, out, victim: str) -> None:
    """An authenticated actor of ``user`` that also tries what it must not."""
    from minesar.wire.session import declare_publisher, get_latest, open_session, wait_connected
    s = open_session(zenoh_config(connect=[endpoint], auth_credentials=cred_file))
    ok = wait_connected(s, 10.0)
    got: list[bytes] = []
    s.declare_subscriber(f"minesar/{RUN}/weights", lambda smp: got.append(smp.payload.to_bytes()))
    s.liveliness().declare_token(f"minesar/{RUN}/alive/{user}-0")
    own = declare_publisher(s, f"minesar/{RUN}/traj/uav/{user}-0")
    time.sleep(1.0)
    own.put(b"own")
    s.put(f"minesar/{RUN}/stats/{user}-0", b"own")
    # what an actor must not do: publish weights, answer weights queries, speak as another actor
    s.put(f"minesar/{RUN}/weights", b"forged")
    forged_q = s.declare_queryable(f"minesar/{RUN}/weights", lambda q: q.reply(f"minesar/{RUN}/weights", b"forged"))
    s.put(f"minesar/{RUN}/traj/uav/{victim}-0", b"forged")
    s.put(f"minesar/{RUN}/traj/ugv/{victim}", b"forged")
    s.put(f"minesar/{RUN}/stats/{victim}-0", b"forged")
    s.liveliness().declare_token(f"minesar/{RUN}/alive/{victim}-7")
    s.put(f"minesar/other/ctl", b"forged")
    time.sleep(1.5)
    # its own queryable would answer its own query inside the session (no ACL is involved there,
    # and zenoh may pick it first): gone before it reads what the learner serves
    forged_q.undeclare()
    latest = get_latest(s, f"minesar/{RUN}/weights", timeout=3.0)
    out.put(("actor", user, repr((ok, latest, sorted(set(got))))))
    time.sleep(0.5)
    s.close()


def run_pair(tmp_path, authorize: bool) -> tuple[list[tuple], tuple]:
    users = tmp_path / "users.txt"
    users.write_text("alice:pw-a\nmallory:pw-m\n")
    cred = tmp_path / "mallory.txt"
    cred.write_text("mallory:pw-m\n")
    ep = f"tcp/127.0.0.1:{free_port()}"
    ctx = spawn_context()
    out, stop = ctx.Queue(), ctx.Event()
    learner = ctx.Process(target=_learner, args=(ep, str(users), authorize, out, stop))
    learner.start()
    seen: list[tuple] = []
    try:
        assert out.get(timeout=20)[0] == "ready"
        actor = ctx.Process(target=_actor, args=(ep, str(cred), "mallory", out, "alice"))
        actor.start()
        actor.join(timeout=30)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            try:
                seen.append(out.get(timeout=0.2))
            except queue.Empty:
                pass
    finally:
        stop.set()
        learner.join(timeout=10)
        if learner.is_alive():
            learner.kill()
    (report,) = [x for x in seen if x[0] == "actor"]
    return [x for x in seen if x[0] != "actor"], eval(report[2])  # noqa: S307 - our own repr


def test_actor_may_not_publish_weights_or_speak_for_another_actor(tmp_path):
    seen, (connected, latest, weights_seen) = run_pair(tmp_path, authorize=True)
    assert connected
    keys = {(kind, key) for kind, key, _ in seen}
    # its own keys pass (so the refusals below are the ACL's, not a dead link) ...
    assert ("put", f"minesar/{RUN}/traj/uav/mallory-0") in keys
    assert ("put", f"minesar/{RUN}/stats/mallory-0") in keys
    assert ("token", f"minesar/{RUN}/alive/mallory-0") in keys
    # ... and nothing forged reached the learner
    assert not [x for x in seen if x[2] == b"forged"], [x[:2] for x in seen if x[2] == b"forged"]
    assert ("token", f"minesar/{RUN}/alive/alice-7") not in keys
    # the learner's own queries on weights were answered, by the learner alone (no actor's queryable/reply)
    assert ("reply", f"minesar/{RUN}/weights", b"learner") in seen
    # the actor still reads the learner's weights, from the publisher and the queryable
    assert latest == b"learner" and b"learner" in weights_seen


def test_without_access_control_the_same_actor_gets_through(tmp_path):
    """The control: the refusals above are the ACL's doing (same actor, authorize=False)."""
    seen, _ = run_pair(tmp_path, authorize=False)
    forged = {key for kind, key, data in seen if data == b"forged"}
    assert f"minesar/{RUN}/weights" in forged and f"minesar/{RUN}/traj/uav/alice-0" in forged
    assert ("reply", f"minesar/{RUN}/weights", b"forged") in seen        # the actor's queryable answered
    assert ("token", f"minesar/{RUN}/alive/alice-7", b"") in seen


def test_no_actor_may_declare_a_queryable_or_reply():
    """The queryable and reply half of the rule, each on its own: the end-to-end test above sees
    a forged answer only when both are let in (a declared queryable whose replies are dropped, or
    replies without a queryable, reach nobody), so the config itself must allow neither to any
    actor, on any key; and on weights only subscribing and querying."""
    acl = access_control(["alice", "bob"])
    rules = {r["id"]: r for r in acl["rules"]}
    for pol in acl["policies"]:
        for rid in pol["rules"]:
            r = rules[rid]
            if "ingress" not in r["flows"] or r["permission"] != "allow":
                continue
            assert not {"declare_queryable", "reply"} & set(r["messages"]), (pol["id"], rid)
            if any(k.endswith("/weights") for k in r["key_exprs"]):
                assert set(r["messages"]) == {"declare_subscriber", "query"}, (pol["id"], rid)
    assert rules["actor-reads-weights"]["key_exprs"] == ["minesar/*/weights"]
    assert acl["default_permission"] == "deny"


def test_dictionary_users_and_actor_ids(tmp_path):
    f = tmp_path / "u.txt"
    f.write_text("# actors\nalice:pw\n\nbob:p:w\n")
    assert read_dictionary_users(str(f)) == ["alice", "bob"]
    acl = access_control(["alice", "bob"])
    assert acl["default_permission"] == "deny"
    own = {r["id"]: r["key_exprs"] for r in acl["rules"]}
    assert own["own-keys-alice"] == ["minesar/*/traj/*/alice-$*", "minesar/*/stats/alice-$*"]
    f.write_text("a/b:pw\n")
    with pytest.raises(ValueError, match="user name 'a/b'"):
        read_dictionary_users(str(f))
    f.write_text("alice:pw\nalice:pw2\n")
    with pytest.raises(ValueError, match="twice"):
        read_dictionary_users(str(f))
    actor_ids_allowed("alice", ["alice-0", "alice-lab-1"])
    with pytest.raises(ValueError, match="must start with 'alice-'"):
        actor_ids_allowed("alice", ["alice-0", "bob-1"])
    with pytest.raises(ValueError, match="must start with 'alice-'"):
        actor_ids_allowed("alice", ["alice0"])
