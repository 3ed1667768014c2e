"""`plant: external`: the orchestrator starts everything but the plant and waits for one."""

import os
import signal
import subprocess
import sys

import pytest
from conftest import ROOT, Orchestrator, find_config, ros_env
from test_graph_lockstep import TOL, compare

pytestmark = pytest.mark.ros


def test_external_plant_is_waited_for_and_drives_the_run(domain, tmp_path):
    base = find_config("example1")
    text = base.read_text()
    assert "plant: sim" in text
    cfg = tmp_path / "external.yaml"
    cfg.write_text(text.replace("plant: sim", "plant: external"))
    traj = tmp_path / "traj.npz"
    o = Orchestrator([cfg, "--duration", 0.3, "--no-bag", "--trajectory", traj], domain,
                     tmp_path)
    # a plant that honours the plant topics, started on its own (as a driver would be)
    plant = subprocess.Popen([sys.executable, "-m", "neuro_mrac.nodes.plant_sim", "--ros-args",
                              "--params-file", str(cfg), "-p", "duration:=0.3"],
                             cwd=ROOT, env=ros_env(domain), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert o.wait(90) == 0, o.stderr
        s = o.summary()
        assert "plant_sim" not in s["pids"]
        assert s["ok"] and s["samples"] == 300
        assert compare(traj, base, {"duration": 0.3}) <= TOL
        assert plant.poll() is None   # not the orchestrator's to stop
    finally:
        os.killpg(plant.pid, signal.SIGINT)
        out, err = plant.communicate(timeout=10)
    assert plant.returncode == 0, err
