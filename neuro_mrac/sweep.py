"""``neuro-mrac sweep``: the in-process loop over several seeds, on all cores.

One row per seed (tracks?, rmse over the last third, max error, identifier
RMSE, the command's total variation) and the median of each column. ``tracks``
is defined once, here, and the tests import it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop
from neuro_mrac.errors import UsageError
from neuro_mrac.simulate import add_run_overrides, overrides_from

# A run tracks when it did not diverge and its last-third RMSE is at most this
# fraction of the desired output's peak-to-peak range.
TRACKING_FRACTION = 0.05

COLUMNS = ("rmse_last_third", "max_abs_error_last_third", "identifier_rmse_last_third",
           "u_total_variation_per_s_last_third")
HEADERS = ("rmse_last3", "max_err_last3", "ident_rmse", "u_tv_per_s")


def tracks(summary: dict[str, Any]) -> bool:
    """Not diverged, and rmse_last_third <= TRACKING_FRACTION * yd's peak-to-peak."""
    rmse = summary.get("rmse_last_third", float("nan"))
    return (not summary.get("diverged", True) and math.isfinite(rmse)
            and rmse <= TRACKING_FRACTION * float(summary["yd_peak_to_peak"]))


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"`` or ``"0,2,5-7"`` as a sorted list of distinct seeds.

    Raises
    ------
    UsageError
        Anything else, an empty or reversed range, or a negative seed.
    """
    seeds: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        lo_s, dash, hi_s = part.partition("-")
        try:
            lo = int(lo_s)
            hi = int(hi_s) if dash else lo
        except ValueError:
            raise UsageError(f"--seeds: {text!r} is not a seed list like 0-9 or 0,2,5-7"
                             ) from None
        if lo < 0 or hi < lo:
            raise UsageError(f"--seeds: bad range {part!r} (need 0 <= first <= last)")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def run_seed(job: tuple[str, int, float | None, dict[str, Any]]) -> dict[str, Any]:
    """Run one seed of one config in this process; its summary with ``seed`` and ``tracks``."""
    path, seed, duration, extra = job
    overrides: dict[str, Any] = {**extra, "seed": seed}
    if duration is not None:
        overrides["duration"] = duration
    summary = run_loop(load_config(path, overrides), record_weights=False).summary()
    return {"seed": seed, "tracks": tracks(summary), **summary}


def sweep(path: str | Path, seeds: list[int], duration: float | None = None,
          jobs: int | None = None, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every seed of ``path``: ``{"runs": [...], "median": {...}}``, runs in seed order."""
    overrides = dict(overrides or {})
    load_config(path, overrides)   # a bad config fails here, once, not in every worker
    work = [(str(path), s, duration, overrides) for s in seeds]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(work)))
    if jobs == 1:
        runs = [run_seed(w) for w in work]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            runs = list(pool.map(run_seed, work))
    return {"config": str(path), "runs": runs, "median": median_of(runs)}


def median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Median of each metric column over the runs, and how many tracked."""
    out: dict[str, Any] = {"tracks": sum(bool(r["tracks"]) for r in runs),
                           "seeds": len(runs)}
    for key in COLUMNS:
        vals = [float(r[key]) for r in runs if r[key] is not None]
        out[key] = statistics.median(vals) if vals else float("nan")
    return out


def format_table(result: dict[str, Any]) -> str:
    """One row per seed and a median row."""
    lines = [f"{'seed':>6} {'tracks':>7} " + " ".join(f"{h:>14}" for h in HEADERS)]
    for r in result["runs"]:
        mark = "yes" if r["tracks"] else ("DIVERGED" if r["diverged"] else "no")
        lines.append(f"{r['seed']:>6} {mark:>7} "
                     + " ".join(f"{float(r[k]):>14.5g}" for k in COLUMNS))
    m = result["median"]
    lines.append(f"{'median':>6} {str(m['tracks']) + '/' + str(m['seeds']):>7} "
                 + " ".join(f"{float(m[k]):>14.5g}" for k in COLUMNS))
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sweep``."""
    parser.add_argument("config", help="experiment params file (e.g. config/example1.yaml)")
    parser.add_argument("--seeds", default="0-9", help="seeds: 0-9, 3 or 0,2,5-7 "
                        "(default 0-9)")
    add_run_overrides(parser, seed=False)
    parser.add_argument("--json", metavar="FILE", help="write every run and the median as "
                        "JSON")
    parser.add_argument("--jobs", type=int, help="worker processes (default: every core)")


def main(args: argparse.Namespace) -> int:
    """Run ``sweep``; exit 1 unless every seed tracks."""
    seeds = parse_seeds(args.seeds)
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0, got {args.duration}")
    overrides = overrides_from(args)
    overrides.pop("seed", None)     # --seeds names them
    result = sweep(args.config, seeds, args.duration, args.jobs, overrides)
    print(f"neuro-mrac sweep {args.config} (seeds {args.seeds}; tracks = not diverged and "
          f"rmse_last_third <= {TRACKING_FRACTION:g} x yd peak-to-peak)")
    print(format_table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    if result["median"]["tracks"] < len(seeds):
        print(f"neuro-mrac sweep: {len(seeds) - result['median']['tracks']} of {len(seeds)} "
              "seeds did not track", file=sys.stderr)
        return 1
    return 0
