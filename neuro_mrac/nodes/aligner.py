"""Sample alignment: per-topic messages grouped into samples, and realtime resynchronisation.

A loop node declares its inputs (:class:`Input`: topic, lag, whether it is the
node's clock); :class:`Aligner` stores each message and hands back the samples
that became ready. In ``lockstep`` a sample runs only once every input it needs
is in and an input lost for good raises :class:`LostError`; in ``realtime`` the
node serves the newest sample it can and skips what it cannot (counted as
resynchronisations). No ROS here: the aligner is tested on its own.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from neuro_mrac.nodes.codec import AnyCodec
from neuro_mrac.topics import Topic

__all__ = ["MAX_GAPS_KEPT", "RESYNC_BACKLOG_S", "Aligner", "Input", "LostError",
           "StaleError"]


@dataclass(frozen=True)
class Input:
    """One aligned input: sample ``k`` uses this topic's message ``k - lag``.

    ``clock`` marks the input that paces the node in realtime mode (a newer
    sample on it resolves older incomplete ones). A lagged input is not needed
    for samples ``k < lag``.
    """

    topic: Topic
    codec: AnyCodec
    lag: int = 0
    clock: bool = False

    @property
    def name(self) -> str:
        return self.topic.name


class StaleError(Exception):
    """A message for a sample already handled (or not expected at all)."""

    def __init__(self, cause: str, detail: str) -> None:
        super().__init__(detail)
        self.cause = cause


class LostError(Exception):
    """Lockstep: an input the next samples need can never arrive (a later one came first)."""


# Realtime: a node this many seconds of samples behind the newest sample it could serve
# jumps to it instead of working through the backlog (catch-up costs CPU and every
# command it produces is already too late for the plant).
RESYNC_BACKLOG_S = 0.05
MAX_GAPS_KEPT = 100


@dataclass
class Aligner:
    """Groups per-topic messages into samples.

    ``add`` stores a message and returns the samples that became ready, in
    order, each as ``(k, {topic: payload or None}, gap)`` (None: an input the
    sample does not need, or in realtime one that did not come in time; ``gap``:
    samples skipped just before ``k``, 0 normally).

    Every topic has one publisher and reliable delivery keeps its order, so once
    message ``j`` of a topic is in, no message before ``j`` that is missing will
    come. Lockstep: a needed input lost that way raises :class:`LostError` (the
    run cannot be exact any more). Realtime (resynchronisation): a sample with an
    unlagged input lost that way is skipped; a node more than ``backlog`` samples
    behind the newest sample whose unlagged inputs are in jumps to it; either way
    the skipped samples are counted as one gap (``resyncs``, ``gaps``). A lagged
    input (J(k-1), ym(k)) is waited for only while its producer keeps up (it
    delivered the index before) and until a newer sample's clock message is in;
    the sample then runs without it.
    """

    inputs: Sequence[Input]
    realtime: bool = False
    window: int = 1000
    backlog: int = 50
    sample_time: float = 0.0   # realtime: > 0 lets the node tell how old a sample is
    next_k: int = 0
    buffers: dict[str, dict[int, np.ndarray]] = field(default_factory=dict)
    incomplete: int = 0  # realtime samples run with a missing lagged input
    first_incomplete: int | None = None   # the first of them
    resyncs: int = 0
    skipped: int = 0
    gaps: list[dict[str, Any]] = field(default_factory=list)
    last_progress: float = field(default_factory=time.monotonic)

    def __post_init__(self) -> None:
        self.by_name = {i.name: i for i in self.inputs}
        self.buffers = {i.name: {} for i in self.inputs}
        self.latest = {i.name: -1 for i in self.inputs}   # highest index accepted per topic
        self.clock = next((i for i in self.inputs if i.clock), None)
        self._unlagged = [i for i in self.inputs if i.lag == 0]
        self._lagged = [i for i in self.inputs if i.lag > 0]
        self._far: int | None = None   # realtime: last clock index seen beyond the window
        self._skipped_ranges: list[tuple[int, int]] = []
        self._gap = 0
        self._gap_from = 0
        # Realtime: the earliest (arrival - k Ts) of the clock input, i.e. when sample 0
        # was due plus the least latency seen; from it, the sample due now.
        self._t0 = math.inf

    def needed(self, k: int) -> list[Input]:
        """The inputs sample ``k`` waits for."""
        return [i for i in self.inputs if k - i.lag >= 0]

    def missing(self, k: int | None = None) -> list[str]:
        """Names (with the index awaited) of the inputs sample ``k`` still lacks."""
        k = self.next_k if k is None else k
        return [f"{i.name}[{k - i.lag}]" for i in self.needed(k)
                if (k - i.lag) not in self.buffers[i.name]]

    def missing_names(self) -> list[str]:
        """Topics the next sample still waits for (cheap: called before every wait).

        Realtime, when the next sample can never complete, every input: the
        next message of any of them may let the node move on.
        """
        k, bufs = self.next_k, self.buffers
        names = [i.name for i in self.inputs if k - i.lag >= 0 and (k - i.lag) not in bufs[i.name]]
        if self.realtime and names and self._gone(k):
            return [i.name for i in self.inputs]
        return names

    def partial(self) -> bool:
        """True when the next sample has begun (an unlagged input is in) but is incomplete.

        Lagged inputs left over after the last sample do not count: they are
        not a stall, just the end of the run.
        """
        k = self.next_k
        need = self.needed(k)
        have = [(k - i.lag) in self.buffers[i.name] for i in need]
        begun = any(h for i, h in zip(need, have, strict=True) if i.lag == 0)
        return begun and not all(have)

    def was_skipped(self, k: int) -> bool:
        """Whether sample ``k`` was skipped by a resynchronisation (recent gaps only)."""
        return any(a <= k < b for a, b in self._skipped_ranges)

    # ------------------------------------------------------------ storing
    def add(self, name: str, j: int, payload: np.ndarray, resolve: bool = True
            ) -> list[tuple[int, dict[str, np.ndarray | None], int]]:
        """Store message ``j`` of ``name``; return the samples now ready.

        ``resolve=False`` (realtime) only stores: :meth:`resolve` runs once after
        everything queued was taken, so the node serves the newest sample.
        """
        inp = self.by_name[name]
        k = j + inp.lag
        if k < self.next_k:
            if self.realtime and self.was_skipped(k):
                raise StaleError("resynced", f"sample index {j} belongs to a gap skipped by "
                                             "a resynchronisation")
            raise StaleError("stale", f"sample index {j} already handled "
                                 f"(next sample {self.next_k})")
        buf = self.buffers[name]
        if j in buf:
            raise StaleError("duplicate", f"second message for sample index {j}")
        if k > self.next_k + self.window:
            # Realtime: after a long stall every message is far ahead. Two consecutive
            # clock indices beyond the window are the stream itself, not a stray value.
            if not (self.realtime and inp.clock and self._far is not None
                    and j == self._far + 1):
                if self.realtime and inp.clock:
                    self._far = j
                raise StaleError("future", f"sample index {j} is more than {self.window} "
                                           f"ahead of sample {self.next_k}")
            self._skip_to(k)
        if not self.realtime and j > self.latest[name] + 1:
            first = max(self.latest[name] + 1, self.next_k - inp.lag, 0)
            if first < j:
                raise LostError(f"{name}[{first}] lost: {name}[{j}] arrived first "
                                f"(sample {first + inp.lag} can never run)")
        buf[j] = payload
        if j > self.latest[name]:
            self.latest[name] = j
        if self.realtime and inp.clock and self.sample_time > 0.0:
            self._t0 = min(self._t0, time.monotonic() - k * self.sample_time)
        if self.realtime and not resolve:
            return []
        return self.resolve()

    # ------------------------------------------------------------ resolving
    def _has(self, i: Input, k: int) -> bool:
        return (k - i.lag) in self.buffers[i.name] or k - i.lag < 0

    def _unlagged_in(self, k: int) -> bool:
        return all((k in self.buffers[i.name]) for i in self._unlagged)

    def _gone(self, k: int) -> bool:
        """An unlagged input of sample ``k`` is missing and can no longer come."""
        return any(k not in self.buffers[i.name] and self.latest[i.name] > k
                   for i in self._unlagged)

    def _awaited(self, k: int) -> bool:
        """A missing lagged input of ``k`` still worth waiting for (realtime)."""
        if self.clock is not None and self.latest[self.clock.name] + self.clock.lag > k:
            return False   # a newer sample is in: this one runs with what it has
        for i in self._lagged:
            j = k - i.lag
            if j >= 0 and j not in self.buffers[i.name] and self.latest[i.name] == j - 1:
                return True
        return False

    def _newest_runnable(self) -> int | None:
        """The newest sample from ``next_k`` on whose unlagged inputs are all in."""
        ref = self.clock or (self._unlagged[0] if self._unlagged else self.inputs[0])
        for j in sorted(self.buffers[ref.name], reverse=True):
            k = j + ref.lag
            if k >= self.next_k and self._unlagged_in(k):
                return k
        return None

    def _oldest_current(self) -> int:
        """Realtime: samples before this are too old to be worth serving (-1: no clock yet)."""
        if not math.isfinite(self._t0) or self.sample_time <= 0.0:
            return -1
        return int((time.monotonic() - self._t0) / self.sample_time) - self.backlog

    def _skip_to(self, k: int) -> None:
        """Resynchronise: samples next_k .. k-1 are skipped (one gap with any pending one)."""
        gap = k - self.next_k
        if gap <= 0:
            return
        if not self._gap:
            self._gap_from = self.next_k
        self._skipped_ranges = (self._skipped_ranges + [(self.next_k, k)])[-8:]
        for i in self.inputs:
            buf = self.buffers[i.name]
            for old in [x for x in buf if x < k - i.lag]:
                del buf[old]
        self.next_k = k
        self._gap += gap

    def _close_gap(self, k: int) -> int:
        """Sample ``k`` runs: the pending gap before it (if any) is counted; its size."""
        gap = self._gap
        if gap:
            self.resyncs += 1
            self.skipped += gap
            if len(self.gaps) < MAX_GAPS_KEPT:
                self.gaps.append({"from": self._gap_from, "to": k, "skipped": gap,
                                  "t": time.monotonic()})
            self._gap = 0
        return gap

    def resolve(self) -> list[tuple[int, dict[str, np.ndarray | None], int]]:
        """The samples that can run now, in order (see the class docstring)."""
        fired: list[tuple[int, dict[str, np.ndarray | None], int]] = []
        if self.realtime:
            oldest = self._oldest_current()
            while True:
                k = self.next_k
                if self._unlagged_in(k):
                    newest = self._newest_runnable()
                    if newest is not None and newest - k > self.backlog:
                        self._skip_to(newest)
                        continue
                    if k < oldest:
                        # what a repaired link delivers after a stall is long past: skip it,
                        # to the newest sample if that one is current, else past it all
                        newest = k if newest is None else newest
                        self._skip_to(newest if newest >= oldest else newest + 1)
                        continue
                    if self._awaited(k):
                        break
                    if not all(self._has(i, k) for i in self._lagged):
                        self.incomplete += 1
                        if self.first_incomplete is None:
                            self.first_incomplete = k
                elif self._gone(k):
                    newest = self._newest_runnable()
                    if newest is None:
                        break
                    self._skip_to(newest)
                    continue
                else:
                    break
                fired.append((k, self._take(k), self._close_gap(k)))
                self.next_k += 1
        else:
            while all((self.next_k - i.lag) in self.buffers[i.name]
                      for i in self.needed(self.next_k)):
                fired.append((self.next_k, self._take(self.next_k), 0))
                self.next_k += 1
        if fired:
            self.last_progress = time.monotonic()
        return fired

    def _take(self, k: int) -> dict[str, np.ndarray | None]:
        out: dict[str, np.ndarray | None] = {}
        for i in self.inputs:
            j = k - i.lag
            out[i.name] = self.buffers[i.name].pop(j, None) if j >= 0 else None
            # anything older can never be used now
            buf = self.buffers[i.name]
            if buf and min(buf) < j:
                for old in [x for x in buf if x < j]:
                    del buf[old]
        return out

    def resync_stats(self) -> dict[str, Any]:
        """Resynchronisations: how many, samples skipped, the first gaps (monotonic t)."""
        return {"count": self.resyncs, "skipped": self.skipped, "gaps": self.gaps}

