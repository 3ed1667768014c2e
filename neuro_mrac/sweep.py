"""``neuro-mrac sweep``: the in-process loop over several seeds (and configs), on all cores.

One config: one row per seed (tracks?, smooth?, rmse over the last third, max
error, identifier RMSE, the command's total variation and its bound) and the median
of each column. Several configs: one row per config (seeds that tracked, that were
smooth, that did both; median and worst rmse_last_third; median and largest u total
variation). ``tracks`` is defined once, here, and the tests import it; ``smooth`` is
``core.metrics.command_smoothness``, computed from each run's own command.

Runs go to local worker processes, or with ``scheduler`` to an existing
dask.distributed cluster (the ``cluster`` extra). Each job carries the config's
text, not its path, so a worker on another host needs the package (and any
user plant module) but not the file; a run is deterministic given its config
and seed, so where it ran does not change a number.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import neuro_mrac
from neuro_mrac.core import kernel
from neuro_mrac.core.config import from_dict, load_config
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.metrics import (
    SMOOTH_FACTOR,
    SMOOTH_FLOOR,
    SMOOTH_WINDOW,
    command_smoothness,
)
from neuro_mrac.errors import EXIT_FAILED, EXIT_OK, UsageError
from neuro_mrac.simulate import add_run_overrides, overrides_from

# A run tracks when it did not diverge and its last-third RMSE is at most this
# fraction of the desired output's peak-to-peak range.
TRACKING_FRACTION = 0.05

COLUMNS = ("rmse_last_third", "max_abs_error_last_third", "identifier_rmse_last_third",
           "u_total_variation_per_s_last_third", "u_tv_bound_per_s_last_third")
HEADERS = ("rmse_last3", "max_err_last3", "ident_rmse", "u_tv_per_s", "u_tv_bound")
# Seconds to wait for a dask scheduler to answer before --scheduler is reported unreachable.
CONNECT_TIMEOUT_S = 10


def tracks(summary: dict[str, Any]) -> bool:
    """Not diverged, and rmse_last_third <= TRACKING_FRACTION * yd's peak-to-peak.

    A run of n outputs (a summary with ``outputs``): every output's rmse_last_third
    within TRACKING_FRACTION of its own yd peak-to-peak, not diverged, and no input
    chattering (``core.metrics.summarize_vector``).
    """
    if "outputs" in summary:
        return (not summary.get("diverged", True)
                and all(_within(o) for o in summary["outputs"])
                and not any(i["chattering"] for i in summary.get("inputs", ())))
    return _within(summary)


def _within(summary: dict[str, Any]) -> bool:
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


# One run: (config path, the file's text, seed, duration override or None, other overrides).
Job = tuple[str, str, int, float | None, dict[str, Any]]


def run_seed(job: Job) -> dict[str, Any]:
    """Run one seed of one config in this process; its summary with ``seed`` and ``tracks``."""
    path, text, seed, duration, extra = job
    overrides: dict[str, Any] = {**extra, "seed": seed}
    if duration is not None:
        overrides["duration"] = duration
    config = from_dict(yaml.safe_load(text) or {}, Path(path), text, overrides)
    traj = run_loop(config, record_weights=False)
    summary = traj.summary()
    ctrl = config.params("controller")
    smooth = command_smoothness(traj.u, traj.sample_time, ctrl["u_min"], ctrl["u_max"])
    if "inputs" in summary and "inputs" in smooth:
        for mine, its in zip(summary["inputs"], smooth.pop("inputs"), strict=True):
            mine.update(its)
    summary.update(smooth)
    tracked = tracks(summary)
    return {"seed": seed, "tracks": tracked, "tracks_and_smooth": tracked and smooth["smooth"],
            **summary}


def run_jobs(work: list[Job], jobs: int | None = None,
             scheduler: str | None = None) -> list[dict[str, Any]]:
    """Every job's result, in the order given: local processes, or a dask cluster."""
    if scheduler:
        return _run_on_cluster(work, scheduler)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(work)))
    if jobs == 1:
        return [run_seed(w) for w in work]
    # Fresh interpreters, not forks: a fork copies whatever the caller holds (a process that
    # also ran ROS nodes or the middleware's threads), and the child's garbage collector
    # then finalises those copies; a sweep started from such a process ended one worker
    # with SIGSEGV inside a collection. A spawned worker imports only what run_seed needs.
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        return list(pool.map(run_seed, work))


def runtime() -> dict[str, str]:
    """What a run's last bits depend on here: the package's place, its kernel, numpy."""
    return {"neuro_mrac": str(Path(neuro_mrac.__file__).parent), "kernel": kernel.NAME,
            "numpy": np.__version__}


def _check_workers(workers: dict[str, dict[str, str]], here: dict[str, str]) -> None:
    """Refuse a cluster whose workers would not compute this process's numbers bit for bit.

    The compiled kernel and the numpy reference agree to rounding only, so a worker
    without the kernel (or running another copy of the package) gives numbers that
    differ in the last bits from a local run. The package's place may differ between
    hosts; the kernel and numpy's version may not.
    """
    for address, there in sorted(workers.items()):
        for key in ("kernel", "numpy"):
            if there.get(key) != here[key]:
                raise UsageError(
                    f"--scheduler: worker {address} runs {key} {there.get(key)} "
                    f"(neuro_mrac from {there.get('neuro_mrac')}), this process {here[key]}: "
                    "its numbers would differ from a local run; install the same package "
                    "on every worker")


def _run_on_cluster(work: list[Job], scheduler: str) -> list[dict[str, Any]]:
    """Submit every job to the dask.distributed scheduler at ``scheduler``, gather them."""
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask.distributed: pip install "
                         "'neuro_mrac[cluster]'") from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
    with client:
        _check_workers(client.run(runtime), runtime())
        # pure=False: two equal jobs are still two runs (dask would otherwise merge them).
        futures = client.map(run_seed, work, pure=False)
        return client.gather(futures)


def _jobs_of(path: str | Path, seeds: list[int], duration: float | None,
             overrides: dict[str, Any] | None = None) -> list[Job]:
    """The jobs of one config; a bad config fails here, once, not in every worker."""
    overrides = dict(overrides or {})
    config = load_config(path, overrides)
    return [(str(path), config.text, s, duration, overrides) for s in seeds]


def sweep(path: str | Path, seeds: list[int], duration: float | None = None,
          jobs: int | None = None, scheduler: str | None = None,
          overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every seed of ``path``: ``{"config", "runs": [...], "median": {...}}``, in seed order."""
    runs = run_jobs(_jobs_of(path, seeds, duration, overrides), jobs, scheduler)
    return {"config": str(path), "runs": runs, "median": median_of(runs)}


def sweep_many(paths: list[str | Path], seeds: list[int], duration: float | None = None,
               jobs: int | None = None, scheduler: str | None = None,
               overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every seed of every config: ``{"configs": [sweep(path) for each path]}``.

    All runs share one pool (or cluster), so a short config does not wait for a long one.
    """
    per_config = [_jobs_of(p, seeds, duration, overrides) for p in paths]
    runs = run_jobs([j for js in per_config for j in js], jobs, scheduler)
    out, i = [], 0
    for path, js in zip(paths, per_config, strict=True):
        chunk = runs[i:i + len(js)]
        i += len(js)
        out.append({"config": str(path), "runs": chunk, "median": median_of(chunk)})
    return {"configs": out}


def median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Median of each metric column over the runs; how many tracked, were smooth, both."""
    out: dict[str, Any] = {"tracks": sum(bool(r["tracks"]) for r in runs),
                           "smooth": sum(bool(r["smooth"]) for r in runs),
                           "tracks_and_smooth": sum(bool(r["tracks_and_smooth"]) for r in runs),
                           "seeds": len(runs)}
    for key in COLUMNS:
        # A diverged run's NaN ranks as the worst value (NaN would break the sort).
        vals = [float(r[key]) if math.isfinite(float(r[key])) else math.inf
                for r in runs if r[key] is not None]
        out[key] = statistics.median(vals) if vals else float("nan")
    return out


def format_table(result: dict[str, Any]) -> str:
    """One row per seed and a median row."""
    lines = [f"{'seed':>6} {'tracks':>8} {'smooth':>7} " + " ".join(f"{h:>14}" for h in HEADERS)]
    for r in result["runs"]:
        mark = "yes" if r["tracks"] else ("DIVERGED" if r["diverged"] else "no")
        lines.append(f"{r['seed']:>6} {mark:>8} {'yes' if r['smooth'] else 'no':>7} "
                     + " ".join(f"{float(r[k]):>14.5g}" for k in COLUMNS))
    m = result["median"]
    lines.append(f"{'median':>6} {_count(m, 'tracks'):>8} {_count(m, 'smooth'):>7} "
                 + " ".join(f"{float(m[k]):>14.5g}" for k in COLUMNS))
    return "\n".join(lines)


def _count(median: dict[str, Any], key: str) -> str:
    return f"{median[key]}/{median['seeds']}"


def worst_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Worst rmse_last_third (None if a run diverged), largest u TV of the runs that did not."""
    diverged = any(r["diverged"] for r in runs)
    rmse = [float(r["rmse_last_third"]) for r in runs if r["rmse_last_third"] is not None]
    tv = [float(r["u_total_variation_per_s_last_third"]) for r in runs
          if not r["diverged"] and r["u_total_variation_per_s_last_third"] is not None]
    return {"rmse_last_third": None if diverged or not rmse else max(rmse),
            "u_total_variation_per_s_last_third": max(tv) if tv else float("nan")}


CONFIG_HEADERS = ("tracks", "smooth", "both", "median_rmse3", "worst_rmse3", "median_u_tv",
                  "max_u_tv")


def format_configs_table(result: dict[str, Any]) -> str:
    """One row per config: seeds that tracked, were smooth and both, and the rmse and u TV.

    Median and worst rmse_last_third; median and largest u TV per second (the largest of
    the runs that did not diverge).
    """
    rows = result["configs"]
    width = max([len("config")] + [len(c["config"]) for c in rows])
    lines = [f"{'config':<{width}} " + " ".join(f"{h:>{len(h) if i < 3 else 12}}" for i, h
                                                 in enumerate(CONFIG_HEADERS))]
    for c in rows:
        m, w = c["median"], worst_of(c["runs"])
        worst = "diverged" if w["rmse_last_third"] is None else f"{w['rmse_last_third']:.5g}"
        lines.append(f"{c['config']:<{width}} {_count(m, 'tracks'):>6} {_count(m, 'smooth'):>6} "
                     f"{_count(m, 'tracks_and_smooth'):>5} {float(m['rmse_last_third']):>12.5g} "
                     f"{worst:>12} {float(m['u_total_variation_per_s_last_third']):>12.5g} "
                     f"{float(w['u_total_variation_per_s_last_third']):>12.5g}")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sweep``."""
    parser.add_argument("config", nargs="+", help="experiment params file(s) (e.g. "
                        "config/example1.yaml); several: one table row per config")
    parser.add_argument("--seeds", default="0-9", help="seeds: 0-9, 3 or 0,2,5-7 "
                        "(default 0-9)")
    add_run_overrides(parser, seed=False)
    parser.add_argument("--json", metavar="FILE", help="write every run and the median as "
                        "JSON")
    parser.add_argument("--jobs", type=int, help="worker processes (default: every core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="send the runs to the "
                        "dask.distributed scheduler at ADDRESS (e.g. tcp://10.0.0.5:8786; "
                        "needs the cluster extra) instead of local processes")


def main(args: argparse.Namespace) -> int:
    """Run ``sweep``; exit 1 unless every seed tracks and is smooth."""
    seeds = parse_seeds(args.seeds)
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0, got {args.duration}")
    overrides = overrides_from(args)
    overrides.pop("seed", None)     # --seeds names them
    overrides.pop("duration", None)
    paths = args.config
    where = f", on {args.scheduler}" if args.scheduler else ""
    print(f"neuro-mrac sweep {' '.join(paths)} (seeds {args.seeds}{where}; tracks = not "
          f"diverged and rmse_last_third <= {TRACKING_FRACTION:g} x yd peak-to-peak; several "
          "outputs: each within its own, no input chattering; smooth = u's total variation "
          f"per second over the last third <= max({SMOOTH_FACTOR:g} x that of its "
          f"{SMOOTH_WINDOW}-sample moving average, {SMOOTH_FLOOR:g} x the actuator span), "
          "every input)")
    if len(paths) == 1:
        result = sweep(paths[0], seeds, args.duration, args.jobs, args.scheduler, overrides)
        print(format_table(result))
        per_config = [result]
    else:
        result = sweep_many(paths, seeds, args.duration, args.jobs, args.scheduler, overrides)
        print(format_configs_table(result))
        per_config = result["configs"]
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    total = len(seeds) * len(per_config)
    failed = sum(total // len(per_config) - c["median"]["tracks"] for c in per_config)
    rough = sum(total // len(per_config) - c["median"]["smooth"] for c in per_config)
    if failed or rough:
        print(f"neuro-mrac sweep: of {total} runs, {failed} did not track and {rough} were "
              "not smooth", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
