"""plant_hw: a real plant behind the plant contract, through a device driver.

A managed (lifecycle) node, as ros2_control's hardware interfaces are
(:mod:`neuro_mrac.nodes.managed`): ``configure`` opens the device, ``activate`` lets
commands through, ``deactivate`` writes the safe state, ``cleanup`` closes it; the
orchestrator drives the transitions, so does ``ros2 lifecycle set``. It takes commands
from one publisher only (:mod:`neuro_mrac.nodes.commander`).

The contract (start, realtime sampling on the node's own clock at Ts, limits,
invalid commands, watchdog, status, safe stop) is :class:`PlantNode`, shared with
``plant_sim``; this node supplies the device: at each sample it reads y through the
driver and publishes it; a command that arrives in time is clamped and written at
once (a late one is dropped and the last written value holds: a deadline miss);
the safe state is written whenever safe_command becomes the applied command (the
watchdog, the end of the run, SIGINT/SIGTERM, a device fault, any other exit).

A device fault (the driver raises on open, read, write) follows the reconnect
policy (``reconnect_retries``, ``reconnect_backoff``, ``max_missed_samples``;
doc/hardware.md): within it, the sample publishes the last reading with
``u_applied = safe_command`` and reconnects are tried on later samples; past it, the
safe state is written (best effort), the run ends with a failure naming the driver,
the operation and the device error, and the orchestrator exits 1. Realtime only:
hardware does not wait for the controller.

Speed-up (``speedup`` N > 1, a slow rig rehearsed faster than real time): only against a
device that says it simulates the plant at N (the driver's ``simulator_speedup()``;
rig-sim's Modbus identification, asked at start-up), else refused in one line (exit 2)
before any transition or sample.

Sizes: ``driver.read()`` returns y of shape (n,) and ``driver.write(u)`` takes u of
shape (r,) (``hardware.driver``), n and r the node's ``n_outputs``/``n_inputs``; a
reading of another size is a device fault naming both sizes.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import numpy as np

from neuro_mrac.errors import UsageError
from neuro_mrac.hardware.driver import check_simulated, load_driver
from neuro_mrac.nodes.commander import OneCommanderPlant
from neuro_mrac.nodes.diagnostics import device_report, latency_percentiles
from neuro_mrac.nodes.managed import ManagedPlant
from neuro_mrac.nodes.plant import PlantNode, Signal
from neuro_mrac.nodes.process import run_node

__all__ = ["PlantHwNode", "hardware_id", "main", "one_line"]

LATENCY_KEEP = 200_000   # per-sample latencies kept for the percentiles (~10 min at 3 ms)


def hardware_id(p: dict[str, Any]) -> str:
    """The device as /diagnostics names it: driver and address."""
    driver = str(p["driver"])
    if driver == "modbus" and p["modbus_transport"] == "tcp":
        return f"modbus tcp {p['modbus_host']}:{p['modbus_port']}"
    if driver in ("modbus", "serial"):
        return f"{driver} {p['serial_device']}"
    return driver


def one_line(exc: BaseException) -> str:
    """An exception as one line of text."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, Exception) and str(exc) else f"{type(exc).__name__}: {text}"


class PlantHwNode(ManagedPlant, OneCommanderPlant, PlantNode):
    """Samples a device on the node's own clock; writes commands and the safe state.

    A lifecycle node (``nodes.managed``): the device opens on ``configure`` and takes
    commands once ``active``.
    """

    NAME = "plant_hw"
    DIAGNOSTIC_TASK = "device"
    REPORT = staticmethod(device_report)

    def open_plant(self) -> None:
        """Load the driver (a bad driver: one line, exit 2); ``configure`` opens the device."""
        p = self.params
        if self.mode != "realtime":
            raise UsageError("plant_hw: runs in realtime mode only (hardware does not wait "
                             "for a command); set mode: realtime")
        self.driver_name = str(p["driver"])
        self.hardware_id = hardware_id(p)
        self.driver = load_driver(self.driver_name)
        self.y_last: Signal = 0.0 if self.siso else np.zeros(self.n_outputs)
        self.io = {"read": [], "write": [], "write_safe": []}
        self.io_faults: list[dict[str, Any]] = []
        self.faulted = False          # the device failed; writes wait for a good reading
        self.fault_samples = 0        # consecutive samples with a device fault
        self._fault_k = -1
        self.retries_left = int(p["reconnect_retries"])
        self.reconnect_at = 0.0
        self.backoff = float(p["reconnect_backoff"])
        self.reconnects = 0
        self._safe_error_logged = False
        if self.speedup != 1.0:
            self._check_speedup()
        self.setup_lifecycle()

    def _check_speedup(self) -> None:
        """A speed-up only against a device that says it simulates at it: asked at start-up.

        The device is opened to ask it and closed again (``configure`` opens it for the
        run), so a refusal is one line and exit 2 before any transition or sample.
        """
        try:
            self.open_device()
        except RuntimeError as exc:
            raise UsageError(str(exc)) from None
        check_simulated(self.driver, self.driver_name, self.speedup)   # closes it if refused
        self.close_device()

    def open_device(self) -> None:
        """``configure``: open the device (a failure raises with one line naming it)."""
        try:
            self.driver.open(dict(self.params))
        except Exception as exc:  # noqa: BLE001 - any driver error, reported in one line
            raise RuntimeError(f"driver {self.driver_name}: open failed: {one_line(exc)}"
                               ) from None

    def close_device(self) -> None:
        """``cleanup``, ``shutdown``, the end: close the device (a failure is logged)."""
        try:
            self.driver.close()
        except Exception as exc:  # noqa: BLE001
            self.log.warning(f"driver {self.driver_name}: close failed: {one_line(exc)}")

    # ------------------------------------------------------------ device calls
    def _timed(self, op: str, fn: Any, *args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            lat = self.io[op]
            if len(lat) < LATENCY_KEEP:
                lat.append(time.perf_counter() - t0)

    def _read(self) -> Signal:
        """One reading of the n outputs (a float for one output)."""
        y = np.asarray(self._timed("read", self.driver.read), dtype=float).reshape(-1)
        if y.size != self.n_outputs:
            raise ValueError(f"read returned {y.size} values; the plant has "
                             f"{self.n_outputs} output{'s' if self.n_outputs != 1 else ''}")
        return float(y[0]) if self.siso else y

    def plant_reset(self) -> Signal:
        """y(0): the first reading (a fault here ends the run at once)."""
        try:
            self.y_last = self._read()
        except Exception as exc:  # noqa: BLE001
            self._fail("read", exc)
            return self.y_last
        return self.y_last

    def plant_step(self, u: Signal) -> Signal | None:
        """y(k+1): a reading (u was written when it arrived)."""
        now = time.monotonic()
        if self.faulted and self.retries_left >= 0 and now >= self.reconnect_at:
            self._reconnect(now)
        try:
            y = self._read()
        except Exception as exc:  # noqa: BLE001 - every driver error is a device fault
            return self._fault("read", exc)
        if self.faulted:
            self.log.info(f"device answers again at sample {self.k + 1}")
            self.faulted = False
            self.fault_samples = 0
            self.retries_left = int(self.params["reconnect_retries"])
            self.backoff = float(self.params["reconnect_backoff"])
            if not self.watchdog_engaged and self.commanding:
                self._write(self.u_held)
        self.fault_samples = 0
        self.y_last = y
        return y

    def _write(self, u: Signal) -> None:
        try:
            self._timed("write", self.driver.write, np.array(u, dtype=float).reshape(-1))
        except Exception as exc:  # noqa: BLE001
            self._fault("write", exc)

    def command_accepted(self, u: Signal) -> None:
        """A command in time for its sample: to the actuators now."""
        if not self.faulted and not self.done:
            self._write(u)

    def apply_safe(self) -> None:
        """Write the safe state (best effort: a failure is logged, never raised)."""
        if not getattr(self, "opened", False):
            return
        try:
            self._timed("write_safe", self.driver.write_safe)
        except Exception as exc:  # noqa: BLE001
            if not self._safe_error_logged:
                self._safe_error_logged = True
                self.log.error(f"driver {self.driver_name}: write_safe failed: {one_line(exc)}")

    # ------------------------------------------------------------ faults
    def _fault(self, op: str, exc: BaseException) -> Signal | None:
        """A device fault at this sample: within the policy hold, past it fail."""
        first = not self.faulted
        self.faulted = True
        now = time.monotonic()
        self.io_faults.append({"k": self.k, "op": op, "error": one_line(exc),
                               "t": now - self.t_start, "monotonic": now})
        if self._fault_k != self.k:      # a sample's write and read fault count once
            self._fault_k = self.k
            self.fault_samples += 1
        if self.fault_samples > int(self.params["max_missed_samples"]) or (
                self.retries_left < 0):
            self._fail(op, exc)
            return None
        if first:
            self.log.warning(f"driver {self.driver_name}: {op} failed at sample {self.k}: "
                             f"{one_line(exc)}; holding the last reading, actuators safe "
                             "(reconnect policy)")
            self.reconnect_at = time.monotonic() + self.backoff
        self.apply_safe()
        self.u_held = self.safe_command
        return self.y_last

    def _reconnect(self, now: float) -> None:
        connect = getattr(self.driver, "connect", None)
        if self.retries_left == 0:
            self.retries_left = -1    # used up: the next failed sample ends the run
            return
        self.retries_left -= 1
        self.reconnects += 1
        self.reconnect_at = now + self.backoff
        self.backoff *= 2
        if callable(connect):
            try:
                connect()
            except Exception as exc:  # noqa: BLE001
                self.log.warning(f"driver {self.driver_name}: reconnect failed: "
                                 f"{one_line(exc)}")

    def _fail(self, op: str, exc: BaseException) -> None:
        reason = f"plant_hw: driver {self.driver_name}: {op} failed: {one_line(exc)}"
        if self.faulted and len(self.io_faults) > 1:
            reason += f" (after {self.fault_samples} faulty samples, {self.reconnects} " \
                      "reconnects)"
        self.faulted = True
        self._finish(reason)

    # ------------------------------------------------------------ lifecycle, stats
    def spin_ended(self) -> None:
        """The base writes the safe state on every way out; then the device is closed."""
        try:
            super().spin_ended()
        finally:
            self._close()

    def stats(self) -> dict[str, Any]:
        """The plant's stats plus device latency, faults and the driver's own counters."""
        out = super().stats()
        io: dict[str, Any] = {op: dict(count=len(v), **latency_percentiles(v))
                              for op, v in self.io.items()}
        io.update(driver=self.driver_name, faults=len(self.io_faults),
                  first_faults=self.io_faults[:20], reconnects=self.reconnects)
        own = getattr(self.driver, "stats", None)
        if callable(own):
            io.update(own())
        out["io"] = io
        out["lifecycle"] = self.lifecycle_stats()
        return out


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac plant_hw``.

    Discovery stays on this host unless the environment says otherwise: anything that
    reaches the plant's domain could otherwise publish on plant/command from the
    subnet. The orchestrator sets ``ROS_AUTOMATIC_DISCOVERY_RANGE`` from the config's
    ``discovery`` (``subnet`` where the graph spans hosts); by hand, set it so.
    """
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    sys.exit(run_node(PlantHwNode, PlantHwNode.NAME, args))


if __name__ == "__main__":
    main()
