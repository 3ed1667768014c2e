"""Lockstep node graph == in-process loop, signal by signal; two graphs side by side."""

import numpy as np
import pytest
from conftest import CONFIGS, Orchestrator, find_config, run_orchestrator

from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop

pytestmark = pytest.mark.ros
TOL = 1e-9


def compare(npz_path, config_path, overrides):
    """Max |graph - loop| over every captured signal; NaN where and only where the loop has."""
    ref = run_loop(load_config(config_path, overrides)).signals
    got = np.load(npz_path)
    worst = 0.0
    for topic, a in ref.items():
        key = topic.replace("/", ".")
        if topic == "identifier/weights":
            continue  # not captured (sensitivity, which uses them, is compared)
        b = got[key]
        assert b.shape == a.shape, topic
        assert (np.isnan(a) == np.isnan(b)).all(), f"{topic}: missing or extra samples"
        if np.isfinite(a).any():
            worst = max(worst, float(np.nanmax(np.abs(a - b))))
    return worst


def check_run(config, domain, tmp_path, duration, extra=(), overrides=None):
    traj = tmp_path / f"traj-{domain}.npz"
    rc, summary, err = run_orchestrator([config, "--duration", duration, "--no-bag",
                                         "--trajectory", traj, *extra], domain, tmp_path)
    assert rc == 0, err
    assert summary["ok"] and summary["samples"] == summary["samples_expected"]
    assert summary["dropped_messages"] == {}
    err_max = compare(traj, config, {"duration": duration, **(overrides or {})})
    assert err_max <= TOL, err_max
    return summary


@pytest.mark.parametrize("stem", ["example1", "example5"])
def test_lockstep_equals_in_process_loop(stem, domain, tmp_path):
    config = find_config(stem)
    if config is None:
        pytest.skip(f"no config/**/{stem}.yaml in this tree")
    s = check_run(config, domain, tmp_path, 0.4)
    assert s["samples"] == round(0.4 / load_config(config).experiment["sample_time"])
    assert s["topics"]["plant/command"]["published"] == s["samples"]


def test_paper_example1_ten_controller_steps_per_sample_equal_the_loop(domain, tmp_path):
    """config/paper/example1.yaml (Remark 2 on, controller at 0.1 ms: 10 learning steps per
    plant sample, eq 15 in the status): the graph reproduces the loop sample by sample."""
    config = CONFIGS / "paper" / "example1.yaml"
    assert load_config(config).params("controller")["updates_per_sample"] == 10
    s = check_run(config, domain, tmp_path, 0.4)
    assert s["eq15_samples"] > 0


def test_pipelined_equals_in_process_loop(domain, tmp_path):
    check_run(find_config("example1"), domain, tmp_path, 0.3, ["--pipelined"],
              {"pipelined": True})


def test_two_graphs_on_two_domains_do_not_cross(domain, domain2, tmp_path):
    """Two runs at once with different seeds: each reproduces its own loop exactly."""
    config = find_config("example1")
    runs = []
    for d, seed in ((domain, 3), (domain2, 4)):
        traj = tmp_path / f"traj-{d}.npz"
        runs.append((Orchestrator([config, "--duration", 0.3, "--seed", seed, "--no-bag",
                                   "--trajectory", traj], d, tmp_path), traj, seed))
    for o, traj, seed in runs:
        assert o.wait(120) == 0, o.stderr
        s = o.summary()
        assert s["ok"] and s["dropped_messages"] == {}, s
        # crosstalk would show as extra messages per topic
        assert all(v["captured"] == v["published"] for v in s["topics"].values()
                   if "captured" in v), s["topics"]
        assert compare(traj, config, {"duration": 0.3, "seed": seed}) <= TOL
