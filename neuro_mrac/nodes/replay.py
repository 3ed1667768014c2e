"""The replay node: republish a recorded bag's raw messages on their topics.

``ros2 run neuro_mrac replay BAG [--rate R] [--topics T ...] [--loop]
[--lockstep [--await-topic identifier/weights]] [--ros-args ...]``
(the same as ``neuro-mrac replay``).

Timed mode publishes each message at its recorded receive time, scaled by
``--rate``, starting at once whether or not anything subscribes (as ``ros2 bag
play`` does; a subscriber that matches late misses what went before);
``--wait-for-subscribers`` first waits until every topic has one. Lockstep mode
drives a node under test sample by sample: it waits
until every publisher has matched a subscriber (and the awaited topic a
publisher), publishes the messages of sample k, and waits for the awaited topic
to carry index k (or later) before sample k+1; a response that does not come
within ``--await-timeout`` ends the replay with an error naming topic and k.
``--record DIR`` records the awaited responses into a bag of their own, so a
replayed run is compared with the original one.

Messages go out as the recorded bytes (``Publisher.publish(bytes)``), with the
QoS the recorded publishers offered.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from neuro_mrac import topics
from neuro_mrac.bag.reader import channel_qos, iter_raw, locate, resolve_topic
from neuro_mrac.bag.writer import BagWriter
from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.middleware import use_middleware_profile
from neuro_mrac.nodes.process import destroyed_on_error, print_stats
from neuro_mrac.nodes.qos import qos_from_metadata, qos_profile
from neuro_mrac.wire import WireError, parse

__all__ = ["RecordedMessage", "ReplayError", "ReplayPlan", "Replayer", "add_arguments",
           "check_options", "load_plan", "main", "run"]

NODE_NAME = "replay"
_SLICE_S = 0.05  # longest uninterrupted sleep/spin, so a signal is honoured quickly
# At the end, how long the readers may take to acknowledge everything; the wait ends as
# soon as they have. A repair after a loss starts at the writer's next heartbeat: the
# loop's 0.1 s (nodes.middleware), which the replay runs with too.
ACK_WAIT_S = 5.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments shared by ``neuro-mrac replay`` and ``ros2 run neuro_mrac replay``."""
    parser.add_argument("bag", metavar="BAG", help="bag directory or .mcap file")
    parser.add_argument("--rate", type=float, default=1.0,
                        help="time scale of timed replay (2 = twice as fast; default 1)")
    parser.add_argument("--topics", nargs="+", metavar="T", default=None,
                        help="replay only these topics (relative or absolute names); "
                             "default: all (in --lockstep: all but the awaited topic)")
    parser.add_argument("--loop", action="store_true", help="start over at the end")
    parser.add_argument("--lockstep", action="store_true",
                        help="sample by sample: publish sample k, wait for the awaited "
                             "topic to answer k")
    parser.add_argument("--await-topic", default=None, metavar="TOPIC",
                        help="topic whose message k answers sample k in --lockstep "
                             "(default identifier/weights)")
    parser.add_argument("--await-timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait for one answer in --lockstep (default 5)")
    parser.add_argument("--await-ready", nargs="+", default=(), metavar="NODE",
                        help="also wait for these nodes to announce themselves on "
                             "graph/ready before the first sample")
    parser.add_argument("--wait-for-subscribers", action="store_true",
                        help="timed replay: wait until every topic has a subscriber before "
                             "the first message (always so in --lockstep)")
    parser.add_argument("--match-timeout", type=float, default=30.0, metavar="S",
                        help="seconds to wait for subscribers before giving up (default 30)")
    parser.add_argument("--record", default=None, metavar="DIR",
                        help="record the awaited topic's messages into a new bag DIR")


@dataclass
class RecordedMessage:
    """One message to republish."""

    topic: str
    msgtype: str
    log_time: int
    data: bytes
    k: int | None


@dataclass
class ReplayPlan:
    """What a replay publishes: the messages, in order, and each topic's QoS."""

    items: list[RecordedMessage]
    types: dict[str, str]
    qos: dict[str, list[dict[str, Any]]] = field(default_factory=dict)


def load_plan(bag: str, selected: Sequence[str] | None, exclude: Sequence[str] = ()) -> ReplayPlan:
    """Read the messages to replay from a bag (no ROS needed)."""
    locate(bag)  # one-line error for a missing or non-bag path, before any ROS start
    items: list[RecordedMessage] = []
    types: dict[str, str] = {}
    qos: dict[str, list[dict[str, Any]]] = {}
    keep: dict[str, bool] = {}
    all_names: set[str] = set()
    for channel, schema, msg in iter_raw(bag):
        name = channel.topic
        if name not in keep:
            all_names.add(name)
            chosen = selected is None or any(resolve_topic(s, [name]) for s in selected)
            excluded = any(resolve_topic(x, [name]) for x in exclude)
            keep[name] = chosen and not excluded
            types[name] = schema.name if schema else ""
            qos[name] = channel_qos(channel)
        if not keep[name]:
            continue
        k = None
        if types[name] == topics.MSG_TYPE:
            try:
                _, data = parse(msg.data)
                k = int(data[0]) if len(data) else None
            except (WireError, ValueError, OverflowError):
                k = None
        items.append(RecordedMessage(name, types[name], msg.log_time, msg.data, k))
    if selected is not None:
        missing = [s for s in selected if resolve_topic(s, all_names) is None]
        if missing:
            raise UsageError(f"bag {bag} has no topic {', '.join(missing)} "
                             f"(topics: {', '.join(sorted(all_names)) or 'none'})")
    if not items:
        raise UsageError(f"nothing to replay from {bag}")
    return ReplayPlan(items, {n: t for n, t in types.items() if keep[n]},
                {n: q for n, q in qos.items() if keep[n]})


class ReplayError(Exception):
    """The replay could not go on (no subscriber, no answer); the message says why."""


class Replayer:
    """Publishers for the plan's topics and the lockstep answer subscription."""

    def __init__(self, node: Any, plan: ReplayPlan, opts: argparse.Namespace) -> None:
        from std_msgs.msg import Float64MultiArray, String

        self.node = node
        self.plan = plan
        self.opts = opts
        self.stop = 0
        classes = {topics.MSG_TYPE: Float64MultiArray, topics.STATUS_TYPE: String}
        self.pubs: dict[str, Any] = {}
        for name, msgtype in plan.types.items():
            if msgtype not in classes:
                node.get_logger().warning(f"skipping {name}: type {msgtype} not supported")
                continue
            self.pubs[name] = node.create_publisher(
                classes[msgtype], name, qos_profile(writer_qos(plan.qos.get(name, []))))
        self.published: dict[str, int] = dict.fromkeys(self.pubs, 0)
        self.answer_k = -1
        self.answers = 0
        # timed: how each publish kept its schedule (monotonic time of the first and the
        # last, and how late after its due time each went out)
        self.pace: dict[str, float] = {}
        self.await_sub = None
        self.recorder = None
        self._answer_cid = None
        if opts.lockstep:
            self.await_sub = node.create_subscription(
                Float64MultiArray, opts.await_topic, self._on_answer,
                qos_profile(dict(topics.LOOP_QOS, depth=topics.WRITER_DEPTH)), raw=True)
            if opts.record:
                self.recorder = BagWriter(opts.record, extra={"source": "replay",
                                                              "replayed_bag": str(opts.bag)})
        self.ready_nodes: set[str] = set()
        if opts.await_ready:
            node.create_subscription(String, topics.GRAPH_READY, self._on_ready,
                                     qos_profile(topics.READY_QOS))
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)

    def _on_ready(self, msg: Any) -> None:
        try:
            info = json.loads(msg.data)
        except ValueError:
            return
        if isinstance(info, dict) and info.get("ready"):
            self.ready_nodes.add(str(info.get("node")))

    def _on_answer(self, raw: bytes, info: dict) -> None:
        try:
            _, data = parse(raw)
            k = int(data[0])
        except (WireError, ValueError, IndexError, OverflowError):
            return
        self.answers += 1
        self.answer_k = max(self.answer_k, k)
        if self.recorder is not None:
            if self._answer_cid is None:
                self._answer_cid = self.recorder.add_topic(self.await_sub.topic_name,
                                                           topics.MSG_TYPE)
            recv = info.get("received_timestamp") or time.time_ns()
            self.recorder.write(self._answer_cid, recv, raw,
                                info.get("source_timestamp") or recv)
            self.recorder.tick()

    def spin_for(self, seconds: float) -> None:
        """Serve callbacks for ``seconds`` (or until a stop is requested)."""
        end = time.monotonic() + seconds
        while not self.stop:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(left, _SLICE_S))

    def wait_matched(self) -> None:
        """Every publisher matched a subscriber, the answer topic a publisher, nodes ready."""
        deadline = time.monotonic() + self.opts.match_timeout
        while not self.stop:
            lacking = [n for n, p in self.pubs.items() if p.get_subscription_count() == 0]
            if self.await_sub is not None and self.await_sub.get_publisher_count() == 0:
                lacking.append(f"a publisher of {self.opts.await_topic}")
            lacking += [f"node {n} on {topics.GRAPH_READY}" for n in self.opts.await_ready
                        if n not in self.ready_nodes]
            if not lacking:
                break
            if time.monotonic() > deadline:
                raise ReplayError(f"no match within {self.opts.match_timeout:g} s for: "
                                   f"{', '.join(lacking)}")
            self.spin_for(_SLICE_S)
        # A peer can count our endpoint before its own side matched: give it a moment.
        self.spin_for(0.3)

    def _publish(self, item: RecordedMessage) -> None:
        pub = self.pubs.get(item.topic)
        if pub is not None:
            pub.publish(item.data)
            self.published[item.topic] += 1

    def run_timed(self) -> None:
        """Publish at recorded times scaled by ``--rate``."""
        items = self.plan.items
        t0 = min(i.log_time for i in items)
        span = max(i.log_time for i in items) - t0
        rate = self.opts.rate
        start = time.monotonic()
        while not self.stop:
            for item in items:
                if self.stop:
                    break
                due = start + (item.log_time - t0) / 1e9 / rate
                while not self.stop:
                    left = due - time.monotonic()
                    if left <= 0:
                        break
                    self.executor.spin_once(timeout_sec=min(left, _SLICE_S))
                now = time.monotonic()
                self._publish(item)
                late = now - due
                pace = self.pace
                pace.setdefault("first_t", now)
                pace.update(last_t=now, late_min_s=min(pace.get("late_min_s", late), late),
                            late_max_s=max(pace.get("late_max_s", late), late))
            if not self.opts.loop:
                break
            start += (span / 1e9 + 1e-3) / rate

    def run_lockstep(self) -> None:
        """Sample by sample; messages without an index go out with the sample before them."""
        groups: list[tuple[int | None, list[RecordedMessage]]] = []
        index: dict[int, int] = {}
        for item in self.plan.items:
            if item.k is None:
                if groups:
                    groups[-1][1].append(item)
                else:
                    groups.append((None, [item]))
            elif item.k in index:
                groups[index[item.k]][1].append(item)
            else:
                index[item.k] = len(groups)
                groups.append((item.k, [item]))
        groups.sort(key=lambda g: -1 if g[0] is None else g[0])
        timeout = self.opts.await_timeout
        while not self.stop:
            for k, batch in groups:
                if self.stop:
                    break
                for item in batch:
                    self._publish(item)
                if k is None:
                    continue
                deadline = time.monotonic() + timeout
                while self.answer_k < k and not self.stop:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise ReplayError(f"no {self.opts.await_topic} message for sample "
                                           f"k={k} within {timeout:g} s")
                    self.executor.spin_once(timeout_sec=min(left, _SLICE_S))
            if not self.opts.loop:
                break
            self.answer_k = -1  # a looped lockstep expects the answers to start over

    def close(self) -> None:
        """Let reliable delivery finish (bounded), then close the response bag.

        A writer that goes away drops what its readers have not acknowledged: a
        recorder that lags behind a timed replay would lose the end of the bag.
        """
        from rclpy.duration import Duration
        self.spin_for(0.2)
        deadline = time.monotonic() + ACK_WAIT_S
        for name, pub in self.pubs.items():
            left = deadline - time.monotonic()
            if left <= 0 or not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                self.node.get_logger().warning(f"{name}: not every reader acknowledged "
                                               f"everything within {ACK_WAIT_S:g} s")
        if self.recorder is not None:
            self.recorder.close()

    def stats(self) -> dict[str, Any]:
        """The counters printed on exit."""
        out: dict[str, Any] = {"node": NODE_NAME, "published": dict(self.published)}
        if self.opts.lockstep:
            out.update(answers=self.answers, await_topic=self.opts.await_topic,
                       last_answer_k=self.answer_k)
        if self.recorder is not None:
            out["record"] = str(self.recorder.bag_dir)
        if self.pace:
            out["pace"] = dict(self.pace, span_s=self.pace["last_t"] - self.pace["first_t"])
        return out


def writer_qos(profiles: list[dict[str, Any]]) -> dict[str, Any]:
    """The recorded QoS of a topic, its keep-last depth raised to the loop's writer depth.

    A reliable keep-last writer forgets samples beyond its depth whether or not every
    reader has them: a recorder that falls behind a timed replay would lose them (seen:
    71 of 260 messages recorded beside a busy suite). The readers' depth is theirs.
    """
    spec = qos_from_metadata(profiles)
    if spec.get("history") == "keep_last":
        spec["depth"] = max(int(spec["depth"]), topics.WRITER_DEPTH)
    return spec


def check_options(opts: argparse.Namespace) -> None:
    """Reject bad option values with a one-line UsageError."""
    if not opts.rate > 0:
        raise UsageError("--rate must be positive")
    if opts.await_timeout <= 0 or opts.match_timeout <= 0:
        raise UsageError("timeouts must be positive")
    if opts.await_topic and not opts.lockstep:
        raise UsageError("--await-topic only applies with --lockstep")
    if opts.record and not opts.lockstep:
        raise UsageError("--record records the awaited topic: it needs --lockstep")
    if opts.lockstep and not opts.await_topic:
        opts.await_topic = topics.IDENTIFIER_WEIGHTS.name


def run(opts: argparse.Namespace, ros_args: list[str] | None = None) -> int:
    """Load the bag, start the node, replay, print the stats line; returns the exit code."""
    check_options(opts)
    exclude = [opts.await_topic] if opts.lockstep and opts.topics is None else []
    plan = load_plan(opts.bag, opts.topics, exclude)  # bad input fails before ROS starts

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    rep: Replayer | None = None
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(signum: int, frame: Any) -> None:
        if rep is None:
            raise KeyboardInterrupt
        rep.stop += 1

    code = 0
    try:
        # the loop's writer heartbeat (0.1 s, not Fast DDS's 3 s): a recorder whose
        # queue overflowed in the burst is repaired before the replay exits
        use_middleware_profile()
        with rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO):
            for s in old:
                signal.signal(s, on_signal)
            with destroyed_on_error(rclpy.create_node(NODE_NAME)) as node:
                rep = Replayer(node, plan, opts)
            # destroyed on the way out, error or not: a node finalised after rclpy shut
            # down (by the collector, at exit) can end the process with SIGSEGV
            with destroyed_on_error(node):
                try:
                    if opts.lockstep or opts.wait_for_subscribers:
                        rep.wait_matched()
                    if opts.lockstep:
                        rep.run_lockstep()
                    else:
                        rep.run_timed()
                except ReplayError as exc:
                    print(f"replay: error: {exc}", file=sys.stderr, flush=True)
                    code = 1
                if rep.stop:
                    code = 130 if code == 0 else code
                rep.close()
                print_stats(rep.stats())
            node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return code


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac replay``."""
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    add_arguments(parser)
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        sys.exit(run(opts, argv))
    except UsageError as exc:
        print(f"replay: error: {exc}", file=sys.stderr, flush=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
