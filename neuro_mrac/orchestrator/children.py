"""The graph's processes: one ``Child`` each, its scheduling, its CPU time, and stopping.

Every node runs in its own session, so a signal reaches it (and only it) through
its process group; stopping is SIGINT, then SIGTERM, then SIGKILL, each with a
timeout, group by group in ``STOP_ORDER``.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from neuro_mrac import registry, topics
from neuro_mrac.nodes.process import STATS_PREFIX
from neuro_mrac.orchestrator.shm import clean_shm, shm_files_of

__all__ = ["Child", "DEATH_STOP_S", "FAILURE_STOP_ORDER", "NORMAL_STOP_S", "STOP_ORDER",
           "StallWatch", "child_setup", "cpu_seconds", "main_thread_run", "niceness_of",
           "rt_permitted", "stop_children", "stop_in_order"]

DEATH_STOP_S = (1.0, 0.5)       # SIGINT, SIGTERM grace after a failure (the run ends < 2 s)
NORMAL_STOP_S = (4.0, 1.0)      # the recorder drains up to 2 s on SIGINT

# Stop order: what drives the actuator first, so the plant never sees a command after
# it stopped; the recorder last, so it records the plant's safe-stop report.
_ACTUATOR_DRIVER = (topics.PLANT_COMMAND.publisher,)
STOP_ORDER = (_ACTUATOR_DRIVER, registry.LOOP_NODES + (registry.HARDWARE_PLANT,),
              (registry.RECORDER,))
FAILURE_STOP_ORDER = (_ACTUATOR_DRIVER,
                      registry.LOOP_NODES + (registry.HARDWARE_PLANT, registry.RECORDER))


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
    nodes: tuple[str, ...] = ()     # a container's hosted nodes (empty: the node ``name``)

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def hosts(self) -> tuple[str, ...]:
        """The graph nodes this process runs."""
        return self.nodes or (self.name,)

    @property
    def label(self) -> str:
        """How messages name the process: ``node NAME``, or the container and its nodes."""
        return (f"{self.name} of {', '.join(self.nodes)}" if self.nodes
                else f"node {self.name}")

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

    def stats(self) -> dict[str, dict[str, Any] | None]:
        """Per node it runs, its last ``NEURO_MRAC_STATS`` line, parsed (None: no line).

        A container prints one line per hosted node and one of its own (under its name).
        """
        found: dict[str, dict[str, Any] | None] = {n: None for n in self.hosts}
        try:
            text = self.out_path.read_text(errors="replace")
        except OSError:
            return found
        for line in text.splitlines():
            if line.startswith(STATS_PREFIX):
                with contextlib.suppress(ValueError):
                    one = json.loads(line[len(STATS_PREFIX):])
                    name = one.get("node") if isinstance(one, dict) else None
                    found[name if self.nodes and isinstance(name, str) else self.name] = one
        return found


def child_setup(niceness: int, rt_priority: int) -> Callable[[], None]:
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
    next sample waits for (``registry.favoured_nodes``: plant, controller, and unless
    pipelined the identifier and sensitivity branch that delivers J(k-1)) could get a
    core first. ``NEURO_MRAC_NICE=N`` raises the others' niceness by N (no privilege
    needed).
    """
    env = os.environ.get("NEURO_MRAC_NICE", "")
    if not env.isdigit() or int(env) == 0:
        return 0   # off by default: no measurable gain here, and a starved recorder lags
    return 0 if name in registry.favoured_nodes(pipelined) else int(env)


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time a live process used so far."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def main_thread_run(pid: int) -> tuple[int, int] | None:
    """(ns on a CPU, ns waiting for one) of a process's main thread, or None if unknown.

    Both stand still only while the thread is not runnable at all: blocked (a lock, a
    wait) or stopped. A thread starved of CPU on a busy host still waits in the run
    queue, and that time counts.
    """
    try:
        with open(f"/proc/{pid}/task/{pid}/schedstat") as f:
            on_cpu, waiting = f.read().split()[:2]
        return int(on_cpu), int(waiting)
    except (OSError, ValueError):
        return None


class StallWatch:
    """How long each process's main thread has been neither running nor runnable."""

    def __init__(self) -> None:
        self._seen: dict[int, tuple[tuple[int, int], float]] = {}

    def blocked_s(self, pid: int, now: float) -> float:
        """Seconds since ``pid``'s main thread last ran or waited to run (0: unknown)."""
        run = main_thread_run(pid)
        if run is None:
            return 0.0
        last = self._seen.get(pid)
        if last is None or last[0] != run:
            self._seen[pid] = (run, now)
            return 0.0
        return now - last[1]


def stop_children(children: list[Child], grace: tuple[float, float]) -> dict[str, str]:
    """SIGINT every process group, then SIGTERM, then SIGKILL; return how each ended."""
    how: dict[str, str] = {}
    steps = ((signal.SIGINT, grace[0]), (signal.SIGTERM, grace[1]))
    for signum, wait_s in steps:
        alive = [c for c in children if c.alive()]
        for c in alive:
            c.signal(signum)
            how.update(dict.fromkeys(c.hosts, signal.Signals(signum).name))
        deadline = time.monotonic() + wait_s
        while any(c.alive() for c in alive) and time.monotonic() < deadline:
            time.sleep(0.01)
    # every straggler is killed before any is waited for: beside another test suite a
    # failure stop spent 0.83 s killing and reaping two nodes one after the other
    killed = [(c, shm_files_of(c.pid)) for c in children if c.alive()]
    for c, _ in killed:
        c.signal(signal.SIGKILL)
        c.killed = True
        how.update(dict.fromkeys(c.hosts, "SIGKILL"))
    deadline = time.monotonic() + 2.0
    for c, shm in killed:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        clean_shm(shm)
    for c in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.returncode = c.proc.wait(timeout=1.0)
        for f in c.files:
            with contextlib.suppress(OSError):
                f.close()
    return how


def stop_in_order(children: list[Child], grace: tuple[float, float],
                  order: tuple[tuple[str, ...], ...] = STOP_ORDER) -> dict[str, str]:
    """:func:`stop_children` group by group in ``order`` (each group fully first)."""
    how: dict[str, str] = {}
    done: set[str] = set()
    for group in order:
        batch = [c for c in children if set(c.hosts) & set(group) and c.name not in done]
        if batch:
            how.update(stop_children(batch, grace))
            done.update(c.name for c in batch)
    rest = [c for c in children if c.name not in done]
    if rest:
        how.update(stop_children(rest, grace))
    return how
