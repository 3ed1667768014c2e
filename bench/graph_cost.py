"""What one sample of the node graph costs, a fixed baseline commit and this tree side by side.

    .venv/bin/python bench/graph_cost.py [--baseline 4271e20] [--runs 3] [--duration 10]
                                         [--variants base,default,composed] [--realtime]

Each variant is a lockstep run of Example 1 (``config/example1.yaml``, recorder on,
``--duration`` s), run ``--runs`` times, the variants alternating run by run so a change
of load hits them alike. ``base`` is the baseline commit's graph (``bench/baseline.py``
builds and caches its install), ``default`` this tree's one process per node,
``composed`` this tree with ``--compose`` (the loop nodes and the recorder in one
process). For every run it prints

* CPU per sample: every process's user + system time between the start and the end of
  the run (the summary's ``cpu_s``) over the samples produced, in all and per process;
  for a composed process also per hosted node (the CPU of that node's own work on the
  container's thread, the summary's ``cpu_s_by_node``; ``(container)`` is the rest:
  waits, timers, the middleware's own threads);
* lockstep samples/s (the plant's own figure);

then, per variant, the median and range over the runs, and the ratios of the medians to
the baseline's. ``--realtime`` adds realtime runs of ``this tree`` at Ts = 1.5 ms and 1 ms,
10 000 samples each, recorder on, without ``--force`` (a sample time the calibration
refuses is reported as refused): misses, jitter, resynchronisations. The load average
is printed at the start and the end: the machine may be shared, and a figure taken
while other work ran says so.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline import Build, build, current  # noqa: E402

BENCH_DOMAINS = (190, 191, 192, 193)
REALTIME_SET = ((0.0015, 10_000), (0.001, 10_000))   # (Ts, samples)
VARIANTS = {            # name: (build, extra arguments of `neuro-mrac run`)
    "base": ("baseline", ()),
    "default": ("current", ()),
    "composed": ("current", ("--compose",)),
}


EXTRA_ENV: dict[str, dict[str, str]] = {}   # variant -> environment (--variant NAME:VAR=V,...)


def env_for(domain: int, variant: str = "") -> dict[str, str]:
    env = dict(os.environ)
    env.update(EXTRA_ENV.get(variant, {}))
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", PYTHONSAFEPATH="1")
    env.pop("PYTHONPATH", None)
    return env


def run_graph(b: Build, config: Path, domain: int, extra: list[str], variant: str = ""
              ) -> tuple[int, dict, str]:
    """``neuro-mrac run`` of build ``b`` once: (exit code, JSON summary, stderr)."""
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-graph-cost-") as tmp:
        cmd = [str(b.python), "-m", "neuro_mrac.cli", "run", str(config), "--quiet",
               "--domain-id", str(domain), "--json", "-", "--bag-dir", tmp, *extra]
        r = subprocess.run(cmd, cwd=tmp, env=env_for(domain, variant), capture_output=True,
                           text=True, timeout=900)
    try:
        summary = json.loads(r.stdout[r.stdout.index("{"):])
    except ValueError:
        summary = {}
    return r.returncode, summary, r.stderr


def cost(summary: dict) -> dict[str, Any]:
    """CPU ms per sample (all, per process, per composed node) and samples/s of one run."""
    n = max(1, int(summary.get("samples") or 0))
    cpu = {k: v for k, v in (summary.get("cpu_s") or {}).items() if v is not None}
    by_node = {k: 1e3 * v / n for k, v in (summary.get("cpu_s_by_node") or {}).items()}
    return {"samples": n, "samples_per_s": float(summary.get("samples_per_s") or 0.0),
            "cpu_ms": 1e3 * sum(cpu.values()) / n,
            "per_process": {k: 1e3 * v / n for k, v in sorted(cpu.items())},
            "per_node": by_node, "ok": summary.get("ok"), "reasons": summary.get("reasons"),
            "dropped": summary.get("dropped_messages"), "lost": summary.get("data_lost")}


def line(name: str, c: dict[str, Any]) -> str:
    parts = ", ".join(f"{k} {v:.3f}" for k, v in c["per_process"].items())
    out = (f"  {name:9s} {c['cpu_ms']:6.3f} ms/sample  {c['samples_per_s']:7.0f} samples/s  "
           f"ok={c['ok']}  [{parts}]")
    if not c["ok"]:
        out += f"\n            not ok: {'; '.join(c['reasons'] or [])}"
    if c["per_node"]:
        out += "\n" + " " * 12 + "composed, per node: " + ", ".join(
            f"{k} {v:.3f}" for k, v in sorted(c["per_node"].items()))
    return out


def spread(values: list[float]) -> str:
    return (f"{statistics.median(values):.3f} ({min(values):.3f}-{max(values):.3f})"
            if values else "-")


def realtime(b: Build, config: Path, extra: list[str]) -> list[dict[str, Any]]:
    """Realtime runs at each Ts of REALTIME_SET, recorder on, the calibration consulted.

    A sample time the calibration refuses is reported as refused (its line), then run
    with ``--force`` for its misses.
    """
    out = []
    for (ts, samples), domain in zip(REALTIME_SET, BENCH_DOMAINS, strict=False):
        args = ["--mode", "realtime", "-p", f"sample_time:={ts}", "--duration",
                repr(samples * ts), *extra]
        rc, s, err = run_graph(b, config, domain, args)
        refused = None
        if rc == 2:
            refused = err.strip().splitlines()[-1:]
            print(f"  realtime Ts={ts * 1e3:g} ms {' '.join(extra)}: the calibration "
                  f"refuses it: {refused}; with --force:")
            rc, s, err = run_graph(b, config, domain, [*args, "--force"])
        n = max(1, int(s.get("samples") or 0))
        j = s.get("jitter") or {}
        res = {"ts_ms": ts * 1e3, "refused": refused, "samples": n,
               "misses": s.get("deadline_misses"),
               "miss_pct": 100.0 * (s.get("deadline_misses") or 0) / n, "jitter": j,
               "resyncs": {k: v["count"] for k, v in (s.get("resyncs") or {}).items()},
               "lost": s.get("data_lost"), "ok": s.get("ok"), "exit": rc,
               "load": os.getloadavg()}
        out.append(res)
        print(f"  realtime Ts={ts * 1e3:g} ms {' '.join(extra) or '(default graph)'}: "
              f"{res['misses']} misses of {n} ({res['miss_pct']:.2f} %), jitter p99 "
              f"{j.get('p99_ms', 0):.2f} max {j.get('max_ms', 0):.2f} ms, resyncs "
              f"{res['resyncs'] or 0}, lost {res['lost']}, exit {rc}, load {res['load']}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(current().root / "config" / "example1.yaml"))
    ap.add_argument("--baseline", default="4271e20")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--variants", default="base,default,composed")
    ap.add_argument("--realtime", action="store_true",
                    help="also realtime at 1.5 and 1 ms, 10 000 samples, this tree")
    ap.add_argument("--realtime-variants", default="composed,default")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:VAR=V,...",
                    help="one more variant in the given environment (e.g. "
                         "NEURO_MRAC_SPIN=executor): the baseline if NAME starts with "
                         "'base', else this tree; with --compose if NAME contains "
                         "'composed'; repeatable")
    ap.add_argument("--json", help="write every figure to this file")
    args = ap.parse_args()
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    for spec in args.variant:
        name, _, env = spec.partition(":")
        VARIANTS[name] = ("baseline" if name.startswith("base") else "current",
                          ("--compose",) if "composed" in name else ())
        EXTRA_ENV[name] = dict(kv.split("=", 1) for kv in env.split(",") if "=" in kv)
        names.append(name)
    config = Path(args.config).resolve()
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variant {unknown[0]!r}: one of {', '.join(VARIANTS)}")
    builds = {"current": current()}
    if any(VARIANTS[n][0] == "baseline" for n in names):
        builds["baseline"] = build(args.baseline, quiet=False)
    print(f"baseline {args.baseline} ({builds.get('baseline', builds['current']).commit[:12]}), "
          f"this tree {builds['current'].label} {builds['current'].commit[:12]}; "
          f"{config.name}, lockstep, {args.duration:g} s, recorder on; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()}")
    results: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    for i in range(args.runs):
        print(f"run {i + 1} of {args.runs} (load {os.getloadavg()[0]:.2f})")
        for name in names:
            which, extra = VARIANTS[name]
            rc, s, err = run_graph(builds[which], config, BENCH_DOMAINS[0],
                                   ["--mode", "lockstep", "--duration", str(args.duration),
                                    *extra], name)
            if not s:
                print(f"  {name}: failed (exit {rc}): {err.strip()[-2000:]}")
                continue
            c = cost(s)
            results[name].append(c)
            print(line(name, c), flush=True)
    print("\nmedian (range) over the runs:")
    med: dict[str, tuple[float, float]] = {}
    for name, runs in results.items():
        if not runs:
            continue
        cpu = [c["cpu_ms"] for c in runs]
        rate = [c["samples_per_s"] for c in runs]
        med[name] = (statistics.median(cpu), statistics.median(rate))
        procs = sorted({p for c in runs for p in c["per_process"]})
        nodes = sorted({p for c in runs for p in c["per_node"]})
        print(f"  {name:9s} cpu {spread(cpu)} ms/sample, {spread(rate)} samples/s")
        print("            per process: " + ", ".join(
            f"{p} {statistics.median([c['per_process'].get(p, 0.0) for c in runs]):.3f}"
            for p in procs))
        if nodes:
            print("            composed, per node: " + ", ".join(
                f"{p} {statistics.median([c['per_node'].get(p, 0.0) for c in runs]):.3f}"
                for p in nodes))
    if "base" in med:
        b_cpu, b_rate = med["base"]
        for name, (cpu, rate) in med.items():
            if name != "base":
                print(f"  {name} / base: cpu per sample x{cpu / b_cpu:.3f}, "
                      f"samples/s x{rate / b_rate:.3f}")
    rt: dict[str, Any] = {}
    if args.realtime:
        print("\nrealtime, this tree, recorder on:")
        for name in [v.strip() for v in args.realtime_variants.split(",") if v.strip()]:
            rt[name] = realtime(builds["current"], config, list(VARIANTS[name][1]))
    print(f"\nload average at the end {os.getloadavg()} ({time.strftime('%H:%M:%S')})")
    if args.json:
        Path(args.json).write_text(json.dumps({"lockstep": results, "realtime": rt},
                                              indent=1) + "\n")


if __name__ == "__main__":
    main()
