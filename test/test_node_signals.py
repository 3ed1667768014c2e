"""A node process's stop signals: none is lost or turned into a traceback during start-up.

A SIGINT that came while rclpy started or the node was being built used to raise
KeyboardInterrupt wherever the main thread was, abandoning a half-built node; and a
node whose parent ignored SIGINT (a background job of a non-interactive shell passes
the ignore on) lost a stop sent before its handlers were in, and then ran forever.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time

import pytest
from conftest import CONFIGS, ros_env

from neuro_mrac.nodes.process import StopSignals


class _Node:
    def __init__(self) -> None:
        self.stops = 0

    def request_stop(self) -> None:
        self.stops += 1


@pytest.fixture
def restore_handlers():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def test_a_stop_before_the_node_exists_reaches_it_once_it_does(restore_handlers):
    stop = StopSignals()
    os.kill(os.getpid(), signal.SIGINT)
    os.kill(os.getpid(), signal.SIGTERM)
    assert stop.requested and stop.pending == 2
    node = _Node()
    stop.attach(node)
    assert node.stops == 2 and not stop.requested      # each signal once (recorder: 2 = now)
    os.kill(os.getpid(), signal.SIGINT)
    assert node.stops == 3 and stop.pending == 0       # later ones go straight to the node


def test_no_stop_no_request(restore_handlers):
    stop = StopSignals()
    node = _Node()
    stop.attach(node)
    assert node.stops == 0 and not stop.requested


@pytest.mark.ros
@pytest.mark.parametrize("parent", [signal.SIG_DFL, signal.SIG_IGN], ids=["default", "ignored"])
def test_a_node_stopped_during_its_start_up_exits_without_a_traceback(tmp_path, domain,
                                                                      parent):
    """SIGINT 0-0.3 s after the node module's imports: exit 0, no traceback, in time.

    The stop lands while rclpy is imported and started or the node is built (the
    node's own module is imported first, as its launcher does). ``parent``: SIGINT as
    the parent left it (a terminal: default; a background job of a non-interactive
    shell: ignored). Before StopSignals, on a loaded two-core host, these same 12 stops
    gave 12 KeyboardInterrupt tracebacks (default) and 12 lost stops, the node running
    on until killed (ignored).
    """
    rng = random.Random(7)
    script = ("import sys, time; import neuro_mrac.nodes.identifier as m; "
              "print('IMPORTED', flush=True); "
              "time.sleep(float(sys.argv[1])); "
              "m.main(['identifier', '--ros-args', '--params-file', sys.argv[2]])")
    for _ in range(12):
        delay = rng.uniform(0.0, 0.3)
        proc = subprocess.Popen([sys.executable, "-c", script, "0", str(CONFIGS / "paper" /
                                 "example1.yaml")], cwd=tmp_path, env=ros_env(domain),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, parent))
        assert proc.stdout.readline().strip() == "IMPORTED"
        time.sleep(delay)
        os.killpg(proc.pid, signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            raise AssertionError(f"the node ignored a SIGINT sent {delay:.2f} s after its "
                                 f"imports: {err[-2000:]}") from None
        assert proc.returncode == 0, (delay, err)
        assert "Traceback" not in err, (delay, err)
