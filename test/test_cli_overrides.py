"""One set of experiment overrides for sim, run and sweep, resolved once into the config."""

import json
import subprocess
import sys

import pytest
from conftest import ROOT, assert_timing_only, find_config, run_orchestrator

from neuro_mrac.cli import build_parser
from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.schema import ConfigError
from neuro_mrac.simulate import overrides_from
from neuro_mrac.sweep import sweep

EXAMPLE1 = ROOT / "config" / "example1.yaml"
OPTIONS = ["--duration", "0.5", "--mode", "realtime", "--pipelined",
           "-p", "sample_time:=0.004", "-p", "rate_a0:=0.2", "-p", "a:=[0.3, 0.1]"]
EXPECTED = {"duration": 0.5, "mode": "realtime", "pipelined": True, "sample_time": 0.004,
            "rate_a0": 0.2, "a": [0.3, 0.1]}


@pytest.mark.parametrize("command", ["sim", "run", "sweep"])
def test_every_loop_command_takes_the_same_overrides(command):
    """sim, run and sweep parse the same options into the same overrides."""
    args = build_parser().parse_args([command, str(EXAMPLE1), *OPTIONS])
    assert overrides_from(args) == EXPECTED


def test_named_options_win_over_p():
    """--duration wins over -p duration:=..."""
    args = build_parser().parse_args(["sim", str(EXAMPLE1), "-p", "duration:=9",
                                      "--duration", "0.5"])
    assert overrides_from(args)["duration"] == 0.5


def test_overrides_reach_every_section_that_declares_them():
    """a shared override reaches every node; any other, each section declaring it."""
    cfg = load_config(EXAMPLE1, EXPECTED)
    for node in cfg.sections:
        if "sample_time" in cfg.params(node):
            assert cfg.params(node)["sample_time"] == 0.004, node
    assert cfg.samples == 125 and cfg.experiment["mode"] == "realtime"
    assert cfg.params("controller")["rate_a0"] == 0.2 and cfg.params("controller")["pipelined"]
    assert "rate_a0" not in cfg.params("identifier")
    assert cfg.params("reference_model")["a"] == [0.3, 0.1]


@pytest.mark.parametrize("param, match", [
    ("rat_a0:=0.2", "unknown parameter 'rat_a0' \\(did you mean 'rate_a0'\\?\\)"),
    ("rate_ao:=0.2", "did you mean 'rate_a0' or 'rate_a1'\\?"),
    ("sample_time:=fast", "'sample_time' must be a number"),
    ("sample_time=0.004", "expected NAME:=VALUE"),
])
def test_a_bad_override_is_one_line(param, match):
    """a misspelt, mistyped or malformed -p is refused before anything runs, exit 2."""
    proc = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "sim", str(EXAMPLE1),
                           "-p", param], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    with pytest.raises(ConfigError, match=match):
        load_config(EXAMPLE1, overrides_from(build_parser().parse_args(
            ["sim", str(EXAMPLE1), "-p", param])))


@pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)
def test_sim_and_sweep_run_the_overridden_experiment(tmp_path):
    """sim --json and one sweep row equal the loop of the overridden config."""
    over = {"duration": 0.6, "sample_time": 0.002, "rate_a0": 0.2}
    want = run_loop(load_config(EXAMPLE1, {**over, "seed": 2}), record_weights=False).summary()
    out = tmp_path / "s.json"
    subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "sim", str(EXAMPLE1), "--seed", "2",
                    "--duration", "0.6", "-p", "sample_time:=0.002", "-p", "rate_a0:=0.2",
                    "--json", str(out), "--quiet"], cwd=ROOT, check=True, timeout=60)
    got = json.loads(out.read_text())
    assert got["samples"] == 300
    assert got["rmse"] == want["rmse"]
    row = sweep(EXAMPLE1, [2], jobs=1, overrides=over)["runs"][0]
    assert row["samples"] == 300 and row["rmse"] == want["rmse"]


@pytest.mark.ros
@pytest.mark.realtime
def test_realtime_run_with_a_sample_time_override_counts_its_samples(domain, tmp_path):
    """-p sample_time:=0.02 reaches the plant and the orchestrator: 100 samples in 2 s.

    20 ms: a sample time with margin on a loaded 2-core host (README, Test); --force: the
    sustainable-rate check has its own test (test_graph_sustainable.py).
    """
    rc, s, err = run_orchestrator([find_config("example1"), "--mode", "realtime",
                                   "--duration", 2.0, "-p", "sample_time:=0.02", "--no-bag",
                                   "--force"], domain, tmp_path)
    assert s is not None and s["failure"] is None, err
    assert_timing_only(rc, s)          # ok, or a loaded host's stall named as such
    assert s["samples"] == s["samples_expected"] == 100
    assert "started (100 samples, realtime" in err
    # the plant stepped on a 20 ms clock: the run took ~2 s of wall time, not 0.1 s or 20 s
    assert 1.9 <= s["wall_s"] <= 2.3, s["wall_s"]
