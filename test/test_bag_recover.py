"""SIGKILL the recorder mid-run, recover the bag, count what was lost."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import sigkill
from make_sample_bag import (
    SAMPLE_BAG,
    expected_messages,
    ros_domain,
    start_publisher,
    start_recorder,
    wait_line,
    wait_recorded,
    write_synthetic_bag,
)
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from neuro_mrac import topics
from neuro_mrac.bag.reader import read_bag
from neuro_mrac.bag.recover import recover

RATE = 125  # samples/s x 8 topics = 1000 messages/s
LOSS_WINDOW_S = 0.1


def _rosbags_counts(bag: Path) -> dict[str, int]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    counts: dict[str, int] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def _mcap_messages(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None
        for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(msg)
    return out


def test_sigkill_loses_at_most_100_ms_and_recover_rebuilds_the_bag(tmp_path: Path) -> None:
    domain = ros_domain(3)
    bag = tmp_path / "killed"
    rec = start_recorder(bag, domain)
    log = tmp_path / "pub.json"
    pub = start_publisher(domain, "--samples", str(RATE * 4), "--rate", str(RATE),
                          "--log", str(log))
    wait_line(pub, "PUBLISHING")
    wait_recorded(bag, topics.PLANT_OUTPUT.name, RATE)   # a second's worth of 4, then kill
    # The kill lands between these two times: sigkill() first reads the recorder's
    # segments from its maps (and imports the orchestrator's helpers the first time),
    # which under load took long enough for 89-136 more messages to be recorded.
    t_before_kill = time.time_ns()
    sigkill(rec.pid)   # and its own shared-memory segments removed
    rec.wait(timeout=10)
    t_dead = time.time_ns()
    assert pub.wait(timeout=30) == 0
    sent_log = json.loads(log.read_text())
    per_sample = sent_log["messages_per_sample"]
    sent_at = np.asarray(sent_log["sample_time_ns"])
    samples_before = int(np.sum(sent_at < t_before_kill))
    sent_before = samples_before * per_sample
    sent_by_death = int(np.sum(sent_at < t_dead)) * per_sample

    mcap_file = bag / f"{bag.name}_0.mcap"
    assert (bag / "metadata.yaml").is_file()  # written at open, rewritten every second
    with open(mcap_file, "rb") as f:
        assert not f.read().endswith(b"\x89MCAP0\r\n")  # no footer: killed mid-file

    # The command-line tool, as a user runs it.
    res = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "bag", "recover", str(bag)],
                         capture_output=True, text=True, timeout=60,
                         env=dict(os.environ))
    assert res.returncode == 0, res.stderr
    recovered = read_bag(bag)
    total = sum(recovered.counts.values())
    assert res.stdout.startswith(f"recovered {total} messages from {bag}")
    lost = sent_before - total
    print(f"\nSIGKILL at {samples_before} samples ({sent_before} messages sent): "
          f"recovered {total}, lost {lost} (bound {int(LOSS_WINDOW_S * RATE * per_sample)})")
    assert lost <= LOSS_WINDOW_S * RATE * per_sample
    assert total <= sent_by_death + per_sample  # a sample in flight at the kill may be in
    assert recovered.complete

    # Both independent readers read the recovered bag; contents are the sent prefix.
    counts = _rosbags_counts(bag)
    assert counts == recovered.counts
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == total
    msgs = _mcap_messages(mcap_file)
    expected = expected_messages(RATE * 4)
    for t in topics.DATA_TOPICS:
        got = msgs.get("/" + t.name, [])
        assert [m.data[0] for m in got] == list(range(len(got)))  # no hole in the middle
        from neuro_mrac.wire import parse
        for m, raw in zip(got, expected[t.name], strict=False):
            assert np.array_equal(m.data, parse(raw)[1])
    assert not recover(bag).rewritten  # recovering twice changes nothing


def test_recover_reads_a_file_cut_anywhere(tmp_path: Path) -> None:
    # Chunks of 10 samples, as the recorder's periodic flushes leave them.
    whole = write_synthetic_bag(tmp_path / "whole", flush_every=10)
    src = next(whole.glob("*.mcap"))
    size = src.stat().st_size
    full = read_bag(whole)
    previous = -1
    for frac in (0.02, 0.2, 0.45, 0.7, 0.93, 0.999):
        bag = tmp_path / f"cut{int(frac * 1000)}"
        bag.mkdir()
        cut = bag / src.name
        shutil.copyfile(src, cut)
        os.truncate(cut, int(size * frac))
        res = recover(bag)
        assert res.rewritten and not res.was_complete and not res.had_metadata
        got = read_bag(bag)
        assert got.complete and got.metadata is not None
        n = sum(got.counts.values())
        assert previous <= n <= sum(full.counts.values())
        if frac < 0.9:  # cut inside the data, not in the summary at the end
            assert n < sum(full.counts.values())
        previous = n
        for name, data in got.topics.items():
            ref = full.topics[name]
            assert np.array_equal(data.k, ref.k[:len(data)])
            for f, col in data.fields.items():
                assert np.array_equal(col, ref.fields[f][:len(data)])
        if n:
            assert got.provenance == full.provenance  # written before any message
        assert _rosbags_counts(bag) == {t: c for t, c in got.counts.items()}
    assert previous > 0


def test_recover_of_a_bag_without_metadata_yaml(tmp_path: Path) -> None:
    bag = tmp_path / "nometa"
    shutil.copytree(SAMPLE_BAG, bag)
    (bag / "metadata.yaml").unlink()
    res = recover(bag)
    assert res.rewritten and res.was_complete
    assert res.messages == sum(read_bag(SAMPLE_BAG).counts.values()) > 1000
    fresh = yaml.safe_load((bag / "metadata.yaml").read_text())
    orig = yaml.safe_load((SAMPLE_BAG / "metadata.yaml").read_text())
    assert fresh == orig


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-s"]))
