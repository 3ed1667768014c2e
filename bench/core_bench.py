"""Samples per second of the in-process loop (core/loop.py) on every example.

Prints, per config, the time per plant sample on the compiled MLP kernel and on
the numpy reference of the same equations (a child process run with
``NEURO_MRAC_KERNEL=numpy``), their ratio, and the kernel's ratio to the 30 us
budget, measured side by side in one run (best of three, weights not recorded,
as `neuro-mrac sim` runs). It runs the source tree it sits in.

    .venv/bin/python bench/core_bench.py [--duration 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

from neuro_mrac.core import mlp  # noqa: E402
from neuro_mrac.core.config import load_config  # noqa: E402
from neuro_mrac.core.loop import run_loop  # noqa: E402

BUDGET_US = 30.0


def measure(duration: float, repeat: int) -> dict[str, float]:
    """Best-of-``repeat`` microseconds per sample of every config, on this process's kernel."""
    out = {}
    for path in sorted((ROOT / "config").glob("example*.yaml")):
        cfg = load_config(path, {"duration": duration})
        best = min(run_loop(cfg, record_weights=False).wall_s for _ in range(repeat))
        out[path.name] = 1e6 * best / cfg.samples
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", action="store_true",
                        help="print this process's measurements as JSON only")
    args = parser.parse_args()
    if args.json:
        print(json.dumps({"kernel": mlp.KERNEL, "us": measure(args.duration, args.repeat)}))
        return
    fast = measure(args.duration, args.repeat)
    env = dict(os.environ, NEURO_MRAC_KERNEL="numpy")
    ref = json.loads(subprocess.run(
        [sys.executable, __file__, "--json", "--duration", str(args.duration),
         "--repeat", str(args.repeat)], env=env, check=True, capture_output=True,
        text=True).stdout)
    assert ref["kernel"] == "numpy"
    print(f"kernel: {mlp.KERNEL} (reference: numpy)")
    print(f"{'config':<22} {'us/sample':>10} {'samples/s':>10} {'numpy us':>9} "
          f"{'speed-up':>9} {'vs 30 us':>9}")
    for name, us in fast.items():
        ref_us = ref["us"][name]
        print(f"{name:<22} {us:>10.1f} {1e6 / us:>10.0f} {ref_us:>9.1f} "
              f"{ref_us / us:>8.2f}x {us / BUDGET_US:>8.2f}x")


if __name__ == "__main__":
    main()
