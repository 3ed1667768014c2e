"""Samples per second of the in-process loop (core/loop.py) on every example.

Prints, per config, the time per plant sample and its ratio to the 30 us
budget, measured side by side in one run (best of three, weights not recorded,
as `neuro-mrac sim` runs).

    .venv/bin/python bench/core_bench.py [--duration 5]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop

ROOT = Path(__file__).resolve().parent.parent
BUDGET_US = 30.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"{'config':<28} {'us/sample':>10} {'samples/s':>11} {'vs 30 us':>9}")
    for path in sorted((ROOT / "config").glob("example*.yaml")):
        cfg = load_config(path, {"duration": args.duration})
        best = min(run_loop(cfg, record_weights=False).wall_s for _ in range(args.repeat))
        us = 1e6 * best / cfg.samples
        print(f"{path.name:<28} {us:>10.1f} {cfg.samples / best:>11.0f} {us / BUDGET_US:>8.2f}x")


if __name__ == "__main__":
    main()
