"""Realtime mode: the plant samples on its own clock and reports misses and jitter.

Ts = 20 ms, a sample time with margin on a loaded 2-core host (README, Test), under the
default miss budget (1 %): what is held is the plant's clock (the run takes its samples'
wall time), the accounting (the summary's misses are the plant's, the jitter reported)
and the verdict (ok, no reasons); at a speed-up, the plant's sample time stepped in
less wall time with every sample as in process. How many misses a machine makes at 4,
2 and 1.5 ms is a measurement: bench/realtime_bench.py.
"""

import numpy as np
import pytest
from conftest import assert_timing_only, find_config, run_orchestrator

from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

TS = 0.02


def test_realtime_run_is_paced_by_the_plant_and_reports_misses_and_jitter(domain, tmp_path):
    cfg = tmp_path / "rt.yaml"
    cfg.write_text(find_config("example1").read_text()
                   .replace("sample_time: 0.001", f"sample_time: {TS}"))
    assert f"sample_time: {TS}" in cfg.read_text()
    # --force: the sustainable-rate check has its own test (test_graph_sustainable.py)
    rc, s, err = run_orchestrator([cfg, "--duration", 3.0, "--mode", "realtime", "--no-bag",
                                   "--force"], domain, tmp_path)
    assert s is not None, err
    assert s["mode"] == "realtime" and s["samples"] == 150
    # paced by the wall clock, not by the loop
    assert 2.9 <= s["wall_s"] <= 3.3, s["wall_s"]
    j = s["jitter"]
    assert set(j) == {"p50_ms", "p99_ms", "max_ms"}
    assert 0 < j["p50_ms"] <= j["p99_ms"] <= j["max_ms"]
    assert j["p50_ms"] < TS * 1e3, j    # typically well under one sample late
    misses = s["deadline_misses"]
    plant = s["node_stats"]["plant_sim"]
    assert isinstance(misses, int) and misses == plant["deadline_misses"]
    assert len(plant["missed_samples"]) == min(misses, 100)   # each at its sample (first 100)
    assert s["metrics"] and not s["metrics"]["diverged"]
    assert s["deadline_miss_budget"] == 0.01
    # the verdict follows the accounting: within the budget and no resync, ok with no
    # reasons; otherwise not ok for timing reasons alone, each named (a stall of a loaded
    # host)
    within = misses <= s["deadline_miss_budget"] * s["samples"] and not s["resyncs"]
    assert (rc == 0 and s["ok"] and s["reasons"] == []) if within else not s["ok"], (
        misses, s["reasons"], err)
    assert_timing_only(rc, s)


def served_in_full(s: dict) -> int:
    """The samples every node served in full: before the first miss, gap or lagged input
    left out anywhere (a loaded host's doing, not the speed-up's)."""
    firsts = [s["samples"]]
    for st in s["node_stats"].values():
        if not st:
            continue
        firsts += st.get("missed_samples", [])[:1]
        firsts += [g["from"] for g in (st.get("resynced") or {}).get("gaps", [])][:1]
        if st.get("first_incomplete_sample") is not None:
            firsts.append(st["first_incomplete_sample"])
    return min(firsts)


def test_a_speedup_keeps_every_sample_as_the_in_process_loop(domain, tmp_path):
    """the public suite's tank (Ts = 0.1 s) at 5x: a sample every 20 ms, each as in process.

    A realtime run computes what the in-process loop does for every sample whose inputs
    all arrived in time; the speed-up changes only the wall clock. (Every sample of 80
    was, in runs beside another suite; a run beside several lost 5 to one stall.)
    """
    cfg, traj, speedup, duration = find_config("tank"), tmp_path / "t.npz", 5, 8.0
    rc, s, err = run_orchestrator([cfg, "--duration", duration, "--mode", "realtime",
                                   "--no-bag", "--force", "--speedup", speedup,
                                   "--trajectory", traj], domain, tmp_path)
    assert s is not None, err
    n = round(duration / 0.1)
    full = served_in_full(s)
    print(f"speedup {s['speedup']}: {s['samples']} samples in {s['wall_s']:.3f} s, misses "
          f"{s['deadline_misses']}, resyncs {s['resyncs']}, served in full: {full}")
    assert s["failure"] is None and s["speedup"] == speedup and s["samples"] == n, err
    assert s["wall_s"] == pytest.approx(n * 0.1 / speedup, rel=0.05), s["wall_s"]
    assert full >= n // 4, (full, s["reasons"])        # enough to compare
    assert_timing_only(rc, s)
    sig = np.load(traj)
    loop = run_loop(load_config(cfg, {"duration": duration, "mode": "lockstep"}),
                    record_weights=False)
    # y(k+1) follows u(k): sample `full` itself is still the loop's
    assert np.array_equal(sig["plant.output"][:full + 1, 0],
                          np.asarray(loop.y).reshape(-1)[:full + 1])
    assert np.array_equal(sig["plant.command"][:full, 0],
                          np.asarray(loop.u).reshape(-1)[:full])
