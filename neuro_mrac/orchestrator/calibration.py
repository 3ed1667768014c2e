"""Realtime runs: the sample time this machine sustains for a graph, measured and cached.

A short lockstep run of the same graph measures samples/s flat out; a realtime
sample time below ``REALTIME_MARGIN`` times that figure is refused (``--force`` runs
anyway). The figure is cached per machine and graph under ``calibration_cache()``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from neuro_mrac.core.config import Config
from neuro_mrac.errors import UsageError
from neuro_mrac.orchestrator.lookup import PACKAGE

__all__ = ["CALIBRATION_SAMPLES", "REALTIME_MARGIN", "calibrate", "calibration_cache",
           "calibration_key", "check_sustainable"]

# A realtime run needs this much more time per sample than the graph takes flat out in
# lockstep: the sample must fit with room for scheduling jitter. Measured here: lockstep
# at ~1.2 ms per sample, realtime missed 1.5 % at Ts = 1.5 ms and 0.2 % at 2 ms.
REALTIME_MARGIN = 1.5
CALIBRATION_SAMPLES = 1500
# What the figure depends on besides the node sections: run length, mode and seed do not
# change the CPU a sample costs.
_NOT_IN_KEY = {"duration", "mode", "seed", "sample_time"}


def calibration_cache() -> Path:
    """Where measured sustainable rates are kept, per machine and config."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / PACKAGE / "sustainable.json"


def calibration_key(config: Config, args: argparse.Namespace) -> str:
    """Machine (host, cores, CPU model) and graph (node sections, recorder, pipelined)."""
    cpu = ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    sections = {n: {k: v for k, v in config.params(n).items() if k not in _NOT_IN_KEY}
                for n in config.sections if n != "orchestrator"}
    graph = {"sections": sections, "pipelined": bool(config.experiment["pipelined"]),
             "record": bool(config.experiment["record"]) and not args.no_bag,
             "params": sorted(args.param)}
    if getattr(args, "compose", None):   # one process or several: another cost per sample
        graph["compose"] = args.compose
    digest = hashlib.sha256(json.dumps(graph, sort_keys=True, default=str).encode()).hexdigest()
    return f"{platform.node()}|{os.cpu_count()}|{cpu}|{digest[:16]}"


def calibrate(config: Config, args: argparse.Namespace) -> float:
    """Lockstep samples/s of this graph on this machine: a short run of the same graph."""
    ts = float(config.experiment["sample_time"])
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-calibration-") as tmp:
        out = Path(tmp) / "summary.json"
        cmd = [sys.executable, "-m", "neuro_mrac.cli", "run", str(config.path),
               "--mode", "lockstep", "--duration", repr(CALIBRATION_SAMPLES * ts),
               "--json", str(out), "--quiet", "--bag-dir", tmp]
        if config.experiment["pipelined"]:
            cmd.append("--pipelined")
        if args.no_bag:
            cmd.append("--no-bag")
        if getattr(args, "compose", None):
            cmd += ["--compose", args.compose]
        if args.domain_id is not None:
            cmd += ["--domain-id", str(args.domain_id)]
        for p in args.param:
            cmd += ["-p", p]
        print(f"neuro-mrac run: measuring what this machine sustains for this graph "
              f"({CALIBRATION_SAMPLES} lockstep samples; cached in {calibration_cache()})",
              file=sys.stderr, flush=True)
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       stdin=subprocess.DEVNULL, timeout=120, check=False)
        try:
            summary = json.loads(out.read_text())
        except (OSError, ValueError):
            return 0.0
    rate = float(summary.get("samples_per_s") or 0.0)
    return rate if summary.get("samples") == CALIBRATION_SAMPLES else 0.0


def check_sustainable(config: Config, args: argparse.Namespace) -> None:
    """Refuse (UsageError, exit 2) a realtime sample time below what the machine sustains."""
    path = calibration_cache()
    key = calibration_key(config, args)
    try:
        cache = json.loads(path.read_text())
    except (OSError, ValueError):
        cache = {}
    entry = cache.get(key) if isinstance(cache, dict) and not args.recalibrate else None
    if not isinstance(entry, dict) or not entry.get("lockstep_samples_per_s"):
        rate = calibrate(config, args)
        if rate <= 0.0:
            print("neuro-mrac run: warning: the calibration run failed; the sample time is "
                  "not checked", file=sys.stderr, flush=True)
            return
        entry = {"lockstep_samples_per_s": rate, "measured": time.strftime(
            "%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "config": str(config.path)}
        cache = cache if isinstance(cache, dict) else {}
        cache[key] = entry
        with contextlib.suppress(OSError):
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}")
            tmp.write_text(json.dumps(cache, indent=1, sort_keys=True))
            os.replace(tmp, path)
    rate = float(entry["lockstep_samples_per_s"])
    ts_min = REALTIME_MARGIN / rate
    ts = float(config.experiment["sample_time"])
    if ts < ts_min:
        raise UsageError(
            f"realtime at Ts = {ts * 1e3:g} ms is more than this machine sustains for this "
            f"graph (lockstep {rate:.0f} samples/s measured {entry.get('measured', '?')}: "
            f"realtime needs Ts >= {ts_min * 1e3:.2f} ms); use a longer sample time "
            f"(-p sample_time:={math.ceil(ts_min * 1e4) / 1e4:g} or in the config), "
            "--mode lockstep, or --force to run anyway")
