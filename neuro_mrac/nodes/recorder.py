"""The recorder node: every loop topic, raw, into a rosbag2/MCAP bag.

``ros2 run neuro_mrac recorder --ros-args -p bag_path:=bags/run1 -p config_path:=cfg.yaml
-p seed:=0 -p node_parameters_json:='{...}'``

Messages are never decoded: the serialized bytes go straight to the
:class:`~neuro_mrac.bag.writer.BagWriter` with the middleware's receive
timestamp (log time) and source timestamp (publish time). A topic's channel is
created at its first message, with the QoS its publishers offer (what rosbag2
records and what ``replay`` republishes with).

Spinning: rclpy's executor costs ~250 us CPU per message here (it rebuilds its
wait set and wraps each callback in a task); at ~5000 messages/s that is more
than a core. The recorder instead runs the nodes' wait-set loop
(:class:`~neuro_mrac.nodes.spinner.WaitSetSpinner`) over all its subscriptions
and drains each ready one with ``take_message(raw=True)``, in batches every
``batch_period`` (the loop's messages queue in the subscriptions' histories
meanwhile); the stock ``SingleThreadedExecutor`` still serves the parameter
services (``NEURO_MRAC_SPIN=executor`` uses it for everything).

SIGINT/SIGTERM: stop taking new work, drain what the middleware already
delivered (until 0.2 s pass without a message, at most 2 s; a second signal
cuts this short), close the bag, and print one line
``NEURO_MRAC_STATS {"node": "recorder", "recorded": {...}, "bag": "..."}``.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from neuro_mrac import topics
from neuro_mrac.bag.writer import BagWriter, qos_profile_dict
from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.process import destroyed_on_error, print_stats, run_node
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.nodes.spinner import (
    READY_POLL_S,
    Schedule,
    SpinTarget,
    WaitSetSpinner,
    spin_with,
)

__all__ = ["NODE_NAME", "Recorder", "build", "main", "offered_qos", "run"]

NODE_NAME = "recorder"
WAIT_S = 0.02          # bound on one wait: flush deadlines and signals are seen this fast
TICK_S = 0.01          # how often the flush deadline is checked between messages
DRAIN_IDLE_S = 0.2
DRAIN_MAX_S = 2.0


def _policy_name(value: Any) -> str:
    return getattr(value, "name", str(value)).lower()


def _ns(duration: Any) -> int:
    return int(getattr(duration, "nanoseconds", 0))


def offered_qos(endpoint_infos: Sequence[Any]) -> list[dict[str, Any]]:
    """rosbag2-style QoS dicts of the publishers found on a topic (rclpy endpoint infos)."""
    out = []
    for info in endpoint_infos:
        q = info.qos_profile
        spec = {"reliability": _policy_name(q.reliability),
                "durability": _policy_name(q.durability),
                "history": _policy_name(q.history), "depth": int(q.depth)}
        out.append(qos_profile_dict(
            spec, deadline_ns=_ns(q.deadline), lifespan_ns=_ns(q.lifespan),
            liveliness=_policy_name(q.liveliness),
            liveliness_lease_duration_ns=_ns(q.liveliness_lease_duration),
            avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions)))
    return out


class Recorder:
    """Subscriptions, the bag writer and the spin loop of the recorder process."""

    def __init__(self, node: Any) -> None:
        from rcl_interfaces.msg import ParameterDescriptor
        from std_msgs.msg import Float64MultiArray, String

        self.node = node
        self._stop = 0
        self.failure: str | None = None

        def declare(name: str, default: Any, text: str) -> Any:
            return node.declare_parameter(
                name, default, ParameterDescriptor(description=text)).value

        bag_path = declare("bag_path", "", "output bag directory (created; must not exist "
                                           "or be empty); default bags/rosbag2_<time>")
        config_path = declare("config_path", "", "config file copied into the bag")
        seed = declare("seed", -1, "the run's seed, stored in the bag (-1: not given)")
        params_json = declare("node_parameters_json", "",
                              "JSON object: every node's resolved parameters, stored in "
                              "the bag")
        depth = declare("qos_depth", 1000, "history depth of the recorder's subscriptions "
                                           "(deeper than the loop's, to absorb bursts)")
        flush_period = declare("flush_period", 0.05, "seconds between chunk flushes: the "
                                                     "most a SIGKILL loses")
        compression = declare("compression", "none", "chunk compression: none, zstd or lz4 "
                                                     "(rosbag2 default: none)")
        batch_period = declare("batch_period", 0.005,
                               "seconds between drains: messages are taken in batches "
                               "instead of one wake-up each (0: wake for every message); "
                               "qos_depth must hold a period's messages per topic")
        if not 0.0 <= float(batch_period) <= 0.1:
            raise UsageError(f"batch_period {batch_period!r}: must be in [0, 0.1] s")
        self.batch_period = float(batch_period)

        if not bag_path:
            bag_path = os.path.join("bags", time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
        config_text = None
        if config_path:
            try:
                config_text = Path(config_path).read_text()
            except OSError as exc:
                raise UsageError(f"config_path {config_path}: {exc.strerror}") from None
        from mcap.writer import CompressionType
        try:
            ctype = {"none": CompressionType.NONE, "": CompressionType.NONE,
                     "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[compression]
        except KeyError:
            raise UsageError(f"compression {compression!r}: use none, zstd or lz4") from None
        node_parameters = None
        if params_json:
            try:
                node_parameters = json.loads(params_json)
            except ValueError as exc:
                raise UsageError(f"node_parameters_json is not JSON: {exc}") from None
            if not isinstance(node_parameters, dict):
                raise UsageError("node_parameters_json must be a JSON object")
        self.writer = BagWriter(
            bag_path, flush_period=float(flush_period), config_text=config_text,
            config_path=config_path or None, node_parameters=node_parameters,
            seed=None if int(seed) < 0 else int(seed), compression=ctype)

        qos = qos_profile(dict(topics.LOOP_QOS,
                               depth=max(int(depth), topics.LOOP_QOS["depth"])))
        # (relative name, subscription, message type name)
        self.subs: list[tuple[str, Any, str]] = []
        for t in topics.DATA_TOPICS:
            sub = node.create_subscription(Float64MultiArray, t.name, self._noop, qos,
                                           raw=True)
            self.subs.append((t.name, sub, topics.MSG_TYPE))
        sub = node.create_subscription(String, topics.GRAPH_STATUS, self._noop, qos, raw=True)
        self.subs.append((topics.GRAPH_STATUS, sub, topics.STATUS_TYPE))
        self._channel: dict[str, int] = {}
        self.recorded: dict[str, int] = {name: 0 for name, _, _ in self.subs}
        self._ready_pub = node.create_publisher(String, topics.GRAPH_READY,
                                                qos_profile(topics.READY_QOS))
        self._string = String
        self.ready = False
        self._drain_deadline: float | None = None
        self._last_msg = time.monotonic()

    @staticmethod
    def _noop(msg: Any) -> None:
        """Until a spin loop starts: then a message the executor takes is recorded too."""

    def request_stop(self) -> None:
        """First call: drain and close; second call: close now."""
        self._stop += 1

    # -- per message ------------------------------------------------------------------
    def _open_channel(self, name: str, sub: Any, msgtype: str) -> int:
        resolved = sub.topic_name
        try:
            profiles = offered_qos(self.node.get_publishers_info_by_topic(resolved))
        except Exception:  # noqa: BLE001 - graph query failed: record the loop's QoS
            profiles = []
        if not profiles:
            profiles = [qos_profile_dict(topics.LOOP_QOS)]
        cid = self.writer.add_topic(resolved, msgtype, profiles)
        self._channel[name] = cid
        return cid

    def _take_all(self, name: str, sub: Any, msgtype_cls: Any, msgtype: str) -> int:
        """Take every message waiting on one subscription; returns how many."""
        handle = sub.handle
        writer = self.writer
        cid = self._channel.get(name)
        n = 0
        while True:
            got = handle.take_message(msgtype_cls, True)
            if got is None:
                break
            raw, info = got
            if cid is None:
                cid = self._open_channel(name, sub, msgtype)
            recv = info.get("received_timestamp") or time.time_ns()
            writer.write(cid, recv, raw, info.get("source_timestamp") or recv,
                         (info.get("publication_sequence_number") or 0) & 0xFFFFFFFF)
            n += 1
        if n:
            self.recorded[name] += n
        return n

    # -- readiness ----------------------------------------------------------------------
    def _poll_ready(self) -> None:
        if self.ready:
            return
        # graph/status is supervisory (its publisher may come later): data links only.
        counts = {name: sub.get_publisher_count() for name, sub, t in self.subs
                  if t == topics.MSG_TYPE}
        if all(c > 0 for c in counts.values()):
            self.ready = True
            msg = self._string()
            msg.data = json.dumps({"node": self.node.get_name(), "ready": True,
                                   "publishers": counts})
            self._ready_pub.publish(msg)
            self.node.get_logger().info(f"ready: recording into {self.writer.bag_dir}")

    # -- spinning -----------------------------------------------------------------------
    def spin(self) -> None:
        """Record until stopped, then drain what was already delivered."""
        spin_with(self.node, self._spin_waitset, self._spin_executor)

    def _recording(self) -> bool:
        """Whether to go on: False once stopped and drained.

        Drained: DRAIN_IDLE_S without a message, DRAIN_MAX_S in all, or a second stop.
        """
        if not self._stop:
            return True
        now = time.monotonic()
        if self._drain_deadline is None:
            self._drain_deadline = now + DRAIN_MAX_S
        return not (self._stop > 1 or now > self._drain_deadline
                    or now - self._last_msg > DRAIN_IDLE_S)

    def _spin_waitset(self, executor: Any) -> None:
        WaitSetSpinner([self.spin_target()], executor).spin()

    def spin_target(self) -> SpinTarget:
        """The recorder's part of a wait-set loop: every subscription, drained in batches."""
        from std_msgs.msg import Float64MultiArray
        classes = {topics.MSG_TYPE: Float64MultiArray, topics.STATUS_TYPE: self._string}
        data = [(name, sub, sub.handle, classes[t], t) for name, sub, t in self.subs]
        handles = [h for _, _, h, _, _ in data]
        # The executor beside this loop serves parameter services (of every node, composed)
        # and, when it runs, may take a message itself: it is recorded, not dropped.
        self._record_executor_takes()
        schedule = Schedule()
        schedule.every(READY_POLL_S, self._poll_ready, start=time.monotonic())
        # the flush deadline is kept while no message comes too (and, composed, while
        # other nodes of the process are the ones woken)
        schedule.every(TICK_S, self.writer.tick)
        self._last_msg = time.monotonic()

        def on_wake(ready: Sequence[int]) -> None:
            if ready:
                for name, sub, h, cls, t in data:
                    if h.pointer in ready and self._take_all(name, sub, cls, t):
                        self._last_msg = time.monotonic()
            self.writer.tick()

        # Between wake-ups the next batch queues up in the subscriptions' histories
        # (qos_depth deep): one wake-up per batch_period instead of one per message.
        return SpinTarget(NODE_NAME, self.node, schedule, running=self._recording,
                          waiting=lambda: handles, on_wake=on_wake,
                          wake_period=lambda: 0.0 if self._stop else self.batch_period,
                          max_wait_s=WAIT_S)

    def _record_executor_takes(self) -> None:
        """A message the executor takes goes to the bag (``_on_executor_msg``)."""
        for name, sub, msgtype in self.subs:
            sub.callback = (lambda raw, info, n=name, s=sub, t=msgtype:
                            self._on_executor_msg(n, s, t, raw, info))

    def _spin_executor(self, executor: Any) -> None:
        # The executor path: same drain-by-take, driven from its timer-free spin_once.
        self._record_executor_takes()
        schedule = Schedule()
        schedule.every(READY_POLL_S, self._poll_ready, start=time.monotonic())
        deadline = None
        while True:
            if self._stop and deadline is None:
                deadline = time.monotonic() + DRAIN_MAX_S
            if self._stop > 1 or (deadline is not None and time.monotonic() > deadline):
                break
            before = sum(self.recorded.values())
            executor.spin_once(timeout_sec=DRAIN_IDLE_S if self._stop else WAIT_S)
            self.writer.tick()
            schedule.run_due()
            if self._stop and sum(self.recorded.values()) == before:
                break

    def _on_executor_msg(self, name: str, sub: Any, msgtype: str, raw: bytes,
                         info: dict) -> None:
        cid = self._channel.get(name)
        if cid is None:
            cid = self._open_channel(name, sub, msgtype)
        recv = info.get("received_timestamp") or time.time_ns()
        self.writer.write(cid, recv, raw, info.get("source_timestamp") or recv,
                          (info.get("publication_sequence_number") or 0) & 0xFFFFFFFF)
        self.recorded[name] += 1
        self._last_msg = time.monotonic()

    def close(self) -> None:
        """Close the bag (summary, footer, metadata.yaml)."""
        self.writer.close()

    def finish(self) -> None:
        """Close the bag, print the stats line, destroy the node.

        Signals during close would leave the footer half written: they are ignored now.
        """
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            self.close()
        finally:
            print_stats(self.stats())
        try:
            self.node.destroy_node()
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass

    def stats(self) -> dict[str, Any]:
        """The counters printed on exit."""
        out: dict[str, Any] = {"node": NODE_NAME, "recorded": dict(self.recorded),
                               "bag": str(self.writer.bag_dir)}
        if self.failure:
            out["failure"] = self.failure
        return out


def build() -> Recorder:
    """The recorder node (rclpy initialised)."""
    import rclpy
    with destroyed_on_error(rclpy.create_node(NODE_NAME)) as node:
        return Recorder(node)


def run(args: list[str] | None = None) -> int:
    """Init rclpy, record until SIGINT/SIGTERM, close the bag; return the exit code."""
    return run_node(build, NODE_NAME, args)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac recorder``."""
    sys.exit(run(args))


if __name__ == "__main__":
    main()
