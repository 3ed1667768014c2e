"""The rest of the graph, in the checking process: one rclpy node on the plant's domain.

``Probe`` subscribes to ``plant/output`` once per loop node that does (a plant may
wait for all of them before it reports ready), follows ``graph/ready`` and
``graph/status``, sends ``graph/start`` and the commands, and can answer each output
with a command (``responder``). Tests use it to watch a running graph too. rclpy is
imported when a probe is made, so the package imports without ROS. ``sizes`` (n, r)
sizes the messages: y of n entries, u of r (floats for n = r = 1).
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from neuro_mrac import registry, topics
from neuro_mrac.nodes.lifecycle import LifecycleClient
from neuro_mrac.nodes.middleware import use_middleware_profile
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.plant_contract.spec import Signal
from neuro_mrac.wire import Codec, WireError, parse, topic_codec

__all__ = ["OUTPUT_SUBSCRIBERS", "Output", "Probe", "nan_command", "short_command"]

# The loop nodes that subscribe to plant/output (the recorder is optional): a plant may
# wait for all of them before it reports ready, so the check subscribes once per node.
OUTPUT_SUBSCRIBERS = tuple(s for s in topics.PLANT_OUTPUT.subscribers
                           if s != registry.RECORDER)


@dataclass
class Output:
    """One plant/output message as received."""

    t: float
    k: int
    y: Signal
    u_applied: Signal


@dataclass
class Probe:
    """The rest of the graph, in this process: one rclpy node on the plant's domain."""

    domain: int
    outputs: list[Output] = field(default_factory=list)
    invalid: list[tuple[float, str]] = field(default_factory=list)
    layouts: list[list[str]] = field(default_factory=list)
    statuses: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    ready: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    sent: dict[int, tuple[float, Signal]] = field(default_factory=dict)
    last_send_t: float = 0.0
    responder: Callable[[int], Signal | None] | None = None
    realtime_ts: float = 0.0          # > 0: skip answering stale outputs (realtime mode)
    sizes: tuple[int, int] = (1, 1)   # (n, r): the plant's outputs and inputs
    stale_outputs: int = 0
    _best_offset: float = math.inf

    def __post_init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray, String

        use_middleware_profile()   # the nodes' Fast DDS settings (nodes.middleware)
        self._ctx = rclpy.context.Context()
        rclpy.init(args=[], context=self._ctx, domain_id=self.domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("plant_contract", context=self._ctx,
                                      enable_rosout=False, start_parameter_services=False)
        self._string = String
        loop_qos, ready_qos = qos_profile(topics.LOOP_QOS), qos_profile(topics.READY_QOS)
        self.codec = topic_codec(topics.PLANT_OUTPUT, *self.sizes)
        self.cmd_codec = topic_codec(topics.PLANT_COMMAND, *self.sizes)
        self.cmd_pub = self.node.create_publisher(Float64MultiArray, topics.PLANT_COMMAND.name,
                                                  loop_qos)
        self.start_pub = self.node.create_publisher(String, topics.GRAPH_START,
                                                    ready_qos)
        self._subs = [self.node.create_subscription(
            Float64MultiArray, topics.PLANT_OUTPUT.name, self._on_output, loop_qos, raw=True)]
        # The plant waits for every loop node's subscription; the stand-ins live on a
        # node that is never spun, so their copies cost DDS work but no Python callback
        # (at 1 kHz, three spun stand-ins tripled the probe's load and it fell behind).
        self._sink = rclpy.create_node("plant_contract_sink", context=self._ctx,
                                       enable_rosout=False, start_parameter_services=False)
        self._subs += [self._sink.create_subscription(
            Float64MultiArray, topics.PLANT_OUTPUT.name, lambda raw: None, loop_qos, raw=True)
            for _ in range(len(OUTPUT_SUBSCRIBERS) - 1)]
        self._subs.append(self.node.create_subscription(
            String, topics.GRAPH_STATUS, lambda m: self._on_json(self.statuses, m), ready_qos))
        self._subs.append(self.node.create_subscription(
            String, topics.GRAPH_READY, lambda m: self._on_json(self.ready, m), ready_qos))
        self.executor = SingleThreadedExecutor(context=self._ctx)
        self.executor.add_node(self.node)

    def close(self) -> None:
        """Leave the domain."""
        with contextlib.suppress(Exception):
            self.executor.shutdown(timeout_sec=0.1)
            self.node.destroy_node()
            self._sink.destroy_node()
        with contextlib.suppress(Exception):
            self._ctx.try_shutdown()

    # ------------------------------------------------------------ receiving
    def _on_output(self, raw: bytes) -> None:
        t = time.monotonic()
        try:
            k, v = self.codec.decode(raw)
        except WireError as exc:
            self.invalid.append((t, exc.cause))
            return
        if len(self.layouts) < 3:
            with contextlib.suppress(WireError):
                self.layouts.append([d[0] for d in parse(raw)[0]])
        y, u_applied = self.codec.split(v).values()
        if self.sizes == (1, 1):
            self.outputs.append(Output(t, k, float(y[0]), float(u_applied[0])))
        else:
            self.outputs.append(Output(t, k, y.copy(), u_applied.copy()))
        if self.realtime_ts:
            # A realtime controller answers the newest sample, not a backlog: an output
            # that arrived more than half a sample later than the best-seen arrival
            # (relative to the plant's k Ts schedule) is stale; a command for it is late.
            offset = t - k * self.realtime_ts
            self._best_offset = min(self._best_offset, offset)
            if offset - self._best_offset > 0.5 * self.realtime_ts:
                self.stale_outputs += 1
                return
        if self.responder is not None:
            u = self.responder(k)
            if u is not None:
                self.send(k, u)

    @staticmethod
    def _on_json(sink: list[tuple[float, dict[str, Any]]], msg: Any) -> None:
        with contextlib.suppress(ValueError, TypeError):
            data = json.loads(msg.data)
            if isinstance(data, dict):
                sink.append((time.monotonic(), data))

    def lifecycle(self, target: str) -> LifecycleClient:
        """A client of a managed plant's lifecycle services, waiting on this executor."""
        return LifecycleClient(self.node, self.executor, target)

    def spin(self, seconds: float) -> None:
        """Process messages for ``seconds``."""
        self.spin_until(lambda: False, seconds)

    def spin_until(self, pred: Callable[[], bool], timeout: float) -> bool:
        """Process messages until ``pred()`` or ``timeout``; return whether it held."""
        deadline = time.monotonic() + timeout
        while not pred():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(left, 0.02))
        return True

    # ------------------------------------------------------------ sending
    def send(self, k: int, u: Signal) -> None:
        """Publish the command u(k)."""
        self.cmd_pub.publish(self.cmd_codec.encode(k, (u,)))
        self.last_send_t = time.monotonic()
        self.sent[k] = (self.last_send_t, u)

    def send_raw(self, raw: bytes) -> None:
        """Publish an arbitrary serialized Float64MultiArray on plant/command."""
        self.cmd_pub.publish(raw)

    def start(self) -> float:
        """Send graph/start; return when."""
        msg = self._string()
        msg.data = json.dumps({"start": True})
        self.start_pub.publish(msg)
        return time.monotonic()

    def output_for(self, k: int) -> Output | None:
        """The first output of sample ``k``."""
        return next((o for o in reversed(self.outputs) if o.k == k), None)

    def statuses_since(self, t: float) -> list[dict[str, Any]]:
        """Status reports received after ``t``."""
        return [d for tt, d in self.statuses if tt >= t]


def nan_command(k: int, r: int = 1) -> bytes:
    """u(k) = NaN (every one of its r entries), otherwise well formed."""
    return topic_codec(topics.PLANT_COMMAND, 1, r).encode(k, [math.nan] * r)


def short_command(k: int) -> bytes:
    """A command message with no payload (wrong length)."""
    return Codec.of(()).encode(k, ())

