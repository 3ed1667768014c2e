"""Realtime deadline misses and jitter at Ts = 4, 2 and 1.5 ms, beside a baseline commit.

    .venv/bin/python bench/realtime_bench.py [--baseline 8d17618] [--runs 3] [--duration 10]
                                             [--ts 0.004,0.002,0.0015] [--verdict] [--json F]

Example 1 (``config/example1.yaml``, recorder on) in realtime mode at each sample time,
``--runs`` times, the tree under test and the baseline commit one after the other
(``bench/baseline.py`` builds and caches the baseline's install), so both see the same
machine at nearly the same moment. Per run: deadline misses of the samples, how many
fell in the first 0.5 s (the start-up) and where the first ones fell (sample k), the
plant's publishing jitter (p50/p99/max), resynchronisations, CPU per sample (all
processes: the summary's ``cpu_s``), and the load average around it. ``--verdict``
also measures this machine's sustainable-Ts verdict for the tree under test (in a
scratch cache: the lockstep rate and the realtime trials) and runs at the smallest
sample time it accepts, so the two can be compared.

The machine may be shared: each table says the load average the runs saw.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

# bench/baseline.py beside this file (also under python -P, which leaves it off sys.path)
sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline import Build, build, current  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = "config/example1.yaml"
START_UP_S = 0.5


def run(b: Build, ts: float, duration: float, env: dict[str, str] | None = None,
        force: bool = True) -> dict[str, Any]:
    """One realtime run of Example 1 at ``ts`` with build ``b``: its figures."""
    helps = subprocess.run([str(b.cli), "run", "--help"], capture_output=True,
                           text=True).stdout
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-rtbench-") as tmp:
        out = Path(tmp) / "summary.json"
        cmd = [str(b.cli), "run", str(b.root / CONFIG), "--mode", "realtime",
               "-p", f"sample_time:={ts!r}", "--duration", repr(duration),
               "--json", str(out), "--quiet"]
        if "--bag-dir" in helps:
            cmd += ["--bag-dir", tmp]
        if force and "--force" in helps:   # older commits have no sustainable-Ts check
            cmd.append("--force")
        e = dict(env or os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        e.pop("ROS_DOMAIN_ID", None)       # each run takes a free domain of its own
        p = subprocess.run(cmd, cwd=tmp, env=e, capture_output=True, text=True,
                           timeout=duration + 300)
        try:
            s = json.loads(out.read_text())
        except (OSError, ValueError):
            return {"build": b.label, "ts": ts, "exit": p.returncode,
                    "error": (p.stderr.strip().splitlines() or ["no summary"])[-1]}
    samples = int(s.get("samples") or 0)
    plant = (s.get("node_stats") or {}).get("plant_sim") or {}
    where = list(plant.get("missed_samples") or [])
    cpu = sum(v for v in (s.get("cpu_s") or {}).values() if v)
    return {"build": b.label, "ts": ts, "exit": p.returncode, "samples": samples,
            "misses": int(s.get("deadline_misses") or 0),
            "start_up_misses": sum(1 for k in where if k * ts < START_UP_S),
            "first_misses": where[:12], "jitter": s.get("jitter") or {},
            "resyncs": {n: r.get("count") for n, r in (s.get("resyncs") or {}).items()},
            "cpu_ms_per_sample": 1e3 * cpu / samples if samples else None,
            "load": (load0, os.getloadavg()[0])}


def verdict(b: Build, duration: float) -> dict[str, Any]:
    """This machine's sustainable-Ts verdict for ``b`` (a scratch cache), and a run at it."""
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-rtbench-cache-") as cache:
        env = dict(os.environ, XDG_CACHE_HOME=cache)
        # the config's own 1 ms: measured first, then refused or run (0.1 s)
        probe = run(b, 0.001, 0.1, env, force=False)
        path = Path(cache) / "neuro_mrac" / "sustainable.json"
        try:
            entry = next(iter(json.loads(path.read_text()).values()))
        except (OSError, ValueError, StopIteration):
            return {"error": probe.get("error", "no verdict cached")}
    ts_min = entry.get("realtime_ts_min")
    out = {"lockstep_samples_per_s": entry.get("lockstep_samples_per_s"),
           "trials": entry.get("trials"), "realtime_ts_min": ts_min}
    if ts_min:
        # the smallest sample time the refusal suggests (rounded up to 0.1 ms)
        ts = -(-ts_min // 1e-4) * 1e-4
        out["runs_at_verdict"] = [run(b, ts, duration, env) for _ in range(3)]
    return out


def fmt(r: dict[str, Any]) -> str:
    if "error" in r:
        return f"  {r['build']:>9}  error: {r['error']}"
    j = r["jitter"]
    return (f"  {r['build']:>9}  {r['misses']:5d} of {r['samples']:5d} "
            f"({100 * r['misses'] / max(1, r['samples']):5.2f} %), "
            f"{r['start_up_misses']:3d} in the first {START_UP_S:g} s;  jitter p50 "
            f"{j.get('p50_ms', 0):.2f} / p99 {j.get('p99_ms', 0):.2f} / max "
            f"{j.get('max_ms', 0):6.2f} ms;  CPU {r['cpu_ms_per_sample'] or 0:.2f} ms/sample;"
            f"  resyncs {sum(v or 0 for v in r['resyncs'].values())};  first at k "
            f"{r['first_misses'][:6]};  load {r['load'][0]:.1f}-{r['load'][1]:.1f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="8d17618", help="commit to compare with")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per run")
    parser.add_argument("--ts", default="0.004,0.002,0.0015", help="sample times (s)")
    parser.add_argument("--verdict", action="store_true",
                        help="also measure the sustainable-Ts verdict and run at it")
    parser.add_argument("--json", metavar="FILE", help="write every run's figures here")
    args = parser.parse_args()
    builds = [build(args.baseline, quiet=False), current()]
    rows: list[dict[str, Any]] = []
    for ts in (float(t) for t in args.ts.split(",")):
        print(f"Ts = {ts * 1e3:g} ms, {args.duration:g} s runs "
              f"({round(args.duration / ts)} samples), recorder on", flush=True)
        for _ in range(args.runs):
            for b in builds:
                rows.append(run(b, ts, args.duration))
                print(fmt(rows[-1]), flush=True)
    result: dict[str, Any] = {"runs": rows, "baseline": builds[0].commit,
                              "head": builds[1].commit}
    if args.verdict:
        v = verdict(builds[1], args.duration)
        result["verdict"] = v
        if "error" in v:
            print(f"verdict: {v['error']}")
        else:
            print(f"verdict ({builds[1].label}): lockstep {v['lockstep_samples_per_s']:.0f} "
                  "samples/s; trials " + ", ".join(
                      f"{t['ts'] * 1e3:.2f} ms {t['deadline_misses']} of {t['samples']}"
                      for t in v["trials"])
                  + (f"; realtime needs Ts >= {v['realtime_ts_min'] * 1e3:.2f} ms"
                     if v["realtime_ts_min"] else "; no trial passed"), flush=True)
            for r in v.get("runs_at_verdict", []):
                print(fmt(r), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
