"""Where a run's trajectory comes from: the recorded bag, or the orchestrator's own capture.

Both give ``signals(n) -> {topic: (n, columns) array}``, row k = sample k, NaN where
nothing arrived, each field at its size for the plant's n outputs and r inputs (the
columns of ``topics.columns``); the summary scores them with ``core.loop.Trajectory``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from neuro_mrac import topics
from neuro_mrac.bag.reader import read_bag
from neuro_mrac.wire import WireError, topic_codec

__all__ = ["BagSource", "CAPTURE_TOPICS", "LiveCapture", "TrajectorySource"]

# Topics the orchestrator subscribes to itself when it captures the trajectory.
CAPTURE_TOPICS = tuple(t for t in topics.DATA_TOPICS if t is not topics.IDENTIFIER_WEIGHTS)


class TrajectorySource(Protocol):
    """Where the recorded signals come from: ``signals(n) -> {topic: (n, fields) array}``."""

    def signals(self, n: int) -> dict[str, np.ndarray]:
        """Row k = sample k of each loop topic (NaN where nothing arrived)."""
        ...


def _rows(n: int, width: int, k: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Rows by sample index; the first message of a k wins (a later one is a stray)."""
    out = np.full((n, width), np.nan)
    k = np.asarray(k, dtype=np.int64)
    values = np.asarray(values, dtype=float).reshape(len(k), width)
    # a rejected message (non-finite: no node accepted it) never stands for its sample
    ok = np.flatnonzero((k >= 0) & (k < n) & np.isfinite(values).all(axis=1))
    _, first = np.unique(k[ok], return_index=True)
    idx = ok[first]
    out[k[idx]] = values[idx]
    return out


class BagSource:
    """Signals from a recorded bag, through the bag layer's reader."""

    def __init__(self, bag_path: Path, sizes: tuple[int, int] = (1, 1)) -> None:
        self.bag_path = bag_path
        self.width = {t.name: topic_codec(t, *sizes).payload_size for t in CAPTURE_TOPICS}

    def signals(self, n: int) -> dict[str, np.ndarray]:
        """Read every loop topic of the bag into per-sample rows."""
        bag = read_bag(self.bag_path, [t.name for t in CAPTURE_TOPICS])
        out = {}
        for t in CAPTURE_TOPICS:
            width = self.width[t.name]
            data = bag.topic(t.name) if bag.has_topic(t.name) else None
            if data is None or not len(data):
                out[t.name] = np.full((n, width), np.nan)
                continue
            cols = np.column_stack([np.asarray(data.column(f), dtype=float).reshape(len(data), -1)
                                    for f in t.fields])
            if cols.shape[1] != width:
                raise ValueError(f"{t.name}: {cols.shape[1]} columns recorded, the plant's "
                                 f"sizes give {width}")
            out[t.name] = _rows(n, width, data.k, cols)
        return out


class LiveCapture:
    """Signals the orchestrator subscribed to itself, decoded into per-sample rows as they come.

    Memory stays one row per sample however long the run; the first message of
    a sample wins (a later one with the same k is a stray and is only counted).
    """

    def __init__(self, n: int, sizes: tuple[int, int] = (1, 1)) -> None:
        self.n = n
        self.codecs = {t.name: topic_codec(t, *sizes) for t in CAPTURE_TOPICS}
        self.rows = {t.name: np.full((n, self.codecs[t.name].payload_size), np.nan)
                     for t in CAPTURE_TOPICS}
        self.seen = {t.name: np.zeros(n, dtype=bool) for t in CAPTURE_TOPICS}
        self.received = {t.name: 0 for t in CAPTURE_TOPICS}
        self.invalid = {t.name: 0 for t in CAPTURE_TOPICS}

    def add(self, name: str, raw: bytes) -> None:
        """Decode one serialized message into its row."""
        self.received[name] += 1
        try:
            k, values = self.codecs[name].decode(raw)
        except WireError:
            self.invalid[name] += 1
            return
        if k < self.n and not self.seen[name][k]:
            self.seen[name][k] = True
            self.rows[name][k] = values

    def counts(self) -> dict[str, int]:
        """Distinct samples captured per topic."""
        return {k: int(v.sum()) for k, v in self.seen.items()}

    def signals(self, n: int) -> dict[str, np.ndarray]:
        """The captured rows, cut or padded to ``n`` samples."""
        out = {}
        for name, rows in self.rows.items():
            out[name] = rows[:n] if n <= self.n else np.vstack(
                [rows, np.full((n - self.n, rows.shape[1]), np.nan)])
        return out
