"""``neuro-mrac run``: start the node graph, run one experiment, record it, stop, summarise.

Every node runs as its own process, started with exactly the command
``ros2 run neuro_mrac <exe>`` would run (``<prefix>/lib/neuro_mrac/<exe>
--ros-args --params-file CONFIG -p ...``), in its own session so a signal
reaches it (and only it) through its process group. The orchestrator itself is
a small rclpy node: it waits until every started node reports on
``graph/ready`` that all its links matched (and checks each publisher's match
count against the subscribers actually started, so every link is confirmed
from both ends), sends ``graph/start``, follows ``graph/status`` with a
progress bar, and stops everything at the end (SIGINT, then SIGTERM, then
SIGKILL, each with a timeout). A node that dies ends the run (exit 1) with its
name and last stderr lines; Ctrl-C stops everything (exit 130).

The summary's tracking metrics come from a :class:`TrajectorySource`: the bag
(through ``neuro_mrac.bag.reader.read_bag``) when one is recorded, else the
orchestrator's own subscriptions to the loop topics.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import faulthandler
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from neuro_mrac import topics
from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.discovery import discovered_subscribers
from neuro_mrac.nodes.parameters import PLUMBING_PARAMS
from neuro_mrac.nodes.process import STATS_PREFIX
from neuro_mrac.topics import GRAPH_START

PACKAGE = "neuro_mrac"
LOOP_NODES = ("plant_sim", "reference_model", "identifier", "controller", "augmented_output",
              "sensitivity")
RECORDER = "recorder"
HARDWARE_PLANT = "plant_hw"     # stands in for plant_sim with `plant: hardware`
DOMAIN_RANGE = range(50, 100)   # picked when none is given; tests use their own ranges
LOCK_DIR = Path("/tmp/neuro_mrac-domains")  # fixed: every run on the host must see the same
DEATH_STOP_S = (1.0, 0.5)       # SIGINT, SIGTERM grace after a failure (the run ends < 2 s)
NORMAL_STOP_S = (4.0, 1.0)      # the recorder drains up to 2 s on SIGINT
ROS_SHUTDOWN_S = 5.0            # the orchestrator's own node and context
TEARDOWN_GUARD_S = 20.0         # the interpreter's teardown after the summary
DEFAULT_RT_PRIORITY = 10
EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 130, 143
# Topics the orchestrator subscribes to itself when it captures the trajectory.
CAPTURE_TOPICS = tuple(t for t in topics.DATA_TOPICS if t is not topics.IDENTIFIER_WEIGHTS)


# Stop order: what drives the actuator first, so the plant never sees a command after
# it stopped; the recorder last, so it records the plant's safe-stop report.
STOP_ORDER = (("controller",), LOOP_NODES + (HARDWARE_PLANT,), (RECORDER,))
FAILURE_STOP_ORDER = (("controller",), LOOP_NODES + (HARDWARE_PLANT, RECORDER))
# Learner failures a node reports in its stats (the divergence guards of core/).
NODE_FAILURE_KEYS = (("controller", "controller_failure"), ("identifier", "identifier_failure"))


def discovery_env(exp: dict[str, Any]) -> dict[str, str]:
    """The discovery variables of the config's ``discovery`` and ``static_peers``.

    The config is authoritative (an inherited value is overridden): reaching off this
    host, where anything could command the plant, is an explicit setting.
    """
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE":
            "SUBNET" if exp.get("discovery") == "subnet" else "LOCALHOST",
            "ROS_STATIC_PEERS": str(exp.get("static_peers", "") or "")}


def apply_discovery(env: Any, exp: dict[str, Any]) -> None:
    """Set (or clear) the discovery variables in ``env`` (a dict or ``os.environ``)."""
    for key, value in discovery_env(exp).items():
        if value:
            env[key] = value
        else:
            env.pop(key, None)


def stop_in_order(children: list[Child], grace: tuple[float, float],
                  order: tuple[tuple[str, ...], ...] = STOP_ORDER) -> dict[str, str]:
    """:func:`stop_children` group by group in ``order`` (each group fully first)."""
    how: dict[str, str] = {}
    done: set[str] = set()
    for group in order:
        batch = [c for c in children if c.name in group and c.name not in done]
        if batch:
            how.update(stop_children(batch, grace))
            done.update(c.name for c in batch)
    rest = [c for c in children if c.name not in done]
    if rest:
        how.update(stop_children(rest, grace))
    return how


class RunFailedError(Exception):
    """The run cannot go on; the message says why (names the node when one is to blame)."""


class InterruptedRunError(Exception):
    """SIGINT or SIGTERM reached the orchestrator."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


# --------------------------------------------------------------------------- CLI

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``neuro-mrac run``."""
    parser.add_argument("config", metavar="CONFIG", help="experiment config (ROS 2 params file)")
    from neuro_mrac.simulate import add_run_overrides
    add_run_overrides(parser)
    parser.add_argument("--json", metavar="FILE",
                        help="write the full summary as JSON to FILE ('-': to stdout instead "
                             "of the short text summary)")
    parser.add_argument("--no-bag", action="store_true", help="do not start the recorder")
    parser.add_argument("--domain-id", type=int, metavar="N",
                        help="ROS_DOMAIN_ID to run on (default: $ROS_DOMAIN_ID, else a free "
                             f"one in {DOMAIN_RANGE.start}-{DOMAIN_RANGE.stop - 1})")
    parser.add_argument("--trajectory", metavar="FILE.npz",
                        help="capture every loop signal live and save it (one array per "
                             "topic, row k = sample k)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--force", action="store_true",
                        help="realtime: run even at a sample time below what this machine "
                             "was measured to sustain for this graph")
    parser.add_argument("--recalibrate", action="store_true",
                        help="realtime: measure the sustainable sample time again instead "
                             "of using the figure cached for this machine and config")
    parser.add_argument("--bag-dir", metavar="DIR",
                        help="write the bag under DIR instead of the config's bag_dir")
    parser.add_argument("--rt-priority", type=int, metavar="P",
                        help="SCHED_FIFO priority for the processes a sample waits for "
                             "(plant, controller, augmented_output, and unless pipelined "
                             "identifier and sensitivity); "
                             f"default {DEFAULT_RT_PRIORITY} in realtime mode where "
                             "permitted, 0 = normal scheduling")


def main(args: argparse.Namespace) -> int:
    """Run one experiment as a node graph; return the run's exit code.

    Raises UsageError (before anything starts) for bad arguments.
    """
    from neuro_mrac.core.config import load_config
    from neuro_mrac.simulate import overrides_from

    overrides = overrides_from(args)
    # A node plumbing parameter (stall_timeout: how long a node waits before it logs the
    # missing inputs) is the nodes' own, not the experiment's: the orchestrator's
    # parameter of the same name stays as its section says.
    config = load_config(args.config, {k: v for k, v in overrides.items()
                                       if k not in PLUMBING_PARAMS})
    if config.experiment["plant"] == "hardware" and config.experiment["mode"] != "realtime":
        raise UsageError(f"{args.config}: plant: hardware runs in realtime mode only "
                         f"(mode is {config.experiment['mode']})")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise UsageError(f"--domain-id {args.domain_id}: must be within 0-232")
    # a plant of its own (external, hardware) is measured against its clock by check-plant;
    # the calibration's lockstep run needs the simulated plant
    if config.experiment["mode"] == "realtime" and not args.force \
            and config.experiment["plant"] == "sim":
        check_sustainable(config, args)
    run = Run(config, args, overrides)
    code = run.execute()
    sys.stdout.flush()
    sys.stderr.flush()
    if run.shutdown_stuck:
        # The middleware is still shutting down in its thread: the interpreter's teardown
        # would wait on it. Everything else is done and reported.
        print("neuro-mrac run: leaving without interpreter teardown", file=sys.stderr,
              flush=True)
        os._exit(code)
    # Guard: should the interpreter's own teardown ever hang, every thread's stack is
    # dumped to stderr and the process ends (exit 1) after TEARDOWN_GUARD_S.
    faulthandler.dump_traceback_later(TEARDOWN_GUARD_S, exit=True)
    return code


# --------------------------------------------------------------------------- calibration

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


def calibration_key(config: Any, args: argparse.Namespace) -> str:
    """Machine (host, cores, CPU model) and graph (node sections, recorder, pipelined)."""
    import hashlib
    import platform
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
    digest = hashlib.sha256(json.dumps(graph, sort_keys=True, default=str).encode()).hexdigest()
    return f"{platform.node()}|{os.cpu_count()}|{cpu}|{digest[:16]}"


def calibrate(config: Any, args: argparse.Namespace) -> float:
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


def check_sustainable(config: Any, args: argparse.Namespace) -> None:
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


# --------------------------------------------------------------------------- environment

def package_prefix() -> Path:
    """The install prefix ``ros2 run`` would find the package under."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in paths:
        paths.append(sys.prefix)
    saved = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(paths)
    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        raise UsageError(f"package {PACKAGE} is not installed under {os.pathsep.join(paths)} "
                         "(pip install --no-deps .)") from None
    finally:
        if saved is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = saved


def executable(prefix: Path, exe: str) -> Path:
    """``<prefix>/lib/neuro_mrac/<exe>``, as ``ros2 run`` finds it."""
    path = prefix / "lib" / PACKAGE / exe
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise UsageError(f"{path}: no such executable (reinstall the package)")
    return path


class DomainLock:
    """Holds ``ROS_DOMAIN_ID`` for this run with an flock, so two runs never share one."""

    def __init__(self, requested: int | None) -> None:
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        self.fd: int | None = None
        if requested is not None:
            if not self._try(requested):
                raise UsageError(f"ROS domain {requested} is in use by another neuro-mrac run")
            self.domain = requested
            return
        for d in DOMAIN_RANGE:
            if self._try(d):
                self.domain = d
                return
        raise UsageError(f"no free ROS domain in {DOMAIN_RANGE.start}-{DOMAIN_RANGE.stop - 1}")

    def _try(self, domain: int) -> bool:
        fd = os.open(LOCK_DIR / f"{domain}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        self.fd = fd
        return True

    def release(self) -> None:
        """Give the domain back."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _child_setup(niceness: int, rt_priority: int) -> Any:
    """What a child runs before exec: die with the orchestrator, take its CPU share.

    Set before exec, the scheduling class is inherited by every thread the
    middleware starts later, its receive threads included.
    """
    def setup() -> None:
        with contextlib.suppress(Exception):  # SIGTERM when the orchestrator dies, even by
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # SIGKILL
        if niceness:
            with contextlib.suppress(OSError):
                os.nice(niceness)
        if rt_priority:
            with contextlib.suppress(OSError):   # not permitted: stay in the normal class
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
    return setup


def rt_permitted(priority: int) -> bool:
    """Whether this process may give a child SCHED_FIFO at ``priority``."""
    if priority <= 0:
        return False
    try:
        pid = os.fork()
    except OSError:
        return False
    if pid == 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            os._exit(0)
        except BaseException:  # noqa: BLE001 - a forked child must never return
            os._exit(1)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0


def niceness_of(name: str, pipelined: bool) -> int:
    """Scheduling weight of a process: the critical path first when cores are short.

    With ~8 processes on 2 cores, y(k) wakes five of them at once; the ones the
    next sample waits for (plant, controller, and unless pipelined the identifier
    and sensitivity branch that delivers J(k-1)) could get a core first.
    ``NEURO_MRAC_NICE=N`` raises the others' niceness by N (no privilege needed).
    """
    env = os.environ.get("NEURO_MRAC_NICE", "")
    if not env.isdigit() or int(env) == 0:
        return 0   # off by default: no measurable gain here, and a starved recorder lags
    critical = {"plant_sim", HARDWARE_PLANT, "controller"} | (set() if pipelined else
                                               {"identifier", "sensitivity"})
    return 0 if name in critical else int(env)


def _ros_value(value: Any) -> str:
    """A ``-p name:=value`` value that rcl's YAML parser reads back as ``value``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _yaml_str(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_ros_value(v) for v in value) + "]"
    return repr(float(value)) if isinstance(value, float) else str(value)


def _yaml_str(text: str) -> str:
    """A ``-p name:=value`` value that rcl's YAML parser reads back as this string."""
    return "'" + text.replace("'", "''") + "'"


# --------------------------------------------------------------------------- processes

@dataclass
class Child:
    """One started process and where its output goes."""

    name: str
    cmd: list[str]
    proc: subprocess.Popen
    out_path: Path
    err_path: Path
    files: tuple[Any, Any]
    killed: bool = False
    returncode: int | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        """Still running."""
        return self.proc.poll() is None

    def signal(self, signum: int) -> None:
        """Signal the child's whole process group."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signum)

    def stderr_tail(self, n: int = 8) -> list[str]:
        """The last ``n`` lines the process wrote to stderr."""
        try:
            lines = self.err_path.read_text(errors="replace").splitlines()
        except OSError:
            return []
        return [ln for ln in lines if ln.strip()][-n:]

    def stats(self) -> dict[str, Any] | None:
        """The process's last ``NEURO_MRAC_STATS`` line, parsed."""
        try:
            text = self.out_path.read_text(errors="replace")
        except OSError:
            return None
        found = None
        for line in text.splitlines():
            if line.startswith(STATS_PREFIX):
                with contextlib.suppress(ValueError):
                    found = json.loads(line[len(STATS_PREFIX):])
        return found


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time a live process used so far."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


SHM_PREFIXES = ("fastdds_", "fastrtps_")   # Fast DDS 3 and 2 segment names


def shm_files_of(pid: int) -> set[str]:
    """Fast DDS shared-memory segments a live process maps (not the shared port files).

    A participant's own segment is mapped by its writers' peers too, so this is
    a superset of what the process owns; only files of dead processes are removed.
    """
    out: set[str] = set()
    try:
        with open(f"/proc/{pid}/maps") as f:
            for line in f:
                path = line.rstrip("\n").split(maxsplit=5)[-1]
                name = os.path.basename(path)
                if path.startswith("/dev/shm/") and name.startswith(SHM_PREFIXES) and \
                        "_port" not in name and not name.endswith("_el"):
                    out.add(path)
    except OSError:
        pass
    return out


def clean_shm(paths: Iterable[str]) -> int:
    """Remove the segments among ``paths`` whose owner is gone; return how many.

    A Fast DDS participant holds an flock on ``<segment>_el`` while it lives; a
    SIGKILLed one never unlinks its files. Taking that lock proves nobody owns it.
    """
    removed = 0
    for path in paths:
        lock_path = path + "_el"
        try:
            fd = os.open(lock_path, os.O_RDWR)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue   # its owner is alive
        try:
            for cand in (path, lock_path):
                with contextlib.suppress(OSError):
                    os.unlink(cand)
                    removed += 1
        finally:
            os.close(fd)
    return removed


def stop_children(children: list[Child], grace: tuple[float, float]) -> dict[str, str]:
    """SIGINT every process group, then SIGTERM, then SIGKILL; return how each ended."""
    how: dict[str, str] = {}
    steps = ((signal.SIGINT, grace[0]), (signal.SIGTERM, grace[1]))
    for signum, wait_s in steps:
        alive = [c for c in children if c.alive()]
        for c in alive:
            c.signal(signum)
            how[c.name] = signal.Signals(signum).name
        deadline = time.monotonic() + wait_s
        while any(c.alive() for c in alive) and time.monotonic() < deadline:
            time.sleep(0.01)
    for c in children:
        if c.alive():
            shm = shm_files_of(c.pid)
            c.signal(signal.SIGKILL)
            c.killed = True
            how[c.name] = "SIGKILL"
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=2.0)
            clean_shm(shm)
    for c in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.returncode = c.proc.wait(timeout=1.0)
        for f in c.files:
            with contextlib.suppress(OSError):
                f.close()
    return how


# --------------------------------------------------------------------------- trajectories

class TrajectorySource(Protocol):
    """Where the recorded signals come from: ``signals(n) -> {topic: (n, fields) array}``."""

    def signals(self, n: int) -> dict[str, np.ndarray]:
        """Row k = sample k of each loop topic (NaN where nothing arrived)."""
        ...


def _rows(n: int, width: int, k: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Rows by sample index; the first message of a k wins (a later one is a stray)."""
    out = np.full((n, width), np.nan)
    k = np.asarray(k, dtype=np.int64)
    values = np.asarray(values, dtype=float).reshape(len(k), width)
    # a rejected message (non-finite: no node accepted it) never stands for its sample
    ok = np.flatnonzero((k >= 0) & (k < n) & np.isfinite(values).all(axis=1))
    _, first = np.unique(k[ok], return_index=True)
    idx = ok[first]
    out[k[idx]] = values[idx]
    return out


class BagSource:
    """Signals from a recorded bag, through the bag layer's reader."""

    def __init__(self, bag_path: Path) -> None:
        self.bag_path = bag_path

    @staticmethod
    def available() -> bool:
        """The bag layer's array extraction is installed."""
        try:
            from neuro_mrac.bag.reader import read_bag  # noqa: F401
        except ImportError:
            return False
        return True

    def signals(self, n: int) -> dict[str, np.ndarray]:
        """Read every loop topic of the bag into per-sample rows."""
        from neuro_mrac.bag.reader import read_bag
        bag = read_bag(self.bag_path, [t.name for t in CAPTURE_TOPICS])
        out = {}
        for t in CAPTURE_TOPICS:
            if not bag.has_topic(t.name):
                out[t.name] = np.full((n, len(t.fields)), np.nan)
                continue
            data = bag.topic(t.name)
            cols = np.column_stack([np.asarray(data.column(f), dtype=float).reshape(len(data), -1)
                                    for f in t.fields]) if len(data) else np.empty((0, 0))
            out[t.name] = _rows(n, len(t.fields), data.k, cols) if len(data) else \
                np.full((n, len(t.fields)), np.nan)
        return out


class LiveCapture:
    """Signals the orchestrator subscribed to itself, decoded into per-sample rows as they come.

    Memory stays one row per sample however long the run; the first message of
    a sample wins (a later one with the same k is a stray and is only counted).
    """

    def __init__(self, n: int) -> None:
        from neuro_mrac.wire import Codec
        self.n = n
        self.codecs = {t.name: Codec.of(t.fields) for t in CAPTURE_TOPICS}
        self.rows = {t.name: np.full((n, len(t.fields)), np.nan) for t in CAPTURE_TOPICS}
        self.seen = {t.name: np.zeros(n, dtype=bool) for t in CAPTURE_TOPICS}
        self.received = {t.name: 0 for t in CAPTURE_TOPICS}
        self.invalid = {t.name: 0 for t in CAPTURE_TOPICS}

    def add(self, name: str, raw: bytes) -> None:
        """Decode one serialized message into its row."""
        from neuro_mrac.wire import WireError
        self.received[name] += 1
        try:
            k, values = self.codecs[name].decode(raw)
        except WireError:
            self.invalid[name] += 1
            return
        if k < self.n and not self.seen[name][k]:
            self.seen[name][k] = True
            self.rows[name][k] = values

    def counts(self) -> dict[str, int]:
        """Distinct samples captured per topic."""
        return {k: int(v.sum()) for k, v in self.seen.items()}

    def signals(self, n: int) -> dict[str, np.ndarray]:
        """The captured rows, cut or padded to ``n`` samples."""
        out = {}
        for name, rows in self.rows.items():
            out[name] = rows[:n] if n <= self.n else np.vstack(
                [rows, np.full((n - self.n, rows.shape[1]), np.nan)])
        return out


# --------------------------------------------------------------------------- the run

@dataclass
class Run:
    """One experiment: processes, the supervising rclpy node, the summary."""

    config: Any
    args: argparse.Namespace
    overrides: dict[str, Any]
    children: list[Child] = field(default_factory=list)
    reports: dict[str, dict[str, Any]] = field(default_factory=dict)
    status: dict[str, Any] | None = None
    failure: str | None = None
    shm: dict[str, set[str]] = field(default_factory=dict)
    shutdown_stuck: bool = False   # the bounded middleware shutdown timed out

    def __post_init__(self) -> None:
        exp = self.config.experiment
        self.exp = exp
        self.samples = self.config.samples
        self.external_plant = exp["plant"] == "external"
        self.record = bool(exp["record"]) and not self.args.no_bag
        self.hardware_plant = exp["plant"] == "hardware"
        self.nodes = [self.node_of(n) for n in LOOP_NODES
                      if not (self.external_plant and n == "plant_sim")]
        self.graph = self.nodes + ([RECORDER] if self.record else [])
        self.capture: LiveCapture | None = None
        if self.args.trajectory or not (self.record and BagSource.available()):
            self.capture = LiveCapture(self.samples)
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        bag_dir = getattr(self.args, "bag_dir", None) or exp["bag_dir"]
        self.bag_path = (Path(bag_dir) / f"{self.config.name}-{stamp}").resolve() \
            if self.record else None
        self.progress = not self.args.quiet and sys.stderr.isatty()
        # realtime: the processes a sample waits for may get a realtime scheduling class
        prio = self.args.rt_priority
        if prio is None:
            prio = DEFAULT_RT_PRIORITY if exp["mode"] == "realtime" else 0
        self.rt_priority = prio if rt_permitted(prio) else 0
        self.rt_nodes = {"plant_sim", HARDWARE_PLANT, "controller", "augmented_output"} | (
            set() if exp["pipelined"] else {"identifier", "sensitivity"})

    def node_of(self, role: str) -> str:
        """The node that plays a contract role (``plant_sim``: plant_hw on hardware)."""
        return HARDWARE_PLANT if role == "plant_sim" and self.hardware_plant else role

    # ------------------------------------------------------------ commands
    def node_command(self, prefix: Path, exe: str) -> list[str]:
        """The exact command ``ros2 run neuro_mrac <exe> --ros-args ...`` runs."""
        cmd = [str(executable(prefix, exe)), "--ros-args"]
        if exe == RECORDER:
            params = {n: self.config.params(n) for n in self.config.sections}
            for name, value in (("bag_path", str(self.bag_path)),
                                ("config_path", str(Path(self.config.path).resolve())),
                                ("node_parameters_json", json.dumps(params, sort_keys=True))):
                cmd += ["-p", f"{name}:={_yaml_str(value)}"]
            cmd += ["-p", f"seed:={int(self.exp['seed'])}"]
            return cmd
        cmd += ["--params-file", str(Path(self.config.path).resolve())]
        # Each override as the loaded config resolved it for this node, so the node runs
        # with exactly the values the orchestrator counts with.
        section = self.config.params(exe)
        for key, value in self.overrides.items():
            if key in PLUMBING_PARAMS:
                pass
            elif key in section:
                value = section[key]
            else:
                continue    # not a parameter of this node (it would refuse it)
            cmd += ["-p", f"{key}:={_ros_value(value)}"]
        return cmd

    def child_env(self, domain: int) -> dict[str, str]:
        """The children's environment: our domain, the config's discovery settings."""
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(domain)
        apply_discovery(env, self.exp)
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def start_children(self, prefix: Path, env: dict[str, str], logs: Path) -> None:
        """Start every process of the graph, each in its own session."""
        for name in self.graph:
            cmd = self.node_command(prefix, name)
            out_path, err_path = logs / f"{name}.out", logs / f"{name}.err"
            out_f, err_f = open(out_path, "wb"), open(err_path, "wb")  # noqa: SIM115
            # cwd: the run's log directory, never the caller's (a source tree there must
            # not stand in for the installed package; the launchers' -P ensures it too)
            proc = subprocess.Popen(cmd, stdout=out_f, stderr=err_f, stdin=subprocess.DEVNULL,
                                    env=env, cwd=logs, start_new_session=True,
                                    preexec_fn=_child_setup(
                                        niceness_of(name, bool(self.exp["pipelined"])),
                                        self.rt_priority if name in self.rt_nodes else 0))
            self.children.append(Child(name, cmd, proc, out_path, err_path, (out_f, err_f)))

    # ------------------------------------------------------------ supervision
    def check_children(self, allow_exit: bool = False) -> None:
        """Raise if a process ended before the run did."""
        for c in self.children:
            rc = c.proc.poll()
            if rc is not None and not allow_exit:
                tail = c.stderr_tail()
                text = "\n  ".join(tail) if tail else "(no stderr output)"
                raise RunFailedError(f"node {c.name} (pid {c.pid}) exited with code {rc} during "
                                f"the run; its last stderr lines:\n  {text}")

    def expected_links(self) -> dict[str, tuple[int, set[str]]]:
        """Per loop topic: subscribers its publisher must match, started nodes not seen.

        The count is at least those that were started, and every subscription discovery shows
        on the topic (``nodes.discovery.discovered_subscribers``: a foreign subscriber
        must not stand in for a graph node, or sample 0 never reaches that node).
        """
        subs = set(self.graph)
        node = getattr(self, "node", None)
        out = {}
        for t in topics.DATA_TOPICS:
            names = {self.node_of(s) for s in t.subscribers if self.node_of(s) in subs}
            n = len(names)
            if self.external_plant and "plant_sim" in t.subscribers:
                n += 1
            if self.capture is not None and t in CAPTURE_TOPICS:
                n += 1
            unseen: set[str] = set()
            if node is not None:
                count, seen = discovered_subscribers(node, t.name)
                n, unseen = max(n, count), names - seen
            out[t.name] = (n, unseen)
        return out

    def unready(self) -> list[str]:
        """What the graph still lacks; empty when every link matched from both ends."""
        problems = []
        for name in self.graph:
            rep = self.reports.get(name)
            if rep is None:
                problems.append(f"{name}: no report on {topics.GRAPH_READY}")
            elif not rep.get("ready"):
                subs = [t for t, n in rep.get("subs", {}).items() if n < 1]
                pubs = rep.get("pubs", {})
                detail = (f"no publisher on {', '.join(subs)}" if subs else
                          "publishers short of subscribers: " + ", ".join(
                              f"{t} ({n})" for t, n in pubs.items()))
                problems.append(f"{name}: not ready ({detail})")
        for t, (want, unseen) in self.expected_links().items():
            if unseen:
                problems.append(f"{t}: no subscription of {', '.join(sorted(unseen))} "
                                "discovered yet")
            pub = self.node_of(topics.TOPICS_BY_NAME[t].publisher)
            rep = self.reports.get(pub)
            if rep is None or "pubs" not in rep:
                continue
            have = rep["pubs"].get(t, 0)
            if have < want:
                problems.append(f"{pub}: {t} matched {have} of {want} subscribers")
        return problems

    def execute(self) -> int:
        """Start, run, stop, summarise; the process exit code."""
        lock = DomainLock(self.args.domain_id if self.args.domain_id is not None else
                          (int(os.environ["ROS_DOMAIN_ID"])
                           if os.environ.get("ROS_DOMAIN_ID", "").isdigit() else None))
        self.domain = lock.domain
        prefix = package_prefix()
        env = self.child_env(self.domain)
        for name in self.graph:
            executable(prefix, name)
        logs = Path(tempfile.mkdtemp(prefix=f"neuro_mrac-{self.config.name}-"))
        if self.bag_path is not None:
            self.bag_path.parent.mkdir(parents=True, exist_ok=True)
        os.environ["ROS_DOMAIN_ID"] = str(self.domain)
        apply_discovery(os.environ, self.exp)
        old_handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def on_signal(signum: int, frame: Any) -> None:
            raise InterruptedRunError(signum)

        interrupted: InterruptedRunError | None = None
        t_begin = time.monotonic()
        self.t_start = self.t_done = None
        how: dict[str, str] = {}
        try:
            signal.signal(signal.SIGINT, on_signal)
            signal.signal(signal.SIGTERM, on_signal)
            self.start_children(prefix, env, logs)
            self._init_ros()
            self.wait_ready()
            self.send_start()
            self.follow()
            self.drain_capture()
        except RunFailedError as exc:
            self.failure = str(exc)
        except InterruptedRunError as exc:
            interrupted = exc
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)   # stopping must not be cut short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            grace = NORMAL_STOP_S if (self.failure is None and interrupted is None) \
                else DEATH_STOP_S
            if self.failure and self.progress:
                sys.stderr.write("\n")
            # After a failure the rest stop together: each node's flush may wait on a
            # dead peer, and run one after the other these waits would add up past 2 s.
            how = stop_in_order(self.children, grace,
                                STOP_ORDER if grace is NORMAL_STOP_S else FAILURE_STOP_ORDER)
            self._clean_killed_shm()
            self._shutdown_ros()
            lock.release()
        # Signals stay ignored until the summary is out: a Ctrl-C that comes as the run
        # ends must not cost the summary of a run that was already stopped.
        try:
            wall_total = time.monotonic() - t_begin
            summary = self.summarize(how, wall_total, logs, interrupted)
            text = json.dumps(_clean(summary), indent=2, sort_keys=True, default=str)
            if self.args.json == "-":
                print(text, flush=True)
            else:
                print(format_run_summary(summary), flush=True)
                if self.args.json:
                    Path(self.args.json).write_text(text + "\n")
        finally:
            for sig, handler in old_handlers.items():
                signal.signal(sig, handler)
        if self.failure or summary.get("failure"):
            print(f"neuro-mrac run: {self.failure or summary['failure']}", file=sys.stderr)
        elif not summary["ok"]:
            print("neuro-mrac run: not ok: " + "; ".join(summary["reasons"]), file=sys.stderr)
        if interrupted is not None:
            print("neuro-mrac run: interrupted; every process stopped", file=sys.stderr)
            return EXIT_INTERRUPTED if interrupted.signum == signal.SIGINT else EXIT_TERMINATED
        if summary["ok"]:
            import shutil
            shutil.rmtree(logs, ignore_errors=True)
            return EXIT_OK
        print(f"neuro-mrac run: process logs kept in {logs}", file=sys.stderr)
        return EXIT_FAILED

    # ------------------------------------------------------------ ROS side
    def _init_ros(self) -> None:
        import rclpy
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray, String

        from neuro_mrac.nodes.qos import qos_profile

        self._rclpy = rclpy
        self._ctx = rclpy.context.Context()
        rclpy.init(args=[], context=self._ctx, domain_id=self.domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("neuro_mrac_run", context=self._ctx, enable_rosout=False,
                                 start_parameter_services=False)
        self.node = node
        self._string, self._f64 = String, Float64MultiArray
        ready_qos = qos_profile(topics.READY_QOS)
        self.start_pub = node.create_publisher(String, GRAPH_START, ready_qos)
        self.control = [
            (node.create_subscription(String, topics.GRAPH_READY, lambda m: None, ready_qos),
             self._on_ready),
            (node.create_subscription(String, topics.GRAPH_STATUS, lambda m: None, ready_qos),
             self._on_status),
        ]
        self.data: list[tuple[Any, str]] = []
        if self.capture is not None:
            loop_qos = qos_profile(dict(topics.LOOP_QOS, depth=1000))
            for t in CAPTURE_TOPICS:
                sub = node.create_subscription(Float64MultiArray, t.name, lambda m: None,
                                               loop_qos, raw=True)
                self.data.append((sub, t.name))
        self._ws = _rclpy.WaitSet(len(self.control) + len(self.data), 0, 0, 0, 0, 0,
                                  self._ctx.handle)

    def _shutdown_ros(self) -> None:
        """Destroy the node and the context, waiting for it at most ROS_SHUTDOWN_S."""
        def shutdown() -> None:
            self._ws = None   # the wait set first: it holds the context
            node = getattr(self, "node", None)
            if node is not None:
                with contextlib.suppress(Exception):
                    node.destroy_node()
            ctx = getattr(self, "_ctx", None)
            if ctx is not None:
                with contextlib.suppress(Exception):
                    ctx.try_shutdown()

        worker = threading.Thread(target=shutdown, name="ros-shutdown", daemon=True)
        worker.start()
        worker.join(ROS_SHUTDOWN_S)
        if worker.is_alive():
            self.shutdown_stuck = True
            print(f"neuro-mrac run: the middleware did not shut down within {ROS_SHUTDOWN_S:g} "
                  "s; going on without it (every thread's stack follows)", file=sys.stderr,
                  flush=True)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)

    def spin_for(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for messages and take everything ready."""
        ws = self._ws
        ws.clear_entities()
        for sub, _ in self.control:
            ws.add_subscription(sub.handle)
        for sub, _ in self.data:
            ws.add_subscription(sub.handle)
        ws.wait(int(max(0.0, timeout_s) * 1e9))
        ready = ws.get_ready_entities("subscription")
        if not ready:
            return
        for sub, name in self.data:
            if sub.handle.pointer in ready:
                while (got := sub.handle.take_message(self._f64, True)) is not None:
                    self.capture.add(name, got[0])
        for sub, cb in self.control:
            if sub.handle.pointer in ready:
                while (got := sub.handle.take_message(self._string, False)) is not None:
                    with contextlib.suppress(ValueError, TypeError):
                        data = json.loads(got[0].data)
                        if isinstance(data, dict):
                            cb(data)

    def _on_ready(self, data: dict[str, Any]) -> None:
        name = data.get("node")
        if isinstance(name, str):
            self.reports[name.rsplit("/", 1)[-1]] = data

    def _on_status(self, data: dict[str, Any]) -> None:
        if self.status is None or data.get("done") or not self.status.get("done"):
            self.status = data

    def wait_ready(self) -> None:
        """Block until every link of the graph matched, or fail naming what is missing."""
        timeout = float(self.exp["ready_timeout"])
        deadline = time.monotonic() + timeout
        while True:
            self.check_children()
            missing = self.unready()
            if not missing:
                # each participant's own segment is mapped by now: remembered so it can
                # be removed if the process is killed
                self.shm = {c.name: shm_files_of(c.pid) for c in self.children}
                return
            if time.monotonic() > deadline:
                raise RunFailedError(f"graph not connected after {timeout:g} s: "
                                + "; ".join(missing))
            self.spin_for(0.05)

    def _clean_killed_shm(self) -> None:
        """Remove the segments of children that died by a signal (they never unlink)."""
        for c in self.children:
            if c.returncode is not None and c.returncode < 0:
                clean_shm(self.shm.get(c.name, set()))

    def send_start(self) -> None:
        """Tell the plant to publish y(0)."""
        msg = self._string()
        msg.data = json.dumps({"start": True, "samples": self.samples})
        self.cpu0 = {c.name: cpu_seconds(c.pid) for c in self.children}
        self.cpu0["orchestrator"] = time.process_time()
        self.start_pub.publish(msg)
        self.t_start = time.monotonic()
        print(f"neuro-mrac run: graph of {len(self.graph)} processes connected on ROS domain "
              f"{self.domain}; started ({self.samples} samples, {self.exp['mode']}"
              f"{', pipelined' if self.exp['pipelined'] else ''})", file=sys.stderr, flush=True)

    def follow(self) -> None:
        """Until the plant reports done: progress bar, death and stall detection."""
        stall_timeout = float(self.exp["stall_timeout"])
        last_k, last_change, last_draw = -1, time.monotonic(), 0.0
        while True:
            self.spin_for(0.05)
            self.check_children()
            now = time.monotonic()
            st = self.status
            if st is not None and st.get("k", -1) != last_k:
                last_k, last_change = st.get("k", -1), now
            if st is not None and st.get("done"):
                self.t_done = now
                # CPU of the run itself: what each process used between start and done
                cpu = {c.name: cpu_seconds(c.pid) for c in self.children}
                cpu["orchestrator"] = time.process_time()
                self.cpu = {n: (v - self.cpu0[n]) if v is not None and
                            self.cpu0.get(n) is not None else None for n, v in cpu.items()}
                if self.progress:
                    self._draw(st, final=True)
                return
            if now - last_change > stall_timeout:
                raise RunFailedError(self._stall_message(last_k, now - last_change))
            if self.progress and now - last_draw > 0.2 and st is not None:
                last_draw = now
                self._draw(st)

    def _stall_message(self, k: int, waited: float) -> str:
        where = f"sample {k}" if k >= 0 else "the start (no status from the plant)"
        lines = []
        for c in self.children:
            stalls = [ln for ln in c.stderr_tail(50) if "stalled" in ln]
            if stalls:
                lines.append(f"{c.name}: {stalls[-1]}")
        detail = ("\n  " + "\n  ".join(lines)) if lines else ""
        return f"the run made no progress for {waited:.1f} s at {where}{detail}"

    def _draw(self, st: dict[str, Any], final: bool = False) -> None:
        n = max(1, int(st.get("samples", self.samples)))
        k = int(st.get("k", 0)) + 1
        frac = min(1.0, k / n)
        width = 30
        bar = "#" * int(frac * width) + "." * (width - int(frac * width))
        rate = st.get("samples_per_s", 0.0)
        sys.stderr.write(f"\r[{bar}] {100 * frac:5.1f}%  {k}/{n}  {rate:7.0f} samples/s  "
                         f"misses {st.get('deadline_misses', 0)}")
        if final:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def drain_capture(self) -> None:
        """Give the live capture a moment to receive the last samples."""
        if self.capture is None:
            return
        produced = int(self.status.get("produced", self.samples)) if self.status else 0
        # every topic carries one message per sample, the prediction one fewer; the
        # off-path ones (the last J, say) may still be on their way when the plant is done
        want = {t.name: produced - (t is topics.IDENTIFIER_PREDICTION) for t in CAPTURE_TOPICS}
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            counts = self.capture.counts()
            if all(counts[name] >= n for name, n in want.items()):
                return
            self.spin_for(0.05)

    # ------------------------------------------------------------ summary
    def summarize(self, how: dict[str, str], wall_total: float, logs: Path,
                  interrupted: InterruptedRunError | None) -> dict[str, Any]:
        """Everything the run measured, as one JSON-able dict."""
        from neuro_mrac.core.loop import Trajectory

        stats = {c.name: c.stats() for c in self.children}
        st = self.status or {}
        node_failure = next((f"{name}: {(stats.get(name) or {})[key]}"
                             for name, key in NODE_FAILURE_KEYS
                             if (stats.get(name) or {}).get(key)), None)
        samples = int(st.get("produced", st.get("k", -1) + 1)) if st else 0
        plant_wall = float(st.get("wall_s", 0.0)) if st else 0.0
        out: dict[str, Any] = {
            "config": str(self.config.path), "name": self.config.name,
            "domain_id": self.domain, "mode": self.exp["mode"],
            "pipelined": bool(self.exp["pipelined"]), "seed": int(self.exp["seed"]),
            "samples": samples, "samples_expected": self.samples,
            "wall_s": plant_wall,
            "samples_per_s": samples / plant_wall if plant_wall > 0 else 0.0,
            "run_wall_s": wall_total,
            "deadline_misses": int(st.get("deadline_misses", 0)),
            "jitter": st.get("jitter"),
            "failure": self.failure or st.get("failure") or node_failure,
            "interrupted": interrupted is not None,
            "bag": str(self.bag_path) if self.bag_path else None,
            "logs": str(logs),
            "stopped_with": how,
            "pids": {c.name: c.pid for c in self.children},
            "cpu_s": getattr(self, "cpu", None),
            "rt_priority": {n: self.rt_priority for n in self.rt_nodes
                            if n in self.graph} if self.rt_priority else None,
        }
        # device transactions of plant_hw: latency per read/write, faults, reconnects
        out["plant_io"] = (stats.get(HARDWARE_PLANT) or {}).get("io")
        out["dropped_messages"] = {n: s["dropped"] for n, s in stats.items()
                                   if s and s.get("dropped")}
        recorded = (stats.get(RECORDER) or {}).get("recorded", {}) if self.record else {}
        recorded = {k.lstrip("/"): v for k, v in recorded.items()}
        per_topic = {}
        for t in topics.DATA_TOPICS:
            pub_stats = stats.get(self.node_of(t.publisher)) or {}
            per_topic[t.name] = {"published": (pub_stats.get("published") or {}).get(t.name),
                                 "recorded": recorded.get(t.name) if self.record else None}
            if self.capture is not None and t in CAPTURE_TOPICS:
                per_topic[t.name]["captured"] = self.capture.received[t.name]
        out["topics"] = per_topic
        out["node_stats"] = stats
        lost = [t for t, c in per_topic.items() if self.record and c["published"] is not None
                and (c["recorded"] or 0) < c["published"]]
        out["data_lost"] = lost
        # metrics from the recorded (or captured) trajectory
        metrics: dict[str, Any] | None = None
        source_name = None
        signals = None
        if samples > 0 and self.failure is None and interrupted is None:
            sources: list[tuple[str, TrajectorySource]] = []
            if self.record and self.bag_path is not None and BagSource.available():
                sources.append(("bag", BagSource(self.bag_path)))
            if self.capture is not None:
                sources.insert(0 if self.args.trajectory else len(sources),
                               ("live", self.capture))
            for name, src in sources:
                try:
                    signals = src.signals(samples)
                    source_name = name
                    break
                except (UsageError, OSError, ValueError) as exc:
                    out.setdefault("metrics_errors", []).append(f"{name}: {exc}")
        if signals is not None:
            traj = Trajectory(float(self.exp["sample_time"]), signals, samples, plant_wall,
                              out["failure"])
            # nodes never publish NaN: a NaN row is a sample that is not there
            metrics = traj.summary(missing="skip")
            out["gaps"] = signal_gaps(signals, samples)
            for key in ("wall_s", "samples_per_s", "failure", "samples"):
                metrics.pop(key, None)
            if self.args.trajectory:
                np.savez(self.args.trajectory, sample_time=float(self.exp["sample_time"]),
                         **{t.replace("/", "."): v for t, v in signals.items()})
        out["metrics"] = metrics
        out["metrics_source"] = source_name
        # The metric keys of `neuro-mrac sim` at the top level too: one summary shape.
        for key, value in (metrics or {}).items():
            out.setdefault(key, value)
        out["diverged"] = bool(node_failure or (metrics or {}).get("diverged"))
        out["resyncs"] = {n: s_["resynced"] for n, s_ in stats.items()
                          if s_ and (s_.get("resynced") or {}).get("count")}
        plant_stats = stats.get("plant_sim") or stats.get(HARDWARE_PLANT) or {}
        out["watchdog"] = watchdog_summary(plant_stats.get("watchdog"))
        out["deadline_miss_budget"] = float(self.exp["deadline_miss_budget"])
        out["reasons"] = self.reasons(out, st, node_failure, interrupted, lost, metrics)
        out["ok"] = not out["reasons"]
        return out

    def reasons(self, out: dict[str, Any], st: dict[str, Any], node_failure: str | None,
                interrupted: InterruptedRunError | None, lost: list[str],
                metrics: dict[str, Any] | None) -> list[str]:
        """Why the run is not ok, one sentence each (empty: it is)."""
        why: list[str] = []
        if self.failure:
            why.append(self.failure.split("\n", 1)[0])
        if st.get("failure"):
            why.append(f"plant_sim: {st['failure']}")
        if node_failure:
            why.append(f"diverged: {node_failure}")
        if interrupted is not None:
            why.append(f"interrupted ({interrupted})")
        if out["samples"] != self.samples:
            why.append(f"{out['samples']} of {self.samples} samples produced")
        for t in lost:
            c = out["topics"][t]
            why.append(f"data lost: {t} recorded {c['recorded'] or 0} of {c['published']} "
                       "published")
        misses, budget = out["deadline_misses"], out["deadline_miss_budget"]
        if self.exp["mode"] == "realtime" and misses > budget * max(out["samples"], 1):
            why.append(f"deadline misses: {misses} of {out['samples']} samples "
                       f"({100.0 * misses / max(out['samples'], 1):.2f} %), over the budget "
                       f"of {100.0 * budget:g} %")
        for node, r in out["resyncs"].items():
            largest = max((g["skipped"] for g in r.get("gaps", [])), default=0)
            why.append(f"{node} resynchronised {r['count']} time(s), skipping {r['skipped']} "
                       f"samples (largest gap {largest})")
        wd = out["watchdog"]
        # Lockstep: the plant steps only on a command, so a pause of the loop longer than
        # the watchdog (a loaded machine) changes no sample; it is reported, not a failure.
        if wd and wd["engagements"] and self.exp["mode"] == "realtime":
            why.append(f"watchdog engaged {wd['engagements']} time(s), safe_command applied "
                       f"for {wd['engaged_s']:.2f} s"
                       + (", still engaged at the end" if wd["engaged_at_end"] else ""))
        if metrics is None and not why:
            why.append("no metrics: " + ("; ".join(out.get("metrics_errors", []))
                                         or "no trajectory"))
        elif metrics is not None and metrics.get("diverged") and not node_failure:
            why.append("diverged: the plant output ran away")
        return why


def signal_gaps(signals: dict[str, np.ndarray], n: int, keep: int = 10
                ) -> dict[str, dict[str, Any]]:
    """Per topic, the samples with no message: how many, and the first ranges [from, to)."""
    out = {}
    for name, rows in signals.items():
        have = np.isfinite(rows).all(axis=1) if rows.ndim == 2 else np.isfinite(rows)
        if name == topics.IDENTIFIER_PREDICTION.name and len(have):
            have = have.copy()
            have[-1] = True     # the last sample's prediction is never made
        missing = np.flatnonzero(~have[:n])
        if not len(missing):
            continue
        breaks = np.flatnonzero(np.diff(missing) > 1)
        starts = np.concatenate(([missing[0]], missing[breaks + 1]))
        ends = np.concatenate((missing[breaks], [missing[-1]])) + 1
        out[name] = {"missing": int(len(missing)), "ranges": [
            [int(a), int(b)] for a, b in list(zip(starts, ends, strict=True))[:keep]]}
    return out


def watchdog_summary(wd: dict[str, Any] | None) -> dict[str, Any] | None:
    """The plant's watchdog: engagements, releases, seconds engaged, engaged at the end."""
    if not wd:
        return None
    events = wd.get("events") or []
    end_t = time.monotonic()   # an engagement still on counts until now (the run is over)
    engaged_s = sum((e["released_t"] if e.get("released_t") is not None else end_t)
                    - e["engaged_t"] for e in events if e.get("engaged_t") is not None)
    return {"engagements": int(wd.get("engagements", 0)),
            "released": sum(1 for e in events if e.get("released_t") is not None),
            "engaged_s": float(engaged_s),
            "engaged_at_end": bool(wd.get("engaged")), "events": events}


def format_run_summary(summary: dict[str, Any]) -> str:
    """The run's headline figures as text (the JSON holds everything)."""
    from neuro_mrac.simulate import format_summary

    dropped = sum(n for per_node in (summary.get("dropped_messages") or {}).values()
                  for per_topic in per_node.values() for n in per_topic.values())
    topics_ = summary.get("topics") or {}
    recorded = sum((c.get("recorded") or 0) for c in topics_.values())
    published = sum((c.get("published") or 0) for c in topics_.values())
    head = {"ok": summary.get("ok"), "samples": summary.get("samples"),
            "samples_per_s": summary.get("samples_per_s")}
    for key in ("rmse", "rmse_last_third", "max_abs_error_last_third",
                "identifier_rmse_last_third", "u_total_variation_per_s_last_third",
                "eq15_held_fraction"):
        if key in summary:
            head[key] = summary[key]
    io = summary.get("plant_io") or {}
    if io.get("read"):
        head["device_read_ms"] = f"p50 {io['read']['p50_ms']:.2f}, p99 {io['read']['p99_ms']:.2f}"
        head["device_write_ms"] = (f"p50 {io['write']['p50_ms']:.2f}, p99 "
                                   f"{io['write']['p99_ms']:.2f}")
    head.update(deadline_misses=summary.get("deadline_misses"), dropped_messages=dropped,
                messages_recorded=f"{recorded} of {published}" if summary.get("bag") else
                "not recorded", data_lost=", ".join(summary.get("data_lost") or []) or "none",
                failure=summary.get("failure"), bag=summary.get("bag"))
    gaps = summary.get("gaps") or {}
    if gaps:
        head["samples_missing"] = ", ".join(f"{t} {g['missing']}" for t, g in gaps.items())
    if summary.get("resyncs"):
        head["resyncs"] = ", ".join(f"{n} {r['count']} ({r['skipped']} samples skipped)"
                                    for n, r in summary["resyncs"].items())
    if not summary.get("ok"):
        head["reasons"] = "; ".join(summary.get("reasons") or []) or "unknown"
    return (f"neuro-mrac run {summary.get('config')} (seed {summary.get('seed')}, "
            f"{summary.get('mode')}{', pipelined' if summary.get('pipelined') else ''})\n"
            + format_summary(head))


def _clean(obj: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, NaN/Inf to null."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
