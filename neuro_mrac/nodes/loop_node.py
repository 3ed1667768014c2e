"""The base of the loop nodes: wiring, sample alignment, readiness handshake, spin, stats.

No learning math lives here. A node subclasses :class:`LoopNode`, declares its
inputs (topic, lag) and outputs, and implements :meth:`LoopNode.on_sample`,
called once per sample ``k`` with the payloads of every input that sample
needs. The base class

* declares the node's parameters from SCHEMA (:mod:`neuro_mrac.nodes.parameters`),
  checks them against its sizes, refuses ``ros2 param set`` of a read-only one and
  applies a dynamic one from its next sample (:mod:`neuro_mrac.nodes.tuning`), recording
  the change on ``graph/status``;
* subscribes raw and decodes through a :class:`~neuro_mrac.wire.Codec`, each
  field at its size for the plant's n outputs and r inputs (the plumbing parameters
  ``n_outputs``, ``n_inputs``; :meth:`LoopNode.fields` hands the fields to the core
  blocks as lists of floats); a message that fails validation
  is dropped, counted per (topic, cause) and logged once per cause;
* aligns inputs per sample (:class:`~neuro_mrac.nodes.aligner.Aligner`): in
  ``lockstep`` a sample runs only when all its inputs arrived, a wait longer than
  ``stall_timeout`` is logged with the names of the missing inputs, and an input
  lost for good fails the node at once; in ``realtime`` the node serves the
  newest sample it can and resynchronises after a gap (skipped samples counted as
  ``resynced``; :meth:`LoopNode.on_resync` lets a node drop the state that spans
  the gap);
* reports readiness on ``graph/ready`` (:mod:`neuro_mrac.nodes.readiness`);
* spins the lean wait-set loop of :mod:`neuro_mrac.nodes.spinner`, waking only
  for the inputs the next sample waits for;
* logs through rclpy's logger to stderr and /rosout, rate-limited
  (:mod:`neuro_mrac.nodes.rosout`), and reports on /diagnostics about once a second
  (:mod:`neuro_mrac.nodes.diagnostics`);
* on exit prints one line ``NEURO_MRAC_STATS {json}`` with its counters
  (:mod:`neuro_mrac.nodes.process` runs it).
"""

from __future__ import annotations

import gc
import json
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.nodes.aligner import RESYNC_BACKLOG_S, Aligner, Input, LostError, StaleError
from neuro_mrac.nodes.codec import AnyCodec, LayoutCodec
from neuro_mrac.nodes.parameters import (
    declare_parameters,
    given_value,
    node_class,
    node_sizes,
    node_speedup,
)
from neuro_mrac.nodes.priming import prime_numpy
from neuro_mrac.nodes.process import destroyed_on_error, print_stats
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.nodes.readiness import Readiness
from neuro_mrac.nodes.rosout import RateLimitedLogger
from neuro_mrac.nodes.spinner import (
    MAX_WAIT_S,
    READY_POLL_S,
    Periodic,
    Schedule,
    SpinTarget,
    WaitSetSpinner,
    spin_with,
)
from neuro_mrac.nodes.tuning import Tuning
from neuro_mrac.topics import Topic
from neuro_mrac.wire import DropCounter, WireError, topic_codec

__all__ = ["ACK_WAIT_S", "CONTROL_CHECKS", "LoopNode"]

ACK_WAIT_S = 0.5   # at exit, how long to wait for the readers to acknowledge everything


def _start_error(data: dict[str, Any]) -> str | None:
    return None if data.get("start") is True else f"{sorted(data)} has no \"start\": true"


# What a supervisory message must say to be acted on (the JSON object is checked first).
CONTROL_CHECKS: dict[str, Callable[[dict[str, Any]], str | None]] = {
    topics.GRAPH_START: _start_error}



class LoopNode(Tuning, Readiness):
    """Base of the loop nodes: wiring, alignment, handshake, spin and stats.

    Subclasses set ``NAME`` (their SCHEMA section), call :meth:`add_input` /
    :meth:`add_output` in ``setup()`` and implement :meth:`on_sample`.
    """

    NAME = ""

    def __init__(self) -> None:
        import rclpy
        from std_msgs.msg import Float64MultiArray, String

        self._rclpy = rclpy
        self._msg_type = Float64MultiArray
        self._string = String
        self.loop_qos = qos_profile(topics.LOOP_QOS)
        # A reliable keep-last writer forgets samples beyond its depth whether or not every
        # reader has them: a recorder that falls 100 samples behind in a burst would lose
        # data. Writers keep more; the readers' depth (matching needs no equality) stays.
        self.pub_qos = qos_profile(dict(topics.LOOP_QOS,
                                        depth=max(topics.LOOP_QOS["depth"],
                                                  topics.WRITER_DEPTH)))
        self.ready_qos = qos_profile(topics.READY_QOS)
        self.drops = DropCounter()
        self.received: dict[str, int] = {}
        self.published: dict[str, int] = {}
        self.failure: str | None = None
        self.inputs: list[Input] = []
        self._codecs: dict[str, AnyCodec] = {}
        self._subs: dict[str, Any] = {}
        self._pubs: dict[str, tuple[Any, AnyCodec | None]] = {}
        self._control_subs: list[tuple[Any, Callable[[Any], None], str]] = []
        # per input: a check of each message's sender (its MessageInfo); False drops it
        self.sender_checks: dict[str, Callable[[dict[str, Any]], bool]] = {}
        self.schedule = Schedule()
        self._stop = False
        # > 0: at most one wake-up per this many seconds; inputs queue meanwhile (for a
        # node with slack, e.g. the reference running ahead: fewer wake-ups, less CPU).
        self.wake_period = 0.0
        self._ready_sent: str | None = None
        self._stall_logged_k = -1
        self._logged_choices = 0
        self._batched = False   # realtime in the wait-set loop: resolve once per wake-up
        self.node = node_class(self.node_base())(self.NAME, enable_rosout=True)
        with destroyed_on_error(self.node):
            self.log = RateLimitedLogger(self.node.get_logger())
            self.params = declare_parameters(self.node, self.NAME)
            self.stall_timeout = float(self.node.get_parameter("stall_timeout").value)
            # n outputs and r inputs: every topic's fields at their sizes (wire.topic_codec)
            self.n_outputs, self.n_inputs = node_sizes(self.node, self.NAME)
            self.siso = self.n_outputs == 1 and self.n_inputs == 1
            self.mode = str(self.params.get("mode", "lockstep"))
            # realtime against a simulated plant N times faster than its sample time
            self.speedup = node_speedup(self.node, self.NAME, self.mode)
            # the sizes the node was started with fit its parameters (one line)
            self.start_tuning()
            self.aligner: Aligner | None = None
            self._ready_pub = self.node.create_publisher(String, topics.GRAPH_READY,
                                                         self.ready_qos)
            # progress (the plant), parameter changes and other events (every node)
            self.status_pub = self.node.create_publisher(String, topics.GRAPH_STATUS,
                                                         self.ready_qos)
            self.setup()
            if self.inputs:
                self.aligner = Aligner(self.inputs, realtime=self.mode == "realtime",
                                       backlog=self.resync_backlog(),
                                       sample_time=self.wall_period())
            self._ready_poll = self.every(READY_POLL_S, self._poll_ready)
            self.every(0.5, self._check_stall)
            self.start_diagnostics(self.every)

    def node_base(self) -> type:
        """The rclpy node class this node is (plant_hw: a lifecycle node)."""
        from rclpy.node import Node
        return Node

    def sample_time(self) -> float:
        """Ts: this node's parameter, else the shared value handed to every node; 0: unknown."""
        if "sample_time" in self.params:
            return float(self.params["sample_time"])
        value = given_value(self.node, "sample_time")
        if isinstance(value, int | float) and not isinstance(value, bool) and value > 0:
            return float(value)
        return 0.0   # only the age test of realtime samples needs it; it is then off

    def wall_period(self) -> float:
        """Realtime: the wall time of one sample, Ts / speedup (0: Ts unknown)."""
        return self.sample_time() / self.speedup

    def resync_backlog(self) -> int:
        """Realtime: samples behind the newest servable one before this node jumps."""
        period = self.wall_period()
        return max(2, int(round(RESYNC_BACKLOG_S / period))) if period > 0 else 50

    # ------------------------------------------------------------ wiring
    def setup(self) -> None:
        """Create inputs and outputs (subclasses)."""

    def add_input(self, topic: Topic, codec: AnyCodec | None = None, lag: int = 0,
                  clock: bool = False, aligned: bool = True) -> None:
        """Subscribe raw to ``topic``; aligned inputs feed :meth:`on_sample`."""
        codec = codec or topic_codec(topic, self.n_outputs, self.n_inputs)
        name = topic.name
        if aligned:
            self.inputs.append(Input(topic, codec, lag, clock))
        self.received[name] = 0
        self._codecs[name] = codec
        self._subs[name] = self.node.create_subscription(
            self._msg_type, name, lambda raw, info, n=name: self._on_checked(n, raw, info),
            self.loop_qos, raw=True)

    def add_output(self, topic: Topic, codec: AnyCodec | None = None) -> None:
        """Advertise ``topic`` (raw publishing through ``codec``)."""
        codec = codec or topic_codec(topic, self.n_outputs, self.n_inputs)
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
              ) -> Periodic:
        """Call ``fn`` every ``period`` s on an absolute schedule (no drift)."""
        return self.schedule.every(period, fn, start)

    def log_choices(self, k: int, choices: dict[str, str]) -> None:
        """One info line per choice the block made from its measurements, once each."""
        for option, why in list(choices.items())[self._logged_choices:]:
            self.log.info(f"sample {k}: chose {option} {why}")
        self._logged_choices = len(choices)

    def fields(self, topic: Topic, payload: np.ndarray) -> tuple[list[float], ...]:
        """``topic``'s fields in ``payload`` as the core blocks take them: lists of floats.

        Each field a list of its entries (a matrix row-major), the floats
        ``core.loop.run_loop`` hands the blocks.
        """
        return tuple(v.ravel().tolist() for v in self._codecs[topic.name].split(payload).values())

    def values(self, topic: Topic, payload: np.ndarray) -> tuple[Any, ...]:
        """``topic``'s fields in ``payload`` as the plant contract's signals (``plant.Signal``).

        n = r = 1: floats (the float plant protocol); otherwise each field an array of
        its shape (a copy: a view into the received bytes may be misaligned, and numpy
        then sums dot products in another order).
        """
        parts = self._codecs[topic.name].split(payload)
        if self.siso:
            return tuple(float(v.reshape(-1)[0]) for v in parts.values())
        return tuple(np.array(v, dtype=float) for v in parts.values())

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
    def _on_checked(self, name: str, raw: bytes, info: dict[str, Any]) -> None:
        """A message taken by the stock executor: its sender checked, then ``_on_raw``."""
        check = self.sender_checks.get(name)
        if check is None or check(info):
            self._on_raw(name, raw)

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
            if self.tunables.pending:
                self.retune(kk)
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
            "failure": self.failure, "parameters": self.parameter_events,
            "log_lines_held_back": self.log.suppressed,
        }
        if self.aligner is not None:
            out["next_sample"] = self.aligner.next_k
            if self.aligner.realtime:
                out["incomplete_samples"] = self.aligner.incomplete
                out["first_incomplete_sample"] = self.aligner.first_incomplete
                out["resynced"] = self.aligner.resync_stats()
        return out

    def finish(self) -> None:
        """After spinning: let the readers acknowledge (bounded), print the stats, destroy."""
        self.flush(ACK_WAIT_S)
        print_stats(self.stats())
        try:
            self.node.destroy_node()
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass

    # ------------------------------------------------------------ spinning
    def spin(self) -> None:
        """Spin until stopped: the lean wait-set loop, or the stock executor."""
        # Everything built so far (rclpy, numpy, the blocks) lives for the whole run:
        # out of the collector's sight, a full collection no longer walks it (a pause of
        # several ms, a missed deadline at Ts = 4 ms).
        prime_numpy()
        gc.collect()
        gc.freeze()
        self.prime_logging()
        try:
            spin_with(self.node, self._spin_waitset, self._spin_executor)
        finally:
            self.spin_ended()

    def spin_ended(self) -> None:
        """The spin loop ended, however it ended (subclasses: the plant's safe stop)."""

    def prime_logging(self) -> None:
        """Pay the first log line's cost now, before sample 0; nothing is logged.

        rclpy finds the caller of every log call with ``inspect``, whose first lookup
        maps the file of every loaded module (a realpath of each of ~400): the first
        line a process logs took 60-190 ms here. Paid mid-run, that stalled a realtime
        node: the identifier's and controller's warm-up choices (sample 99), the first
        resynchronisation or dropped-message warning, the plant's watchdog. A
        ``skip_first`` line runs the same lookup and prints nothing.
        """
        self.log.info("caller lookup primed", skip_first=True)

    def _spin_executor(self, executor: Any) -> None:
        while not self._stop and self._rclpy.ok():
            timeout = max(0.0, self.schedule.run_due(MAX_WAIT_S))
            executor.spin_once(timeout_sec=min(timeout, MAX_WAIT_S))

    def _spin_waitset(self, executor: Any) -> None:
        WaitSetSpinner([self.spin_target()], executor).spin()

    def spin_target(self) -> SpinTarget:
        """The node's part of a wait-set loop: what it waits on, what it does when woken."""
        # Within one wake-up, take the clock input last: the messages that belong with a
        # sample are then in before the next sample's clock message resolves it.
        clocks = {i.name for i in self.inputs if i.clock}
        data = [(s.handle, name) for name, s in
                sorted(self._subs.items(), key=lambda item: item[0] in clocks)]
        checks = [(h, name, self.sender_checks.get(name)) for h, name in data]
        aligned = {i.name for i in self.inputs}
        always = {name for name in self._subs if name not in aligned}
        if self.mode == "realtime":
            always |= clocks   # a newer sample must wake the node even while it waits
        control = [(s.handle, cb, name) for s, cb, name in self._control_subs]
        control_handles = [h for h, _, _ in control]
        msg_type, string = self._msg_type, self._string
        al = self.aligner
        self._batched = self.mode == "realtime"

        def waiting() -> list[Any]:
            # Wait only on what blocks the next sample; inputs that arrive early stay
            # queued in the middleware and are taken at the next wake-up. One wake-up
            # per sample instead of one per message: wake-ups are what costs CPU here.
            if al is not None:
                names = set(al.missing_names())
                names = (names or aligned) | always
            else:
                names = aligned | always
            return [h for h, name in data if name in names] + control_handles

        def on_wake(ready: Sequence[int]) -> None:
            if not ready:
                return
            for h, name, check in checks:
                # every input, not only the ready ones: early arrivals are taken now
                while not self._stop:
                    got = h.take_message(msg_type, True)
                    if got is None:
                        break
                    if check is None or check(got[1]):
                        self._on_raw(name, got[0])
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

        return SpinTarget(self.NAME, self.node, self.schedule, running=lambda: not self._stop,
                          waiting=waiting, on_wake=on_wake,
                          wake_period=lambda: 0.0 if self._stop else self.wake_period)
