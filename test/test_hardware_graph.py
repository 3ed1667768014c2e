"""plant_hw in the full graph against the rig simulator: the contract, tracking, faults.

Each fault test is one row of doc/hardware.md's fault table: it measures the
detection time, reads from the simulator what the actuators last received, checks
the exit code and that the bag holds every sample up to the fault.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, Orchestrator, assert_timing_only, node_pid, ros_env
from rig import (
    MODBUS,
    SERIAL,
    RigSim,
    free_port,
    mcap_count,
    plant_output_ks,
    rig_config,
    unpublished_samples,
)

from neuro_mrac.bag.reader import read_bag
from neuro_mrac.core.metrics import settled_tracking

pytestmark = [pytest.mark.ros, pytest.mark.realtime]   # hardware has no lockstep

PLANT_HW = [str(ROOT / ".venv" / "lib" / "neuro_mrac" / "plant_hw"), "--ros-args",
            "--params-file"]
FAULT_AT_S = 1.0             # into the run
FAULT_RUN_S = 3.0
# A sample time with margin on a loaded 2-core host (README, Test) where the run needs no
# tracking (the contract, the fault rows): each row's outcome is then the code's, not the
# machine's.
SLACK_TS = 0.02
# Tracking over the link: the rig's learning at Ts = 10 ms (in process, seeds 0-2, 12 s:
# settled rmse 0.010-0.013 gal; at 20 ms 0.11-0.18, max 0.58-0.64: each step overshoots).
TRACK_TS = 0.01
# The tracking runs' device transaction timeout: a loaded host can stall the rig-sim or
# plant_hw process for 0.2 s (a serial read took 228 ms at load ~1), which the config's
# io_timeout of 0.2 s calls a device fault. A real link does not starve like that, so
# here a stall up to 1 s is a late sample (counted, resynchronised); detecting a dead
# device within io_timeout = 0.2 s is the fault rows' (below, the configs' own value).
TRACK_IO_TIMEOUT = 1.0


def modbus_rig(tmp_path, name: str = "modbus", faults: tuple[str, ...] = (), **changes):
    port = free_port()
    cfg = rig_config(tmp_path, MODBUS, name, plant_hw__modbus_port=port, **changes)
    return cfg, RigSim(cfg, tmp_path, modbus_port=port, faults=faults)


def serial_rig(tmp_path, name: str = "serial", faults: tuple[str, ...] = (), **changes):
    # the pty under a stable name: a drop fault plugs a new one in under it
    rig = RigSim(rig_config(tmp_path, SERIAL, name + "_rig", **changes), tmp_path,
                 faults=faults, pty_link=tmp_path / f"tty_{name}")
    cfg = rig_config(tmp_path, SERIAL, name, plant_hw__serial_device=rig.device, **changes)
    return cfg, rig


# --------------------------------------------------------------------------- the contract

@pytest.mark.parametrize("driver", ["modbus", "serial"])
def test_check_plant_passes_every_realtime_clause_against_plant_hw(safety_domain, tmp_path,
                                                                   driver):
    cfg, rig = (modbus_rig if driver == "modbus" else serial_rig)(
        tmp_path, glob__sample_time=SLACK_TS)
    out = tmp_path / "check.json"
    try:
        r = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "check-plant", "--config",
                            str(cfg), "--domain-id", str(safety_domain), "--json", str(out),
                            "--", *PLANT_HW, str(cfg)], cwd=tmp_path,
                           env=ros_env(safety_domain), capture_output=True, text=True,
                           timeout=90)
    finally:
        state = rig.stop()
    res = json.loads(out.read_text())
    verdicts = {c["name"]: c["ok"] for c in res["clauses"]}
    assert r.returncode == 0 and all(verdicts.values()), r.stdout + r.stderr
    assert {"realtime_rate", "realtime_applies", "limits", "rejects_invalid", "watchdog",
            "resume", "status", "safe_stop"} <= set(verdicts)
    # the check drove the real actuators (unchanged values are not rewritten), and the
    # plant's safe stop reached them
    driven = [h for h in state["history"] if h["value"] not in (0.0,)]
    assert driven and state["safe"], (state["actuators"], state["history"][-5:])


# --------------------------------------------------------------------------- tracking

def rtu_rig(tmp_path, name: str = "rtu", **changes):
    """Modbus RTU: the same map through pymodbus's serial server on a null-modem pty pair."""
    link = tmp_path / f"tty_{name}"
    rig = RigSim(rig_config(tmp_path, MODBUS, name + "_rig", **changes), tmp_path, rtu=True,
                 pty_link=link)
    cfg = rig_config(tmp_path, MODBUS, name, plant_hw__modbus_transport="rtu",
                     plant_hw__serial_device=str(link), **changes)
    return cfg, rig


LINKS = {"modbus": modbus_rig, "rtu": rtu_rig, "serial": serial_rig}


@pytest.mark.parametrize("link", list(LINKS))
def test_run_over_the_link_tracks_and_records_a_bag(domain, tmp_path, link):
    """the rig's steps tracked over Modbus TCP, Modbus RTU and the serial line protocol."""
    duration = 12.0       # steps to 5 gal at 5 s and to 8 gal at 10 s
    cfg, rig = LINKS[link](tmp_path, glob__sample_time=TRACK_TS, glob__duration=duration,
                           plant_hw__io_timeout=TRACK_IO_TIMEOUT)
    try:
        o = Orchestrator([cfg], domain, tmp_path)
        rc = o.wait(120)
    finally:
        state = rig.stop()
    s = o.summary()
    n = s["samples"]
    bag = tmp_path / s["bag"]
    rows = {}
    for topic, field in (("plant/output", "y"), ("reference", "yd")):
        data = read_bag(bag, [topic]).topic(topic)
        k = np.asarray(data.k)
        rows[field] = np.full(n, np.nan)
        rows[field][k[k < n]] = np.asarray(data.column(field), float)[k < n]
    # a resync of reference_model leaves its skipped samples out of the bag: the error
    # counts where both are recorded (the settling window after a step then spans its
    # samples, not its seconds)
    present = ~np.isnan(rows["y"]) & ~np.isnan(rows["yd"])
    m = settled_tracking(rows["y"][present], rows["yd"][present], TRACK_TS)
    io = s["plant_io"]
    print(f"{link}: settled rmse {m['settled_rmse']:.4f} gal, max "
          f"{m['settled_max_abs_error']:.4f} gal, misses {s['deadline_misses']} of {n}, "
          f"read {io['read']}, write {io['write']}; reasons {s['reasons']}")
    # The run's verdict: ok, or not ok for timing reasons alone, each named (at 10 ms a
    # busy moment of a loaded host can cost a few samples); never a failure, a device
    # fault or lost data. Seen beside two other suites: 4-39 misses of 1200. The plant's
    # watchdog engaging is among them when commands were late: no valid command for
    # watchdog_timeout (0.2 s) is what a controller stalled by the host looks like to
    # the plant, and safe_command is the designed answer, released by the next command
    # (never still engaged at the end; the tracking below holds with it).
    assert s["failure"] is None and not s["data_lost"], (s["failure"], o.stderr)
    assert_timing_only(rc, s)
    assert n == int(round(duration / TRACK_TS))
    # every sample read and written over the real protocol, the bag read back by rosbags
    # and mcap, the pumps left off; plant_hw publishes every sample but those a resync of
    # its own stepped unpublished (its gaps: from..to-1)
    ks = plant_output_ks(bag)
    unpublished = unpublished_samples(s)
    commands = s["topics"]["plant/command"]["published"]   # a resync skips some
    assert np.array_equal(ks, np.setdiff1d(np.arange(n), unpublished)), s["resyncs"]
    assert mcap_count(bag, "/plant/command") == commands
    assert commands >= n - sum(r["skipped"] for r in s["resyncs"].values())
    assert io["driver"] == ("serial" if link == "serial" else "modbus")
    assert io["faults"] == 0 and io["read"]["count"] >= n
    assert state["safe"], state["actuators"]      # the run's end left the pumps off
    # tracking: within 5 % of the 2-8 gal range (0.3 gal) once each step has settled
    assert m["settled_samples"] > 500, m
    assert m["settled_rmse"] <= 0.3, m


# --------------------------------------------------------------------------- faults

def fault_run(tmp_path, domain, inject, name="fault", faults=(), link="modbus", linger_s=0.0,
              **changes):
    """Run the graph against the rig (Modbus TCP, or ``link="serial"``); ``inject(rig,
    orchestrator)`` at FAULT_AT_S; the rig runs on ``linger_s`` after the graph's end.

    Returns (exit code, summary, final rig state, the injection time, stderr).
    """
    cfg, rig = (modbus_rig if link == "modbus" else serial_rig)(
        tmp_path, name, faults, glob__duration=FAULT_RUN_S, glob__sample_time=SLACK_TS,
        **changes)
    t_fault = None
    try:
        o = Orchestrator([cfg], domain, tmp_path)
        o.wait_started()
        time.sleep(FAULT_AT_S)
        t_fault = inject(rig, o)
        rc = o.wait(60)
        time.sleep(linger_s)
    finally:
        state = rig.stop() if rig.proc.poll() is None else rig.state()
    return rc, o.summary(), state, t_fault, o.stderr


def first_fault(summary):
    faults = summary["node_stats"]["plant_hw"]["io"]["first_faults"]
    assert faults, summary["node_stats"]["plant_hw"]["io"]
    return faults[0]


def bag_complete_up_to(tmp_path, summary, k_fault: int) -> int:
    """The bag's plant/output holds every sample 0..k (k >= the fault's) but those plant_hw's
    resyncs stepped unpublished; returns k."""
    ks = plant_output_ks(tmp_path / summary["bag"])
    last = int(ks[-1]) if len(ks) else -1
    expected = np.setdiff1d(np.arange(last + 1), unpublished_samples(summary))
    assert np.array_equal(ks, expected), ("a gap in plant/output", summary["resyncs"])
    assert last >= k_fault and not summary["data_lost"], (
        last, k_fault, summary["topics"], summary["stopped_with"])
    return last


def report(row: str, **figures) -> None:
    print(f"FAULT {row}: " + ", ".join(f"{k} {v}" for k, v in figures.items()))


def test_fault_simulator_killed(domain, tmp_path):
    rc, s, state, t, err = fault_run(tmp_path, domain, lambda rig, o: rig.kill(), "killed")
    f = first_fault(s)
    assert rc == 1 and s["failure"].startswith("plant_hw: driver modbus: "), err
    assert "\n" not in s["failure"] and f["op"] in ("read", "write")
    detect = f["monotonic"] - t
    assert 0 <= detect < 0.5
    k = bag_complete_up_to(tmp_path, s, f["k"])
    # the device is gone: what its actuators last received is the last command
    report("simulator killed", detection_s=round(detect, 3), exit=rc, last=state["actuators"],
           bag_samples=k + 1)


def test_fault_simulator_stops_answering(domain, tmp_path):
    rc, s, state, t, err = fault_run(tmp_path, domain, lambda rig, o: (rig.send("mute"),
                                                                        time.monotonic())[1],
                                     "mute")
    f = first_fault(s)
    # The first transaction after the mute fails: the read of y, or the write of u when the
    # command changed (the driver writes only changed registers).
    assert rc == 1 and ("read failed" in s["failure"] or "write failed" in s["failure"]) \
        and "No response" in s["failure"], err
    detect = f["monotonic"] - t
    assert 0.2 <= detect < 0.6        # io_timeout 0.2 s
    bag_complete_up_to(tmp_path, s, f["k"])
    # nothing reaches a mute device; its own comm watchdog switched the pumps off
    assert state["safe"] and any(e["event"] == "comm_watchdog" for e in state["events"])
    report("stops answering", detection_s=round(detect, 3), exit=rc,
           safe_after_s=round(state["safe_since"] - t, 3), last=state["actuators"])


@pytest.mark.parametrize("kind, says", [("nan", "reads nan"), ("range", "reads 1000000.0")])
def test_fault_bad_register_values(domain, tmp_path, kind, says):
    rc, s, state, t, err = fault_run(tmp_path, domain, lambda rig, o: (rig.send(kind),
                                                                        time.monotonic())[1],
                                     kind)
    f = first_fault(s)
    assert rc == 1 and says in s["failure"] and "level (input register 0)" in s["failure"], err
    detect = f["monotonic"] - t
    assert 0 <= detect < 0.1          # the next sample's reading (Ts 20 ms)
    bag_complete_up_to(tmp_path, s, f["k"])
    # the link still works: the safe state was written at once
    assert state["safe"] and 0 <= state["safe_since"] - f["monotonic"] < 0.1
    report(f"{kind} register", detection_s=round(detect, 3), exit=rc,
           safe_after_s=round(state["safe_since"] - t, 3), last=state["actuators"])


def test_fault_connection_dropped_and_restored_within_the_policy(domain, tmp_path):
    rc, s, state, t, err = fault_run(
        tmp_path, domain, lambda rig, o: (rig.send("drop"), time.monotonic())[1], "drop_ok",
        plant_hw__reconnect_retries=3, plant_hw__reconnect_backoff=0.02,
        plant_hw__max_missed_samples=50)
    io = s["node_stats"]["plant_hw"]["io"]
    f = first_fault(s)
    # within the policy: no failure and nothing lost; the reconnect's late samples, if
    # they exceed the miss budget on a loaded host, are the only reasons
    assert s["failure"] is None and not s["data_lost"], (s["failure"], s["topics"], err)
    assert_timing_only(rc, s)
    # the sample after the drop failed; the next ones read again (pymodbus reconnects
    # on the next transaction; plant_hw's own reconnects count explicit connect() calls)
    assert io["faults"] >= 1 and io["faults"] <= 50, (io, state["events"])
    held = io["faults"]
    k = bag_complete_up_to(tmp_path, s, f["k"])
    assert k + 1 == s["samples_expected"]
    assert state["safe"]
    report("connection dropped, reconnect policy 3 x 20 ms, 50 samples",
           detection_s=round(f["monotonic"] - t, 3), faulty_samples=held,
           reconnects=io["reconnects"], exit=rc)


def test_fault_connection_dropped_default_policy_fails_cleanly(domain, tmp_path):
    rc, s, state, t, err = fault_run(tmp_path, domain,
                                     lambda rig, o: (rig.send("drop"), time.monotonic())[1],
                                     "drop_fail")
    f = first_fault(s)
    assert rc == 1 and s["failure"].startswith("plant_hw: driver modbus:"), err
    bag_complete_up_to(tmp_path, s, f["k"])
    # reconnected for the safe state: the final write_safe reached the pumps
    report("connection dropped, default policy", detection_s=round(f["monotonic"] - t, 3),
           exit=rc, last=state["actuators"], safe=state["safe"])


def test_fault_serial_unplugged_and_replugged_within_the_policy(domain, tmp_path):
    """the pty closes (a USB adapter pulled) and a new one appears under the same name."""
    rc, s, state, t, err = fault_run(
        tmp_path, domain, lambda rig, o: (rig.send("drop"), time.monotonic())[1],
        "serial_drop_ok", link="serial", plant_hw__reconnect_retries=3,
        plant_hw__reconnect_backoff=0.02, plant_hw__max_missed_samples=50)
    io = s["node_stats"]["plant_hw"]["io"]
    f = first_fault(s)
    assert s["failure"] is None and not s["data_lost"], (s["failure"], io, err)
    assert_timing_only(rc, s)
    assert 1 <= io["faults"] <= 50 and io["reconnects"] >= 1, (io, state["events"])
    detect = f["monotonic"] - t
    assert 0 <= detect < 0.1, f         # the next transaction on the hung-up pty
    k = bag_complete_up_to(tmp_path, s, f["k"])
    assert k + 1 == s["samples_expected"]
    assert state["safe"]                # the run's end reached the new pty
    report("serial unplugged, replugged; reconnect policy 3 x 20 ms, 50 samples",
           detection_s=round(detect, 3), faulty_samples=io["faults"],
           reconnects=io["reconnects"], exit=rc)


def test_fault_serial_unplugged_default_policy_fails_cleanly(domain, tmp_path):
    """unplugged for good: exit 1 naming the device; the rig's own watchdog stops the pumps."""
    rc, s, state, t, err = fault_run(tmp_path, domain, lambda rig, o: time.monotonic(),
                                     "serial_drop_fail", faults=(f"drop@{FAULT_AT_S}+30",),
                                     link="serial", linger_s=0.6)
    f = first_fault(s)
    assert rc == 1 and s["failure"].startswith("plant_hw: driver serial:"), err
    assert "\n" not in s["failure"]
    detect = f["monotonic"] - min(e["t"] for e in state["events"] if e["event"] == "drop")
    assert 0 <= detect < 0.1, f
    bag_complete_up_to(tmp_path, s, f["k"])
    # nothing reaches an unplugged device: its comm watchdog (0.5 s) switched the pumps off
    assert state["safe"] and any(e["event"] == "comm_watchdog" for e in state["events"]), state
    drop_t = min(e["t"] for e in state["events"] if e["event"] == "drop")
    report("serial unplugged, default policy", detection_s=round(detect, 3), exit=rc,
           safe_after_s=round(state["safe_since"] - drop_t, 3), failure=s["failure"])


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_fault_orchestrator_signalled(domain, tmp_path, sig, code):
    def inject(rig, o):
        t = time.monotonic()
        os.kill(o.proc.pid, sig)
        return t
    rc, s, state, t, err = fault_run(tmp_path, domain, inject, sig.name)
    assert rc == code, err
    assert state["safe"] and state["safe_since"] > t
    k = bag_complete_up_to(tmp_path, s, 0)
    report(f"orchestrator {sig.name}", safe_after_s=round(state["safe_since"] - t, 3), exit=rc,
           bag_samples=k + 1)


def signal_controller(domain: int, sig: int) -> tuple[int, float]:
    """Signal the run's controller process; (its pid, when)."""
    pid = node_pid(domain, "controller")
    t = time.monotonic()
    os.kill(pid, sig)
    return pid, t


def test_fault_controller_killed(domain, tmp_path):
    def inject(rig, o):
        return signal_controller(domain, signal.SIGKILL)[1]
    rc, s, state, t, err = fault_run(tmp_path, domain, inject, "controller_kill")
    assert rc == 1 and "node controller" in s["failure"], err
    # the orchestrator saw the death and stopped the graph: the plant's safe stop came
    # before its watchdog (0.2 s) had to
    safe_after = state["safe_since"] - t
    assert state["safe"] and 0 < safe_after < 0.5, state["safe_since"]
    k = bag_complete_up_to(tmp_path, s, 0)
    report("controller SIGKILL", safe_after_s=round(safe_after, 3), exit=rc,
           watchdog_engagements=s["node_stats"]["plant_hw"]["watchdog"]["engagements"],
           bag_samples=k + 1)


def test_fault_controller_stalled_watchdog(domain, tmp_path):
    def inject(rig, o):
        pid, t = signal_controller(domain, signal.SIGSTOP)
        time.sleep(0.6)
        inject.state = rig.state()          # while the controller is stopped
        os.kill(pid, signal.SIGCONT)
        return t
    rc, s, state, t, err = fault_run(tmp_path, domain, inject, "controller_stop")
    # the run goes on, but a watchdog engagement makes it not ok, and it says so
    assert rc == 1 and any("watchdog engaged" in r for r in s["reasons"]), err
    wd = s["node_stats"]["plant_hw"]["watchdog"]
    mid = inject.state
    safe_after = mid["safe_since"] - t
    # the watchdog counts from the last command that arrived, just before the stop
    assert wd["engagements"] >= 1 and min(wd["latency_s"]) >= 0.2, wd
    assert mid["safe"] and 0.1 <= safe_after < 0.3, mid
    k = bag_complete_up_to(tmp_path, s, 0)
    assert k + 1 == s["samples_expected"]
    report("controller SIGSTOP 0.6 s", safe_after_s=round(safe_after, 3),
           watchdog_latency_s=[round(x, 3) for x in wd["latency_s"]], exit=rc,
           bag_samples=k + 1)


# --------------------------------------------------------------------------- speed-up

SPEEDUP = 2.0     # the rig at Ts = 40 ms, a sample every 20 ms of wall time


def test_a_speedup_the_device_does_not_say_is_refused_in_one_line(domain, tmp_path):
    """rig-sim at 1x stands for a real device: --speedup 2 is refused before anything starts,
    by the orchestrator and by plant_hw on its own (ros2 run)."""
    cfg, rig = modbus_rig(tmp_path, "refused", glob__sample_time=0.04, glob__duration=2.0)
    try:
        run = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "run", str(cfg),
                              "--speedup", str(SPEEDUP), "--domain-id", str(domain),
                              "--quiet"], cwd=tmp_path, env=ros_env(domain),
                             capture_output=True, text=True, timeout=60)
        node = subprocess.run([*PLANT_HW, str(cfg), "-p", f"speedup:={SPEEDUP}"],
                              cwd=tmp_path, env=ros_env(domain), capture_output=True,
                              text=True, timeout=60)
    finally:
        state = rig.stop()
    for p in (run, node):
        assert p.returncode == 2, p.stderr
        lines = [ln for ln in p.stderr.strip().splitlines() if ln]
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert "speedup 2 rehearses a simulated rig" in lines[0], lines
        assert "the device says it simulates at 1x" in lines[0], lines
    assert run.stdout == "" and state["writes"] == 0      # nothing was driven


def test_a_run_at_a_speedup_paces_the_graph_and_the_rig_alike(domain, tmp_path):
    """--speedup 2 against rig-sim --speedup 2: a sample every Ts / 2, the rig's steps too."""
    ts, duration = 0.04, 6.0           # 150 samples in 3 s of wall time
    port = free_port()
    cfg = rig_config(tmp_path, MODBUS, "speedup", plant_hw__modbus_port=port,
                     glob__sample_time=ts, glob__duration=duration)
    rig = RigSim(cfg, tmp_path, modbus_port=port, speedup=SPEEDUP)
    try:
        o = Orchestrator([cfg, "--speedup", SPEEDUP], domain, tmp_path)
        rc = o.wait(120)
    finally:
        state = rig.stop()
    s = o.summary()
    n = round(duration / ts)
    print(f"speedup {s['speedup']}: {s['samples']} samples in {s['wall_s']:.3f} s, misses "
          f"{s['deadline_misses']}; rig {state['steps']} steps in "
          f"{state['t'] - state['driven_t']:.3f} s")
    assert s["failure"] is None, (s["failure"], o.stderr)
    assert_timing_only(rc, s)
    assert s["speedup"] == SPEEDUP and s["samples"] == n and not s["data_lost"]
    # the plant's clock: n samples of Ts / 2 each
    assert s["wall_s"] == pytest.approx(n * ts / SPEEDUP, rel=0.05), s["wall_s"]
    assert np.array_equal(plant_output_ks(tmp_path / s["bag"]), np.arange(n))
    assert s["plant_io"]["read"]["count"] >= n and s["plant_io"]["faults"] == 0
    # the rig's: a step of Ts every Ts / 2 of wall time since it was first driven
    rate = state["steps"] / (state["t"] - state["driven_t"])
    assert rate == pytest.approx(SPEEDUP / ts, rel=0.03), rate
    assert state["safe"]
