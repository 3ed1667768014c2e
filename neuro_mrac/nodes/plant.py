"""The plant contract every plant node honours (doc/plant_contract.md), in one place.

lockstep: on ``graph/start`` (or at once with ``autostart``) publish y(0); then
y(k+1) as soon as u(k) arrives, until the run's N samples are out.
realtime: sample on a wall-clock schedule k*Ts; a u(k) not there by sample
k+1 is not waited for (the last command is held and a deadline miss counted),
and the publishing jitter against the schedule is recorded. After an overrun
of this process the overdue samples are taken back to back; more than
``RESYNC_BACKLOG_S`` of them are stepped without being published (one gap,
counted as a resync) and the newest is published on time.
lockstep: a command for a later sample than the one waited for means that
one was lost; the run fails at once naming it.
Both modes: no valid command for ``watchdog_timeout`` s engages the watchdog
(safe_command becomes the applied command, reported once in the log, on
``graph/status`` and in the stats) until commands return; the end of the run
and any shutdown apply safe_command too. ``plant_sim`` (a model) and
``plant_hw`` (a device driver) are the two subclasses.

Speed-up (the plumbing parameter ``speedup`` N, realtime only): the clock's period is
sample_time / N of wall time and ``watchdog_timeout`` counts plant time (N times less
wall time), so each sample behaves as at 1x; a subclass refuses N > 1 for a plant that
is not simulated (``plant_hw``: a device that does not say it simulates at N).

Sizes: y has n entries and u r (``n_outputs``, ``n_inputs``); u_min, u_max and
safe_command are per input (a number: the same for every input), and a command
is clamped input by input. For n = r = 1 every value is the float it always was.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core.actuator import saturate
from neuro_mrac.core.loop import RUNAWAY_LIMIT
from neuro_mrac.core.run_length import samples_in_run
from neuro_mrac.nodes.aligner import MAX_GAPS_KEPT
from neuro_mrac.nodes.diagnostics import latency_percentiles, plant_report
from neuro_mrac.nodes.discovery import discovered_subscribers
from neuro_mrac.nodes.loop_node import LoopNode
from neuro_mrac.nodes.parameters import per_input
from neuro_mrac.nodes.spinner import Periodic

__all__ = ["PlantNode", "Signal", "as_report"]

# A plant signal: a float for a 1 x 1 plant, else an array of its n or r entries.
Signal = float | np.ndarray

STATUS_PERIOD_S = 0.2
WATCHDOG_POLL_S = 0.005   # how often a silent command link is checked (bounds the latency)
SAFE_STOP_ACK_S = 0.5     # at shutdown, wait this long for the safe-stop report to be acked


def as_report(value: Signal) -> float | list[float]:
    """A signal for a JSON report: a float, or one float per entry."""
    return float(value) if np.ndim(value) == 0 else [float(v) for v in np.ravel(value)]


def _text(value: Signal) -> str:
    return f"{value:g}" if np.ndim(value) == 0 else "[" + ", ".join(
        f"{v:g}" for v in np.ravel(value)) + "]"


def _ran_away(y: Signal) -> bool:
    """Whether y is not finite or beyond RUNAWAY_LIMIT (any entry)."""
    if np.ndim(y) == 0:
        return not math.isfinite(y) or abs(y) > RUNAWAY_LIMIT
    return not bool(np.all(np.isfinite(y))) or float(np.max(np.abs(y))) > RUNAWAY_LIMIT


class PlantNode(LoopNode):
    """The plant contract: publishes plant/output, applies plant/command, reports status.

    A subclass supplies the plant itself: :meth:`open_plant`, :meth:`plant_reset`
    (y(0)), :meth:`plant_step` (apply u(k), return y(k+1); None when no sample could
    be taken and the run has been ended), and optionally :meth:`command_accepted`
    (a realtime command that arrived in time) and :meth:`apply_safe` (the applied
    command became safe_command). ``plant_sim`` steps a model; ``plant_hw`` a device.
    """

    def open_plant(self) -> None:
        """Build the plant (subclasses)."""

    def plant_reset(self) -> Signal:
        """y(0) (subclasses)."""
        raise NotImplementedError

    def plant_step(self, u: Signal) -> Signal | None:
        """Apply u over one sample and return the next output (subclasses).

        The sample reports ``self.u_held`` (= u) as applied; a subclass that could
        not apply u (a device fault) sets it to what the actuator really held.
        """
        raise NotImplementedError

    def command_accepted(self, u: Signal) -> None:
        """A realtime command arrived in time for its sample (hardware writes it now)."""

    def apply_safe(self) -> None:
        """safe_command became the applied command (hardware writes the safe state)."""

    commanding = True        # False: commands are not taken (plant_hw not active)
    REPORT = staticmethod(plant_report)

    def setup(self) -> None:
        """Build the plant block and its links."""
        p = self.params
        self.open_plant()
        self.n = samples_in_run(p)
        # realtime: one sample every Ts of wall time, or Ts / speedup against a simulated
        # plant rehearsed faster than real time (the plant still steps Ts per sample)
        self.period = self.wall_period()
        self.u_min, self.u_max, self.safe_command = (
            per_input(p[key], self.n_inputs, self.siso)
            for key in ("u_min", "u_max", "safe_command"))
        # plant time: at a speed-up the same samples of silence engage it
        self.watchdog = float(p["watchdog_timeout"]) / self.speedup
        self.add_input(topics.PLANT_COMMAND, aligned=False)
        self.add_output(topics.PLANT_OUTPUT)
        self.add_control(topics.GRAPH_START, self._on_start)
        self.started = False
        self.done = False
        self.k = 0                 # index of the last output published
        # the command applied over [k-1, k)
        self.u_held: Signal = 0.0 if self.siso else np.zeros(self.n_inputs)
        self.pending: dict[int, Signal] = {}
        self.misses = 0
        self.miss_samples: list[int] = []   # the first misses, to see where they cluster
        self.clipped = 0
        self.jitter: list[float] = []
        self.t_start = self.t_end = 0.0
        self._tick_entry: Periodic | None = None   # realtime: the sampling schedule
        self.last_command_t = 0.0
        # Watchdog (as a hardware driver has): no valid command for watchdog_timeout s
        # -> safe_command is the applied command until commands return.
        self.watchdog_engaged = False
        self.watchdog_engagements = 0
        self.watchdog_latency_s: list[float] = []   # last command -> engagement, per event
        self.watchdog_events: list[dict[str, Any]] = []  # engaged/released k, monotonic t
        self.backlog = self.resync_backlog()
        self.gaps: list[dict[str, Any]] = []     # realtime overruns stepped unpublished
        self.skipped = 0
        self.resyncs = 0
        self.window = 1000   # lockstep: a command further ahead is a stray, not a loss
        self.safe_stop: dict[str, Any] | None = None
        self._watchdog_entry: Periodic | None = None
        self._watch(self.watchdog)
        self.every(0.1, self._retune_idle)
        self.every(STATUS_PERIOD_S, self._status)
        self.last_progress_t = time.monotonic()
        self._stall_logged = -1
        self.every(0.5, self._check_command_stall)
        self._reports: dict[str, dict[str, Any]] = {}
        if p["autostart"]:
            self.add_control(topics.GRAPH_READY, self._on_ready_report)
            self.every(0.1, self._autostart)

    # ------------------------------------------------------------ start / end
    def _autostart(self) -> None:
        if not self.started and self.is_ready(*self.match_counts()) and self._graph_matched():
            self.log.info("autostart: every link matched")
            self._begin()

    def _graph_matched(self) -> bool:
        """Every link of the whole graph matched, from both ends (what the orchestrator checks).

        Each loop node reports its match counts on graph/ready; a publisher has reached
        its readers only when its count covers every subscription discovery shows on the
        topic and those include every graph node by name (a count alone can be made up by
        a foreign subscriber, ``ros2 topic echo`` or a probe, and a graph node not matched
        yet would never get sample 0).
        """
        me = {"ready": True, "pubs": self.match_counts()[0]}
        # this node publishes the plant's topic whatever its own name (plant_sim, plant_hw)
        reports = dict(self._reports, **{self.NAME: me, topics.PLANT_OUTPUT.publisher: me})
        for t in topics.DATA_TOPICS:
            count, seen = discovered_subscribers(self.node, t.name)
            graph = {n for n in t.subscribers if n != "recorder"}
            rep = reports.get(t.publisher)
            if not graph <= seen or rep is None or not rep.get("ready") \
                    or rep.get("pubs", {}).get(t.name, 0) < count:
                return False
        return all(reports.get(n, {}).get("ready") for t in topics.DATA_TOPICS
                   for n in t.subscribers if n != "recorder")

    def _on_ready_report(self, data: dict[str, Any]) -> None:
        name = data.get("node")
        if isinstance(name, str):
            self._reports[name.rsplit("/", 1)[-1]] = data

    def _on_start(self, data: dict[str, Any]) -> None:
        if not self.started:
            self._begin()

    def _begin(self) -> None:
        self.started = True
        y0 = self.plant_reset()
        self.t_start = self.last_command_t = time.monotonic()
        if self.done:   # the plant failed at its first reading
            return
        if self.mode == "realtime":
            self._tick_entry = self.every(self.period, self._tick, start=self.t_start)
            self._emit(0, y0, self.u_held, self.t_start)
        else:
            self._emit(0, y0, self.u_held, None)

    def _emit(self, k: int, y: Signal, u_applied: Signal, scheduled: float | None) -> None:
        self.k = k
        self.last_progress_t = time.monotonic()
        self.publish(topics.PLANT_OUTPUT.name, k, (y, u_applied))
        if scheduled is not None:
            self.jitter.append(time.monotonic() - scheduled)
        if _ran_away(y):
            self._finish(f"plant output ran away at sample {k} (y = {as_report(y)!r})")

    def _finish(self, failure: str | None = None) -> None:
        if self.done:
            return
        self.done = True
        self.t_end = time.monotonic()
        if self._tick_entry is not None:
            self.schedule.cancel(self._tick_entry)
        if failure:
            self.failure = failure
            self.log.error(failure)
        self.u_held = self.safe_command   # the run is over: nothing may stay switched on
        self.apply_safe()
        self._status()

    # ------------------------------------------------------------ commands
    def _command_value(self, u: Signal) -> Signal:
        """The command clamped to [u_min, u_max] input by input (clamped anywhere: counted)."""
        if self.siso:
            if not self.u_min <= u <= self.u_max:
                self.clipped += 1
                u = saturate(u, self.u_min, self.u_max)
            return u
        inside = (self.u_min <= u) & (u <= self.u_max)
        if not inside.all():
            self.clipped += 1
            u = np.minimum(self.u_max, np.maximum(self.u_min, u))
        return u

    def on_message(self, name: str, k: int, payload: np.ndarray) -> None:
        """u(k) from the controller."""
        if not self.started or self.done:
            self.drop(name, "not_running", f"command for sample {k} outside the run")
            return
        if self.mode == "realtime":
            if k < self.k:
                self.drop(name, "late", f"command for sample {k} arrived after sample "
                                        f"{k + 1} was taken")
            elif k > self.k or k in self.pending:
                self.drop(name, "stale" if k in self.pending else "future",
                          f"command for sample {k}, plant at sample {self.k}")
            else:
                self.pending[k] = u = self._command_value(self._command(payload))
                self._command_arrived()
                self.command_accepted(u)
            return
        if self.k < k <= self.k + self.window:
            # one publisher, in-order delivery: u(self.k) can no longer come
            self.fail(f"lockstep input lost: {name}[{self.k}] lost: {name}[{k}] arrived "
                      "first")
            return
        if k != self.k:
            self.drop(name, "stale" if k < self.k else "future",
                      f"command for sample {k}, plant waits for {self.k}")
            return
        if self.tunables.pending:
            self.retune(k)
        u = self._command_value(self._command(payload))
        self.u_held = u
        self._command_arrived()
        if k >= self.n - 1:
            self._finish()
            return
        self._step(k, u, None)

    def _command(self, payload: np.ndarray) -> Signal:
        (u,) = self.values(topics.PLANT_COMMAND, payload)
        return u

    def _step(self, k: int, u: Signal, scheduled: float | None, publish: bool = True) -> bool:
        """Apply u(k) and publish y(k+1); False when the plant could not take the sample.

        ``publish`` False (a realtime catch-up) steps without publishing unless y(k+1)
        ran away, which is always reported.
        """
        y = self.plant_step(u)
        if y is None:
            return False
        if not publish and not _ran_away(y):
            self.k = k + 1
            return True
        self._emit(k + 1, y, self.u_held, scheduled)
        return True

    def _tick(self) -> None:
        """Realtime: take every sample that is due (catching up after an overrun)."""
        if self.tunables.pending:
            self.retune(self.k)
        now = time.monotonic()
        due = int((now - self.t_start) / self.period)    # the newest sample due by now
        # Far behind (this process stalled): step the overdue samples without publishing
        # them and publish the newest on time, instead of a burst of stale outputs.
        silent_below = due if due - self.k > self.backlog else 0
        gap_from = self.k + 1
        while not self.done and self.t_start + (self.k + 1) * self.period <= now:
            k = self.k
            u = self.pending.pop(k, None)
            if u is None and not self.commanding:    # deactivated: no miss, safe
                u = self.safe_command
            elif u is None:
                self.misses += 1
                if len(self.miss_samples) < 100:
                    self.miss_samples.append(k)
                self._check_watchdog()
                u = self.safe_command if self.watchdog_engaged else self.u_held
            self.u_held = u
            if k >= self.n - 1:
                self._finish()
                return
            if not self._step(k, u, self.t_start + (k + 1) * self.period,
                              publish=k + 1 >= silent_below):
                return
        if silent_below and self.k + 1 > gap_from:
            gap = self.k - gap_from
            self.resyncs += 1
            self.skipped += gap
            if len(self.gaps) < MAX_GAPS_KEPT:
                self.gaps.append({"from": gap_from, "to": self.k, "skipped": gap,
                                  "t": time.monotonic()})

    # ------------------------------------------------------------ parameters
    def on_retune(self, changes: dict[str, Any]) -> None:
        """watchdog_timeout and safe_command, in force from the next sample on."""
        super().on_retune(changes)
        if "safe_command" in changes:
            self.safe_command = per_input(changes["safe_command"], self.n_inputs, self.siso)
            if self.watchdog_engaged or self.done:   # what the actuators hold now
                self.u_held = self.safe_command
                self.apply_safe()
        if "watchdog_timeout" in changes:
            self.watchdog = float(changes["watchdog_timeout"]) / self.speedup   # wall seconds
            self._watch(self.watchdog)

    def _watch(self, timeout: float) -> None:
        """Check the command link every min(WATCHDOG_POLL_S, timeout / 4) s (0: not at all)."""
        if self._watchdog_entry is not None:
            self.schedule.cancel(self._watchdog_entry)
            self._watchdog_entry = None
        if timeout > 0:
            self._watchdog_entry = self.every(min(WATCHDOG_POLL_S, timeout / 4),
                                              self._check_watchdog)

    def _retune_idle(self) -> None:
        """Outside a run (not started, or over) a set applies at once, not at a sample."""
        if self.tunables.pending and (not self.started or self.done):
            self.retune(self.k)

    # ------------------------------------------------------------ watchdog / safe stop
    def _check_watchdog(self) -> None:
        """Engage when no valid command came for watchdog_timeout s during the run."""
        if self.watchdog <= 0 or self.watchdog_engaged or not self.started or self.done \
                or not self.commanding:
            return
        silent = time.monotonic() - self.last_command_t
        if silent <= self.watchdog:
            return
        self.watchdog_engaged = True
        self.watchdog_engagements += 1
        self.watchdog_latency_s.append(silent)
        if len(self.watchdog_events) < MAX_GAPS_KEPT:
            self.watchdog_events.append({"engaged_k": self.k, "engaged_t": time.monotonic(),
                                         "released_k": None, "released_t": None})
        # realtime: the next samples step with it; lockstep: held as the applied command
        # (a lockstep plant steps only on a command, but a driver's output stays on).
        self.u_held = self.safe_command
        self.apply_safe()
        if self.watchdog_engagements == 1:
            self.log.warning(f"watchdog: no valid {topics.PLANT_COMMAND.name} for "
                             f"{silent:.3f} s (timeout {self.watchdog:g} s) at sample "
                             f"{self.k}: applying safe_command = {_text(self.safe_command)} "
                             "(further engagements are only counted)")
        self._status()

    def _command_arrived(self) -> None:
        """A valid command: feed the watchdog, release it if it was engaged."""
        self.last_command_t = time.monotonic()
        if self.watchdog_engaged:
            self.watchdog_engaged = False
            ev = self.watchdog_events[-1] if self.watchdog_events else None
            if ev is not None and ev["released_k"] is None:
                ev.update(released_k=self.k, released_t=self.last_command_t)
            if self.watchdog_engagements == 1:
                self.log.info(f"watchdog: commands resumed at sample {self.k}")
            self._status()

    def spin_ended(self) -> None:
        """Whatever ended the spin loop (end of run, SIGINT, SIGTERM, an error): stop safe."""
        self._stop_safe()

    def _stop_safe(self) -> None:
        """Apply safe_command and say so: one log line, graph/status, the final stats."""
        self.u_held = self.safe_command
        self.apply_safe()
        safe = as_report(self.safe_command)
        self.safe_stop = {"u_applied": safe, "k": self.k, "started": self.started}
        self.log.info(f"stopping: applied safe_command = {_text(self.safe_command)}")
        report = {"node": self.NAME, "event": "safe_stop", "k": self.k, "done": self.done,
                  "samples": self.n, "u_applied": safe, "safe": True}
        try:
            self.publish_json(self.status_pub, report)
            self.status_pub.wait_for_all_acked(
                self._rclpy.duration.Duration(seconds=SAFE_STOP_ACK_S))
        except Exception as exc:  # noqa: BLE001 - the context may already be shut down
            self.log.warning(f"safe-stop report not sent: {exc}")

    def _check_command_stall(self) -> None:
        if self.mode != "lockstep" or not self.started or self.done:
            return
        waited = time.monotonic() - self.last_progress_t
        if waited >= self.stall_timeout and self._stall_logged != self.k:
            self._stall_logged = self.k
            self.log.error(f"stalled: sample {self.k} has waited {waited:.1f} s for "
                           f"{topics.PLANT_COMMAND.name}[{self.k}]")

    # ------------------------------------------------------------ reporting
    def _status(self) -> None:
        if not self.started:
            return
        end = self.t_end if self.done else time.monotonic()
        wall = max(end - self.t_start, 1e-9)
        samples = self.k + 1
        report = {"node": self.NAME, "k": self.k, "samples": self.n, "done": self.done,
                  "mode": self.mode, "deadline_misses": self.misses,
                  "wall_s": wall, "samples_per_s": samples / wall,
                  "u_applied": as_report(self.u_held), "watchdog": self.watchdog_engaged,
                  "watchdog_engagements": self.watchdog_engagements,
                  "safe": self.watchdog_engaged or self.done,
                  # the samples a realtime overrun stepped unpublished, so a reader of
                  # plant/output can tell them from lost messages
                  "resynced": {"count": self.resyncs, "skipped": self.skipped,
                               "gaps": self.gaps}}
        if self.done:
            report.update(produced=samples, failure=self.failure,
                          jitter=latency_percentiles(self.jitter), clipped_commands=self.clipped)
        self.publish_json(self.status_pub, report)

    def stats(self) -> dict[str, Any]:
        """Counters plus deadline misses and jitter."""
        out = super().stats()
        if self.started:
            wall = max((self.t_end if self.done else time.monotonic()) - self.t_start, 1e-9)
            out.update(wall_s=wall, samples_per_s=(self.k + 1) / wall)
        out.update(deadline_misses=self.misses, missed_samples=self.miss_samples,
                   jitter=latency_percentiles(self.jitter),
                   samples=self.k + 1 if self.started else 0, done=self.done,
                   clipped_commands=self.clipped,
                   watchdog={"timeout_s": self.watchdog, "engagements": self.watchdog_engagements,
                             "latency_s": self.watchdog_latency_s[:100],
                             "engaged": self.watchdog_engaged,
                             "events": self.watchdog_events},
                   resynced={"count": self.resyncs, "skipped": self.skipped,
                             "gaps": self.gaps},
                   safe_stop=self.safe_stop)
        return out
