"""Lockstep node graph == in-process loop, signal by signal; two graphs side by side."""

from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, Orchestrator, find_config, run_orchestrator

from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop
from neuro_mrac.registry import LOOP_NODES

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
    if "--compose" in extra:   # every loop node in the one container process
        assert summary["processes"] == {"container": list(LOOP_NODES)}, summary["processes"]
        assert len(set(summary["pids"].values())) == 1
    else:
        assert summary["processes"] == {n: [n] for n in LOOP_NODES}, summary["processes"]
    err_max = compare(traj, config, {"duration": duration, **(overrides or {})})
    assert err_max <= TOL, err_max
    print(f"{Path(config).name} {duration} s: max |graph - loop| = {err_max:.3g}")
    return summary


# Past switch-in (the first sample NNC learns at: k = 335 for Example 1 and 878 for
# Example 5, seed 0) by at least 2 s, so the controller's learning path, with J(k-1) or
# pipelined J(k-2), is compared across processes; Example 5 adds the Gauss-Newton step
# and the increment identifier (both chosen from the warm-up), Example 4 (switch-in at
# k = 200, 10 ms) NNC's weak initial feedback paths, chosen by the controller node; on
# Examples 1 and 4 the augmented-output node chooses eq 4's A from the reference at
# sample 101.
PAST_SWITCH_IN_S = 2.0
SUMMARY_KEYS = ("rmse", "rmse_last_third", "max_abs_error_last_third",
                "identifier_rmse_last_third", "u_total_variation_per_s_last_third")


# The CI's numpy pass runs one of them again (test_numpy_pass.py): Example 5, one process
# per node, whose nodes run the Gauss-Newton step and the increment identifier on the
# numpy reference, as sim does.
EQUIVALENCE_RUNS = [
    pytest.param(stem, duration, pipelined, processes,
                 id=f"{stem}-{duration}-{mode}-{processes}",
                 marks=[pytest.mark.kernel] if (stem, pipelined, processes) ==
                 ("example5", False, "separate") else [])
    for processes in ("separate", "composed")
    for pipelined, mode in ((False, "lockstep"), (True, "pipelined"))
    for stem, duration in (("example1", 2.4), ("example5", 2.9), ("example4", 4.5))] + [
    # the dead zone of adaptation, chosen by the controller node from the noise it sees
    # after switch-in (at sample ~1800) and applied from then on
    pytest.param("example5_noisy", 2.9, False, "separate",
                 id="example5_noisy-2.9-lockstep-separate")]


@pytest.mark.parametrize("stem, duration, pipelined, processes", EQUIVALENCE_RUNS)
def test_graph_equals_in_process_loop_past_switch_in(stem, duration, pipelined, processes,
                                                      domain, tmp_path):
    """graph == loop, every signal and the summary figures, 2 s into learning; one process
    per node, or every node in one container (--compose)."""
    config = find_config(stem)
    if config is None:
        pytest.skip(f"no config/**/{stem}.yaml in this tree")
    if pipelined:
        # set in the file, as a user would: each node reads it from /**
        text = config.read_text()
        config = tmp_path / f"{stem}.yaml"
        config.write_text(text.replace("    mode: lockstep",
                                       "    mode: lockstep\n    pipelined: true"))
    cfg = load_config(config, {"duration": duration})
    assert cfg.params("controller")["pipelined"] is pipelined
    ref = run_loop(cfg, record_weights=False)
    if stem in ("example4", "example5", "example5_noisy"):
        assert cfg.params("controller")["step_rule"] == "gauss_newton"
        assert ref.choices["identifier.predict_increment"].startswith("on"), ref.choices
    if stem == "example5_noisy":
        assert "(noise)" in ref.choices["controller.dead_zone"], ref.choices
    # eq 4's A, chosen by the augmented-output block from the reference at sample 101
    # (before the controller learns): the graph's block must choose it alike (Example 5's
    # yd = r moves at its steps only: A stays at the floor, 0.6, nothing is chosen)
    if stem.startswith("example5"):
        assert "augmented_output.A" not in ref.choices, ref.choices
    else:
        assert ref.choices["augmented_output.A"].startswith("= 0.6 I, B = 0 at sample 101"), \
            ref.choices
    if stem == "example4":
        assert ref.choices["controller.feedback_init"].startswith("y and u"), ref.choices
    learning = np.flatnonzero(ref.field("controller/status", "learning_rate") > 0)
    assert learning.size and (cfg.samples - learning[0]) * cfg.experiment["sample_time"] \
        >= PAST_SWITCH_IN_S, learning[:1]
    s = check_run(config, domain, tmp_path, duration,
                  ("--compose",) if processes == "composed" else ())
    assert s["pipelined"] is pipelined
    assert s["samples"] == cfg.samples
    assert s["topics"]["plant/command"]["published"] == s["samples"]
    want = ref.summary()
    for key in SUMMARY_KEYS:
        assert abs(s[key] - want[key]) <= TOL, (key, s[key], want[key])


@pytest.mark.parametrize("processes", ["separate", "composed"])
def test_paper_example1_ten_controller_steps_per_sample_equal_the_loop(processes, domain,
                                                                       tmp_path):
    """config/paper/example1.yaml (Remark 2 on, controller at 0.1 ms: 10 learning steps per
    plant sample, Delta V in the status): the graph reproduces the loop sample by sample."""
    config = CONFIGS / "paper" / "example1.yaml"
    assert load_config(config).params("controller")["updates_per_sample"] == 10
    s = check_run(config, domain, tmp_path, 0.4,
                  ("--compose",) if processes == "composed" else ())
    assert s["error_shrank_samples"] > 0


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
