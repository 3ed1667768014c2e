"""Replay: lockstep into a freshly started identifier reproduces its recorded weights;
timed replay into the recorder reproduces the bag."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from make_sample_bag import (
    ROOT,
    SAMPLE_BAG,
    child_env,
    ros_domain,
    start_recorder,
    stats_of,
    stop,
    write_synthetic_bag,
)

from neuro_mrac import topics
from neuro_mrac.bag.reader import read_bag

WEIGHTS = topics.IDENTIFIER_WEIGHTS.name


def _replay(domain: int, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "replay", *args],
                          env=child_env(domain), capture_output=True, text=True,
                          timeout=timeout)


REGENERATE = ("if the identifier or the contract changed on purpose, regenerate the "
              "sample with `python test/make_sample_bag.py real 0.26`")


def _assert_same_weights(recorded: Path, replayed: Path, atol: float) -> None:
    a = read_bag(recorded).topic(WEIGHTS)
    b = read_bag(replayed).topic(WEIGHTS)
    assert np.array_equal(a.k, b.k)
    assert set(a.fields) == set(b.fields), REGENERATE
    for name in a.fields:
        np.testing.assert_allclose(b.fields[name], a.fields[name], rtol=0, atol=atol,
                                   err_msg=f"{name}: {REGENERATE}")


def _lockstep_into(node_cmd: list[str], domain: int, tmp_path: Path, bag: Path,
                   atol: float) -> None:
    node = subprocess.Popen(node_cmd, env=child_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out = tmp_path / "answers"
        res = _replay(domain, str(bag), "--lockstep", "--topics", topics.PLANT_OUTPUT.name,
                      "--await-topic", WEIGHTS, "--await-ready", "identifier",
                      "--record", str(out))
        assert res.returncode == 0, res.stderr
        n = len(read_bag(bag).topic(topics.PLANT_OUTPUT.name))
        stats = stats_of(res.stdout)
        assert stats["published"] == {"/" + topics.PLANT_OUTPUT.name: n}
        assert stats["answers"] == n and stats["last_answer_k"] == n - 1
        _assert_same_weights(bag, out, atol)
    finally:
        code, _, err = stop(node, signal.SIGINT)
    assert "Traceback" not in err


def test_lockstep_replay_reproduces_the_stub_identifier_bit_for_bit(tmp_path: Path) -> None:
    bag = write_synthetic_bag(tmp_path / "synthetic")
    cmd = [sys.executable, str(ROOT / "test" / "make_sample_bag.py"), "stub-identifier"]
    _lockstep_into(cmd, ros_domain(4), tmp_path, bag, atol=0.0)


def test_lockstep_replay_reproduces_the_real_identifier(tmp_path: Path) -> None:
    if importlib.util.find_spec("neuro_mrac.nodes.identifier") is None:
        pytest.skip("neuro_mrac.nodes.identifier does not exist yet")
    bag = Path(os.environ.get("NEURO_MRAC_REAL_BAG", SAMPLE_BAG))
    prov = read_bag(bag).provenance
    if "synthetic_generator" in (prov.get("config") or ""):
        pytest.skip(f"{bag} is synthetic (test/make_sample_bag.py): regenerate it from a "
                    "real run, or set NEURO_MRAC_REAL_BAG, to replay into the real identifier")
    params = tmp_path / "params.yaml"
    params.write_text(prov["config"])
    cmd = [sys.executable, "-m", "neuro_mrac.nodes.identifier", "--ros-args",
           "--params-file", str(params)]
    _lockstep_into(cmd, ros_domain(5), tmp_path, bag, atol=1e-9)


def _timed_replay_into_recorder(tmp_path: Path, domain: int, rate: float):
    """A timed replay of the sample bag into a recorder: (replay result, seconds, new bag)."""
    bag = tmp_path / "again"
    rec = start_recorder(bag, domain)
    t0 = time.monotonic()
    res = _replay(domain, str(SAMPLE_BAG), "--rate", str(rate), "--wait-for-subscribers")
    elapsed = time.monotonic() - t0
    code, out, err = stop(rec, signal.SIGINT)
    assert res.returncode == 0, res.stderr
    assert code == 0, err
    return res, elapsed, read_bag(bag)


def test_timed_replay_into_the_recorder_reproduces_the_bag(tmp_path: Path) -> None:
    """Every message, in order, bit for bit; never faster than the recorded pace."""
    rate = 3.0
    res, elapsed, new = _timed_replay_into_recorder(tmp_path, ros_domain(6), rate)
    orig = read_bag(SAMPLE_BAG)
    assert new.counts == orig.counts
    assert stats_of(res.stdout)["published"] == orig.counts
    for name, data in orig.topics.items():
        got = new.topics[name]
        assert np.array_equal(got.k, data.k)
        for f in data.fields:
            assert np.array_equal(got.fields[f], data.fields[f])
    assert [s for _, s in new.strings[f"/{topics.GRAPH_STATUS}"]] == \
        [s for _, s in orig.strings[f"/{topics.GRAPH_STATUS}"]]
    assert elapsed > (orig.end_ns - orig.start_ns) / 1e9 / rate


@pytest.mark.realtime
def test_timed_replay_keeps_the_recorded_pace(tmp_path: Path) -> None:
    """Each message goes out at its recorded time divided by --rate, never before it.

    Measured where the pace is decided, in the replay: its first and last publish span
    the bag's span / rate, give or take how late those two went out after their due
    times (a loaded host delays a wake-up; on an absolute schedule that never adds up).
    The recorder's receive times add a second process's scheduling on top: beside a
    busy suite its span was 0.41-0.50 s for 0.15 s of schedule.
    """
    rate = 3.0
    res, _, new = _timed_replay_into_recorder(tmp_path, ros_domain(6), rate)
    pace = stats_of(res.stdout)["pace"]
    orig = read_bag(SAMPLE_BAG)
    span = (orig.end_ns - orig.start_ns) / 1e9 / rate
    print(f"schedule {span:.3f} s; replay {pace['span_s']:.3f} s, late "
          f"{pace['late_min_s'] * 1e3:.2f}-{pace['late_max_s'] * 1e3:.2f} ms; recorder "
          f"{(new.end_ns - new.start_ns) / 1e9:.3f} s")
    assert pace["late_min_s"] >= 0.0, pace                   # never early
    assert span - pace["late_max_s"] <= pace["span_s"] <= span + pace["late_max_s"], pace


# A process's start-up and exit with its participant: 13.0 s for this replay on a fresh
# clone at load average 40 on 2 cores (a 10 s bound failed there); a loop node refused at
# once took 4.2 s (median), 6.1 s (90th percentile) in 2010 starts at load average 25
# (bench/startup_harness.py knob). The wait it must not make is twice the bound.
START_EXIT_S = 30.0
MATCH_WAIT_S = 2 * START_EXIT_S


def test_timed_replay_starts_at_once_with_nobody_listening(tmp_path: Path) -> None:
    """like ros2 bag play: no subscriber, no wait; every message published, exit 0."""
    rate = 4.0
    orig = read_bag(SAMPLE_BAG)
    span = (orig.end_ns - orig.start_ns) / 1e9
    t0 = time.monotonic()
    res = _replay(ros_domain(9), str(SAMPLE_BAG), "--rate", str(rate),
                  "--match-timeout", str(MATCH_WAIT_S))
    elapsed = time.monotonic() - t0
    assert res.returncode == 0, res.stderr
    assert stats_of(res.stdout)["published"] == orig.counts
    # the replay itself plus the interpreter's and the middleware's start-up and exit, far
    # below the wait for subscribers it must not make
    assert span / rate < elapsed < span / rate + START_EXIT_S, (elapsed, span / rate)


def test_wait_for_subscribers_with_none_fails_in_one_line(tmp_path: Path) -> None:
    """--wait-for-subscribers and nobody listening: exit 1 after --match-timeout, one line."""
    res = _replay(ros_domain(10), str(SAMPLE_BAG), "--wait-for-subscribers",
                  "--match-timeout", "1")
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("replay: error: no match within 1 s for: "), \
        res.stderr
    assert "plant/output" in lines[0]
