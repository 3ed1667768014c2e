"""Float64MultiArray on the wire: encode and validate serialized CDR directly.

Nodes publish and subscribe raw bytes; building the message through rclpy's
serializer costs 9-17 us, this codec ~2 us. The byte layout is the standard
XCDR1 little-endian serialization of ``std_msgs/msg/Float64MultiArray``, so any
ROS 2 tool reads what we publish, and we accept what any tool publishes.

Layout convention: ``data[0]`` is the sample index ``k``, then each field's
entries in order, a matrix row-major. The layout holds one ``MultiArrayDimension``
per array dimension of each field, as ROS's ``MultiArrayLayout`` describes one
array: ``size`` is that dimension's length and ``stride`` the entry count of it
and every later dimension of the field. A field's first dimension is labelled by
its name, each later one ``name[axis]``. So ``y`` of n outputs is
``("y", n, n)``, a scalar ``("k", 1, 1)``, an n x r ``dyhat_du`` is
``("dyhat_du", n, n*r), ("dyhat_du[1]", r, r)``, and a (1, h) field
``("W2", 1, h), ("W2[1]", h, h)`` is told apart from an (h,) one ``("W2", h, h)``.

Older messages and bags (before the vector fields) carry one dimension per field,
``(name, entries, row length)``: a 1-D field's dim is the same in both, and a
matrix's (``stride`` below ``size``) reads as (size / stride, stride); both are
still accepted (:func:`field_shapes`, :meth:`Codec.decode`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from neuro_mrac.topics import Topic, field_size

__all__ = ["CDR_HEADER", "Codec", "DropCounter", "Shape", "WireError", "field_dims",
           "field_shapes", "legacy_dim", "parse", "topic_codec", "topic_shapes"]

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


def field_dims(name: str, shape: Shape) -> list[tuple[str, int, int]]:
    """One field's layout dims: one per array dimension (ROS's size/stride convention).

    Examples
    --------
    >>> field_dims("dyhat_du", (2, 3))
    [('dyhat_du', 2, 6), ('dyhat_du[1]', 3, 3)]
    >>> field_dims("y", (1,))
    [('y', 1, 1)]
    """
    out = []
    for axis, size in enumerate(shape):
        out.append((name if axis == 0 else f"{name}[{axis}]", size, math.prod(shape[axis:])))
    return out


def legacy_dim(name: str, shape: Shape) -> tuple[str, int, int]:
    """A field's one dim as the layout before vector fields had it: (name, entries, row)."""
    return (name, math.prod(shape), shape[-1])


def field_shapes(dims: Sequence[tuple[str, int, int]], matrices: Sequence[str] = ()
                 ) -> list[tuple[str, Shape]]:
    """The fields a layout describes, each with its shape, in order (``k`` included).

    Reads the current layout (one dim per array dimension, later ones labelled
    ``name[axis]``) and the older one of one dim per field (a 1-D field alike; a
    matrix as (size / stride, stride); a field named in ``matrices`` is 2-D even
    with a single row, as its readers always knew).

    Raises
    ------
    WireError
        ``shape`` if a dimension does not fit the convention.
    """
    out: list[tuple[str, Shape]] = []
    i = 0
    while i < len(dims):
        label, size, stride = dims[i]
        j = i + 1
        while j < len(dims) and dims[j][0] == f"{label}[{j - i}]":
            j += 1
        group = dims[i:j]
        if len(group) > 1:
            shape = tuple(d[1] for d in group)
            if any(d[2] != math.prod(shape[a:]) for a, d in enumerate(group)):
                raise WireError("shape", f"field {label!r}: dims {list(group)} have strides "
                                "that are not the products of the later sizes")
        elif stride == size:
            shape = (1, size) if label in matrices else (size,)
        elif stride and size % stride == 0 and stride < size:
            shape = (size // stride, stride)     # the older layout of a matrix
        else:
            raise WireError("shape", f"field {label!r}: size {size} with stride {stride}")
        out.append((label, shape))
        i = j
    return out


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
        """The layout this codec writes: one dim per array dimension of each field."""
        out = [("k", 1, 1)]
        for name, shape in zip(self.fields, self.shapes, strict=True):
            out += field_dims(name, shape)
        return out

    @property
    def legacy_dims(self) -> list[tuple[str, int, int]]:
        """The same fields in the older layout of one dim per field (still accepted)."""
        return [("k", 1, 1)] + [legacy_dim(name, shape)
                                for name, shape in zip(self.fields, self.shapes, strict=True)]

    def __post_init__(self) -> None:
        # Built once: the layout of a topic never changes, only its data.
        object.__setattr__(self, "_prefix", self._build_prefix())
        object.__setattr__(self, "_size", 1 + self.payload_size)
        object.__setattr__(self, "_dims", self.dims)
        object.__setattr__(self, "_legacy", self.legacy_dims)

    def _build_prefix(self) -> bytes:
        layout = _encode_layout(self.dims)
        n = 1 + self.payload_size
        off = len(layout) + 4
        pad = _align(off, 8) - off
        return CDR_HEADER + layout + _U32.pack(n) + b"\x00" * pad

    def encode(self, k: int, payload: Sequence[float] | np.ndarray) -> bytes:
        """Serialize sample ``k`` with ``payload``: flat, or one value or array per field."""
        values = np.empty(self._size, dtype="<f8")
        values[0] = k
        try:
            values[1:] = np.asarray(payload, dtype=float).ravel()
        except ValueError:   # fields of different sizes (y of n, u of r): one after the other
            values[1:] = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in payload])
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
        if len(data) != 1 + self.payload_size:
            raise WireError("length", f"{len(data)} values, expected {1 + self.payload_size} "
                            f"({','.join(('k',) + self.fields)})")
        if not dims or dims == self._dims or dims == self._legacy:
            return  # a bare array of the right length (e.g. `ros2 topic pub`) is accepted too
        named = [d[0] for d in dims if not d[0].endswith("]")]
        if named != ["k", *self.fields]:
            raise WireError("layout", f"fields {named}, expected {['k', *self.fields]}")
        raise WireError("shape", f"shapes {[d[1:] for d in dims]}, expected "
                        f"{[d[1:] for d in self.dims]}")

    def split(self, payload: np.ndarray) -> dict[str, np.ndarray]:
        """Split a flat payload into named arrays of their shapes."""
        out, i = {}, 0
        for name, size, shape in zip(self.fields, self.sizes, self.shapes, strict=True):
            out[name] = payload[i:i + size].reshape(shape)
            i += size
        return out


def topic_shapes(topic: Topic, n: int = 1, r: int = 1) -> tuple[Shape, ...]:
    """Each field's shape for a plant of n outputs and r inputs (``topics`` gives the sizes).

    ``"n*r"`` is an (n, r) matrix even for n = r = 1; every other size a vector.
    """
    sizes = topic.sizes or ("1",) * len(topic.fields)
    if "var" in sizes:
        raise ValueError(f"{topic.name}: its shapes travel in each message's layout")
    return tuple((n, r) if size == "n*r" else (field_size(size, n, r),) for size in sizes)


def topic_codec(topic: Topic, n: int = 1, r: int = 1) -> Codec:
    """The codec of ``topic``'s fields at their sizes for n outputs and r inputs."""
    return Codec.of(topic.fields, topic_shapes(topic, n, r))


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
