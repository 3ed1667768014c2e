"""SHA-256 of every config's trajectory: the check that a refactor left behaviour alone.

    .venv/bin/python test/trajectory_hashes.py [--write FILE] [--check FILE]
        [--no-graph] [--max-duration S] [-p NAME:=VALUE ...] [CONFIG ...]

Runs each config (default: every ``config/*.yaml`` and ``config/paper/*.yaml``)
in process with ``core.loop.run_loop`` for min(duration, ``--max-duration``)
seconds, and ``config/example1.yaml`` also as a lockstep node graph
(``neuro-mrac run ... --json -``), read back from its bag. Each run prints one
hash over every signal the loop has (the topics of ``topics.DATA_TOPICS``, the
identifier's weights included): row k = sample k, exact float64 bytes. Write the
hashes before a change, check them after; the graph hash is of the same rows,
so it equals the in-process one only where the graph is bit-exact.

What makes a hash exact and portable: the arrays are hashed as little-endian
float64 in C order with their topic name and shape; every NaN (a row never
produced) is one bit pattern; the sample time goes in as its float hex. What
it depends on: the compiled kernel and the numpy reference agree to rounding,
not to the bit, so the file records ``NEURO_MRAC_KERNEL`` (``c`` or
``numpy``) and ``--check`` refuses a file written with the other one; numpy's
version and the machine are recorded too (a different one may move last bits).

Exit codes: 0 every hash matches (or was written), 1 a hash differs or a run
failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

# The installed package, never the source tree: a ROOT on sys.path would also reach
# every process spawned from the importing one (a dask worker then ran the source
# tree, without the compiled kernel, and its numbers differed in the last bits).
from neuro_mrac import topics
from neuro_mrac.core import kernel
from neuro_mrac.core.config import load_config, parse_param
from neuro_mrac.core.loop import run_loop
from neuro_mrac.errors import UsageError

ROOT = Path(__file__).resolve().parent.parent

FORMAT = "neuro_mrac trajectory sha256 v1"
MAX_DURATION_S = 3.0
GRAPH_CONFIGS = ("config/example1.yaml",)
GRAPH_SUFFIX = " (lockstep graph)"


def default_configs() -> list[Path]:
    """Every config of ``config/`` and ``config/paper/``, sorted."""
    return [p for d in ("config", "config/paper") for p in sorted((ROOT / d).glob("*.yaml"))]


def signals_hash(signals: Mapping[str, np.ndarray], sample_time: float) -> str:
    """SHA-256 over every signal array (topic name, shape, little-endian float64 bytes)."""
    h = hashlib.sha256(f"{FORMAT}\nsample_time {float(sample_time).hex()}\n".encode())
    for name in sorted(signals):
        a = np.array(signals[name], dtype="<f8", order="C", copy=True)
        a[np.isnan(a)] = np.nan  # one NaN bit pattern, whatever produced it
        h.update(f"{name} {a.shape}\n".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def label(path: Path) -> str:
    """The config's name as the hash file keys it: relative to the repository if inside."""
    path = path.resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def duration_of(path: Path, max_duration: float, params: Mapping[str, Any]) -> float:
    """min(the config's duration, ``max_duration``): short and fixed."""
    return min(float(load_config(path, dict(params)).experiment["duration"]), max_duration)


def in_process_hash(path: Path, max_duration: float = MAX_DURATION_S,
                    params: Mapping[str, Any] | None = None) -> str:
    """Hash of the in-process loop of one config."""
    params = dict(params or {})
    config = load_config(path, {**params, "duration": duration_of(path, max_duration, params)})
    traj = run_loop(config, record_weights=True)
    return signals_hash(traj.signals, traj.sample_time)


def bag_signals(bag_path: str | Path, samples: int) -> dict[str, np.ndarray]:
    """The loop topics of a bag as rows k = sample k (NaN where a sample has none)."""
    from neuro_mrac.bag.reader import read_bag

    bag = read_bag(bag_path, [t.name for t in topics.DATA_TOPICS])
    out = {}
    for t in topics.DATA_TOPICS:
        data = bag.topic(t.name)
        if len(np.unique(data.k)) != len(data):
            raise RuntimeError(f"{t.name}: {len(data)} messages for "
                               f"{len(np.unique(data.k))} samples")
        if len(data) and (data.k.min() < 0 or data.k.max() >= samples):
            raise RuntimeError(f"{t.name}: sample index outside 0..{samples - 1}")
        cols = np.column_stack([np.asarray(data.column(f), dtype=float).reshape(len(data), -1)
                                for f in t.fields])
        rows = np.full((samples, cols.shape[1]), np.nan)
        rows[data.k] = cols
        out[t.name] = rows
    return out


def graph_hash(path: Path, max_duration: float = MAX_DURATION_S,
               params: Mapping[str, Any] | None = None) -> str:
    """Hash of a lockstep node graph run of one config, read back from its bag."""
    params = dict(params or {})
    duration = duration_of(path, max_duration, params)
    config = load_config(path, {**params, "duration": duration})
    with tempfile.TemporaryDirectory(prefix="trajectory-hash-") as tmp:
        cmd = [sys.executable, "-m", "neuro_mrac.cli", "run", str(path.resolve()),
               "--mode", "lockstep", "--duration", repr(duration), "--json", "-", "--quiet",
               "-p", f"bag_dir:={tmp}"]
        cmd += [a for name, value in params.items()
                for a in ("-p", f"{name}:={json.dumps(value)}")]  # JSON is YAML
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(ROOT)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])))
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp)
        try:
            summary = json.loads(proc.stdout)
        except json.JSONDecodeError:
            summary = {}
        if proc.returncode != 0 or not summary.get("ok") or not summary.get("bag"):
            tail = (proc.stderr.strip().splitlines() or ["(no stderr)"])[-1]
            raise RuntimeError(f"graph run exited {proc.returncode}: {tail}")
        signals = bag_signals(summary["bag"], config.samples)
    return signals_hash(signals, float(config.experiment["sample_time"]))


def environment() -> dict[str, str]:
    """What the exact bytes depend on besides the code."""
    return {"kernel": kernel.NAME, "numpy": np.__version__, "machine": platform.machine()}


def compute(configs: Sequence[Path], max_duration: float, params: Mapping[str, Any],
            graph: bool) -> dict[str, str]:
    """Every hash, printed as it is computed: ``{label: sha256}``."""
    out: dict[str, str] = {}
    for path in configs:
        runs = [("", in_process_hash)]
        if graph and label(path) in GRAPH_CONFIGS:
            runs.append((GRAPH_SUFFIX, graph_hash))
        for suffix, fn in runs:
            out[label(path) + suffix] = digest = fn(path, max_duration, params)
            print(f"{digest}  {label(path)}{suffix}", flush=True)
    return out


def check(expected: dict[str, Any], got: Mapping[str, str]) -> int:
    """Compare with a written file; prints each difference, returns the exit code."""
    old = expected.get("environment", {})
    if old.get("kernel") != kernel.NAME:
        raise UsageError(f"the hashes were written with NEURO_MRAC_KERNEL {old.get('kernel')}, "
                         f"this run uses {kernel.NAME}: run with the same kernel")
    for key in ("numpy", "machine"):
        if old.get(key) != environment()[key]:
            print(f"note: written with {key} {old.get(key)}, now {environment()[key]}: "
                  "last bits may differ", file=sys.stderr)
    if expected.get("max_duration_s") != got.get("max_duration_s"):
        raise UsageError(f"the hashes were written with --max-duration "
                         f"{expected.get('max_duration_s')}, not {got.get('max_duration_s')}")
    want = expected.get("hashes", {})
    differ = [k for k in got["hashes"] if k in want and want[k] != got["hashes"][k]]
    for k in differ:
        print(f"DIFFERS  {k}", file=sys.stderr)
    for k in sorted(set(got["hashes"]) - set(want)):
        print(f"new      {k} (not in the file)", file=sys.stderr)
    for k in sorted(set(want) - set(got["hashes"])):
        print(f"not run  {k}", file=sys.stderr)
    same = sum(1 for k in got["hashes"] if want.get(k) == got["hashes"][k])
    print(f"{same} same, {len(differ)} differ", file=sys.stderr)
    return 1 if differ else 0


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="*", type=Path, metavar="CONFIG",
                        help="configs to run (default: config/*.yaml and config/paper/*.yaml)")
    parser.add_argument("--write", metavar="FILE", help="write the hashes as JSON to FILE")
    parser.add_argument("--check", metavar="FILE", help="compare with hashes written before")
    parser.add_argument("--no-graph", action="store_true", help="in-process runs only")
    parser.add_argument("--max-duration", type=float, default=MAX_DURATION_S, metavar="S",
                        help=f"run each config for at most S seconds (default {MAX_DURATION_S:g})")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="NAME:=VALUE",
                        help="override a parameter in every section that declares it")
    args = parser.parse_args(argv)
    try:
        if not args.max_duration > 0:
            raise UsageError("--max-duration must be positive")
        params = dict(parse_param(p) for p in args.param)
        expected = None
        if args.check:
            try:
                expected = json.loads(Path(args.check).read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise UsageError(f"cannot read {args.check}: {exc}") from None
            if not isinstance(expected, dict) or expected.get("format") != FORMAT:
                raise UsageError(f"{args.check} is not a file of {FORMAT!r}")
        print(f"# {FORMAT}; " + ", ".join(f"{k} {v}" for k, v in environment().items())
              + f"; at most {args.max_duration:g} s per config", flush=True)
        hashes = compute(args.configs or default_configs(), args.max_duration, params,
                         not args.no_graph)
        result = {"format": FORMAT, "environment": environment(),
                  "max_duration_s": args.max_duration, "params": args.param, "hashes": hashes}
        if args.write:
            Path(args.write).write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
        return check(expected, result) if expected is not None else 0
    except UsageError as exc:
        print(f"trajectory_hashes: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"trajectory_hashes: run failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
