"""Realtime runs are checked against what this machine sustains for the graph.

The verdict is measured: a lockstep run gives the first candidate, realtime trials of
the same graph at growing candidates give the smallest sample time whose trial kept
within half the miss budget (orchestrator/calibration.py).
"""

import argparse
import json
import subprocess

import pytest
from conftest import CONFIGS, PYTHON, ros_env

from neuro_mrac.core.config import load_config
from neuro_mrac.orchestrator import REALTIME_MARGIN, calibration_key
from neuro_mrac.orchestrator.calibration import (
    MAX_TRIALS,
    TRIAL_BUDGET_SHARE,
    TRIAL_SAMPLES,
    TRIAL_STEP,
)

pytestmark = pytest.mark.ros

EXAMPLE1 = CONFIGS / "example1.yaml"   # Ts = 1 ms, the paper's rate


def neuro_mrac_run(args, domain, tmp_path, cache):
    env = ros_env(domain, XDG_CACHE_HOME=str(cache), TMPDIR=str(tmp_path))
    return subprocess.run([PYTHON, "-m", "neuro_mrac.cli", "run", *map(str, args),
                           "--domain-id", str(domain), "--quiet", "--json", "-"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)


def seed_cache(cache, rate, ts_min, misses=3):
    args = argparse.Namespace(no_bag=False, param=[])
    key = calibration_key(load_config(EXAMPLE1), args)
    path = cache / "neuro_mrac" / "sustainable.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({key: {
        "lockstep_samples_per_s": rate, "realtime_ts_min": ts_min, "budget": 0.01,
        "trials": [{"ts": ts_min, "samples": TRIAL_SAMPLES, "deadline_misses": misses}],
        "measured": "2026-01-01T00:00:00Z"}}))


def test_sample_time_below_the_cached_verdict_is_refused_in_one_line(domain, tmp_path):
    """a cached verdict of 3 ms: 1 ms is refused, exit 2, naming the trial and the ways out."""
    seed_cache(tmp_path / "cache", 500.0, 0.003)
    p = neuro_mrac_run([EXAMPLE1, "--mode", "realtime", "--duration", 1], domain, tmp_path,
                       tmp_path / "cache")
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    line = lines[0]
    assert "500 samples/s" in line and "realtime needs Ts >= 3.00 ms" in line, line
    assert f"missed 3 of {TRIAL_SAMPLES}" in line, line
    assert "--mode lockstep" in line and "--force" in line and "sample_time:=0.003" in line
    assert "Traceback" not in p.stderr and p.stdout == ""


def test_a_speedup_is_checked_by_its_wall_period(domain, tmp_path):
    """Ts = 4 ms at 2x is a 2 ms wall period: refused against a 3 ms verdict, naming both."""
    seed_cache(tmp_path / "cache", 500.0, 0.003)
    p = neuro_mrac_run([EXAMPLE1, "--mode", "realtime", "--duration", 1, "-p",
                        "sample_time:=0.004", "--speedup", 2], domain, tmp_path,
                       tmp_path / "cache")
    assert p.returncode == 2, p.stderr
    (line,) = p.stderr.strip().splitlines()
    assert "a wall period of 2 ms (Ts = 4 ms at 2x)" in line, line
    assert "--speedup 1.33" in line, line


@pytest.mark.realtime
def test_the_verdict_is_the_smallest_trial_that_kept_within_half_the_budget(domain,
                                                                          tmp_path):
    """no cached verdict: measured first (lockstep, then realtime trials), then applied."""
    cache = tmp_path / "cache"
    p = neuro_mrac_run([EXAMPLE1, "--mode", "realtime", "--duration", 1], domain, tmp_path,
                       cache)
    assert "measuring what this machine sustains" in p.stderr, p.stderr
    entry = next(iter(json.loads((cache / "neuro_mrac" / "sustainable.json").read_text())
                      .values()))
    rate, trials = entry["lockstep_samples_per_s"], entry["trials"]
    print(f"lockstep {rate:.0f} samples/s; trials "
          + ", ".join(f"{t['ts'] * 1e3:.2f} ms: {t['deadline_misses']} of {t['samples']}"
                      for t in trials) + f"; exit {p.returncode}")
    assert rate > 0 and 1 <= len(trials) <= MAX_TRIALS
    # the candidates: REALTIME_MARGIN / rate, then TRIAL_STEP times the one before
    for i, t in enumerate(trials):
        assert t["ts"] == pytest.approx(REALTIME_MARGIN / rate * TRIAL_STEP ** i)
        assert t["samples"] in (0, TRIAL_SAMPLES), t
    allowed = TRIAL_BUDGET_SHARE * entry["budget"] * TRIAL_SAMPLES
    for t in trials[:-1]:    # every trial before the verdict missed too often (or failed)
        assert t["samples"] == 0 or t["deadline_misses"] > allowed, t
    ts_min = entry.get("realtime_ts_min")
    if ts_min is None:       # none passed: said so, and the run is not checked
        assert len(trials) == MAX_TRIALS
        assert "the sample time is not checked" in p.stderr, p.stderr
        return
    last = trials[-1]
    assert ts_min == last["ts"] and last["deadline_misses"] <= allowed, entry
    if ts_min > 0.001:        # 1 ms is below the verdict: refused, in one line
        assert p.returncode == 2, p.stderr
        assert p.stderr.strip().splitlines()[-1].startswith("neuro-mrac run: error: realtime")
        # the second time the cached verdict answers at once, without measuring again
        q = neuro_mrac_run([EXAMPLE1, "--mode", "realtime", "--duration", 1], domain,
                           tmp_path, cache)
        assert q.returncode == 2 and "measuring" not in q.stderr, q.stderr
    else:                     # this machine sustains 1 kHz: the run went ahead
        assert "error: realtime" not in p.stderr, p.stderr
