"""Two "hosts": two network namespaces, and what the config's discovery lets across.

The namespaces are joined by a veth pair with addresses used only inside them
(10.231.0.1/30, 10.231.0.2/30). Fast DDS runs UDPv4 only on the "other host" (no
shared memory: both namespaces share /dev/shm, and shared memory is not what would
carry the traffic between two real hosts).

* The graph spans the hosts: the plant (``plant_sim``, started as a hardware driver
  would be) runs in nsA; ``neuro-mrac run`` with ``plant: external`` and ``discovery:
  subnet`` in nsB. The run must complete and its bag hold every sample, and no node
  maps a Fast DDS segment.
* A hardware run in nsB (plant_hw against the rig simulator there) and a process in
  nsA publishing ``plant/command``: with the default ``discovery: localhost`` the
  intruder never reaches the plant (it matches no subscriber, the run is not failed
  by it); with ``discovery: subnet`` it does, and plant_hw puts the rig in its safe
  state and fails the run, naming it.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIGS, ros_env
from rig import MODBUS, RigSim, free_port, rig_config

from neuro_mrac.bag.reader import read_bag
from neuro_mrac.orchestrator import shm_files_of

pytestmark = pytest.mark.ros

ADDR_A, ADDR_B = "10.231.0.1", "10.231.0.2"
PLANT = Path(sys.prefix) / "lib" / "neuro_mrac" / "plant_sim"   # the installed launcher


def ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


def link_settled(ns: str, dev: str) -> bool:
    """The link is up with carrier and none of its addresses is tentative."""
    link = ip("-n", ns, "-o", "link", "show", "dev", dev).stdout
    addrs = ip("-n", ns, "-o", "addr", "show", "dev", dev).stdout
    return "LOWER_UP" in link and "state UP" in link and "tentative" not in addrs \
        and "inet " in addrs


@pytest.fixture
def netns():
    """Two namespaces joined by a veth pair; removed afterwards whatever happens."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (ip)")
    tag = uuid.uuid4().hex[:6]
    a, b = f"nmA{tag}", f"nmB{tag}"
    va, vb = f"vA{tag}", f"vB{tag}"
    try:
        r = ip("netns", "add", a)
        if r.returncode != 0:
            pytest.skip(f"cannot create a network namespace: {r.stderr.strip()}")
        steps = [("netns", "add", b),
                 ("link", "add", va, "type", "veth", "peer", "name", vb),
                 ("link", "set", va, "netns", a), ("link", "set", vb, "netns", b),
                 ("-n", a, "addr", "add", f"{ADDR_A}/30", "dev", va),
                 ("-n", b, "addr", "add", f"{ADDR_B}/30", "dev", vb),
                 ("-n", a, "link", "set", "lo", "up"), ("-n", b, "link", "set", "lo", "up"),
                 ("-n", a, "link", "set", va, "up"), ("-n", b, "link", "set", vb, "up")]
        for step in steps:
            r = ip(*step)
            if r.returncode != 0:
                pytest.skip(f"ip {' '.join(step)}: {r.stderr.strip()}")
        ping = subprocess.run(["ip", "netns", "exec", b, "ping", "-c", "1", "-W", "2", ADDR_A],
                              capture_output=True, text=True, timeout=10)
        if ping.returncode != 0 and shutil.which("ping"):
            pytest.skip(f"the veth link does not carry traffic: {ping.stdout}{ping.stderr}")
        # Nodes started while a veth end was still coming up never discovered each other:
        # wait until both ends have carrier and their addresses are no longer tentative.
        deadline = time.monotonic() + 10
        while not all(link_settled(ns, dev) for ns, dev in ((a, va), (b, vb))):
            if time.monotonic() > deadline:
                pytest.skip("the veth pair never came up")
            time.sleep(0.05)
        yield a, b
    finally:
        ip("netns", "del", a)
        ip("netns", "del", b)


def test_plant_on_another_host(netns, safety_domain, tmp_path):
    ns_a, ns_b = netns
    raw = yaml.safe_load((CONFIGS / "example5_rig.yaml").read_text())
    raw["/**"]["ros__parameters"]["duration"] = 0.5
    raw["plant_sim"]["ros__parameters"]["watchdog_timeout"] = 1.0
    raw["orchestrator"]["ros__parameters"].update(plant="external", discovery="subnet",
                                                   ready_timeout=30.0)
    cfg = tmp_path / "two_host.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    env = ros_env(safety_domain, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    # The "other host" offers UDP only, as a separate machine would: shared memory
    # (one /dev/shm for both namespaces here) cannot carry the plant link. The graph
    # keeps its default transports, so its own links stay local as on one host.
    plant_env = dict(env, FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    plant = subprocess.Popen(["ip", "netns", "exec", ns_a, str(PLANT), "--ros-args",
                              "--params-file", str(cfg)], cwd=tmp_path, env=plant_env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        run = subprocess.Popen(["ip", "netns", "exec", ns_b, sys.executable, "-m",
                                "neuro_mrac.cli", "run", str(cfg), "--domain-id",
                                str(safety_domain), "--quiet", "--json", "-"],
                               cwd=tmp_path, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
        # while it runs: the plant maps no Fast DDS shared-memory segment (UDP carries it)
        shm = set()
        deadline = time.monotonic() + 60
        while run.poll() is None and time.monotonic() < deadline:
            shm |= shm_files_of(plant.pid)
            time.sleep(0.3)
        out, err = run.communicate(timeout=30)
        assert run.returncode == 0, err + out[-3000:]
        assert not shm, shm
        import json
        s = json.loads(out[out.index("{"):])
        assert s["ok"] and s["samples"] == s["samples_expected"] == 500, s["failure"]
        assert "plant_sim" not in s["pids"]          # the plant was not started by the run
        # the bag is complete: every sample of every loop topic, by both readers
        bag = read_bag(s["bag"])
        for t in ("plant/output", "plant/command", "reference", "augmented_output",
                  "identifier/weights", "sensitivity", "controller/status"):
            assert np.array_equal(np.sort(bag.topic(t).k), np.arange(500)), t
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
        with AnyReader([Path(s["bag"])],
                       default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/plant/output"] == counts["/plant/command"] == 500, counts
        ko, ua = bag.topic("plant/output").k, bag.topic("plant/output").column("u_applied")
        kc, u = bag.topic("plant/command").k, bag.topic("plant/command").column("u")
        assert np.array_equal(ua[np.argsort(ko)][1:], u[np.argsort(kc)][:-1])
    finally:
        with_pg = [p for p in (plant,) if p.poll() is None]
        for p in with_pg:
            os.killpg(p.pid, signal.SIGINT)
        for p in with_pg:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
    _, perr = plant.communicate(timeout=10)
    assert "stopping: applied safe_command = 0" in perr, perr[-2000:]


INTRUDER = str(Path(__file__).resolve().parent / "intruder.py")


@pytest.mark.parametrize("discovery", ["localhost", "subnet"])
def test_an_intruder_on_another_host_reaches_the_plant_only_with_subnet_discovery(
        netns, safety_domain, tmp_path, discovery):
    ns_a, ns_b = netns
    port = free_port()
    cfg = rig_config(tmp_path, MODBUS, f"hw_{discovery}", plant_hw__modbus_port=port,
                     glob__duration=4.0, glob__sample_time=0.02,
                     orchestrator__discovery=discovery, orchestrator__ready_timeout=30.0)
    env = ros_env(safety_domain, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    rig = RigSim(cfg, tmp_path, modbus_port=port, wrap=("ip", "netns", "exec", ns_b))
    intruder = subprocess.Popen(["ip", "netns", "exec", ns_a, sys.executable, INTRUDER,
                                 "60"], env=dict(env, FASTDDS_BUILTIN_TRANSPORTS="UDPv4"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
    try:
        # the run's discovery comes from the config, whatever its environment says
        run = subprocess.run(["ip", "netns", "exec", ns_b, sys.executable, "-m",
                              "neuro_mrac.cli", "run", str(cfg), "--domain-id",
                              str(safety_domain), "--quiet", "--json", "-"], cwd=tmp_path,
                             env=env, capture_output=True, text=True, timeout=180)
    finally:
        os.killpg(intruder.pid, signal.SIGINT)
        iout, ierr = intruder.communicate(timeout=20)
        state = rig.stop()
    import json
    s = json.loads(run.stdout[run.stdout.index("{"):])
    commander = s["node_stats"]["plant_hw"]["commander"]
    if discovery == "localhost":
        # nothing of the other host reaches the graph: the run ends on its own terms
        assert s["failure"] is None and s["samples"] == s["samples_expected"], run.stderr
        assert commander == {"commander": "/controller", "intruders": [], "rejected": 0}
        assert "MATCHED 0" in iout, iout + ierr[-2000:]
    else:
        assert run.returncode == 1, run.stderr
        assert "second publisher on plant/command" in s["failure"] or (
            "publishers on plant/command at the start" in s["failure"]), s["failure"]
        assert "/intruder" in s["failure"] and commander["intruders"] == ["/intruder"], s
    assert state["safe"]
    assert not [h for h in state["history"] if abs(h["value"] - 7.77) < 1e-6]
