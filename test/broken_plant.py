"""A plant node that breaks the plant contract on purpose, for the contract test.

A plain rclpy lockstep plant (y(k+1) = y(k) + 0.01 u(k)) that handshakes, starts
and steps correctly, but has no watchdog and says nothing at shutdown; with
``--nan`` it also publishes NaN outputs from sample 10 on.

    python test/broken_plant.py [--nan]
"""

from __future__ import annotations

import json
import math
import signal
import sys

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

LOOP = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def main() -> None:
    """Run until SIGINT/SIGTERM."""
    nan = "--nan" in sys.argv
    rclpy.init()
    node = rclpy.create_node("broken_plant")
    state = {"k": 0, "y": 0.0, "u": 0.0, "started": False, "stop": False}
    out = node.create_publisher(Float64MultiArray, "plant/output", LOOP)
    status = node.create_publisher(String, "graph/status", LATCHED)
    ready = node.create_publisher(String, "graph/ready", LATCHED)

    def emit() -> None:
        y = math.nan if nan and state["k"] >= 10 else state["y"]
        msg = Float64MultiArray(data=[float(state["k"]), y, state["u"]])
        msg.layout.dim = [MultiArrayDimension(label=n, size=1, stride=1)
                          for n in ("k", "y", "u_applied")]
        out.publish(msg)

    def on_start(_: String) -> None:
        if not state["started"]:
            state["started"] = True
            emit()

    def on_command(msg: Float64MultiArray) -> None:
        if len(msg.data) != 2 or not state["started"] or int(msg.data[0]) != state["k"]:
            return
        u = float(msg.data[1])
        if not math.isfinite(u):
            return
        state["u"] = min(10.0, max(-10.0, u))   # clamps, but never falls back to safe
        state["y"] += 0.01 * state["u"]
        state["k"] += 1
        emit()

    def report() -> None:
        rep = {"node": "broken_plant", "ready": True, "pubs": {"plant/output":
               out.get_subscription_count()}, "subs": {"plant/command": 1}}
        ready.publish(String(data=json.dumps(rep)))
        status.publish(String(data=json.dumps(
            {"node": "broken_plant", "k": state["k"], "samples": 10**6, "done": False,
             "u_applied": state["u"], "watchdog": False, "safe": False})))

    node.create_subscription(String, "graph/start", on_start, LATCHED)
    node.create_subscription(Float64MultiArray, "plant/command", on_command, LOOP)
    node.create_timer(0.2, report)
    signal.signal(signal.SIGINT, lambda *_: state.update(stop=True))
    signal.signal(signal.SIGTERM, lambda *_: state.update(stop=True))
    while not state["stop"]:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
