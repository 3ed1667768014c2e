"""Recorder throughput: the real recorder process against a publisher process flooding
all 8 loop topics, at rising rates; loss, messages/s, MB/s and the recorder's CPU,
side by side with what the graph needs (8 topics x 1000 samples/s = 8000 messages/s).

    .venv/bin/python bench/bag_bench.py [--seconds 3] [--rates 1000 2000 3000 4000 5000 0]

A rate of 0 means "as fast as the publisher can". Each trial is one fresh pair of
processes on its own ROS_DOMAIN_ID (120-126).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))

from make_sample_bag import start_publisher, start_recorder, stats_of, stop  # noqa: E402

from neuro_mrac import topics  # noqa: E402

NEEDED_SAMPLES_PER_S = 1000   # about what the pipelined graph reaches
N_TOPICS = len(topics.DATA_TOPICS)
NEEDED_MSGS_PER_S = NEEDED_SAMPLES_PER_S * N_TOPICS


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def trial(rate: float, seconds: float, domain: int, tmp: Path) -> dict:
    bag = tmp / f"bench_{int(rate)}"
    rec = start_recorder(bag, domain)
    samples = int(rate * seconds) if rate > 0 else 20000
    log = tmp / f"pub_{int(rate)}.json"
    pub = start_publisher(domain, "--samples", str(samples), "--rate", str(rate),
                          "--log", str(log))
    from make_sample_bag import wait_line
    wait_line(pub, "PUBLISHING", timeout=60)
    cpu0, t0 = cpu_seconds(rec.pid), time.monotonic()
    pub.wait(timeout=seconds * 10 + 120)
    cpu1, t1 = cpu_seconds(rec.pid), time.monotonic()
    code, out, err = stop(rec, signal.SIGINT)
    if code != 0:
        raise RuntimeError(f"recorder failed: {err}")
    sent_log = json.loads(log.read_text())
    sent = sum(sent_log["sent"].values())
    recorded = sum(stats_of(out)["recorded"].values())
    elapsed = sent_log["elapsed_s"]
    size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
    return {
        "rate": rate, "sent": sent, "recorded": recorded, "lost": sent - recorded,
        "msgs_per_s": sent / elapsed, "mb_per_s": size / elapsed / 1e6,
        "recorder_cpu": (cpu1 - cpu0) / (t1 - t0),
        "cpu_us_per_msg": (cpu1 - cpu0) / max(1, recorded) * 1e6,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--rates", type=float, nargs="+", default=[1000, 2000, 3000, 4000, 5000, 0],
                   help="samples/s per topic (0: unthrottled)")
    a = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, rate in enumerate(a.rates):
            rows.append(trial(rate, a.seconds, 120 + i % 7, Path(tmp)))
            r = rows[-1]
            print(f"  trial {'max' if rate == 0 else int(rate)} samples/s: "
                  f"{r['msgs_per_s']:.0f} msg/s, lost {r['lost']}", file=sys.stderr)
    print(f"\nrecorder throughput ({N_TOPICS} topics; the graph needs "
          f"{NEEDED_SAMPLES_PER_S} samples/s = {NEEDED_MSGS_PER_S} msg/s)")
    print(f"{'samples/s':>10} {'msg/s':>9} {'x need':>7} {'MB/s':>6} {'sent':>7} "
          f"{'lost':>6} {'rec CPU':>8} {'us/msg':>7}")
    for r in rows:
        label = "max" if r["rate"] == 0 else f"{int(r['rate'])}"
        print(f"{label:>10} {r['msgs_per_s']:9.0f} {r['msgs_per_s'] / NEEDED_MSGS_PER_S:7.2f} "
              f"{r['mb_per_s']:6.2f} {r['sent']:7d} {r['lost']:6d} "
              f"{r['recorder_cpu'] * 100:7.0f}% {r['cpu_us_per_msg']:7.1f}")
    clean = [r for r in rows if r["lost"] == 0]
    if clean:
        best = max(clean, key=lambda r: r["msgs_per_s"])
        print(f"\nhighest zero-loss rate: {best['msgs_per_s']:.0f} msg/s, "
              f"{best['mb_per_s']:.2f} MB/s = {best['msgs_per_s'] / NEEDED_MSGS_PER_S:.2f}x "
              "what the graph needs")
    else:
        print("\nno trial was loss-free")
    need = [r for r in rows if r["rate"] == NEEDED_SAMPLES_PER_S]
    if need:
        print(f"recorder CPU at the needed rate: {need[0]['recorder_cpu'] * 100:.0f}% of a core")
    return 0


if __name__ == "__main__":
    sys.exit(main())
