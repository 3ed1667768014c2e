"""Node-graph throughput beside the in-process loop and two floors measured in the same run.

    .venv/bin/python bench/graph_bench.py [CONFIG] [--duration S] [--skip-realtime]

Prints, for Example 1 (full duration unless --duration):

* the in-process loop (``core.loop.run_loop``), samples/s;
* floor 1: a two-process rclpy ping-pong (raw bytes, wait-set spin), round trip ms;
* floor 2: a bare ring of three processes that only forward the sample index,
  samples/s (the rate of a 3-hop loop that does nothing);
* the node graph (``neuro-mrac run``) in lockstep and pipelined mode with the
  recorder on, samples/s, and in realtime mode at Ts = 4 ms, misses and jitter;
* floor 3 (with realtime): a process that only wakes on the same 4 ms grid for
  as many samples, and how many of its wake-ups are more than 3.5 ms late (this
  VM's own timer noise: each would be a miss of even a do-nothing loop);
* realtime at Ts = 1.5 ms and 1 ms (the paper's rate), 10 000 samples each, recorder
  on (``--force``: the sustainable-rate check would refuse what it cannot keep up);
* CPU per sample (every process of the lockstep run, ``cpu_s`` of its summary);
* the targets beside the figures, and the load average the run saw (the machine
  may be shared: a figure from a loaded machine says little about the code).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH_DOMAINS = (196, 197, 198, 199)
REALTIME_SET = ((0.0015, 10_000), (0.001, 10_000))   # (Ts, samples)
# (figure, target, whether the figure meets it)
TARGETS = (
    ("realtime_1.5ms_miss_pct", "<= 0.5 %", lambda v: v <= 0.5),
    ("realtime_1ms_miss_pct", "<= 1 %", lambda v: v <= 1.0),
    ("cpu_ms_per_sample", "<= 1.0 ms", lambda v: v <= 1.0),
    ("lockstep_samples_per_s", ">= 1200", lambda v: v >= 1200),
)


def env_for(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


# --------------------------------------------------------------------------- floor roles

def _ring_member(index: int, members: int, n: int) -> None:
    """Forward the sample index from topic ring<i> to ring<i+1>; member 0 starts and times."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from std_msgs.msg import Float64MultiArray

    from neuro_mrac import topics
    from neuro_mrac.nodes.qos import qos_profile
    from neuro_mrac.wire import Codec

    rclpy.init()
    node = rclpy.create_node(f"ring{index}")
    qos = qos_profile(topics.LOOP_QOS)
    codec = Codec.of(("y",))
    pub = node.create_publisher(Float64MultiArray, f"ring{(index + 1) % members}", qos)
    sub = node.create_subscription(Float64MultiArray, f"ring{index}", lambda m: None, qos,
                                   raw=True)
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.5)   # both ends of every link matched (the other members wait too)
    ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
    t0 = time.perf_counter()
    if index == 0:
        pub.publish(codec.encode(0, [0.0]))
    laps = 0
    while laps < n:
        ws.clear_entities()
        ws.add_subscription(sub.handle)
        ws.wait(2_000_000_000)
        got = sub.handle.take_message(Float64MultiArray, True)
        if got is None:
            if index == 0:
                print(json.dumps({"error": "ring stalled", "laps": laps}), flush=True)
                return
            continue
        k, _ = codec.decode(got[0])
        laps = k + 1
        if index == 0:
            if laps < n:
                pub.publish(codec.encode(k + 1, [0.0]))
        else:
            pub.publish(codec.encode(k, [0.0]))
    if index == 0:
        dt = time.perf_counter() - t0
        print(json.dumps({"laps": n, "lap_ms": dt / n * 1e3, "laps_per_s": n / dt}), flush=True)
    time.sleep(0.3)
    node.destroy_node()
    rclpy.shutdown()


def ring(members: int, n: int, domain: int) -> dict:
    """Run a ring of ``members`` processes for ``n`` laps; member 0's measurement."""
    procs = [subprocess.Popen([sys.executable, __file__, "_ring", str(i), str(members), str(n)],
                              env=env_for(domain), stdout=subprocess.PIPE, text=True)
             for i in range(members)]
    out = procs[0].communicate(timeout=300)[0]
    for p in procs[1:]:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
    return json.loads(out.strip().splitlines()[-1])


def timer_floor(period: float, samples: int, late_s: float) -> dict:
    """A process that does nothing but wake on a ``period`` grid, in SCHED_FIFO as the
    realtime plant is where permitted: how late its wake-ups are on this machine.

    ``late`` counts wake-ups more than ``late_s`` late: a do-nothing realtime loop
    whose command needs the rest of the period would miss those samples.
    """
    code = ("import json, os, sys, time\n"
            "period, n = float(sys.argv[1]), int(sys.argv[2])\n"
            "try:\n"
            "    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))\n"
            "    fifo = True\n"
            "except OSError:\n"
            "    fifo = False\n"
            "lat, t = [], time.monotonic()\n"
            "for _ in range(n):\n"
            "    t += period\n"
            "    d = t - time.monotonic()\n"
            "    if d > 0:\n"
            "        time.sleep(d)\n"
            "    lat.append(time.monotonic() - t)\n"
            "print(json.dumps({'fifo': fifo, 'lat': lat}))\n")
    out = subprocess.run([sys.executable, "-c", code, str(period), str(samples)],
                         capture_output=True, text=True, check=True, timeout=samples * period + 60)
    r = json.loads(out.stdout)
    lat = sorted(r["lat"])
    n = len(lat)
    return {"fifo": r["fifo"], "samples": n, "late": sum(1 for x in lat if x > late_s),
            "p99_ms": 1e3 * lat[int(0.99 * (n - 1))], "p999_ms": 1e3 * lat[int(0.999 * (n - 1))],
            "max_ms": 1e3 * lat[-1]}


# --------------------------------------------------------------------------- graph runs

def graph_run(config: Path, domain: int, *extra: str) -> dict:
    """``neuro-mrac run`` once; its JSON summary."""
    with tempfile.TemporaryDirectory() as tmp:
        r = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "run", str(config),
                            "--domain-id", str(domain), "--quiet", "--json", "-", *extra],
                           cwd=tmp, env=env_for(domain), capture_output=True, text=True,
                           timeout=900)
    try:
        summary = json.loads(r.stdout[r.stdout.index("{"):])
    except ValueError:
        raise SystemExit(f"run failed ({r.returncode}):\n{r.stderr}") from None
    if r.returncode != 0:
        print(f"  (exit {r.returncode}: {summary.get('failure')})", file=sys.stderr)
    return summary


def realtime_run(config: Path, ts: float, samples: int, domain: int) -> dict:
    """Realtime at ``ts`` for ``samples`` samples, recorder on: misses and jitter."""
    cfg = Path(tempfile.mkstemp(suffix=".yaml", prefix=f"rt{ts * 1e3:g}ms-")[1])
    text = config.read_text()
    cfg.write_text(text.replace("sample_time: 0.001", f"sample_time: {ts}"))
    try:
        s = graph_run(cfg, domain, "--duration", repr(samples * ts), "--mode", "realtime",
                      "--force")
    finally:
        cfg.unlink()
    n = max(1, s["samples"])
    j = s["jitter"] or {}
    print(f"graph realtime Ts={ts * 1e3:g}ms {s['deadline_misses']:7d} misses of {n} "
          f"({100.0 * s['deadline_misses'] / n:.2f}%), jitter p99 {j.get('p99_ms', 0):.2f} "
          f"max {j.get('max_ms', 0):.2f} ms; resyncs "
          f"{sum(r['count'] for r in (s.get('resyncs') or {}).values())}, "
          f"lost {s['data_lost']}")
    return s


def main() -> None:
    from neuro_mrac.core.config import load_config
    from neuro_mrac.core.loop import run_loop

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "config/paper/example1.yaml"))
    ap.add_argument("--duration", type=float)
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--json", help="write the numbers to this file")
    args = ap.parse_args()
    config = Path(args.config)
    over = {"duration": args.duration} if args.duration else {}
    cfg = load_config(config, over)
    dur = ["--duration", str(args.duration)] if args.duration else []
    res: dict = {"config": str(config), "samples": cfg.samples}

    traj = run_loop(cfg, record_weights=False)
    res["in_process_samples_per_s"] = traj.samples / traj.wall_s
    print(f"in-process loop        {res['in_process_samples_per_s']:9.0f} samples/s "
          f"({traj.samples} samples)")

    pp = ring(2, 3000, BENCH_DOMAINS[0])
    res["pingpong_round_trip_ms"] = pp["lap_ms"]
    print(f"floor: ping-pong       {pp['lap_ms']:9.3f} ms round trip (2 processes)")
    ch = ring(3, 5000, BENCH_DOMAINS[1])
    res["bare_chain3_samples_per_s"] = ch["laps_per_s"]
    print(f"floor: bare 3-chain    {ch['laps_per_s']:9.0f} samples/s")

    res["load_average_at_start"] = os.getloadavg()
    for label, extra in (("lockstep", []), ("pipelined", ["--pipelined"])):
        s = graph_run(config, BENCH_DOMAINS[2], *dur, *extra)
        res[f"{label}_samples_per_s"] = s["samples_per_s"]
        res[f"{label}_ok"] = s["ok"]
        if label == "lockstep":
            cpu = s.get("cpu_s") or {}
            res["cpu_ms_per_sample"] = 1e3 * sum(v for v in cpu.values() if v) / max(
                1, s["samples"])
            res["cpu_ms_per_sample_by_process"] = {
                n: round(1e3 * v / max(1, s["samples"]), 3) for n, v in cpu.items() if v}
        print(f"graph {label:10s}       {s['samples_per_s']:9.0f} samples/s with recorder "
              f"({s['samples']} samples, ok={s['ok']}, dropped={s['dropped_messages']}, "
              f"lost={s['data_lost']})")

    if not args.skip_realtime:
        rt_cfg = Path(tempfile.mkstemp(suffix=".yaml", prefix="rt4ms-")[1])
        text = config.read_text()
        rt_cfg.write_text(text.replace("sample_time: 0.001", "sample_time: 0.004"))
        try:
            s = graph_run(rt_cfg, BENCH_DOMAINS[3], *dur, "--mode", "realtime", "--force")
        finally:
            rt_cfg.unlink()
        n = max(1, s["samples"])
        res.update(realtime_samples=s["samples"], realtime_misses=s["deadline_misses"],
                   realtime_miss_pct=100.0 * s["deadline_misses"] / n,
                   realtime_jitter=s["jitter"])
        j = s["jitter"] or {}
        print(f"graph realtime Ts=4ms  {s['deadline_misses']:9d} misses of {n} "
              f"({100.0 * s['deadline_misses'] / n:.2f}%), jitter p50 "
              f"{j.get('p50_ms', 0):.2f} p99 {j.get('p99_ms', 0):.2f} max "
              f"{j.get('max_ms', 0):.2f} ms")
        tf = timer_floor(0.004, n, 0.0035)
        res["timer_floor"] = tf
        print(f"floor: 4 ms timer      {tf['late']:9d} wake-ups > 3.5 ms late of {tf['samples']} "
              f"({100.0 * tf['late'] / tf['samples']:.2f}%), p99 {tf['p99_ms']:.2f} p99.9 "
              f"{tf['p999_ms']:.2f} max {tf['max_ms']:.2f} ms (a process doing nothing, "
              f"{'SCHED_FIFO' if tf['fifo'] else 'normal scheduling'})")
        for (ts, samples), domain in zip(REALTIME_SET, BENCH_DOMAINS[2:], strict=True):
            s = realtime_run(config, ts, samples, domain)
            res[f"realtime_{ts * 1e3:g}ms_miss_pct"] = (100.0 * s["deadline_misses"]
                                                       / max(1, s["samples"]))
    res["load_average_at_end"] = os.getloadavg()
    print(f"cpu per sample (lockstep) {res['cpu_ms_per_sample']:.3f} ms: "
          + ", ".join(f"{n} {v:.3f}" for n, v in res["cpu_ms_per_sample_by_process"].items()))
    print("targets (measured | target):")
    for key, target, met in TARGETS:
        if key in res:
            print(f"  {key:28s} {res[key]:10.3f} | {target:10s} "
                  f"{'met' if met(res[key]) else 'not met'}")
    print(f"load average (1, 5, 15 min) at start {res['load_average_at_start']}, at end "
          f"{res['load_average_at_end']} on {os.cpu_count()} cores")
    lock, pipe = res["lockstep_samples_per_s"], res["pipelined_samples_per_s"]
    chain = res["bare_chain3_samples_per_s"]
    print(f"ratios: lockstep/in-process {lock / res['in_process_samples_per_s']:.3f}, "
          f"lockstep/bare-chain {lock / chain:.2f}, pipelined/bare-chain {pipe / chain:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "_ring":
        _ring_member(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
    else:
        main()
