"""The orchestrator's own rclpy node: readiness reports, the plant's status, the go signal.

It takes ``graph/ready`` and ``graph/status`` (std_msgs/String, one JSON object
each), publishes ``graph/start``, and, when the run captures the trajectory live,
subscribes to the loop topics raw. One wait set, spun by the run's own loop; rclpy is
imported only here and only when the node opens (the package imports without ROS).
"""

from __future__ import annotations

import contextlib
import faulthandler
import json
import sys
import threading
from typing import Any

from neuro_mrac import topics
from neuro_mrac.nodes.discovery import discovered_subscribers
from neuro_mrac.nodes.middleware import use_middleware_profile
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.orchestrator.capture import CAPTURE_TOPICS, LiveCapture

__all__ = ["ROS_SHUTDOWN_S", "Supervisor"]

ROS_SHUTDOWN_S = 5.0            # the orchestrator's own node and context


class Supervisor:
    """One rclpy node on the run's domain; ``open`` joins it, ``shutdown`` leaves."""

    def __init__(self, capture: LiveCapture | None) -> None:
        self.capture = capture
        self.reports: dict[str, dict[str, Any]] = {}   # node -> its last graph/ready report
        self.status: dict[str, Any] | None = None      # the plant's last graph/status
        self.node: Any = None
        self._ctx: Any = None
        self._ws: Any = None
        self.shutdown_stuck = False   # the bounded middleware shutdown timed out

    def open(self, domain: int) -> None:
        """Join ``domain``: the node, its publisher, its subscriptions, the wait set."""
        import rclpy
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray, String

        use_middleware_profile()   # the nodes' Fast DDS settings (nodes.middleware)
        self._ctx = rclpy.context.Context()
        rclpy.init(args=[], context=self._ctx, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("neuro_mrac_run", context=self._ctx, enable_rosout=False,
                                 start_parameter_services=False)
        self.node = node
        self._string, self._f64 = String, Float64MultiArray
        ready_qos = qos_profile(topics.READY_QOS)
        self.start_pub = node.create_publisher(String, topics.GRAPH_START, ready_qos)
        self.control = [
            (node.create_subscription(String, topics.GRAPH_READY, lambda m: None, ready_qos),
             self._on_ready),
            (node.create_subscription(String, topics.GRAPH_STATUS, lambda m: None, ready_qos),
             self._on_status),
        ]
        self.data: list[tuple[Any, str]] = []
        if self.capture is not None:
            loop_qos = qos_profile(dict(topics.LOOP_QOS, depth=1000))
            for t in CAPTURE_TOPICS:
                sub = node.create_subscription(Float64MultiArray, t.name, lambda m: None,
                                               loop_qos, raw=True)
                self.data.append((sub, t.name))
        self._ws = _rclpy.WaitSet(len(self.control) + len(self.data), 0, 0, 0, 0, 0,
                                  self._ctx.handle)

    def shutdown(self) -> None:
        """Destroy the node and the context, waiting for it at most ROS_SHUTDOWN_S."""
        def shutdown() -> None:
            self._ws = None   # the wait set first: it holds the context
            node = getattr(self, "node", None)
            if node is not None:
                with contextlib.suppress(Exception):
                    node.destroy_node()
            ctx = getattr(self, "_ctx", None)
            if ctx is not None:
                with contextlib.suppress(Exception):
                    ctx.try_shutdown()

        worker = threading.Thread(target=shutdown, name="ros-shutdown", daemon=True)
        worker.start()
        worker.join(ROS_SHUTDOWN_S)
        if worker.is_alive():
            self.shutdown_stuck = True
            print(f"neuro-mrac run: the middleware did not shut down within {ROS_SHUTDOWN_S:g} "
                  "s; going on without it (every thread's stack follows)", file=sys.stderr,
                  flush=True)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)

    def discovered(self, topic: str) -> tuple[int, set[str]] | None:
        """Subscriptions discovery shows on ``topic`` (None before the node is open)."""
        return None if self.node is None else discovered_subscribers(self.node, topic)

    def spin_for(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for messages and take everything ready."""
        ws = self._ws
        ws.clear_entities()
        for sub, _ in self.control:
            ws.add_subscription(sub.handle)
        for sub, _ in self.data:
            ws.add_subscription(sub.handle)
        ws.wait(int(max(0.0, timeout_s) * 1e9))
        ready = ws.get_ready_entities("subscription")
        if not ready:
            return
        for sub, name in self.data:
            if sub.handle.pointer in ready:
                while (got := sub.handle.take_message(self._f64, True)) is not None:
                    self.capture.add(name, got[0])
        for sub, cb in self.control:
            if sub.handle.pointer in ready:
                while (got := sub.handle.take_message(self._string, False)) is not None:
                    with contextlib.suppress(ValueError, TypeError):
                        data = json.loads(got[0].data)
                        if isinstance(data, dict):
                            cb(data)

    def _on_ready(self, data: dict[str, Any]) -> None:
        name = data.get("node")
        if isinstance(name, str):
            self.reports[name.rsplit("/", 1)[-1]] = data

    def _on_status(self, data: dict[str, Any]) -> None:
        if self.status is None or data.get("done") or not self.status.get("done"):
            self.status = data

    def send_start(self, samples: int) -> None:
        """Publish ``graph/start``: the plant publishes y(0) when it arrives."""
        msg = self._string()
        msg.data = json.dumps({"start": True, "samples": samples})
        self.start_pub.publish(msg)
