"""The nodes' rate-limited logger: bursts pass, the rest is counted and said, rclpy is happy."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import ros_env

from neuro_mrac.nodes.rosout import RateLimitedLogger


class Lines:
    """Collects what a logger would print, by severity."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def __getattr__(self, severity: str):
        return lambda text: self.lines.append((severity, text))


def test_a_burst_passes_then_the_rate_and_the_count_held_back_is_said():
    """50 at once pass, then at most `rate` a second; the next line says how many waited."""
    out = Lines()
    log = RateLimitedLogger(out, burst=50, rate=10.0)
    for i in range(200):
        log.info(f"line {i}")
    assert [t for _, t in out.lines] == [f"line {i}" for i in range(50)]
    assert log.suppressed == {"info": 150}
    log.t -= 0.25                  # a quarter of a second later: two lines' worth
    log.error("later")
    assert out.lines[50:] == [("error", "150 log line(s) held back by the rate limit (10/s "
                                         "after a burst of 50)"), ("error", "later")]


@pytest.mark.ros
def test_rclpy_sees_the_nodes_own_call_sites(domain):
    """each severity from its own line of the caller: rclpy raises if one site had two."""
    code = ("import rclpy; from neuro_mrac.nodes.rosout import RateLimitedLogger\n"
            "rclpy.init(); n = rclpy.create_node('log_sites', enable_rosout=False)\n"
            "log = RateLimitedLogger(n.get_logger(), burst=2, rate=0.001)\n"
            "for i in range(4):\n"
            "    log.info('i'); log.warning('w'); log.error('e')\n"
            "log.tokens = 2.0\n"
            "log.warning('after')\n"
            "print('OK', log.suppressed)\n")
    r = subprocess.run([sys.executable, "-c", code], env=ros_env(domain), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr
    assert "10 log line(s) held back" in r.stderr and "after" in r.stderr, r.stderr
