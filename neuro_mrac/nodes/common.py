"""Shared plumbing of the loop nodes: QoS, raw codecs, sample alignment, handshake, main.

No learning math lives here. A node subclasses :class:`LoopNode`, declares its
inputs (topic, lag) and outputs, and implements :meth:`LoopNode.on_sample`,
called once per sample ``k`` with the payloads of every input that sample
needs. The base class

* subscribes raw and decodes through a :class:`~neuro_mrac.wire.Codec`; a message
  that fails validation is dropped, counted per (topic, cause) and logged once
  per cause;
* aligns inputs per sample (:class:`Aligner`): in ``lockstep`` a sample runs
  only when all its inputs arrived, a wait longer than ``stall_timeout`` is
  logged with the names of the missing inputs, and an input lost for good
  fails the node at once; in ``realtime`` the node serves the newest sample it
  can and resynchronises after a gap (skipped samples counted as ``resynced``;
  :meth:`LoopNode.on_resync` lets a node drop the state that spans the gap);
* reports readiness on ``graph/ready`` (JSON, transient_local) once every
  subscription matched a publisher and every publisher matched the subscribers
  the topic contract names, with the match counts so a supervisor can confirm
  each link from both ends;
* spins a lean wait-set loop: rclpy's executor rebuilds its wait set and wraps
  every callback in a task on each spin (~250 us CPU per message here); taking
  raw messages straight off the subscription handles costs about half that,
  which with ~8 processes on 2 cores is what bounds the sample rate. Services
  (parameters) and anything else fall back to the stock
  ``SingleThreadedExecutor``; ``NEURO_MRAC_SPIN=executor`` uses it for all;
* on exit prints one line ``NEURO_MRAC_STATS {json}`` with its counters.
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.errors import UsageError
from neuro_mrac.topics import Topic
from neuro_mrac.wire import Codec, DropCounter, WireError, parse

STATS_PREFIX = "NEURO_MRAC_STATS "
GRAPH_START = topics.GRAPH_START
MODES = ("lockstep", "realtime")
# Parameters of the node plumbing itself (not of the experiment), on every node.
PLUMBING_PARAMS: dict[str, tuple[Any, str]] = {
    "stall_timeout": (2.0, "seconds a lockstep sample may wait for its inputs before the "
                           "missing ones are logged"),
}
_MAX_WAIT_S = 0.05  # bound on a blocking wait, so a signal is seen within this time
_READY_POLL_S = 0.1
# Once ready and running, links are re-checked this seldom: a report costs graph
# queries and a JSON dump, ~5 % of a loop node's CPU at 10 Hz.
_READY_POLL_RUNNING_S = 2.0
PUB_DEPTH = topics.WRITER_DEPTH
ACK_WAIT_S = 0.5
_SERVICE_POLL_S = 0.2


def _start_error(data: dict[str, Any]) -> str | None:
    return None if data.get("start") is True else f"{sorted(data)} has no \"start\": true"


# What a supervisory message must say to be acted on (the JSON object is checked first).
CONTROL_CHECKS: dict[str, Callable[[dict[str, Any]], str | None]] = {GRAPH_START: _start_error}


# --------------------------------------------------------------------------- QoS

def qos_profile(spec: dict[str, Any]):  # -> rclpy.qos.QoSProfile (rclpy imported lazily)
    """Build a QoSProfile from one of the ``topics`` QoS dicts."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(
        reliability={"reliable": ReliabilityPolicy.RELIABLE,
                     "best_effort": ReliabilityPolicy.BEST_EFFORT}[spec["reliability"]],
        durability={"volatile": DurabilityPolicy.VOLATILE,
                    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[spec["durability"]],
        history={"keep_last": HistoryPolicy.KEEP_LAST,
                 "keep_all": HistoryPolicy.KEEP_ALL}[spec["history"]],
        depth=int(spec["depth"]),
    )


def samples_of(params: dict[str, Any]) -> int:
    """Samples in a run, y(0) .. y(N-1): the in-process loop's count."""
    return max(1, int(round(float(params["duration"]) / float(params["sample_time"]))))


def expected_subscribers(topic: Topic, graph: Sequence[str] | None = None) -> int:
    """How many subscribers a publisher of ``topic`` waits for.

    Without ``graph`` (the node names started), the contract's subscribers
    except the optional recorder.
    """
    if graph is None:
        return sum(1 for s in topic.subscribers if s != "recorder")
    return sum(1 for s in topic.subscribers if s in graph)


def discovered_subscribers(node: Any, topic: str) -> tuple[int, set[str]]:
    """Subscriptions discovery shows on ``topic`` (relative to ``node``): count, node names.

    A publisher has reached every reader only when its matched count covers all of
    them: a count compared with the contract alone can be made up by a foreign
    subscriber (a probe, a capture, ``ros2 topic echo``) while a graph node is not
    matched yet from the publisher's side, and that node never gets what is sent now.
    """
    infos = node.get_subscriptions_info_by_topic(topic)
    return len(infos), {i.node_name for i in infos}


# --------------------------------------------------------------------------- codecs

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
        labels = tuple(d[0] for d in dims)
        if labels != ("k",) + self.fields:
            raise WireError("layout", f"fields {list(labels)}, expected {['k', *self.fields]}")
        shapes = []
        for label, size, stride in dims[1:]:
            if stride and size % stride == 0 and (label in self.matrices or stride < size):
                shapes.append((size // stride, stride))
            else:
                shapes.append((size,))
        # the length first: a layout that claims more than the message holds is never built
        if n_data != 1 + sum(size for _, size, _ in dims[1:]):
            raise WireError("length", f"{n_data} values, layout says "
                            f"{1 + sum(size for _, size, _ in dims[1:])}")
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


# --------------------------------------------------------------------------- alignment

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


# --------------------------------------------------------------------------- parameters

def _descriptor(name: str, param: Any):
    """ParameterDescriptor for a core.config ``Param`` (or a plumbing default)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    desc = ParameterDescriptor(name=name, dynamic_typing=True)
    default = getattr(param, "default", param)
    desc.description = str(getattr(param, "description", "") or "")
    choices = getattr(param, "choices", None)
    if choices:
        desc.additional_constraints = "one of: " + ", ".join(map(str, choices))
    lo, hi = getattr(param, "minimum", None), getattr(param, "maximum", None)
    if (lo is not None or hi is not None) and not isinstance(default, bool):
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(
                from_value=int(lo) if lo is not None else -(2 ** 63),
                to_value=int(hi) if hi is not None else 2 ** 63 - 1, step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo) if lo is not None else -math.inf,
                to_value=float(hi) if hi is not None else math.inf, step=0.0)]
    return desc


def _schema_for(name: str) -> dict[str, Any]:
    """Every parameter a node declares: its own, the shared ``/**`` ones, plumbing."""
    from neuro_mrac.core import config as core_config
    schema = core_config.SCHEMA
    out: dict[str, Any] = {}
    out.update(schema.get("/**", {}))
    out.update(schema.get(name, {}))
    return out


# --------------------------------------------------------------------------- the node

class LoopNode:
    """Base of the loop nodes: wiring, alignment, handshake, spin and stats.

    Subclasses set ``NAME`` (their SCHEMA section), call :meth:`add_input` /
    :meth:`add_output` in ``setup()`` and implement :meth:`on_sample`.
    """

    NAME = ""

    def __init__(self) -> None:
        import rclpy
        from rclpy.node import Node
        from std_msgs.msg import Float64MultiArray, String

        self._rclpy = rclpy
        self._msg_type = Float64MultiArray
        self._string = String
        self.node = Node(self.NAME, enable_rosout=False)
        self.log = self.node.get_logger()
        self.loop_qos = qos_profile(topics.LOOP_QOS)
        # A reliable keep-last writer forgets samples beyond its depth whether or not every
        # reader has them: a recorder that falls 100 samples behind in a burst would lose
        # data. Writers keep more; the readers' depth (matching needs no equality) stays.
        self.pub_qos = qos_profile(dict(topics.LOOP_QOS,
                                        depth=max(topics.LOOP_QOS["depth"], PUB_DEPTH)))
        self.ready_qos = qos_profile(topics.READY_QOS)
        self.drops = DropCounter()
        self.received: dict[str, int] = {}
        self.published: dict[str, int] = {}
        self.failure: str | None = None
        self.inputs: list[Input] = []
        self._subs: dict[str, Any] = {}
        self._pubs: dict[str, tuple[Any, AnyCodec | None]] = {}
        self._control_subs: list[tuple[Any, Callable[[Any], None], str]] = []
        self._periodic: list[list[Any]] = []  # [next_t, period, fn]
        self._stop = False
        # > 0: at most one wake-up per this many seconds; inputs queue meanwhile (for a
        # node with slack, e.g. the reference running ahead: fewer wake-ups, less CPU).
        self.wake_period = 0.0
        self._ready_sent: str | None = None
        self._stall_logged_k = -1
        self._batched = False   # realtime in the wait-set loop: resolve once per wake-up
        self.params = self._declare_parameters()
        self.stall_timeout = float(self.node.get_parameter("stall_timeout").value)
        self.mode = str(self.params.get("mode", "lockstep"))
        self.aligner: Aligner | None = None
        self._ready_pub = self.node.create_publisher(String, topics.GRAPH_READY, self.ready_qos)
        self.setup()
        if self.inputs:
            self.aligner = Aligner(self.inputs, realtime=self.mode == "realtime",
                                   backlog=self.resync_backlog(),
                                   sample_time=self.sample_time())
        self._ready_poll = self.every(_READY_POLL_S, self._poll_ready)
        self.every(0.5, self._check_stall)

    def sample_time(self) -> float:
        """Ts: this node's parameter, else the shared value handed to every node; 0: unknown."""
        if "sample_time" in self.params:
            return float(self.params["sample_time"])
        given = self.node._parameter_overrides.get("sample_time")
        value = getattr(given, "value", None)
        if isinstance(value, int | float) and not isinstance(value, bool) and value > 0:
            return float(value)
        return 0.0   # only the age test of realtime samples needs it; it is then off

    def resync_backlog(self) -> int:
        """Realtime: samples behind the newest servable one before this node jumps."""
        ts = self.sample_time()
        return max(2, int(round(RESYNC_BACKLOG_S / ts))) if ts > 0 else 50

    # ------------------------------------------------------------ parameters
    def _declare_parameters(self) -> dict[str, Any]:
        from rclpy.exceptions import InvalidParameterValueException

        from neuro_mrac.core import config as core_config
        node = self.node
        declared = _schema_for(self.NAME)
        for pname, param in declared.items():
            try:
                node.declare_parameter(pname, param.default, _descriptor(pname, param))
            except InvalidParameterValueException as exc:
                raise UsageError(f"{self.NAME}: '{pname}': {exc}") from None
        for pname, (default, doc) in PLUMBING_PARAMS.items():
            from rcl_interfaces.msg import ParameterDescriptor
            node.declare_parameter(pname, default,
                                   ParameterDescriptor(description=doc, dynamic_typing=True))
        known = set(declared) | set(PLUMBING_PARAMS) | {"use_sim_time",
                                                         "start_type_description_service"}
        # `/**` hands every shared key to every node; a node ignores those it does not use.
        known |= set(core_config.SHARED)
        unknown = sorted(set(node._parameter_overrides) - known)
        if unknown:
            raise UsageError(f"{self.NAME}: unknown parameter {unknown[0]!r}"
                             f"{core_config.did_you_mean(unknown[0], declared)}")
        values = {}
        for pname in declared:
            value = node.get_parameter(pname).value
            if value is not None and not isinstance(value, str | bool | int | float):
                value = list(value)  # array parameters come back as array.array
            values[pname] = value
        return core_config.resolve(self.NAME, values)

    # ------------------------------------------------------------ wiring
    def setup(self) -> None:
        """Create inputs and outputs (subclasses)."""

    def add_input(self, topic: Topic, codec: AnyCodec | None = None, lag: int = 0,
                  clock: bool = False, aligned: bool = True) -> None:
        """Subscribe raw to ``topic``; aligned inputs feed :meth:`on_sample`."""
        codec = codec or Codec.of(topic.fields)
        name = topic.name
        if aligned:
            self.inputs.append(Input(topic, codec, lag, clock))
        self.received[name] = 0
        self._codecs = getattr(self, "_codecs", {})
        self._codecs[name] = codec
        self._subs[name] = self.node.create_subscription(
            self._msg_type, name, lambda raw, n=name: self._on_raw(n, raw), self.loop_qos,
            raw=True)

    def add_output(self, topic: Topic, codec: AnyCodec | None = None) -> None:
        """Advertise ``topic`` (raw publishing through ``codec``)."""
        codec = codec or Codec.of(topic.fields)
        self.published[topic.name] = 0
        self._pubs[topic.name] = (
            self.node.create_publisher(self._msg_type, topic.name, self.pub_qos), codec)

    def add_control(self, name: str, callback: Callable[[dict[str, Any]], None]) -> Any:
        """Subscribe to a JSON String supervisory topic (transient_local)."""
        check = CONTROL_CHECKS.get(name)

        def on_msg(msg: Any) -> None:
            self.received[name] = self.received.get(name, 0) + 1
            try:
                data = json.loads(msg.data)
            except (ValueError, TypeError) as exc:
                self.drop(name, "malformed", f"not JSON: {exc}")
                return
            if not isinstance(data, dict):
                self.drop(name, "malformed", f"a JSON {type(data).__name__}, not an object")
                return
            problem = check(data) if check else None
            if problem is not None:
                self.drop(name, "value", problem)
                return
            callback(data)
        sub = self.node.create_subscription(self._string, name, on_msg, self.ready_qos)
        self._control_subs.append((sub, on_msg, name))
        return sub

    def every(self, period: float, fn: Callable[[], None], start: float | None = None
              ) -> list[Any]:
        """Call ``fn`` every ``period`` s on an absolute schedule (no drift)."""
        entry = [time.monotonic() + period if start is None else start, period, fn]
        self._periodic.append(entry)
        return entry

    def log_choices(self, k: int, choices: dict[str, str]) -> None:
        """One info line per choice the block made from its measurements, once each."""
        logged = getattr(self, "_logged_choices", 0)
        for option, why in list(choices.items())[logged:]:
            self.log.info(f"sample {k}: chose {option} {why}")
        self._logged_choices = len(choices)

    def publish(self, name: str, k: int, payload: Sequence[float] | np.ndarray) -> None:
        """Publish sample ``k`` of output ``name``."""
        pub, codec = self._pubs[name]
        pub.publish(codec.encode(k, payload))
        self.published[name] += 1

    def publish_json(self, publisher: Any, data: dict[str, Any]) -> None:
        """Publish one JSON object on a String publisher."""
        msg = self._string()
        msg.data = json.dumps(data)
        publisher.publish(msg)

    # ------------------------------------------------------------ receiving
    def _on_raw(self, name: str, raw: bytes) -> None:
        self.received[name] += 1
        try:
            k, payload = self._codecs[name].decode(raw)
        except WireError as exc:
            self.drop(name, exc.cause, exc.detail)
            return
        self.on_message(name, k, payload)

    def drop(self, name: str, cause: str, detail: str) -> None:
        """Count a dropped message; log the first of each (topic, cause)."""
        if self.drops.add(name, cause):
            self.log.warning(f"dropping {name} message: {cause}: {detail} "
                             "(further drops of this cause are only counted)")

    def on_message(self, name: str, k: int, payload: np.ndarray) -> None:
        """A valid message; by default fed to the aligner."""
        if self.aligner is None or name not in self.aligner.by_name:
            return
        try:
            # realtime in the wait-set loop: store now, serve once everything queued is in
            ready = self.aligner.add(name, k, payload, resolve=not self._batched)
        except StaleError as exc:
            self.drop(name, exc.cause, str(exc))
            return
        except LostError as exc:
            self.fail(f"lockstep input lost: {exc}")
            return
        codec = self._codecs[name]
        if isinstance(codec, LayoutCodec) and codec.codec is None:
            codec.accept()
        self._serve(ready)

    def _serve(self, ready: list[tuple[int, dict[str, np.ndarray | None], int]]) -> None:
        for kk, values, gap in ready:
            if gap:
                self.on_resync(kk, gap)
            self.on_sample(kk, values)
            if self._stop:
                return

    def resolve_pending(self) -> None:
        """Realtime: serve what the messages taken in this wake-up made ready."""
        if self.aligner is not None and self._batched and not self._stop:
            self._serve(self.aligner.resolve())

    def on_sample(self, k: int, inputs: dict[str, np.ndarray | None]) -> None:
        """Act on sample ``k`` (subclasses)."""
        raise NotImplementedError

    def on_resync(self, k: int, gap: int) -> None:
        """Realtime: samples ``k - gap .. k - 1`` were skipped; ``k`` is served next.

        Subclasses drop whatever state spans the gap (taps, pending predictions).
        """
        if self.aligner is not None and self.aligner.resyncs <= 3:
            self.log.warning(f"resynchronised: skipped samples {k - gap}..{k - 1} "
                             f"({gap}), serving sample {k}"
                             + (" (further resyncs are only counted)"
                                if self.aligner.resyncs == 3 else ""))

    def _check_stall(self) -> None:
        al = self.aligner
        if al is None or not al.partial():
            return
        waited = time.monotonic() - al.last_progress
        if waited >= self.stall_timeout and self._stall_logged_k != al.next_k:
            self._stall_logged_k = al.next_k
            self.log.error(f"stalled: sample {al.next_k} has waited {waited:.1f} s for "
                           f"{', '.join(al.missing())}")

    # ------------------------------------------------------------ readiness
    def expected_matches(self) -> dict[str, int]:
        """Minimum subscriber count per output before this node is ready."""
        return {name: expected_subscribers(topics.TOPICS_BY_NAME[name])
                for name in self._pubs if name in topics.TOPICS_BY_NAME}

    def match_counts(self) -> tuple[dict[str, int], dict[str, int]]:
        """(publisher name -> matched subscribers, subscription name -> matched publishers)."""
        pubs = {name: pub.get_subscription_count() for name, (pub, _) in self._pubs.items()}
        subs = {name: sub.get_publisher_count() for name, sub in self._subs.items()}
        return pubs, subs

    def is_ready(self, pubs: dict[str, int], subs: dict[str, int]) -> bool:
        """All links matched from this end."""
        want = self.expected_matches()
        return (all(n >= 1 for n in subs.values())
                and all(pubs[name] >= n for name, n in want.items()))

    def _poll_ready(self) -> None:
        pubs, subs = self.match_counts()
        ready = self.is_ready(pubs, subs)
        if ready and any(self.received.values()):
            self._ready_poll[1] = _READY_POLL_RUNNING_S
        report = {"node": self.NAME, "ready": ready, "pid": os.getpid(),
                  "pubs": pubs, "subs": subs}
        text = json.dumps(report, sort_keys=True)
        if text != self._ready_sent:
            self._ready_sent = text
            msg = self._string()
            msg.data = text
            self._ready_pub.publish(msg)

    # ------------------------------------------------------------ lifecycle
    def fail(self, reason: str) -> None:
        """Record a failure and stop spinning."""
        if self.failure is None:
            self.failure = reason
            self.log.error(reason)
        self._stop = True

    def flush(self, timeout_s: float) -> bool:
        """Wait (bounded) until every reader acknowledged what this node published.

        Stopping a writer drops what it still holds: a reader that lags (the
        recorder) would lose the end of the run.
        """
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout_s
        ok = True
        for pub, _ in self._pubs.values():
            left = deadline - time.monotonic()
            if left <= 0 or not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                ok = False
        return ok

    def request_stop(self) -> None:
        """Stop the spin loop (from a signal handler)."""
        self._stop = True

    def stats(self) -> dict[str, Any]:
        """The counters printed on exit."""
        out: dict[str, Any] = {
            "node": self.NAME, "received": dict(self.received),
            "published": dict(self.published), "dropped": self.drops.counts,
            "failure": self.failure,
        }
        if self.aligner is not None:
            out["next_sample"] = self.aligner.next_k
            if self.aligner.realtime:
                out["incomplete_samples"] = self.aligner.incomplete
                out["resynced"] = self.aligner.resync_stats()
        return out

    def _run_due(self) -> float:
        """Run the periodic calls that are due; return seconds to the next one."""
        now = time.monotonic()
        nxt = now + _MAX_WAIT_S
        for entry in self._periodic:
            if entry[0] <= now:
                entry[2]()
                period = entry[1]
                entry[0] += period
                if entry[0] <= now:  # fell behind: skip the missed calls, keep the phase
                    entry[0] += math.ceil((now - entry[0]) / period) * period
            nxt = min(nxt, entry[0])
        return nxt - time.monotonic()

    def spin(self) -> None:
        """Spin until stopped: the lean wait-set loop, or the stock executor."""
        spin_with(self.node, self._spin_waitset, self._spin_executor)

    def _spin_executor(self, executor: Any) -> None:
        while not self._stop and self._rclpy.ok():
            timeout = max(0.0, self._run_due())
            executor.spin_once(timeout_sec=min(timeout, _MAX_WAIT_S))

    def _spin_waitset(self, executor: Any) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        # Within one wake-up, take the clock input last: the messages that belong with a
        # sample are then in before the next sample's clock message resolves it.
        clocks = {i.name for i in self.inputs if i.clock}
        data = [(s.handle, self._on_raw, name) for name, s in
                sorted(self._subs.items(), key=lambda item: item[0] in clocks)]
        aligned = {i.name for i in self.inputs}
        always = {name for name in self._subs if name not in aligned}
        if self.mode == "realtime":
            always |= clocks   # a newer sample must wake the node even while it waits
        control = [(s.handle, cb, name) for s, cb, name in self._control_subs]
        ctx = self.node.context
        ws = _rclpy.WaitSet(len(data) + len(control), 0, 0, 0, 0, 0, ctx.handle)
        msg_type, string = self._msg_type, self._string
        # The parameter services are served by the executor a few times a second
        # instead of sitting in every wait: each entity in a wait set costs on every wait.
        # A zero-timeout wait on the services alone tells whether a request is pending;
        # the executor's own spin_once (it waits on every entity and may take a data
        # message the slow way) runs only then.
        services = [srv.handle for srv in self.node.services]
        svc_ws = _rclpy.WaitSet(0, 0, 0, 0, len(services), 0, ctx.handle)

        def serve() -> None:
            for _ in range(len(services)):
                svc_ws.clear_entities()
                for h in services:
                    svc_ws.add_service(h)
                svc_ws.wait(0)
                if not svc_ws.get_ready_entities("service"):
                    return
                executor.spin_once(timeout_sec=0.0)

        self.every(_SERVICE_POLL_S, serve)
        al = self.aligner
        self._batched = self.mode == "realtime"
        while not self._stop and ctx.ok():
            timeout = self._run_due()
            if self._stop:
                break
            # Wait only on what blocks the next sample; inputs that arrive early stay
            # queued in the middleware and are taken at the next wake-up. One wake-up
            # per sample instead of one per message: wake-ups are what costs CPU here.
            if al is not None:
                waiting = set(al.missing_names())
                waiting = (waiting or aligned) | always
            else:
                waiting = aligned | always
            ws.clear_entities()
            for h, _, name in data:
                if name in waiting:
                    ws.add_subscription(h)
            for h, _, _ in control:
                ws.add_subscription(h)
            ws.wait(max(0, int(timeout * 1e9)))
            woke = time.monotonic()
            ready = ws.get_ready_entities("subscription")
            if ready:
                for h, handler, name in data:
                    # every input, not only the ready ones: early arrivals are taken now
                    while not self._stop:
                        got = h.take_message(msg_type, True)
                        if got is None:
                            break
                        handler(name, got[0])
                self.resolve_pending()
                for h, cb, name in control:
                    if h.pointer in ready:
                        try:
                            got = h.take_message(string, False)
                        except Exception as exc:  # noqa: BLE001 - bytes that are no String
                            self.drop(name, "malformed", f"not a String: {exc}")
                            continue
                        if got is not None:
                            cb(got[0])
            if self.wake_period > 0.0 and not self._stop:
                rest = min(woke + self.wake_period, time.monotonic() + timeout) - time.monotonic()
                if rest > 0.0:
                    time.sleep(rest)


def spin_with(node: Any, spin_waitset: Callable[[Any], None],
              spin_executor: Callable[[Any], None]) -> None:
    """Run a node's spin loop beside a ``SingleThreadedExecutor`` that serves its services.

    ``NEURO_MRAC_SPIN=executor`` chooses the stock-executor loop for everything.
    """
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if os.environ.get("NEURO_MRAC_SPIN", "") == "executor":
            spin_executor(executor)
        else:
            spin_waitset(executor)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0.1)


# Writers announce what they hold every 0.1 s instead of Fast DDS's 3 s. A reader that
# fell behind (its process stopped, its shared-memory queue overflowed) gets nothing
# newer until the samples it missed are repaired or declared gone, and that starts only
# at the writer's next heartbeat: with 3 s a stalled node stayed deaf for up to 3 s
# after it continued.
HEARTBEAT_PERIOD_NS = 100_000_000
FASTDDS_PROFILE = f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="neuro_mrac_writer" is_default_profile="true">
      <times>
        <heartbeat_period><sec>0</sec><nanosec>{HEARTBEAT_PERIOD_NS}</nanosec></heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
"""
PROFILE_VARS = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


def use_middleware_profile(env: Any = None) -> None:
    """Point Fast DDS at :data:`FASTDDS_PROFILE` in ``env`` (default ``os.environ``).

    A profiles file the user chose is left alone. Call before the middleware starts.
    """
    import tempfile
    env = os.environ if env is None else env
    if any(env.get(v) for v in PROFILE_VARS):
        return
    path = os.path.join(tempfile.gettempdir(), f"neuro_mrac-fastdds-{os.getuid()}.xml")
    try:
        with open(path) as f:
            current = f.read()
    except OSError:
        current = None
    if current != FASTDDS_PROFILE:
        tmp = f"{path}.{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(FASTDDS_PROFILE)
        os.replace(tmp, path)
    env[PROFILE_VARS[0]] = path


def install_stop_handlers(node_ref: list[LoopNode | None]) -> None:
    """SIGINT/SIGTERM stop the spin loop (no traceback, stats still printed)."""
    def handler(signum: int, frame: Any) -> None:
        node = node_ref[0]
        if node is not None:
            node.request_stop()
        else:
            raise KeyboardInterrupt
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def run_node(cls: type[LoopNode], args: list[str] | None = None) -> int:
    """Init rclpy, build ``cls``, spin, print stats; return the exit code."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    ref: list[LoopNode | None] = [None]
    install_stop_handlers(ref)
    node: LoopNode | None = None
    code = 0
    try:
        use_middleware_profile()
        rclpy.init(args=args if args is not None else sys.argv,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = cls()
        except UsageError as exc:
            print(f"{cls.NAME}: error: {exc}", file=sys.stderr, flush=True)
            return 2
        ref[0] = node
        # Everything built so far (rclpy, numpy, the blocks) lives for the whole run:
        # out of the collector's sight, a full collection no longer walks it (a pause of
        # several ms, a missed deadline at Ts = 4 ms).
        gc.collect()
        gc.freeze()
        node.spin()
        code = 1 if node.failure else 0
    except KeyboardInterrupt:
        code = 0
    except Exception as exc:  # a crash still reports its counters
        if node is None:
            raise
        node.failure = f"{type(exc).__name__}: {exc}"
        import traceback
        traceback.print_exc()
        code = 1
    finally:
        if node is not None:
            node.flush(ACK_WAIT_S)
            print(STATS_PREFIX + json.dumps(node.stats(), sort_keys=True), flush=True)
            try:
                node.node.destroy_node()
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        rclpy.try_shutdown()
    return code


def main_for(cls: type[LoopNode], args: list[str] | None = None) -> None:
    """``main`` of a node module: run it and exit with its code."""
    sys.exit(run_node(cls, args))
