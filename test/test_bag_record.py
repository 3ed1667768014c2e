"""Recorder process -> bag -> two independent readers (rosbags, mcap); clean shutdown."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest
import yaml
from make_sample_bag import (
    CONFIG_TEXT,
    expected_messages,
    node_parameters,
    ros_domain,
    ros_string,
    start_publisher,
    start_recorder,
    stats_of,
    stop,
    wait_recorded,
)
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from neuro_mrac import __version__, topics
from neuro_mrac.bag.reader import read_bag
from neuro_mrac.bag.recover import recover
from neuro_mrac.bag.writer import message_definition
from neuro_mrac.wire import parse

DATA = [t.name for t in topics.DATA_TOPICS]


def _mcap_file(bag: Path) -> Path:
    (f,) = bag.glob("*.mcap")
    return f


def _metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def test_recorded_bag_reads_back_identically_with_rosbags_and_mcap(tmp_path: Path) -> None:
    domain = ros_domain(0)
    n = 200
    cfg = tmp_path / "run.yaml"
    cfg.write_text(CONFIG_TEXT)
    params = node_parameters(CONFIG_TEXT)
    bag = tmp_path / "run1"
    rec = start_recorder(bag, domain, f"config_path:={cfg}", "seed:=42",
                         "node_parameters_json:=" + ros_string(json.dumps(params)))
    log = tmp_path / "pub.json"
    pub = start_publisher(domain, "--samples", str(n), "--rate", "400", "--status",
                          "--log", str(log))
    assert pub.wait(timeout=40) == 0, pub.stderr.read()
    code, out, err = stop(rec, signal.SIGINT)
    assert code == 0, err
    assert "Traceback" not in err
    sent = json.loads(log.read_text())["sent"]
    assert sent["plant/output"] == n and sent[topics.GRAPH_STATUS] == 5
    stats = stats_of(out)
    assert stats["node"] == "recorder" and stats["recorded"] == sent
    assert Path(stats["bag"]).resolve() == bag.resolve()

    expected = expected_messages(n)
    meta = _metadata(bag)
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == [f"{bag.name}_0.mcap"]
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in meta["topics_with_message_count"]} == {"/" + k: v for k, v in sent.items()}
    assert meta["message_count"] == sum(sent.values())
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert tm["serialization_format"] == "cdr"
        assert tm["offered_qos_profiles"][0]["reliability"] == "reliable"
        assert tm["type_description_hash"].startswith("RIHS01_")

    # Reader 1: rosbags (parses the embedded definitions and checks their RIHS01 hashes).
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    got: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == \
            {"/" + k: v for k, v in sent.items()}
        for conn, _, raw in reader.messages():
            got.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    for name in DATA:
        msgs = got["/" + name]
        assert len(msgs) == n
        for i, (m, raw) in enumerate(zip(msgs, expected[name], strict=True)):
            dims, data = parse(raw)
            assert np.array_equal(m.data, data), (name, i)
            assert [(d.label, d.size, d.stride) for d in m.layout.dim] == dims
    statuses = [json.loads(m.data) for m in got["/" + topics.GRAPH_STATUS]]
    assert statuses[-1] == {"node": "plant_sim", "k": n - 1, "event": "end"}

    # Reader 2: mcap + mcap_ros2 (its own .msg parser), raw bytes and decoded.
    with open(_mcap_file(bag), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        assert summary.statistics.message_count == sum(sent.values())
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == message_definition(schema.name)
        raw_by_topic: dict[str, list[bytes]] = {}
        decoded: dict[str, list] = {}
        for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            raw_by_topic.setdefault(channel.topic, []).append(message.data)
            decoded.setdefault(channel.topic, []).append(msg)
            assert message.log_time >= message.publish_time > 0
        prov = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    for name in DATA:
        assert raw_by_topic["/" + name] == expected[name]  # byte for byte
        assert [m.data[0] for m in decoded["/" + name]] == list(range(n))
    assert prov["neuro_mrac"]["seed"] == "42"
    assert prov["neuro_mrac"]["version"] == __version__
    assert prov["neuro_mrac"]["config"] == CONFIG_TEXT
    assert json.loads(prov["neuro_mrac"]["node_parameters"]) == params
    assert yaml.safe_load(prov["rosbag2"]["serialized_metadata"]) == meta
    assert attachments["run.yaml"].decode() == CONFIG_TEXT

    # Our own reader agrees, and gives columns by field name.
    data = read_bag(bag)
    assert data.complete and data.provenance["seed"] == 42
    assert data.provenance["node_parameters"] == params
    assert data.sample_time == pytest.approx(0.01)
    w = data.topic("identifier/weights")
    assert w.fields["W1"].shape == (n, 6) and w.shapes["W1"] == (2, 3)
    assert np.array_equal(data.topic("plant/output").k, np.arange(n))


def test_log_time_keeps_delivery_order_when_a_repaired_sample_arrived_late(tmp_path: Path) -> None:
    """A reliable reader delivers a repaired sample before its successors, which arrived
    earlier: time-ordered readers (rosbags, mcap in log-time order) read the write order."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from neuro_mrac.bag.writer import BagWriter
    from neuro_mrac.wire import topic_codec

    codec = topic_codec(topics.PLANT_OUTPUT)
    # receive times of samples 0..5: sample 2 was lost and repaired after 3 and 4 arrived
    recv = [1_000, 2_000, 9_000, 3_000, 4_000, 10_000]
    with BagWriter(tmp_path / "late") as w:
        cid = w.add_topic("/plant/output", topics.MSG_TYPE)
        other = w.add_topic("/plant/command", topics.MSG_TYPE)
        for k, t in enumerate(recv):
            w.write(cid, t, codec.encode(k, [float(k), 0.0]))
            w.write(other, 5_000 + k, topic_codec(topics.PLANT_COMMAND).encode(k, [0.0]))
    with AnyReader([tmp_path / "late"],
                   default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        rows = [(c.topic, t, parse(raw)[1][0]) for c, t, raw in reader.messages()]
    out = [(t, k) for topic, t, k in rows if topic == "/plant/output"]
    assert [k for _, k in out] == list(range(6))
    assert [t for t, _ in out] == [1_000, 2_000, 9_000, 9_001, 9_002, 10_000]
    with open(_mcap_file(tmp_path / "late"), "rb") as f:
        ordered = [parse(m.data)[1][0] for _, c, m in
                   make_reader(f).iter_messages(log_time_order=True) if c.topic == "/plant/output"]
    assert ordered == list(range(6))
    assert read_bag(tmp_path / "late").topic("plant/output").k.tolist() == list(range(6))


def test_embedded_definitions_are_the_installed_msg_files() -> None:
    share = Path(__import__("sys").prefix) / "share" / "std_msgs" / "msg"
    if not (share / "Float64MultiArray.msg").is_file():
        pytest.skip("std_msgs share directory not installed in this environment")
    text = message_definition("std_msgs/msg/Float64MultiArray")
    sep = "\n" + "=" * 80 + "\n"
    parts = text.split(sep)
    assert parts[0] == (share / "Float64MultiArray.msg").read_text()
    assert parts[1] == "MSG: std_msgs/MultiArrayLayout\n" + \
        (share / "MultiArrayLayout.msg").read_text()
    assert parts[2] == "MSG: std_msgs/MultiArrayDimension\n" + \
        (share / "MultiArrayDimension.msg").read_text()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_mid_run_closes_the_bag_with_exact_counts(tmp_path: Path, sig: int) -> None:
    domain = ros_domain(1 if sig == signal.SIGINT else 2)
    bag = tmp_path / "cut"
    rec = start_recorder(bag, domain)
    pub = start_publisher(domain, "--samples", "5000", "--rate", "250")
    from make_sample_bag import wait_line
    wait_line(pub, "PUBLISHING")
    wait_recorded(bag, topics.PLANT_OUTPUT.name, 200)   # of 5000, sent over 20 s
    code, out, err = stop(rec, sig)  # while the publisher is still publishing
    stop(pub, signal.SIGINT)
    assert code == 0, err
    assert "Traceback" not in err and "Traceback" not in out
    recorded = stats_of(out)["recorded"]
    assert 100 < recorded["plant/output"] < 5000

    meta = _metadata(bag)
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts == {"/" + k: v for k, v in recorded.items() if v}
    with open(_mcap_file(bag), "rb") as f:
        summary = make_reader(f).get_summary()  # present: the file was closed properly
    by_channel = {summary.channels[c].topic: n
                  for c, n in summary.statistics.channel_message_counts.items()}
    assert by_channel == counts
    assert meta["message_count"] == summary.statistics.message_count
    assert meta["duration"]["nanoseconds"] == \
        summary.statistics.message_end_time - summary.statistics.message_start_time
    assert not recover(bag).rewritten  # nothing to repair
