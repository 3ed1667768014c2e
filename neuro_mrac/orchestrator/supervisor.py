"""The orchestrator's own rclpy node: readiness reports, the plant's status, the go signal.

It takes ``graph/ready`` and ``graph/status`` (std_msgs/String, one JSON object
each), publishes ``graph/start``, and, when the run captures the trajectory live,
subscribes to the loop topics raw. One wait set, spun by the run's own loop; rclpy is
imported only here and only when the node opens (the package imports without ROS).

Its parameters are the config's ``orchestrator`` section, read-only but for the dynamic
ones (``deadline_miss_budget``): ``ros2 param set /neuro_mrac_run deadline_miss_budget
0.05`` is checked as a config value is, judges the run from then on, and is recorded
as an event on ``graph/status``. Its parameter services sit in the same wait set and
are answered there (no executor: it would take the supervisory messages too).
"""

from __future__ import annotations

import contextlib
import faulthandler
import json
import sys
import threading
from typing import Any

from neuro_mrac import topics
from neuro_mrac.core.config import check_value
from neuro_mrac.core.schema import SCHEMA, ConfigError
from neuro_mrac.nodes.discovery import discovered_subscribers
from neuro_mrac.nodes.lifecycle import LifecycleClient
from neuro_mrac.nodes.middleware import use_middleware_profile
from neuro_mrac.nodes.parameters import descriptor, event, node_class
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.orchestrator.capture import CAPTURE_TOPICS, LiveCapture

__all__ = ["NODE_NAME", "ROS_SHUTDOWN_S", "Supervisor"]

ROS_SHUTDOWN_S = 5.0            # the orchestrator's own node and context
NODE_NAME = "neuro_mrac_run"
SECTION = "orchestrator"


class Supervisor:
    """One rclpy node on the run's domain; ``open`` joins it, ``shutdown`` leaves."""

    def __init__(self, capture: LiveCapture | None,
                 params: dict[str, Any] | None = None) -> None:
        self.capture = capture
        self.params = dict(params or {})   # the orchestrator section, as it stands now
        self._pending: dict[str, Any] = {}
        self.reports: dict[str, dict[str, Any]] = {}   # node -> its last graph/ready report
        self.status: dict[str, Any] | None = None      # the plant's last graph/status
        self.events: list[dict[str, Any]] = []         # graph/status events, as they came
        self.node: Any = None
        self._ctx: Any = None
        self._ws: Any = None
        self.shutdown_stuck = False   # the bounded middleware shutdown timed out
        self._clients: Any = None     # (node, executor) of the lifecycle clients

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
        from rclpy.node import Node
        node = node_class(Node)(NODE_NAME, context=self._ctx, enable_rosout=False)
        self.node = node
        for name, spec in SCHEMA[SECTION].items():
            if name in self.params:
                node.declare_parameter(name, self.params[name], descriptor(name, spec))
        node.add_on_set_parameters_callback(self._on_set)
        self._string, self._f64 = String, Float64MultiArray
        ready_qos = qos_profile(topics.READY_QOS)
        self.start_pub = node.create_publisher(String, topics.GRAPH_START, ready_qos)
        self.status_pub = node.create_publisher(String, topics.GRAPH_STATUS, ready_qos)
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
        self.services = list(node.services)
        self._ws = _rclpy.WaitSet(len(self.control) + len(self.data), 0, 0, 0,
                                  len(self.services), 0, self._ctx.handle)

    def shutdown(self) -> None:
        """Destroy the node and the context, waiting for it at most ROS_SHUTDOWN_S."""
        def shutdown() -> None:
            self._ws = None   # the wait set first: it holds the context
            clients = getattr(self, "_clients", None)
            if clients is not None:
                with contextlib.suppress(Exception):
                    clients[1].shutdown(timeout_sec=0.1)
                    clients[0].destroy_node()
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

    def lifecycle(self, target: str) -> LifecycleClient:
        """A client of ``target``'s lifecycle services.

        On a node of its own, spun only by the client's calls, so that no supervisory
        message is taken there.
        """
        if self._clients is None:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
            node = rclpy.create_node(f"{NODE_NAME}_lifecycle", context=self._ctx,
                                     enable_rosout=False, start_parameter_services=False)
            executor = SingleThreadedExecutor(context=self._ctx)
            executor.add_node(node)
            self._clients = (node, executor)
        return LifecycleClient(*self._clients, target)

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
        for srv in self.services:
            ws.add_service(srv.handle)
        ws.wait(int(max(0.0, timeout_s) * 1e9))
        requests = ws.get_ready_entities("service")
        if requests:
            self._serve(requests)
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

    def _serve(self, ready: list[int]) -> None:
        """Answer the parameter requests that are waiting (what an executor would do)."""
        for srv in self.services:
            if srv.handle.pointer not in ready:
                continue
            got = srv.handle.service_take_request(srv.srv_type.Request)
            if got is None or got[1] is None:
                continue
            request, header = got
            srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        k = int((self.status or {}).get("k", -1)) + 1
        for name, new in self._pending.items():
            self.events.append(event(NODE_NAME, k, name, self.params[name], new))
            self.params[name] = new
            msg = self._string()
            msg.data = json.dumps(self.events[-1])
            self.status_pub.publish(msg)
        self._pending.clear()

    def _on_set(self, parameters: list[Any]) -> Any:
        """A ``ros2 param set`` of a dynamic orchestrator parameter, checked against SCHEMA."""
        from rcl_interfaces.msg import SetParametersResult
        accepted = {}
        for p in parameters:
            spec = SCHEMA[SECTION].get(p.name)
            if spec is None or not spec.dynamic:
                continue   # rclpy's own (use_sim_time); read-only ones are refused earlier
            try:
                accepted[p.name] = check_value(SECTION, p.name, spec, p.value)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        self._pending.update(accepted)
        return SetParametersResult(successful=True)

    def _on_ready(self, data: dict[str, Any]) -> None:
        name = data.get("node")
        if isinstance(name, str):
            self.reports[name.rsplit("/", 1)[-1]] = data

    def _on_status(self, data: dict[str, Any]) -> None:
        if topics.STATUS_EVENT_KEY in data:   # a parameter change, a transition: no progress
            if data.get("node") != NODE_NAME:    # our own come back: kept when sent
                self.events.append(data)
            return
        if self.status is None or data.get("done") or not self.status.get("done"):
            self.status = data

    def send_start(self, samples: int) -> None:
        """Publish ``graph/start``: the plant publishes y(0) when it arrives."""
        msg = self._string()
        msg.data = json.dumps({"start": True, "samples": samples})
        self.start_pub.publish(msg)
