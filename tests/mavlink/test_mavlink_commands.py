"""The action -> SET_ATTITUDE_TARGET contract and the simulated autopilot's receive side."""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from minesar.mavlink import (
    TYPE_MASK_IGNORE_ATTITUDE,
    CommandDecoder,
    CommandEncoder,
    CommandScales,
    RateThrustCommand,
    action_to_command,
    command_to_action,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
SCALES = CommandScales()


def f32(x: float) -> float:
    return float(np.float32(x))


def raw_frame(
    thrust: float = 0.5,
    rates: tuple[float, float, float] = (0.1, -0.2, 0.3),
    target_system: int = 1,
    target_component: int = 1,
    type_mask: int = TYPE_MASK_IGNORE_ATTITUDE,
    mavlink1: bool = False,
) -> bytes:
    """A SET_ATTITUDE_TARGET packed by pymavlink directly, bypassing CommandEncoder's checks."""
    mav = mavlink2.MAVLink(None, 255, 190)
    msg = mavlink2.MAVLink_set_attitude_target_message(
        7, target_system, target_component, type_mask, [1, 0, 0, 0], *rates, thrust
    )
    return msg.pack(mav, force_mavlink1=mavlink1)


def heartbeat() -> bytes:
    mav = mavlink2.MAVLink(None, 255, 190)
    return mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)


def assert_valid(cmds: list[RateThrustCommand]) -> None:
    for c in cmds:
        assert isinstance(c, RateThrustCommand)
        assert all(math.isfinite(v) for v in (c.roll_rate, c.pitch_rate, c.yaw_rate, c.thrust))
        assert 0.0 <= c.thrust <= 1.0


# --- scales ---------------------------------------------------------------------------------


def test_scales_dict_round_trip() -> None:
    s = CommandScales(max_roll_rate=3.0, max_pitch_rate=2.5, max_yaw_rate=1.0, hover_thrust=0.4)
    d = s.to_dict()
    assert d == {"max_roll_rate": 3.0, "max_pitch_rate": 2.5, "max_yaw_rate": 1.0, "hover_thrust": 0.4}
    assert CommandScales.from_dict(d) == s
    assert CommandScales.from_dict(CommandScales().to_dict()) == CommandScales()


@pytest.mark.parametrize(
    "change, word",
    [
        ({"bogus": 1.0}, "bogus"),
        ({"max_yaw_rate": None}, "max_yaw_rate"),
        ({"max_roll_rate": 0.0}, "max_roll_rate"),
        ({"max_pitch_rate": -1.0}, "max_pitch_rate"),
        ({"max_roll_rate": float("nan")}, "max_roll_rate"),
        ({"max_roll_rate": "2"}, "max_roll_rate"),
        ({"hover_thrust": 1.5}, "hover_thrust"),
    ],
)
def test_scales_from_dict_rejects_bad(change: dict, word: str) -> None:
    d = {**CommandScales().to_dict(), **change}
    with pytest.raises(ValueError, match=word):
        CommandScales.from_dict(d)


def test_scales_from_dict_names_missing_key() -> None:
    d = CommandScales().to_dict()
    del d["hover_thrust"]
    with pytest.raises(ValueError, match="hover_thrust"):
        CommandScales.from_dict(d)


# --- action <-> command -----------------------------------------------------------------------


def test_action_mapping_and_inverse() -> None:
    a = np.array([0.5, -1.0, 0.25, 0.0], dtype=np.float32)
    c = action_to_command(a, SCALES)
    assert c == RateThrustCommand(1.0, -2.0, 0.375, 0.5)
    back = command_to_action(c, SCALES)
    assert back.dtype == np.float32 and back.shape == (4,)
    np.testing.assert_array_equal(back, a)
    assert action_to_command([-1, -1, -1, -1], SCALES).thrust == 0.0
    assert action_to_command((1, 1, 1, 1), SCALES).thrust == 1.0


def test_action_is_clipped() -> None:
    c = action_to_command(np.array([5.0, -7.0, 1.5, -3.0]), SCALES)
    assert c == RateThrustCommand(SCALES.max_roll_rate, -SCALES.max_pitch_rate, SCALES.max_yaw_rate, 0.0)
    c = action_to_command([0.0, 0.0, 0.0, 9.0], SCALES)
    assert c.thrust == 1.0


@pytest.mark.parametrize(
    "bad",
    [
        [0.0, 0.0, float("nan"), 0.0],
        np.array([0.0, np.inf, 0.0, 0.0]),
        [-np.inf, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.0] * 5,
        np.zeros((1, 4)),
        np.zeros((4, 1)),
        np.zeros(3),
        "abcd",
        None,
        ["a", 0, 0, 0],
    ],
)
def test_action_rejects_nonfinite_and_wrong_shape(bad: object) -> None:
    with pytest.raises(ValueError):
        action_to_command(bad, SCALES)  # type: ignore[arg-type]


def test_command_to_action_clips() -> None:
    a = command_to_action(RateThrustCommand(100.0, -100.0, 0.0, 2.0), SCALES)
    np.testing.assert_array_equal(a, np.array([1, -1, 0, 1], dtype=np.float32))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1, 1, width=32), min_size=4, max_size=4))
def test_action_bytes_action_round_trip(vals: list[float]) -> None:
    a = np.array(vals, dtype=np.float32)
    enc, dec = CommandEncoder(), CommandDecoder()
    (c,) = dec.decode(enc.encode(action_to_command(a, SCALES), 0))
    np.testing.assert_allclose(command_to_action(c, SCALES), a, atol=1e-6)


# --- encoder / decoder ------------------------------------------------------------------------


def test_every_field_round_trips_through_bytes() -> None:
    enc = CommandEncoder(system_id=42, component_id=191, target_system=3, target_component=7)
    cmd = RateThrustCommand(roll_rate=0.123, pitch_rate=-1.5, yaw_rate=0.75, thrust=0.6)
    buf = enc.encode(cmd, time_boot_ms=123456)
    assert buf[0] == mavlink2.PROTOCOL_MARKER_V2

    # What a real autopilot would read (plain pymavlink parser).
    m = mavlink2.MAVLink(None, 1, 1).parse_char(buf)
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.id == 82
    assert (m.get_srcSystem(), m.get_srcComponent()) == (42, 191)
    assert (m.target_system, m.target_component) == (3, 7)
    assert m.type_mask == 128
    assert list(m.q) == [1.0, 0.0, 0.0, 0.0]
    assert m.time_boot_ms == 123456
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust) == (
        f32(0.123), f32(-1.5), f32(0.75), f32(0.6))

    dec = CommandDecoder(target_system=3, target_component=7)
    assert dec.decode(buf) == [RateThrustCommand(f32(0.123), f32(-1.5), f32(0.75), f32(0.6))]
    assert dec.accepted == 1 and not dec.rejected


def test_sequence_number_advances() -> None:
    enc = CommandEncoder()
    parser = mavlink2.MAVLink(None, 1, 1)
    seqs = [parser.parse_char(enc.encode(RateThrustCommand(0, 0, 0, 0.5), i)).get_seq() for i in range(300)]
    assert seqs[:3] == [0, 1, 2] and seqs[256] == 0


def test_encoder_refuses_invalid_commands() -> None:
    enc = CommandEncoder()
    for bad in (RateThrustCommand(0, 0, 0, 1.01), RateThrustCommand(0, 0, 0, -0.1),
                RateThrustCommand(0, 0, 0, float("nan")), RateThrustCommand(float("inf"), 0, 0, 0.5)):
        with pytest.raises(ValueError):
            enc.encode(bad, 0)
    with pytest.raises(ValueError):
        CommandEncoder(target_system=256)
    with pytest.raises(ValueError):
        CommandEncoder(signing_key=b"short")


def test_several_frames_in_one_buffer() -> None:
    enc, dec = CommandEncoder(), CommandDecoder()
    cmds = [RateThrustCommand(0.1 * i, 0.0, 0.0, 0.1 * i) for i in range(5)]
    buf = b"".join(enc.encode(c, i) for i, c in enumerate(cmds)) + heartbeat()
    out = dec.decode(buf)
    assert [c.thrust for c in out] == [f32(0.1 * i) for i in range(5)]
    assert dec.rejected == {"wrong_msg_id": 1}
    assert dec.decode(b"") == []


@pytest.mark.parametrize(
    "frame, reason",
    [
        (heartbeat(), "wrong_msg_id"),
        (raw_frame(target_system=2), "wrong_target"),
        (raw_frame(target_component=5), "wrong_target"),
        (raw_frame(type_mask=0), "wrong_type_mask"),
        (raw_frame(type_mask=128 | 64), "wrong_type_mask"),
        (raw_frame(thrust=float("nan")), "nonfinite"),
        (raw_frame(rates=(0.0, float("inf"), 0.0)), "nonfinite"),
        (raw_frame(thrust=1.0001), "thrust_range"),
        (raw_frame(thrust=-0.5), "thrust_range"),
        (raw_frame(mavlink1=True), "mavlink1"),
    ],
)
def test_rejects_and_counts(frame: bytes, reason: str) -> None:
    dec = CommandDecoder()
    assert dec.decode(frame) == []
    assert dec.rejected == {reason: 1}
    # the decoder is still fine afterwards
    assert len(dec.decode(raw_frame())) == 1


def test_truncated_frame() -> None:
    good = raw_frame()
    dec = CommandDecoder()
    for cut in (1, 2, 5, 11, len(good) - 1):
        assert dec.decode(good[:cut]) == []
    assert dec.rejected == {"truncated": 5}
    # a partial frame never leaks into the next call
    assert len(dec.decode(good)) == 1
    assert len(dec.decode(good + good[:10])) == 1
    assert dec.rejected["truncated"] == 6


@pytest.mark.parametrize("pos", [3, 10, 20, -3, -1])
def test_corrupted_crc(pos: int) -> None:
    buf = bytearray(raw_frame())
    buf[pos] ^= 0x5A
    dec = CommandDecoder()
    assert dec.decode(bytes(buf)) == []
    assert dec.rejected == {"bad_crc": 1}


def test_corruption_between_good_frames() -> None:
    good = raw_frame()
    bad = bytearray(good)
    bad[15] ^= 1
    dec = CommandDecoder()
    out = dec.decode(good + bytes(bad) + b"\x00junk" + good)
    assert len(out) == 2
    assert dec.rejected == {"bad_crc": 1, "bad_prefix": 1}


def test_bad_incompat_flags() -> None:
    buf = bytearray(raw_frame())
    buf[2] = 0x02
    dec = CommandDecoder()
    assert dec.decode(bytes(buf)) == [] and dec.rejected == {"bad_flags": 1}


# --- signing ------------------------------------------------------------------------------------


def test_signed_frames_accepted_with_right_key() -> None:
    enc = CommandEncoder(signing_key=KEY, link_id=3)
    dec = CommandDecoder(signing_key=KEY)
    bufs = [enc.encode(RateThrustCommand(0, 0, 0, 0.5), i) for i in range(10)]
    assert all(b[2] & mavlink2.MAVLINK_IFLAG_SIGNED for b in bufs)
    assert sum(len(dec.decode(b)) for b in bufs) == 10
    assert not dec.rejected
    # an unsigned-only decoder still accepts signed frames (it simply cannot check them)
    assert len(CommandDecoder().decode(enc.encode(RateThrustCommand(0, 0, 0, 0.5), 0))) == 1


def test_wrong_key_unsigned_and_replay_rejected() -> None:
    dec = CommandDecoder(signing_key=KEY)
    assert dec.decode(CommandEncoder(signing_key=OTHER_KEY).encode(RateThrustCommand(0, 0, 0, 0.5), 0)) == []
    assert dec.decode(CommandEncoder().encode(RateThrustCommand(0, 0, 0, 0.5), 0)) == []
    assert dec.decode(raw_frame(mavlink1=True)) == []
    assert dec.rejected == {"bad_signature": 1, "unsigned": 1, "mavlink1": 1}

    good = CommandEncoder(signing_key=KEY).encode(RateThrustCommand(0, 0, 0, 0.5), 0)
    assert len(dec.decode(good)) == 1
    assert dec.decode(good) == []  # replay: timestamp not newer than the last one of the stream
    assert dec.rejected["bad_signature"] == 2


def test_signed_frame_with_tampered_payload_rejected() -> None:
    buf = bytearray(CommandEncoder(signing_key=KEY).encode(RateThrustCommand(0, 0, 0, 0.5), 0))
    buf[-1] ^= 0xFF  # last signature byte: CRC still valid, signature not
    dec = CommandDecoder(signing_key=KEY)
    assert dec.decode(bytes(buf)) == [] and dec.rejected == {"bad_signature": 1}


def test_forged_timestamp_cannot_lock_out_real_sender() -> None:
    """A CRC-valid frame with a huge timestamp but the wrong key must not poison the stream."""
    dec = CommandDecoder(signing_key=KEY)
    forger = CommandEncoder(signing_key=OTHER_KEY)
    forger._writer.mav.signing.timestamp = 2**47  # far future
    assert dec.decode(forger.encode(RateThrustCommand(0, 0, 0, 0.5), 0)) == []
    assert len(dec.decode(CommandEncoder(signing_key=KEY).encode(RateThrustCommand(0, 0, 0, 0.5), 0))) == 1


def test_new_encoder_accepted_by_long_lived_decoder() -> None:
    dec = CommandDecoder(signing_key=KEY)
    for _ in range(3):
        enc = CommandEncoder(signing_key=KEY)
        for i in range(50):
            assert len(dec.decode(enc.encode(RateThrustCommand(0, 0, 0, 0.5), i))) == 1
    assert not dec.rejected


# --- fuzzing ------------------------------------------------------------------------------------

_GOOD = [raw_frame(), raw_frame(thrust=0.0), raw_frame(thrust=1.0, rates=(2.0, -2.0, 1.5))]
_SIGNED = [CommandEncoder(signing_key=KEY).encode(RateThrustCommand(0.1, 0.2, 0.3, 0.4), i) for i in range(3)]


@st.composite
def mutated(draw: st.DrawFn, pool: list[bytes]) -> bytes:
    frames = draw(st.lists(st.sampled_from(pool + [heartbeat(), raw_frame(thrust=float("nan"))]), min_size=1, max_size=4))
    buf = bytearray(b"".join(frames))
    for _ in range(draw(st.integers(0, 6))):
        op = draw(st.sampled_from(["flip", "set", "cut", "insert", "delete"]))
        if not buf:
            break
        i = draw(st.integers(0, len(buf) - 1))
        if op == "flip":
            buf[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            buf[i] = draw(st.integers(0, 255))
        elif op == "cut":
            del buf[i:]
        elif op == "insert":
            buf[i:i] = draw(st.binary(min_size=1, max_size=8))
        else:
            del buf[i]
    return bytes(buf)


_FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_FUZZ
@given(st.binary(max_size=300))
def test_fuzz_random_bytes_never_raise(data: bytes) -> None:
    for dec in (CommandDecoder(), CommandDecoder(signing_key=KEY)):
        out = dec.decode(data)
        assert_valid(out)
        out = dec.decode(b"\xfd" + data)  # start on a MAVLink 2 marker to reach deeper paths
        assert_valid(out)


@_FUZZ
@given(mutated(_GOOD))
def test_fuzz_mutated_frames_never_raise(data: bytes) -> None:
    dec = CommandDecoder()
    out = dec.decode(data)
    assert_valid(out)
    assert len(out) <= data.count(b"\xfd")
    # the decoder keeps working after any input
    assert len(dec.decode(_GOOD[0])) == 1


@_FUZZ
@given(mutated(_SIGNED))
def test_fuzz_mutated_signed_frames_never_raise(data: bytes) -> None:
    dec = CommandDecoder(signing_key=KEY)
    assert_valid(dec.decode(data))
    assert len(dec.decode(CommandEncoder(signing_key=KEY).encode(RateThrustCommand(0, 0, 0, 0.5), 0))) == 1


@_FUZZ
@given(st.one_of(st.text(max_size=5), st.none(), st.integers(), st.lists(st.integers(-1000, 1000), max_size=5)))
def test_non_bytes_input_never_raises(data: object) -> None:
    dec = CommandDecoder()
    assert dec.decode(data) == []  # type: ignore[arg-type]


def test_no_torch_or_zenoh_import() -> None:
    code = "import sys, minesar.mavlink; sys.exit(int(any(m in sys.modules for m in ('torch', 'zenoh'))))"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    assert subprocess.run([sys.executable, "-c", code], env=env).returncode == 0



def _frame_from_the_past(age_s: float, link_id: int, monkeypatch) -> bytes:
    """One signed frame of a new stream whose clock runs ``age_s`` seconds behind."""
    from minesar.mavlink import _link
    past = _link.signing_timestamp_now() - int(age_s * 100_000)  # 10 us units
    with monkeypatch.context() as m:
        m.setattr(_link, "signing_timestamp_now", lambda: past)
        return CommandEncoder(signing_key=KEY, link_id=link_id).encode(RateThrustCommand(0, 0, 0, 0.5), 0)


def test_stale_signed_stream_rejected(monkeypatch) -> None:
    """A new signed stream more than a minute behind the receiver's clock is refused
    (mavutil.setup_signing's rule), so a recorded stream cannot be replayed later; one a
    few seconds behind is accepted."""
    dec = CommandDecoder(signing_key=KEY)
    assert dec.decode(_frame_from_the_past(120.0, 5, monkeypatch)) == []
    assert dec.rejected == {"bad_signature": 1}
    assert len(dec.decode(_frame_from_the_past(5.0, 6, monkeypatch))) == 1
    # the refused stale stream locked nobody out: a current stream still passes
    assert len(dec.decode(CommandEncoder(signing_key=KEY, link_id=7).encode(RateThrustCommand(0, 0, 0, 0.5), 0))) == 1
    assert dec.rejected == {"bad_signature": 1}


def test_rejections_and_acceptances_are_counted_not_flagged() -> None:
    """Every reason counts each frame (two bad frames: 2), and accepted counts across calls."""
    dec = CommandDecoder()
    bad = [heartbeat(), raw_frame(target_system=9), raw_frame(type_mask=0), raw_frame(rates=(math.nan, 0.0, 0.0)),
           raw_frame(thrust=1.5)]
    for _ in range(2):
        for b in bad:
            assert dec.decode(b) == []
    assert dec.rejected == {"wrong_msg_id": 2, "wrong_target": 2, "wrong_type_mask": 2, "nonfinite": 2,
                            "thrust_range": 2}
    assert len(dec.decode(raw_frame() + raw_frame())) == 2 and len(dec.decode(raw_frame())) == 1
    assert dec.accepted == 3


def test_encoder_defaults_are_a_gcs_talking_to_vehicle_1() -> None:
    buf = CommandEncoder().encode(RateThrustCommand(0.1, 0.2, 0.3, 0.4), 5)
    m = mavlink2.MAVLink(None, 0, 0).decode(bytearray(buf))
    assert (m.get_srcSystem(), m.get_srcComponent()) == (255, 190)
    assert (m.target_system, m.target_component, m.type_mask, m.time_boot_ms) == (1, 1, 128, 5)
    assert list(m.q) == [1.0, 0.0, 0.0, 0.0]
    signed = CommandEncoder(signing_key=KEY).encode(RateThrustCommand(0, 0, 0, 0.5), 0)
    assert signed[-13] == 0    # default link id 0 (first byte of the 13-byte signature block)
