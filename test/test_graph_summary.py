"""What `neuro-mrac run` prints and writes: a short text summary, the full JSON to a file."""

import json

import pytest
from conftest import Orchestrator, find_config

from neuro_mrac.bag.report import report

pytestmark = pytest.mark.ros


def test_text_summary_on_stdout_and_json_file_agree_with_the_bag(domain, tmp_path):
    """stdout carries the headline figures; the JSON file the sim fields, bag and counts."""
    js = tmp_path / "run.json"
    o = Orchestrator([find_config("example1"), "--duration", "0.3", "--json", js], domain,
                     tmp_path)
    assert o.wait(90) == 0, o.stderr
    out = o.stdout
    assert "{" not in out
    for key in ("rmse_last_third", "samples_per_s", "deadline_misses", "messages_recorded"):
        assert key in out, key
    s = json.loads(js.read_text())
    assert s["ok"] and s["samples"] == 300 and s["data_lost"] == []
    for key in ("rmse", "rmse_last_third", "max_abs_error_last_third",
                "identifier_rmse_last_third", "diverged", "samples", "wall_s",
                "samples_per_s", "deadline_misses", "dropped_messages", "bag"):
        assert key in s, key
    assert s["rmse_last_third"] == s["metrics"]["rmse_last_third"]
    assert f"{s['samples']} " in out or f"{s['samples']}\n" in out
    # the bag alone gives the same figure (report reads it without ROS)
    assert report(s["bag"])["rmse_last_third"] == pytest.approx(s["rmse_last_third"],
                                                                rel=1e-12)
    assert all(c["recorded"] == c["published"] for c in s["topics"].values())
