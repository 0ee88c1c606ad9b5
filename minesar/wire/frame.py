"""The 16-byte frame around every MineSAR message: a header a receiver checks before it keeps
anything, and a CRC32C over the whole message.

Layout (little-endian)::

    0  4s  magic  b"MSAR"
    4  B   frame/schema version (= messages.SCHEMA_VERSION)
    5  B   kind code (1 traj, 2 weights, 3 status)
    6  H   flags, must be 0
    8  I   body length (bytes after the header)
    12 I   CRC32C of header bytes 0..11 followed by the body

Why a frame and not a checksum field inside the msgpack map: the check does not depend on the
map's fields (a new field changes nothing here), the header can be checked in O(1) on the
Zenoh thread before a payload is held or queued (`check_header`), and the CRC is verified
before msgpack parses a byte. CRC32C detects every single-bit error and every burst of up to
32 bits (the soak's damage was 24 overwritten bytes at the start: that breaks the magic).
Hardware CRC32C (SSE4.2 / ARMv8) via the ``crc32c`` package; its cost per sample is in
docs/distributed.md (experiments.bench_checksum).
"""
from __future__ import annotations

import struct

import crc32c as _crc32c

from minesar.wire.errors import WireError

MAGIC = b"MSAR"
VERSION = 2
HEADER = struct.Struct("<4sBBHII")
HEADER_BYTES = HEADER.size  # 16
KIND_CODES: dict[str, int] = {"traj": 1, "weights": 2, "status": 3}
_CODE_KINDS = {v: k for k, v in KIND_CODES.items()}
# first byte of a msgpack map: a schema-1 (unframed) message
_MSGPACK_MAP_FIRST = frozenset(range(0x80, 0x90)) | {0xDE, 0xDF}


def checksum(header12: bytes | memoryview, body: bytes | memoryview) -> int:
    """CRC32C of the header's first 12 bytes then the body (module-level so a benchmark can
    measure the frame without it)."""
    return _crc32c.crc32c(body, _crc32c.crc32c(header12))


def seal(kind: str, body: bytes) -> bytes:
    """``body`` (an encoded msgpack map) inside a frame of ``kind``."""
    head = HEADER.pack(MAGIC, VERSION, KIND_CODES[kind], 0, len(body), 0)[:12]
    return head + struct.pack("<I", checksum(head, body)) + body


def check_header(data: bytes | bytearray | memoryview, kind: str, max_bytes: int) -> int:
    """Check what can be checked in O(1): type, size cap, magic, version, kind, flags, and that
    the length field matches the payload's length. Returns the body length. Does not read the
    body (`open_frame` does, with the CRC)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError("type", f"payload is {type(data).__name__}, want bytes (ZBytes: call .to_bytes())")
    n = len(data)
    if n > max_bytes:
        raise WireError("too_large", f"{kind}: {n} bytes > {max_bytes}")
    if n < HEADER_BYTES:
        if n and data[0] in _MSGPACK_MAP_FIRST:
            raise WireError("schema_version", f"{kind}: an unframed msgpack message (schema 1), want {VERSION}")
        raise WireError("header", f"{kind}: {n} bytes, shorter than the {HEADER_BYTES}-byte header")
    magic, version, code, flags, length, _ = HEADER.unpack_from(data)
    if magic != MAGIC:
        if data[0] in _MSGPACK_MAP_FIRST:
            raise WireError("schema_version", f"{kind}: an unframed msgpack message (schema 1), want {VERSION}")
        raise WireError("header", f"{kind}: bad magic {bytes(magic)!r}")
    if version != VERSION:
        raise WireError("schema_version", f"{kind}: frame version {version}, want {VERSION}")
    if code != KIND_CODES[kind]:
        got = _CODE_KINDS.get(code)
        if got is None:
            raise WireError("header", f"{kind}: unknown kind code {code}")
        raise WireError("kind", f"kind {got!r}, want {kind!r}")
    if flags:
        raise WireError("header", f"{kind}: flags {flags:#x}, want 0")
    end = HEADER_BYTES + length
    if end > n:
        raise WireError("header", f"{kind}: header says {length} body bytes, {n - HEADER_BYTES} arrived")
    if end < n:
        # several whole messages end to end is a transport artefact the learner can split
        raise WireError("trailing", f"{kind}: ExtraData: {n - end} bytes after the message")
    return length


def open_frame(data: bytes | bytearray | memoryview, kind: str, max_bytes: int) -> memoryview:
    """The body of a checked frame (header as in `check_header`, then the CRC)."""
    check_header(data, kind, max_bytes)
    view = memoryview(data)
    want = HEADER.unpack_from(view)[5]
    body = view[HEADER_BYTES:]
    if checksum(view[:12], body) != want:
        raise WireError("checksum", f"{kind}: CRC32C mismatch over {len(view)} bytes")
    return body


def split_frames(data: bytes | bytearray | memoryview, max_parts: int = 16) -> list[bytes]:
    """The whole frames laid end to end in ``data``, by their length fields (``[data]`` when it
    is not a sequence of at least two whole frames). Each part is checked again by its decoder."""
    spans: list[bytes] = []
    off, n = 0, len(data)
    while off < n:
        if n - off < HEADER_BYTES or len(spans) >= max_parts:
            return [bytes(data)]
        magic, _, _, _, length, _ = HEADER.unpack_from(data, off)
        end = off + HEADER_BYTES + length
        if magic != MAGIC or end > n:
            return [bytes(data)]
        spans.append(bytes(data[off:end]))
        off = end
    return spans if len(spans) >= 2 else [bytes(data)]


def rewrite(data: bytes, fn) -> bytes:
    """A message with its map changed in place by ``fn(map)`` and framed again with a valid
    CRC: for fault injection and tests, where a decoder must refuse the content, not the frame."""
    import msgpack
    kind = _CODE_KINDS[HEADER.unpack_from(data)[2]]
    obj = msgpack.unpackb(bytes(data[HEADER_BYTES:]), raw=False)
    fn(obj)
    return seal(kind, msgpack.packb(obj, use_bin_type=True))
