"""What a start-up campaign runs in: core dumps, load, a private ``/dev/shm``, stacks.

``bench/startup_harness.py`` uses these; they hold no knowledge of the package.

* :class:`CoreDumps` turns core dumps on for this process and its children
  (``RLIMIT_CORE`` unlimited) and points ``/proc/sys/kernel/core_pattern`` at a
  directory of the campaign's own, putting the old pattern back on exit (root only).
* :class:`Load` keeps cores busy with spinning processes at the harness's own
  niceness, so the starts under test compete with them as equals, and samples the
  host's busy fraction from ``/proc/stat`` for the summary.
* :class:`ShmNamespace` is a mount namespace with an empty tmpfs on ``/dev/shm``:
  processes started through it see no segment of any earlier start.
* :func:`native_stacks` (gdb on a live process or on a core) and :func:`signature`
  (the frames that name a crash) read what a failed start left.
"""

from __future__ import annotations

import contextlib
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

__all__ = ["CORE_SIGNALS", "CoreDumps", "Load", "ShmNamespace", "core_of", "native_stacks",
           "signature"]

CORE_PATTERN = Path("/proc/sys/kernel/core_pattern")
CORE_SIGNALS = (signal.SIGSEGV, signal.SIGABRT, signal.SIGBUS, signal.SIGFPE, signal.SIGILL)


class CoreDumps:
    """Core dumps on, into ``directory`` (``core.<comm>.<pid>.<time>``), while in use."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.old_pattern: str | None = None
        self.enabled = False

    def __enter__(self) -> CoreDumps:
        self.directory.mkdir(parents=True, exist_ok=True)
        resource.setrlimit(resource.RLIMIT_CORE, (resource.RLIM_INFINITY,
                                                  resource.RLIM_INFINITY))
        try:
            self.old_pattern = CORE_PATTERN.read_text().rstrip("\n")
            CORE_PATTERN.write_text(f"{self.directory}/core.%e.%p.%t\n")
            self.enabled = True
        except OSError as exc:   # not root: cores go where the host's pattern says
            print(f"startup harness: core_pattern left as it is ({exc})", file=sys.stderr)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled and self.old_pattern is not None:
            CORE_PATTERN.write_text(self.old_pattern + "\n")
            self.enabled = False


def core_of(directory: Path, pid: int, wait_s: float = 5.0) -> Path | None:
    """The core file process ``pid`` left in ``directory`` (waited for while it is written)."""
    deadline = time.monotonic() + wait_s
    while True:
        found = sorted(directory.glob(f"core.*.{pid}.*"))
        if found:
            size = -1
            while found[0].stat().st_size != size and time.monotonic() < deadline:
                size = found[0].stat().st_size
                time.sleep(0.2)
            return found[0]
        if time.monotonic() > deadline:
            return None
        time.sleep(0.1)


def native_stacks(*, pid: int | None = None, core: Path | None = None,
                  timeout_s: float = 120.0) -> str:
    """Every thread's native stack (gdb ``thread apply all bt``), of a live ``pid`` or a core."""
    if shutil.which("gdb") is None:
        return "(gdb not installed)"
    cmd = ["gdb", "-nx", "-batch", "-ex", "set pagination off", "-ex", "thread apply all bt"]
    if core is not None:
        cmd += [sys.executable, str(core)]
    else:
        cmd += ["-p", str(pid)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                             errors="replace")
    except subprocess.TimeoutExpired:
        return f"(gdb did not finish within {timeout_s:g} s)"
    keep = [ln for ln in out.stdout.splitlines()
            if ln.startswith(("Thread ", "#", "Program terminated", "[Current thread"))]
    return "\n".join(keep) or out.stderr[-2000:]


_FRAME = re.compile(r"^#\d+\s+(?:0x[0-9a-f]+ in )?(.+?)(?: \(.*)?$")
_BORING = ("__pthread", "pthread_", "futex", "__futex", "syscall", "raise", "abort",
           "__GI_", "??", "_Py", "Py", "method_vectorcall", "cfunction", "_PyEval", "std::",
           "__lll", "lll_", "___pthread", "do_futex", "__new_sem", "<signal", "sem_",
           "__libc", "start_thread", "clone", "void* eprosima::thread::ThreadProxy")
# Where an idle middleware thread waits: not evidence of a hang.
_IDLE = ("WaitSetImpl::wait", "UDPChannelResource::Receive", "Port::wait_pop",
         "TypeLookupReplyListener::process_reply", "TypeLookupRequestListener::process_requests",
         "FlowControllerImpl", "ResourceEvent::event_service", "SharedMemWatchdog",
         "spdlog::", "blas_thread_server", "ust_listener_thread", "Listener::pop",
         "SharedMemChannelResource::Receive", "periodic_worker")


def _name(frame: str) -> str:
    """``Class::method`` of a gdb frame, template arguments and parameters dropped."""
    while re.search(r"<[^<>]*>", frame):
        frame = re.sub(r"<[^<>]*>", "", frame)
    return "::".join(re.sub(r"\(.*", "", frame).split("::")[-2:])


def _frames(block: str) -> list[str]:
    out = []
    for line in block.splitlines():
        m = _FRAME.match(line)
        if m and not m.group(1).startswith(_BORING) and \
                not m.group(1).startswith(("void std::", "std::")):
            out.append(_name(m.group(1)))
    return out


def signature(stacks: str, depth: int = 3) -> str:
    """The frames that name a crash or a hang, short.

    A core: the first ``depth`` informative frames of the thread that crashed, below its
    signal handler. A live (hung) process: the main thread's, then the first frame of
    every other thread that waits anywhere but where an idle middleware thread waits.
    """
    threads = re.split(r"^(?=Thread \d+ )", stacks, flags=re.M)
    threads = [t for t in threads if t.startswith("Thread ")]
    m = re.search(r"\[Current thread is (\d+)", stacks)
    if m or "Program terminated" in stacks:   # a core
        pick = next((t for t in threads if m and t.startswith(f"Thread {m.group(1)} ")),
                    threads[0] if threads else stacks)
        if "<signal handler called>" in pick:
            pick = pick.split("<signal handler called>", 1)[1]
        return " < ".join(_frames(pick)[:depth]) or "(no frames)"
    main = next((t for t in threads if t.startswith("Thread 1 ")), "")
    parts = [" < ".join(_frames(main)[:depth])]
    for t in threads:
        frames = _frames(t)
        if t is not main and frames and not any(idle in frames[0] for idle in _IDLE):
            parts.append(frames[0])
    return " | ".join(p for p in parts if p) or "(no frames)"


class Load:
    """``n`` spinning processes (the harness's niceness) and the host's busy fraction."""

    SPIN = "while True:\n    pass\n"

    def __init__(self, n: int) -> None:
        self.n = n
        self.procs: list[subprocess.Popen] = []
        self.samples: list[float] = []      # busy fraction of all cores, once a second
        self.loadavg: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def __enter__(self) -> Load:
        self.procs = [subprocess.Popen([sys.executable, "-c", self.SPIN],
                                       stdin=subprocess.DEVNULL) for _ in range(self.n)]
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()
        self._thread.join(5)

    @staticmethod
    def _cpu() -> tuple[int, int]:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
        idle = fields[3] + fields[4]
        return sum(fields), idle

    def _sample(self) -> None:
        total0, idle0 = self._cpu()
        while not self._stop.wait(1.0):
            total, idle = self._cpu()
            if total > total0:
                self.samples.append(1.0 - (idle - idle0) / (total - total0))
            total0, idle0 = total, idle
            self.loadavg.append(os.getloadavg()[0])

    def figures(self) -> dict[str, float | int]:
        """Busy fraction (mean, 5th percentile) and 1-min load average (mean, max)."""
        busy = sorted(self.samples) or [0.0]
        loads = self.loadavg or [0.0]
        return {"spinners": self.n, "busy_mean": round(sum(busy) / len(busy), 3),
                "busy_p5": round(busy[len(busy) // 20], 3),
                "loadavg_mean": round(sum(loads) / len(loads), 2),
                "loadavg_max": round(max(loads), 2), "seconds": len(self.samples)}


class ShmNamespace:
    """A mount namespace whose ``/dev/shm`` is a fresh, empty tmpfs (root only).

    A holder process keeps the namespace alive; ``wrap(cmd)`` runs ``cmd`` inside it
    (``nsenter`` execs, so the pid is the command's). Closing it frees the tmpfs with
    every segment left there.
    """

    HOLD = ("mount -t tmpfs -o size=512m,mode=1777 neuro_mrac_shm /dev/shm && "
            "echo ready && exec sleep 100000")

    def __init__(self) -> None:
        self.holder = subprocess.Popen(
            ["unshare", "--mount", "--propagation", "private", "sh", "-c", self.HOLD],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.holder.stdout.readline().strip() if self.holder.stdout else ""
        if line != "ready":
            err = self.holder.stderr.read() if self.holder.stderr else ""
            self.holder.kill()
            raise RuntimeError(f"no private /dev/shm (unshare/mount as root): {err.strip()}")

    def wrap(self, cmd: list[str]) -> list[str]:
        """``cmd`` run inside the namespace."""
        return ["nsenter", "-t", str(self.holder.pid), "-m", "--", *cmd]

    def close(self) -> None:
        """End the namespace (its tmpfs goes with its last process)."""
        with contextlib.suppress(ProcessLookupError):
            self.holder.kill()
        self.holder.wait()
