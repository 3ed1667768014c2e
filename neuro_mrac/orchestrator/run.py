"""One experiment as a node graph, phase by phase: start, handshake, go, supervise, stop, report.

Every node runs as its own process, started with exactly the command
``ros2 run neuro_mrac <exe>`` would run, in its own session. The run waits until
every link matched from both ends (``handshake``), sends ``graph/start``, follows
``graph/status`` with a progress bar, and stops everything at the end (SIGINT, then
SIGTERM, then SIGKILL, each with a timeout). A node that dies ends the run (exit 1)
with its name and last stderr lines; Ctrl-C stops everything (exit 130). The one
exception is a node killed by a signal (a crash), or hung, before its first report on
``graph/ready``: that is a middleware start-up failure, and the node is started again,
once (at most START_RESTARTS in a run), said on stderr at once and listed in the
summary's ``restarts``. A node that exits with a code of its own (2: bad parameters)
ends the run as any death does.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from neuro_mrac import registry, topics
from neuro_mrac.errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_TERMINATED
from neuro_mrac.orchestrator.capture import CAPTURE_TOPICS, LiveCapture
from neuro_mrac.orchestrator.children import (
    DEATH_STOP_S,
    FAILURE_STOP_ORDER,
    NORMAL_STOP_S,
    STOP_ORDER,
    Child,
    StallWatch,
    child_setup,
    cpu_seconds,
    stop_in_order,
)
from neuro_mrac.orchestrator.domains import DomainLock, apply_discovery
from neuro_mrac.orchestrator.handshake import unready
from neuro_mrac.orchestrator.lookup import executable, package_prefix
from neuro_mrac.orchestrator.plan import GraphPlan
from neuro_mrac.orchestrator.shm import clean_shm, shm_files_of
from neuro_mrac.orchestrator.summary import RunRecord, clean_json, format_run_summary, summarize
from neuro_mrac.orchestrator.supervisor import Supervisor

__all__ = ["GraphRun", "InterruptedRunError", "RunFailedError"]

# The handshake ends after ready_timeout without progress, or this many times it in all.
READY_TIMEOUT_CAP = 3.0
# A node whose main thread neither ran nor waited to run for this long before its first
# report is hung in its start-up. Seen here: the Fast DDS 3.2 deadlock of
# eProsima/Fast-DDS#6502 (a receive thread removing a peer's writer waits, in
# ResourceEvent::unregister_timer, for the event thread, which waits for the PDP mutex
# the receive thread holds; the main thread then blocks creating its next endpoint).
# A healthy start-up never blocks that long: its slowest wait, a shared-memory port lock
# left by a killed process, gives up after 2 s (eProsima/Fast-DDS#6117).
START_HANG_S = 8.0
START_RESTARTS = 2          # restarts of nodes in their start-up, per run (one per node)


class RunFailedError(Exception):
    """The run cannot go on; the message says why (names the node when one is to blame)."""


class InterruptedRunError(Exception):
    """SIGINT or SIGTERM reached the orchestrator."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@dataclass
class GraphRun:
    """One run of the graph a :class:`GraphPlan` describes: its processes and its outcome."""

    plan: GraphPlan
    children: list[Child] = field(default_factory=list)
    failure: str | None = None
    shm: dict[str, set[str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.restarts: list[dict[str, Any]] = []
        self._stalls = StallWatch()
        self.capture = (LiveCapture(self.plan.samples, self.plan.sizes)
                        if self.plan.live_capture else None)
        self.supervisor = Supervisor(self.capture, self.plan.exp)
        self.domain = -1
        self.t_start: float | None = None
        self.t_done: float | None = None
        self.cpu0: dict[str, float | None] = {}
        self.cpu: dict[str, float | None] | None = None

    @property
    def shutdown_stuck(self) -> bool:
        """The bounded middleware shutdown timed out (the middleware still runs)."""
        return self.supervisor.shutdown_stuck

    def execute(self) -> int:
        """Start, run, stop, summarise; the process exit code."""
        plan = self.plan
        lock = DomainLock(plan.args.domain_id if plan.args.domain_id is not None else
                          (int(os.environ["ROS_DOMAIN_ID"])
                           if os.environ.get("ROS_DOMAIN_ID", "").isdigit() else None))
        self.domain = lock.domain
        prefix = package_prefix()
        env = plan.child_env(self.domain)
        for name, _ in plan.processes:
            executable(prefix, name)
        logs = Path(tempfile.mkdtemp(prefix=f"neuro_mrac-{plan.config.name}-"))
        if plan.bag_path is not None:
            plan.bag_path.parent.mkdir(parents=True, exist_ok=True)
        os.environ["ROS_DOMAIN_ID"] = str(self.domain)
        apply_discovery(os.environ, plan.exp)
        old_handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def on_signal(signum: int, frame: Any) -> None:
            raise InterruptedRunError(signum)

        interrupted: InterruptedRunError | None = None
        t_begin = time.monotonic()
        how: dict[str, str] = {}
        try:
            signal.signal(signal.SIGINT, on_signal)
            signal.signal(signal.SIGTERM, on_signal)
            self.start(prefix, env, logs)
            self.supervisor.open(self.domain)
            self.wait_ready()
            self.bring_up()
            self.go()
            self.supervise()
            self.bring_down()
            self.drain_capture()
        except RunFailedError as exc:
            self.failure = str(exc)
            # said at once: stopping takes up to DEATH_STOP_S, the summary comes after
            print(f"neuro-mrac run: stopping the graph: {self.failure.splitlines()[0]}",
                  file=sys.stderr, flush=True)
        except InterruptedRunError as exc:
            interrupted = exc
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)   # stopping must not be cut short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            t_stop = time.monotonic()
            how = self.stop(self.failure is None and interrupted is None)
            stop_s = time.monotonic() - t_stop
            lock.release()
        # Signals stay ignored until the summary is out: a Ctrl-C that comes as the run
        # ends must not cost the summary of a run that was already stopped.
        try:
            summary = self.report(RunRecord(
                plan, self.domain, self.children, self.supervisor.status, self.failure,
                str(interrupted) if interrupted is not None else None, how, stop_s,
                time.monotonic() - t_begin, logs, self.cpu, self.capture, self.restarts,
                self.supervisor.events, self.supervisor.params))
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
            shutil.rmtree(logs, ignore_errors=True)
            return EXIT_OK
        print(f"neuro-mrac run: process logs kept in {logs}", file=sys.stderr)
        return EXIT_FAILED

    # ------------------------------------------------------------ start
    def start(self, prefix: Path, env: dict[str, str], logs: Path) -> None:
        """Start every process of the graph, each in its own session."""
        self._env, self._logs = env, logs
        for name, hosts in self.plan.processes:
            self.children.append(self._spawn(name, self.plan.node_command(prefix, name),
                                             hosts))

    def _spawn(self, name: str, cmd: list[str], hosts: tuple[str, ...]) -> Child:
        logs = self._logs
        out_path, err_path = logs / f"{name}.out", logs / f"{name}.err"
        out_f, err_f = open(out_path, "wb"), open(err_path, "wb")  # noqa: SIM115
        # cwd: the run's log directory, never the caller's (a source tree there must
        # not stand in for the installed package; the launchers' -P ensures it too)
        proc = subprocess.Popen(cmd, stdout=out_f, stderr=err_f, stdin=subprocess.DEVNULL,
                                env=self._env, cwd=logs, start_new_session=True,
                                preexec_fn=child_setup(*self.plan.scheduling(name)))
        return Child(name, cmd, proc, out_path, err_path, (out_f, err_f),
                     nodes=hosts if hosts != (name,) else ())

    def check_start_up(self, elapsed: float) -> None:
        """Restart (bounded) a node that died or hung before its first report, then check.

        Before that report the node has sent nothing the run depends on, so a second
        start changes nothing but the time the handshake takes.
        """
        now = time.monotonic()
        for i, c in enumerate(self.children):
            if any(n in self.supervisor.reports for n in c.hosts):
                continue
            rc = c.proc.poll()
            blocked = self._stalls.blocked_s(c.pid, now) if rc is None else 0.0
            if rc is not None and rc < 0:   # a signal; an exit code of its own is its answer
                why = f"it exited with code {rc} before its first report"
            elif blocked >= START_HANG_S:
                why = (f"its main thread made no progress for {blocked:.1f} s in its "
                       "start-up")
            else:
                continue
            if len(self.restarts) >= START_RESTARTS or \
                    any(r["node"] == c.name for r in self.restarts):
                if rc is None:
                    raise RunFailedError(f"{c.label} (pid {c.pid}): {why}; not restarted "
                                         f"again (once per node, {START_RESTARTS} in a run)")
                break   # check_children names it
            self.children[i] = self._restart(c, why, elapsed)
        self.check_children()

    def _restart(self, c: Child, why: str, elapsed: float) -> Child:
        """Kill ``c`` (its segments removed), keep its logs, start it again."""
        shm = shm_files_of(c.pid)
        c.signal(signal.SIGKILL)
        try:
            rc = c.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            raise RunFailedError(f"node {c.name} (pid {c.pid}): {why}, and it did not end "
                                 "within 10 s of SIGKILL to be restarted") from None
        clean_shm(shm)
        tail = c.stderr_tail(1)
        for f in c.files:
            f.close()
        attempt = sum(r["node"] == c.name for r in self.restarts) + 1
        for path in (c.out_path, c.err_path):
            path.rename(path.with_name(f"{c.name}.{attempt}{path.suffix}"))
        self.restarts.append({"node": c.name, "reason": why, "pid": c.pid, "returncode": rc,
                              "after_s": round(elapsed, 2), "stderr": tail[0] if tail else None})
        print(f"neuro-mrac run: restarting {c.name}: {why} (a middleware start-up failure; "
              f"restart {len(self.restarts)} of at most {START_RESTARTS})",
              file=sys.stderr, flush=True)
        return self._spawn(c.name, c.cmd, c.hosts)

    def check_children(self) -> None:
        """Raise if a process ended before the run did."""
        for c in self.children:
            rc = c.proc.poll()
            if rc is not None:
                tail = c.stderr_tail()
                text = "\n  ".join(tail) if tail else "(no stderr output)"
                raise RunFailedError(f"{c.label} (pid {c.pid}) exited with code {rc} during "
                                     f"the run; its last stderr lines:\n  {text}")

    # ------------------------------------------------------------ handshake
    def wait_ready(self) -> None:
        """Block until every link of the graph matched, or fail naming what is missing.

        ``ready_timeout`` bounds the time without progress (a node's first report, a
        link matching), up to READY_TIMEOUT_CAP times it in all: on a loaded host six
        interpreters starting at once took 7-19 s to connect, still progressing, while a
        link that never matches stops changing what is missing.
        """
        timeout = float(self.plan.exp["ready_timeout"])
        start = last_change = time.monotonic()
        before: list[str] | None = None
        while True:
            self.check_start_up(time.monotonic() - start)
            missing = unready(self.plan, self.supervisor)
            if not missing:
                # each participant's own segment is mapped by now: remembered so it can
                # be removed if the process is killed
                self.shm = {c.name: shm_files_of(c.pid) for c in self.children}
                return
            now = time.monotonic()
            if missing != before:
                before, last_change = missing, now
            if now - last_change > timeout or now - start > READY_TIMEOUT_CAP * timeout:
                raise RunFailedError(f"graph not connected after {now - start:.1f} s "
                                     f"({now - last_change:.1f} s without progress): "
                                     + "; ".join(missing))
            self.supervisor.spin_for(0.05)

    # ------------------------------------------------------------ lifecycle
    def bring_up(self) -> None:
        """plant_hw is a managed node: configure (it opens the device), then activate.

        Each transition is bounded by ``ready_timeout``; a refusal fails the run with the
        node's own reason (its graph/ready report carries a failed configure's error).
        """
        if not self.plan.hardware_plant:
            return
        name = registry.HARDWARE_PLANT
        timeout = float(self.plan.exp["ready_timeout"])
        client = self.supervisor.lifecycle(name)
        if not client.available(timeout):
            raise RunFailedError(f"{name}: no lifecycle services within {timeout:g} s")
        for transition in ("configure", "activate"):
            self.check_children()
            ok = client.change(transition, timeout)
            if ok:
                continue
            why = None
            for _ in range(20):    # the report with the reason may trail the answer
                self.supervisor.spin_for(0.05)
                why = (self.supervisor.reports.get(name) or {}).get("error")
                if why:
                    break
            raise RunFailedError(f"{name}: {transition} "
                                 + ("failed" if ok is False else
                                    f"not answered within {timeout:g} s")
                                 + (f": {why}" if why else ""))

    def bring_down(self) -> None:
        """The run is done: deactivate plant_hw (the safe state, again), best effort."""
        if self.plan.hardware_plant:
            self.supervisor.lifecycle(registry.HARDWARE_PLANT).change("deactivate", 2.0)

    def go(self) -> None:
        """Tell the plant to publish y(0)."""
        plan = self.plan
        self.cpu0 = {c.name: cpu_seconds(c.pid) for c in self.children}
        self.cpu0["orchestrator"] = time.process_time()
        self.supervisor.send_start(plan.samples)
        self.t_start = time.monotonic()
        where = (f"{len(plan.graph)} processes" if not plan.composed else
                 f"{len(plan.graph)} nodes in {len(plan.processes)} process"
                 + ("es" if len(plan.processes) > 1 else ""))
        print(f"neuro-mrac run: graph of {where} connected on ROS domain "
              f"{self.domain}; started ({plan.samples} samples, {plan.exp['mode']}"
              f"{', pipelined' if plan.pipelined else ''})", file=sys.stderr, flush=True)

    # ------------------------------------------------------------ supervise
    def supervise(self) -> None:
        """Until the plant reports done: progress bar, death and stall detection."""
        stall_timeout = float(self.plan.exp["stall_timeout"])
        last_k, last_change, last_draw = -1, time.monotonic(), 0.0
        while True:
            self.supervisor.spin_for(0.05)
            self.check_children()
            now = time.monotonic()
            st = self.supervisor.status
            if st is not None and st.get("k", -1) != last_k:
                last_k, last_change = st.get("k", -1), now
            if st is not None and st.get("done"):
                self.t_done = now
                # CPU of the run itself: what each process used between start and done
                cpu = {c.name: cpu_seconds(c.pid) for c in self.children}
                cpu["orchestrator"] = time.process_time()
                self.cpu = {n: (v - self.cpu0[n]) if v is not None and
                            self.cpu0.get(n) is not None else None for n, v in cpu.items()}
                if self.plan.progress:
                    self._draw(st, final=True)
                return
            if now - last_change > stall_timeout:
                raise RunFailedError(self._stall_message(last_k, now - last_change))
            if self.plan.progress and now - last_draw > 0.2 and st is not None:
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
        n = max(1, int(st.get("samples", self.plan.samples)))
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
        status = self.supervisor.status
        produced = int(status.get("produced", self.plan.samples)) if status else 0
        # every topic carries one message per sample, the prediction one fewer; the
        # off-path ones (the last J, say) may still be on their way when the plant is done
        want = {t.name: produced - (t is topics.IDENTIFIER_PREDICTION) for t in CAPTURE_TOPICS}
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            counts = self.capture.counts()
            if all(counts[name] >= n for name, n in want.items()):
                return
            self.supervisor.spin_for(0.05)

    # ------------------------------------------------------------ stop
    def stop(self, normal: bool) -> dict[str, str]:
        """Stop every process in order, clean up after killed ones, leave the domain."""
        if self.failure and self.plan.progress:
            sys.stderr.write("\n")
        # After a failure the rest stop together: each node's flush may wait on a
        # dead peer, and run one after the other these waits would add up past 2 s.
        how = stop_in_order(self.children, NORMAL_STOP_S if normal else DEATH_STOP_S,
                            STOP_ORDER if normal else FAILURE_STOP_ORDER)
        # the segments of children that died by a signal (they never unlink them)
        for c in self.children:
            if c.returncode is not None and c.returncode < 0:
                clean_shm(self.shm.get(c.name, set()))
        self.supervisor.shutdown()
        return how

    # ------------------------------------------------------------ report
    def report(self, record: RunRecord) -> dict[str, Any]:
        """Summarise the stopped run and print it (text, or JSON with ``--json -``)."""
        summary = summarize(record)
        text = json.dumps(clean_json(summary), indent=2, sort_keys=True, default=str)
        if self.plan.args.json == "-":
            print(text, flush=True)
        else:
            print(format_run_summary(summary), flush=True)
            if self.plan.args.json:
                Path(self.plan.args.json).write_text(text + "\n")
        return summary
