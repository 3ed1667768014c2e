"""Bad input gives one clear line on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from make_sample_bag import SAMPLE_BAG, child_env, ros_domain

ENV = dict(os.environ)


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "neuro_mrac.cli", *args], capture_output=True,
                          text=True, timeout=60, env=env or ENV)


@pytest.fixture()
def bad_paths(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    text = tmp_path / "notes.mcap"
    text.write_text("hello, not a bag\n")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    shutil.copy(next(SAMPLE_BAG.glob("*.mcap")), broken / "x_0.mcap")
    return {
        "missing": (tmp_path / "no_such_bag", "no bag at"),
        "empty dir": (empty, "is not a bag: no .mcap file"),
        "not mcap": (text, "is not an MCAP file"),
        "bad metadata": (broken, "metadata.yaml: not valid YAML"),
    }


@pytest.mark.parametrize("command", [["bag", "info"], ["bag", "recover"], ["report"],
                                     ["replay"]])
def test_bad_bag_is_one_line_error(command: list[str], bad_paths: dict) -> None:
    for path, message in bad_paths.values():
        res = _cli(*command, str(path), env=child_env(ros_domain(7)))
        assert res.returncode == 2, (command, path, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1, res.stderr
        assert lines[0].startswith(f"neuro-mrac {command[0]}: error: ")
        assert message in lines[0], lines[0]
        assert "Traceback" not in res.stderr + res.stdout


def test_bad_option_values_are_one_line_errors(tmp_path: Path) -> None:
    for args, message in [
        (["replay", str(SAMPLE_BAG), "--rate", "0"], "--rate must be positive"),
        (["replay", str(SAMPLE_BAG), "--topics", "no/such"], "has no topic no/such"),
        (["replay", str(SAMPLE_BAG), "--await-topic", "x"], "only applies with --lockstep"),
        (["report", str(SAMPLE_BAG), "--sample-time", "-1"], "must be positive"),
        (["report", str(SAMPLE_BAG), "--plot", str(tmp_path / "no" / "dir.png")],
         "cannot write plot"),
    ]:
        res = _cli(*args)
        assert res.returncode == 2, (args, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1 and message in res.stderr, res.stderr


def test_report_on_a_bag_without_the_loop_topics(tmp_path: Path) -> None:
    from neuro_mrac.bag.writer import BagWriter
    with BagWriter(tmp_path / "other") as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
    res = _cli("report", str(tmp_path / "other"))
    assert res.returncode == 2
    assert "has no topic 'plant/output'" in res.stderr and "Traceback" not in res.stderr


def test_recorder_rejects_bad_parameters_in_one_line(tmp_path: Path) -> None:
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "keep.txt").write_text("x")
    for param, message in [
        (f"bag_path:={occupied}", "already exists and is not empty"),
        ("config_path:=/no/such/config.yaml", "config_path /no/such/config.yaml"),
        ("node_parameters_json:='[1, 2'", "node_parameters_json is not JSON"),
        ("compression:=rar", "compression 'rar'"),
        ("batch_period:=0.5", "batch_period 0.5"),
    ]:
        args = ["-p", param]
        if not param.startswith("bag_path"):
            args += ["-p", f"bag_path:={tmp_path / 'b'}"]
        res = subprocess.run([sys.executable, "-m", "neuro_mrac.nodes.recorder", "--ros-args",
                              *args], capture_output=True, text=True, timeout=30,
                             env=child_env(ros_domain(7)))
        assert res.returncode == 2, (param, res.stderr)
        assert res.stderr.strip().splitlines() == [res.stderr.strip()], res.stderr
        assert message in res.stderr and "Traceback" not in res.stderr
