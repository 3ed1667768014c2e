"""Realtime mode: the plant samples on its own clock at Ts = 4 ms and reports misses/jitter."""

import pytest
from conftest import find_config, run_orchestrator

pytestmark = [pytest.mark.ros, pytest.mark.realtime]


def test_realtime_4ms_runs_and_reports_misses_and_jitter(domain, tmp_path):
    cfg = tmp_path / "rt.yaml"
    # the budget this test allows a loaded 2-core machine (below), stated to the run
    cfg.write_text(find_config("example1").read_text()
                   .replace("sample_time: 0.001", "sample_time: 0.004")
                   .replace("    plant: sim", "    plant: sim\n    deadline_miss_budget: 0.05"))
    assert "sample_time: 0.004" in cfg.read_text()
    assert "deadline_miss_budget: 0.05" in cfg.read_text()
    # --force: the sustainable-rate check has its own test (test_graph_sustainable.py)
    rc, s, err = run_orchestrator([cfg, "--duration", 2.0, "--mode", "realtime", "--no-bag",
                                   "--force"], domain, tmp_path)
    assert rc == 0, err
    assert s["mode"] == "realtime" and s["samples"] == 500
    # paced by the wall clock, not by the loop
    assert 1.9 <= s["wall_s"] <= 2.3, s["wall_s"]
    j = s["jitter"]
    assert set(j) == {"p50_ms", "p99_ms", "max_ms"}
    assert 0 < j["p50_ms"] <= j["p99_ms"] <= j["max_ms"]
    assert j["p50_ms"] < 4.0, j    # typically well under one sample late
    misses = s["deadline_misses"]
    assert isinstance(misses, int) and misses == s["node_stats"]["plant_sim"]["deadline_misses"]
    # a loaded 2-core machine misses a few (startup, scheduling hiccups), never most
    assert misses <= 0.05 * 500, misses
    assert s["metrics"] and not s["metrics"]["diverged"]
    assert s["ok"] and s["reasons"] == [] and s["deadline_miss_budget"] == 0.05
