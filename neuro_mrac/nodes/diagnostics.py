"""What a node says on ``/diagnostics``: one DiagnosticStatus about once a second.

Where rqt_robot_monitor and a diagnostic aggregator look (``diagnostic_msgs/
DiagnosticArray``, the topic every ROS node publishes on, absolute): each loop node
reports its state, the sample it is at, messages received and published, drops by
topic and cause, resyncs and stalls; the plant adds deadline misses, jitter, the
watchdog and clipped commands, and ``plant_hw`` its device link (state, read and write
latency percentiles over the last period and the run, faults, reconnects), its
lifecycle state and its one commander.

Levels, as an aggregator reads them:

* ERROR: the node can no longer do its job: it failed, the plant's watchdog holds
  the safe command, the device link is faulted, a second publisher commanded the
  plant;
* WARN: it works, degraded in the last period: messages dropped, deadline misses,
  a resync, a lockstep sample waiting past ``stall_timeout``, a deactivated plant;
* OK otherwise.

The report is built from counters the node keeps anyway; a period costs one message
and a few dictionary walks, nothing per sample.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.nodes.qos import qos_profile

__all__ = ["ERROR", "OK", "PERIOD_S", "WARN", "Changes", "DiagnosticsPublisher", "Report",
           "device_report", "latency_percentiles", "loop_report", "plant_report"]

OK = 0      # DiagnosticStatus levels (diagnostic_msgs: OK, WARN, ERROR)
WARN = 1
ERROR = 2
PERIOD_S = 1.0


@dataclass
class Report:
    """One DiagnosticStatus: level, a one-line message, key-values, the device if any."""

    level: int
    message: str
    values: dict[str, Any] = field(default_factory=dict)
    hardware_id: str = ""

    def raise_to(self, level: int, why: str) -> None:
        """At least ``level``; ``why`` joins the message (the worst reason first)."""
        if level > self.level:
            self.level, self.message = level, why + ("; " + self.message if self.message
                                                     else "")
        elif level > OK:
            self.message = (self.message + "; " if self.message else "") + why


class Changes:
    """How much each counter grew since the last report (WARN is about the last period)."""

    def __init__(self) -> None:
        self.last: dict[str, float] = {}

    def since_last(self, key: str, total: float) -> float:
        """``total`` minus what it was at the previous call with ``key``."""
        before = self.last.get(key, 0.0)
        self.last[key] = total
        return total - before


def latency_percentiles(seconds: list[float], start: int = 0) -> dict[str, float]:
    """p50/p99/max in ms of ``seconds[start:]`` (zeros when empty)."""
    part = seconds[start:]
    if not part:
        return {"p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0}
    a = np.asarray(part) * 1e3
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max())}


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_text(v)}" for k, v in value.items())
    return str(value)


def loop_report(node: Any, changes: Changes) -> Report:
    """The state every loop node reports (``LoopNode``'s counters)."""
    al = node.aligner
    values: dict[str, Any] = {
        "sample": al.next_k if al is not None else "",
        "received": sum(node.received.values()),
        "published": sum(node.published.values()),
        "mode": node.mode,
    }
    rep = Report(OK, "running" if any(node.received.values()) else "waiting for samples",
                 values)
    for topic, causes in sorted(node.drops.counts.items()):
        for cause, n in sorted(causes.items()):
            values[f"dropped {topic} ({cause})"] = n
    new_drops = changes.since_last("drops", node.drops.total)
    if new_drops:
        rep.raise_to(WARN, f"{int(new_drops)} message(s) dropped in the last period")
    if al is not None and al.realtime:
        values["resyncs"] = al.resyncs
        if changes.since_last("resyncs", al.resyncs):
            rep.raise_to(WARN, "resynchronised in the last period")
    if al is not None and al.partial():
        waited = time.monotonic() - al.last_progress
        if waited >= node.stall_timeout:
            values["waiting_for"] = ", ".join(al.missing())
            rep.raise_to(WARN, f"sample {al.next_k} has waited {waited:.1f} s")
    held = sum(node.log.suppressed.values())
    if held:
        values["log lines held back"] = held
    if node.failure:
        rep.raise_to(ERROR, f"failed: {node.failure}")
    return rep


def plant_report(node: Any, changes: Changes) -> Report:
    """A plant node's state: its sample, misses, jitter, the watchdog, its commander."""
    rep = loop_report(node, changes)
    v = rep.values
    v["sample"] = node.k
    v["samples"] = node.n
    rep.message = ("done" if node.done else f"running, sample {node.k} of {node.n}"
                   if node.started else "waiting for graph/start")
    v["deadline_misses"] = node.misses
    last = int(changes.since_last("jitter_n", len(node.jitter)))
    if node.jitter and last:
        v["jitter last period"] = latency_percentiles(node.jitter, len(node.jitter) - last)
    if changes.since_last("misses", node.misses):
        rep.raise_to(WARN, "deadline misses in the last period")
    v["watchdog"] = "engaged" if node.watchdog_engaged else "released"
    v["watchdog_engagements"] = node.watchdog_engagements
    v["clipped_commands"] = node.clipped
    if node.watchdog_engaged and not node.done:
        rep.raise_to(ERROR, "watchdog engaged: safe_command applied")
    one = getattr(node, "one_commander", None)
    if one is not None:
        v["commander"] = one.commander or "none yet"
        if one.intruders:
            v["intruders"] = ", ".join(one.intruders)
            rep.raise_to(ERROR, f"second publisher on plant/command: {v['intruders']}")
    return rep


def device_report(node: Any, changes: Changes) -> Report:
    """plant_hw: the plant's state and its device link (latencies of the last period)."""
    rep = plant_report(node, changes)
    rep.hardware_id = node.hardware_id
    v = rep.values
    v["link"] = ("closed" if not getattr(node, "opened", False) else
                 "faulted" if node.faulted else "up")
    for op in ("read", "write"):
        lat = node.io[op]
        fresh = int(changes.since_last(f"{op}_n", len(lat)))
        v[f"{op} last period"] = latency_percentiles(lat, len(lat) - fresh)
        v[f"{op} run"] = dict(latency_percentiles(lat), count=len(lat))
    v["faults"] = len(node.io_faults)
    v["reconnects"] = node.reconnects
    v["lifecycle"] = node.lifecycle_state
    # who can reach the plant: this host only unless the config says the graph spans hosts
    v["discovery"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET (default)")
    if not node.started:
        nxt = {"unconfigured": "configure", "inactive": "activate"}.get(node.lifecycle_state,
                                                                        "graph/start")
        rep.message = f"{node.lifecycle_state}, waiting for {nxt}" + (
            "; " + rep.message.split("; ", 1)[-1] if rep.level > OK else "")
    elif node.lifecycle_state != "active" and not node.done:
        rep.raise_to(WARN, f"{node.lifecycle_state}: commands ignored, actuators safe")
    if node.faulted and getattr(node, "opened", False) and not node.done:
        rep.raise_to(ERROR, "device link faulted (reconnect policy): actuators safe")
    elif changes.since_last("faults", len(node.io_faults)):
        rep.raise_to(WARN, "device faults in the last period")
    return rep


class DiagnosticsPublisher:
    """Publishes ``report()`` as a DiagnosticArray on /diagnostics (call ``publish``)."""

    def __init__(self, node: Any, task: str, report: Callable[[], Report]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        self._array, self._status, self._kv = DiagnosticArray, DiagnosticStatus, KeyValue
        self.node, self.report = node, report
        # "<node>: <task>", as diagnostic_updater names a status (the aggregator groups by it)
        self.name = f"{node.get_fully_qualified_name().lstrip('/')}: {task}"
        self.pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                         qos_profile(topics.DIAGNOSTICS_QOS))
        self.sent = 0

    def publish(self) -> None:
        """One report now."""
        rep = self.report()
        status = self._status(level=bytes([rep.level]), name=self.name,
                              message=rep.message, hardware_id=rep.hardware_id,
                              values=[self._kv(key=str(k), value=_text(v))
                                      for k, v in rep.values.items()])
        msg = self._array(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)
        self.sent += 1
