"""What a node's log line costs: stderr only, /rosout with no reader, /rosout with a reader.

    .venv/bin/python bench/log_cost.py [--lines N]

Each case is a fresh process (``--disable-rosout-logs`` is a process-wide switch) that
logs N lines through the nodes' logger (``nodes.rosout.RateLimitedLogger``, its limit
lifted here, then at its default: the lines it holds back cost only a count) and
prints the process CPU microseconds per line. The reader, when there is one, is a
second process subscribed to /rosout with rqt_console's depth. stderr goes to
/dev/null, as the orchestrator's files would take it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

CASE = """
import sys, time, rclpy
from neuro_mrac.nodes.rosout import RateLimitedLogger
n, limit, wait = int(sys.argv[1]), sys.argv[2] == "limit", float(sys.argv[3])
rclpy.init(args=sys.argv[4:])
node = rclpy.create_node("log_cost", enable_rosout=True)
log = RateLimitedLogger(node.get_logger()) if limit else \\
    RateLimitedLogger(node.get_logger(), burst=10 ** 9, rate=10 ** 9)
deadline = time.monotonic() + wait      # a reader (if any) matches the /rosout writer
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
t0 = time.process_time()
for i in range(n):
    log.info(f"sample {i}: a line of the length the nodes log, about sixty characters")
print((time.process_time() - t0) / n * 1e6, sum(log.suppressed.values()))
"""

READER = """
import sys, rclpy
from rcl_interfaces.msg import Log
rclpy.init()
node = rclpy.create_node("log_reader", enable_rosout=False)
got = [0]
node.create_subscription(Log, "/rosout", lambda m: got.__setitem__(0, got[0] + 1), 1000)
print("READY", flush=True)
while rclpy.ok():
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def run(lines: int, limit: bool, args: list[str], env: dict[str, str], wait: float = 0.0
        ) -> tuple[float, int]:
    # A file, not -c: rclpy looks up the source line of each call site, and for "<string>"
    # it would search sys.path every time, which a node (a module on disk) never pays.
    with tempfile.NamedTemporaryFile("w", suffix=".py", prefix="log_cost_") as script:
        script.write(CASE)
        script.flush()
        return _run(script.name, lines, limit, args, env, wait)


def _run(script: str, lines: int, limit: bool, args: list[str], env: dict[str, str],
         wait: float) -> tuple[float, int]:
    out = subprocess.run([sys.executable, script, str(lines),
                          "limit" if limit else "free", str(wait), "--ros-args", *args],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         timeout=300)
    us, held = out.stdout.split()
    return float(us), int(held)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lines", type=int, default=5000)
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 199)),
                   help="ROS domain (default: $ROS_DOMAIN_ID, else 199)")
    a = p.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(a.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    for name, args in (("stderr only (--disable-rosout-logs)", ["--disable-rosout-logs"]),
                       ("/rosout, no reader", [])):
        us, _ = run(a.lines, False, args, env)
        print(f"{name:<44} {us:7.1f} us CPU per line")
    reader = subprocess.Popen([sys.executable, "-c", READER], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True)
    try:
        reader.stdout.readline()
        time.sleep(0.5)
        us, _ = run(a.lines, False, [], env, wait=2.0)
        print(f"{'/rosout, one reader':<44} {us:7.1f} us CPU per line")
        us, held = run(a.lines, True, [], env, wait=2.0)
        print(f"{'/rosout, one reader, rate-limited (default)':<44} {us:7.1f} us CPU per "
              f"line ({held} of {a.lines} held back)")
    finally:
        reader.terminate()
        reader.wait(10)
    print(f"load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
