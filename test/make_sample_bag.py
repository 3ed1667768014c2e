"""Synthetic node graph for the bag tests: publishes every loop topic through real rclpy.

Not a pytest module. Modes:

``python test/make_sample_bag.py sample [OUT]``
    Regenerate ``test/data/sample_example1.bag``: starts the real recorder process
    and a publisher process of synthetic-but-plausible messages (paper example 1
    plant, a switching-free reference model, a tracking controller, a tiny online
    MLP identifier), then stops the recorder with SIGINT.
``python test/make_sample_bag.py real [DURATION]``
    Regenerate it from a real run of the node graph instead (``neuro-mrac run
    config/paper/example1.yaml --duration DURATION``, recorded by the real
    recorder, then rewritten with zstd chunks to stay small).
``python test/make_sample_bag.py publish --samples N --rate R [--topics ...] [--log F]``
    The publisher process alone (tests and the benchmark use it).
``python test/make_sample_bag.py stub-identifier``
    A stand-in identifier node: learns from ``plant/output`` (y(k) and
    u_applied = u(k-1)) with the same tiny online model the publisher uses and
    publishes ``identifier/weights`` k.

Everything is deterministic: ``SyntheticGraph(seed).sample(k)`` gives the bytes
of every message of sample k, so tests compare what a reader returns with what
was published.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.wire import Codec

ACK_WAIT_S = 10.0   # how long the synthetic publisher waits for its readers at the end

ROOT = Path(__file__).resolve().parents[1]

SAMPLE_TIME = 0.01
SAMPLE_BAG = ROOT / "test" / "data" / "sample_example1.bag"
# Shapes of the weights message fields this model fills; a field the contract adds
# later travels as one zero.
SHAPES = {"W1": (2, 3), "b1": (2,), "W2": (1, 2), "b2": (1,), "regressor": (3,),
          "history": (3,), "u_slot": (3,)}
CONFIG_TEXT = f"""\
# Synthetic stand-in for a run of paper example 1, written by test/make_sample_bag.py.
/**:
  ros__parameters:
    sample_time: {SAMPLE_TIME}
    seed: 7
    duration: 3.0
    mode: lockstep
    u_min: -10.0
    u_max: 10.0
plant_sim:
  ros__parameters:
    model: example1
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 1.0
    frequency: 0.5
    model: difference
    a: [0.2, 0.2]
    b: [1.0]
identifier:
  ros__parameters:
    hidden: 2
    learning_rate: 0.05
synthetic_generator:
  ros__parameters:
    script: test/make_sample_bag.py
"""

CODECS = {t.name: Codec.of(t.fields) for t in topics.DATA_TOPICS}
CODECS[topics.IDENTIFIER_WEIGHTS.name] = Codec.of(
    topics.IDENTIFIER_WEIGHTS.fields,
    [SHAPES.get(f, (1,)) for f in topics.IDENTIFIER_WEIGHTS.fields])


class OnlineModel:
    """A 3-2-1 tanh MLP learning y(k) from [y(k-1), y(k-2), u(k-1)] by plain SGD."""

    def __init__(self, seed: int = 7, lr: float = 0.05) -> None:
        rng = np.random.default_rng(seed)
        self.W1 = rng.uniform(-0.5, 0.5, (2, 3))
        self.b1 = np.zeros(2)
        self.W2 = rng.uniform(-0.5, 0.5, (1, 2))
        self.b2 = np.zeros(1)
        self.lr = lr

    def predict(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        h = np.tanh(self.W1 @ x + self.b1)
        return float((self.W2 @ h + self.b2)[0]), h

    def learn(self, y: float, x: np.ndarray) -> None:
        pred, h = self.predict(x)
        e = y - pred
        dh = (self.W2[0] * e) * (1 - h * h)
        self.W2 += self.lr * e * h[None, :]
        self.b2 += self.lr * e
        self.W1 += self.lr * np.outer(dh, x)
        self.b1 += self.lr * dh

    def weights(self, regressor: np.ndarray) -> np.ndarray:
        """The weights payload in the contract's field order."""
        values = {"W1": self.W1, "b1": self.b1, "W2": self.W2, "b2": self.b2,
                  "regressor": regressor, "history": regressor,
                  "u_slot": np.array([2.0, 0.0, 1.0])}
        return np.concatenate([np.ravel(values.get(f, np.zeros(SHAPES.get(f, (1,)))))
                               for f in topics.IDENTIFIER_WEIGHTS.fields])


class Learner:
    """The identifier side: weights k from y(k), y(k-1), y(k-2), u(k-1)."""

    def __init__(self, seed: int = 7) -> None:
        self.model = OnlineModel(seed)
        self.y: dict[int, float] = {}
        self.u: dict[int, float] = {}

    def regressor(self, k: int) -> np.ndarray:
        """[y(k-1), y(k-2), u(k-1)], zeros before the start."""
        return np.array([self.y.get(k - 1, 0.0), self.y.get(k - 2, 0.0), self.u.get(k - 1, 0.0)])

    def weights_message(self, k: int) -> bytes:
        """Learn from y(k) and return the weights message k (needs y(k) and u(k-1))."""
        self.model.learn(self.y[k], self.regressor(k))
        # x(k) = [y(k), y(k-1), u(k)] with the u(k) entry still 0 (u_slot says where).
        x = np.array([self.y[k], self.y.get(k - 1, 0.0), 0.0])
        return CODECS[topics.IDENTIFIER_WEIGHTS.name].encode(k, self.model.weights(x))


class SyntheticGraph:
    """Every message of every sample of a plausible closed-loop run, as raw CDR bytes."""

    def __init__(self, seed: int = 7) -> None:
        self.rng = np.random.default_rng(seed + 1)
        self.learner = Learner(seed)
        self.y = 0.0
        self.yd = [0.0, 0.0]  # yd(k), yd(k-1)
        self.e_prev = 0.0
        self.k = 0

    def next_sample(self) -> list[tuple[str, bytes]]:
        """The messages of sample k (in the lockstep order), then advance to k+1."""
        k, y = self.k, self.y
        L = self.learner
        L.y[k] = y
        out = [(topics.PLANT_OUTPUT.name,
                CODECS["plant/output"].encode(k, [y, L.u.get(k - 1, 0.0)]))]
        out.append((topics.IDENTIFIER_WEIGHTS.name, L.weights_message(k)))
        t = k * SAMPLE_TIME
        r = math.sin(2 * math.pi * 0.5 * t)
        yd, yd_prev = self.yd
        yd_next = 0.2 * yd + 0.2 * yd_prev + r
        out.append((topics.REFERENCE.name, CODECS["reference"].encode(k, [r, yd, yd_next])))
        e = yd - y
        a_e, b_e = 0.01 * e, 0.001 * self.e_prev
        ym_next = yd_next - a_e - b_e
        out.append((topics.AUGMENTED_OUTPUT.name,
                    CODECS["augmented_output"].encode(k, [ym_next, a_e, b_e])))
        # A controller that learns: exact inverse of example 1, faded in, plus dither.
        blend = 1 - math.exp(-k / 40)
        target = ym_next - y / (1 + y * y)
        u = blend * math.copysign(abs(target) ** (1 / 3), target) \
            + 0.05 * (1 - blend) * self.rng.standard_normal()
        u = min(10.0, max(-10.0, u))
        L.u[k] = u
        out.append((topics.PLANT_COMMAND.name, CODECS["plant/command"].encode(k, [u])))
        y_hat, _ = L.model.predict(np.array([y, L.y.get(k - 1, 0.0), u]))
        out.append((topics.IDENTIFIER_PREDICTION.name,
                    CODECS["identifier/prediction"].encode(k, [y_hat])))
        eps = 1e-6
        d = (L.model.predict(np.array([y, L.y.get(k - 1, 0.0), u + eps]))[0] - y_hat) / eps
        out.append((topics.SENSITIVITY.name, CODECS["sensitivity"].encode(k, [d])))
        lr = 3e-4 * math.exp(0.3 * abs(e))
        out.append((topics.CONTROLLER_STATUS.name,
                    CODECS["controller/status"].encode(
                        k, [lr, -abs(e) * 1e-3, 0.0, abs(e) * 1e-3, float(k >= 20)])))
        # Plant of example 1 (eq 17): y(k+1) = y/(1+y^2) + u^3.
        self.y = y / (1 + y * y) + u ** 3
        self.yd = [yd_next, yd]
        self.e_prev = e
        self.k += 1
        return out


def expected_messages(n: int, topic_names: list[str] | None = None,
                      seed: int = 7) -> dict[str, list[bytes]]:
    """The bytes ``publish`` sends for samples 0..n-1, per topic."""
    g = SyntheticGraph(seed)
    out: dict[str, list[bytes]] = {}
    for _ in range(n):
        for name, raw in g.next_sample():
            if topic_names is None or name in topic_names:
                out.setdefault(name, []).append(raw)
    return out


def status_bytes(text: str) -> bytes:
    raw = text.encode() + b"\x00"
    pad = b"\x00" * ((4 - len(raw) % 4) % 4)
    return b"\x00\x01\x00\x00" + len(raw).to_bytes(4, "little") + raw + pad


# ------------------------------------------------------------------------ ROS processes

def publish_main(argv: list[str]) -> int:
    """Publish ``--samples`` samples at ``--rate`` samples/s; log what was sent when."""
    p = argparse.ArgumentParser(prog="make_sample_bag.py publish")
    p.add_argument("--samples", type=int, default=300)
    p.add_argument("--rate", type=float, default=200.0, help="samples/s (0: as fast as can)")
    p.add_argument("--topics", nargs="*", default=None)
    p.add_argument("--status", action="store_true", help="also publish graph/status")
    p.add_argument("--subscribers", type=int, default=1,
                   help="wait for this many subscribers on every topic")
    p.add_argument("--log", default=None, help="write a JSON log of what was sent")
    p.add_argument("--seed", type=int, default=7)
    a = p.parse_args(argv)

    import rclpy
    from std_msgs.msg import Float64MultiArray, String

    stop = init_with_stop_flag(rclpy)
    node = rclpy.create_node("synthetic_graph")
    names = a.topics or [t.name for t in topics.DATA_TOPICS]
    qos = qos_profile(topics.LOOP_QOS)
    pubs = {n: node.create_publisher(Float64MultiArray, n, qos) for n in names}
    status = node.create_publisher(String, topics.GRAPH_STATUS, qos) if a.status else None
    waiting = list(pubs.values()) + ([status] if status else [])
    # Matching is not symmetric in time: our writers may count a reader whose own side
    # has not matched yet, and what they send before that is lost to it. So the readers'
    # side is confirmed too, from their graph/ready reports (the recorder reports once
    # every data topic has a publisher, with the counts).
    confirmed: dict[str, dict] = {}

    def on_ready(msg: Any) -> None:
        with contextlib.suppress(ValueError, TypeError, AttributeError):
            rep = json.loads(msg.data)
            counts = rep.get("publishers") or rep.get("subs") or {}
            if rep.get("ready") and all(counts.get(n, 0) >= 1 for n in pubs):
                confirmed[str(rep["node"])] = rep

    node.create_subscription(String, topics.GRAPH_READY, on_ready,
                                         qos_profile(topics.READY_QOS))
    deadline = time.monotonic() + 30
    while (any(x.get_subscription_count() < a.subscribers for x in waiting)
           or len(confirmed) < a.subscribers):
        if time.monotonic() > deadline or stop[0]:
            print(f"publish: {len(confirmed)} of {a.subscribers} subscribers confirmed "
                  "their side of the match", file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.02)

    print("PUBLISHING", flush=True)
    g = SyntheticGraph(a.seed)
    sent = dict.fromkeys(names, 0)
    sample_t: list[int] = []
    t0 = time.monotonic()
    for k in range(a.samples):
        if stop[0]:
            break
        if a.rate > 0:
            delay = t0 + k / a.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        for name, raw in g.next_sample():
            if name in pubs:
                pubs[name].publish(raw)
                sent[name] += 1
        sample_t.append(time.time_ns())
        if status is not None and (k % 50 == 0 or k == a.samples - 1):
            event = "end" if k == a.samples - 1 else "progress"
            status.publish(status_bytes(json.dumps({"node": "plant_sim", "k": k,
                                                    "event": event})))
            sent[topics.GRAPH_STATUS] = sent.get(topics.GRAPH_STATUS, 0) + 1
    elapsed = time.monotonic() - t0
    if a.log:
        Path(a.log).write_text(json.dumps({"sent": sent, "sample_time_ns": sample_t,
                                           "elapsed_s": elapsed,
                                           "messages_per_sample": len(pubs)}))
    print(json.dumps({"sent": sent, "elapsed_s": elapsed}), flush=True)
    # Reliable delivery finishes before the writers go away: what a lagging reader (the
    # recorder beside another suite) has not acknowledged yet would be lost with them.
    from rclpy.duration import Duration
    for x in waiting:
        if not x.wait_for_all_acked(Duration(seconds=ACK_WAIT_S)):
            print(f"publish: {x.topic_name} not acknowledged within {ACK_WAIT_S:g} s",
                  file=sys.stderr, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def init_with_stop_flag(rclpy: Any) -> list[bool]:
    """``rclpy.init`` without rclpy's signal handlers: SIGINT/SIGTERM set the flag returned.

    rclpy's handler shuts the context down under a spinning executor, which then fails
    to build its next wait set ("context is not valid") and ends in a traceback.
    """
    stop = [False]

    def on_signal(signum: int, frame: Any) -> None:
        stop[0] = True

    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return stop


def stub_identifier_main(argv: list[str]) -> int:
    """A stand-in identifier: weights k from plant/output k (y(k) and u_applied = u(k-1))."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray, String

    stop = init_with_stop_flag(rclpy)
    node = rclpy.create_node("identifier")
    qos = qos_profile(topics.LOOP_QOS)
    learner = Learner()
    y_codec = Codec.of(topics.PLANT_OUTPUT.fields)
    pub = node.create_publisher(Float64MultiArray, topics.IDENTIFIER_WEIGHTS.name, qos)
    ready_pub = node.create_publisher(String, topics.GRAPH_READY, qos_profile(topics.READY_QOS))
    state = {"next": 0, "published": 0, "ready": False}

    def on_output(raw: bytes) -> None:
        k, v = y_codec.decode(raw)
        learner.y[k] = float(v[0])
        if k > 0:
            learner.u[k - 1] = float(v[1])
        while state["next"] in learner.y:  # in order, even if a sample came early
            pub.publish(learner.weights_message(state["next"]))
            state["published"] += 1
            state["next"] += 1

    sub = node.create_subscription(Float64MultiArray, topics.PLANT_OUTPUT.name, on_output,
                                   qos, raw=True)

    def check_ready() -> None:
        if not state["ready"] and sub.get_publisher_count() > 0 \
                and pub.get_subscription_count() > 0:
            state["ready"] = True
            msg = String()
            msg.data = json.dumps({"node": "identifier", "ready": True})
            ready_pub.publish(msg)

    node.create_timer(0.05, check_ready)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stop[0]:
        executor.spin_once(timeout_sec=0.05)
    print("NEURO_MRAC_STATS " + json.dumps({"node": "identifier",
                                            "published": state["published"]}), flush=True)
    rclpy.try_shutdown()
    return 0


def child_env(domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def ros_domain(offset: int) -> int:
    """A locked ROS domain in 100..130 for the rest of the current test (conftest)."""
    from conftest import locked_domain
    return locked_domain()


def start_recorder(bag: Path, domain: int, *params: str) -> subprocess.Popen:
    """The real recorder process (own session, so a signal reaches only it)."""
    cmd = [sys.executable, "-m", "neuro_mrac.nodes.recorder", "--ros-args",
           "-p", f"bag_path:={bag}"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.Popen(cmd, env=child_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def start_publisher(domain: int, *args: str) -> subprocess.Popen:
    """The synthetic publisher process."""
    return subprocess.Popen([sys.executable, __file__, "publish", *args],
                            env=child_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_line(proc: subprocess.Popen, text: str, timeout: float = 30.0) -> None:
    """Block until ``proc`` prints a line containing ``text`` on stdout."""
    import selectors
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sel.select(timeout=0.1):
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError(f"process ended before printing {text!r}: "
                                   f"{proc.stderr.read()}")
            if text in line:
                return
    raise TimeoutError(f"no {text!r} within {timeout} s")


def wait_recorded(bag: Path, topic: str, n: int, timeout: float = 30.0) -> int:
    """Until the recorder's metadata.yaml (rewritten every second) counts ``n`` of ``topic``."""
    import yaml
    deadline = time.monotonic() + timeout
    count = 0
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError, yaml.YAMLError, KeyError, TypeError):
            info = yaml.safe_load((bag / "metadata.yaml").read_text())
            count = next((t["message_count"] for t in
                          info["rosbag2_bagfile_information"]["topics_with_message_count"]
                          if t["topic_metadata"]["name"] == "/" + topic), 0)
            if count >= n:
                return count
        time.sleep(0.05)
    raise TimeoutError(f"the recorder had {count} of {n} {topic} messages after {timeout} s")


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT,
         timeout: float = 20.0) -> tuple[int, str, str]:
    """Signal a process group, collect (returncode, stdout, stderr)."""
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def stats_of(stdout: str) -> dict:
    """The one NEURO_MRAC_STATS line of a process's output, decoded."""
    lines = [ln for ln in stdout.splitlines() if ln.startswith("NEURO_MRAC_STATS ")]
    assert len(lines) == 1, stdout
    return json.loads(lines[0].split(" ", 1)[1])


def ros_string(text: str) -> str:
    """A ``-p name:=value`` value that rcl parses as this string (values are YAML)."""
    return "'" + text.replace("'", "''") + "'"


def node_parameters(config_text: str) -> dict:
    """Every node's resolved parameters (shared section merged under each)."""
    import yaml
    doc = yaml.safe_load(config_text)
    shared = doc.get("/**", {}).get("ros__parameters", {})
    return {name: {**shared, **sec.get("ros__parameters", {})}
            for name, sec in doc.items() if name != "/**"}


def sample_main(argv: list[str]) -> int:
    """Record the sample bag through the real recorder."""
    out = Path(argv[0]) if argv else SAMPLE_BAG
    if out.exists():
        import shutil
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    env = child_env(int(os.environ.get("ROS_DOMAIN_ID", "129")))
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "example1_synthetic.yaml"
        cfg.write_text(CONFIG_TEXT)
        rec = subprocess.Popen(
            [sys.executable, "-m", "neuro_mrac.nodes.recorder", "--ros-args",
             "-p", f"bag_path:={out}", "-p", f"config_path:={cfg}", "-p", "seed:=7",
             "-p", "compression:=zstd",
             "-p", "node_parameters_json:="
             + ros_string(json.dumps(node_parameters(CONFIG_TEXT)))],
            env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)
        pub = subprocess.run(
            [sys.executable, __file__, "publish", "--samples", "300", "--rate", "200",
             "--status"], env=env, capture_output=True, text=True, timeout=60)
        print(pub.stdout.strip(), pub.stderr.strip())
        os.killpg(rec.pid, signal.SIGINT)
        stdout, _ = rec.communicate(timeout=20)
        print(stdout.strip())
    size = sum(f.stat().st_size for f in out.iterdir())
    print(f"{out}: {size / 1024:.1f} KiB")
    return rec.returncode


def write_synthetic_bag(path: Path, n: int = 300, seed: int = 7,
                        flush_every: int = 0) -> Path:
    """The synthetic run written straight through BagWriter (no ROS).

    ``flush_every`` > 0 closes a chunk every that many samples, as the recorder's
    periodic flush does.
    """
    from neuro_mrac.bag.writer import BagWriter
    g = SyntheticGraph(seed)
    t0 = 1_700_000_000_000_000_000
    with BagWriter(path, config_text=CONFIG_TEXT, seed=seed,
                   node_parameters=node_parameters(CONFIG_TEXT)) as w:
        ids = {t.name: w.add_topic("/" + t.name, topics.MSG_TYPE) for t in topics.DATA_TOPICS}
        for k in range(n):
            for i, (name, raw) in enumerate(g.next_sample()):
                w.write(ids[name], t0 + int(k * SAMPLE_TIME * 1e9) + i * 1000, raw)
            if flush_every and k % flush_every == flush_every - 1:
                w.flush()
    return path


def real_main(argv: list[str]) -> int:
    """Regenerate the sample bag from a real run of the node graph (``neuro-mrac run``)."""
    import shutil

    from mcap.writer import CompressionType

    from neuro_mrac.bag.recover import recover
    duration = argv[0] if argv else "0.4"
    out = SAMPLE_BAG
    with tempfile.TemporaryDirectory() as tmp:
        cfg = ROOT / "config" / "paper" / "example1.yaml"
        res = subprocess.run(
            [sys.executable, "-m", "neuro_mrac.cli", "run", str(cfg), "--duration", duration,
             "--quiet", "--json", str(Path(tmp) / "summary.json")],
            cwd=tmp, env=child_env(int(os.environ.get("ROS_DOMAIN_ID", "129"))),
            capture_output=True, text=True, timeout=300)
        if res.returncode != 0:
            print(res.stdout, res.stderr, file=sys.stderr)
            return res.returncode
        bag = Path(json.loads((Path(tmp) / "summary.json").read_text())["bag"])
        if out.exists():
            shutil.rmtree(out)
        shutil.copytree(bag, out)
    for f in out.glob("*.mcap"):
        f.rename(out / f"{out.name}_0.mcap")
    (out / "metadata.yaml").unlink()
    print(recover(out, force=True, compression=CompressionType.ZSTD).summary())
    size = sum(f.stat().st_size for f in out.iterdir())
    print(f"{out}: {size / 1024:.1f} KiB")
    return 0


def main() -> int:
    mode, rest = (sys.argv[1], sys.argv[2:]) if len(sys.argv) > 1 else ("sample", [])
    if mode == "publish":
        return publish_main(rest)
    if mode == "stub-identifier":
        return stub_identifier_main(rest)
    if mode == "sample":
        return sample_main(rest)
    if mode == "real":
        return real_main(rest)
    print(f"unknown mode {mode!r}: sample, publish or stub-identifier", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
