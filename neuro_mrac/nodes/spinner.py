"""The spin loop of the node processes: one lean rcl wait set over one node or several.

rclpy's executor rebuilds its wait set and wraps every callback in a task on each
spin (~250 us CPU per message here); taking raw messages straight off the
subscription handles costs about half that, which with ~8 processes on 2 cores
is what bounds the sample rate. A node hands the spinner a :class:`SpinTarget`:
the subscriptions it waits on for its next wake-up, what it does when woken, its
periodic work (a :class:`Schedule`) and the least time between two of its
wake-ups. :class:`WaitSetSpinner` spins one target (a node process) or several
(``nodes.container``: nodes composed in one process, one thread, one wait set,
each still waking only for its own inputs); the parameter services of every node
are served by one ``SingleThreadedExecutor`` a few times a second
(:data:`SERVICE_POLL_S`). ``NEURO_MRAC_SPIN=executor`` makes :func:`spin_with`
run the owner's stock-executor loop for everything instead.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["MAX_WAIT_S", "READY_POLL_S", "SERVICE_POLL_S", "Periodic", "Schedule",
           "SpinTarget", "WaitSetSpinner", "spin_with"]

MAX_WAIT_S = 0.05      # bound on a blocking wait, so a signal is seen within this time
READY_POLL_S = 0.1     # how often a node checks its links until it reports ready
SERVICE_POLL_S = 0.2   # how often pending parameter requests are looked for


@dataclass
class Periodic:
    """One periodic call: due next at ``next_t`` (monotonic), then every ``period`` s."""

    next_t: float
    period: float
    fn: Callable[[], None]


class Schedule:
    """Periodic calls on an absolute schedule (no drift), run between waits."""

    def __init__(self) -> None:
        self.entries: list[Periodic] = []

    def every(self, period: float, fn: Callable[[], None], start: float | None = None
              ) -> Periodic:
        """Call ``fn`` every ``period`` s from ``start`` (default: one period from now)."""
        entry = Periodic(time.monotonic() + period if start is None else start, period, fn)
        self.entries.append(entry)
        return entry

    def cancel(self, entry: Periodic) -> None:
        """Stop calling ``entry`` (also from within a call)."""
        self.entries.remove(entry)

    def run_due(self, max_wait_s: float = MAX_WAIT_S) -> float:
        """Run the calls that are due; return seconds to the next one (at most ``max_wait_s``)."""
        now = time.monotonic()
        nxt = now + max_wait_s
        for entry in self.entries:
            if entry.next_t <= now:
                entry.fn()
                period = entry.period
                entry.next_t += period
                if entry.next_t <= now:  # fell behind: skip the missed calls, keep the phase
                    entry.next_t += math.ceil((now - entry.next_t) / period) * period
            nxt = min(nxt, entry.next_t)
        return nxt - time.monotonic()


def _never() -> float:
    return 0.0


@dataclass
class SpinTarget:
    """What one node hands the spinner.

    ``waiting()`` names the subscription handles the node's next wake-up waits for;
    ``on_wake(ready)`` gets the pointers of those that are ready (the node takes its
    messages); ``wake_period()`` > 0 is the least time between two of its wake-ups
    (messages queue in the subscriptions' histories meanwhile and are taken in one
    batch: one wake-up per batch instead of one per message is most of the CPU saved);
    ``running()`` False takes the node out of the loop. ``cpu_s`` is the CPU time of
    this thread spent in the node's own work (its wake-ups and periodic calls).
    """

    name: str
    node: Any
    schedule: Schedule
    running: Callable[[], bool]
    waiting: Callable[[], Iterable[Any]]
    on_wake: Callable[[Sequence[int]], None]
    wake_period: Callable[[], float] = _never
    max_wait_s: float = MAX_WAIT_S
    # > 0 (several targets): served only when no other target's periodic call (the
    # realtime plant's sampling tick) is due within this many seconds, so work that no
    # sample waits for (the recorder's drain and flush) runs in the slack of a period
    defer_s: float = 0.0
    cpu_s: float = 0.0
    resume_at: float = 0.0                  # monotonic: no wake-up before this
    handles: dict[int, Any] = field(default_factory=dict)   # pointer -> handle, this round


class WaitSetSpinner:
    """One rcl wait set for the subscriptions of one node or several, services beside it.

    Each round runs what the targets' schedules have due, waits (until the next call
    is due, at most ``max_wait_s``) on the handles each target's ``waiting()`` names,
    and calls ``on_wake`` of every target with a ready handle. One target (a node
    process) is also woken by a timeout (with an empty list) and sleeps out its
    ``wake_period`` after each wake-up; several targets share the thread, so a target
    with a wake period is left out of the waits until its period has passed instead.
    """

    def __init__(self, targets: Sequence[SpinTarget], executor: Any,
                 capacity: int | None = None, measure_cpu: bool = False) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.targets = list(targets)
        self.ctx = self.targets[0].node.context
        self.measure_cpu = measure_cpu
        if capacity is None:
            capacity = sum(1 for t in self.targets for _ in t.node.subscriptions)
        self._ws = _rclpy.WaitSet(max(1, capacity), 0, 0, 0, 0, 0, self.ctx.handle)
        # The parameter services are served by the executor a few times a second
        # instead of sitting in every wait: each entity in a wait set costs on every
        # wait. A zero-timeout wait on the services alone tells whether a request is
        # pending; the executor's own spin_once (it waits on every entity and may take
        # a data message the slow way) runs only then.
        self._services = [srv.handle for t in self.targets for srv in t.node.services]
        self._svc_ws = _rclpy.WaitSet(0, 0, 0, 0, len(self._services), 0, self.ctx.handle)
        self._executor = executor
        self.schedule = Schedule()
        self.schedule.every(SERVICE_POLL_S, self._serve)

    def _serve(self) -> None:
        svc_ws = self._svc_ws
        for _ in range(len(self._services)):
            svc_ws.clear_entities()
            for h in self._services:
                svc_ws.add_service(h)
            svc_ws.wait(0)
            if not svc_ws.get_ready_entities("service"):
                return
            self._executor.spin_once(timeout_sec=0.0)

    def spin(self, until: Callable[[], bool] | None = None) -> None:
        """Spin until every target stopped running (or ``until()``), or the context ends."""
        if len(self.targets) == 1 and until is None:
            self._spin_one(self.targets[0])
        else:
            self._spin_many(until or (lambda: False))

    def _spin_one(self, t: SpinTarget) -> None:
        ws, ctx, schedule = self._ws, self.ctx, self.schedule
        while t.running() and ctx.ok():
            timeout = min(schedule.run_due(t.max_wait_s), t.schedule.run_due(t.max_wait_s))
            if not t.running():
                break
            ws.clear_entities()
            for h in t.waiting():
                ws.add_subscription(h)
            ws.wait(max(0, int(timeout * 1e9)))
            woke = time.monotonic()
            t.on_wake(ws.get_ready_entities("subscription"))
            period = t.wake_period()
            if period > 0.0:
                rest = min(woke + period, time.monotonic() + timeout) - time.monotonic()
                if rest > 0.0:
                    time.sleep(rest)

    def _spin_many(self, until: Callable[[], bool]) -> None:
        ws, ctx, schedule = self._ws, self.ctx, self.schedule
        clock = time.thread_time if self.measure_cpu else None
        targets = self.targets
        while ctx.ok() and not until():
            live = [t for t in targets if t.running()]
            if not live:
                return
            timeout = schedule.run_due(MAX_WAIT_S)
            due = MAX_WAIT_S    # to the next periodic call of a target that does not defer
            for t in sorted(live, key=lambda t: t.defer_s):   # those that defer last
                if t.defer_s and due < t.defer_s:
                    continue     # its periodic calls wait for the slack too
                c0 = clock() if clock else 0.0
                left = t.schedule.run_due(t.max_wait_s)
                if clock:
                    t.cpu_s += clock() - c0
                timeout = min(timeout, left)
                if not t.defer_s:
                    due = min(due, left)
            ws.clear_entities()
            now = time.monotonic()
            waited = []
            for t in live:
                if t.resume_at > now:
                    timeout = min(timeout, t.resume_at - now)
                    continue
                if due < t.defer_s:     # after that call, in the slack it leaves
                    continue
                handles = t.handles
                handles.clear()
                for h in t.waiting():
                    ws.add_subscription(h)
                    handles[h.pointer] = h
                waited.append(t)
            ws.wait(max(0, int(timeout * 1e9)))
            ready = ws.get_ready_entities("subscription")
            if not ready:
                continue
            woke = time.monotonic()
            for t in waited:
                handles = t.handles
                if not any(p in handles for p in ready) or not t.running():
                    continue
                c0 = clock() if clock else 0.0
                t.on_wake(ready)
                if clock:
                    t.cpu_s += clock() - c0
                period = t.wake_period()
                if period > 0.0:
                    t.resume_at = woke + period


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
