"""CPU per sample of a lockstep graph run, the tree under test beside a fixed baseline commit.

    .venv/bin/python bench/cpu_per_sample.py [--baseline COMMIT] [--duration S] [--repeat N]

Runs ``neuro-mrac run CONFIG --mode lockstep`` (Example 1 unless --config) for each build
in turn, ``--repeat`` times, alternating (baseline, current, baseline, ...) so that load
changes on a shared host hit both alike. For each build it prints, per process, the
median over the repeats of the CPU seconds it used during the run (the summary's
``cpu_s``: from graph/start to the plant's done) divided by the samples, in
microseconds, the median total, and the ratio current / baseline. Process CPU time is
what a busy host distorts least; the samples/s beside it and the load average are printed
too. The baseline is built once and cached (``bench/baseline.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))   # run with -P or PYTHONSAFEPATH: not on the path

from baseline import build, current  # noqa: E402


def run_once(b, config: str, duration: float, out: Path) -> dict:
    """One lockstep run of build ``b``; its summary."""
    cmd = [str(b.cli), "run", str(b.root / config), "--mode", "lockstep", "--duration",
           str(duration), "--quiet", "--json", str(out)]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run(cmd, cwd=out.parent, env=env, capture_output=True, text=True,
                       timeout=600)
    if not out.exists():
        raise SystemExit(f"{b.label}: no summary (exit {r.returncode}):\n{r.stderr[-2000:]}")
    return json.loads(out.read_text())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", default="main", help="commit to compare with (default main)")
    p.add_argument("--config", default="config/example1.yaml")
    p.add_argument("--duration", type=float, default=4.0, help="seconds of the experiment")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    builds = [build(args.baseline, quiet=False), current()]
    per: dict[str, list[dict[str, float]]] = {b.label: [] for b in builds}
    rates: dict[str, list[float]] = {b.label: [] for b in builds}
    load = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-cpu-") as tmp:
        for i in range(args.repeat):
            for b in builds:
                s = run_once(b, args.config, args.duration, Path(tmp) / f"{b.label}-{i}.json")
                n = max(1, int(s["samples"]))
                per[b.label].append({k: 1e6 * v / n for k, v in (s["cpu_s"] or {}).items()
                                     if v is not None})
                rates[b.label].append(float(s["samples_per_s"]))
                print(f"{b.label} run {i + 1}: {sum(per[b.label][-1].values()):.0f} us/sample, "
                      f"{rates[b.label][-1]:.0f} samples/s", file=sys.stderr, flush=True)
    load = tuple(max(a, b) for a, b in zip(load, os.getloadavg(), strict=True))
    names = sorted({k for runs in per.values() for r in runs for k in r})
    print(f"CPU per sample, us (median of {args.repeat} runs of {args.config}, "
          f"{args.duration:g} s, lockstep); load average up to "
          f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}")
    print(f"{'process':<18}" + "".join(f"{b.label[:14]:>16}" for b in builds))
    totals = {}
    for name in names + ["total"]:
        row = []
        for b in builds:
            runs = per[b.label]
            vals = [sum(r.values()) if name == "total" else r.get(name, 0.0) for r in runs]
            row.append(statistics.median(vals))
        if name == "total":
            totals = dict(zip([b.label for b in builds], row, strict=True))
        print(f"{name:<18}" + "".join(f"{v:16.0f}" for v in row))
    print(f"{'samples/s':<18}" + "".join(f"{statistics.median(rates[b.label]):16.0f}"
                                         for b in builds))
    base, cur = totals[builds[0].label], totals[builds[1].label]
    print(f"current / baseline total: {cur / base:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
