"""CPU per sample of the in-process loop (core/loop.py), the tree against a fixed commit.

Side by side in one run: each round runs every config once in a fresh process of the
baseline commit (``bench/baseline.py`` builds and caches its install) and once in one of
the tree under test, alternately, and keeps each one's best (lowest) process CPU seconds
per sample over the rounds: on a host that other jobs share, the wall clock and single
runs mislead, the least CPU a run needed does not. Each build runs its own
``config/<name>`` (what ``neuro-mrac sim config/<name>`` runs in its checkout), weights
not recorded, as ``sim`` runs. With ``--numpy`` the tree also runs with
``NEURO_MRAC_KERNEL=numpy`` (the numpy reference of the same equations).

    .venv/bin/python bench/core_bench.py [--baseline 8d17618] [--rounds 5] [--numpy]
                                         [--duration S] [CONFIG ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline import Build, build, current  # noqa: E402

CONFIGS = ("example1.yaml", "example2.yaml", "example3.yaml", "example4.yaml",
           "example5.yaml")

# Run in the build's interpreter (its own package): CPU seconds per sample of each config.
CHILD = """
import json, sys, time
from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop
root, duration, names = sys.argv[1], float(sys.argv[2]), sys.argv[3:]
out = {}
for name in names:
    over = {"duration": duration} if duration > 0 else {}
    cfg = load_config(f"{root}/config/{name}", over)
    t = time.process_time()
    run_loop(cfg, record_weights=False)
    out[name] = (time.process_time() - t) / cfg.samples
print(json.dumps(out))
"""


def measure(b: Build, names: list[str], duration: float, env: dict[str, str]) -> dict:
    """One run of every config in a fresh process of build ``b``: CPU s per sample."""
    r = subprocess.run([str(b.python), "-P", "-c", CHILD, str(b.root), str(duration), *names],
                       capture_output=True, text=True, env=env, check=False, cwd=b.root)
    if r.returncode:
        raise SystemExit(f"{b.label}: {r.stderr.strip().splitlines()[-1:]}")
    return json.loads(r.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="*", default=list(CONFIGS), metavar="CONFIG",
                        help="config file names under each build's config/ (default: "
                             "example1-5)")
    parser.add_argument("--baseline", default="8d17618", help="the commit to compare with")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--duration", type=float, default=0.0,
                        help="seconds of plant time per run (default: each config's own)")
    parser.add_argument("--numpy", action="store_true",
                        help="also the tree on the numpy reference (NEURO_MRAC_KERNEL=numpy)")
    args = parser.parse_args()
    base, tree = build(args.baseline, quiet=False), current()
    env = {k: v for k, v in os.environ.items() if k != "NEURO_MRAC_KERNEL"}
    runs = [(base.label, base, env), (tree.label, tree, env)]
    if args.numpy:
        runs.append((f"{tree.label} numpy", tree, dict(env, NEURO_MRAC_KERNEL="numpy")))
    best: dict[str, dict[str, float]] = {label: {} for label, _, _ in runs}
    for _ in range(args.rounds):
        for label, b, e in runs:
            for name, cpu in measure(b, args.configs, args.duration, e).items():
                best[label][name] = min(cpu, best[label].get(name, float("inf")))
    load = os.getloadavg()
    print(f"CPU us per sample, best of {args.rounds} rounds run alternately; load average "
          f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f} on {os.cpu_count()} cores")
    print(f"baseline {base.label} ({base.commit[:12]}), tree {tree.label} "
          f"({tree.commit[:12]})")
    head = f"{'config':<18}" + "".join(f" {label:>16}" for label, _, _ in runs)
    print(head + f" {'tree/base':>10}")
    for name in args.configs:
        cells = [1e6 * best[label][name] for label, _, _ in runs]
        print(f"{name:<18}" + "".join(f" {v:>16.2f}" for v in cells)
              + f" {cells[1] / cells[0]:>9.2f}x")


if __name__ == "__main__":
    main()
