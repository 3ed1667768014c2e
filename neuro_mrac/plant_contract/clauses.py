"""The clauses of the plant contract (doc/plant_contract.md), checked against a running plant.

Handshake (the process runs, reports ready with the plant links, stays quiet before
``graph/start``), then per mode: lockstep (one step per command, limits, invalid
commands, watchdog, resume) or realtime (rate, applied commands, limits, invalid
commands, watchdog, resume); then the status fields and the safe stop on SIGINT.
Each clause is one :class:`~neuro_mrac.plant_contract.spec.Result`. For a plant of
r inputs every command has r entries and is compared entry by entry (``same``);
the limits clause drives every input past both of its own limits at once.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.plant_contract.plant import PlantProcess
from neuro_mrac.plant_contract.probe import Output, Probe, nan_command, short_command
from neuro_mrac.plant_contract.spec import (
    LOCKSTEP_STEPS,
    QUIET_S,
    REALTIME_MATCH,
    REALTIME_WINDOW_S,
    START_TIMEOUT_S,
    STEP_TIMEOUT_S,
    STOP_TIMEOUT_S,
    WATCHDOG_MARGIN_S,
    Result,
    Signal,
    Spec,
    key,
    same,
    text,
)

__all__ = ["Clauses"]



def rate_verdict(ks: list[int], intervals: np.ndarray, sample_time: float,
                 unpublished: set[int]) -> tuple[bool, str, set[int]]:
    """Realtime rate: (ok, what was seen, samples missing that no resync reports).

    The outputs' k increase by one but for the samples the plant says its own
    resynchronisations stepped unpublished (deadline misses, counted); any other gap or
    repeat is a lost or disordered message. The median interval is within 20 % of Ts.
    """
    if len(intervals) == 0:
        return False, "no samples", set()
    missing = set(range(ks[0], ks[-1] + 1)) - set(ks)
    lost = missing - unpublished
    ordered = ks == sorted(set(ks))
    median = float(np.median(intervals))
    ok = len(intervals) > 10 and ordered and not lost and \
        abs(median - sample_time) <= 0.2 * sample_time + 2e-4
    order = ("k repeated or out of order" if not ordered else
             f"k not consecutive: {len(lost)} samples missing that no resync reports" if lost
             else f"consecutive k but {len(missing)} samples the plant resynchronised over "
             "(deadline misses)" if missing else "consecutive k")
    return ok, (f"{len(ks)} samples, median interval {1e3 * median:.3f} ms "
                f"(Ts {1e3 * sample_time:g} ms), {order}"), lost

class Clauses:
    """The contract's clauses against one plant process, seen through one probe."""

    def __init__(self, spec: Spec, probe: Probe, plant: PlantProcess,
                 ready_timeout: float) -> None:
        self.spec, self.probe, self.plant = spec, probe, plant
        self.ready_timeout = ready_timeout
        self.results: list[Result] = []
        self.measured: dict[str, Any] = {}

    def clause(self, name: str, ok: bool, detail: str) -> bool:
        """Record one clause."""
        self.results.append(Result(name, bool(ok), detail))
        return bool(ok)

    def run_all(self) -> None:
        """Every clause in the contract's order; a failed handshake ends the check."""
        if not self.handshake():
            return
        t_start = self.probe.start()
        if self.spec.mode == "realtime":
            self.realtime(t_start)
        else:
            self.lockstep(t_start)
        self.status_clause(t_start)
        self.safe_stop()

    def handshake(self) -> bool:
        """The process runs, reports ready with the plant links, is quiet before the start."""
        pr = self.probe
        t0 = time.monotonic()
        got = pr.spin_until(lambda: not self.plant.alive() or any(
            d.get("ready") is True for _, d in pr.ready), self.ready_timeout)
        if not self.clause("process", self.plant.alive(),
                           "running" if self.plant.alive() else
                           f"exited with code {self.plant.proc.returncode} before it was ready"):
            return False
        rep = next((d for _, d in pr.ready if d.get("ready") is True), None)
        links_ok = rep is not None and topics.PLANT_COMMAND.name in rep.get("subs", {}) \
            and topics.PLANT_OUTPUT.name in rep.get("pubs", {})
        if not self.clause("ready", got and links_ok,
                           f"{topics.GRAPH_READY}: ready after {time.monotonic() - t0:.2f} s "
                           f"({rep.get('node')}, pubs {rep.get('pubs')}, subs {rep.get('subs')})"
                           if got and rep else f"no ready report within {self.ready_timeout:g} s"
                           if not got else f"report lacks the plant links: {rep}"):
            return False
        if "lifecycle" in rep and not self.bring_up(rep):
            return False
        pr.spin(QUIET_S)
        self.clause("quiet_before_start", not pr.outputs and not pr.invalid,
                    "no output before graph/start" if not pr.outputs else
                    f"{len(pr.outputs)} outputs before graph/start")
        pr.outputs.clear()
        return True

    def bring_up(self, rep: dict[str, Any]) -> bool:
        """A managed plant (its report says ``lifecycle``): configure, then activate."""
        client = self.probe.lifecycle(str(rep.get("node")))
        t0 = time.monotonic()
        done = client.available(self.ready_timeout)
        for transition in ("configure", "activate"):
            if done:
                done = bool(client.change(transition, self.ready_timeout))
        state = client.state(self.ready_timeout)
        why = next((d.get("error") for _, d in reversed(self.probe.ready) if d.get("error")),
                   None)
        return self.clause("lifecycle", done and state == "active",
                           f"configured and activated (lifecycle_msgs ChangeState) in "
                           f"{time.monotonic() - t0:.2f} s, state {state}" if done else
                           f"configure/activate failed, state {state}"
                           + (f": {why}" if why else ""))

    def start_clause(self, t_start: float) -> bool:
        """y(0) arrives soon after graph/start, in the contract's layout."""
        pr = self.probe
        ok = pr.spin_until(lambda: bool(pr.outputs) or bool(pr.invalid), START_TIMEOUT_S)
        first = pr.outputs[0] if pr.outputs else None
        layout = pr.layouts[0] if pr.layouts else None
        good = ok and first is not None and first.k == 0 and layout in (
            None, [], ["k", *topics.PLANT_OUTPUT.fields])
        return self.clause(
            "start", good,
            f"y(0) = {text(first.y)} after {first.t - t_start:.3f} s, layout {layout}"
            if good else f"no valid y(0) within {START_TIMEOUT_S:g} s of graph/start "
                         f"(outputs {[o.k for o in pr.outputs[:3]]}, invalid {pr.invalid[:3]})")

    # ------------------------------------------------------------ lockstep
    def step(self, k: int, u: Signal, raw: bytes | None = None) -> Output | None:
        """Send u(k) (or ``raw``) and wait for y(k+1); return it, or None."""
        pr = self.probe
        if raw is None:
            pr.send(k, u)
        else:
            pr.send_raw(raw)
        pr.spin_until(lambda: pr.output_for(k + 1) is not None or bool(pr.invalid),
                      STEP_TIMEOUT_S if raw is None else QUIET_S)
        return pr.output_for(k + 1)

    def lockstep(self, t_start: float) -> None:
        """Lockstep: one step per command, limits, invalid commands, watchdog, resume."""
        s, pr = self.spec, self.probe
        if not self.start_clause(t_start):
            return
        a, b = s.active
        k, bad = 0, []
        for i in range(LOCKSTEP_STEPS):
            u = a if i % 2 == 0 else b
            o = self.step(k, u)
            if o is None or not same(o.u_applied, u) or not np.isfinite(o.y).all():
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
        over = self.step(k, s.u_max + abs(s.u_max - s.u_min))
        under = over and self.step(k + 1, s.u_min - abs(s.u_max - s.u_min))
        ok = over is not None and under is not None and same(over.u_applied, s.u_max) \
            and same(under.u_applied, s.u_min)
        self.clause("limits", ok, f"out-of-range commands applied as {text(over.u_applied)} "
                    f"and {text(under.u_applied)} (limits {text(s.u_min)}, {text(s.u_max)})"
                    if ok else f"got {over} / {under}, expected u_applied {text(s.u_max)} / "
                    f"{text(s.u_min)}")
        k += 2
        # invalid commands
        n_before = len(pr.outputs)
        self.step(k, 0.0, nan_command(k, s.n_inputs))
        self.step(k, 0.0, short_command(k))
        nothing = len(pr.outputs) == n_before and not pr.invalid
        o = self.step(k, a)
        ok = nothing and o is not None and same(o.u_applied, a)
        self.clause("rejects_invalid", ok,
                    "NaN and wrong-length u(k) ignored (no step); the next valid u(k) applied"
                    if ok else f"after invalid commands: {len(pr.outputs) - n_before} outputs "
                    f"(invalid {pr.invalid[:3]}), then {o}")
        k += 1
        # watchdog, then resume
        self.watchdog()
        o = self.step(k, b)
        # The plant's state is its latest graph/status report. One writer's reports arrive
        # in the order they were sent, but not in order with plant/output: a periodic
        # report sent while the watchdog was still engaged can arrive after y(k+1).
        def released() -> bool:
            return bool(pr.statuses) and not pr.statuses[-1][1].get("watchdog")
        pr.spin_until(released, STEP_TIMEOUT_S)
        resumed = o is not None and same(o.u_applied, b) and released()
        self.clause("resume", resumed, "the next command stepped the plant and released the "
                    "watchdog" if resumed else f"after the watchdog: {o}, latest status "
                    f"{pr.statuses[-1][1] if pr.statuses else None}")

    # ------------------------------------------------------------ realtime
    def unpublished(self) -> set[int]:
        """The samples the plant's own resyncs stepped unpublished (its latest graph/status)."""
        latest = next((d for _, d in reversed(self.probe.statuses) if "resynced" in d), {})
        return {k for g in latest.get("resynced", {}).get("gaps", [])
                for k in range(g["from"], g["to"])}

    def span(self, seconds: float, samples: int) -> float:
        """How long a realtime clause watches: ``seconds``, or ``samples`` samples if longer.

        The windows were sized at Ts = 1-4 ms; at a longer Ts they hold as many samples.
        """
        return max(seconds, samples * self.spec.sample_time)

    def realtime(self, t_start: float) -> None:
        """Realtime: rate, applied commands, limits, invalid commands, watchdog, resume."""
        s, pr = self.spec, self.probe
        a, b = s.active
        plan: dict[str, Any] = {"u": lambda k: a if (k // 50) % 2 == 0 else b}
        pr.responder = lambda k: plan["u"](k) if plan["u"] is not None else None
        if not self.start_clause(t_start):
            return
        pr.spin(self.span(REALTIME_WINDOW_S, 30))
        outs = [o for o in pr.outputs if o.t >= pr.outputs[0].t]
        ts = np.diff([o.t for o in outs])
        ks = [o.k for o in outs]
        # a stall of the host makes the plant resynchronise to the wall clock, stepping
        # samples unpublished: wait for the status that reports them (none: at once)
        pr.spin_until(lambda: not rate_verdict(ks, ts, s.sample_time, self.unpublished())[2],
                      STEP_TIMEOUT_S)
        rate_ok, seen, _ = rate_verdict(ks, ts, s.sample_time, self.unpublished())
        self.clause("realtime_rate", rate_ok, seen)
        applied = [(o, pr.sent.get(o.k - 1)) for o in outs[1:]]
        match = [same(o.u_applied, c[1]) for o, c in applied if c is not None]
        frac = float(np.mean(match)) if match else 0.0
        # a sample that did not apply its command held the one before (or the safe one)
        held = all(same(o.u_applied, c[1]) or same(o.u_applied, p.u_applied)
                   or same(o.u_applied, s.safe_command)
                   for (o, c), p in zip(applied, outs, strict=False) if c is not None)
        self.measured["realtime_applied_fraction"] = frac
        self.clause("realtime_applies", frac >= REALTIME_MATCH and held,
                    f"{100 * frac:.1f}% of samples applied the command sent for the previous "
                    f"one, the rest held the last command (deadline misses)" if held else
                    "a sample applied neither its command nor the held one")
        # limits
        plan["u"] = lambda k: s.u_max + 1.0 if (k // 5) % 2 == 0 else s.u_min - 1.0
        t0 = time.monotonic()
        pr.spin(self.span(0.1, 20))
        seen = {key(o.u_applied) for o in pr.outputs if o.t > t0 + 0.01}
        allowed = {key(v) for v in (s.u_max, s.u_min, a, b, s.safe_command)}
        ok = seen <= allowed and key(s.u_max) in seen and key(s.u_min) in seen
        self.clause("limits", ok, f"out-of-range commands applied as "
                    f"{sorted(v[0] if len(v) == 1 else v for v in seen)}")
        # invalid commands: NaN then wrong length, while the plant holds b
        plan["u"] = lambda k: b
        pr.spin(self.span(0.05, 10))
        bad_kinds = iter([nan_command, short_command] * 20)

        def invalid(k: int) -> None:
            kind = next(bad_kinds, nan_command)
            pr.send_raw(kind(k, s.n_inputs) if kind is nan_command else kind(k))
        plan["u"] = None
        pr.responder = lambda k: invalid(k)
        t0 = time.monotonic()
        pr.spin(self.span(0.04, 5))
        during = [o for o in pr.outputs if o.t > t0 + 0.002]
        held = bool(during) and all(same(o.u_applied, b) for o in during) \
            and not pr.invalid
        self.clause("rejects_invalid", held,
                    f"{len(during)} samples under NaN/wrong-length commands kept u_applied = "
                    f"{text(b)} (the last valid command)" if held else
                    f"u_applied under invalid commands: "
                    f"{sorted({key(o.u_applied) for o in during})[:5]}, "
                    f"invalid {pr.invalid[:3]}")
        pr.responder = None
        self.watchdog()
        plan["u"] = lambda k: a
        pr.responder = lambda k: plan["u"](k)
        t_res = time.monotonic()
        pr.spin(self.span(0.3, 25))
        settle = self.span(0.05, 5)
        back = [o for o in pr.outputs if o.t > t_res + settle]
        frac = float(np.mean([same(o.u_applied, a) for o in back])) if back else 0.0
        resumed = frac >= REALTIME_MATCH and not (pr.statuses_since(t_res + settle) or [{}])[
            -1].get("watchdog")
        self.clause("resume", resumed, "commands applied again, watchdog released"
                    if resumed else
                    f"after resuming: u_applied {[text(o.u_applied) for o in back[-3:]]}")
        pr.responder = None

    # ------------------------------------------------------------ both modes
    def watchdog(self) -> None:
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
                         and same(d.get("u_applied"), s.safe_command)), None)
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
                          if same(o.u_applied, s.safe_command)), None)
            applied_s = first.t - t_last if first else None
            later = [o for o in pr.outputs[n_before:] if first and o.t > first.t]
            steady = bool(later) and all(same(o.u_applied, s.safe_command) for o in later)
        else:
            steady = len(pr.outputs) == n_before   # lockstep: no step without a command
            applied_s = report_s
        self.measured["watchdog"] = {"timeout_s": s.watchdog_timeout, "report_s": report_s,
                                     "applied_s": applied_s}
        ok = report_s is not None and report_s <= limit and applied_s is not None and \
            applied_s <= limit and steady
        self.clause("watchdog", ok,
                    f"last command -> safe_command {text(s.safe_command)} applied after "
                    f"{applied_s:.3f} s, reported after {report_s:.3f} s "
                    f"(timeout {s.watchdog_timeout:g} s)" if ok else
                    f"timeout {s.watchdog_timeout:g} s: report after {report_s}, applied after "
                    f"{applied_s}, held steadily: {steady}")

    def status_clause(self, t_start: float) -> None:
        """Every graph/status report since the start carries the contract's fields."""
        pr = self.probe
        reps = [d for d in pr.statuses_since(t_start) if topics.STATUS_EVENT_KEY not in d]
        keys = ("node", "k", "samples", "done", "u_applied", "watchdog", "safe")
        ok = bool(reps) and all(all(key in d for key in keys) for d in reps) and \
            all(isinstance(d["k"], int) and isinstance(d["done"], bool) for d in reps)
        self.clause("status", ok, f"{len(reps)} {topics.GRAPH_STATUS} reports with "
                    f"{', '.join(keys)}" if ok else
                    f"{topics.GRAPH_STATUS} reports lack fields: {reps[-1:] or 'none seen'}")

    def safe_stop(self) -> None:
        """SIGINT: the plant reports safe_command applied and exits 0."""
        s, pr = self.spec, self.probe
        if not self.plant.alive():
            self.clause("safe_stop", False, f"the plant exited early (code "
                        f"{self.plant.proc.returncode})")
            return
        t0 = time.monotonic()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.plant.proc.pid, signal.SIGINT)

        def said() -> bool:
            return any(d.get("event") == "safe_stop" and d.get("safe") is True
                       and same(d.get("u_applied"), s.safe_command)
                       for d in pr.statuses_since(t0))
        reported = pr.spin_until(lambda: said() or not self.plant.alive(), STOP_TIMEOUT_S)
        reported = said() or pr.spin_until(said, QUIET_S)   # the report may trail the exit
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.plant.proc.wait(timeout=max(0.1, t0 + STOP_TIMEOUT_S - time.monotonic()))
        rc = self.plant.proc.poll()
        wall = time.monotonic() - t0
        self.measured["safe_stop_s"] = wall
        self.clause("safe_stop", reported and rc == 0,
                    f"SIGINT: safe_command {text(s.safe_command)} reported, exit 0 after "
                    f"{wall:.2f} s" if reported and rc == 0 else
                    f"SIGINT: safe-stop report {'seen' if reported else 'missing'}, exit code "
                    f"{rc} after {wall:.2f} s")
