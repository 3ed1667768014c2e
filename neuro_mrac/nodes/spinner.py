"""The spin loop every node process runs: a lean rcl wait set, or the stock executor.

rclpy's executor rebuilds its wait set and wraps every callback in a task on each
spin (~250 us CPU per message here); taking raw messages straight off the
subscription handles costs about half that, which with ~8 processes on 2 cores
is what bounds the sample rate. :class:`WaitSetSpinner` waits on the
subscriptions its owner names for each wake-up and hands the ready ones back;
periodic work runs from a :class:`Schedule`; the parameter services are served
by a ``SingleThreadedExecutor`` a few times a second (:data:`SERVICE_POLL_S`).
``NEURO_MRAC_SPIN=executor`` makes :func:`spin_with` run the owner's
stock-executor loop for everything instead.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["MAX_WAIT_S", "READY_POLL_S", "SERVICE_POLL_S", "Periodic", "Schedule",
           "WaitSetSpinner", "spin_with"]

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


class WaitSetSpinner:
    """One rcl wait set for a node's subscriptions, its services polled beside it.

    ``capacity`` is the most subscriptions one wait holds. Each round of
    :meth:`spin` runs what ``schedule`` has due, waits (until the next call is due,
    at most ``max_wait_s``) on the subscription handles ``waiting()`` names, and
    calls ``on_wake`` with the handles' pointers that are ready (empty after a
    timeout); the owner takes the messages. ``wake_period()`` > 0 is the least time
    between two wake-ups: messages queue in the subscriptions' histories meanwhile
    and are taken in one batch (one wake-up per batch instead of one per message is
    most of the CPU saved).
    """

    def __init__(self, node: Any, executor: Any, schedule: Schedule, capacity: int) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.ctx = node.context
        self.schedule = schedule
        self._ws = _rclpy.WaitSet(capacity, 0, 0, 0, 0, 0, self.ctx.handle)
        # The parameter services are served by the executor a few times a second
        # instead of sitting in every wait: each entity in a wait set costs on every
        # wait. A zero-timeout wait on the services alone tells whether a request is
        # pending; the executor's own spin_once (it waits on every entity and may take
        # a data message the slow way) runs only then.
        self._services = [srv.handle for srv in node.services]
        self._svc_ws = _rclpy.WaitSet(0, 0, 0, 0, len(self._services), 0, self.ctx.handle)
        self._executor = executor
        schedule.every(SERVICE_POLL_S, self._serve)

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

    def spin(self, running: Callable[[], bool], waiting: Callable[[], Iterable[Any]],
             on_wake: Callable[[Sequence[int]], None],
             wake_period: Callable[[], float] = lambda: 0.0,
             max_wait_s: float = MAX_WAIT_S) -> None:
        """Wait and wake until ``running()`` is False or the context shuts down."""
        ws, ctx = self._ws, self.ctx
        while running() and ctx.ok():
            timeout = self.schedule.run_due(max_wait_s)
            if not running():
                break
            ws.clear_entities()
            for h in waiting():
                ws.add_subscription(h)
            ws.wait(max(0, int(timeout * 1e9)))
            woke = time.monotonic()
            on_wake(ws.get_ready_entities("subscription"))
            period = wake_period()
            if period > 0.0:
                rest = min(woke + period, time.monotonic() + timeout) - time.monotonic()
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
