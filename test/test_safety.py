"""Each fault the graph must survive safely, on the rig config, with real processes.

Commands stop (a stalled controller: SIGSTOP), a NaN command injected on the
command topic, a controller driven to diverge, the plant killed. The two-host
run is in test_two_host.py.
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
import yaml
from conftest import CONFIGS, ROOT, Orchestrator, PlantWatch, node_pid, ros_env

from neuro_mrac.bag.reader import read_bag
from neuro_mrac.orchestrator.children import DEATH_STOP_S

pytestmark = pytest.mark.ros

RIG = CONFIGS / "example5_rig.yaml"
SAFE = 0.0          # the rig config's safe_command (both pumps off)
WATCHDOG = 0.2      # and its watchdog_timeout
STOP_S = 0.6        # how long the stalled controller stays stopped (the fault, not a wait)


def rig_config(tmp_path, name: str, **sections: dict) -> str:
    """The rig config with some section values replaced."""
    raw = yaml.safe_load(RIG.read_text())
    for section, values in sections.items():
        raw.setdefault(section, {"ros__parameters": {}})["ros__parameters"].update(values)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def signals(bag: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(output k, u_applied, receive time s) and (command k, u) from a bag, by sample."""
    b = read_bag(bag)
    out, cmd = b.topic("plant/output"), b.topic("plant/command")
    return (out.k, out.column("u_applied"), out.log_time / 1e9, cmd.k, cmd.column("u"),
            cmd.log_time / 1e9)


@pytest.mark.parametrize("mode", [
    pytest.param("realtime", marks=pytest.mark.realtime), "lockstep"])
def test_stalled_controller_engages_the_watchdog(safety_domain, tmp_path, mode):
    # realtime at 20 ms, a sample time with margin on a loaded 2-core host (README, Test):
    # at 1 ms most commands would be late, and late commands rightly do not feed the
    # watchdog
    cfg = rig_config(tmp_path, "stall", **{"/**": {"sample_time": 0.02}}) \
        if mode == "realtime" else RIG
    watch = PlantWatch(safety_domain)
    try:
        o = Orchestrator([cfg, "--duration", 4.0 if mode == "realtime" else 60, "--mode",
                          mode, "--force"], safety_domain, tmp_path)
        o.wait_started()
        watch.wait_k(100)                      # running, past the start-up
        ctrl = node_pid(safety_domain, "controller")
        before = max((st.get("watchdog_engagements", 0) for st in watch.statuses), default=0)
        os.kill(ctrl, signal.SIGSTOP)          # the controller hangs: no more commands
        t_stop = time.monotonic()
        watch.wait_status(lambda st: st.get("watchdog")
                                    and st.get("watchdog_engagements", 0) > before, 10,
                                    "the watchdog engaged")
        # the hang lasts STOP_S at least (the gap the bag must show), and until engaged
        time.sleep(max(0.0, STOP_S - (time.monotonic() - t_stop)))
        os.kill(ctrl, signal.SIGCONT)
        if mode == "lockstep":                 # resumed: let it run a little, then stop it
            resumed = watch.wait_status(lambda st: st.get("watchdog") is False
                                        and st.get("watchdog_engagements", 0) >= 1, 10,
                                        "commands resumed")
            watch.wait_k(int(resumed["k"]) + 300)
            os.killpg(o.proc.pid, signal.SIGINT)
        rc = o.wait(60)
    finally:
        watch.close()
    # realtime: the run went on, but a watchdog engagement makes it not ok, and says so
    assert rc == (130 if mode == "lockstep" else 1), o.stderr
    s = o.summary()
    plant = s["node_stats"]["plant_sim"]
    wd = plant["watchdog"]
    if mode == "realtime":
        assert any(r.startswith("watchdog engaged") for r in s["reasons"]), s["reasons"]
        assert s["watchdog"]["released"] >= 1 and not s["watchdog"]["engaged_at_end"]
    assert wd["engagements"] >= 1, wd
    # ours is the first engagement at or after the stop (CLOCK_MONOTONIC is the host's,
    # the plant's too): a busy host can starve the controller past the timeout before it,
    # an engagement the plant rightly made, released by the next command
    ours = [i for i, ev in enumerate(wd["events"]) if ev["engaged_t"] >= t_stop]
    assert ours, wd
    first = wd["latency_s"][ours[0]]
    print(f"{mode}: last command -> watchdog engaged (plant clock): {first:.3f} s")
    assert WATCHDOG <= first <= WATCHDOG + 0.05, wd
    assert plant["safe_stop"]["u_applied"] == SAFE
    ko, ua, to, kc, u, tc = signals(s["bag"])
    gap = int(np.argmax(np.diff(tc)))
    t_last, t_back = tc[gap], tc[gap + 1]
    assert t_back - t_last >= 0.5
    # once the controller is back, the plant applies its commands again
    back = kc > kc[gap] + 5
    assert np.any(back) and np.any(u[back] != SAFE)
    applied = {int(k): float(v) for k, v in zip(ko, ua, strict=True)}
    tail = list(zip(kc[back][-50:], u[back][-50:], strict=True))   # caught up by then
    assert np.mean([applied.get(int(k) + 1) == float(v) for k, v in tail]) >= 0.5
    if mode == "realtime":
        # the plant kept stepping, with the safe command, from timeout after the last one
        after = (to > t_last) & (to < t_back)
        safe_from = to[after][np.flatnonzero(ua[after] == SAFE)[0]]
        print(f"realtime: last command -> first safe output (bag receive times): "
              f"{safe_from - t_last:.3f} s")
        assert WATCHDOG <= safe_from - t_last <= WATCHDOG + 0.05
        assert np.all(ua[after & (to >= safe_from)] == SAFE)


def test_nan_command_is_rejected_and_harmless(safety_domain, tmp_path):
    inject = (
        "import sys, time\n"
        "from neuro_mrac.plant_contract import Probe, nan_command\n"
        "p = Probe(int(sys.argv[1]))\n"
        "print('READY', flush=True)\n"
        "p.spin_until(lambda: len(p.outputs) > 5, 20)\n"
        "# every subscription matched, the recorder's too: it must see the injected ones\n"
        "from neuro_mrac.nodes.discovery import discovered_subscribers as found\n"
        "graph = {'plant_sim', 'sensitivity', 'recorder'}\n"
        "p.spin_until(lambda: graph <= found(p.node, 'plant/command')[1]\n"
        "             and p.cmd_pub.get_subscription_count()\n"
        "             >= found(p.node, 'plant/command')[0], 20)\n"
        "for _ in range(5):\n"
        "    p.spin(0.05)\n"
        "    p.send_raw(nan_command(p.outputs[-1].k))   # u(k) = NaN for the current k\n"
        "p.cmd_pub.wait_for_all_acked(__import__('rclpy').duration.Duration(seconds=2))\n"
        "print('INJECTED', flush=True)\n"
        "p.close()\n")
    # started first, so its start-up CPU does not starve the graph's recorder mid-run
    inj = subprocess.Popen([sys.executable, "-c", inject, str(safety_domain)], cwd=ROOT,
                           env=ros_env(safety_domain), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    assert inj.stdout.readline().strip() == "READY"   # its start-up is over
    o = Orchestrator([RIG, "--duration", 3.0], safety_domain, tmp_path)
    out, err = inj.communicate(timeout=60)
    assert "INJECTED" in out, err
    assert o.wait(90) == 0, o.stderr
    s = o.summary()
    assert s["ok"] and s["data_lost"] == [], s["failure"]
    assert s["dropped_messages"]["plant_sim"]["plant/command"] == {"non_finite": 5}
    # the plant applied exactly the controller's commands, every one finite and in range
    ko, ua, _, kc, u, _ = signals(s["bag"])
    nan = ~np.isfinite(u)
    assert nan.sum() == 5                       # the recorder saw the injected ones too
    kc, u = kc[~nan], u[~nan]
    assert len(ko) == s["samples"] == len(kc)
    assert np.all(np.isfinite(ua))
    assert np.array_equal(ua[1:], u[:-1])
    assert np.all((u >= -10.0) & (u <= 10.0))
    # the last thing the plant said is that it applied the safe command
    status = [json.loads(t) for _, t in read_bag(s["bag"]).strings["/graph/status"]]
    assert status[-1]["event"] == "safe_stop" and status[-1]["u_applied"] == SAFE


def test_diverging_controller_goes_safe_and_fails_the_run(safety_domain, tmp_path):
    cfg = rig_config(tmp_path, "diverge",
                     controller={"rate_normalisation": False, "rate_a0": 100.0,
                                 "rate_a1": 100.0, "warmup_max": 0.2, "jacobian_floor": 0.0,
                                 "step_rule": "gradient"},
                     sensitivity={"gate_error_ratio": 0.0})
    o = Orchestrator([cfg, "--duration", 1.0], safety_domain, tmp_path)
    rc = o.wait(90)
    assert rc == 1, o.stderr
    s = o.summary()
    assert not s["ok"] and s["diverged"] and s["metrics"]["diverged"]
    assert s["failure"].startswith("controller: controller weights diverged at sample")
    assert "controller weights diverged" in o.stderr
    k_fail = int(s["failure"].rsplit(" ", 1)[1])
    ko, ua, _, kc, u, _ = signals(s["bag"])
    assert len(kc) == s["samples"]                 # the loop ran to the end, safely
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 10.0)   # never NaN, in range
    assert np.all(u[kc >= k_fail] == SAFE) and np.any(u[kc < k_fail] != SAFE)
    st = read_bag(s["bag"]).topic("controller/status")
    assert np.all(st.column("safe")[st.k >= k_fail] == 1.0)


def test_killed_plant_stops_the_graph_and_is_named(safety_domain, tmp_path):
    watch = PlantWatch(safety_domain)
    try:
        o = Orchestrator([RIG, "--duration", 60], safety_domain, tmp_path)
        o.wait_started()
        watch.wait_k(100)
    finally:
        watch.close()
    plant = node_pid(safety_domain, "plant_sim")
    os.kill(plant, signal.SIGKILL)   # the orchestrator removes its segments (a child of it)
    t0 = time.monotonic()
    rc = o.wait(30)
    assert rc == 1, o.stderr
    assert "node plant_sim" in o.stderr and "exited with code -9" in o.stderr
    s = o.summary()
    # seen at once; then the controller's stop and everyone else's, each at most its
    # SIGINT and SIGTERM graces plus the kill (the bounds of the killed-node test in
    # test_graph_lifecycle.py, where the measurements are)
    detected = o.line_time("stopping the graph: node plant_sim")
    assert detected is not None and detected - t0 < 1.0, o.stderr
    assert s["stop_s"] < 2 * (sum(DEATH_STOP_S) + 1.0), (s["stop_s"], s["stopped_with"])
    assert "plant_sim" in s["failure"] and not s["ok"]
    # the controller ended its loop on the SIGINT (its counters are in: it finished);
    # its middleware's teardown after that may need the SIGTERM or the SIGKILL on a
    # loaded host (a fresh clone at load average 35: counters printed, SIGKILL 1.5 s on)
    assert s["node_stats"]["controller"] is not None, s["stopped_with"]
