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

from minesar.segment import EpisodeStat, Segment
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
from minesar.wire import frame as F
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


def kind_of(data: bytes) -> str:
    return {v: k for k, v in F.KIND_CODES.items()}[data[5]]


def mutate(data: bytes, fn) -> bytes:
    """The message with its map changed by ``fn`` and framed again (a valid CRC: what the
    decoder's other checks must then refuse)."""
    obj = msgpack.unpackb(data[F.HEADER_BYTES:], raw=False)
    fn(obj)
    return F.seal(kind_of(data), msgpack.packb(obj, use_bin_type=True))


def framed(kind: str, body: bytes) -> bytes:
    """Raw bytes as a message body, in a valid frame (to reach the msgpack and schema checks)."""
    return F.seal(kind, body)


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


def test_weights_pace_round_trips_and_bad_values_are_refused():
    agents = make_agents()
    assert decode_weights(encode_weights(RUN, 1, 1, agents), RUN).pace is None
    assert decode_weights(encode_weights(RUN, 1, 1, agents, pace=15360), RUN).pace == 15360
    for bad, reason in ((-1, "value"), (2**40, "value"), (1.5, "type"), (True, "type"), ("6144", "type")):
        with pytest.raises(WireError) as e:
            encode_weights(RUN, 1, 1, agents, pace=bad)
        assert e.value.reason == reason, bad
        forged = F.rewrite(encode_weights(RUN, 1, 1, agents), lambda o, b=bad: o.update(pace=b))
        with pytest.raises(WireError) as e:
            decode_weights(forged, RUN)
        assert e.value.reason == reason, bad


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
    body = good[F.HEADER_BYTES:]
    assert reason(decode_segment, framed("traj", body[: len(body) // 2])) == "msgpack"   # truncated map
    assert reason(decode_segment, framed("traj", body + b"\x00")) == "msgpack"           # trailing bytes
    assert reason(decode_segment, framed("traj", b"\xc1garbage")) == "msgpack"           # never-used byte
    assert reason(decode_weights, framed("weights", b"")) == "msgpack"
    # an ext type (and the timestamp ext) is rejected
    assert reason(decode_status, framed("status", msgpack.packb(msgpack.ExtType(5, b"x")))) == "msgpack"
    assert reason(decode_status, framed("status", msgpack.packb({"t": msgpack.Timestamp(1, 0)},
                                                                datetime=False))) == "msgpack"
    # a header announcing 2**31 elements fails at once, without allocating them
    assert reason(decode_segment, framed("traj", b"\xdd\x7f\xff\xff\xff")) == "msgpack"
    assert reason(decode_segment, framed("traj", b"\xdf\x7f\xff\xff\xff")) == "msgpack"
    # invalid utf-8 in a string
    assert reason(decode_status, framed("status", b"\x81\xa1v\xa2\xff\xfe")) == "msgpack"


def test_reason_frame():
    """The frame is checked before msgpack reads a byte: header, length, CRC, trailing bytes."""
    good = traj_bytes()
    assert reason(decode_segment, good[: len(good) // 2]) == "header"          # truncated message
    assert reason(decode_segment, good[:10]) == "header"                       # shorter than the header
    assert reason(decode_segment, b"") == "header"
    assert reason(decode_segment, b"XXXX" + good[4:]) == "header"              # magic
    assert reason(decode_segment, good[:6] + b"\x01\x00" + good[8:]) == "header"  # flags
    assert reason(decode_segment, good[:5] + b"\x09" + good[6:]) == "header"  # unknown kind code
    assert reason(decode_segment, good[:4] + b"\x01" + good[5:]) == "schema_version"
    assert reason(decode_segment, good[F.HEADER_BYTES:]) == "schema_version"  # a schema-1 (unframed) message
    assert reason(decode_status, good) == "kind"
    assert reason(decode_segment, good + b"\x00") == "trailing"
    assert reason(decode_segment, good + good) == "trailing"
    damaged = bytearray(good)
    damaged[-20] ^= 0x10                                                      # inside an array: valid msgpack
    assert reason(decode_segment, bytes(damaged)) == "checksum"
    zeroed = bytearray(good)
    zeroed[:24] = bytes(24)                                                    # the soak's damage
    assert reason(decode_segment, bytes(zeroed)) == "header"
    assert M.split_messages(good + good) == [good, good]
    assert M.split_messages(good + good[:30]) == [good + good[:30]]
    assert M.split_messages(good) == [good]


def test_ten_thousand_single_bit_flips_are_all_refused():
    """Flip one bit at a random offset of a valid message, 10,000 times over the three kinds:
    none is accepted (without the CRC most flips inside array data would decode)."""
    rng = np.random.default_rng(18)
    cases = [(decode_segment, traj_bytes(t=64)), (decode_weights, weights_bytes()), (decode_status, status_bytes())]
    reasons: dict[str, int] = {}
    for i in range(10_000):
        fn, good = cases[i % 3]
        pos = int(rng.integers(len(good)))
        bad = bytearray(good)
        bad[pos] ^= 1 << int(rng.integers(8))
        r = reason(fn, bytes(bad))
        reasons[r] = reasons.get(r, 0) + 1
    assert sum(reasons.values()) == 10_000
    assert reasons.get("checksum", 0) > 9_000, reasons  # almost all flips land in the body


def test_reason_type():
    assert reason(decode_segment, "not bytes") == "type"
    assert reason(decode_segment, framed("traj", msgpack.packb([1, 2, 3]))) == "type"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.update(env_steps=1.5))) == "type"
    assert reason(decode_status, mutate(status_bytes(), lambda o: o.update(env_steps=True))) == "type"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(shape=[6, True]))) == "type"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"]["obs"].update(data="x"))) == "type"
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o["arrays"].update(obs=[1]))) == "type"
    assert reason(decode_weights, mutate(encode_weights(RUN, 1, 1, make_agents()),
                                         lambda o: o["agents"]["uav"]["net_kwargs"].update(x=b"bin"))) == "type"


def test_reason_schema_version_and_kind():
    assert reason(decode_segment, mutate(traj_bytes(), lambda o: o.update(v=1))) == "schema_version"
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


def _only_wire_errors(data: bytes, body: bool = False) -> None:
    """``body``: ``data`` is a message body, framed (valid CRC) for each decoder's kind, so the
    fuzzing reaches msgpack and the schema checks behind the frame."""
    for dec in DECODERS:
        try:
            out = dec(framed(_DECODER_KIND[dec], data) if body else data)
        except WireError as e:
            assert e.reason in REASONS
        else:  # anything accepted must satisfy the contract
            if dec is decode_segment:
                out[1].validate()


_DECODER_KIND = {decode_segment: "traj", decode_weights: "weights", decode_status: "status"}


@FUZZ
@given(st.binary(max_size=512))
def test_fuzz_random_bytes(data):
    _only_wire_errors(data)
    _only_wire_errors(data, body=True)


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
    body = bytearray(VALID[name][F.HEADER_BYTES:])  # the same damage behind a valid frame
    for _ in range(n):
        i = data.draw(st.integers(0, len(body) - 1))
        body[i] = data.draw(st.integers(0, 255))
    _only_wire_errors(bytes(body), body=True)
    _only_wire_errors(bytes(body[:cut]) + tail, body=True)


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
    obj = msgpack.unpackb(VALID[name][F.HEADER_BYTES:], raw=False)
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
    _only_wire_errors(raw, body=True)


# ---------------------------------------------------------------- DropCounter
def test_drop_counter_counts_and_logs_a_few_lines_per_reason(caplog):
    c = DropCounter()
    with caplog.at_level(logging.WARNING, logger="minesar.wire"):
        for _ in range(3):
            c.drop("shape", "actor-1", "obs wrong")
        c.drop("nonfinite", "actor-1")
        c.drop("shape", "actor-2")   # a fourth "shape" within the minute: only counted
        try:
            decode_segment(framed("traj", b"\xc1"))
        except WireError as e:
            c.record(e)
    assert len([r for r in caplog.records if r.name == "minesar.wire"]) == 5  # 3 shape, 1 nonfinite, 1 msgpack
    assert c.suppressed == 1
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


def test_drop_counter_log_is_bounded_whatever_the_senders(caplog):
    """A flood under 5,000 forged ids writes 3 lines per reason per minute and one summary per
    minute, not a line per sender (issue 18: 267 lines in one flood)."""
    now = [0.0]
    c = DropCounter(clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="minesar.wire"):
        for minute in range(3):
            now[0] = minute * 60.0
            for i in range(5_000):
                c.drop("unknown_actor", f"x{i}")
                c.drop("header", f"x{i}")
        now[0] = 200.0
        c.maybe_summary()
    lines = [r.getMessage() for r in caplog.records if r.name == "minesar.wire"]
    assert len(lines) == 3 * (2 * 3 + 1), lines[:10]   # per minute: 3 per reason + 1 summary
    assert c.logged_lines == len(lines)
    summaries = [x for x in lines if x.startswith("dropped in the last")]
    assert len(summaries) == 3
    assert "unknown_actor 5000 (1024+ senders)" in summaries[0] and "30000 since start" in summaries[-1]
    assert c.total == 30_000 and len(c.snapshot()["by_sender"]) == 1025
    c.maybe_summary()  # nothing dropped since: no line
    assert len([r for r in caplog.records if r.name == "minesar.wire"]) == len(lines)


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


# ---------------------------------------------------------------- exact reason + detail of every refusal
# Each case: (thunk, reason, detail). The detail is compared in full, so a refusal names the field,
# the value it got and the bound or value it wanted (and a mutant that changes the wording, the
# field name or a bound is caught).
I64 = "0..9223372036854775807"
SIG = "-9223372036854775808..9223372036854775807"


def wire_error(fn, *a, **kw) -> WireError:
    with pytest.raises(WireError) as ei:
        fn(*a, **kw)
    assert ei.value.reason in REASONS
    return ei.value


def weights_bytes(**kw) -> bytes:
    return encode_weights(RUN, 3, 2, make_agents(), **kw)


def mut_w(fn, agent: str = "uav"):
    """weights bytes with fn applied to one agent's map"""
    return mutate(weights_bytes(), lambda o: fn(o["agents"][agent]))


def _set(d, path, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    return d


def _del(d, path):
    for k in path[:-1]:
        d = d[k]
    del d[path[-1]]


def seg_with(**kw) -> Segment:
    seg = make_segment(t=kw.pop("t", 6))
    for k, v in kw.items():
        setattr(seg, k, v)
    return seg


def ep(**kw) -> EpisodeStat:
    base = dict(agent="uav", ret=1.0, length=3, arrived=True, collided=False, timeout=False, success=True)
    base.update(kw)
    return EpisodeStat(**base)


def status_kw(**kw) -> dict:
    args = dict(env_steps=1, episodes=1, sps=1.0, policy_version=1, time=1.0)
    args.update(kw)
    return args


def w_plain(**kw) -> dict:
    w = make_agents()["uav"]
    plain = {"net": dict(w.net), "net_kwargs": dict(w.net_kwargs),
             "obs_norm": {"mean": w.obs_norm.mean, "var": w.obs_norm.var, "count": 5.0}}
    plain.update(kw)
    return plain


def _norm(**kw) -> ObsNorm:
    d = OBS_DIM["uav"]
    base = dict(mean=np.zeros(d), var=np.ones(d), count=1.0)
    base.update(kw)
    return ObsNorm(**base)


def _net(**kw) -> dict:
    net = dict(make_agents()["uav"].net)
    net.update(kw)
    return net


KW = net_kwargs_for("uav")
LONG_KEYS = {("k" * 50) + str(i): 1 for i in range(6)}        # 6 unknown keys with reprs over 40 chars
LONG_REPRS = str(["'" + "k" * 39] * 5)                          # what the detail lists: 5, cut to 40
NL = len(weights_bytes())

EXACT = [
    # _unpack: payload, size, msgpack, top level, schema version, kind, key sets
    ("payload_type", lambda: decode_status("abc"), "type", "payload is str, want bytes (ZBytes: call .to_bytes())"),
    ("too_large_decode", lambda: decode_status(status_bytes(), max_bytes=len(status_bytes()) - 1),
     "too_large", f"status: {len(status_bytes())} bytes > {len(status_bytes()) - 1}"),
    ("trailing", lambda: decode_status(status_bytes() + b"\x00"), "trailing",
     "status: ExtraData: 1 bytes after the message"),
    ("msgpack_trailing", lambda: decode_status(framed("status", status_bytes()[F.HEADER_BYTES:] + b"\x00")),
     "msgpack", "status: ExtraData: unpack(b) received extra data."),
    ("checksum", lambda: decode_status(status_bytes()[:-1] + bytes([status_bytes()[-1] ^ 1])), "checksum",
     f"status: CRC32C mismatch over {len(status_bytes())} bytes"),
    ("header_magic", lambda: decode_status(b"MSAX" + status_bytes()[4:]), "header", "status: bad magic b'MSAX'"),
    ("header_short", lambda: decode_status(status_bytes()[:-1]), "header",
     f"status: header says {len(status_bytes()) - 16} body bytes, {len(status_bytes()) - 17} arrived"),
    ("unframed", lambda: decode_status(status_bytes()[F.HEADER_BYTES:]), "schema_version",
     "status: an unframed msgpack message (schema 1), want 2"),
    ("msgpack_int_key", lambda: decode_status(framed("status", msgpack.packb({1: 1}))), "msgpack",
     "status: ValueError: int is not allowed for map key when strict_map_key=True"),
    ("msgpack_ext0", lambda: decode_status(framed("status", b"\xc7\x00\x05")), "msgpack",
     "status: ValueError: msgpack ext types are not allowed"),
    ("msgpack_ext1", lambda: decode_status(framed("status", b"\xd4\x05\x00")), "msgpack",
     "status: ValueError: 2 exceeds max_ext_len(0)"),
    ("msgpack_str_len", lambda: decode_status(framed("status", msgpack.packb({"v": "s" * 4097}))), "msgpack",
     "status: ValueError: 4097 exceeds max_str_len(4096)"),
    ("msgpack_array_len_max_t", lambda: decode_segment(
        mutate(traj_bytes(), lambda o: o.update(episodes=[0] * 1025)), max_t=10), "msgpack",
     "traj: ValueError: 1025 exceeds max_array_len(1024)"),
    ("msgpack_array_len_default", lambda: decode_segment(
        mutate(traj_bytes(), lambda o: o.update(episodes=[0] * (M.MAX_T + 1)))), "msgpack",
     f"traj: ValueError: {M.MAX_T + 1} exceeds max_array_len({M.MAX_T})"),
    ("msgpack_map_len", lambda: decode_status(
        mutate(status_bytes(), lambda o: o.update(extra={f"k{i:04}": 1 for i in range(4113)}))), "msgpack",
     "status: ValueError: 4113 exceeds max_map_len(4112)"),
    ("msgpack_map_len_at_limit", lambda: decode_status(
        mutate(status_bytes(), lambda o: o.update(extra={f"k{i:04}": 1 for i in range(4112)}))), "too_large",
     "status.extra: 4112 entries > 64"),
    ("top_level_list", lambda: decode_status(framed("status", msgpack.packb([1]))), "type", "status: top level is list, want map"),
    ("schema_version_long", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(v="9" * 30))),
     "schema_version", "status: schema version 99999999999999999999, want 2"),
    ("schema_version_missing", lambda: decode_weights(mutate(weights_bytes(), lambda o: o.pop("v"))),
     "schema_version", "weights: schema version None, want 2"),
    ("kind_long", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(kind="y" * 30))),
     "kind", "kind 'yyyyyyyyyyyyyyyyyyyy', want 'status'"),
    ("missing_key", lambda: decode_status(mutate(status_bytes(), lambda o: o.pop("sps"))),
     "missing_key", "status: missing ['sps']"),
    ("unknown_key", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(LONG_KEYS))),
     "unknown_key", f"status: unknown {LONG_REPRS}"),
    ("keys_not_map", lambda: decode_weights(mutate(weights_bytes(), lambda o: o["agents"].update(uav=[1]))),
     "type", "weights[uav]: expected map, got list"),
    # status, decode side
    ("st_run_id", lambda: decode_status(status_bytes(), "run-2"), "run_id", "message for run 'run-1', this is 'run-2'"),
    ("st_actor_id", lambda: decode_status(status_bytes(), actor_id="actor-1"), "actor_id",
     "message from 'actor-0' on the key of 'actor-1'"),
    ("st_env_steps_type", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(env_steps="x"))),
     "type", "env_steps: str, want int"),
    ("st_env_steps_neg", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(env_steps=-1))),
     "value", f"env_steps: -1 outside {I64}"),
    ("st_episodes_type", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(episodes=1.5))),
     "type", "episodes: float, want int"),
    ("st_sps_type", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(sps="x"))),
     "type", "sps: str, want number"),
    ("st_sps_neg", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(sps=-0.5))),
     "value", "sps: -0.5 < 0.0"),
    ("st_sps_nan", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(sps=math.nan))),
     "nonfinite", "sps: nan"),
    ("st_pv_type", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(policy_version=None))),
     "type", "policy_version: NoneType, want int"),
    ("st_time_neg", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(time=-0.5))),
     "value", "time: -0.5 < 0.0"),
    ("st_time_type", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(time="x"))),
     "type", "time: str, want number"),
    ("st_extra_type", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(extra=[1]))),
     "type", "status.extra: not a map"),
    ("st_extra_value_type", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(extra={"e" * 50: "x"}))),
     "type", f"status.extra.{'e' * 40}: str, want number"),
    ("st_extra_int_range", lambda: decode_status(mutate(status_bytes(), lambda o: o.update(extra={"e" * 50: 2**63}))),
     "value", f"status.extra.{'e' * 40}: {2**63} outside {SIG}"),
    # status, encode side
    ("se_env_steps", lambda: encode_status(RUN, "a", **status_kw(env_steps="x")), "type", "env_steps: str, want int"),
    ("se_episodes", lambda: encode_status(RUN, "a", **status_kw(episodes=-1)), "value", f"episodes: -1 outside {I64}"),
    ("se_sps_type", lambda: encode_status(RUN, "a", **status_kw(sps="x")), "type", "sps: str, want number"),
    ("se_sps_neg", lambda: encode_status(RUN, "a", **status_kw(sps=-1)), "value", "sps: -1.0 < 0.0"),
    ("se_pv", lambda: encode_status(RUN, "a", **status_kw(policy_version=-1)), "value",
     f"policy_version: -1 outside {I64}"),
    ("se_time_neg", lambda: encode_status(RUN, "a", **status_kw(time=-1)), "value", "time: -1.0 < 0.0"),
    ("se_time_type", lambda: encode_status(RUN, "a", **status_kw(time="x")), "type", "time: str, want number"),
    ("se_extra_too_many", lambda: encode_status(RUN, "a", **status_kw(extra={f"k{i}": i for i in range(65)})),
     "too_large", "status.extra: 65 entries > 64"),
    ("se_extra_name_type", lambda: encode_status(RUN, "a", **status_kw(extra={1: 1})), "type",
     "status.extra: name is int, want str"),
    ("se_extra_name_empty", lambda: encode_status(RUN, "a", **status_kw(extra={"": 1})), "value",
     "status.extra: name length 0 outside 1..256"),
    ("se_extra_name_long", lambda: encode_status(RUN, "a", **status_kw(extra={"n" * 257: 1})), "value",
     "status.extra: name length 257 outside 1..256"),
    ("se_extra_nan", lambda: encode_status(RUN, "a", **status_kw(extra={"e" * 50: math.inf})), "nonfinite",
     f"status.extra.{'e' * 40}: inf"),
    ("se_extra_int_low", lambda: encode_status(RUN, "a", **status_kw(extra={"k": -(2**63) - 1})), "value",
     f"status.extra.k: {-(2**63) - 1} outside {SIG}"),
    ("se_extra_np_int_high", lambda: encode_status(RUN, "a", **status_kw(extra={"k": np.uint64(2**63)})), "value",
     f"status.extra.k: {2**63} outside {SIG}"),
    ("se_too_large", lambda: encode_status(RUN, "a", **status_kw(), max_bytes=10), "too_large",
     f"status: encoded {len(encode_status(RUN, 'a', **status_kw()))} bytes > 10"),
    # stage (shared by traj and weights)
    ("stage_0", lambda: encode_weights(RUN, 1, 0, make_agents()), "value", "stage 0 not in (1, 2)"),
    ("stage_3", lambda: decode_weights(mutate(weights_bytes(), lambda o: o.update(stage=3))), "value",
     "stage 3 not in (1, 2)"),
    ("stage_neg", lambda: decode_weights(mutate(weights_bytes(), lambda o: o.update(stage=-1))), "value",
     f"stage: -1 outside {I64}"),
    ("stage_type", lambda: encode_segment(RUN, "a", seg_with(stage="1")), "type", "stage: str, want int"),
    # traj
    ("tr_agent_key", lambda: decode_segment(traj_bytes(), agent="ugv"), "unknown_agent",
     "message for agent 'uav' on the key of 'ugv'"),
    ("tr_pv_type", lambda: decode_segment(mutate(traj_bytes(), lambda o: o.update(policy_version=1.0))), "type",
     "policy_version: float, want int"),
    ("tr_pv_encode", lambda: encode_segment(RUN, "a", seg_with(policy_version=-1)), "value",
     f"policy_version: -1 outside {I64}"),
    ("tr_arrays_type", lambda: decode_segment(mutate(traj_bytes(), lambda o: o.update(arrays=[1]))), "type",
     "traj.arrays: expected map, got list"),
    ("tr_arrays_missing", lambda: decode_segment(mutate(traj_bytes(), lambda o: _del(o, ["arrays", "logp"]))),
     "missing_key", "traj.arrays: missing ['logp']"),
    ("tr_arrays_unknown", lambda: decode_segment(mutate(traj_bytes(), lambda o: _set(o, ["arrays", "zz"], 1))),
     "unknown_key", "traj.arrays: unknown [\"'zz'\"]"),
    ("tr_array_what", lambda: decode_segment(mutate(traj_bytes(), lambda o: _set(o, ["arrays", "logp", "dtype"], "c8"))),
     "dtype", "traj.logp: dtype 'c8' not allowed"),
    ("tr_array_max_bytes", lambda: decode_segment(
        mutate(traj_bytes(), lambda o: _set(o, ["arrays", "obs", "shape"], [100000, 34])), max_bytes=100000),
     "too_large", "traj.obs: shape [100000, 34] above 100000 bytes"),
    ("tr_array_default_limit", lambda: decode_segment(
        mutate(traj_bytes(), lambda o: _set(o, ["arrays", "obs", "shape"], [10**6, 34]))),
     "too_large", f"traj.obs: shape [1000000, 34] above {16 * 1024 * 1024} bytes"),
    ("tr_obs_not_array", lambda: encode_segment(RUN, "a", seg_with(obs=[[0.0] * 34] * 6)), "type",
     "traj[uav].obs: not an array"),
    ("tr_obs_1d", lambda: encode_segment(RUN, "a", seg_with(obs=np.zeros(6, np.float32))), "shape",
     "traj[uav].obs: shape (6,), want (T, 34)"),
    ("tr_length", lambda: encode_segment(RUN, "a", make_segment(t=6), max_t=5), "length",
     "traj[uav]: T=6 outside 1..5"),
    ("tr_check_arrays", lambda: encode_segment(RUN, "a", seg_with(logp=np.zeros(6))), "dtype",
     "traj[uav].logp: dtype float64, want float32"),
    ("tr_episodes_type", lambda: decode_segment(mutate(traj_bytes(), lambda o: o.update(episodes={}))), "type",
     "traj.episodes: not a list"),
    ("tr_episodes_many_decode", lambda: decode_segment(
        mutate(traj_bytes(t=2), lambda o: o.update(episodes=o["episodes"] * 3))), "too_large",
     "traj: 3 episodes in 2 steps"),
    ("tr_episodes_many_encode", lambda: encode_segment(RUN, "a", seg_with(t=2, episodes=[ep()] * 3)), "too_large",
     "traj: 3 episodes in 2 steps"),
    ("tr_episodes_1024_max_t", lambda: decode_segment(
        mutate(traj_bytes(), lambda o: o.update(episodes=[0] * 1024)), max_t=10), "too_large",
     "traj: 1024 episodes in 6 steps"),
    ("tr_ep_keys", lambda: decode_segment(mutate(traj_bytes(), lambda o: o["episodes"][0].pop("success"))),
     "missing_key", "traj.episodes[0]: missing ['success']"),
    ("tr_ep_agent", lambda: encode_segment(RUN, "a", seg_with(episodes=[ep(), ep(agent="cat")])),
     "unknown_agent", "unknown agent 'cat'"),
    *[(f"tr_ep_{f}_decode", (lambda f=f, v=v: decode_segment(mutate(
        traj_bytes(t=3), lambda o: o.update(episodes=[o["episodes"][0], dict(o["episodes"][0], **{f: v})])))),
       "type", f"traj.episodes[1].{f}: {tn}")
      for f, v, tn in [("ret", "x", "str, want number"), ("length", 1.0, "float, want int"),
                       ("arrived", 1, "int, want bool"), ("collided", None, "NoneType, want bool"),
                       ("timeout", "t", "str, want bool"), ("success", 0, "int, want bool")]],
    ("tr_ep_ret_encode", lambda: encode_segment(RUN, "a", seg_with(episodes=[ep(), ep(ret=math.nan)])),
     "nonfinite", "traj.episodes[1].ret: nan"),
    ("tr_ep_length_encode", lambda: encode_segment(RUN, "a", seg_with(episodes=[ep(), ep(length=-2)])),
     "value", f"traj.episodes[1].length: -2 outside {I64}"),
    # weights, message level
    ("w_run_id", lambda: decode_weights(weights_bytes(), "run-2"), "run_id", "message for run 'run-1', this is 'run-2'"),
    ("w_too_large_decode", lambda: decode_weights(weights_bytes(), max_bytes=NL - 1), "too_large",
     f"weights: {NL} bytes > {NL - 1}"),
    ("w_too_large_encode", lambda: weights_bytes(max_bytes=NL - 1), "too_large",
     f"weights: encoded {NL} bytes > {NL - 1}"),
    ("w_version_type", lambda: decode_weights(mutate(weights_bytes(), lambda o: o.update(version="1"))), "type",
     "version: str, want int"),
    ("w_version_encode", lambda: encode_weights(RUN, -1, 1, make_agents()), "value", f"version: -1 outside {I64}"),
    ("w_agents_type", lambda: decode_weights(mutate(weights_bytes(), lambda o: o.update(agents=[1]))), "type",
     "weights.agents: not a map"),
    ("w_agents_empty", lambda: decode_weights(mutate(weights_bytes(), lambda o: o.update(agents={}))), "value",
     "weights: no agents"),
    ("w_agents_empty_encode", lambda: encode_weights(RUN, 1, 1, {}), "value", "weights: no agents"),
    ("w_agents_not_map_encode", lambda: encode_weights(RUN, 1, 1, [1]), "value", "weights: no agents"),
    ("w_agent_name", lambda: decode_weights(mutate(weights_bytes(), lambda o: o["agents"].update(cat={}))),
     "unknown_agent", "unknown agent 'cat'"),
    ("w_agent_keys", lambda: decode_weights(mut_w(lambda a: a.pop("obs_norm"))), "missing_key",
     "weights[uav]: missing ['obs_norm']"),
    # weights, one agent, decode side
    ("wd_net_type", lambda: decode_weights(mut_w(lambda a: a.update(net=[1]))), "type", "weights[uav].net: not a map"),
    ("wd_net_name_empty", lambda: decode_weights(mut_w(lambda a: a["net"].update({"": 1}))), "value",
     "weights[uav].net: name length 0 outside 1..256"),
    ("wd_net_name_long", lambda: decode_weights(mut_w(lambda a: a["net"].update({"n" * 257: 1}))), "value",
     "weights[uav].net: name length 257 outside 1..256"),
    ("wd_net_array_what", lambda: decode_weights(mut_w(lambda a: a["net"].update({"n" * 50: {"dtype": "c8"}}))),
     "missing_key", f"weights[uav].net[{'n' * 40}]: missing ['data', 'shape']"),
    ("wd_net_array_dtype", lambda: decode_weights(mut_w(lambda a: _set(a, ["net", "value_head.bias", "dtype"], "c8"))),
     "dtype", "weights[uav].net[value_head.bias]: dtype 'c8' not allowed"),
    ("wd_net_array_limit", lambda: decode_weights(
        mut_w(lambda a: _set(a, ["net", "value_head.bias", "shape"], [10**5])), max_bytes=NL + 1000),
     "too_large", f"weights[uav].net[value_head.bias]: shape [100000] above {NL + 1000} bytes"),
    ("wd_net_array_default_limit", lambda: decode_weights(
        mut_w(lambda a: _set(a, ["net", "value_head.bias", "shape"], [10**8]))),
     "too_large", f"weights[uav].net[value_head.bias]: shape [100000000] above {64 * 1024 * 1024} bytes"),
    ("wd_kwargs_type", lambda: decode_weights(mut_w(lambda a: a.update(net_kwargs=[1]))), "type",
     "weights[uav].net_kwargs: not a map"),
    ("wd_kwargs_nan", lambda: decode_weights(mut_w(lambda a: _set(a, ["net_kwargs", "norm_clip"], math.nan))),
     "nonfinite", "weights[uav].net_kwargs.norm_clip: nan"),
    ("wd_kwargs_arch", lambda: decode_weights(mut_w(lambda a: _set(a, ["net_kwargs", "obs_dim"], 33))),
     "architecture", "weights[uav].net_kwargs.obs_dim: 33, agent 'uav' observes 34 per frame, "
     "[34, 68, 102, 136, 170, 204, 238, 272] in all"),
    ("wd_norm_type", lambda: decode_weights(mut_w(lambda a: a.update(obs_norm=[1]))), "type",
     "weights[uav].obs_norm: expected map, got list"),
    ("wd_norm_keys", lambda: decode_weights(mut_w(lambda a: a["obs_norm"].pop("count"))), "missing_key",
     "weights[uav].obs_norm: missing ['count']"),
    ("wd_norm_mean_what", lambda: decode_weights(mut_w(lambda a: _set(a, ["obs_norm", "mean", "dtype"], "c8"))),
     "dtype", "weights[uav].obs_norm.mean: dtype 'c8' not allowed"),
    ("wd_norm_var_what", lambda: decode_weights(mut_w(lambda a: _set(a, ["obs_norm", "var", "dtype"], "c8"))),
     "dtype", "weights[uav].obs_norm.var: dtype 'c8' not allowed"),
    ("wd_norm_mean_limit", lambda: decode_weights(
        mut_w(lambda a: _set(a, ["obs_norm", "mean", "shape"], [10**5])), max_bytes=NL + 1000),
     "too_large", f"weights[uav].obs_norm.mean: shape [100000] above {NL + 1000} bytes"),
    ("wd_norm_var_limit", lambda: decode_weights(
        mut_w(lambda a: _set(a, ["obs_norm", "var", "shape"], [10**5])), max_bytes=NL + 1000),
     "too_large", f"weights[uav].obs_norm.var: shape [100000] above {NL + 1000} bytes"),
    ("wd_norm_count_neg", lambda: decode_weights(mut_w(lambda a: _set(a, ["obs_norm", "count"], -1))), "value",
     "weights[uav].obs_norm.count: -1.0 < 0.0"),
    ("wd_norm_count_type", lambda: decode_weights(mut_w(lambda a: _set(a, ["obs_norm", "count"], "1"))), "type",
     "weights[uav].obs_norm.count: str, want number"),
    ("wd_tensor_shape", lambda: decode_weights(mut_w(lambda a: _set(a, ["net", "value_head.bias"],
                                                                    encode_array(np.zeros(3, np.float32))))),
     "shape", "weights[uav].net[value_head.bias]: shape (3,), the declared network has (2,)"),
    ("wd_tensor_nan", lambda: decode_weights(mut_w(lambda a: _set(a, ["net", "value_head.bias"],
                                                                  encode_array(np.array([0, np.nan], np.float32))))),
     "nonfinite", "weights[uav].net[value_head.bias]: non-finite values"),
    # weights, one agent, encode side (maps and AgentWeights)
    ("we_agent_type", lambda: encode_weights(RUN, 1, 1, {"uav": 5}), "type",
     "weights[uav]: int, want AgentWeights or map"),
    ("we_agent_keys", lambda: encode_weights(RUN, 1, 1, {"uav": {"net": {}, "net_kwargs": {}}}), "missing_key",
     "weights[uav]: missing ['obs_norm']"),
    ("we_norm_keys", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(obs_norm={"mean": 0, "var": 0})}),
     "missing_key", "weights[uav].obs_norm: missing ['count']"),
    ("we_norm_type", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(obs_norm=7)}), "type",
     "weights[uav].obs_norm: int"),
    ("we_net_type", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net=[1])}), "type",
     "weights[uav].net: not a map"),
    ("we_kwargs_type", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net_kwargs=[1])}), "type",
     "weights[uav].net_kwargs: not a map"),
    ("we_net_name_type", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net=_net(**{}) | {1: np.zeros(1)})}),
     "type", "weights[uav].net: name is int, want str"),
    ("we_too_many_tensors", lambda: encode_weights(
        RUN, 1, 1, {"uav": w_plain(net={f"t{i}": np.zeros(1, np.float32) for i in range(4097)})}),
     "too_large", "weights[uav].net: 4097 tensors > 4096"),
    ("we_mean_dtype", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(
        obs_norm={"mean": [0] * 34, "var": [1.0] * 34, "count": 1})}),
     "dtype", "weights[uav].obs_norm.mean: dtype int64, want float32/float64"),
    ("we_kwargs_depth", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net_kwargs=dict(KW, norm_clip=[[[[[[[[1]]]]]]]]))}),
     "too_large", "weights[uav].net_kwargs.norm_clip[0][0][0][0][0][0][0][0]: nested deeper than 8"),
    ("we_kwargs_int_range", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net_kwargs=dict(KW, norm_clip=2**63))}),
     "value", "weights[uav].net_kwargs.norm_clip: int out of range"),
    ("we_kwargs_list_nan", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net_kwargs=dict(KW, x=[1.0, math.inf]))}),
     "nonfinite", "weights[uav].net_kwargs.x[1]: inf"),
    ("we_kwargs_key_type", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net_kwargs=dict(KW, x={1: 2}))}),
     "type", "weights[uav].net_kwargs.x: key int, want str"),
    ("we_kwargs_long_key", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net_kwargs=dict(KW, **{"k" * 50: math.nan}))}),
     "nonfinite", f"weights[uav].net_kwargs.{'k' * 40}: nan"),
    ("we_kwargs_object", lambda: encode_weights(RUN, 1, 1, {"uav": w_plain(net_kwargs=dict(KW, x=object()))}),
     "type", "weights[uav].net_kwargs.x: object is not json-able"),
    ("wd_net_name_256", lambda: decode_weights(mut_w(lambda a: a["net"].update(
        {"n" * 256: encode_array(np.zeros(1, np.float32))}))),
     "unknown_tensor", f"weights[uav].net: not in the declared network {['n' * 40]}"),
    # check_net_kwargs
    ("nk_type", lambda: M.check_net_kwargs("uav", [1]), "type", "weights[uav].net_kwargs: not a map"),
    ("nk_missing", lambda: M.check_net_kwargs("uav", {k: v for k, v in KW.items() if k != "layers"}),
     "architecture", "weights[uav].net_kwargs: missing ['layers']"),
    ("nk_unknown", lambda: M.check_net_kwargs("uav", dict(KW, **LONG_KEYS)), "architecture",
     f"weights[uav].net_kwargs: unknown {LONG_REPRS}"),
    ("nk_obs_dim", lambda: M.check_net_kwargs("ugv", dict(net_kwargs_for("ugv"), obs_dim=35)), "architecture",
     "weights[ugv].net_kwargs.obs_dim: 35, agent 'ugv' observes 34 per frame, [34] in all"),
    ("nk_obs_dim_type", lambda: M.check_net_kwargs("uav", dict(KW, obs_dim="34")), "type",
     "weights[uav].net_kwargs.obs_dim: str, want int"),
    ("nk_action_kind", lambda: M.check_net_kwargs("uav", dict(KW, action_kind="d" * 30)), "architecture",
     "weights[uav].net_kwargs.action_kind: 'dddddddddddddddddddd', agent 'uav' has 'continuous'"),
    ("nk_action_dim", lambda: M.check_net_kwargs("uav", dict(KW, action_dim=5)), "architecture",
     "weights[uav].net_kwargs.action_dim: 5, agent 'uav' has 4"),
    ("nk_action_dim_type", lambda: M.check_net_kwargs("uav", dict(KW, action_dim=4.0)), "type",
     "weights[uav].net_kwargs.action_dim: float, want int"),
    ("nk_hidden_0", lambda: M.check_net_kwargs("uav", dict(KW, hidden=0)), "value",
     "weights[uav].net_kwargs.hidden: 0 outside 1..8192"),
    ("nk_hidden_big", lambda: M.check_net_kwargs("uav", dict(KW, hidden=8193)), "value",
     "weights[uav].net_kwargs.hidden: 8193 outside 1..8192"),
    ("nk_layers_0", lambda: M.check_net_kwargs("uav", dict(KW, layers=0)), "value",
     "weights[uav].net_kwargs.layers: 0 outside 1..16"),
    ("nk_layers_big", lambda: M.check_net_kwargs("uav", dict(KW, layers=17)), "value",
     "weights[uav].net_kwargs.layers: 17 outside 1..16"),
    ("nk_clip_type", lambda: M.check_net_kwargs("uav", dict(KW, norm_clip="5")), "type",
     "weights[uav].net_kwargs.norm_clip: str, want number"),
    ("nk_clip_0", lambda: M.check_net_kwargs("uav", dict(KW, norm_clip=0)), "value",
     "weights[uav].net_kwargs.norm_clip: 0.0 <= 0"),
    # check_net_tensors
    ("nt_missing", lambda: M.check_net_tensors("uav", {}, KW), "missing_tensor",
     "weights[uav].net: missing ['log_std', 'trunk.gate.weight', 'trunk.gate.bias', 'trunk.body.0.weight', "
     "'trunk.body.0.bias']"),
    ("nt_unknown", lambda: M.check_net_tensors("uav", _net(**{("x" * 50) + str(i): np.zeros(1) for i in range(6)}), KW),
     "unknown_tensor", f"weights[uav].net: not in the declared network {['x' * 40] * 5}"),
    ("nt_dtype", lambda: M.check_net_tensors("uav", _net(**{"value_head.bias": np.zeros(2)}), KW), "dtype",
     "weights[uav].net[value_head.bias]: dtype float64, want float32"),
    # _check_agent_weights: values that the encoder's np.asarray would otherwise convert
    ("aw_not_array", lambda: M._check_agent_weights("uav", _net(**{"log_std": [0.0] * 4}), _norm(), KW), "type",
     "weights[uav].net[log_std]: not an array"),
    ("aw_name_type", lambda: M._check_agent_weights("uav", {5: np.zeros(1)}, _norm(), KW), "type",
     "weights[uav].net: name is int, want str"),
    ("aw_too_many", lambda: M._check_agent_weights("uav", {f"t{i}": np.zeros(1) for i in range(4097)}, _norm(), KW),
     "too_large", "weights[uav].net: 4097 tensors > 4096"),
    ("aw_4096_tensors", lambda: M._check_agent_weights("uav", {f"t{i}": np.zeros(1) for i in range(4096)}, _norm(), KW),
     "missing_tensor", "weights[uav].net: missing ['log_std', 'trunk.gate.weight', 'trunk.gate.bias', "
     "'trunk.body.0.weight', 'trunk.body.0.bias']"),
    ("aw_mean_not_array", lambda: M._check_agent_weights("uav", _net(), _norm(mean=[0.0] * 34), KW), "type",
     "weights[uav].obs_norm.mean: not an array"),
    ("aw_var_not_array", lambda: M._check_agent_weights("uav", _net(), _norm(var=[1.0] * 34), KW), "type",
     "weights[uav].obs_norm.var: not an array"),
    ("aw_var_dtype", lambda: M._check_agent_weights("uav", _net(), _norm(var=np.ones(34, np.float16)), KW), "dtype",
     "weights[uav].obs_norm.var: dtype float16, want float32/float64"),
    ("aw_mean_shape", lambda: M._check_agent_weights("uav", _net(), _norm(mean=np.zeros(33)), KW), "shape",
     "weights[uav].obs_norm.mean: shape (33,), want (34,)"),
    ("aw_var_nan", lambda: M._check_agent_weights("uav", _net(), _norm(var=np.full(34, np.inf)), KW), "nonfinite",
     "weights[uav].obs_norm.var: non-finite values"),
    ("aw_var_negative", lambda: M._check_agent_weights("uav", _net(), _norm(var=np.full(34, -1e-9)), KW), "value",
     "weights[uav].obs_norm.var: negative"),
    ("aw_count", lambda: M._check_agent_weights("uav", _net(), _norm(count=-0.5), KW), "value",
     "weights[uav].obs_norm.count: -0.5 < 0.0"),
]


@pytest.mark.parametrize("fn,want_reason,want_detail", [c[1:] for c in EXACT], ids=[c[0] for c in EXACT])
def test_refusal_reason_and_detail(fn, want_reason, want_detail):
    e = wire_error(fn)
    assert (e.reason, e.detail) == (want_reason, want_detail)
    assert str(e) == f"{want_reason}: {want_detail}"


# ---------------------------------------------------------------- accepted edge values round-trip exactly
def test_status_edges_round_trip_exactly():
    big = 2**63 - 1
    extra = {"n" * 256: -(2**63), "i": big, "np": np.int64(-3), "f": 0.25, "z": 0}
    data = encode_status(RUN, "actor-0", env_steps=big, episodes=big, sps=0, policy_version=big, time=0.5,
                         extra=extra)
    assert len(encode_status(RUN, "actor-0", env_steps=big, episodes=big, sps=0, policy_version=big, time=0.5,
                             extra=extra, max_bytes=len(data))) == len(data)       # exactly at the cap
    msg = decode_status(data, RUN, actor_id="actor-0", max_bytes=len(data))
    assert msg == M.StatusMessage(RUN, "actor-0", big, big, 0.0, big, 0.5,
                                  {"n" * 256: -(2**63), "i": big, "np": -3, "f": 0.25, "z": 0})
    assert {k: type(v) for k, v in msg.extra.items()} == {"n" * 256: int, "i": int, "np": int, "f": float, "z": int}
    assert type(msg.sps) is float and type(msg.env_steps) is int
    assert decode_status(mutate(data, lambda o: o.update(time=0, sps=0.0))).time == 0.0


def test_segment_edges_round_trip_exactly():
    eps = [ep(collided=True, timeout=True, arrived=False, success=False, length=0, ret=-0.0),
           ep(arrived=np.True_, collided=np.False_, timeout=np.bool_(True), success=np.bool_(False),
              length=np.int64(2**63 - 1), ret=np.float32(1.5))]
    seg = seg_with(t=2, episodes=eps, policy_version=2**63 - 1, stage=1)      # exactly T episodes
    aid, out = decode_segment(encode_segment(RUN, "actor-0", seg, max_t=2), RUN, actor_id="actor-0", agent="uav",
                              max_t=2)
    assert aid == "actor-0" and (out.policy_version, out.stage) == (2**63 - 1, 1)
    assert out.episodes == [EpisodeStat("uav", -0.0, 0, False, True, True, False),
                            EpisodeStat("uav", 1.5, 2**63 - 1, True, False, True, False)]
    assert [[type(getattr(e, f)) for f in M._EPISODE_KEYS] for e in out.episodes] == \
        [[str, float, int, bool, bool, bool, bool]] * 2


class _ArrayLike:
    """Not an ndarray, but converts to one (like a CPU torch tensor)."""

    def __init__(self, a):
        self.a = a

    def __array__(self, dtype=None, copy=None):
        return self.a


def test_weights_edges_round_trip_exactly():
    w = make_agents()["uav"]
    kw = dict(KW, hidden=np.int64(16), layers=np.int64(2), norm_clip=0.5)
    plain = {"net": {k: _ArrayLike(a) for k, a in w.net.items()}, "net_kwargs": dict(KW, norm_clip=0.5),
             "obs_norm": {"mean": [0.5] * 34, "var": [0.0] * 34, "count": 0.5}}
    data = encode_weights(RUN, 2**63 - 1, 2, {"uav": plain})
    msg = decode_weights(data, RUN, max_bytes=len(data))
    assert (msg.version, msg.stage, list(msg.agents)) == (2**63 - 1, 2, ["uav"])
    got = msg.agents["uav"]
    assert all(same(w.net[k], got.net[k]) for k in w.net) and set(got.net) == set(w.net)
    assert same(got.obs_norm.mean, np.full(34, 0.5)) and same(got.obs_norm.var, np.zeros(34))
    assert got.obs_norm.count == 0.5 and got.net_kwargs == dict(KW, norm_clip=0.5)
    out = M.check_net_kwargs("uav", kw)
    assert out == dict(KW, norm_clip=0.5) and type(out["hidden"]) is int and type(out["layers"]) is int
    for hidden, layers in ((1, 1), (M.MAX_HIDDEN, 1), (1, M.MAX_LAYERS)):
        assert M.check_net_kwargs("uav", dict(KW, hidden=hidden, layers=layers))["layers"] == layers
    # nested json at the depth limit passes the json check (then the architecture check names the key)
    e = wire_error(encode_weights, RUN, 1, 1, {"uav": w_plain(net_kwargs=dict(KW, x=[[[[[[[1]]]]]]]))})
    assert (e.reason, e.detail) == ("architecture", "weights[uav].net_kwargs: unknown [\"'x'\"]")


def test_net_layout_names_and_shapes_exactly():
    assert M.net_layout("uav", dict(KW, hidden=16, layers=2)) == {
        "log_std": (4,), "trunk.gate.weight": (34, 34), "trunk.gate.bias": (34,),
        "trunk.body.0.weight": (16, 34), "trunk.body.0.bias": (16,),
        "trunk.body.2.weight": (16, 16), "trunk.body.2.bias": (16,),
        "policy_head.weight": (4, 16), "policy_head.bias": (4,),
        "value_head.weight": (2, 16), "value_head.bias": (2,)}
    assert M.net_layout("ugv", dict(net_kwargs_for("ugv"), hidden=8, layers=1)) == {
        "trunk.gate.weight": (34, 34), "trunk.gate.bias": (34,),
        "trunk.body.0.weight": (8, 34), "trunk.body.0.bias": (8,),
        "policy_head.weight": (8, 8), "policy_head.bias": (8,),
        "value_head.weight": (2, 8), "value_head.bias": (2,)}
