"""Fuzz every topic every node subscribes to: no node dies, each drop is counted by cause.

The messages come from ``fuzz_inject.fuzz_plan`` (seeded: the same bytes every run),
each with exactly one defect whose cause is known in advance. They are injected
into a lockstep run of Example 1 past the controller's switch-in; the run must
still equal the in-process loop.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import Orchestrator, find_config, ros_env
from fuzz_inject import DATA_TOPICS, WEIGHTS, expected_drops, fuzz_plan

from neuro_mrac import topics
from neuro_mrac.core.config import load_config
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.sensitivity import u_slot_error, weights_shapes_error
from neuro_mrac.nodes.aligner import Aligner, Input
from neuro_mrac.nodes.codec import LayoutCodec
from neuro_mrac.nodes.sensitivity import check_u_slot
from neuro_mrac.wire import Codec, WireError

SEED = 20260
HERE = Path(__file__).resolve().parent
# the graph nodes (not the recorder, which records everything) that read each topic
SUBSCRIBERS = {t: tuple(s for s in topics.TOPICS_BY_NAME[t].subscribers if s != "recorder")
               for t in DATA_TOPICS}
SUBSCRIBERS[topics.GRAPH_START] = ("plant_sim", "reference_model")


def shapes_of(config) -> tuple:
    return Identifier.from_params(load_config(config).params("identifier"), 0).weights_shapes


def test_each_fuzz_message_has_the_cause_it_is_made_for():
    """Offline, through the nodes' own codecs: the plan's causes are what validation says."""
    shapes = shapes_of(find_config("example1"))
    plan = fuzz_plan(SEED, shapes)
    good = Codec.of(topics.IDENTIFIER_WEIGHTS.fields, shapes)
    weights = LayoutCodec(topics.IDENTIFIER_WEIGHTS.fields, ("W1", "W2"), weights_shapes_error,
                          check_u_slot)
    weights.decode(good.encode(0, np.r_[np.zeros(good.payload_size - 4), 1, 0, 1, 1]))
    weights.accept()
    codecs = {t: weights if t == WEIGHTS else Codec.of(f) for t, f in DATA_TOPICS.items()}
    causes = set()
    for burst in plan:
        for f in burst:
            causes.add(f.cause)
            if f.string:
                continue
            aligner = Aligner([Input(topics.TOPICS_BY_NAME[f.topic], codecs[f.topic])],
                              next_k=100)
            try:
                k, payload = codecs[f.topic].decode(f.raw)
                aligner.add(f.topic, k, payload)
            except WireError as exc:
                assert exc.cause == f.cause, (f, exc)
                continue
            except Exception as exc:  # noqa: BLE001 - StaleError
                assert getattr(exc, "cause", None) == f.cause, (f, exc)
                continue
            raise AssertionError(f"accepted: {f}")
    assert causes >= {"malformed", "layout", "shape", "length", "non_finite", "index",
                      "stale", "future", "value"}
    assert fuzz_plan(SEED, shapes) == plan            # seeded: the same bytes again


def test_u_slot_is_checked_in_the_core():
    """a bad u_slot is a ValueError of the block (numpy and kernel alike), never a wrap."""
    from neuro_mrac.core.config import resolve
    from neuro_mrac.core.sensitivity import Sensitivity
    ungated = resolve("sensitivity", {"gate_error_ratio": 0.0})   # eq 11's Jacobian alone
    shapes = ((3, 4), (3,), (1, 3), (1,), (4,), (4,))
    base = np.r_[np.full(3 * 4 + 3 + 3 + 1 + 4, 0.1), 0, 0.0, 1.0, 1.0]
    assert Sensitivity.from_params(ungated).jacobian(base.copy(), [0.5], shapes) != [0.0]
    for slot in (-1, 4, 2.5, np.nan):
        bad = base.copy()
        bad[-4] = slot
        assert u_slot_error(bad[-4:], 4)
        with pytest.raises(ValueError, match="u_slot"):
            Sensitivity.from_params(ungated).jacobian(bad, [0.5], shapes)
    with pytest.raises(ValueError, match="W2"):
        Sensitivity.from_params(ungated).jacobian(base.copy(), [0.5],
                                                  ((3, 4), (3,), (2, 3), (1,), (4,), (4,)))


@pytest.mark.ros
@pytest.mark.parametrize("processes", ["separate", "composed"])
def test_fuzzed_graph_survives_counts_every_drop_and_equals_sim(processes, domain, tmp_path):
    """one process per node, or every node in one (--compose): the same drops, the same run."""
    config = find_config("example1")
    # switch-in at k ~ 334: the fuzz lands while the controller learns; 8000 samples, as
    # the injector's discovery on a busy host took until k ~ 2000 and the fuzz 1.8 s more
    duration = 8.0
    traj = tmp_path / "traj.npz"
    # the injector first: it has discovered the graph by the time the run starts
    fuzz = subprocess.Popen([sys.executable, str(HERE / "fuzz_inject.py"), str(SEED),
                             str(config)], cwd=tmp_path, env=ros_env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    o = Orchestrator([config, "--duration", duration, "--trajectory", traj,
                      *(["--compose"] if processes == "composed" else [])], domain, tmp_path)
    out, err = fuzz.communicate(timeout=60)
    assert "FUZZED" in out, err[-3000:]
    report = json.loads(out.split("FUZZED ", 1)[1])
    print("fuzz:", report)
    assert o.wait(90) == 0, o.stderr
    s = o.summary()
    assert s["ok"], s["failure"]
    n = s["samples_expected"]
    # every message was delivered while the run was still going (after it, a command is
    # "not_running" and a node no longer wakes for a topic it does not wait on)
    assert report["last_k"] < n - 500, json.dumps(report)
    plan = fuzz_plan(SEED, shapes_of(config))
    assert report["sent"] == sum(map(len, plan))
    want = expected_drops(plan, SUBSCRIBERS)
    for node, per_topic in want.items():
        stats = s["node_stats"][node]
        assert stats["failure"] is None, (node, stats["failure"])
        assert stats["dropped"] == per_topic, node       # exact, per topic and cause
    assert set(s["node_stats"]) == set(SUBSCRIBERS["plant/output"]) | {
        "plant_sim", "sensitivity", "recorder"}
    assert s["node_stats"]["recorder"].get("failure") is None
    assert len(s["processes"]) == (1 if processes == "composed" else len(s["node_stats"]))
    ref = run_loop(load_config(config, {"duration": duration})).signals
    z = np.load(traj)
    for topic in ("plant/output", "plant/command", "sensitivity", "augmented_output",
                  "controller/status"):
        a, b = ref[topic], z[topic.replace("/", ".")]
        assert a.shape == b.shape and np.nanmax(np.abs(a - b)) <= 1e-9, topic
