"""``neuro-mrac check-plant``: the plant contract (doc/plant_contract.md) as a test.

Starts the given plant command (its own session, its own ROS domain, discovery
limited to this host), stands in for the rest of the graph (subscribes to
``plant/output`` as the loop nodes do, sends ``graph/start`` and the commands),
and checks each clause of the contract, printing PASS/FAIL per clause. Exit 0
only if every clause passes.

The check drives the actuator: short commands between ``safe_command`` and 10%
of the way to ``u_max``, one sample outside each limit (lockstep; ~20 ms in
realtime), then silence long enough for the watchdog. On real hardware run it
with the process in a state where that is harmless (e.g. a half-full tank).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.errors import UsageError
from neuro_mrac.wire import Codec, WireError, parse

GRAPH_START = "graph/start"
# The loop nodes that subscribe to plant/output (the recorder is optional): a plant may
# wait for all of them before it reports ready, so the check subscribes once per node.
OUTPUT_SUBSCRIBERS = tuple(s for s in topics.PLANT_OUTPUT.subscribers if s != "recorder")
LOCKSTEP_STEPS = 40
STEP_TIMEOUT_S = 2.0        # lockstep: y(k+1) must follow u(k) within this
QUIET_S = 0.3               # how long "nothing happens" is watched for
START_TIMEOUT_S = 3.0
STOP_TIMEOUT_S = 5.0        # SIGINT -> exit
WATCHDOG_MARGIN_S = 0.1     # detection (poll) + delivery allowed on top of the timeout
REALTIME_WINDOW_S = 0.6
# Fraction of realtime samples that must apply the command sent for the previous one: the
# rest are deadline misses of this check's own loop (under load), which the plant holds.
REALTIME_MATCH = 0.5
TOL = 1e-9


# --------------------------------------------------------------------------- CLI

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``neuro-mrac check-plant``."""
    parser.add_argument("--config", required=True, metavar="CONFIG",
                        help="experiment config: limits, safe_command, watchdog_timeout and "
                             "sample time are taken from its plant_sim section (plant_hw's "
                             "with plant: hardware)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"),
                        help="the mode to check (default: the config's); when the plant "
                             "command has --ros-args, '-p mode:=MODE' is appended to it")
    parser.add_argument("--domain-id", type=int, metavar="N",
                        help="ROS_DOMAIN_ID for the check (default: a free one, as "
                             "`neuro-mrac run` picks)")
    parser.add_argument("--ready-timeout", type=float, default=20.0, metavar="S",
                        help="seconds the plant may take to report ready (default 20)")
    parser.add_argument("--json", metavar="FILE", help="also write the results to FILE")
    parser.add_argument("plant", nargs=argparse.REMAINDER, metavar="-- PLANT COMMAND",
                        help="the plant node's command line, after --")


def main(args: argparse.Namespace) -> int:
    """Run the contract check; 0 if every clause passed, 1 otherwise."""
    from neuro_mrac.core.config import load_config

    cmd = list(args.plant)
    if cmd and cmd[0] == "--":
        cmd = cmd[1:]
    if not cmd:
        raise UsageError("no plant command given (put it after --)")
    config = load_config(args.config, {"mode": args.mode} if args.mode else None)
    # the plant node's own section: plant_hw's for `plant: hardware`
    p = config.params("plant_hw" if config.experiment["plant"] == "hardware" else "plant_sim")
    if args.mode and "--ros-args" in cmd:
        cmd += ["-p", f"mode:={args.mode}"]
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise UsageError(f"--domain-id {args.domain_id}: must be within 0-232")
    spec = Spec.of(p)
    need = spec.samples_needed()
    if spec.samples < need:
        raise UsageError(f"{args.config}: the run is {spec.samples} samples, the check needs "
                         f"{need} (raise duration)")
    from neuro_mrac.orchestrator import DomainLock
    lock = DomainLock(args.domain_id)
    try:
        results, measured = Check(spec, cmd, lock.domain, args.ready_timeout).run()
    finally:
        lock.release()
    failed = [r for r in results if not r.ok]
    for r in results:
        print(f"{'PASS' if r.ok else 'FAIL'} {r.name}: {r.detail}", flush=True)
    print(f"check-plant: {len(results) - len(failed)}/{len(results)} clauses passed "
          f"({spec.mode})", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"mode": spec.mode, "ok": not failed, "measured": measured,
             "clauses": [r.__dict__ for r in results]}, indent=2, default=str) + "\n")
    return 0 if not failed else 1


# --------------------------------------------------------------------------- what to expect

@dataclass(frozen=True)
class Spec:
    """What the contract expects of this plant, from the config."""

    mode: str
    sample_time: float
    samples: int
    u_min: float
    u_max: float
    safe_command: float
    watchdog_timeout: float

    @classmethod
    def of(cls, p: dict[str, Any]) -> Spec:
        """From a resolved plant_sim section."""
        ts = float(p["sample_time"])
        return cls(str(p["mode"]), ts, max(1, int(round(float(p["duration"]) / ts))),
                   float(p["u_min"]), float(p["u_max"]), float(p["safe_command"]),
                   float(p["watchdog_timeout"]))

    @property
    def active(self) -> tuple[float, float]:
        """Two in-range commands away from safe_command (10% of the way to a limit)."""
        span = self.u_max - self.safe_command
        if span <= 0:
            span = self.u_min - self.safe_command
        return self.safe_command + 0.1 * span, self.safe_command + 0.05 * span

    def samples_needed(self) -> int:
        """Run length the check consumes (realtime: the wall time it runs the plant)."""
        if self.mode == "lockstep":
            return LOCKSTEP_STEPS + 20
        wall = 4 * REALTIME_WINDOW_S + 3 * max(self.watchdog_timeout, 0.1) + 3.0
        return int(wall / self.sample_time)


@dataclass
class Result:
    """One clause: its name, whether it held, and what was seen."""

    name: str
    ok: bool
    detail: str


@dataclass
class Output:
    """One plant/output message as received."""

    t: float
    k: int
    y: float
    u_applied: float


# --------------------------------------------------------------------------- the probe

@dataclass
class Probe:
    """The rest of the graph, in this process: one rclpy node on the plant's domain."""

    domain: int
    outputs: list[Output] = field(default_factory=list)
    invalid: list[tuple[float, str]] = field(default_factory=list)
    layouts: list[list[str]] = field(default_factory=list)
    statuses: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    ready: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    sent: dict[int, tuple[float, float]] = field(default_factory=dict)
    last_send_t: float = 0.0
    responder: Callable[[int], float | None] | None = None
    realtime_ts: float = 0.0          # > 0: skip answering stale outputs (realtime mode)
    stale_outputs: int = 0
    _best_offset: float = math.inf

    def __post_init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray, String

        from neuro_mrac.nodes.qos import qos_profile

        self._ctx = rclpy.context.Context()
        rclpy.init(args=[], context=self._ctx, domain_id=self.domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("plant_contract", context=self._ctx,
                                      enable_rosout=False, start_parameter_services=False)
        self._string = String
        loop_qos, ready_qos = qos_profile(topics.LOOP_QOS), qos_profile(topics.READY_QOS)
        self.codec = Codec.of(topics.PLANT_OUTPUT.fields)
        self.cmd_codec = Codec.of(topics.PLANT_COMMAND.fields)
        self.cmd_pub = self.node.create_publisher(Float64MultiArray, topics.PLANT_COMMAND.name,
                                                  loop_qos)
        self.start_pub = self.node.create_publisher(String, GRAPH_START, ready_qos)
        self._subs = [self.node.create_subscription(
            Float64MultiArray, topics.PLANT_OUTPUT.name, self._on_output, loop_qos, raw=True)]
        # The plant waits for every loop node's subscription; the stand-ins live on a
        # node that is never spun, so their copies cost DDS work but no Python callback
        # (at 1 kHz, three spun stand-ins tripled the probe's load and it fell behind).
        self._sink = rclpy.create_node("plant_contract_sink", context=self._ctx,
                                       enable_rosout=False, start_parameter_services=False)
        self._subs += [self._sink.create_subscription(
            Float64MultiArray, topics.PLANT_OUTPUT.name, lambda raw: None, loop_qos, raw=True)
            for _ in range(len(OUTPUT_SUBSCRIBERS) - 1)]
        self._subs.append(self.node.create_subscription(
            String, topics.GRAPH_STATUS, lambda m: self._on_json(self.statuses, m), ready_qos))
        self._subs.append(self.node.create_subscription(
            String, topics.GRAPH_READY, lambda m: self._on_json(self.ready, m), ready_qos))
        self.executor = SingleThreadedExecutor(context=self._ctx)
        self.executor.add_node(self.node)

    def close(self) -> None:
        """Leave the domain."""
        with contextlib.suppress(Exception):
            self.executor.shutdown(timeout_sec=0.1)
            self.node.destroy_node()
            self._sink.destroy_node()
        with contextlib.suppress(Exception):
            self._ctx.try_shutdown()

    # ------------------------------------------------------------ receiving
    def _on_output(self, raw: bytes) -> None:
        t = time.monotonic()
        try:
            k, v = self.codec.decode(raw)
        except WireError as exc:
            self.invalid.append((t, exc.cause))
            return
        if len(self.layouts) < 3:
            with contextlib.suppress(WireError):
                self.layouts.append([d[0] for d in parse(raw)[0]])
        self.outputs.append(Output(t, k, float(v[0]), float(v[1])))
        if self.realtime_ts:
            # A realtime controller answers the newest sample, not a backlog: an output
            # that arrived more than half a sample later than the best-seen arrival
            # (relative to the plant's k Ts schedule) is stale; a command for it is late.
            offset = t - k * self.realtime_ts
            self._best_offset = min(self._best_offset, offset)
            if offset - self._best_offset > 0.5 * self.realtime_ts:
                self.stale_outputs += 1
                return
        if self.responder is not None:
            u = self.responder(k)
            if u is not None:
                self.send(k, u)

    @staticmethod
    def _on_json(sink: list[tuple[float, dict[str, Any]]], msg: Any) -> None:
        with contextlib.suppress(ValueError, TypeError):
            data = json.loads(msg.data)
            if isinstance(data, dict):
                sink.append((time.monotonic(), data))

    def spin(self, seconds: float) -> None:
        """Process messages for ``seconds``."""
        self.spin_until(lambda: False, seconds)

    def spin_until(self, pred: Callable[[], bool], timeout: float) -> bool:
        """Process messages until ``pred()`` or ``timeout``; return whether it held."""
        deadline = time.monotonic() + timeout
        while not pred():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(left, 0.02))
        return True

    # ------------------------------------------------------------ sending
    def send(self, k: int, u: float) -> None:
        """Publish the command u(k)."""
        self.cmd_pub.publish(self.cmd_codec.encode(k, (u,)))
        self.last_send_t = time.monotonic()
        self.sent[k] = (self.last_send_t, u)

    def send_raw(self, raw: bytes) -> None:
        """Publish an arbitrary serialized Float64MultiArray on plant/command."""
        self.cmd_pub.publish(raw)

    def start(self) -> float:
        """Send graph/start; return when."""
        msg = self._string()
        msg.data = json.dumps({"start": True})
        self.start_pub.publish(msg)
        return time.monotonic()

    def output_for(self, k: int) -> Output | None:
        """The first output of sample ``k``."""
        return next((o for o in reversed(self.outputs) if o.k == k), None)

    def statuses_since(self, t: float) -> list[dict[str, Any]]:
        """Status reports received after ``t``."""
        return [d for tt, d in self.statuses if tt >= t]


def nan_command(k: int) -> bytes:
    """u(k) = NaN, otherwise well formed."""
    return Codec.of(topics.PLANT_COMMAND.fields).encode(k, (math.nan,))


def short_command(k: int) -> bytes:
    """A command message with no payload (wrong length)."""
    return Codec.of(()).encode(k, ())


# --------------------------------------------------------------------------- the check

class Check:
    """Runs the plant command and the clauses against it."""

    def __init__(self, spec: Spec, cmd: list[str], domain: int, ready_timeout: float) -> None:
        self.spec, self.cmd, self.domain, self.ready_timeout = spec, cmd, domain, ready_timeout
        self.results: list[Result] = []
        self.measured: dict[str, Any] = {}

    def clause(self, name: str, ok: bool, detail: str) -> bool:
        """Record one clause."""
        self.results.append(Result(name, bool(ok), detail))
        return bool(ok)

    def run(self) -> tuple[list[Result], dict[str, Any]]:
        """Start the plant, check every clause, stop the plant."""
        logs = Path(tempfile.mkdtemp(prefix="neuro_mrac-check-plant-"))
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
        env.pop("ROS_STATIC_PEERS", None)
        os.environ.update(ROS_DOMAIN_ID=str(self.domain),
                          ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        self.out_path, self.err_path = logs / "plant.out", logs / "plant.err"
        try:
            out_f, err_f = open(self.out_path, "wb"), open(self.err_path, "wb")  # noqa: SIM115
            self.proc = subprocess.Popen(self.cmd, stdout=out_f, stderr=err_f,
                                         stdin=subprocess.DEVNULL, env=env,
                                         start_new_session=True)
        except OSError as exc:
            raise UsageError(f"cannot start the plant command {self.cmd[0]!r}: "
                             f"{exc.strerror}") from None
        self.probe = Probe(self.domain, realtime_ts=(self.spec.sample_time
                                                     if self.spec.mode == "realtime" else 0.0))
        try:
            self._clauses()
        finally:
            self.probe.close()
            self._stop_plant()
            out_f.close()
            err_f.close()
        if any(not r.ok for r in self.results):
            tail = [ln for ln in self.err_path.read_text(errors="replace").splitlines()
                    if ln.strip()][-8:]
            self.measured["plant_stderr_tail"] = tail
            print(f"check-plant: plant logs in {logs}", file=sys.stderr)
        return self.results, self.measured

    def _alive(self) -> bool:
        return self.proc.poll() is None

    def _stop_plant(self) -> None:
        for signum, wait_s in ((signal.SIGINT, 3.0), (signal.SIGTERM, 1.0),
                               (signal.SIGKILL, 2.0)):
            if not self._alive():
                return
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signum)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=wait_s)

    # ------------------------------------------------------------ clauses
    def _clauses(self) -> None:
        s, pr = self.spec, self.probe
        # readiness handshake
        t0 = time.monotonic()
        got = pr.spin_until(lambda: not self._alive() or any(
            d.get("ready") is True for _, d in pr.ready), self.ready_timeout)
        if not self.clause("process", self._alive(),
                           "running" if self._alive() else
                           f"exited with code {self.proc.returncode} before it was ready"):
            return
        rep = next((d for _, d in pr.ready if d.get("ready") is True), None)
        links_ok = rep is not None and topics.PLANT_COMMAND.name in rep.get("subs", {}) \
            and topics.PLANT_OUTPUT.name in rep.get("pubs", {})
        if not self.clause("ready", got and links_ok,
                           f"{topics.GRAPH_READY}: ready after {time.monotonic() - t0:.2f} s "
                           f"({rep.get('node')}, pubs {rep.get('pubs')}, subs {rep.get('subs')})"
                           if got and rep else f"no ready report within {self.ready_timeout:g} s"
                           if not got else f"report lacks the plant links: {rep}"):
            return
        pr.spin(QUIET_S)
        self.clause("quiet_before_start", not pr.outputs and not pr.invalid,
                    "no output before graph/start" if not pr.outputs else
                    f"{len(pr.outputs)} outputs before graph/start")
        pr.outputs.clear()
        t_start = pr.start()
        if s.mode == "realtime":
            self._realtime(t_start)
        else:
            self._lockstep(t_start)
        self._status_clause(t_start)
        self._safe_stop()

    def _start_clause(self, t_start: float) -> bool:
        pr = self.probe
        ok = pr.spin_until(lambda: bool(pr.outputs) or bool(pr.invalid), START_TIMEOUT_S)
        first = pr.outputs[0] if pr.outputs else None
        layout = pr.layouts[0] if pr.layouts else None
        good = ok and first is not None and first.k == 0 and layout in (
            None, [], ["k", *topics.PLANT_OUTPUT.fields])
        return self.clause(
            "start", good,
            f"y(0) = {first.y:.6g} after {first.t - t_start:.3f} s, layout {layout}"
            if good else f"no valid y(0) within {START_TIMEOUT_S:g} s of graph/start "
                         f"(outputs {[o.k for o in pr.outputs[:3]]}, invalid {pr.invalid[:3]})")

    # lockstep ------------------------------------------------------------
    def _step(self, k: int, u: float, raw: bytes | None = None) -> Output | None:
        pr = self.probe
        if raw is None:
            pr.send(k, u)
        else:
            pr.send_raw(raw)
        pr.spin_until(lambda: pr.output_for(k + 1) is not None or bool(pr.invalid),
                      STEP_TIMEOUT_S if raw is None else QUIET_S)
        return pr.output_for(k + 1)

    def _lockstep(self, t_start: float) -> None:
        s, pr = self.spec, self.probe
        if not self._start_clause(t_start):
            return
        a, b = s.active
        k, bad = 0, []
        for i in range(LOCKSTEP_STEPS):
            u = a if i % 2 == 0 else b
            o = self._step(k, u)
            if o is None or abs(o.u_applied - u) > TOL or not math.isfinite(o.y):
                bad.append((k, u, o))
                break
            k += 1
        lat = [pr.output_for(j + 1).t - pr.sent[j][0] for j in range(k)]
        self.clause("lockstep_steps", not bad and not pr.invalid,
                    f"{k} commands, each answered by y(k+1) with u_applied = u(k); "
                    f"median {1e3 * float(np.median(lat)):.2f} ms" if not bad and lat else
                    f"after {k} steps: command {bad[:1]}, invalid outputs {pr.invalid[:3]}")
        n_before = len(pr.outputs)
        pr.spin(QUIET_S)
        self.clause("waits_for_command", len(pr.outputs) == n_before,
                    f"no output for {QUIET_S:g} s without a command" if len(pr.outputs) ==
                    n_before else f"{len(pr.outputs) - n_before} outputs without a command")
        # limits
        over = self._step(k, s.u_max + abs(s.u_max - s.u_min))
        under = over and self._step(k + 1, s.u_min - abs(s.u_max - s.u_min))
        ok = over is not None and under is not None and abs(over.u_applied - s.u_max) <= TOL \
            and abs(under.u_applied - s.u_min) <= TOL
        self.clause("limits", ok, f"out-of-range commands applied as {over.u_applied:g} and "
                    f"{under.u_applied:g} (limits {s.u_min:g}, {s.u_max:g})" if ok else
                    f"got {over} / {under}, expected u_applied {s.u_max:g} / {s.u_min:g}")
        k += 2
        # invalid commands
        n_before = len(pr.outputs)
        self._step(k, 0.0, nan_command(k))
        self._step(k, 0.0, short_command(k))
        nothing = len(pr.outputs) == n_before and not pr.invalid
        o = self._step(k, a)
        ok = nothing and o is not None and abs(o.u_applied - a) <= TOL
        self.clause("rejects_invalid", ok,
                    "NaN and wrong-length u(k) ignored (no step); the next valid u(k) applied"
                    if ok else f"after invalid commands: {len(pr.outputs) - n_before} outputs "
                    f"(invalid {pr.invalid[:3]}), then {o}")
        k += 1
        # watchdog, then resume
        self._watchdog(lambda: None)
        o = self._step(k, b)
        t_res = time.monotonic()
        pr.spin(0.1)
        resumed = o is not None and abs(o.u_applied - b) <= TOL and not any(
            d.get("watchdog") for d in pr.statuses_since(t_res))
        self.clause("resume", resumed, "the next command stepped the plant and released the "
                    "watchdog" if resumed else f"after the watchdog: {o}, statuses "
                    f"{pr.statuses_since(t_res)[-1:]}")

    # realtime ------------------------------------------------------------
    def _realtime(self, t_start: float) -> None:
        s, pr = self.spec, self.probe
        a, b = s.active
        plan: dict[str, Any] = {"u": lambda k: a if (k // 50) % 2 == 0 else b}
        pr.responder = lambda k: plan["u"](k) if plan["u"] is not None else None
        if not self._start_clause(t_start):
            return
        pr.spin(REALTIME_WINDOW_S)
        outs = [o for o in pr.outputs if o.t >= pr.outputs[0].t]
        ts = np.diff([o.t for o in outs])
        ks = [o.k for o in outs]
        rate_ok = len(ts) > 10 and ks == list(range(ks[0], ks[0] + len(ks))) and \
            abs(float(np.median(ts)) - s.sample_time) <= 0.2 * s.sample_time + 2e-4
        self.clause("realtime_rate", rate_ok,
                    f"{len(outs)} samples, median interval {1e3 * float(np.median(ts)):.3f} ms"
                    f" (Ts {1e3 * s.sample_time:g} ms), consecutive k" if len(ts) else
                    "no samples")
        applied = [(o, pr.sent.get(o.k - 1)) for o in outs[1:]]
        match = [abs(o.u_applied - c[1]) <= TOL for o, c in applied if c is not None]
        frac = float(np.mean(match)) if match else 0.0
        # a sample that did not apply its command held the one before (or the safe one)
        held = all(abs(o.u_applied - c[1]) <= TOL or abs(o.u_applied - p.u_applied) <= TOL
                   or abs(o.u_applied - s.safe_command) <= TOL
                   for (o, c), p in zip(applied, outs, strict=False) if c is not None)
        self.measured["realtime_applied_fraction"] = frac
        self.clause("realtime_applies", frac >= REALTIME_MATCH and held,
                    f"{100 * frac:.1f}% of samples applied the command sent for the previous "
                    f"one, the rest held the last command (deadline misses)" if held else
                    "a sample applied neither its command nor the held one")
        # limits
        plan["u"] = lambda k: s.u_max + 1.0 if (k // 20) % 2 == 0 else s.u_min - 1.0
        t0 = time.monotonic()
        pr.spin(0.1)
        seen = {round(o.u_applied, 9) for o in pr.outputs if o.t > t0 + 0.01}
        allowed = {round(v, 9) for v in (s.u_max, s.u_min, a, b, s.safe_command)}
        ok = seen <= allowed and round(s.u_max, 9) in seen and round(s.u_min, 9) in seen
        self.clause("limits", ok, f"out-of-range commands applied as {sorted(seen)}")
        # invalid commands: NaN then wrong length, while the plant holds b
        plan["u"] = lambda k: b
        pr.spin(0.05)
        bad_kinds = iter([nan_command, short_command] * 20)

        def invalid(k: int) -> None:
            pr.send_raw(next(bad_kinds, nan_command)(k))
        plan["u"] = None
        pr.responder = lambda k: invalid(k)
        t0 = time.monotonic()
        pr.spin(0.04)
        during = [o for o in pr.outputs if o.t > t0 + 0.002]
        held = bool(during) and all(abs(o.u_applied - b) <= TOL for o in during) \
            and not pr.invalid
        self.clause("rejects_invalid", held,
                    f"{len(during)} samples under NaN/wrong-length commands kept u_applied = "
                    f"{b:g} (the last valid command)" if held else
                    f"u_applied under invalid commands: "
                    f"{sorted({o.u_applied for o in during})[:5]}, invalid {pr.invalid[:3]}")
        pr.responder = None
        self._watchdog(lambda: None)
        plan["u"] = lambda k: a
        pr.responder = lambda k: plan["u"](k)
        t_res = time.monotonic()
        pr.spin(0.3)
        back = [o for o in pr.outputs if o.t > t_res + 0.05]
        frac = float(np.mean([abs(o.u_applied - a) <= TOL for o in back])) if back else 0.0
        resumed = frac >= REALTIME_MATCH and not (pr.statuses_since(t_res + 0.05) or [{}])[
            -1].get("watchdog")
        self.clause("resume", resumed, "commands applied again, watchdog released"
                    if resumed else
                    f"after resuming: u_applied {[o.u_applied for o in back[-3:]]}")
        pr.responder = None

    # both ------------------------------------------------------------
    def _watchdog(self, _: Callable[[], None]) -> None:
        """Stop commanding; the plant must apply and report safe_command within the timeout."""
        s, pr = self.spec, self.probe
        if s.watchdog_timeout <= 0:
            self.clause("watchdog", False, "watchdog_timeout is 0 in the config: the contract "
                        "requires a watchdog")
            return
        t_last = pr.last_send_t
        n_before = len(pr.outputs)

        def reported() -> dict[str, Any] | None:
            return next((d for d in pr.statuses_since(t_last) if d.get("watchdog") is True
                         and abs(float(d.get("u_applied", math.nan)) - s.safe_command) <= TOL),
                        None)
        t_rep: list[float] = []
        limit = s.watchdog_timeout + WATCHDOG_MARGIN_S

        def seen() -> bool:
            if not t_rep and reported() is not None:
                t_rep.append(time.monotonic())
            return bool(t_rep)
        pr.spin_until(seen, 3 * s.watchdog_timeout + 1.0)
        report_s = t_rep[0] - t_last if t_rep else None
        applied_s = None
        if s.mode == "realtime":
            pr.spin(max(0.0, t_last + limit + 0.05 - time.monotonic()))
            first = next((o for o in pr.outputs[n_before:]
                          if abs(o.u_applied - s.safe_command) <= TOL), None)
            applied_s = first.t - t_last if first else None
            later = [o for o in pr.outputs[n_before:] if first and o.t > first.t]
            steady = bool(later) and all(abs(o.u_applied - s.safe_command) <= TOL
                                         for o in later)
        else:
            steady = len(pr.outputs) == n_before   # lockstep: no step without a command
            applied_s = report_s
        self.measured["watchdog"] = {"timeout_s": s.watchdog_timeout, "report_s": report_s,
                                     "applied_s": applied_s}
        ok = report_s is not None and report_s <= limit and applied_s is not None and \
            applied_s <= limit and steady
        self.clause("watchdog", ok,
                    f"last command -> safe_command {s.safe_command:g} applied after "
                    f"{applied_s:.3f} s, reported after {report_s:.3f} s "
                    f"(timeout {s.watchdog_timeout:g} s)" if ok else
                    f"timeout {s.watchdog_timeout:g} s: report after {report_s}, applied after "
                    f"{applied_s}, held steadily: {steady}")

    def _status_clause(self, t_start: float) -> None:
        pr = self.probe
        reps = [d for d in pr.statuses_since(t_start) if d.get("event") != "safe_stop"]
        keys = ("node", "k", "samples", "done", "u_applied", "watchdog", "safe")
        ok = bool(reps) and all(all(key in d for key in keys) for d in reps) and \
            all(isinstance(d["k"], int) and isinstance(d["done"], bool) for d in reps)
        self.clause("status", ok, f"{len(reps)} {topics.GRAPH_STATUS} reports with "
                    f"{', '.join(keys)}" if ok else
                    f"{topics.GRAPH_STATUS} reports lack fields: {reps[-1:] or 'none seen'}")

    def _safe_stop(self) -> None:
        s, pr = self.spec, self.probe
        if not self._alive():
            self.clause("safe_stop", False, f"the plant exited early (code "
                        f"{self.proc.returncode})")
            return
        t0 = time.monotonic()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGINT)

        def said() -> bool:
            return any(d.get("event") == "safe_stop" and d.get("safe") is True and abs(
                float(d.get("u_applied", math.nan)) - s.safe_command) <= TOL
                for d in pr.statuses_since(t0))
        reported = pr.spin_until(lambda: said() or not self._alive(), STOP_TIMEOUT_S)
        reported = said() or pr.spin_until(said, QUIET_S)   # the report may trail the exit
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=max(0.1, t0 + STOP_TIMEOUT_S - time.monotonic()))
        rc = self.proc.poll()
        wall = time.monotonic() - t0
        self.measured["safe_stop_s"] = wall
        self.clause("safe_stop", reported and rc == 0,
                    f"SIGINT: safe_command {s.safe_command:g} reported, exit 0 after "
                    f"{wall:.2f} s" if reported and rc == 0 else
                    f"SIGINT: safe-stop report {'seen' if reported else 'missing'}, exit code "
                    f"{rc} after {wall:.2f} s")
