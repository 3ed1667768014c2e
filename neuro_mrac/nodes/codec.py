"""The codec of a topic whose field shapes travel in each message's layout.

The identifier's weights have shapes set by its configuration; their readers
(sensitivity, a test, a probe) are not told them and read them from the
message's layout (``wire.field_shapes``: today's one dim per array dimension, or
the older one dim per field). :data:`AnyCodec` is what a node's input or output
may be encoded with.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from neuro_mrac.wire import Codec, WireError, field_shapes, parse

__all__ = ["AnyCodec", "LayoutCodec"]


class LayoutCodec:
    """A codec whose field shapes travel in the message layout (the identifier's weights).

    The shapes depend on the identifier's configuration: a consumer that is not
    told them reads them from each message's layout, checks them with
    ``check_shapes`` (a consistent set of blocks) and every payload with
    ``check_payload`` (cause ``value``), and once a message was taken for a
    sample (:meth:`accept`) holds every later one to exactly that layout.
    A stray message with another layout before that is judged on its own and
    cannot fix the topic's layout.
    """

    _MAX_LAYOUTS = 8   # layouts remembered before the first accepted message

    def __init__(self, fields: Sequence[str], matrices: Sequence[str] = (),
                 check_shapes: Callable[[tuple[tuple[int, ...], ...]], str | None] | None = None,
                 check_payload: Callable[[Codec, np.ndarray], str | None] | None = None
                 ) -> None:
        self.fields = tuple(fields)
        self.matrices = frozenset(matrices)  # always 2-D, even with a single row
        self.check_shapes = check_shapes
        self.check_payload = check_payload
        self.codec: Codec | None = None      # the topic's layout, once accepted
        self._last: Codec | None = None
        self._seen: dict[tuple, Codec] = {}

    def _codec_for(self, dims: list[tuple[str, int, int]], n_data: int) -> Codec:
        key = tuple(dims)
        codec = self._seen.get(key)
        if codec is not None:
            return codec
        named = field_shapes(dims, self.matrices)
        labels = tuple(name for name, _ in named)
        if labels != ("k",) + self.fields:
            raise WireError("layout", f"fields {list(labels)}, expected {['k', *self.fields]}")
        shapes = [shape for _, shape in named[1:]]
        # the length first: a layout that claims more than the message holds is never built
        entries = 1 + sum(math.prod(s) for s in shapes)
        if n_data != entries:
            raise WireError("length", f"{n_data} values, layout says {entries}")
        problem = self.check_shapes(tuple(shapes)) if self.check_shapes else None
        if problem is not None:
            raise WireError("shape", problem)
        codec = Codec.of(self.fields, shapes)
        if len(self._seen) < self._MAX_LAYOUTS:
            self._seen[key] = codec
        return codec

    def decode(self, raw: bytes) -> tuple[int, np.ndarray]:
        """Validate like :meth:`Codec.decode`, plus the shapes and the payload's values."""
        codec = self.codec
        if codec is None:
            dims, data = parse(raw)
            codec = self._codec_for(dims, len(data))
        k, payload = codec.decode(raw)
        if self.check_payload is not None:
            problem = self.check_payload(codec, payload)
            if problem is not None:
                raise WireError("value", problem)
        self._last = codec
        return k, payload

    def accept(self) -> None:
        """The last decoded message was taken for a sample: its layout is the topic's."""
        if self.codec is None:
            self.codec = self._last


AnyCodec = Codec | LayoutCodec

