"""Seeded fuzz messages for every topic a graph node subscribes to, each with one known defect.

Every message is built here, byte by byte (not with ``neuro_mrac.wire``), with
exactly one defect, so the cause a node must count it under is known in advance:

========== ===============================================================
malformed  bytes that are not a Float64MultiArray (bad header, truncated,
           too many dims, a label that is not UTF-8, more data announced
           than sent); on a JSON topic: not JSON, or not an object
layout     right number of values, wrong labels (renamed, reordered, missing)
shape      right labels and length, the values split differently
length     too few or too many values (some with no layout at all, some huge)
non_finite NaN or Inf in k or in a field
index      k negative or not an integer
stale      k of a sample every node handled long ago (0, repeated)
future     k far beyond the node's window (huge)
value      identifier/weights: a bad u_slot (index out of the regressor,
           negative, fractional, a non-positive scale); graph/start: an
           object without ``"start": true``
========== ===============================================================

``python fuzz_inject.py SEED CONFIG`` (ROS_DOMAIN_ID in the environment) waits
until the graph runs (plant/output past sample ``START_K``) and every fuzz
publisher matched every subscription on its topic, sends the messages in
bursts, and prints ``FUZZED {"sent": n, "last_k": k}`` with the last plant
sample it saw once every message was acknowledged.
"""

from __future__ import annotations

import json
import os
import struct
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from neuro_mrac import topics

HEADER = b"\x00\x01\x00\x00"
START_K = 20
PACE_SAMPLES = 3
JSON_BURST = 6
WEIGHTS = topics.IDENTIFIER_WEIGHTS.name
# every loop topic some graph node (not only the recorder) reads -> its fields after k
DATA_TOPICS = {t.name: t.fields for t in topics.DATA_TOPICS
               if any(s != "recorder" for s in t.subscribers)}
JSON_TOPICS = ("graph/start", "graph/status")
KINDS = ("malformed", "layout", "shape", "length", "non_finite", "index", "stale", "future")


@dataclass(frozen=True)
class Fuzz:
    """One message: where it goes, its bytes, the drop cause it must be counted under."""

    topic: str
    raw: bytes
    cause: str
    string: bool = False   # a std_msgs/String (JSON topics) rather than Float64MultiArray


# --------------------------------------------------------------------------- encoding

def _pad(buf: bytearray, n: int) -> None:
    buf += b"\x00" * ((-(len(buf) - 4)) % n)   # alignment counts from after the header


def f64_array(dims: list[tuple[bytes | str, int, int]] | None, data: list[float] | np.ndarray,
              n_data: int | None = None) -> bytes:
    """An XCDR1 little-endian Float64MultiArray; ``n_data`` may claim another length."""
    buf = bytearray(HEADER)
    dims = dims or []
    buf += struct.pack("<I", len(dims))
    for label, size, stride in dims:
        raw = (label.encode() if isinstance(label, str) else label) + b"\x00"
        buf += struct.pack("<I", len(raw)) + raw
        _pad(buf, 4)
        buf += struct.pack("<II", size, stride)
    buf += struct.pack("<I", 0)                      # data_offset
    values = np.asarray(data, dtype="<f8")
    buf += struct.pack("<I", len(values) if n_data is None else n_data)
    if len(values):
        _pad(buf, 8)
    return bytes(buf) + values.tobytes()


def string_msg(text: str | bytes) -> bytes:
    """An XCDR1 std_msgs/String."""
    raw = (text.encode() if isinstance(text, str) else text) + b"\x00"
    return HEADER + struct.pack("<I", len(raw)) + raw


# --------------------------------------------------------------------------- the plan

class Generator:
    """Messages with one defect each, for one topic's fields and block shapes."""

    def __init__(self, rng: np.random.Generator, shapes: dict[str, tuple[tuple[int, ...], ...]]
                 ) -> None:
        self.rng = rng
        self.shapes = shapes

    def dims(self, topic: str) -> list[tuple[str, int, int]]:
        fields = DATA_TOPICS[topic]
        shapes = self.shapes.get(topic) or ((1,),) * len(fields)
        return [("k", 1, 1)] + [(f, int(np.prod(s)), int(s[-1]))
                                for f, s in zip(fields, shapes, strict=True)]

    def payload(self, topic: str) -> np.ndarray:
        """A plausible payload (the weights with a valid u_slot)."""
        n = sum(d[1] for d in self.dims(topic)[1:])
        out = self.rng.normal(size=n)
        if topic == WEIGHTS:
            x_len = self.shapes[WEIGHTS][4][0]
            out[-4:] = (self.rng.integers(0, x_len), 0.0, 1.0, 1.0)
        return out

    def stale_k(self) -> int:
        return int(self.rng.choice([0, 0, 1]))   # repeated: several messages say k = 0

    def make(self, topic: str, kind: str) -> Fuzz:
        rng, dims, payload = self.rng, self.dims(topic), self.payload(topic)
        k = self.stale_k()
        if kind == "malformed":
            good = f64_array(dims, [k, *payload])
            variant = int(rng.integers(6))
            raw = [lambda: b"\x00\x00" + good[2:],                    # big-endian flag
                   lambda: good[:int(rng.integers(5, 20))],           # truncated in the layout
                   lambda: f64_array([("k", 1, 1)] * 65, [k, *payload]),   # too many dims
                   lambda: f64_array([(b"\xff\xfe" + bytes(rng.integers(128, 256, 3,
                                                                      dtype=np.uint8)), 1, 1)]
                                     + dims[1:], [k, *payload]),       # label not UTF-8
                   lambda: f64_array(dims, [k, *payload], n_data=len(payload) + 1000),
                   lambda: HEADER + bytes(rng.integers(0, 256, int(rng.integers(0, 3)),
                                                       dtype=np.uint8)),
                   ][variant]()
            return Fuzz(topic, raw, "malformed")
        if kind == "layout":
            labels = [d[0] for d in dims]
            variant = int(rng.integers(4))
            if variant == 0:
                i = int(rng.integers(len(labels)))
                labels[i] = labels[i] + "_" + "".join(rng.choice(list("xyzé→"), 3))
            elif variant == 1 and len(labels) > 2:
                labels[1], labels[2] = labels[2], labels[1]
            elif variant == 2:
                labels = labels[1:] + ["k"]
            else:
                labels = ["k"] + [f"bogus{i}" for i in range(len(labels) - 1)]
            if labels == [d[0] for d in dims]:
                labels[0] = "kk"
            new = [(lab, s, st) for lab, (_, s, st) in zip(labels, dims, strict=True)]
            return Fuzz(topic, f64_array(new, [k, *payload]), "layout")
        if kind == "shape":
            new = list(dims)
            i = int(rng.integers(1, len(new)))
            name, size, stride = new[i]
            if topic == WEIGHTS and name == "W1":
                h, n = self.shapes[WEIGHTS][0]
                new[i] = (name, size, h if h != n else n + 1)    # transposed / wrong rows
            elif len(new) > 2:            # one value moves to a neighbouring field
                j = i + 1 if i + 1 < len(new) else i - 1
                new[i] = (name, size + 1, stride)
                new[j] = (new[j][0], new[j][1] - 1, new[j][2])
            else:
                new[i] = (name, size, int(rng.choice([0, 2, 7])))
            if new == dims:
                new[i] = (name, size, size + 3)
            return Fuzz(topic, f64_array(new, [k, *payload]), "shape")
        if kind == "length":
            n = len(payload)
            variant = int(rng.integers(4))
            if variant == 0:
                m = int(rng.integers(0, n)) if n else 1
            elif variant == 1:
                m = n + int(rng.integers(1, 5))
            else:
                m = int(rng.integers(5_000, 20_000))          # huge
            data = [k, *rng.normal(size=m)]
            layout = None if variant == 3 else dims
            return Fuzz(topic, f64_array(layout, data), "length")
        if kind == "non_finite":
            data = np.array([k, *payload])
            i = int(rng.integers(0, len(data)))
            data[i] = rng.choice([np.nan, np.inf, -np.inf])
            return Fuzz(topic, f64_array(dims, data), "non_finite")
        if kind == "index":
            bad_k = float(rng.choice([-1.0, -3.0, -1e9, 2.5, 0.5, 17.25]))
            return Fuzz(topic, f64_array(dims, [bad_k, *payload]), "index")
        if kind == "stale":
            return Fuzz(topic, f64_array(dims, [k, *payload]), "stale")
        if kind == "future":
            return Fuzz(topic, f64_array(dims, [float(rng.integers(10**7, 10**15)), *payload]),
                        "future")
        if kind == "value":
            x_len = self.shapes[WEIGHTS][4][0]
            slot, scale_u, scale_y = [
                (x_len, 1.0, 1.0), (x_len + 7, 1.0, 1.0), (-1, 1.0, 1.0), (-x_len, 1.0, 1.0),
                (0.5, 1.0, 1.0), (1e12, 1.0, 1.0), (0, 0.0, 1.0), (0, -2.0, 1.0),
                (0, 1.0, -1.0)][int(rng.integers(9))]
            payload[-4:] = (slot, 0.0, scale_u, scale_y)
            return Fuzz(topic, f64_array(dims, [k, *payload]), "value")
        raise ValueError(kind)

    def make_json(self, topic: str) -> Fuzz:
        rng = self.rng
        variant = int(rng.integers(4 if topic == "graph/start" else 2))
        if variant == 0:
            text, cause = ["{", "start", "{'start': true}", "\x00\x01", "[1, 2"][
                int(rng.integers(5))], "malformed"
        elif variant == 1:
            text, cause = ["[1, 2]", "3", "null", '"start"', "true"][int(rng.integers(5))], \
                "malformed"
        else:   # graph/start only: an object that does not say start
            text, cause = [json.dumps({"start": False}), json.dumps({"go": 1}),
                           json.dumps({"start": "yes"}), json.dumps({})][int(rng.integers(4))], \
                "value"
        return Fuzz(topic, string_msg(text), cause, string=True)


def fuzz_plan(seed: int, weight_shapes: tuple[tuple[int, ...], ...], bursts: int = 60,
              max_burst: int = 12) -> list[list[Fuzz]]:
    """Bursts of fuzz messages over every topic; the same seed gives the same bytes."""
    rng = np.random.default_rng(seed)
    gen = Generator(rng, {WEIGHTS: weight_shapes})
    plan: list[list[Fuzz]] = []
    # every (topic, kind) at least once, then random ones
    cases = [(t, kind) for t in DATA_TOPICS for kind in KINDS]
    cases += [(WEIGHTS, "value")] * 3 + [(t, "json") for t in JSON_TOPICS for _ in range(3)]
    order = [cases[i] for i in rng.permutation(len(cases))]
    while len(order) < bursts:
        t = list(DATA_TOPICS) + list(JSON_TOPICS)
        topic = t[int(rng.integers(len(t)))]
        kind = "json" if topic in JSON_TOPICS else (
            list(KINDS) + (["value"] if topic == WEIGHTS else []))[int(
                rng.integers(len(KINDS) + (topic == WEIGHTS)))]
        order.append((topic, kind))
    for topic, kind in order:
        # a reader of a JSON topic queues 20 (READY_QOS): its bursts stay well below that
        size = int(rng.integers(1, (max_burst if kind != "json" else JSON_BURST) + 1))
        burst = [gen.make_json(topic) if kind == "json" else gen.make(topic, kind)
                 for _ in range(size)]
        plan.append(burst)
    return plan


def expected_drops(plan: list[list[Fuzz]], subscribers: dict[str, tuple[str, ...]]
                   ) -> dict[str, dict[str, dict[str, int]]]:
    """node -> topic -> cause -> count, for the nodes that validate (all but the recorder)."""
    out: dict[str, dict[str, Counter]] = {}
    for burst in plan:
        for f in burst:
            for node in subscribers.get(f.topic, ()):
                out.setdefault(node, {}).setdefault(f.topic, Counter())[f.cause] += 1
    return {n: {t: dict(c) for t, c in per.items()} for n, per in out.items()}


# --------------------------------------------------------------------------- the injector

def main() -> None:
    """Publish the plan into the running graph (see the module docstring)."""
    import rclpy
    from rclpy.duration import Duration
    from std_msgs.msg import Float64MultiArray, String

    from neuro_mrac.core.config import load_config
    from neuro_mrac.core.identifier import Identifier
    from neuro_mrac.nodes.qos import qos_profile
    from neuro_mrac.wire import Codec, WireError

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from conftest import wait_links

    seed, config = int(sys.argv[1]), sys.argv[2]
    shapes = Identifier.from_params(load_config(config).params("identifier"), 0).weights_shapes
    plan = fuzz_plan(seed, shapes)
    rclpy.init()
    node = rclpy.create_node("fuzzer")
    loop_qos = qos_profile(topics.LOOP_QOS)
    # the JSON topics keep the last 20 (transient_local): a writer that keeps only those
    # would forget the oldest of a burst before a slow reader acknowledged them
    json_qos = qos_profile(dict(topics.READY_QOS, depth=topics.WRITER_DEPTH))
    # the writers keep every message until it is acknowledged (as the graph's writers do)
    deep = qos_profile(dict(topics.LOOP_QOS, depth=topics.WRITER_DEPTH))
    pubs = {t: node.create_publisher(Float64MultiArray, t, deep) for t in DATA_TOPICS}
    pubs.update({t: node.create_publisher(String, t, json_qos) for t in JSON_TOPICS})
    last_k = [-1]

    out_codec, samples = Codec.of(DATA_TOPICS["plant/output"]), load_config(config).samples

    def on_output(raw: bytes) -> None:   # the plant's progress (this node's own fuzz aside)
        try:
            k, _ = out_codec.decode(raw)
        except WireError:
            return
        if k < samples:
            last_k[0] = max(last_k[0], k)

    node.create_subscription(Float64MultiArray, "plant/output", on_output, loop_qos, raw=True)

    if not wait_links(node, pubs, 30, until=lambda: last_k[0] >= START_K):
        sys.exit(f"the graph never ran with every fuzz link matched (last plant sample "
                 f"{last_k[0]})")
    t_ready = time.monotonic()
    sent, first_k, t0 = 0, last_k[0], time.monotonic()
    for burst in plan:
        for f in burst:
            pubs[f.topic].publish(f.raw)
            sent += 1
        # Paced by the graph: each node takes everything queued when it wakes for a
        # sample, so a burst is gone from the readers' keep-last histories (depth 100)
        # a few samples later and no real message is ever pushed out by the fuzz.
        since = last_k[0]
        pace = PACE_SAMPLES * (3 if burst[0].string else 1)   # the reference wakes every 4 ms
        while last_k[0] < since + pace and time.monotonic() < t_ready + 30:
            rclpy.spin_once(node, timeout_sec=0.01)
    acked = []   # every reader has every message (the waits overlap: each takes ~0.2 s)
    waits = [threading.Thread(target=lambda p=p: acked.append(
        p.wait_for_all_acked(Duration(seconds=5)))) for p in pubs.values()]
    for w in waits:
        w.start()
    for w in waits:
        w.join()
    if not all(acked):
        sys.exit("some fuzz messages were never acknowledged")
    t_end = time.monotonic() + 0.05
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.01)
    print("FUZZED " + json.dumps({"sent": sent, "first_k": first_k, "last_k": last_k[0],
                                  "seconds": time.monotonic() - t0}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
