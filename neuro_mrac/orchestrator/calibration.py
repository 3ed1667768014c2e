"""Realtime runs: the sample time this machine sustains for a graph, measured and cached.

The verdict is what a realtime run of the same graph did on this machine, not a
figure derived from another mode. A short lockstep run measures samples/s flat out;
``REALTIME_MARGIN`` / that rate is the first candidate, and a realtime trial of
``TRIAL_SAMPLES`` samples at the candidate must keep its deadline misses within half
the miss budget (the other half is the margin for a run on another day), else the
candidate grows by ``TRIAL_STEP`` and is tried again, up to ``MAX_TRIALS`` times. The
smallest candidate that passed is the verdict: a realtime sample time below it is
refused (``--force`` runs anyway). The verdict and its trials are cached per machine
and graph under ``calibration_cache()``.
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
from typing import Any

from neuro_mrac.core.config import Config
from neuro_mrac.errors import UsageError
from neuro_mrac.orchestrator.lookup import PACKAGE

__all__ = ["CALIBRATION_SAMPLES", "MAX_TRIALS", "REALTIME_MARGIN", "TRIAL_SAMPLES",
           "TRIAL_STEP", "calibrate", "calibration_cache", "calibration_key",
           "check_sustainable", "lockstep_rate", "realtime_trial"]

# The first candidate: this much more time per sample than the graph takes flat out in
# lockstep (the sample must fit with room for scheduling jitter). Measured here: lockstep
# at ~1.2 ms per sample, realtime missed 1.5 % at Ts = 1.5 ms and 0.2 % at 2 ms.
REALTIME_MARGIN = 1.5
CALIBRATION_SAMPLES = 1500
TRIAL_SAMPLES = 1500      # a realtime trial: 3 s at 2 ms, its start-up included
TRIAL_STEP = 1.25         # a candidate that missed too often: the next is this much longer
MAX_TRIALS = 5            # 1, 1.25, ..., 2.44 times the first candidate
TRIAL_BUDGET_SHARE = 0.5  # a trial passes within this share of the miss budget
# What the figure depends on besides the node sections: run length, mode and seed do not
# change the CPU a sample costs.
_NOT_IN_KEY = {"duration", "mode", "seed", "sample_time"}
_NOT_PASSED = ("speedup:=", "sample_time:=", "duration:=", "mode:=")   # set per run here


def calibration_cache() -> Path:
    """Where measured sustainable rates are kept, per machine and config."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / PACKAGE / "sustainable.json"


def _params(args: argparse.Namespace) -> list[str]:
    """The run's ``-p`` overrides a calibration run takes (not those it sets itself)."""
    return sorted(p for p in args.param if not p.replace(" ", "").startswith(_NOT_PASSED))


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
             "params": _params(args)}
    if getattr(args, "compose", None):   # one process or several: another cost per sample
        graph["compose"] = args.compose
    digest = hashlib.sha256(json.dumps(graph, sort_keys=True, default=str).encode()).hexdigest()
    return f"{platform.node()}|{os.cpu_count()}|{cpu}|{digest[:16]}"


def _run(config: Config, args: argparse.Namespace, extra: list[str]) -> dict[str, Any]:
    """One run of this graph (``neuro-mrac run CONFIG ...extra``): its summary, or {}."""
    with tempfile.TemporaryDirectory(prefix="neuro_mrac-calibration-") as tmp:
        out = Path(tmp) / "summary.json"
        cmd = [sys.executable, "-m", "neuro_mrac.cli", "run", str(config.path), *extra,
               "--json", str(out), "--quiet", "--bag-dir", tmp]
        if config.experiment["pipelined"]:
            cmd.append("--pipelined")
        if args.no_bag:
            cmd.append("--no-bag")
        if getattr(args, "compose", None):
            cmd += ["--compose", args.compose]
        if args.domain_id is not None:
            cmd += ["--domain-id", str(args.domain_id)]
        for p in _params(args):
            cmd += ["-p", p]
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       stdin=subprocess.DEVNULL, timeout=180, check=False)
        try:
            summary = json.loads(out.read_text())
        except (OSError, ValueError):
            return {}
    return summary if isinstance(summary, dict) else {}


def lockstep_rate(config: Config, args: argparse.Namespace) -> float:
    """Lockstep samples/s of this graph on this machine (0: the run failed)."""
    ts = float(config.experiment["sample_time"])
    s = _run(config, args, ["--mode", "lockstep", "-p", f"sample_time:={ts!r}",
                            "--duration", repr(CALIBRATION_SAMPLES * ts)])
    rate = float(s.get("samples_per_s") or 0.0)
    return rate if s.get("samples") == CALIBRATION_SAMPLES else 0.0


def realtime_trial(config: Config, args: argparse.Namespace, ts: float) -> dict[str, Any]:
    """A realtime run of this graph at ``ts``: samples, deadline misses (samples 0: failed)."""
    s = _run(config, args, ["--mode", "realtime", "--force", "-p", f"sample_time:={ts!r}",
                            "--duration", repr(TRIAL_SAMPLES * ts)])
    samples = int(s.get("samples") or 0) if s.get("samples_expected") == TRIAL_SAMPLES else 0
    return {"ts": ts, "samples": samples, "deadline_misses": int(s.get("deadline_misses") or 0)}


def calibrate(config: Config, args: argparse.Namespace, budget: float) -> dict[str, Any]:
    """The verdict for this graph on this machine: lockstep rate, trials, ``realtime_ts_min``.

    Empty when the lockstep run failed; ``realtime_ts_min`` is missing when no trial
    passed (the sample time is then not checked).
    """
    print(f"neuro-mrac run: measuring what this machine sustains for this graph "
          f"({CALIBRATION_SAMPLES} lockstep samples, then realtime trials of {TRIAL_SAMPLES}; "
          f"cached in {calibration_cache()})", file=sys.stderr, flush=True)
    rate = lockstep_rate(config, args)
    if rate <= 0.0:
        return {}
    entry: dict[str, Any] = {"lockstep_samples_per_s": rate, "budget": budget, "trials": [],
                             "measured": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                             "config": str(config.path)}
    ts = REALTIME_MARGIN / rate
    for _ in range(MAX_TRIALS):
        trial = realtime_trial(config, args, ts)
        entry["trials"].append(trial)
        if trial["samples"] and trial["deadline_misses"] <= (
                TRIAL_BUDGET_SHARE * budget * trial["samples"]):
            entry["realtime_ts_min"] = ts
            break
        ts *= TRIAL_STEP
    return entry


def _load_cache(path: Path) -> dict[str, Any]:
    try:
        cache = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return cache if isinstance(cache, dict) else {}


def _store(path: Path, key: str, entry: dict[str, Any]) -> None:
    cache = _load_cache(path)
    cache[key] = entry
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}")
        tmp.write_text(json.dumps(cache, indent=1, sort_keys=True))
        os.replace(tmp, path)


def check_sustainable(config: Config, args: argparse.Namespace, speedup: float = 1.0) -> None:
    """Refuse (UsageError, exit 2) a realtime wall period below what the machine sustains.

    The wall period is ``sample_time / speedup``.
    """
    path = calibration_cache()
    key = calibration_key(config, args)
    entry = None if args.recalibrate else _load_cache(path).get(key)
    if not isinstance(entry, dict) or not entry.get("trials"):
        entry = calibrate(config, args, float(config.experiment["deadline_miss_budget"]))
        if entry:
            _store(path, key, entry)
    if not entry.get("realtime_ts_min"):
        why = ("the calibration run failed" if not entry else
               f"no realtime trial up to Ts = {entry['trials'][-1]['ts'] * 1e3:.2f} ms kept "
               "within the miss budget")
        print(f"neuro-mrac run: warning: {why}; the sample time is not checked",
              file=sys.stderr, flush=True)
        return
    ts_min = float(entry["realtime_ts_min"])
    ts = float(config.experiment["sample_time"])
    wall = ts / speedup
    if wall < ts_min:
        passed = entry["trials"][-1]
        what = (f"Ts = {ts * 1e3:g} ms" if speedup == 1 else
                f"a wall period of {wall * 1e3:g} ms (Ts = {ts * 1e3:g} ms at {speedup:g}x)")
        fix = (f"a longer sample time (-p sample_time:={math.ceil(ts_min * 1e4) / 1e4:g} "
               "or in the config)" if speedup == 1 else
               f"a smaller speed-up (--speedup {math.floor(ts / ts_min * 100) / 100:g})")
        raise UsageError(
            f"realtime at {what} is more than this machine sustains for this graph "
            f"(measured {entry.get('measured', '?')}: lockstep "
            f"{float(entry['lockstep_samples_per_s']):.0f} samples/s, realtime at "
            f"{ts_min * 1e3:.2f} ms missed {passed['deadline_misses']} of "
            f"{passed['samples']}: realtime needs Ts >= {ts_min * 1e3:.2f} ms); use "
            f"{fix}, --mode lockstep, or --force to run anyway")
