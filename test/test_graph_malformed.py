"""Malformed messages on every input topic are dropped and counted; the loop is unharmed."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, Orchestrator, find_config, ros_env

from neuro_mrac import topics
from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop

pytestmark = pytest.mark.ros

INPUTS = ("plant/output", "plant/command", "reference", "augmented_output",
          "identifier/weights", "sensitivity")
KINDS = {"length": "length", "nan": "non_finite", "layout": "layout", "stale": "stale",
         "index": "index"}


def test_malformed_inputs_are_dropped_counted_and_harmless(domain, tmp_path):
    config = find_config("example1")
    duration = 5.0
    traj = tmp_path / "traj.npz"
    plan = [[t, kind] for t in INPUTS for kind in KINDS]
    # the injector starts with the graph: its imports and discovery overlap the graph's
    # start-up, so its messages arrive while every node still runs (held below)
    inj = subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.path.insert(0, 'test'); import conftest; "
                               "conftest.inject_main()", json.dumps(plan), str(config)],
        cwd=ROOT, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    o = Orchestrator([config, "--duration", duration, "--no-bag", "--trajectory", traj],
                     domain, tmp_path)
    try:
        out, err = inj.communicate(timeout=90)
    finally:
        inj.kill()
    assert "INJECTED" in out, err
    assert o.wait(120) == 0, o.stderr
    s = o.summary()
    assert s["ok"], s["failure"]
    assert o.proc.returncode == 0
    progressed = s["samples"]
    assert progressed == s["samples_expected"]
    # published while every node still ran: at least 500 samples before the end
    at = int(out.split("at plant sample")[1])
    assert at < progressed - 500, (at, progressed)
    dropped = s["dropped_messages"]
    for t in INPUTS:
        for node in topics.TOPICS_BY_NAME[t].subscribers:
            if node == "recorder":
                continue
            got = dropped.get(node, {}).get(t, {})
            for kind, cause in KINDS.items():
                if kind == "stale" and node == "plant_sim":
                    assert got.get("stale", 0) + got.get("late", 0) == 1, (node, t, got)
                    continue
                assert got.get(cause) == 1, (node, t, kind, got)
    # the loop itself never saw them: still identical to the in-process loop
    ref = run_loop(load_config(config, {"duration": duration})).signals
    z = np.load(traj)
    for topic in ("plant/output", "plant/command", "sensitivity", "augmented_output"):
        a, b = ref[topic], z[topic.replace("/", ".")]
        assert np.nanmax(np.abs(a - b)) <= 1e-9, topic
