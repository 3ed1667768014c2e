"""plant_hw as a managed node and its one commander, in hardware runs against the rig simulator.

Each test runs the whole graph (``plant: hardware``) against ``neuro-mrac rig-sim``
serving Modbus TCP on loopback, and reads what the actuators received from the
simulator's own state file. Nothing here measures the machine: the sample time (20 ms)
leaves a loaded host slack, and what is asserted is what reached the actuators, the
exit code and what the bag and the summary say.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import PYTHON, Orchestrator, ros_env
from rig import MODBUS, RigSim, free_port, rig_config

from neuro_mrac.bag.reader import read_bag

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
SERVICES = [PYTHON, str(HERE / "ros2_services.py")]
TS = 0.02


def hardware_run(tmp_path, name: str, duration: float, **changes):
    port = free_port()
    cfg = rig_config(tmp_path, MODBUS, name, plant_hw__modbus_port=port,
                     glob__duration=duration, glob__sample_time=TS, **changes)
    return cfg, RigSim(cfg, tmp_path, modbus_port=port)


class Shell:
    """``ros2_services.py shell``: one process answering command after command."""

    def __init__(self, domain: int) -> None:
        self.proc = subprocess.Popen([*SERVICES, "shell"], env=ros_env(domain),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)
        assert json.loads(self.proc.stdout.readline() or "{}").get("ready"), \
            self.proc.stderr.read()

    def __call__(self, line: str) -> dict:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = self.proc.stdout.readline()
        assert answer, self.proc.stderr.read()[-2000:]
        return json.loads(answer)

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(20)


def driven_after(state: dict, t: float) -> list[dict]:
    """What the actuators received after ``t`` that is not their safe value."""
    safe = {k: v for k, v in state["actuators"].items()} if state["safe"] else None
    return [h for h in state["history"] if h["t"] > t
            and (safe is None or h["value"] != safe.get(h["name"]))]


def wait_for(pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while True:
        got = pred()
        if got:
            return got
        assert time.monotonic() < deadline, f"waited {timeout:g} s for {what}"
        time.sleep(0.05)


def test_deactivate_mid_run_writes_the_safe_state_and_activate_resumes(domain, tmp_path):
    """`ros2 lifecycle set /plant_hw deactivate` mid-run: safe at the rig, commands ignored.

    The run goes on reading the rig (y published with u_applied = safe_command) until
    `activate`, after which the controller's commands reach the actuators again; the
    run is then not ok, its reason naming the deactivation, and the bag holds the
    transitions.
    """
    cfg, rig = hardware_run(tmp_path, "deactivate", 12.0)
    ros2 = Shell(domain)
    try:
        o = Orchestrator([cfg], domain, tmp_path)
        o.wait_started()
        wait_for(lambda: not rig.state()["safe"], 20, "the controller to drive the pumps")
        assert ros2("lifecycle get /plant_hw") == {"label": "active"}
        t_off = time.monotonic()
        assert ros2("lifecycle set /plant_hw deactivate") == {"success": True}
        off = wait_for(lambda: (lambda s: s if s["safe"] and s["safe_since"] >= t_off
                                else None)(rig.state()), 5, "the safe state at the rig")
        assert ros2("lifecycle get /plant_hw") == {"label": "inactive"}
        time.sleep(1.0)      # commands keep coming from the controller: none may get through
        held = rig.state()
        assert held["safe"] and not driven_after(held, off["safe_since"]), held["history"][-5:]
        t_on = time.monotonic()
        assert ros2("lifecycle set /plant_hw activate") == {"success": True}
        wait_for(lambda: not rig.state()["safe"], 10, "commands to reach the pumps again")
        rc = o.wait(120)
    finally:
        ros2.close()
        end = rig.stop()
    s = o.summary()
    assert rc == 1, o.stderr
    assert any(r.startswith("plant_hw deactivated 1 time(s) during the run") for r in
               s["reasons"]), s["reasons"]
    assert end["safe"]          # the run's end (and the final deactivate) left the pumps off
    lc = s["node_stats"]["plant_hw"]["lifecycle"]
    names = [(t["transition"], t["ok"]) for t in lc["transitions"]]
    assert names == [("configure", True), ("activate", True), ("deactivate", True),
                     ("activate", True), ("deactivate", True)], names
    k_off, k_on = lc["transitions"][2]["k"], lc["transitions"][3]["k"]
    print(f"deactivate: safe at the rig {off['safe_since'] - lc['transitions'][2]['t']:.3f} s "
          f"after the transition (request to answer and back: "
          f"{off['safe_since'] - t_off:.3f} s)")
    assert 0 <= k_off < k_on and 0.9 < lc["inactive_s"] < t_on - t_off + 2.0, lc
    dropped = s["node_stats"]["plant_hw"]["dropped"].get("plant/command", {})
    assert dropped.get("inactive", 0) > 0, dropped
    # the bag: u_applied is the safe command while inactive, and the events are there
    bag = read_bag(s["bag"])
    out = bag.topic("plant/output")
    ks, ua = np.asarray(out.k), np.asarray(out.column("u_applied"))
    inactive = (ks > k_off + 1) & (ks <= k_on)
    assert inactive.sum() > 10 and np.all(ua[inactive] == 0.0), ua[inactive][:10]
    events = [json.loads(t) for _, t in bag.strings["/graph/status"]]
    recorded = [(e["transition"], e["k"]) for e in events if e.get("event") == "lifecycle"]
    assert ("deactivate", k_off) in recorded and ("activate", k_on) in recorded, recorded


INTRUDER = str(Path(__file__).resolve().parent / "intruder.py")


def test_a_second_publisher_on_plant_command_is_refused_safe_and_named(domain, tmp_path):
    """A process publishing plant/command during a hardware run: safe state, exit 1, named.

    Its commands (7.77 V, valid and in range) never reach the pumps: every message is
    checked against the commander's GID, and the publisher is seen as it appears.
    """
    cfg, rig = hardware_run(tmp_path, "intruder", 20.0)
    intruder = None
    try:
        o = Orchestrator([cfg], domain, tmp_path)
        o.wait_started()
        wait_for(lambda: not rig.state()["safe"], 20, "the controller to drive the pumps")
        t_in = time.monotonic()
        intruder = subprocess.Popen([PYTHON, INTRUDER, "30"], env=ros_env(domain),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, start_new_session=True)
        rc = o.wait(120)
        t_end = time.monotonic()
    finally:
        iout = ""
        if intruder is not None:
            if intruder.poll() is None:
                os.killpg(intruder.pid, signal.SIGINT)
            iout = intruder.communicate(timeout=10)[0]
        state = rig.stop()
    s = o.summary()
    assert rc == 1, o.stderr
    failure = s["failure"]
    assert failure.startswith("plant_hw: ") and "second publisher on plant/command" in failure
    assert "/intruder" in failure and "only /controller may command" in failure, failure
    assert "\n" not in failure
    stats = s["node_stats"]["plant_hw"]
    assert stats["commander"]["commander"] == "/controller"
    assert stats["commander"]["intruders"] == ["/intruder"], stats["commander"]
    # the pumps went safe once the intruder was seen, and none of its commands got through
    assert state["safe"] and t_in <= state["safe_since"] <= t_end, state
    assert not [h for h in state["history"] if abs(h["value"] - 7.77) < 1e-6], \
        state["history"][-10:]
    first = float(iout.split("PUBLISHING", 1)[1].split()[0])
    print(f"intruder: the rig safe {state['safe_since'] - first:.3f} s after its first "
          f"message, {stats['commander']['rejected']} of its messages dropped")
    assert s["samples"] < s["samples_expected"]


@pytest.mark.parametrize("launcher", [["plant_hw"], ["container", "plant_hw"]],
                         ids=["own", "composed"])
def test_plant_hw_started_by_hand_stays_on_this_host_and_reports_unconfigured(launcher, domain,
                                                                              tmp_path):
    """`ros2 run neuro_mrac plant_hw` with no discovery setting: localhost only, on /diagnostics.

    Started as a user would (the launcher, the params file, no ROS_AUTOMATIC_DISCOVERY_RANGE
    in its environment), the node comes up unconfigured (no device opened: no rig runs
    here) and says so, with the discovery range it took, on /diagnostics; hosted in a
    container (`ros2 run neuro_mrac container plant_hw`), the same, through the
    container's lifecycle services.
    """
    port = free_port()
    cfg = rig_config(tmp_path, MODBUS, "by_hand", plant_hw__modbus_port=port)
    env = ros_env(domain)
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")
    exe = Path(sys.prefix) / "lib" / "neuro_mrac" / launcher[0]
    plant = subprocess.Popen([str(exe), *launcher[1:], "--ros-args", "--params-file", str(cfg)],
                             env=env,
                             cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
    ros2 = Shell(domain)
    try:
        got = subprocess.run([*SERVICES, "echo", "/diagnostics", "--count", "1"],
                             env=ros_env(domain), capture_output=True, text=True, timeout=120)
        state = ros2("lifecycle get /plant_hw")
        refused = ros2("lifecycle set /plant_hw configure")
    finally:
        ros2.close()
        os.killpg(plant.pid, signal.SIGINT)
        out, err = plant.communicate(timeout=20)
    assert got.returncode == 0, got.stderr[-2000:]
    status = json.loads(got.stdout.splitlines()[0])
    assert status["name"] == "plant_hw: device" and status["level"] == 0, status
    assert status["values"]["discovery"] == "LOCALHOST", status
    assert status["values"]["lifecycle"] == "unconfigured", status
    assert status["hardware_id"] == f"modbus tcp 127.0.0.1:{port}", status
    assert state == {"label": "unconfigured"}
    # no device listens there: configure fails, the node says why and stays unconfigured
    assert refused == {"success": False}
    assert f"configure: driver modbus: open failed: cannot connect to 127.0.0.1:{port}" in err
    assert plant.returncode == 0, err
