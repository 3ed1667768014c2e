"""Start nodes, or the graph, thousands of times under load; name every start that is not clean.

Opt-in, not part of pytest; run it as root (core pattern, private ``/dev/shm``), under
``nice`` so the campaign does not starve other work more than it must: its load
spinners run at the same niceness as the starts, so the starts see both cores busy.

    nice -n 19 .venv/bin/python bench/startup_harness.py knob --starts 2000 --load 2
    nice -n 19 .venv/bin/python bench/startup_harness.py graph --starts 2100 --load 2 \\
        --shm round
    nice -n 19 .venv/bin/python bench/startup_harness.py signal --starts 2000 --load 2 \\
        --env FASTDDS_BUILTIN_TRANSPORTS=UDPv4

Scenarios (a start is one node process):

* ``knob``: the six loop nodes at once on one domain, each given ``-p no_such_knob:=1``;
  clean = exit 2 with one stderr line naming the parameter (the start of a node that
  creates its participant and is refused at once);
* ``signal``: the six loop nodes at once with a valid config, each stopped by SIGINT or
  SIGTERM at a random moment 0-``--signal-window`` s after its imports; clean = exit 0,
  no traceback, gone within ``--timeout``;
* ``graph``: ``neuro-mrac run config/example1.yaml --duration 0.05`` (six nodes and the
  recorder, seven starts a run); clean = exit 0 with a summary that is ok. A node the
  orchestrator started again (it died or hung before its first report) is one more
  start, named "restarted by the orchestrator" with its reason and the stacks taken
  while it hung (``--node-hang``); nodes a normal stop had to SIGTERM or SIGKILL are
  counted under ``hard_stops``.

Variants: ``--stagger S`` (seconds between the starts of a round), ``--env
FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (shared memory off), ``--shm round`` (a fresh,
empty ``/dev/shm`` per round) or ``--shm campaign`` (one private ``/dev/shm`` for the
campaign), ``--debris`` (before each round a node of the same domain is SIGKILLed
during its start-up, its segments left behind; with ``--shm campaign`` they pile up).

``--build COMMIT`` runs a fixed commit's install (``bench/baseline.py``: exported and
installed once, cached) instead of this tree's, so a campaign before a change and one
after it each run one fixed version, whatever the working tree holds meanwhile.

Every non-clean start is recorded with what it left: exit code or signal, its stderr
(``PYTHONFAULTHANDLER=1``: the Python stack of a crash), the native stacks of its
core (``ulimit -c unlimited``, a core pattern of the campaign's own, the old one put
back at the end) or, for a start that hangs, of the live process (gdb), then SIGABRT
for its Python stack and core. The summary (``summary.json`` and stdout) names every
failed start; each start's duration is kept for the timing distributions.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline import Build, build, current  # noqa: E402 - bench/ is no package
from startup_env import (  # noqa: E402
    CORE_SIGNALS,
    CoreDumps,
    Load,
    ShmNamespace,
    core_of,
    native_stacks,
    signature,
)

from neuro_mrac import registry  # noqa: E402
from neuro_mrac.orchestrator.children import StallWatch  # noqa: E402
from neuro_mrac.orchestrator.domains import DomainLock  # noqa: E402

HARNESS_DOMAINS = range(1, 50)      # the orchestrator picks 50-99, the tests 100-229
LOOP = registry.LOOP_NODES
SIGNAL_SCRIPT = ("import sys; import {module} as m; print('IMPORTED', flush=True); "
                 "m.main(['{exe}', '--ros-args', '--params-file', sys.argv[1]])")


class Campaign:
    """The starts of one scenario and variant, their outcomes, and the failures' evidence."""

    def __init__(self, args: argparse.Namespace, out: Path, build: Build) -> None:
        self.args = args
        self.build = build
        self.python = str(build.python)
        self.lib = build.python.parent.parent / "lib" / "neuro_mrac"
        self.config = build.root / "config" / "example1.yaml"
        self.out = out
        self.cores = out / "cores"
        self.lock = threading.Lock()
        self.starts = 0
        self.rounds = 0
        self.outcomes: Counter[str] = Counter()
        self.failures: list[dict[str, Any]] = []
        self.durations: dict[str, list[float]] = {}
        self.remedies: Counter[str] = Counter()
        self.hard_stops: Counter[str] = Counter()   # graph: nodes a normal stop had to kill
        self.stop = threading.Event()
        self.shm: ShmNamespace | None = None
        self.rng = random.Random(args.seed)

    # ------------------------------------------------------------ processes
    def env(self, domain: int | None) -> dict[str, str]:
        env = dict(os.environ)
        # the build's own bootstrap sets the ROS libraries' path, not this interpreter's
        for var in ("ROS_DOMAIN_ID", "LD_LIBRARY_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE",
                    "FASTDDS_DEFAULT_PROFILES_FILE"):
            env.pop(var, None)
        if domain is not None:
            env["ROS_DOMAIN_ID"] = str(domain)
        env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONFAULTHANDLER="1",
                   PYTHONUNBUFFERED="1", PYTHONSAFEPATH="1")
        for item in self.args.env:
            key, _, value = item.partition("=")
            env[key] = value
        return env

    def spawn(self, cmd: list[str], where: Path, name: str, env: dict[str, str],
              shm: ShmNamespace | None) -> dict[str, Any]:
        out, err = open(where / f"{name}.out", "wb"), open(where / f"{name}.err", "wb")  # noqa: SIM115
        full = shm.wrap(cmd) if shm is not None else cmd
        proc = subprocess.Popen(full, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                env=env, cwd=where, start_new_session=True)
        return {"name": name, "proc": proc, "t0": time.monotonic(), "files": (out, err),
                "dir": where}

    @staticmethod
    def text(p: dict[str, Any], stream: str) -> str:
        try:
            return (p["dir"] / f"{p['name']}.{stream}").read_text(errors="replace")
        except OSError:
            return ""

    @staticmethod
    def reap(procs: list[dict[str, Any]], deadline: float) -> None:
        """Note each process's exit time as it happens (all polled), until ``deadline``."""
        while time.monotonic() < deadline:
            for p in procs:
                if "t_exit" not in p and p["proc"].poll() is not None:
                    p["t_exit"] = time.monotonic()
            if all("t_exit" in p for p in procs):
                return
            time.sleep(0.01)

    def wait(self, p: dict[str, Any], timeout: float) -> None:
        """Wait for ``p`` to end; a hang leaves its stacks (gdb, then SIGABRT) and is killed."""
        proc = p["proc"]
        try:
            p["rc"] = proc.wait(timeout=max(0.0, p["t0"] + timeout - time.monotonic()))
        except subprocess.TimeoutExpired:
            p["hung"] = True
            p["stacks"] = native_stacks(pid=proc.pid)
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGABRT)   # faulthandler: the Python stack; a core
            try:
                p["rc"] = proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                p["rc"] = proc.wait()
        p["elapsed"] = p.get("t_exit", time.monotonic()) - p["t0"]
        for f in p["files"]:
            f.close()

    # ------------------------------------------------------------ judging
    def judge(self, p: dict[str, Any], verdict: str | None, kind: str) -> None:
        """Count one start: clean when ``verdict`` is None, else record it as a failure."""
        with self.lock:
            self.starts += 1
            self.durations.setdefault(kind, []).append(round(p["elapsed"], 3))
            if verdict is None:
                self.outcomes["clean"] += 1
                return
            self.outcomes[verdict.split(":")[0]] += 1
        rec: dict[str, Any] = {"start": self.starts, "node": p["name"], "verdict": verdict,
                               "rc": p.get("rc"), "elapsed_s": round(p["elapsed"], 2),
                               "stderr": self.text(p, "err")[-4000:],
                               "stdout": self.text(p, "out")[-1000:],
                               "time": time.strftime("%H:%M:%S"),
                               "loadavg": os.getloadavg()[0]}
        rc = p.get("rc")
        core = None
        if (isinstance(rc, int) and rc < 0 and -rc in CORE_SIGNALS) or p.get("any_core"):
            core = core_of(self.cores, p["proc"].pid, wait_s=5.0 if rc else 0.0)
            if core is not None:
                rec["core"] = str(core)
                rec["stacks"] = native_stacks(core=core)
        if p.get("stacks"):
            rec["hang_stacks"] = p["stacks"]
        rec["signature"] = signature(rec.get("hang_stacks") or rec.get("stacks") or "")
        keep = self.out / "failures" / f"{len(self.failures):04d}-{p['name']}"
        keep.mkdir(parents=True, exist_ok=True)
        for key in ("stderr", "stdout", "stacks", "hang_stacks"):
            if rec.get(key):
                (keep / f"{key}.txt").write_text(rec[key])
        with self.lock:
            self.failures.append(rec)
        print(f"[{rec['time']}] start {rec['start']}: {p['name']}: {verdict} "
              f"({rec['signature']})", flush=True)

    @staticmethod
    def died(rc: int | None) -> str | None:
        if rc is None:
            return "no exit code"
        if rc < 0:
            return f"killed by {signal.Signals(-rc).name}"
        return None

    # ------------------------------------------------------------ scenarios
    def debris(self, domain: int, where: Path, env: dict[str, str]) -> None:
        """A node of ``domain`` SIGKILLed during its start-up, its segments left behind."""
        exe = self.rng.choice(LOOP)
        p = self.spawn([str(self.lib / exe), "--ros-args", "--params-file", str(self.config)],
                       where, f"debris-{exe}", env, self.shm)
        time.sleep(self.rng.uniform(0.3, 2.5))
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p["proc"].pid, signal.SIGKILL)
        p["proc"].wait()
        for f in p["files"]:
            f.close()

    def round_knob(self, domain: int, where: Path, shm: ShmNamespace | None) -> None:
        env = self.env(domain)
        procs = []
        for exe in LOOP:
            procs.append(self.spawn([str(self.lib / exe), "--ros-args", "-p", "no_such_knob:=1"],
                                    where, exe, env, shm))
            if self.args.stagger:
                time.sleep(self.args.stagger)
        self.reap(procs, max(p["t0"] for p in procs) + self.args.timeout)
        for p in procs:
            self.wait(p, self.args.timeout)
        for p in procs:
            err = [ln for ln in self.text(p, "err").splitlines() if ln.strip()]
            verdict = ("hang: still running after the timeout" if p.get("hung") else
                       self.died(p["rc"]))
            if verdict is None and p["rc"] != 2:
                verdict = f"exit: {p['rc']} (expected 2)"
            if verdict is None and not (len(err) == 1 and "no_such_knob" in err[0]):
                verdict = f"stderr: {len(err)} lines (expected one naming no_such_knob)"
            self.judge(p, verdict, "knob_exit_s")

    def round_signal(self, domain: int, where: Path, shm: ShmNamespace | None) -> None:
        env = self.env(domain)
        procs = []
        for exe in LOOP:
            script = SIGNAL_SCRIPT.format(module=registry.EXECUTABLES[exe], exe=exe)
            p = self.spawn([self.python, "-P", "-c", script, str(self.config)], where, exe,
                           env, shm)
            p["signal"] = self.rng.choice((signal.SIGINT, signal.SIGTERM))
            p["delay"] = self.rng.uniform(0.0, self.args.signal_window)
            procs.append(p)
            if self.args.stagger:
                time.sleep(self.args.stagger)
        pending = list(procs)
        deadline = time.monotonic() + self.args.timeout
        while pending and time.monotonic() < deadline:
            for p in list(pending):
                if "imported" not in p and "IMPORTED" in self.text(p, "out"):
                    p["imported"] = time.monotonic()
                if "imported" in p and time.monotonic() >= p["imported"] + p["delay"]:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(p["proc"].pid, p["signal"])
                    p["t_signal"] = time.monotonic()
                    pending.remove(p)
                elif p["proc"].poll() is not None:
                    pending.remove(p)
            time.sleep(0.005)
        self.reap(procs, max(p.get("t_signal", p["t0"]) for p in procs) + self.args.timeout)
        for p in procs:
            self.wait(p, self.args.timeout + (p.get("t_signal", p["t0"]) - p["t0"]))
        for p in procs:
            err = self.text(p, "err")
            what = (f"{signal.Signals(p['signal']).name} {p['delay']:.2f} s after imports"
                    if "t_signal" in p else "never signalled")
            verdict = ("hang: still running after the timeout" if p.get("hung") else
                       self.died(p["rc"]))
            if verdict is None and p["rc"] != 0:
                verdict = f"exit: {p['rc']} (expected 0)"
            if verdict is None and ("Traceback" in err or "Fatal Python" in err):
                verdict = "traceback: on stderr"
            if verdict is None and "t_signal" not in p:
                verdict = "exit: before its stop signal"
            if verdict is not None:
                verdict += f" [{what}]"
            if "t_signal" in p:
                p["elapsed"] = p["t0"] + p["elapsed"] - p["t_signal"]
            self.judge(p, verdict, "signal_to_exit_s")

    def round_graph(self, where: Path, shm: ShmNamespace | None) -> None:
        env = self.env(None)
        env["TMPDIR"] = str(where)
        summary = where / "summary.json"
        cmd = [str(self.build.cli), "run", str(self.config),
               "--duration", "0.05", "--quiet", "--json", str(summary),
               "--bag-dir", str(where / "bags")]
        orch = self.spawn(cmd, where, "orchestrator", env, shm)
        children: dict[int, str] = {}
        hang_stacks: dict[int, str] = {}     # pid -> stacks, taken while it hangs
        stalls = StallWatch()
        while orch["proc"].poll() is None:
            now = time.monotonic()
            live = _children_of(orch["proc"].pid)
            children.update(live)
            started = "started (" in self.text(orch, "err")
            for pid in live:
                # before the orchestrator's own limit (START_HANG_S), so a hung node's
                # stacks are taken before it is killed and started again
                if not started and pid not in hang_stacks and \
                        stalls.blocked_s(pid, now) >= self.args.node_hang:
                    hang_stacks[pid] = native_stacks(pid=pid, timeout_s=60)
            if not started and now - orch["t0"] > self.args.graph_hang:
                for pid in live:
                    hang_stacks.setdefault(pid, native_stacks(pid=pid, timeout_s=60))
            if started and "connect_s" not in orch:
                orch["connect_s"] = time.monotonic() - orch["t0"]
            if time.monotonic() - orch["t0"] > self.args.timeout + 120:
                orch["hung"] = True
                break
            time.sleep(0.1)
        self.wait(orch, self.args.timeout + 180)
        try:
            result = json.loads(summary.read_text())
        except (OSError, ValueError):
            result = {}
        err = self.text(orch, "err")
        with self.lock:
            if "connect_s" in orch:
                self.durations.setdefault("graph_connect_s", []).append(
                    round(orch["connect_s"], 3))
            for name, how in (result.get("stopped_with") or {}).items():
                if how in ("SIGTERM", "SIGKILL"):
                    self.hard_stops[f"{name} {how}"] += 1
        # a start the orchestrator remedied: the process it killed and started again
        for r in result.get("restarts") or []:
            p = {"name": r["node"], "proc": _Pid(int(r["pid"])), "elapsed": r["after_s"],
                 "dir": where, "rc": r.get("returncode"), "any_core": True}
            if hang_stacks.get(int(r["pid"])):
                p["stacks"] = hang_stacks[int(r["pid"])]
            with self.lock:
                self.remedies[r["reason"].split(" for ")[0]] += 1
            self.judge(p, f"restarted by the orchestrator: {r['reason']}", "graph_restart_s")
        pids = {**{n: pid for pid, n in children.items()}, **(result.get("pids") or {})}
        names = [*LOOP, registry.RECORDER]
        failure = result.get("failure") or ("" if orch["rc"] == 0 else
                                            f"orchestrator exit {orch['rc']}")
        blamed = [n for n in names if failure and n in failure] or (names if failure else [])
        for name in names:
            p = {"name": name, "proc": _Pid(pids.get(name, -1)), "elapsed": orch["elapsed"],
                 "dir": where, "rc": None, "any_core": True}
            verdict = None
            if name in blamed:
                verdict = f"graph: {failure.splitlines()[0][:300]}"
                p["rc"] = _rc_in(failure, name)
                if hang_stacks.get(p["proc"].pid):
                    p["stacks"] = hang_stacks[p["proc"].pid]
                _copy_logs(where, name)
            elif core_of(self.cores, p["proc"].pid, wait_s=0) is not None:
                verdict = "core: left a core in a run that did not name it"
            self.judge(p, verdict, "graph_run_s")
        if failure:
            (self.out / "failures" / f"run-{self.rounds:05d}-orchestrator.err").write_text(err)

    # ------------------------------------------------------------ the campaign
    def worker(self) -> None:
        lock = _claim(HARNESS_DOMAINS) if self.args.scenario != "graph" else None
        try:
            while not self.stop.is_set():
                with self.lock:
                    if self.starts >= self.args.starts:
                        return
                    self.rounds += 1
                with tempfile.TemporaryDirectory(prefix="startup-", dir=self.out) as tmp:
                    where = Path(tmp)
                    shm = ShmNamespace() if self.args.shm == "round" else self.shm
                    try:
                        if self.args.debris and lock is not None:
                            self.debris(lock.domain, where, self.env(lock.domain))
                        if self.args.scenario == "knob":
                            self.round_knob(lock.domain, where, shm)
                        elif self.args.scenario == "signal":
                            self.round_signal(lock.domain, where, shm)
                        else:
                            self.round_graph(where, shm)
                    finally:
                        if shm is not None and shm is not self.shm:
                            shm.close()
                        _kill_domain_leftovers(where)
        finally:
            if lock is not None:
                lock.release()

    def run(self) -> dict[str, Any]:
        t0 = time.monotonic()
        if self.args.shm == "campaign":
            self.shm = ShmNamespace()
        workers = [threading.Thread(target=self.worker, daemon=True)
                   for _ in range(self.args.parallel)]
        last = 0
        try:
            with Load(self.args.load) as load:
                for w in workers:
                    w.start()
                while any(w.is_alive() for w in workers):
                    time.sleep(1.0)
                    if self.starts - last >= 100:
                        last = self.starts
                        print(f"[{time.strftime('%H:%M:%S')}] {self.starts} starts, "
                              f"{len(self.failures)} not clean, load {os.getloadavg()[0]:.1f}",
                              flush=True)
        except KeyboardInterrupt:
            self.stop.set()
            for w in workers:
                w.join(120)
        finally:
            if self.shm is not None:
                self.shm.close()
        return self.summary(load.figures(), time.monotonic() - t0)

    def summary(self, load: dict[str, Any], wall: float) -> dict[str, Any]:
        a = self.args
        by_sig = Counter(f"{f['verdict'].split('[')[0].strip()} | {f['signature']}"
                         for f in self.failures)
        return {
            "scenario": a.scenario, "build": f"{self.build.label} {self.build.commit[:12]}",
            "starts": self.starts, "rounds": self.rounds,
            "clean": self.outcomes["clean"], "not_clean": len(self.failures),
            "outcomes": dict(self.outcomes), "by_signature": dict(by_sig),
            "remedies": dict(self.remedies), "hard_stops": dict(self.hard_stops),
            "variant": {"stagger_s": a.stagger, "shm": a.shm, "debris": a.debris,
                        "env": a.env, "parallel": a.parallel, "timeout_s": a.timeout},
            "load": load, "wall_s": round(wall, 1),
            "niceness": os.nice(0), "host_cpus": os.cpu_count(),
            "durations": {k: _percentiles(v) for k, v in self.durations.items()},
            "failures": [{k: v for k, v in f.items() if k not in ("stacks", "hang_stacks")}
                         for f in self.failures],
        }


class _Pid:
    """Stands in for a Popen whose process the orchestrator started (only ``pid``)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid


def _children_of(pid: int) -> dict[int, str]:
    """Live children of ``pid``: {pid: node executable name}."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        mod = next((c.decode() for c in cmd if c.startswith(b"neuro_mrac.nodes.")), "")
        name = next((n for n, m in registry.EXECUTABLES.items() if m == mod), mod or "?")
        out[int(entry)] = name
    return out


def _rc_in(failure: str, name: str) -> int | None:
    marker = f"node {name} (pid "
    if marker in failure and "exited with code " in failure:
        with contextlib.suppress(ValueError, IndexError):
            return int(failure.split("exited with code ", 1)[1].split()[0])
    return None


def _copy_logs(where: Path, name: str) -> None:
    """The node's own output, from the run's kept logs, where a failure's record reads it."""
    for stream in ("err", "out"):
        for log in where.glob(f"neuro_mrac-*/{name}.{stream}"):
            with contextlib.suppress(OSError):
                (where / f"{name}.{stream}").write_bytes(log.read_bytes())


def _kill_domain_leftovers(where: Path) -> None:
    """SIGKILL anything still running from this round's directory (nothing should be)."""
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            with contextlib.suppress(OSError):
                if os.readlink(f"/proc/{entry}/cwd").startswith(str(where)):
                    os.kill(int(entry), signal.SIGKILL)


def _claim(domains: range) -> DomainLock:
    for d in domains:
        with contextlib.suppress(Exception):
            return DomainLock(d)
    raise SystemExit(f"no free ROS domain in {domains.start}-{domains.stop - 1}")


def _percentiles(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    pick = (lambda q: v[min(len(v) - 1, int(q * len(v)))]) if v else (lambda q: 0.0)
    return {"n": len(v), "p50": pick(0.5), "p90": pick(0.9), "p99": pick(0.99),
            "p999": pick(0.999), "max": v[-1] if v else 0.0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", choices=("knob", "signal", "graph"))
    parser.add_argument("--starts", type=int, default=2000, help="node starts in all")
    parser.add_argument("--parallel", type=int, default=2, help="rounds at once (domains)")
    parser.add_argument("--load", type=int, default=2, help="spinning processes")
    parser.add_argument("--stagger", type=float, default=0.0, help="s between a round's starts")
    parser.add_argument("--shm", choices=("host", "round", "campaign"), default="host")
    parser.add_argument("--debris", action="store_true",
                        help="SIGKILL a node of the domain in its start-up before each round")
    parser.add_argument("--env", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--timeout", type=float, default=60.0, help="s a start may take")
    parser.add_argument("--graph-hang", type=float, default=30.0,
                        help="graph: s without 'started' before every child's stack is taken")
    parser.add_argument("--node-hang", type=float, default=4.0,
                        help="graph: s a node's main thread is blocked before its stack is taken")
    parser.add_argument("--signal-window", type=float, default=2.5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--build", metavar="COMMIT",
                        help="run this commit's install (bench/baseline.py) instead of this tree")
    args = parser.parse_args(argv)
    out = (args.out or Path(tempfile.mkdtemp(prefix=f"startup-{args.scenario}-"))).resolve()
    out.mkdir(parents=True, exist_ok=True)
    campaign = Campaign(args, out, build(args.build) if args.build else current())

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, on_term)
    with CoreDumps(campaign.cores):
        result = campaign.run()
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "failures"}, indent=2))
    for f in result["failures"]:
        print(f"  start {f['start']} {f['node']}: {f['verdict']} (rc {f['rc']}, "
              f"{f['elapsed_s']} s; {f['signature']})")
    print(f"evidence: {out}")
    return 0 if not result["failures"] else 1


if __name__ == "__main__":
    sys.exit(main())
