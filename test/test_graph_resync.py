"""Realtime resynchronisation: a loop node stopped (SIGSTOP) for 2 s or 10 s, then continued.

SISO below (the dead-zone plant); MIMO at the end (Example 6, the quadruple tank).

The public suite's dead-zone plant (config/suite/deadzone.yaml) at Ts = 20 ms, a sample
time with margin on a loaded 2-core host (README, Test): the in-process loop at 20 ms
leaves its warm-up and Jacobian gate (their 200-sample floors, 4 s) and tracks from ~5 s
on. The node is stopped at 6 s, while the loop tracks, so the last third shows whether
the loop came back, not a transient the stall postponed; it must track by the
project's own criterion (rmse within 5 % of yd's peak-to-peak). What is asserted is
what the nodes decide: the stopped node's jump over the stall, every node serving the
run to its end, the plant's deadline misses and the watchdog, the summary's reasons.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from conftest import ROOT, Orchestrator, find_config, node_pid, ros_env

pytestmark = pytest.mark.ros

TS = 0.02
STALL_AT = 6.0            # s after the start
RESYNC_WITHIN = 0.5       # s from the continue to the stopped node's resynchronisation
TRACKS = 0.05             # rmse over the last third within this fraction of yd's range
# (node, stall s, run length s): the last third starts 2 s after the continue
CASES = [("controller", 2.0, 15.0), ("identifier", 2.0, 15.0), ("sensitivity", 2.0, 15.0),
         ("controller", 10.0, 27.0)]


def config(tmp_path):
    path = tmp_path / "deadzone_20ms.yaml"
    text = find_config("deadzone").read_text()
    assert "sample_time: 0.01" in text
    path.write_text(text.replace("sample_time: 0.01", f"sample_time: {TS}"))
    return path


def run(tmp_path, domain, duration, node, stall, cfg=None, stall_at=STALL_AT, extra=()):
    """One realtime run with ``node`` stopped for ``stall`` s: (rc, summary, t_cont, stderr)."""
    # --force: the sustainable-rate check has its own test (test_graph_sustainable.py)
    o = Orchestrator([cfg or config(tmp_path), "--duration", duration, "--mode", "realtime",
                      "--force", *extra], domain, tmp_path)
    o.wait_started()
    time.sleep(stall_at)
    pid = node_pid(domain, node)
    assert pid is not None, o.stderr
    os.kill(pid, signal.SIGSTOP)
    time.sleep(stall)
    t_cont = time.monotonic()
    os.kill(pid, signal.SIGCONT)
    rc = o.wait(duration + 60)
    return rc, o.summary(), t_cont, o.stderr


@pytest.mark.realtime
@pytest.mark.parametrize(("node", "stall", "duration"), CASES,
                         ids=[f"{n}-{s:g}s" for n, s, _ in CASES])
def test_stopped_node_resynchronises_and_tracking_returns(domain, tmp_path, node, stall,
                                                          duration):
    """the stopped node jumps to the newest sample, the watchdog releases, tracking returns."""
    rc, s, t_cont, err = run(tmp_path, domain, duration, node, stall)
    print(f"{node} stopped {stall:g} s: rmse_last_third {s['rmse_last_third']} "
          f"(yd range {s['yd_peak_to_peak']}), misses {s['deadline_misses']}, "
          f"reasons {s['reasons']}")
    n = round(duration / TS)
    assert s["samples"] == n, err
    # resynchronised: one jump (or a few) over the whole stall, soon after the continue
    r = s["resyncs"].get(node)
    assert r is not None, s["resyncs"]
    after = [g for g in r["gaps"] if g["t"] >= t_cont - 0.05]
    assert after, r
    print(f"  {node} resynchronised {after[0]['t'] - t_cont:.3f} s after the continue, "
          f"samples {after[0]['from']}..{after[0]['to'] - 1} skipped")
    assert after[0]["t"] - t_cont <= RESYNC_WITHIN, (after[0], t_cont)
    # ... to a current sample: the jump spans the stall
    assert after[0]["to"] - after[0]["from"] >= 0.9 * stall / TS, after[0]
    # every loop node served the run to its end (within RESYNC_WITHIN: the controller is
    # stopped first when the plant is done, a backlog of a loaded moment left unserved)
    for name in ("controller", "identifier", "sensitivity", "augmented_output"):
        assert s["node_stats"][name]["next_sample"] >= n - RESYNC_WITHIN / TS, (
            name, s["node_stats"][name])
    # the watchdog: engaged while the controller was stopped, released once it was back
    wd = s["watchdog"]
    assert not wd["engaged_at_end"], wd
    if node == "controller":
        assert wd["engagements"] >= 1 and wd["released"] == wd["engagements"], wd
        released = [e["released_t"] for e in wd["events"] if e["released_t"] >= t_cont]
        print(f"  watchdog released {released[0] - t_cont:.3f} s after the continue")
        assert released and released[0] - t_cont <= RESYNC_WITHIN, (wd, t_cont)
        # the commands of the stall are missing from the bag, and reported as a gap
        assert s["gaps"]["plant/command"]["missing"] >= 0.9 * stall / TS, s["gaps"]
        # ... and each was a deadline miss of the plant, counted at its sample and named
        gap = after[0]
        missed = set(s["node_stats"]["plant_sim"]["missed_samples"])
        stalled = set(range(gap["from"] + 1, min(gap["to"] - 1, gap["from"] + 100)))
        assert stalled <= missed or len(missed) == 100, (gap, sorted(missed)[:20])
        assert s["deadline_misses"] >= 0.9 * stall / TS, s["deadline_misses"]
        assert any(x.startswith(f"deadline misses: {s['deadline_misses']} of {n} samples")
                   for x in s["reasons"]), s["reasons"]
    # the summary names what happened; the metrics are over the samples that exist
    assert rc == 1 and not s["ok"]
    assert any(x.startswith(f"{node} resynchronised") for x in s["reasons"]), s["reasons"]
    assert math.isfinite(s["rmse"]) and math.isfinite(s["rmse_last_third"])
    # tracking returned: the last third tracks as the project defines it
    assert s["rmse_last_third"] <= TRACKS * s["yd_peak_to_peak"], (
        s["rmse_last_third"], s["yd_peak_to_peak"])


INJECT_LATER_OUTPUT = """
import sys
from std_msgs.msg import Float64MultiArray
from neuro_mrac import topics
from neuro_mrac.nodes.discovery import discovered_subscribers
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.plant_contract import Probe
from neuro_mrac.wire import Codec
p = Probe(int(sys.argv[1]))
name = topics.PLANT_OUTPUT.name
pub = p.node.create_publisher(Float64MultiArray, name, qos_profile(topics.LOOP_QOS))
graph = {"identifier", "controller", "augmented_output", "reference_model"}
p.spin_until(lambda: len(p.outputs) > 20 and graph <= discovered_subscribers(p.node, name)[1]
             and pub.get_subscription_count() >= discovered_subscribers(p.node, name)[0], 30)
k = p.outputs[-1].k + 500     # a valid y(k) far enough ahead that the loop is not there yet
pub.publish(Codec.of(topics.PLANT_OUTPUT.fields).encode(k, [0.0, 0.0]))
p.spin(0.5)
print("INJECTED", k, flush=True)
p.close()
"""


def test_lockstep_input_lost_for_good_fails_the_run_at_once(domain, tmp_path):
    """y(k+500) arriving before y(k+1): the nodes fail at once naming the topic and the k lost."""
    o = Orchestrator([find_config("example1"), "--duration", 60, "--no-bag"], domain, tmp_path)
    o.wait_started()
    inj = subprocess.run([sys.executable, "-c", INJECT_LATER_OUTPUT, str(domain)], cwd=ROOT,
                         env=ros_env(domain), capture_output=True, text=True, timeout=60)
    t_injected = time.monotonic()
    assert "INJECTED" in inj.stdout, inj.stderr
    rc = o.wait(60)
    took = time.monotonic() - t_injected
    s = o.summary()
    assert rc == 1 and not s["ok"], o.stderr
    assert "lockstep input lost: plant/output[" in o.stderr, o.stderr
    assert s["reasons"][0].startswith("node "), s["reasons"]
    assert took < 5.0, took    # not the 5 s stall_timeout


# Example 6 (the quadruple tank, n = r = 2, Ts = 0.1 s) at a speed-up of 5: a sample every
# 20 ms of wall time, the margin sample time above, the plant stepping 0.1 s per sample.
# The in-process loop holds both levels at the operating point from ~50 s of plant time
# on; the controller is stopped at ~70 s for 2 s of wall time (100 samples, 10 s of plant
# time with both pumps off: the lower tanks drain by 1-3 cm), then continued. A stall of
# the host shows 5 times longer to the plant (a 0.1 s stall engages the watchdog's 0.5 s
# of plant time): on a host shared with other realtime graphs (load 10, 10-25 % misses)
# the levels were disturbed before the stop too (doc/graph.md).
MIMO_SPEEDUP = 5
MIMO_STALL_AT = 14.0          # s of wall time after the start: ~700 samples
MIMO_DURATION = 125.0         # s of plant time: 25 s of wall time
MIMO_SETTLE = 200             # samples (20 s of plant time) after the jump to regain tracking
MIMO_BACK = 200               # samples it must track over from then on
MIMO_WINDOW = 200             # samples before the stop the loop is tracking over


def window_rmse(y: np.ndarray, yd: np.ndarray, ks: range) -> np.ndarray:
    """Per output, the rmse of y - yd over the samples ``ks`` that both have."""
    e = (y - yd)[ks.start:ks.stop]
    return np.sqrt(np.nanmean(e ** 2, axis=0))


@pytest.mark.realtime
def test_mimo_controller_stopped_2s_resynchronises_and_tracking_returns(domain, tmp_path):
    """Example 6 in realtime: the controller jumps over a 2 s stop; both levels track again."""
    cfg, traj = find_config("example6"), tmp_path / "t.npz"
    stall, wall_ts = 2.0, 0.1 / MIMO_SPEEDUP
    rc, s, t_cont, err = run(tmp_path, domain, MIMO_DURATION, "controller", stall, cfg,
                             MIMO_STALL_AT, ("--speedup", MIMO_SPEEDUP, "--trajectory", traj))
    n = round(MIMO_DURATION / 0.1)
    assert s["samples"] == n and s["speedup"] == MIMO_SPEEDUP, err
    r = s["resyncs"].get("controller")
    assert r is not None, s["resyncs"]
    after = [g for g in r["gaps"] if g["t"] >= t_cont - 0.05]
    assert after, r
    gap = after[0]
    print(f"controller resynchronised {gap['t'] - t_cont:.3f} s after the continue, samples "
          f"{gap['from']}..{gap['to'] - 1} skipped; misses {s['deadline_misses']}, "
          f"reasons {s['reasons']}")
    assert gap["t"] - t_cont <= RESYNC_WITHIN, (gap, t_cont)
    assert gap["to"] - gap["from"] >= 0.9 * stall / wall_ts, gap
    # the watchdog engaged with the safe command and released once the controller was back
    wd = s["watchdog"]
    assert not wd["engaged_at_end"], wd
    assert wd["engagements"] >= 1 and wd["released"] == wd["engagements"], wd
    released = [e["released_t"] for e in wd["events"] if e["released_t"] >= t_cont]
    assert released and released[0] - t_cont <= RESYNC_WITHIN, (wd, t_cont)
    # the stall's samples are the plant's deadline misses, counted and named
    missed = set(s["node_stats"]["plant_sim"]["missed_samples"])
    stalled = set(range(gap["from"] + 1, min(gap["to"] - 1, gap["from"] + 100)))
    assert stalled <= missed or len(missed) == 100, (gap, sorted(missed)[:20])
    assert any(x.startswith(f"deadline misses: {s['deadline_misses']} of {n} samples")
               for x in s["reasons"]), s["reasons"]
    assert any(x.startswith("controller resynchronised") for x in s["reasons"]), s["reasons"]
    assert rc == 1 and not s["ok"]
    # the commands the stall never sent are missing samples, not a divergence
    assert not s["diverged"] and not any(x.startswith("diverged") for x in s["reasons"])
    for name in ("controller", "identifier", "sensitivity", "augmented_output"):
        assert s["node_stats"][name]["next_sample"] >= n - RESYNC_WITHIN / wall_ts, (
            name, s["node_stats"][name])
    # tracking: each level, over the window before the stop, and over MIMO_BACK samples
    # from MIMO_SETTLE after the jump, within 5 % of the experiment's step in it (yd holds
    # its first level in a 125 s run: the step the config takes next)
    t = np.load(traj)
    y, yd = t["plant.output"][:, :2], t["reference"][:, 2:4]
    raw = yaml.safe_load(cfg.read_text())["reference_model"]["ros__parameters"]
    levels = np.asarray(raw["levels"]).reshape(-1, 2)
    bound = TRACKS * (levels.max(axis=0) - levels.min(axis=0))
    before = window_rmse(y, yd, range(gap["from"] - MIMO_WINDOW, gap["from"]))
    stalled_rmse = window_rmse(y, yd, range(gap["from"], gap["to"] + 50))
    assert gap["to"] + MIMO_SETTLE + MIMO_BACK <= n, gap     # the window is in the run
    back = window_rmse(y, yd, range(gap["to"] + MIMO_SETTLE, gap["to"] + MIMO_SETTLE
                                    + MIMO_BACK))
    print(f"rmse per level (cm): before {before.round(4)}, stalled {stalled_rmse.round(4)}, "
          f"from {MIMO_SETTLE} samples after the jump {back.round(4)}; bound {bound}")
    assert np.all(before <= bound), (before, bound)
    assert np.any(stalled_rmse > bound), stalled_rmse    # the stop did disturb the levels
    assert np.all(back <= bound), (back, bound)
