"""A MIMO config as a lockstep node graph == ``neuro-mrac sim``, and its bag's vector fields.

The plant is core's synthetic ``decoupled`` (N = 2 first-order copies, weakly coupled):
y, r, yd, ym, y_hat of 2 entries, u of 2, dyhat_du 2 x 2 on the wire; Example 6 (the
quadruple tank) is compared too, 4 s past its switch-in.
"""

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import find_config, ros_env, run_orchestrator

from neuro_mrac import topics
from neuro_mrac.bag.reader import read_bag
from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop
from neuro_mrac.registry import LOOP_NODES
from neuro_mrac.wire import parse, topic_codec

pytestmark = pytest.mark.ros
TOL = 1e-9
N = 2
PAST_SWITCH_IN_S = 2.0

CONFIG = """\
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 5.0
    mode: lockstep
    u_min: [-5.0, -4.0]
    u_max: 5.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: decoupled
    channels: 2
    coupling: 0.2
reference_model:
  ros__parameters:
    signal: steps
    levels: [1.0, -0.5, -0.5, 1.0, 0.5, 0.5]
    step_period: 1.5
    model: difference
    a: [0.5]
    b: [0.5]
augmented_output:
  ros__parameters:
    A: [0.01, 0.0, 0.0, 0.01]
    B: [0.001, 0.0, 0.0, 0.001]
identifier:
  ros__parameters:
    hidden: 6
    y_taps: 2
    u_taps: 2
controller:
  ros__parameters:
    hidden: 6
    y_taps: 2
    u_taps: 2
    r_taps: 2
    warmup: 1.0
orchestrator:
  ros__parameters:
    plant: sim
"""


def close(a, b) -> bool:
    """Equal to TOL, NaN where and only where the other is, through lists and dicts."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or a is None or isinstance(a, str):
        return a == b
    if b is None:   # JSON has NaN as null
        return math.isnan(a)
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= TOL


def recorded_run(tmp, domain, *extra):
    """A recorded MIMO graph run and its in-process reference."""
    config = tmp / "decoupled2.yaml"
    config.write_text(CONFIG)
    traj = tmp / "traj.npz"
    rc, summary, err = run_orchestrator([config, "--bag-dir", tmp / "bags", "--trajectory",
                                         traj, *extra], domain, tmp, timeout=180)
    assert rc == 0, err
    cfg = load_config(config)
    return cfg, run_loop(cfg), summary, np.load(traj), Path(summary["bag"])


@pytest.fixture(scope="module")
def mimo_run(tmp_path_factory, module_domain):
    """One recorded MIMO graph run, one process per node, and its in-process reference."""
    return recorded_run(tmp_path_factory.mktemp("mimo"), module_domain)


@pytest.fixture(scope="module")
def mimo_composed(tmp_path_factory, module_domain):
    """The same run with every node, the recorder too, in one process (--compose)."""
    run = recorded_run(tmp_path_factory.mktemp("mimo-composed"), module_domain, "--compose")
    assert run[2]["processes"] == {"container": [*LOOP_NODES, "recorder"]}
    return run


@pytest.fixture(params=["separate", "composed"])
def either_run(request):
    """The MIMO run one process per node, then composed."""
    return request.getfixturevalue("mimo_run" if request.param == "separate"
                                   else "mimo_composed")


def test_the_config_is_mimo_and_learns_past_switch_in(either_run):
    """n = r = 2, and NNC drives the plant for at least 2 s of the run."""
    cfg, ref, summary, _, _ = either_run
    assert (cfg.n_outputs, cfg.n_inputs) == (N, N)
    learning = np.flatnonzero(ref.field("controller/status", "learning_rate") > 0)
    assert learning.size
    assert (cfg.samples - learning[0]) * cfg.experiment["sample_time"] >= PAST_SWITCH_IN_S
    assert summary["ok"] and summary["samples"] == cfg.samples, summary.get("reasons")
    assert summary["dropped_messages"] == {}


def test_every_summary_figure_equals_sim(either_run):
    """each metric of ``neuro-mrac sim``, per output, per input and overall, to 1e-9."""
    _, ref, summary, _, _ = either_run
    want = ref.summary()
    for key in ("wall_s", "samples_per_s", "failure", "samples", "choices"):
        want.pop(key, None)
    assert len(summary["outputs"]) == N and len(summary["inputs"]) == N
    bad = {k: (summary[k], v) for k, v in want.items() if not close(v, summary[k])}
    assert not bad, bad
    worst = max(o["rmse_last_third"] for o in summary["outputs"])
    assert summary["rmse_last_third"] == worst


def test_every_recorded_signal_equals_sim(either_run):
    """the captured trajectory and the bag's columns equal the loop's, sample by sample."""
    _, ref, _, got, bag_path = either_run
    bag = read_bag(bag_path)
    for topic, a in ref.signals.items():
        b = got[topic.replace("/", ".")] if topic != "identifier/weights" else None
        if b is not None:
            assert b.shape == a.shape, topic
            assert np.array_equal(np.isnan(a), np.isnan(b)), topic
            assert np.nanmax(np.abs(a - b)) <= TOL, topic
        data = bag.topic(topic)
        cols = np.column_stack([data.column(f).reshape(len(data), -1)
                                for f in topics.TOPICS_BY_NAME[topic].fields])
        rows = a[data.k]
        assert cols.shape == rows.shape, topic
        assert np.nanmax(np.abs(cols - rows)) <= TOL, topic


def test_the_bag_layouts_name_the_vector_fields(mimo_run):
    """y and u of 2 entries, dyhat_du 2 x 2 with both dims, W2 (n, h) in the bag."""
    _, ref, _, _, bag_path = mimo_run
    bag = read_bag(bag_path)
    assert bag.topic("plant/output").shapes == {"y": (N,), "u_applied": (N,)}
    assert bag.topic("plant/command").shapes == {"u": (N,)}
    assert bag.topic("sensitivity").shapes == {"dyhat_du": (N, N)}
    assert bag.topic("identifier/weights").shapes["W2"] == ref.weights_shapes[2]
    for t in topics.DATA_TOPICS:
        if t is not topics.IDENTIFIER_WEIGHTS:
            assert bag.topic(t.name).shapes == dict(zip(
                t.fields, topic_codec(t, N, N).shapes, strict=True)), t.name


def test_rosbags_and_mcap_read_the_same_vector_fields(mimo_run):
    """two independent readers give the layout and data our reader parses, message by message."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    *_, bag_path = mimo_run
    names = {"/" + t.name for t in topics.DATA_TOPICS}
    ours: dict[str, list] = {}
    with AnyReader([bag_path], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic in names:
                m = reader.deserialize(raw, conn.msgtype)
                dims, data = parse(raw)
                assert [(d.label, d.size, d.stride) for d in m.layout.dim] == dims
                assert np.array_equal(m.data, data)
                ours.setdefault(conn.topic, []).append(np.asarray(m.data))
    mcap_file = next(bag_path.glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        seen: dict[str, list] = {}
        for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic in names:
                dims, data = parse(message.data)
                assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == dims
                seen.setdefault(channel.topic, []).append(np.asarray(msg.data))
    assert seen.keys() == ours.keys() == names
    for name in names:
        assert len(seen[name]) == len(ours[name])
        assert all(np.array_equal(a, b) for a, b in zip(seen[name], ours[name], strict=True))
    out = read_bag(bag_path).topic("plant/output")
    first = ours["/plant/output"][0]
    assert out.fields["y"][0].tolist() == first[1:1 + N].tolist()


def test_the_summary_json_is_clean(mimo_run):
    """the per-output figures survive JSON (no NaN objects)."""
    summary = mimo_run[2]
    json.dumps(summary, allow_nan=False)


def test_lockstep_replay_into_a_sized_identifier_reproduces_its_weights(mimo_run,
                                                                         module_domain,
                                                                         tmp_path):
    """the bag's plant/output replayed into an identifier started with n = r = 2: same W(k)."""
    cfg, _, _, _, bag_path = mimo_run
    env = ros_env(module_domain)
    node = subprocess.Popen([sys.executable, "-m", "neuro_mrac.nodes.identifier", "--ros-args",
                             "--params-file", str(cfg.path), "-p", f"n_outputs:={N}", "-p",
                             f"n_inputs:={N}"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out = tmp_path / "answers"
        res = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "replay", str(bag_path),
                              "--lockstep", "--topics", topics.PLANT_OUTPUT.name,
                              "--await-topic", topics.IDENTIFIER_WEIGHTS.name,
                              "--await-ready", "identifier", "--record", str(out)],
                             env=env, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
    finally:
        os.killpg(node.pid, signal.SIGINT)
        _, err = node.communicate(timeout=20)
    assert "Traceback" not in err
    a = read_bag(bag_path).topic(topics.IDENTIFIER_WEIGHTS.name)
    b = read_bag(out).topic(topics.IDENTIFIER_WEIGHTS.name)
    assert np.array_equal(a.k, b.k) and a.shapes == b.shapes
    for name in a.fields:
        np.testing.assert_allclose(b.fields[name], a.fields[name], rtol=0, atol=TOL)


@pytest.mark.parametrize("processes", ["separate", "composed"])
def test_example6_graph_equals_sim_past_switch_in(processes, domain, tmp_path):
    """Example 6 (the quadruple tank, P-): 4 s past switch-in, every signal and figure."""
    config = find_config("example6")
    if config is None:
        pytest.skip("no config/**/example6.yaml in this tree")
    duration = 24.0
    cfg = load_config(config, {"duration": duration})
    ref = run_loop(cfg, record_weights=False)
    learning = np.flatnonzero(ref.field("controller/status", "learning_rate") > 0)
    assert learning.size
    assert (cfg.samples - learning[0]) * cfg.experiment["sample_time"] >= PAST_SWITCH_IN_S
    traj = tmp_path / "traj.npz"
    rc, summary, err = run_orchestrator([config, "--duration", duration, "--no-bag",
                                         "--trajectory", traj,
                                         *(["--compose"] if processes == "composed" else [])],
                                        domain, tmp_path, timeout=180)
    assert rc == 0, err
    assert summary["ok"] and summary["samples"] == cfg.samples, summary.get("reasons")
    got = np.load(traj)
    for topic, a in ref.signals.items():
        b = got[topic.replace("/", ".")]
        assert b.shape == a.shape and np.array_equal(np.isnan(a), np.isnan(b)), topic
        assert np.nanmax(np.abs(a - b)) <= TOL, topic
    want = ref.summary()
    for key in ("wall_s", "samples_per_s", "failure", "samples", "choices"):
        want.pop(key, None)
    bad = {k: (summary[k], v) for k, v in want.items() if not close(v, summary[k])}
    assert not bad, bad
