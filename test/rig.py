"""The rig simulator as a test fixture: a real Modbus TCP server or a pty pair.

``RigSim`` starts ``neuro-mrac rig-sim`` in its own process (the source tree on
PYTHONPATH), waits for its banner, and reads back its state file: what the
actuators last received and when, the faults injected and the level.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from conftest import CONFIGS, ROOT

MODBUS = CONFIGS / "example5_modbus.yaml"
SERIAL = CONFIGS / "example5_serial.yaml"
QUADRUPLE = CONFIGS / "example6_modbus.yaml"   # 2 levels, 2 pumps


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now (never the examples' 15020)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rig_config(tmp_path: Path, base: Path, name: str = "rig", **changes: Any) -> Path:
    """A copy of ``base`` with ``section__key=value`` changes (``glob`` for ``/**``)."""
    raw = yaml.safe_load(base.read_text())
    for key, value in changes.items():
        section, _, param = key.partition("__")
        section = "/**" if section == "glob" else section
        raw.setdefault(section, {"ros__parameters": {}})["ros__parameters"][param] = value
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


class RigSim:
    """``neuro-mrac rig-sim CONFIG --modbus 127.0.0.1:PORT`` (or ``--serial pty``, or
    ``--modbus-rtu pty`` with ``rtu``); ``pty_link`` names the driver's pty; ``speedup``
    N steps the plant every sample_time / N; ``wrap`` comes before the command
    (``ip netns exec NS``)."""

    def __init__(self, config: Path, tmp_path: Path, modbus_port: int | None = None,
                 faults: tuple[str, ...] = (), comm_watchdog: float = 0.5, rtu: bool = False,
                 pty_link: Path | None = None, speedup: float = 1.0,
                 wrap: tuple[str, ...] = ()) -> None:
        self.state_path = tmp_path / f"rig-state-{time.monotonic_ns()}.json"
        where = (["--modbus", f"127.0.0.1:{modbus_port}"] if modbus_port is not None
                 else ["--modbus-rtu" if rtu else "--serial", "pty"])
        if pty_link is not None:
            where += ["--pty-link", str(pty_link)]
        cmd = [*wrap, sys.executable, "-m", "neuro_mrac.cli", "rig-sim", str(config), *where,
               "--state", str(self.state_path), "--comm-watchdog", str(comm_watchdog),
               "--speedup", str(speedup)]
        for f in faults:
            cmd += ["--fault", f]
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env,
                                     start_new_session=True)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + 20
        while not any(ln.startswith("rig-sim: ") for ln in self.lines):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"rig-sim did not start: {self.proc.stderr.read()}")
            time.sleep(0.02)
        m = re.search(r" on (/\S+),", self.lines[0])
        self.device = m.group(1) if m else None
        while not self.state_path.exists():
            time.sleep(0.01)

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def send(self, word: str) -> None:
        """A stdin command (a fault, clear, state)."""
        self.proc.stdin.write(word + "\n")
        self.proc.stdin.flush()

    def apply(self, word: str, timeout: float = 10.0) -> None:
        """Send a fault (or clear) and wait until rig-sim says it applied it."""
        said = f"rig-sim: {word}\n"
        before = self.lines.count(said)
        self.send(word)
        deadline = time.monotonic() + timeout
        while self.lines.count(said) <= before:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"rig-sim did not apply {word!r} within {timeout:g} s")
            time.sleep(0.005)

    def wait_state(self, pred: Any, what: str, timeout: float = 10.0) -> dict[str, Any]:
        """Until a state snapshot (rewritten every 50 ms) satisfies ``pred``; return it."""
        deadline = time.monotonic() + timeout
        while True:
            state = self.state()
            if pred(state):
                return state
            if time.monotonic() > deadline:
                raise AssertionError(f"waited {timeout:g} s for {what}; last state: "
                                     f"actuators {state['actuators']}, faults {state['faults']}")
            time.sleep(0.01)

    def state(self) -> dict[str, Any]:
        """The latest snapshot (rewritten every 50 ms)."""
        for _ in range(50):
            try:
                return json.loads(self.state_path.read_text())
            except (OSError, ValueError):
                time.sleep(0.01)
        raise AssertionError("no rig-sim state")

    def kill(self) -> float:
        """SIGKILL; return when."""
        t = time.monotonic()
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(5)
        return t

    def stop(self) -> dict[str, Any]:
        """SIGINT, then the final state."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        return self.state()


def plant_output_ks(bag: Path) -> np.ndarray:
    """Sample indices of plant/output in a bag, read with rosbags (not the project's reader)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    ks = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        conns = [c for c in reader.connections if c.topic == "/plant/output"]
        for conn, _, raw in reader.messages(connections=conns):
            ks.append(int(reader.deserialize(raw, conn.msgtype).data[0]))
    return np.asarray(ks)


def mcap_count(bag: Path, topic: str) -> int:
    """Messages of ``topic`` in the bag, counted with the mcap reader."""
    from mcap.reader import make_reader
    (f,) = bag.glob("*.mcap")
    with open(f, "rb") as fh:
        summary = make_reader(fh).get_summary()
    ids = [cid for cid, ch in summary.channels.items() if ch.topic == topic]
    return sum(summary.statistics.channel_message_counts.get(i, 0) for i in ids)


def unpublished_samples(summary) -> list[int]:
    """The samples plant_hw stepped without publishing: its own resyncs' gaps (from..to-1).

    A stall of the host longer than a sample makes plant_hw resynchronise to the wall
    clock; the samples it jumps over are counted there, not lost.
    """
    hw = summary["resyncs"].get("plant_hw", {"skipped": 0, "gaps": []})
    unpublished = [k for g in hw["gaps"] for k in range(g["from"], g["to"])]
    assert len(unpublished) == hw["skipped"], hw
    return unpublished
