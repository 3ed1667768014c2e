"""``neuro-mrac report``: metrics from the bag equal summarize() on independently read arrays."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from make_sample_bag import SAMPLE_BAG
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from neuro_mrac.bag.report import report, trajectories
from neuro_mrac.core.metrics import summarize


def _independent_arrays(bag: Path) -> tuple[dict[str, np.ndarray], float]:
    """y, yd, u, y_hat by k through mcap + mcap_ros2 only, labels looked up by name."""
    cols: dict[str, dict[int, float]] = {}
    wanted = {"/plant/output": "y", "/reference": "yd", "/plant/command": "u",
              "/identifier/prediction": "y_hat_next"}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        config = next(m.metadata["config"] for m in reader.iter_metadata()
                      if m.name == "neuro_mrac")
        for _, channel, _, msg in reader.iter_decoded_messages(topics=list(wanted)):
            labels = [d.label for d in msg.layout.dim]
            offset = sum(d.size for d in msg.layout.dim[:labels.index(wanted[channel.topic])])
            cols.setdefault(channel.topic, {})[int(msg.data[0])] = msg.data[offset]
    ts = yaml.safe_load(config)["/**"]["ros__parameters"]["sample_time"]
    ks = sorted(set(cols["/plant/output"]) & set(cols["/reference"])
                & set(cols["/plant/command"]))
    pred = cols["/identifier/prediction"]
    return {
        "k": np.array(ks),
        "y": np.array([cols["/plant/output"][k] for k in ks]),
        "yd": np.array([cols["/reference"][k] for k in ks]),
        "u": np.array([cols["/plant/command"][k] for k in ks]),
        "y_hat": np.array([pred.get(k - 1, math.nan) for k in ks]),
    }, ts


def test_report_metrics_equal_summarize_on_independent_arrays() -> None:
    ind, ts = _independent_arrays(SAMPLE_BAG)
    expected = summarize(ind["y"], ind["yd"], ind["u"], ind["y_hat"], ts)
    got = report(SAMPLE_BAG)
    assert got["sample_time"] == ts and got["sample_time_from"] == "config"
    for key, value in expected.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(got[key]), key
        else:
            assert got[key] == value, key
    assert got["samples"] == len(ind["k"]) > 100 and got["missing_samples"] == 0
    assert not math.isnan(got["identifier_rmse_last_third"])

    arr = trajectories(SAMPLE_BAG)
    assert np.array_equal(arr["k"], ind["k"])
    assert np.array_equal(arr["t"], ind["k"] * ts)
    for name in ("y", "yd", "u"):
        assert np.array_equal(arr[name], ind[name]), name
    assert np.isnan(arr["y_hat"][0])
    np.testing.assert_array_equal(arr["y_hat"], ind["y_hat"])


def test_report_cli_writes_json_and_plot(tmp_path: Path) -> None:
    js, png = tmp_path / "m.json", tmp_path / "fig.png"
    res = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "report", str(SAMPLE_BAG),
                          "--json", str(js), "--plot", str(png)], capture_output=True,
                         text=True, timeout=60, env=dict(os.environ))
    assert res.returncode == 0, res.stderr
    data = json.loads(js.read_text())
    assert f"{data['samples']} samples" in res.stdout and "rmse" in res.stdout
    assert data["samples"] == report(SAMPLE_BAG)["samples"] > 100
    assert data["rmse"] == report(SAMPLE_BAG)["rmse"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_report_override_sample_time_changes_only_the_rate_metric() -> None:
    a = report(SAMPLE_BAG)
    b = report(SAMPLE_BAG, sample_time=0.02)
    assert b["rmse"] == a["rmse"]
    assert b["u_total_variation_per_s_last_third"] == pytest.approx(
        a["u_total_variation_per_s_last_third"] * a["sample_time"] / 0.02, rel=1e-12)


def test_report_counts_the_shrinking_error_as_the_run_summary_does() -> None:
    """the fraction of samples where |e| shrank, from the bag alone, equals the run
    summary's (the orchestrator's bag source into the loop's Trajectory), and needs NNC
    switched in to count a sample."""
    from neuro_mrac.core.loop import Trajectory
    from neuro_mrac.orchestrator import BagSource

    got = report(SAMPLE_BAG)
    n = got["samples"]
    run = Trajectory(got["sample_time"], BagSource(SAMPLE_BAG).signals(n), n, 1.0).summary()
    assert 0 < got["error_shrank_samples"] == run["error_shrank_samples"] < n
    assert got["error_shrank_fraction"] == run["error_shrank_fraction"]
