"""Shared MAVLink 2 plumbing: one pymavlink object per endpoint, signing, safe frame reading.

Private to ``minesar.mavlink``. Framing, CRC and signing are pymavlink's; this module only
keeps one parser per endpoint (no per-call allocation of parsers), resets it per buffer and
turns its errors into reject reasons so a receiver never raises on hostile bytes.
"""
from __future__ import annotations

import time
from collections import Counter

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["FrameReader", "FrameWriter", "mavlink2", "signing_timestamp_now"]

# MAVLink signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC.
_SIGNING_EPOCH_S = 1420070400.0
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED


def signing_timestamp_now() -> int:
    """Current MAVLink signing timestamp (10 us units since 2015-01-01)."""
    return int((time.time() - _SIGNING_EPOCH_S) * 100_000)


def _check_u8(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
        raise ValueError(f"{name} must be an int in 0..255, got {value!r}")
    return value


def _check_key(key: bytes | None) -> bytes | None:
    if key is None:
        return None
    if not isinstance(key, (bytes, bytearray)) or len(key) != 32:
        raise ValueError("signing_key must be 32 bytes (MAVLink 2 signing uses a 32-byte secret)")
    return bytes(key)


class FrameWriter:
    """Owns the sending pymavlink object: source ids, sequence number, optional signing."""

    def __init__(self, system_id: int, component_id: int, signing_key: bytes | None = None, link_id: int = 0) -> None:
        self.mav = mavlink2.MAVLink(None, _check_u8("system_id", system_id), _check_u8("component_id", component_id))
        key = _check_key(signing_key)
        self.signed = key is not None
        if key is not None:
            s = self.mav.signing
            s.secret_key = key
            s.link_id = _check_u8("link_id", link_id)
            s.sign_outgoing = True
            s.timestamp = signing_timestamp_now()

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        """Frame one message (pymavlink packs, CRCs and signs) and advance the sequence."""
        mav = self.mav
        if self.signed:
            # Keep timestamps tied to the wall clock (spec) and strictly increasing (pymavlink
            # adds 1 per frame), so a receiver that outlives this writer accepts a new writer.
            now = signing_timestamp_now()
            if now > mav.signing.timestamp:
                mav.signing.timestamp = now
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf


class FrameReader:
    """Receiving pymavlink object used on whole buffers; counts every rejected frame.

    ``read`` returns the CRC-valid (and, with a key, correctly signed) MAVLink 2 messages in a
    buffer. Everything else is counted in ``rejected`` by reason: ``bad_prefix`` (junk between
    frames), ``bad_crc``, ``bad_length``, ``bad_flags`` (unknown incompat flags), ``unsigned``,
    ``bad_signature`` (wrong key or replayed/old timestamp), ``mavlink1``, ``unknown_msg_id`` (an id
    outside the common dialect, whose CRC cannot be checked),
    ``truncated`` (partial frame at the end of the buffer), ``malformed``, ``parse_error``.
    """

    def __init__(self, signing_key: bytes | None = None) -> None:
        self.mav = mavlink2.MAVLink(None, 0, 0)
        self.mav.robust_parsing = True  # bad data comes back as MAVLink_bad_data, not MAVError
        key = _check_key(signing_key)
        self.signed = key is not None
        if key is not None:
            self.mav.signing.secret_key = key
            # Like mavutil.setup_signing: a new stream more than a minute in the past is refused.
            self.mav.signing.timestamp = signing_timestamp_now()
        self.rejected: Counter[str] = Counter()

    def _reset(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    @staticmethod
    def _classify(reason: str, data: bytes | bytearray) -> str:
        """Reject reason for a pymavlink MAVError / MAVLink_bad_data message."""
        if reason.startswith("Bad prefix"):
            return "bad_prefix"
        if "CRC" in reason:
            return "bad_crc"
        if "signature" in reason:
            if data[0] == mavlink2.PROTOCOL_MARKER_V1:
                return "mavlink1"
            return "bad_signature" if data[2] & _SIGNED else "unsigned"
        if "incompat_flags" in reason:
            return "bad_flags"
        if "length" in reason:
            return "bad_length"
        return "malformed"

    def _accept(self, m: mavlink2.MAVLink_message, out: list[mavlink2.MAVLink_message]) -> None:
        if isinstance(m, mavlink2.MAVLink_unknown):
            self.rejected["unknown_msg_id"] += 1
        elif m._msgbuf[0] != mavlink2.PROTOCOL_MARKER_V2:
            self.rejected["mavlink1"] += 1
        else:
            out.append(m)

    def read(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        """All valid MAVLink 2 messages in ``data``; never raises, parser state never carries over."""
        out: list[mavlink2.MAVLink_message] = []
        if not data:
            return out
        mav = self.mav
        rejected = self.rejected
        signing = mav.signing
        try:
            # pymavlink bumps a stream's timestamp before it checks the signature; undo that
            # for a rejected frame so an unsigned attacker cannot lock out the real sender.
            snap = dict(signing.stream_timestamps) if self.signed else None
            n = len(data)
            if n >= 12 and data[0] == mavlink2.PROTOCOL_MARKER_V2 and n == data[1] + 12 + (13 if data[2] & _SIGNED else 0):
                # Fast path, the per-step case: exactly one MAVLink 2 frame. pymavlink's decode
                # (CRC, signature, unpack) without its stream buffer bookkeeping.
                if data[2] & ~_SIGNED:
                    rejected["bad_flags"] += 1
                    return out
                try:
                    m = mav.decode(bytearray(data))
                except mavlink2.MAVError as e:
                    why = self._classify(e.message, data)
                    rejected[why] += 1
                    if snap is not None and why == "bad_signature":
                        signing.stream_timestamps = snap
                    return out
                self._accept(m, out)
                return out
            chunk: bytes = data
            while True:
                m = mav.parse_char(chunk)
                chunk = b""
                if m is None:
                    break
                if isinstance(m, mavlink2.MAVLink_bad_data):
                    why = self._classify(m.reason, m.data)
                    rejected[why] += 1
                    if snap is not None and why == "bad_signature":
                        signing.stream_timestamps = snap
                else:
                    self._accept(m, out)
                if not mav.buf:  # parser consumed everything and reset its buffer
                    break
                if snap is not None:
                    snap = dict(signing.stream_timestamps)
            if mav.buf_len() > 0:
                rejected["truncated"] += 1
        except Exception:  # noqa: BLE001 - hostile input must never crash the receiver
            rejected["parse_error"] += 1
        if mav.buf:
            self._reset()
        return out
