"""numpy arrays <-> msgpack-able maps ``{"dtype": str, "shape": [..], "data": bytes}``.

Decoding never executes anything: no pickle, no object dtypes, only the dtypes of
`ALLOWED_DTYPES`. The byte length must equal ``prod(shape) * itemsize`` exactly.
Data travel little-endian and C-contiguous.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from minesar.wire.errors import WireError

# wire name -> little-endian numpy dtype
ALLOWED_DTYPES: dict[str, np.dtype] = {
    "float32": np.dtype("<f4"),
    "float64": np.dtype("<f8"),
    "int64": np.dtype("<i8"),
    "int32": np.dtype("<i4"),
    "uint8": np.dtype("|u1"),
    "bool": np.dtype("|b1"),
}
MAX_NDIM = 8
MAX_ARRAY_BYTES = 256 * 1024 * 1024
ARRAY_KEYS = frozenset(("dtype", "shape", "data"))


def encode_array(a: np.ndarray) -> dict[str, Any]:
    """Return a msgpack-able map for ``a`` (one copy at most)."""
    if not isinstance(a, np.ndarray):
        raise WireError("type", f"expected numpy array, got {type(a).__name__}")
    name = a.dtype.name
    if name not in ALLOWED_DTYPES:
        raise WireError("dtype", f"dtype {a.dtype} not allowed on the wire")
    if a.ndim > MAX_NDIM:
        raise WireError("shape", f"{a.ndim} dims > {MAX_NDIM}")
    le = np.ascontiguousarray(a, dtype=ALLOWED_DTYPES[name])
    return {"dtype": name, "shape": [int(s) for s in a.shape], "data": le.tobytes()}


def decode_array(
    obj: Any,
    *,
    what: str = "array",
    max_bytes: int = MAX_ARRAY_BYTES,
    max_ndim: int = MAX_NDIM,
    copy: bool = True,
) -> np.ndarray:
    """Rebuild an array from `encode_array`'s map; raise `WireError` if anything is off.

    ``copy=True`` (default) returns a fresh, writable, native-order array;
    ``copy=False`` returns a read-only view of the message bytes.
    """
    if not isinstance(obj, Mapping):
        raise WireError("type", f"{what}: expected map, got {type(obj).__name__}")
    keys = set(obj.keys())
    if keys != ARRAY_KEYS:
        missing = ARRAY_KEYS - keys
        if missing:
            raise WireError("missing_key", f"{what}: missing {sorted(missing)}")
        raise WireError("unknown_key", f"{what}: unknown {sorted(map(repr, keys - ARRAY_KEYS))}")
    name, shape, data = obj["dtype"], obj["shape"], obj["data"]
    if not isinstance(name, str):
        raise WireError("type", f"{what}.dtype: not a string")
    dt = ALLOWED_DTYPES.get(name)
    if dt is None:
        raise WireError("dtype", f"{what}: dtype {name[:32]!r} not allowed")
    if not isinstance(shape, (list, tuple)):
        raise WireError("type", f"{what}.shape: not a list")
    if len(shape) > max_ndim:
        raise WireError("shape", f"{what}: {len(shape)} dims > {max_ndim}")
    n = 1
    for s in shape:
        if type(s) is not int:  # excludes bool
            raise WireError("type", f"{what}.shape: non-integer dim")
        if s < 0:
            raise WireError("shape", f"{what}: negative dim {s}")
        n *= s
        if n * dt.itemsize > max_bytes:
            raise WireError("too_large", f"{what}: shape {list(shape)} above {max_bytes} bytes")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError("type", f"{what}.data: not bytes")
    nbytes = n * dt.itemsize
    if len(data) != nbytes:
        raise WireError("shape", f"{what}: {len(data)} data bytes, shape {list(shape)} x {dt.itemsize} needs {nbytes}")
    if dt.kind == "b" and nbytes and np.frombuffer(data, dtype=np.uint8).max() > 1:
        raise WireError("value", f"{what}: bool bytes other than 0/1")
    arr = np.frombuffer(data, dtype=dt, count=n).reshape(tuple(shape))
    if copy:
        return arr.astype(dt.newbyteorder("="), copy=True)
    arr.flags.writeable = False
    return arr


def is_finite(a: np.ndarray) -> bool:
    """True for non-float arrays and float arrays without NaN/inf."""
    return a.dtype.kind != "f" or bool(np.isfinite(a).all())
