"""Starting, stopping and failing: no orphans, Ctrl-C, a killed node, a bad config."""

import os
import re
import signal
import subprocess
import sys
import time

import pytest
from conftest import (
    ROOT,
    Orchestrator,
    PlantWatch,
    find_config,
    node_pid,
    pids_on_domain,
    ros_env,
    sigkill,
)

from neuro_mrac.orchestrator.children import DEATH_STOP_S
from neuro_mrac.orchestrator.run import READY_TIMEOUT_CAP, START_HANG_S

pytestmark = pytest.mark.ros


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_clean_run_leaves_no_process(domain, tmp_path):
    o = Orchestrator([find_config("example1"), "--duration", 0.3], domain, tmp_path)
    assert o.wait(90) == 0, o.stderr
    s = o.summary()
    assert set(s["pids"]) == {"plant_sim", "reference_model", "identifier", "controller",
                              "augmented_output", "sensitivity", "recorder"}
    assert not [p for p in s["pids"].values() if alive(p)]
    assert pids_on_domain(domain) == []
    assert all(how == "SIGINT" for how in s["stopped_with"].values()), s["stopped_with"]
    # every node reported its counters; nothing was lost on the way to the bag
    assert all(s["node_stats"][n] for n in s["pids"])
    assert s["data_lost"] == [] and s["metrics_source"] == "bag"
    for t, c in s["topics"].items():
        assert c["recorded"] == c["published"] > 0, t
    assert os.path.isdir(s["bag"])


def test_ctrl_c_stops_everything(domain, tmp_path):
    """Ctrl-C stops every process, keeping to the failure stop's schedule.

    Bounded in two parts, as the killed-node test below: the stop (SIGINT, SIGTERM, then
    SIGKILL to the nodes still running) by its schedule, and what follows it (the
    summary, the interpreter's teardown) by what was measured. Ctrl-C to exit took
    0.56-1.56 s in 25 runs beside another test suite, 0.20-0.71 s of it after the stop.
    From the summary to the exit took at most 2.1 s in 332 graph runs beside a suite.
    Beside another suite, a reference model once needed SIGKILL and the whole took 5.3 s.
    """
    o = Orchestrator([find_config("example1"), "--duration", 60, "--no-bag"], domain,
                     tmp_path)
    o.wait_started()
    pids = pids_on_domain(domain)
    assert len(pids) >= 7, pids   # orchestrator + six nodes
    os.killpg(o.proc.pid, signal.SIGINT)
    t0 = time.monotonic()
    assert o.wait(30) == 130
    elapsed = time.monotonic() - t0
    assert "interrupted" in o.stderr
    assert "Traceback" not in o.stderr
    assert not [p for p in pids if alive(p)]
    s = o.summary()
    print(f"ctrl-c: stopped in {s['stop_s']:.2f} s, exit {elapsed:.2f} s after the SIGINT "
          f"({s['stopped_with']})")
    assert s["stop_s"] < sum(DEATH_STOP_S) + 1.0, (s["stop_s"], s["stopped_with"])
    assert elapsed - s["stop_s"] < 3.0, (elapsed, s["stop_s"])


def test_killed_node_ends_the_run_and_is_named(domain, tmp_path):
    """A SIGKILLed node is seen at once and the failure stop keeps to its schedule.

    The two parts are bounded separately, because only the stop depends on how much
    CPU the other nodes get. Kill to exit measured 0.98-1.13 s on a quiet 2-core host
    and with six busy processes beside it; 2.0-2.1 s with the whole graph held to
    0.3 CPU (a cgroup quota), where nodes needed SIGTERM and SIGKILL; 3.3 s on a host
    running the lockstep graph at 89 samples/s. Detection took 0.0-0.1 s in all of
    them: one supervision poll (0.05 s) and the orchestrator's own wake-up.
    """
    o = Orchestrator([find_config("example1"), "--duration", 60], domain, tmp_path)
    watch = PlantWatch(domain)
    try:
        o.wait_started()
        watch.wait_k(50)                       # running, past the start-up
        victim = node_pid(domain, "controller")
        assert victim is not None
        others = [p for p in pids_on_domain(domain) if p not in (victim, watch.proc.pid)]
        os.kill(victim, signal.SIGKILL)
        t0 = time.monotonic()
        rc = o.wait(30)
        elapsed = time.monotonic() - t0
    finally:
        watch.close()
    assert rc == 1, o.stderr
    assert "node controller" in o.stderr and "exited with code -9" in o.stderr
    detected = o.line_time("stopping the graph: node controller")
    assert detected is not None, o.stderr
    s = o.summary()
    print(f"killed node: seen {detected - t0:.2f} s after the kill, stopped in "
          f"{s['stop_s']:.2f} s, run ended {elapsed:.2f} s after the kill")
    assert detected - t0 < 1.0, o.stderr
    # SIGINT, then SIGTERM, then SIGKILL to every node at once; the kill's share is
    # 1 s: beside another test suite, killing and reaping two nodes one after the
    # other took 0.83 s (stop_s 2.33 s); they are killed together now
    assert s["stop_s"] < sum(DEATH_STOP_S) + 1.0, (s["stop_s"], s["stopped_with"])
    assert not [p for p in others if alive(p)]
    assert "controller" in s["failure"] and not s["ok"]


def test_a_plant_that_never_comes_ends_the_handshake_naming_it(domain, tmp_path):
    """``plant: external`` with no plant: the handshake stops progressing and gives up.

    ``ready_timeout`` bounds the time without progress (nodes reporting, links matching),
    ``READY_TIMEOUT_CAP`` times it in all; the message says both and what is missing.
    """
    timeout = 8.0
    o = Orchestrator([find_config("example1"), "--no-bag", "-p", "plant:=external",
                      "-p", f"ready_timeout:={timeout}"], domain, tmp_path)
    t0 = time.monotonic()
    assert o.wait(90) == 1, o.stderr
    m = re.search(r"stopping the graph: graph not connected after ([\d.]+) s "
                  r"\(([\d.]+) s without progress\): (.*)", o.stderr)
    assert m, o.stderr
    total, idle, missing = float(m[1]), float(m[2]), m[3]
    assert idle >= timeout or total >= READY_TIMEOUT_CAP * timeout, (total, idle)
    assert idle <= total <= READY_TIMEOUT_CAP * timeout + 0.5, (total, idle)
    assert o.line_time("stopping the graph") - t0 >= total
    if "no report on" not in missing:   # every node reported: what lacks is the plant
        assert "no publisher on plant/output" in missing, missing
    assert "connected on ROS domain" not in o.stderr   # graph/start was never sent
    assert not o.summary()["ok"]


def test_bad_config_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(find_config("example1").read_text()
                   + "identifier:\n  ros__parameters:\n    hiden: 5\n")
    r = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "run", str(bad)],
                       cwd=ROOT, env=ros_env(0), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "hiden" in lines[0], r.stderr


def test_children_die_with_a_killed_orchestrator(domain, tmp_path):
    """Even SIGKILL of the orchestrator leaves no node behind (parent-death signal)."""
    o = Orchestrator([find_config("example1"), "--duration", 60, "--no-bag"], domain,
                     tmp_path)
    o.wait_started()
    nodes = [p for p in pids_on_domain(domain) if p != o.proc.pid]
    assert len(nodes) >= 6, nodes
    sigkill(o.proc.pid)   # and its own shared-memory segments removed
    o.wait(10)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and [p for p in nodes if alive(p)]:
        time.sleep(0.05)
    assert not [p for p in nodes if alive(p)]


def test_stalled_lockstep_names_the_missing_input(domain, tmp_path):
    """A frozen sensitivity node: the controller logs what it waits for, the run ends."""
    cfg = tmp_path / "stall.yaml"
    text = find_config("example1").read_text()
    assert "    plant: sim" in text
    cfg.write_text(text.replace("    plant: sim", "    plant: sim\n    stall_timeout: 2.5"))
    o = Orchestrator([cfg, "--duration", 60, "--no-bag", "-p", "stall_timeout:=1.0"],
                     domain, tmp_path)
    watch = PlantWatch(domain)
    try:
        o.wait_started()
        watch.wait_k(50)                       # running, past the start-up
        frozen = node_pid(domain, "sensitivity")
        os.kill(frozen, signal.SIGSTOP)
        t0 = time.monotonic()
        rc = o.wait(60)
    finally:
        watch.close()
    assert rc == 1, o.stderr
    assert time.monotonic() - t0 < 10
    err = o.stderr
    assert "no progress" in err
    assert "controller: " in err and "stalled: sample" in err and "sensitivity[" in err, err
    assert not alive(frozen)   # a stopped process ignores SIGINT/SIGTERM: it was killed
    assert o.summary()["stopped_with"]["sensitivity"] == "SIGKILL"


def _first_sight(domain, module, timeout=60.0):
    """The pid of ``neuro_mrac.nodes.<module>`` on ``domain`` as soon as it runs Python."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pid = node_pid(domain, module)
        if pid is not None:
            return pid
        time.sleep(0.005)
    raise AssertionError(f"no {module} process on domain {domain} within {timeout:g} s")


@pytest.mark.parametrize("fault", ["SIGKILL", "SIGSTOP"], ids=["died", "hung"])
def test_a_node_that_fails_in_its_start_up_is_restarted_once_and_named(domain, tmp_path,
                                                                       fault):
    """A node that dies (SIGKILL) or hangs (SIGSTOP: its main thread makes no progress, as
    in the Fast DDS deadlock) before its first graph/ready report is started again, once;
    the run is ok and says so on stderr and in the summary's restarts.

    The signal lands as the node's interpreter starts, long before its first report
    (imports and the participant take 0.4 s and more).
    """
    o = Orchestrator([find_config("example1"), "--duration", 0.3, "--no-bag"], domain, tmp_path)
    victim = _first_sight(domain, "controller")
    os.kill(victim, getattr(signal, fault))
    assert o.wait(120) == 0, o.stderr
    s = o.summary()
    assert s["ok"], s["reasons"]
    (r,) = s["restarts"]
    assert r["node"] == "controller" and r["pid"] == victim, r
    if fault == "SIGKILL":
        assert r["reason"] == "it exited with code -9 before its first report", r
    else:
        assert r["reason"].startswith("its main thread made no progress for "), r
        assert r["after_s"] >= START_HANG_S, r
    assert s["pids"]["controller"] != victim and not alive(victim)
    assert "neuro-mrac run: restarting controller: " in o.stderr
