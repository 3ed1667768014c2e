"""Float64MultiArray on the wire: encode and validate serialized CDR directly.

Nodes publish and subscribe raw bytes; building the message through rclpy's
serializer costs 9-17 us, this codec ~2 us. The byte layout is the standard
XCDR1 little-endian serialization of ``std_msgs/msg/Float64MultiArray``, so any
ROS 2 tool reads what we publish, and we accept what any tool publishes.

Layout convention: one ``MultiArrayDimension`` per field, ``k`` first;
``label`` is the field name, ``size`` its element count, ``stride`` its
row length (a matrix travels row-major). ``data[0]`` is the sample index ``k``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["CDR_HEADER", "Codec", "DropCounter", "Shape", "WireError", "parse"]

CDR_HEADER = b"\x00\x01\x00\x00"  # XCDR1, little endian
_U32 = struct.Struct("<I")

Shape = tuple[int, ...]


class WireError(ValueError):
    """A message that fails validation; ``cause`` is a short stable key for counters."""

    def __init__(self, cause: str, detail: str) -> None:
        super().__init__(f"{cause}: {detail}")
        self.cause = cause
        self.detail = detail


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) // n * n


def _encode_layout(dims: Sequence[tuple[str, int, int]]) -> bytes:
    """Serialize ``layout`` (dim sequence + data_offset); offsets count from after the header."""
    out = bytearray(_U32.pack(len(dims)))
    for label, size, stride in dims:
        raw = label.encode() + b"\x00"
        out += _U32.pack(len(raw)) + raw
        out += b"\x00" * (_align(len(out), 4) - len(out))
        out += _U32.pack(size) + _U32.pack(stride)
    out += _U32.pack(0)  # data_offset
    return bytes(out)


def parse(raw: bytes) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """Parse any serialized Float64MultiArray into its dims and data.

    Raises
    ------
    WireError
        ``malformed`` if the bytes are not a Float64MultiArray.
    """
    try:
        if raw[:2] != CDR_HEADER[:2] or raw[1] != 1:
            raise WireError("malformed", "not a little-endian CDR message")
        body = memoryview(raw)[4:]
        (n_dims,) = _U32.unpack_from(body, 0)
        if n_dims > 64:
            raise WireError("malformed", f"{n_dims} layout dims")
        off = 4
        dims = []
        for _ in range(n_dims):
            (n,) = _U32.unpack_from(body, off)
            off += 4
            label = bytes(body[off:off + n - 1]).decode()
            off = _align(off + n, 4)
            size, stride = struct.unpack_from("<II", body, off)
            off += 8
            dims.append((label, size, stride))
        off += 4  # data_offset
        (n_data,) = _U32.unpack_from(body, off)
        off = _align(off + 4, 8) if n_data else off + 4
        if len(body) < off + 8 * n_data:
            raise WireError("malformed", "truncated data")
        data = np.frombuffer(body, dtype="<f8", count=n_data, offset=off)
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise WireError("malformed", str(exc)) from None
    return dims, data


@dataclass(frozen=True)
class Codec:
    """Encoder/validator for one topic's fields and shapes.

    Examples
    --------
    >>> c = Codec.of(("y", "u_applied"))
    >>> k, v = c.decode(c.encode(7, [0.5, -1.0]))
    >>> k, v.tolist()
    (7, [0.5, -1.0])
    """

    fields: tuple[str, ...]
    shapes: tuple[Shape, ...]

    @classmethod
    def of(cls, fields: Sequence[str], shapes: Sequence[Shape] | None = None) -> Codec:
        """Codec for ``fields`` (scalars unless ``shapes`` gives each field's shape)."""
        shapes = tuple(tuple(s) for s in shapes) if shapes is not None else ((1,),) * len(fields)
        if len(shapes) != len(fields):
            raise ValueError(f"fields and shapes differ in length: {fields} vs {shapes}")
        return cls(tuple(fields), shapes)

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(math.prod(s) for s in self.shapes)

    @property
    def payload_size(self) -> int:
        return sum(self.sizes)

    @property
    def dims(self) -> list[tuple[str, int, int]]:
        return [("k", 1, 1)] + [
            (name, size, shape[-1])
            for name, size, shape in zip(self.fields, self.sizes, self.shapes, strict=True)
        ]

    def __post_init__(self) -> None:
        # Built once: the layout of a topic never changes, only its data.
        object.__setattr__(self, "_prefix", self._build_prefix())
        object.__setattr__(self, "_size", 1 + self.payload_size)

    def _build_prefix(self) -> bytes:
        layout = _encode_layout(self.dims)
        n = 1 + self.payload_size
        off = len(layout) + 4
        pad = _align(off, 8) - off
        return CDR_HEADER + layout + _U32.pack(n) + b"\x00" * pad

    def encode(self, k: int, payload: Sequence[float] | np.ndarray) -> bytes:
        """Serialize sample ``k`` with ``payload`` (flat, fields concatenated in order)."""
        values = np.empty(self._size, dtype="<f8")
        values[0] = k
        values[1:] = np.asarray(payload, dtype=float).ravel()
        return self._prefix + values.tobytes()

    def decode(self, raw: bytes) -> tuple[int, np.ndarray]:
        """Validate and return ``(k, payload)``; payload is a read-only flat float64 view.

        Raises
        ------
        WireError
            with ``cause`` one of ``malformed``, ``layout``, ``length``, ``non_finite``,
            ``index``.
        """
        prefix = self._prefix
        if len(raw) == len(prefix) + 8 * self._size and raw.startswith(prefix):
            data = np.frombuffer(raw, dtype="<f8", offset=len(prefix))
        else:
            dims, data = parse(raw)
            self._check_layout(dims, data)
        if not np.isfinite(data).all():
            raise WireError("non_finite", "payload holds NaN or Inf")
        k = data[0]
        if k < 0 or k != int(k):
            raise WireError("index", f"sample index {k!r} is not a non-negative integer")
        return int(k), data[1:]

    def _check_layout(self, dims: list[tuple[str, int, int]], data: np.ndarray) -> None:
        want = self.dims
        if len(data) != 1 + self.payload_size:
            raise WireError("length", f"{len(data)} values, expected {1 + self.payload_size} "
                            f"({','.join(('k',) + self.fields)})")
        if not dims:
            return  # a bare array of the right length (e.g. from `ros2 topic pub`) is accepted
        if [d[0] for d in dims] != [d[0] for d in want]:
            raise WireError("layout", f"fields {[d[0] for d in dims]}, expected "
                            f"{[d[0] for d in want]}")
        if [d[1:] for d in dims] != [d[1:] for d in want]:
            raise WireError("shape", f"shapes {[d[1:] for d in dims]}, expected "
                            f"{[d[1:] for d in want]}")

    def split(self, payload: np.ndarray) -> dict[str, np.ndarray]:
        """Split a flat payload into named arrays of their shapes."""
        out, i = {}, 0
        for name, size, shape in zip(self.fields, self.sizes, self.shapes, strict=True):
            out[name] = payload[i:i + size].reshape(shape)
            i += size
        return out


class DropCounter:
    """Counts dropped messages per (topic, cause) and says when a cause is new.

    A node logs a cause the first time it is seen and only counts it afterwards,
    so a flood of bad messages cannot flood the log.
    """

    def __init__(self) -> None:
        self.counts: dict[str, dict[str, int]] = {}

    def add(self, topic: str, cause: str) -> bool:
        """Count one drop; True if this (topic, cause) was not seen before."""
        per = self.counts.setdefault(topic, {})
        per[cause] = per.get(cause, 0) + 1
        return per[cause] == 1

    @property
    def total(self) -> int:
        return sum(sum(v.values()) for v in self.counts.values())
