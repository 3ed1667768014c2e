"""The simulated rig behind ``neuro-mrac rig-sim``: a plant model on its own clock.

The config's ``plant_sim`` model steps once per sample, applying what its actuators
hold; the protocol side (a Modbus server, a line protocol;
``neuro_mrac.hardware.rig_sim``) reads its outputs and writes its actuators. A reading
takes the step that is due (half a period or more since the last one), so what it reads
holds every command written before it, as a tank integrating its pumps continuously
would; the rig's own clock steps the plant when no reading comes for 1.5 periods (a
stalled client, a mute link). A free-running step instead samples the actuators at a
phase the first write sets: when that falls between a sample's reading and its write
(the client's own read time after its first reading: 2.5 ms over Modbus RTU), every
step applies the previous sample's command, a sample of dead time the plant does not
have (Example 5 over RTU at Ts = 10 ms: y(k+1) answered u(k-1), settled rmse 4.8 gal).

A plant of n outputs and r inputs (the quadruple tank) has n outputs and
r commands: ``output(i)`` reads y[i] as the faults make it read, ``to_u`` turns the
actuators' states into the r-vector u (the register map's ``index`` fields).

``speedup`` N > 1 rehearses a slow rig faster than real time: one step of
``sample_time`` of plant time every ``sample_time / N`` of wall time, so the plant's
behaviour per sample is the one of the real rig (the identification a Modbus client
reads says so: ``neuro_mrac.hardware.identity``). The communication watchdog stays in
wall seconds, as an I/O module's own.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.sizes import plant_sizes
from neuro_mrac.core.vector_plants import as_scalar

__all__ = ["FAULTS", "HISTORY", "OUT_OF_RANGE", "Rig", "STATE_PERIOD_S"]

FAULTS = ("mute", "nan", "range", "garbage", "drop", "clear")
STATE_PERIOD_S = 0.05
OUT_OF_RANGE = 1.0e6      # what a `range` fault makes an output read (plant units)
HISTORY = 400             # actuator writes kept in the state file
class Rig:
    """The plant on its own clock, its actuators, faults and the state snapshot."""

    def __init__(self, config: Any, safe: dict[str, float],
                 to_u: Callable[[dict[str, float]], np.ndarray], comm_watchdog: float,
                 state_path: str | None, speedup: float = 1.0) -> None:
        p = config.params("plant_sim")
        self.model = p["model"]
        self.n, self.r = plant_sizes(p)
        plant = make_plant(p, seeds.generator(p["seed"], seeds.DISTURBANCE))
        self.siso = (self.n, self.r) == (1, 1)
        self.plant = as_scalar(plant) if self.siso else plant
        self.ts = float(p["sample_time"])
        self.speedup = float(speedup)
        self.wall_period = self.ts / self.speedup
        self.y = self._reading(self.plant.reset())
        self.lock = threading.Lock()
        self.actuators = dict(safe)
        self.safe = dict(safe)
        self.to_u = to_u
        self.u = np.asarray(to_u(self.actuators), dtype=float).reshape(self.r)
        self.comm_watchdog = comm_watchdog
        self.state_path = state_path
        self.faults: set[str] = set()
        self.events: list[dict[str, Any]] = []
        self.history: list[dict[str, Any]] = []
        self.last_write: dict[str, dict[str, Any]] = {}
        self.requests = 0
        self.writes = 0
        self.first_request_t: float | None = None
        self.last_request_t = time.monotonic()
        self.comm_lost = False
        self.safe_since: float | None = None   # when the actuators last entered the safe state
        self.steps = 0
        self.last_step_t = 0.0     # when the latest step was taken (wall clock)
        self.step_lock = threading.Lock()
        self.driven_t: float | None = None   # the first write over the link
        self.driven = threading.Event()
        self.stop = threading.Event()
        self.drop_hook: Any = None     # the drop fault: close the link
        self.replug_hook: Any = None   # a pty's: a new one under the same name

    def clock(self) -> str:
        """The clock in words: ``Ts 0.1 s`` or ``Ts 0.1 s at 10x (a step every 10 ms)``."""
        if self.speedup == 1.0:
            return f"Ts {self.ts:g} s"
        return (f"Ts {self.ts:g} s at {self.speedup:g}x (a step every "
                f"{self.wall_period * 1e3:g} ms)")

    def _reading(self, y: Any) -> np.ndarray:
        return np.asarray(y, dtype=float).reshape(self.n)

    # ------------------------------------------------------------ protocol side
    def served(self) -> None:
        """A request was answered (feeds the comm watchdog)."""
        now = time.monotonic()
        self.requests += 1
        self.last_request_t = now
        if self.first_request_t is None:
            self.first_request_t = now
        if self.comm_lost:
            self.comm_lost = False
            self.event("comm_restored")

    def output(self, index: int = 0) -> float:
        """Output ``index`` as the faults make it read, after the step that is due."""
        self._step_on_read()
        if "nan" in self.faults:
            return math.nan
        if "range" in self.faults:
            return OUT_OF_RANGE
        return float(self.y[index])

    def set_actuator(self, name: str, value: float, driven: bool = True) -> None:
        """An actuator received a value (``driven``: over the link, not by the rig itself)."""
        now = time.monotonic()
        if driven and self.driven_t is None:
            self.driven_t = self.last_step_t = now      # the physics starts
            self.driven.set()
        with self.lock:
            self.writes += 1
            self.last_write[name] = {"value": value, "t": now}
            self.history.append({"t": now, "name": name, "value": value})
            del self.history[:-HISTORY]
            self.actuators[name] = value
            self.u = np.asarray(self.to_u(self.actuators), dtype=float).reshape(self.r)
            if all(self.actuators.get(k) == v for k, v in self.safe.items()):
                if self.safe_since is None:
                    self.safe_since = now
            else:
                self.safe_since = None

    # ------------------------------------------------------------ faults
    def event(self, kind: str, **extra: Any) -> None:
        """Remember a fault or watchdog event with its time."""
        self.events.append({"t": time.monotonic(), "event": kind, **extra})
        print(f"rig-sim: {kind}", flush=True)

    def inject(self, kind: str, replug: bool = True) -> None:
        """Apply one fault (or clear them); a pty's ``drop`` plugs a new one in if ``replug``."""
        if kind == "clear":
            self.faults.clear()
        elif kind in ("drop", "replug"):
            if kind == "drop" and self.drop_hook is not None:
                self.drop_hook()
            if replug and self.replug_hook is not None:
                self.replug_hook()
        else:
            self.faults.add(kind)
        self.event(kind)

    def schedule(self, faults: list[tuple[str, float, float | None]]) -> None:
        """Run the --fault schedule (times from the first request)."""
        def run() -> None:
            while self.first_request_t is None and not self.stop.is_set():
                time.sleep(0.005)
            plan = []
            for kind, t, dur in faults:
                # a timed drop of a pty stays unplugged for D s
                plan.append((t, kind, dur is None))
                if dur is not None:
                    plan.append((t + dur, "clear" if kind != "drop" else "replug", True))
            for t, kind, replug in sorted(plan):
                while not self.stop.is_set() and time.monotonic() < self.first_request_t + t:
                    time.sleep(0.001)
                if self.stop.is_set():
                    break
                self.inject(kind, replug=replug)
        threading.Thread(target=run, daemon=True, name="faults").start()

    # ------------------------------------------------------------ physics
    def step(self) -> None:
        """One model step of ``sample_time`` with the command the actuators hold."""
        with self.lock:
            u = self.u.copy()
        self.y = self._reading(self.plant.step(float(u[0]) if self.siso else u))
        self.steps += 1

    def _step_on_read(self) -> None:
        """A reading half a period or more after the last step takes the next one now.

        The further outputs of the same sample, read at once, find it taken.
        """
        if self.driven_t is None:
            return
        with self.step_lock:
            now = time.monotonic()
            if now - self.last_step_t >= 0.5 * self.wall_period:
                self.step()
                self.last_step_t = now

    def run_physics(self) -> None:
        """One model step per wall period; snapshots every 50 ms.

        The readings take the steps (``_step_on_read``); this clock takes one when no
        reading comes for 1.5 periods.

        The plant waits at its initial state until an actuator is first written over
        the link, as a rig brought to its operating point before the run: a graph that
        takes seconds to connect would otherwise find a quadruple tank drained.
        """
        next_state = time.monotonic()
        while not self.stop.is_set() and not self.driven.is_set():
            if time.monotonic() >= next_state:
                self.write_state()
                next_state += STATE_PERIOD_S
            self.driven.wait(max(0.0, min(next_state - time.monotonic(), STATE_PERIOD_S)))
        lag = 1.5 * self.wall_period
        while not self.stop.is_set():
            now = time.monotonic()
            self._check_comm(now)
            with self.step_lock:
                while self.last_step_t + lag <= now:   # no reading: the clock keeps time
                    self.step()
                    self.last_step_t += self.wall_period
                due = self.last_step_t + lag
            if now >= next_state:
                self.write_state()
                next_state += STATE_PERIOD_S
            wake = min(due, now + self.wall_period, next_state)
            self.stop.wait(max(0.0, wake - time.monotonic()))
        self.write_state()

    def _check_comm(self, now: float) -> None:
        if (self.comm_watchdog > 0 and not self.comm_lost and self.first_request_t is not None
                and now - self.last_request_t > self.comm_watchdog):
            self.comm_lost = True
            for name, value in self.safe.items():
                self.set_actuator(name, value, driven=False)
            self.event("comm_watchdog", silent_s=now - self.last_request_t)

    def snapshot(self) -> dict[str, Any]:
        """What a test reads: levels, u, actuators (and when each last received a value)."""
        with self.lock:
            y = float(self.y[0]) if self.siso else [float(v) for v in self.y]
            u = float(self.u[0]) if self.siso else [float(v) for v in self.u]
            return {"t": time.monotonic(), "model": self.model, "y": y, "u": u,
                    "sample_time": self.ts, "speedup": self.speedup,
                    "driven_t": self.driven_t,
                    "steps": self.steps, "actuators": dict(self.actuators),
                    "safe_state": dict(self.safe),
                    "safe": all(self.actuators.get(k) == v for k, v in self.safe.items()),
                    "safe_since": self.safe_since,
                    "last_write": dict(self.last_write), "writes": self.writes,
                    "requests": self.requests, "first_request_t": self.first_request_t,
                    "last_request_t": self.last_request_t, "faults": sorted(self.faults),
                    "events": list(self.events), "history": list(self.history)}

    def write_state(self) -> None:
        """Rewrite the state file atomically."""
        if not self.state_path:
            return
        tmp = f"{self.state_path}.tmp"
        with open(tmp, "w") as f:
            json.dump(self.snapshot(), f)
        os.replace(tmp, self.state_path)
