"""/diagnostics and /rosout from a running graph, read as rqt_robot_monitor and rqt_console do.

A listener process subscribes to both (diagnostic_msgs/DiagnosticArray,
rcl_interfaces/Log) before the run starts and prints what it gets, one JSON line each.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time

import pytest
from conftest import PYTHON, Orchestrator, find_config, node_pid, ros_env

from neuro_mrac import registry

pytestmark = pytest.mark.ros

LISTENER = """
import json, signal, sys, time, rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("diagnostics_listener", enable_rosout=False)
def diag(msg):
    for st in msg.status:
        print(json.dumps({"t": time.monotonic(), "diag": st.name, "level": st.level[0],
                          "message": st.message, "hardware_id": st.hardware_id,
                          "values": {kv.key: kv.value for kv in st.values}}), flush=True)
def log(msg):
    print(json.dumps({"t": time.monotonic(), "log": msg.name, "level": msg.level,
                      "msg": msg.msg}), flush=True)
node.create_subscription(DiagnosticArray, "/diagnostics", diag, 100)
# as rcl offers /rosout (transient local, 1000 deep): a line from before the match too
node.create_subscription(Log, "/rosout", log, QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL))
print(json.dumps({"listening": True}), flush=True)
while not stop:
    rclpy.spin_once(node, timeout_sec=0.05)
"""


class Listener:
    """The listener process; ``lines`` fills as it prints."""

    def __init__(self, domain: int) -> None:
        self.proc = subprocess.Popen([PYTHON, "-c", LISTENER], env=ros_env(domain),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, start_new_session=True)
        self.lines: list[dict] = []
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + 30
        while not self.lines:
            assert time.monotonic() < deadline and self.proc.poll() is None, \
                self.proc.stderr.read()
            time.sleep(0.02)

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(json.loads(line))

    def diagnostics(self, name: str | None = None) -> list[dict]:
        return [m for m in self.lines if "diag" in m and (name is None or m["diag"] == name)]

    def logs(self) -> list[dict]:
        return [m for m in self.lines if "log" in m]

    def wait(self, pred, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < deadline, f"waited {timeout:g} s for {what}"
            time.sleep(0.05)

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            self.proc.wait(10)


def test_every_node_reports_on_diagnostics_and_logs_on_rosout(domain, tmp_path):
    """OK while running, ERROR from the plant while the controller is frozen, OK again.

    The controller is stopped (SIGSTOP) for 1.5 s: the plant's watchdog (0.5 s) engages,
    which /diagnostics reports as ERROR within its 1 s period, and the nodes waiting
    past their stall_timeout (2 s, not reached here) would say WARN; after SIGCONT the
    watchdog releases and the plant reports OK again. The node's log lines (the
    watchdog's warning among them) reach /rosout.
    """
    listener = Listener(domain)
    try:
        o = Orchestrator([find_config("example1"), "--duration", 30, "--no-bag"], domain,
                         tmp_path)
        o.wait_started()
        names = [f"{n}: loop" for n in registry.LOOP_NODES]
        listener.wait(lambda: all(any(m["level"] == 0 for m in listener.diagnostics(n))
                                  for n in names), 30, "an OK status from every loop node")
        # the status sent once a second may still be the one from before graph/start
        running = lambda: [m for m in listener.diagnostics("plant_sim: loop")  # noqa: E731
                           if m["message"].startswith("running, sample ")]
        listener.wait(running, 30, "the plant's status of a running sample")
        plant = running()[-1]
        assert {"sample", "samples", "deadline_misses", "watchdog", "received",
                "published"} <= set(plant["values"]), plant
        assert plant["message"].startswith("running, sample "), plant
        pid = node_pid(domain, "controller")
        t_stop = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        try:
            listener.wait(lambda: any(m["level"] == 2 and m["t"] > t_stop for m in
                                      listener.diagnostics("plant_sim: loop")), 10,
                          "an ERROR status from the plant")
        finally:
            os.kill(pid, signal.SIGCONT)
        t_cont = time.monotonic()
        error = next(m for m in listener.diagnostics("plant_sim: loop")
                     if m["level"] == 2 and m["t"] > t_stop)
        assert "watchdog engaged" in error["message"], error
        assert error["values"]["watchdog"] == "engaged", error
        listener.wait(lambda: any(m["level"] == 0 and m["t"] > t_cont for m in
                                  listener.diagnostics("plant_sim: loop")), 10,
                      "an OK status from the plant after SIGCONT")
        print("ERROR seen after %.2f s of the stop" % (error["t"] - t_stop))
        os.killpg(o.proc.pid, signal.SIGINT)
        assert o.wait(60) == 130, o.stderr
        listener.wait(lambda: any("watchdog" in m["msg"] for m in listener.logs()), 5,
                      "the watchdog's log line on /rosout")
    finally:
        listener.close()
    logs = listener.logs()
    watchdog = [m for m in logs if m["log"] == "plant_sim" and "watchdog: no valid" in m["msg"]]
    assert watchdog and watchdog[0]["level"] == 30, logs[-10:]   # rcl_interfaces Log WARN
    assert any(m["log"] == "plant_sim" and "stopping: applied safe_command" in m["msg"]
               for m in logs), [m["msg"] for m in logs][-20:]
    # each node's status is ~1 Hz: over the run, about one a second each
    for n in names:
        got = listener.diagnostics(n)
        span = got[-1]["t"] - got[0]["t"]
        assert len(got) >= 2 and 0.5 <= (len(got) - 1) / max(span, 1e-9) <= 2.0, (n, len(got),
                                                                                    span)


def test_rosout_false_keeps_the_log_lines_off_rosout(domain, tmp_path):
    """orchestrator rosout: false starts every node with --disable-rosout-logs."""
    listener = Listener(domain)
    try:
        # 3 s of samples: longer than a /diagnostics period (1 s) on any host; a 0.5 s
        # run could end before the controller's first report
        rc = Orchestrator([find_config("example1"), "--duration", 3.0, "--no-bag", "-p",
                           "rosout:=false"], domain, tmp_path).wait(90)
        time.sleep(0.5)
    finally:
        listener.close()
    assert rc == 0
    assert not listener.logs(), listener.logs()[:5]
    assert listener.diagnostics("controller: loop")   # /diagnostics is not a log


def test_composed_nodes_report_on_diagnostics_and_log_on_rosout(domain, tmp_path):
    """`--compose`: every loop node hosted in one container still has its own status on
    /diagnostics (about once a second) and its own name on its /rosout lines."""
    listener = Listener(domain)
    try:
        # 20 s of samples: composed, several seconds of wall time even on a quiet host
        rc = Orchestrator([find_config("example1"), "--duration", 20, "--no-bag", "--compose"],
                          domain, tmp_path).wait(180)
        listener.wait(lambda: any("stopping: applied safe_command" in m["msg"]
                                  for m in listener.logs()), 5, "the plant's last log line")
    finally:
        listener.close()
    assert rc == 0
    names = [f"{n}: loop" for n in registry.LOOP_NODES]
    for n in names:
        got = listener.diagnostics(n)
        assert len(got) >= 2 and any(m["level"] == 0 for m in got), (n, got[-1:])
    assert any(m["message"].startswith("running, sample ")
               for m in listener.diagnostics("plant_sim: loop"))
    logs = listener.logs()
    assert any(m["log"] == "plant_sim" and "stopping: applied safe_command" in m["msg"]
               for m in logs), [m["msg"] for m in logs][-20:]
    # the controller's warm-up choices, logged by its own node inside the container
    assert any(m["log"] == "controller" for m in logs), sorted({m["log"] for m in logs})
