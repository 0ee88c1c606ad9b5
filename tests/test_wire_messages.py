"""minesar.wire messages: round trips, every drop reason, fuzzing, DropCounter."""
from __future__ import annotations

import logging
import math
import os
import subprocess
import sys
import threading

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from minesar.rollout import EpisodeStat, Segment
from minesar.sim.spec import ACTION_SPECS, AGENTS, OBS_DIM
from minesar.wire import (
    REASONS,
    AgentWeights,
    DropCounter,
    ObsNorm,
    WireError,
    decode_array,
    decode_segment,
    decode_status,
    decode_weights,
    encode_array,
    encode_segment,
    encode_status,
    encode_weights,
)
from minesar.wire import messages as M

RUN = "run-1"


# ---------------------------------------------------------------- builders
def make_segment(agent: str = "uav", t: int = 6, seed: int = 0) -> Segment:
    rng = np.random.default_rng(seed)
    d = OBS_DIM[agent]
    spec = ACTION_SPECS[agent]
    acts = (rng.uniform(-1, 1, (t, spec.dim)).astype(np.float32) if spec.is_continuous
            else rng.integers(0, spec.dim, t).astype(np.int64))
    term = np.zeros(t, bool)
    term[-1] = True
    return Segment(
        agent=agent,
        obs=rng.standard_normal((t, d)).astype(np.float32),
        actions=acts,
        logp=rng.standard_normal(t).astype(np.float32),
        rewards=rng.standard_normal(t).astype(np.float32),
        terminated=term,
        truncated=rng.random(t) < 0.2,
        next_obs=rng.standard_normal((t, d)).astype(np.float32),
        policy_version=7,
        stage=2,
        episodes=[EpisodeStat(agent, 12.5, t, True, False, False, True)],
    )


def net_kwargs_for(agent: str, hidden: int = 16, layers: int = 2) -> dict:
    spec = ACTION_SPECS[agent]
    return {"obs_dim": OBS_DIM[agent], "action_kind": spec.kind, "action_dim": spec.dim, "hidden": hidden,
            "layers": layers, "norm_clip": 5.0}


def make_agents(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    out = {}
    for agent in AGENTS:
        d = OBS_DIM[agent]
        kw = net_kwargs_for(agent)
        out[agent] = AgentWeights(
            net={k: rng.standard_normal(shape).astype(np.float32) for k, shape in M.net_layout(agent, kw).items()},
            net_kwargs=kw,
            obs_norm=ObsNorm(mean=rng.standard_normal(d), var=rng.random(d) + 0.1, count=123.0),
        )
    return out


def status_bytes(**kw) -> bytes:
    args = dict(env_steps=1000, episodes=4, sps=512.5, policy_version=3, time=1.7e9, extra={"lag": 1, "inf_ms": 2.5})
    args.update(kw)
    return encode_status(RUN, "actor-0", **args)


def traj_bytes(**kw) -> bytes:
    return encode_segment(RUN, "actor-0", make_segment(**kw))


def mutate(data: bytes, fn) -> bytes:
    obj = msgpack.unpackb(data, raw=False)
    fn(obj)
    return msgpack.packb(obj, use_bin_type=True)


def reason(fn, *a, **kw) -> str:
    with pytest.raises(WireError) as ei:
        fn(*a, **kw)
    assert ei.value.reason in REASONS
    return ei.value.reason


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ---------------------------------------------------------------- round trips
@pytest.mark.parametrize("agent", AGENTS)
def test_segment_round_trip_bit_identical(agent):
    seg = make_segment(agent, t=9, seed=3)
    aid, out = decode_segment(encode_segment(RUN, "actor-0", seg), RUN, actor_id="actor-0", agent=agent)
    assert aid == "actor-0"
    for name in M.TRAJ_ARRAYS:
        assert same(getattr(seg, name), getattr(out, name)), name
        assert getattr(out, name).flags.writeable
    assert (out.agent, out.policy_version, out.stage) == (agent, 7, 2)
    assert out.episodes == seg.episodes
    out.validate()


def test_weights_round_trip_bit_identical():
    agents = make_agents()
    msg = decode_weights(encode_weights(RUN, 42, 1, agents), RUN)
    assert (msg.run_id, msg.version, msg.stage) == (RUN, 42, 1)
    assert set(msg.agents) == set(AGENTS)
    for agent, w in agents.items():
        got = msg.agents[agent]
        assert set(got.net) == set(w.net)
        for k in w.net:
            assert same(w.net[k], got.net[k]), k
        assert same(w.obs_norm.mean, got.obs_norm.mean) and same(w.obs_norm.var, got.obs_norm.var)
        assert got.obs_norm.count == 123.0
        assert got.net_kwargs == w.net_kwargs


def test_weights_accepts_plain_maps_and_one_agent():
    w = make_agents()["uav"]
    plain = {"uav": {"net": w.net, "net_kwargs": dict(w.net_kwargs),
                     "obs_norm": {"mean": w.obs_norm.mean, "var": w.obs_norm.var, "count": 5}}}
    msg = decode_weights(encode_weights(RUN, 0, 1, plain))
    assert list(msg.agents) == ["uav"]
    assert msg.agents["uav"].net_kwargs == w.net_kwargs
    assert msg.agents["uav"].obs_norm.count == 5.0


def test_status_round_trip():
    msg = decode_status(status_bytes(), RUN, actor_id="actor-0")
    assert msg == M.StatusMessage(RUN, "actor-0", 1000, 4, 512.5, 3, 1.7e9, {"lag": 1, "inf_ms": 2.5})
    assert decode_status(encode_status(RUN, "a", env_steps=0, episodes=0, sps=0, policy_version=0)).time > 0


@pytest.mark.parametrize("dtype", ["float32", "float64", "int64", "int32", "uint8", "bool"])
def test_array_round_trip_all_dtypes(dtype):
    rng = np.random.default_rng(1)
    a = (rng.standard_normal((3, 4, 5)) * 50).astype(dtype)
    assert same(decode_array(encode_array(a)), a)
    # non-contiguous and big-endian input still travel bit-exactly (as little-endian)
    assert same(decode_array(encode_array(a[:, ::2].T)), np.ascontiguousarray(a[:, ::2].T))
    if a.dtype.itemsize > 1:
        be = a.astype(a.dtype.newbyteorder(">"))
        out = decode_array(encode_array(be))
        assert out.dtype == a.dtype and np.array_equal(out, a)
    ro = decode_array(encode_array(a), copy=False)
    assert not ro.flags.writeable and np.array_equal(ro, a)
    for shape in [(), (0,), (2, 0, 3)]:
        z = np.zeros(shape, dtype)
        assert same(decode_array(encode_array(z)), z)


def test_wire_imports_neither_torch_nor_zenoh():
    code = ("import sys, minesar.wire, minesar.wire.messages, minesar.wire.topics, minesar.wire.counters;"
            "bad=[m for m in ('torch','zenoh') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# ---------------------------------------------------------------- reason codes
def test_reason_msgpack():
    good = traj_bytes()
    assert reason(decode_segment, good[: len(good) // 2]) == "msgpack"       # truncated
    assert reason(decode_segment, good + b"\x00") == "msgpack"               # trailing bytes
    assert reason(decode_segment, b"\xc1garbage") == "msgpack"               # never-used byte
    assert reason(decode_weights, b"") == "msgpack"
    # an ext type (and the timestamp ext) is rejected
    assert reason(decode_status, msgpack.packb(msgpack.ExtType(5, b"x"))) == "msgpack"
    assert reason(decode_status, msgpack.packb({"t": msgpack.Timestamp(1, 0)}, datetime=False)) == "msgpack"
    # a header announcing 2**31 elements fails at once, without allocating them
    assert reason(decode_segment, b"\xdd\x7f\xff\xff\xff") == "msgpack"
    assert reason(decode_segment, b"\xdf\x7f\xff\xff\xff") == "msgpack"
    # invalid utf-8 in a string
    assert reason(decode_status, b"\x81\xa1v\xa2\xff\xfe") == "msgpack"


def test_reason_type():
    assert reason(decode_segment, "not bytes") == "type"
    assert reason(decode_segment, msgpack.packb([1, 2, 3])) == "type"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.update(env_steps=1.5))) == "type"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.update(env_steps=True))) == "type"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(shape=[6, True]))) == "type"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(data="x"))) == "type"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"].update(obs=[1]))) == "type"
    assert reason(decode_weights, mutate(encode_weights(RUN, 1, 1, make_agents()),
                                         lambda o: o["agents"]["uav"]["net_kwargs"].update(x=b"bin"))) == "type"


def test_reason_schema_version_and_kind():
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(v=2))) == "schema_version"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.pop("v"))) == "schema_version"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(v="1"))) == "schema_version"
    assert reason(decode_segment, status_bytes()) == "kind"
    assert reason(decode_weights, traj_bytes()) == "kind"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.pop("kind"))) == "kind"


def test_reason_missing_and_unknown_key():
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.pop("policy_version"))) == "missing_key"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"].pop("logp"))) == "missing_key"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["episodes"][0].pop("ret"))) == "missing_key"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].pop("shape"))) == "missing_key"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.pop("sps"))) == "missing_key"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(extra=1))) == "unknown_key"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"].update(values=o["arrays"]["logp"]))) == "unknown_key"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(order="F"))) == "unknown_key"
    w = encode_weights(RUN, 1, 1, make_agents())
    assert reason(decode_weights, mutate(w, lambda o: o["agents"]["ugv"]["obs_norm"].update(std=1))) == "unknown_key"
    assert reason(decode_weights, mutate(w, lambda o: o["agents"]["ugv"].pop("net_kwargs"))) == "missing_key"


def test_reason_dtype():
    def to_f64(o):  # consistent data, wrong dtype for the agent's space
        a = o["arrays"]["obs"]
        a["data"] = np.frombuffer(a["data"], "<f4").astype("<f8").tobytes()
        a["dtype"] = "float64"
    assert reason(decode_segment, mutate(traj_bytes(), to_f64)) == "dtype"
    for bad in ("object", "O", "<f4", "float16", "complex64", "V8", "|S4"):
        assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(dtype=bad))) == "dtype"
    seg = make_segment("ugv")
    seg.actions = seg.actions.astype(np.int32)
    assert reason(encode_segment, RUN, "a", seg) == "dtype"
    assert reason(encode_array, np.array([object()])) == "dtype"
    assert reason(encode_array, np.zeros(2, np.float16)) == "dtype"


def test_reason_shape():
    # data length disagrees with the shape: never trusted
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(shape=[6, 35]))) == "shape"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(data=o["arrays"]["obs"]["data"][:-1]))) == "shape"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(shape=[-6, -34]))) == "shape"
    # consistent data, wrong shape for the agent's space
    def wrong_dim(o):
        a = o["arrays"]["obs"]
        a["shape"] = [6 * OBS_DIM["uav"] // 2, 2]
    assert reason(decode_segment, mutate(traj_bytes(), wrong_dim)) == "shape"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"].update(logp=encode_array(np.zeros(5, np.float32))))) == "shape"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(shape=[1] * 9))) == "shape"
    w = make_agents()
    w["uav"].obs_norm.mean = np.zeros(3)
    assert reason(encode_weights, RUN, 1, 1, w) == "shape"


def test_reason_nonfinite():
    seg = make_segment()
    seg.obs[2, 3] = np.nan
    assert reason(encode_segment, RUN, "a", seg) == "nonfinite"
    def nan_reward(o):
        r = np.frombuffer(o["arrays"]["rewards"]["data"], "<f4").copy()
        r[0] = np.inf
        o["arrays"]["rewards"]["data"] = r.tobytes()
    assert reason(decode_segment, mutate(traj_bytes(), nan_reward)) == "nonfinite"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["episodes"][0].update(ret=math.nan))) == "nonfinite"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.update(sps=math.inf))) == "nonfinite"
    w = make_agents()
    w["ugv"].net["trunk.gate.bias"][0] = np.nan
    assert reason(encode_weights, RUN, 1, 1, w) == "nonfinite"
    def nan_weight(o):
        a = o["agents"]["uav"]["net"]["log_std"]
        a["data"] = np.full(4, np.nan, "<f4").tobytes()
    assert reason(decode_weights, mutate(encode_weights(RUN, 1, 1, make_agents()), nan_weight)) == "nonfinite"
    assert reason(decode_weights, mutate(encode_weights(RUN, 1, 1, make_agents()),
                                         lambda o: o["agents"]["uav"]["net_kwargs"].update(x=math.nan))) == "nonfinite"


def test_reason_too_large():
    big = traj_bytes(t=64)
    assert reason(decode_segment, big, max_bytes=len(big) - 1) == "too_large"
    decode_segment(big, max_bytes=len(big))
    with pytest.raises(WireError) as ei:
        encode_segment(RUN, "a", make_segment(t=64), max_bytes=1000)
    assert ei.value.reason == "too_large"
    # a shape claiming terabytes with a few bytes of data is refused before any allocation
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(shape=[2**40, 34]))) == "too_large"
    assert reason(decode_array, {"dtype": "uint8", "shape": [2**62, 2**62], "data": b""}) == "too_large"
    assert reason(decode_status, b"\x00" * (M.MAX_MESSAGE_BYTES["status"] + 1)) == "too_large"
    deep: dict = {}
    node = deep
    for _ in range(M.MAX_KWARGS_DEPTH + 2):
        node["x"] = {}
        node = node["x"]
    w = make_agents()
    w["uav"].net_kwargs = deep
    assert reason(encode_weights, RUN, 1, 1, w) == "too_large"
    assert reason(decode_segment, mutate(traj_bytes(t=2), lambda o: o["episodes"].extend(o["episodes"] * 2))) == "too_large"


def test_max_message_bytes_is_configurable(monkeypatch):
    data = traj_bytes(t=64)
    monkeypatch.setitem(M.MAX_MESSAGE_BYTES, "traj", 1024)
    assert reason(decode_segment, data) == "too_large"


def test_reason_unknown_agent():
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(agent="tank"))) == "unknown_agent"
    assert reason(decode_segment, traj_bytes(agent="uav"), agent="ugv") == "unknown_agent"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["episodes"][0].update(agent="x"))) == "unknown_agent"
    w = encode_weights(RUN, 1, 1, make_agents())
    assert reason(decode_weights, mutate(w, lambda o: o["agents"].update(tank=o["agents"]["uav"]))) == "unknown_agent"
    seg = make_segment()
    seg.agent = "boat"
    assert reason(encode_segment, RUN, "a", seg) == "unknown_agent"


def test_reason_run_id_and_actor_id():
    assert reason(decode_segment, traj_bytes(), "other-run") == "run_id"
    assert reason(decode_weights, encode_weights(RUN, 1, 1, make_agents()), "other") == "run_id"
    assert reason(decode_status, status_bytes(), "other") == "run_id"
    for bad in ("a/b", "*", "run$", "", "x" * 65, 5):
        assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(run_id=bad))) == "run_id"
        assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(actor_id=bad))) == "actor_id"
    assert reason(decode_segment, traj_bytes(), actor_id="actor-9") == "actor_id"
    assert reason(encode_segment, "bad/run", "a", make_segment()) == "run_id"
    assert reason(encode_status, RUN, "a**", env_steps=0, episodes=0, sps=0, policy_version=0) == "actor_id"


def test_reason_length_and_value():
    seg = make_segment(t=1)
    for name in M.TRAJ_ARRAYS:
        setattr(seg, name, getattr(seg, name)[:0])
    seg.episodes = []
    assert reason(encode_segment, RUN, "a", seg) == "length"
    assert reason(decode_segment, traj_bytes(t=10), max_t=9) == "length"
    ugv = make_segment("ugv")
    ugv.actions[0] = ACTION_SPECS["ugv"].dim
    assert reason(encode_segment, RUN, "a", ugv) == "value"
    def bad_action(o):
        a = np.frombuffer(o["arrays"]["actions"]["data"], "<i8").copy()
        a[0] = -1
        o["arrays"]["actions"]["data"] = a.tobytes()
    assert reason(decode_segment, mutate(traj_bytes(agent="ugv"), bad_action)) == "value"
    def bad_bool(o):
        b = bytearray(o["arrays"]["terminated"]["data"])
        b[0] = 2
        o["arrays"]["terminated"]["data"] = bytes(b)
    assert reason(decode_segment, mutate(traj_bytes(), bad_bool)) == "value"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(stage=3))) == "value"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(policy_version=-1))) == "value"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.update(sps=-1.0))) == "value"
    w = make_agents()
    w["uav"].obs_norm.var[0] = -1
    assert reason(encode_weights, RUN, 1, 1, w) == "value"
    assert reason(encode_weights, RUN, 1, 1, {}) == "value"
    assert reason(decode_weights, mutate(encode_weights(RUN, 1, 1, make_agents()),
                                         lambda o: o["agents"]["uav"]["obs_norm"].update(count=-1))) == "value"
    assert reason(decode_weights, mutate(encode_weights(RUN, 1, 1, make_agents()),
                                         lambda o: o["agents"]["uav"]["net"].update({"": o["agents"]["uav"]["net"]["log_std"]}))) == "value"


def test_wire_error_is_value_error_and_picklable():
    import pickle

    e = WireError("shape", "detail")
    assert isinstance(e, ValueError)
    e2 = pickle.loads(pickle.dumps(e))
    assert (e2.reason, e2.detail) == ("shape", "detail")


# ---------------------------------------------------------------- fuzzing
DECODERS = [decode_segment, decode_weights, decode_status]
VALID = {
    "traj_uav": traj_bytes(agent="uav", t=3),
    "traj_ugv": traj_bytes(agent="ugv", t=3),
    "weights": encode_weights(RUN, 1, 2, {"ugv": make_agents()["ugv"]}),
    "status": status_bytes(),
}
# MINESAR_FUZZ_EXAMPLES=20000 for a long local run.
FUZZ = settings(max_examples=int(os.environ.get("MINESAR_FUZZ_EXAMPLES", "150")), deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _only_wire_errors(data: bytes) -> None:
    for dec in DECODERS:
        try:
            out = dec(data)
        except WireError as e:
            assert e.reason in REASONS
        else:  # anything accepted must satisfy the contract
            if dec is decode_segment:
                out[1].validate()


@FUZZ
@given(st.binary(max_size=512))
def test_fuzz_random_bytes(data):
    _only_wire_errors(data)


@FUZZ
@given(st.sampled_from(sorted(VALID)), st.data())
def test_fuzz_byte_flips_and_truncation(name, data):
    buf = bytearray(VALID[name])
    n = data.draw(st.integers(1, 8))
    for _ in range(n):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(buf)))
    tail = data.draw(st.binary(max_size=8))
    _only_wire_errors(bytes(buf))
    _only_wire_errors(bytes(buf[:cut]) + tail)


_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**64), 2**64) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=16),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
    max_leaves=10,
)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


@FUZZ
@given(st.sampled_from(sorted(VALID)), st.data())
def test_fuzz_structural_mutations(name, data):
    obj = msgpack.unpackb(VALID[name], raw=False)
    paths = [p for p in _paths(obj) if p]
    path = data.draw(st.sampled_from(paths))
    parent = obj
    for k in path[:-1]:
        parent = parent[k]
    if data.draw(st.booleans()) and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(_values)
    try:
        raw = msgpack.packb(obj, use_bin_type=True)
    except (OverflowError, ValueError):
        return
    _only_wire_errors(raw)


# ---------------------------------------------------------------- DropCounter
def test_drop_counter_counts_and_logs_once(caplog):
    c = DropCounter()
    with caplog.at_level(logging.WARNING, logger="minesar.wire"):
        for _ in range(3):
            c.drop("shape", "actor-1", "obs wrong")
        c.drop("nonfinite", "actor-1")
        c.drop("shape", "actor-2")
        try:
            decode_segment(b"\xc1")
        except WireError as e:
            c.record(e)
    assert len([r for r in caplog.records if r.name == "minesar.wire"]) == 4  # one per (sender, reason)
    assert c.total == 6
    assert c.count("shape") == 4 and c.count("shape", "actor-1") == 3 and c.count(sender="actor-1") == 4
    snap = c.snapshot()
    assert snap == {"total": 6, "by_reason": {"shape": 4, "nonfinite": 1, "msgpack": 1},
                    "by_sender": {"actor-1": {"shape": 3, "nonfinite": 1}, "actor-2": {"shape": 1},
                                  "<unknown>": {"msgpack": 1}}}
    snap["by_reason"]["shape"] = 99  # a copy
    assert c.count("shape") == 4
    assert c.flat() == {"wire/dropped": 6, "wire/dropped/msgpack": 1, "wire/dropped/nonfinite": 1,
                        "wire/dropped/shape": 4}


def test_drop_counter_caps_senders_and_is_thread_safe():
    c = DropCounter(max_senders=4)
    def work(k):
        for i in range(500):
            c.drop("msgpack", f"s{(i + k) % 10}")
    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    snap = c.snapshot()
    assert snap["total"] == 2000
    assert len(snap["by_sender"]) <= 5 and "<other>" in snap["by_sender"]
    assert sum(sum(v.values()) for v in snap["by_sender"].values()) == 2000


# ---------------------------------------------------------------- weights against the declared network

@pytest.mark.parametrize("agent", AGENTS)
def test_weights_wrong_shape_is_refused_on_both_sides(agent):
    w = make_agents()
    w[agent].net["trunk.body.0.weight"] = np.zeros((16, 5), np.float32)  # finite, well-formed, wrong for the net
    assert reason(encode_weights, RUN, 1, 1, w) == "shape"
    good = encode_weights(RUN, 1, 1, make_agents())

    def transpose(o):
        a = o["agents"][agent]["net"]["policy_head.weight"]
        a["shape"] = list(reversed(a["shape"]))  # same bytes, wrong shape
    assert reason(decode_weights, mutate(good, transpose)) == "shape"


def test_weights_missing_and_extra_tensors():
    w = make_agents()
    del w["uav"].net["value_head.bias"]
    assert reason(encode_weights, RUN, 1, 1, w) == "missing_tensor"
    good = encode_weights(RUN, 1, 1, make_agents())
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["ugv"]["net"].pop("trunk.gate.weight"))) \
        == "missing_tensor"
    extra = mutate(good, lambda o: o["agents"]["ugv"]["net"].update(
        {"trunk.body.4.weight": o["agents"]["ugv"]["net"]["trunk.body.2.weight"]}))
    assert reason(decode_weights, extra) == "unknown_tensor"
    # a UGV (discrete) network carries no log_std
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["ugv"]["net"].update(
        log_std=o["agents"]["uav"]["net"]["log_std"]))) == "unknown_tensor"


def test_weights_wrong_dtype():
    good = encode_weights(RUN, 1, 1, make_agents())

    def f64(o):
        a = o["agents"]["uav"]["net"]["log_std"]
        a["dtype"], a["data"] = "float64", np.zeros(4, "<f8").tobytes()
    assert reason(decode_weights, mutate(good, f64)) == "dtype"


def test_weights_wrong_architecture():
    good = encode_weights(RUN, 1, 1, make_agents())
    # another agent's observation size or action space: the net could never serve this agent
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["uav"]["net_kwargs"].update(obs_dim=33))) \
        == "architecture"
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["ugv"]["net_kwargs"].update(
        action_kind="continuous"))) == "architecture"
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["ugv"]["net_kwargs"].update(action_dim=4))) \
        == "architecture"
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["uav"]["net_kwargs"].pop("hidden"))) \
        == "architecture"
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["uav"]["net_kwargs"].update(gated=False))) \
        == "architecture"
    # a declared net bigger than the tensors sent (3 layers declared, 2 sent)
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["uav"]["net_kwargs"].update(layers=3))) \
        == "missing_tensor"
    # hidden 32 declared, 16-wide tensors sent
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["uav"]["net_kwargs"].update(hidden=32))) \
        == "shape"
    for bad, why in ((0, "value"), (M.MAX_HIDDEN + 1, "value"), (True, "type"), (1.5, "type")):
        assert reason(decode_weights, mutate(good, lambda o: o["agents"]["uav"]["net_kwargs"].update(hidden=bad))) \
            == why
    assert reason(decode_weights, mutate(good, lambda o: o["agents"]["uav"]["net_kwargs"].update(norm_clip=0.0))) \
        == "value"


def test_net_layout_counts_layers():
    kw = net_kwargs_for("uav", hidden=8, layers=3)
    lay = M.net_layout("uav", kw)
    assert lay["trunk.body.4.weight"] == (8, 8) and lay["trunk.body.0.weight"] == (8, OBS_DIM["uav"])
    assert "trunk.body.6.weight" not in lay and lay["log_std"] == (4,)
    assert "log_std" not in M.net_layout("ugv", net_kwargs_for("ugv"))


# ---------------------------------------------------------------- edges (mutation testing)
def test_weights_input_types_on_encode():
    w = make_agents()["uav"]
    assert reason(encode_weights, RUN, 1, 1, {"uav": 5}) == "type"
    assert reason(encode_weights, RUN, 1, 1, {"uav": {"net": w.net, "net_kwargs": w.net_kwargs,
                                                      "obs_norm": [1, 2]}}) == "type"
    assert reason(encode_weights, RUN, 1, 1, {"uav": {"net": [1], "net_kwargs": w.net_kwargs,
                                                      "obs_norm": w.obs_norm}}) == "type"
    assert reason(encode_weights, RUN, 1, 1, {"uav": {"net": w.net, "net_kwargs": w.net_kwargs,
                                                      "obs_norm": {"mean": w.obs_norm.mean}}}) == "missing_key"
    assert reason(encode_weights, RUN, 1, 1, {"uav": {"net": w.net, "obs_norm": w.obs_norm}}) == "missing_key"
    bad = make_agents()
    bad["uav"].net_kwargs = [1, 2]
    assert reason(encode_weights, RUN, 1, 1, bad) == "type"
    bad = make_agents()
    bad["uav"].obs_norm.mean = bad["uav"].obs_norm.mean.astype(np.int64)
    assert reason(encode_weights, RUN, 1, 1, bad) == "dtype"
    bad = make_agents()
    bad["uav"].obs_norm.var[0] = np.inf
    assert reason(encode_weights, RUN, 1, 1, bad) == "nonfinite"
    bad = make_agents()
    bad["uav"].obs_norm.count = -1.0
    assert reason(encode_weights, RUN, 1, 1, bad) == "value"
    ok = make_agents()
    ok["uav"].obs_norm.var[0] = 0.0            # zero variance is allowed, count 0 too
    ok["uav"].obs_norm.count = 0.0
    encode_weights(RUN, 1, 1, ok)


def test_jsonable_limits():
    def enc(kw_extra):
        w = make_agents()
        w["uav"].net_kwargs = dict(w["uav"].net_kwargs, **kw_extra)
        return encode_weights(RUN, 1, 1, w)
    for v in (2**63, -(2**63) - 1):
        assert reason(enc, {"x": v}) == "value"
    assert reason(enc, {"x": {1: 2}}) == "type"
    assert reason(enc, {"x": [1, float("inf")]}) == "nonfinite"
    assert reason(enc, {"x": object()}) == "type"
    # the edges themselves pass the json check (and are then refused as unknown architecture keys)
    assert reason(enc, {"x": [2**63 - 1, -(2**63), None, True, "s", 1.5, [[]], {"a": {}}]}) == "architecture"
    deep: dict = {}
    node = deep
    for _ in range(M.MAX_KWARGS_DEPTH - 1):     # exactly MAX_KWARGS_DEPTH levels below net_kwargs
        node["x"] = {}
        node = node["x"]
    assert reason(enc, {"d": deep}) == "architecture"
    node["x"] = {}
    assert reason(enc, {"d": deep}) == "too_large"
    lst: list = []
    cur = lst
    for _ in range(M.MAX_KWARGS_DEPTH):
        cur.append([])
        cur = cur[0]
    assert reason(enc, {"l": lst}) == "too_large"


def test_status_extra_limits():
    ext = {f"k{i}": i for i in range(M.MAX_EXTRA)}
    assert decode_status(status_bytes(extra=ext)).extra == ext
    assert reason(status_bytes, extra={**ext, "one_more": 1}) == "too_large"
    assert reason(status_bytes, extra=[1]) == "type"
    assert decode_status(status_bytes(extra={"a": -(2**63), "b": np.int32(4), "c": 2.5})).extra == \
        {"a": -(2**63), "b": 4, "c": 2.5}
    assert reason(status_bytes, extra={"a": math.nan}) == "nonfinite"
    assert reason(status_bytes, extra={"": 1}) == "value"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.update(extra=[1]))) == "type"


def test_segment_length_edges():
    decode_segment(traj_bytes(t=1))                               # one step is a segment
    decode_segment(traj_bytes(t=10), max_t=10)                    # exactly max_t too
    seg = make_segment(t=4)
    seg.obs = seg.obs[:, 0]                                       # 1-D obs
    assert reason(encode_segment, RUN, "a", seg) == "shape"
    seg = make_segment(t=4)
    seg.logp = list(seg.logp)
    assert reason(encode_segment, RUN, "a", seg) == "type"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(episodes={"a": 1}))) == "type"
    assert decode_segment(traj_bytes(t=3))[1].episodes[0].length == 3
