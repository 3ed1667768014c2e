"""Realtime runs are checked against what this machine sustains for the graph."""

import argparse
import json
import subprocess

import pytest
from conftest import CONFIGS, PYTHON, ros_env

from neuro_mrac.core.config import load_config
from neuro_mrac.orchestrator import REALTIME_MARGIN, calibration_key

pytestmark = pytest.mark.ros

EXAMPLE1 = CONFIGS / "example1.yaml"   # Ts = 1 ms, the paper's rate


def neuro_mrac_run(args, domain, tmp_path, cache):
    env = ros_env(domain, XDG_CACHE_HOME=str(cache), TMPDIR=str(tmp_path))
    return subprocess.run([PYTHON, "-m", "neuro_mrac.cli", "run", *map(str, args),
                           "--domain-id", str(domain), "--quiet", "--json", "-"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)


def seed_cache(cache, rate):
    args = argparse.Namespace(no_bag=False, param=[])
    key = calibration_key(load_config(EXAMPLE1), args)
    path = cache / "neuro_mrac" / "sustainable.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({key: {"lockstep_samples_per_s": rate,
                                      "measured": "2026-01-01T00:00:00Z"}}))


def test_sample_time_below_the_cached_figure_is_refused_in_one_line(domain, tmp_path):
    """a cached 500 samples/s (Ts >= 3 ms): 1 ms is refused, exit 2, naming figure and ways out."""
    seed_cache(tmp_path / "cache", 500.0)
    p = neuro_mrac_run([EXAMPLE1, "--mode", "realtime", "--duration", 1], domain, tmp_path,
                       tmp_path / "cache")
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    line = lines[0]
    assert "500 samples/s" in line and f"{REALTIME_MARGIN / 500.0 * 1e3:.2f} ms" in line, line
    assert "--mode lockstep" in line and "--force" in line and "sample time" in line, line
    assert "Traceback" not in p.stderr and p.stdout == ""


def test_realtime_at_1ms_keeps_up_or_refuses(domain, tmp_path):
    """no cached figure: the graph is measured first; 1 ms then either runs well or is refused."""
    cache = tmp_path / "cache"
    p = neuro_mrac_run([EXAMPLE1, "--mode", "realtime", "--duration", 2], domain, tmp_path,
                       cache)
    assert "measuring what this machine sustains" in p.stderr, p.stderr
    entry = next(iter(json.loads((cache / "neuro_mrac" / "sustainable.json").read_text())
                      .values()))
    rate = entry["lockstep_samples_per_s"]
    print(f"lockstep {rate:.0f} samples/s: realtime needs Ts >= "
          f"{REALTIME_MARGIN / rate * 1e3:.2f} ms; exit {p.returncode}")
    if REALTIME_MARGIN / rate > 0.001:
        assert p.returncode == 2, p.stderr
        assert p.stderr.strip().splitlines()[-1].startswith("neuro-mrac run: error: realtime")
        # the second time the cached figure answers at once, without measuring again
        q = neuro_mrac_run([EXAMPLE1, "--mode", "realtime", "--duration", 2], domain,
                           tmp_path, cache)
        assert q.returncode == 2 and "measuring" not in q.stderr, q.stderr
    else:   # a machine that sustains 1 kHz: the run must keep up
        s = json.loads(p.stdout[p.stdout.index("{"):])
        assert p.returncode == 0 and s["ok"], (s["reasons"], p.stderr)
