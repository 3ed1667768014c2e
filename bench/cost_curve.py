"""How the cost of one sample grows with the work: network size, plant size, horizon.

Three sweeps, each measured side by side in one run:

- **hidden** = 5, 20, 50, 100 units in both networks (NNI and NNC), Example 1 (n = r = 1);
- **n = r** = 1, 2, 4 on the synthetic ``decoupled`` plant (n first-order channels,
  each its own output and input; the default 5 and 8 hidden units);
- **horizon** h = 1, 10, 30, 100 on the oscillator sampled at 10 ms
  (``config/suite/evidence/oscillator_10ms.yaml``; in process only: the sensitivity
  node carries J(k) alone).

For each point: process CPU microseconds per sample of the in-process loop
(``core/loop.py``, best of ``--repeat``, as ``neuro-mrac sim`` runs it; the loop's
set-up included), on the compiled kernel and on the numpy
reference (a child process with ``NEURO_MRAC_KERNEL=numpy``), and, unless
``--no-graph``, the CPU the
node graph spends per sample in lockstep (every process's user + system time between
start and done, from the run summary's ``cpu_s``, over the samples it produced) with
the graph's samples/s. Each row also prints its ratio to the row at the smallest size.
It runs the installed package (``neuro-mrac run`` starts the installed nodes).

    .venv/bin/python bench/cost_curve.py [--duration 2] [--graph-duration 3] [--no-graph]
                                         [--plot doc/figures/cost_curve.png]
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
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent

from neuro_mrac.core import mlp  # noqa: E402
from neuro_mrac.core.config import load_config  # noqa: E402
from neuro_mrac.core.loop import run_loop  # noqa: E402

HIDDEN = (5, 20, 50, 100)
SIZES = (1, 2, 4)
HORIZONS = (1, 10, 30, 100)
OSCILLATOR_10MS = ROOT / "config" / "suite" / "evidence" / "oscillator_10ms.yaml"


def decoupled_config(n: int, folder: Path) -> Path:
    """A params file of the ``decoupled`` plant with n channels (steps on every output)."""
    eye = [1.0 if i == j else 0.0 for i in range(n) for j in range(n)]
    raw = {
        "/**": {"ros__parameters": {"sample_time": 0.05, "duration": 30.0, "u_min": -10.0,
                                    "u_max": 10.0}},
        "plant_sim": {"ros__parameters": {"model": "decoupled", "channels": n}},
        "reference_model": {"ros__parameters": {
            "signal": "steps", "levels": [float(v) for k in range(4)
                                          for v in ([1.0, -1.0][k % 2],) * n],
            "step_period": 5.0, "model": "difference", "a": [0.9], "b": [0.1]}},
        "augmented_output": {"ros__parameters": {"A": [0.1 * v for v in eye],
                                                 "B": [0.0] * (n * n)}},
    }
    path = folder / f"decoupled_{n}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def in_process_us(path: Path, overrides: dict[str, Any], repeat: int) -> float:
    """Best-of-``repeat`` process CPU microseconds per sample of the in-process loop.

    CPU time, not the wall clock: on a host other jobs share, the wall clock of a run
    measures the others as much as the run.
    """
    cfg = load_config(path, overrides)
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        run_loop(cfg, record_weights=False)
        best = min(best, time.process_time() - t)
    return 1e6 * best / cfg.samples


def graph_cost(path: Path, params: dict[str, Any], duration: float,
               domain: int) -> tuple[float, float]:
    """(CPU ms per sample over every process, samples/s) of a lockstep graph run."""
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-cost-") as tmp:
        out = Path(tmp) / "summary.json"
        cmd = [sys.executable, "-m", "neuro_mrac.cli", "run", str(path), "--mode",
               "lockstep", "--duration", str(duration), "--no-bag", "--quiet",
               "--domain-id", str(domain), "--json", str(out)]
        for k, v in params.items():
            cmd += ["-p", f"{k}:={v}"]
        subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=600,
                       check=False)
        try:
            s = json.loads(out.read_text())
        except (OSError, ValueError):
            return float("nan"), float("nan")
    cpu = sum(v for v in (s.get("cpu_s") or {}).values() if v is not None)
    samples = max(1, int(s.get("samples", 0)))
    return 1e3 * cpu / samples, float(s.get("samples_per_s", 0.0))


def in_process_all(duration: float, repeat: int) -> dict[str, float]:
    """Microseconds per sample of every point of both sweeps, on this process's kernel."""
    out = {}
    example1 = ROOT / "config" / "example1.yaml"
    for h in HIDDEN:
        out[f"hidden {h}"] = in_process_us(example1, {"duration": duration, "hidden": h},
                                           repeat)
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-cost-") as tmp:
        for n in SIZES:
            out[f"n = r = {n}"] = in_process_us(decoupled_config(n, Path(tmp)),
                                                {"duration": 20 * duration}, repeat)
    for h in HORIZONS:
        # 10 ms samples, most of them past the warm-up (the rollout runs once J is trusted)
        out[f"h {h}"] = in_process_us(OSCILLATOR_10MS, {"duration": 10 * duration,
                                                        "horizon": h}, repeat)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0,
                        help="in-process run length (s of plant time)")
    parser.add_argument("--graph-duration", type=float, default=3.0,
                        help="graph run length (s of plant time; Example 1 runs at 1 ms)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-graph", action="store_true", help="in-process figures only")
    parser.add_argument("--json", action="store_true",
                        help="print this process's in-process figures as JSON only")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get(
        "ROS_DOMAIN_ID", "0") or 0))
    parser.add_argument("--plot", metavar="FILE", help="also draw both sweeps into FILE")
    args = parser.parse_args()
    if args.json:
        print(json.dumps({"kernel": mlp.KERNEL,
                          "us": in_process_all(args.duration, args.repeat)}))
        return
    fast = in_process_all(args.duration, args.repeat)
    ref = json.loads(subprocess.run(
        [sys.executable, __file__, "--json", "--duration", str(args.duration),
         "--repeat", str(args.repeat)], env=dict(os.environ, NEURO_MRAC_KERNEL="numpy"),
        check=True, capture_output=True, text=True).stdout)
    assert ref["kernel"] == "numpy"
    graph = not args.no_graph
    print(f"in-process: {args.duration:g} s of plant time, kernel {mlp.KERNEL} and numpy"
          + (f"; graph: {args.graph_duration:g} s, lockstep, no bag, every process's CPU"
             if graph else ""))
    head = (f"{'':<12} {'us/sample':>10} {'ratio':>6} {'numpy us':>9} {'ratio':>6}"
            + (f" {'graph CPU ms':>12} {'ratio':>6} {'samples/s':>10}" if graph else ""))
    example1 = ROOT / "config" / "example1.yaml"
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-cost-") as tmp:
        sweeps = (
            ("network size, Example 1 (n = r = 1): hidden units in NNI and NNC",
             [(f"hidden {h}", example1, {"hidden": h}, args.graph_duration)
              for h in HIDDEN]),
            ("plant size, decoupled plant (n = r, Ts = 0.05 s; hidden 5 and 8)",
             [(f"n = r = {n}", decoupled_config(n, Path(tmp)), {}, 20 * args.graph_duration)
              for n in SIZES]),
            ("horizon, oscillator at Ts = 0.01 s (n = r = 1): in process only",
             [(f"h {h}", OSCILLATOR_10MS, {"horizon": h}, None) for h in HORIZONS]))
        measured = []
        for title, points in sweeps:
            print(f"\n{title}\n{head}")
            rows = []
            measured.append((title, rows))
            first = None
            for label, path, params, gdur in points:
                g = (graph_cost(path, params, gdur, args.domain_id)
                     if graph and gdur is not None else None)
                now = (fast[label], ref["us"][label], g)
                rows.append((label, now))
                first = first or now
                text = (f"{label:<12} {now[0]:>10.1f} {now[0] / first[0]:>5.2f}x"
                        f" {now[1]:>9.1f} {now[1] / first[1]:>5.2f}x")
                if g is not None and first[2] is not None:
                    text += f" {g[0]:>12.3f} {g[0] / first[2][0]:>5.2f}x {g[1]:>10.0f}"
                print(text, flush=True)
    if args.plot:
        plot(measured, args.plot)


def plot(measured: list[tuple[str, list[tuple[str, tuple]]]], path: str) -> None:
    """One panel per sweep: in-process us/sample (both kernels), graph CPU ms/sample."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(measured), figsize=(10, 4), constrained_layout=True)
    for ax, (title, rows) in zip(axes, measured, strict=True):
        x = [float(label.split()[-1]) for label, _ in rows]
        ax.plot(x, [v[0] for _, v in rows], "o-", label="in-process, C kernel (us)")
        ax.plot(x, [v[1] for _, v in rows], "s-", label="in-process, numpy (us)")
        if rows[0][1][2] is not None:
            ax.plot(x, [1e3 * v[2][0] for _, v in rows], "^-",
                    label="graph, CPU of every process (us)")
        ax.set_yscale("log")
        ax.set_xticks(x)
        ax.set_xlabel({"network": "hidden units", "plant": "n = r"}.get(title.split()[0],
                                                                        "horizon h"))
        ax.set_ylabel("per sample")
        ax.set_title(title.split(":")[0], fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
