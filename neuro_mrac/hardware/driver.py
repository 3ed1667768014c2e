"""The driver API: what ``plant_hw`` needs of a device, nothing about ROS or timing.

A driver is a small class named in the config (``plant_hw: driver:``) either by a
built-in short name (``modbus``, ``serial``) or as ``package.module:Class``::

    class MyDriver:
        def open(self, params: dict) -> None: ...      # connect; params = the plant_hw section
        def read(self) -> numpy.ndarray: ...           # y, shape (n,), the plant's units
        def write(self, u: numpy.ndarray) -> None: ... # u, shape (r,), already clamped
        def write_safe(self) -> None: ...              # every actuator to its safe state
        def close(self) -> None: ...                   # release the device

Every method raises (any exception; :class:`DeviceError` by convention, with a
message naming what failed) on a device fault, and none sleeps to pace the loop:
``plant_hw`` owns the clock, the watchdog, the limits and the reconnect policy.
Optional: ``connect()`` (the reconnect policy's), ``stats() -> dict`` (the run
summary's), and ``simulator_speedup() -> float | None``: the speed-up a simulated
device says it runs at (None: a real device, which runs at 1x); a run at a speed-up
(``neuro-mrac run --speedup N``) drives only a device that says N.
n and r are the config plant's sizes (``plant_hw`` is started with them): a
single-input single-output plant reads and writes 1-element arrays, and a reading
of another size than n is a device fault.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any, Protocol, runtime_checkable

import numpy as np

from neuro_mrac.core.plants import import_class
from neuro_mrac.errors import UsageError

BUILT_IN = {
    "modbus": "neuro_mrac.hardware.modbus:ModbusDriver",
    "serial": "neuro_mrac.hardware.serial_line:SerialDriver",
}
METHODS = ("open", "read", "write", "write_safe", "close")


class DeviceError(Exception):
    """A device fault (no answer, a bad answer, a lost connection): the message says which."""


@runtime_checkable
class Driver(Protocol):
    """The five methods ``plant_hw`` calls."""

    def open(self, params: dict[str, Any]) -> None:
        """Connect to the device."""
        ...

    def read(self) -> np.ndarray:
        """The measured outputs y, shape (n,)."""
        ...

    def write(self, u: np.ndarray) -> None:
        """Drive the actuators with u, shape (r,)."""
        ...

    def write_safe(self) -> None:
        """Put every actuator in its safe state."""
        ...

    def close(self) -> None:
        """Release the device."""
        ...


def load_driver(spec: str) -> Driver:
    """An instance of the driver named by ``spec`` (a short name or ``module:Class``).

    Raises
    ------
    UsageError
        Unknown name, module not importable, class missing or lacking a method.
    """
    target = BUILT_IN.get(spec, spec)
    if ":" not in target:
        raise UsageError(f"plant_hw: 'driver' = {spec!r} is neither a built-in driver "
                         f"({', '.join(BUILT_IN)}) nor 'package.module:Class'")
    cls = import_class(target, "plant_hw: ", "driver module", UsageError)
    missing = [m for m in METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise UsageError(f"plant_hw: driver {spec!r} lacks {', '.join(missing)}()")
    return cls()


def parse_fields(entry: str, where: str) -> dict[str, str]:
    """``"key=value key=value"`` (one register-map or driver_args entry) as a dict."""
    out: dict[str, str] = {}
    for token in entry.split():
        key, sep, value = token.partition("=")
        if not sep or not key:
            raise UsageError(f"{where}: {token!r} in {entry!r} is not key=value")
        out[key] = value
    return out


def check_simulated(driver: Any, name: str, speedup: float) -> None:
    """Refuse (UsageError) a speed-up the opened device does not say it simulates at.

    A run at a speed-up steps the plant's sample time in less wall time: only a
    simulated rig can do that (``simulator_speedup()``, rig-sim's identification). The
    driver is closed before the refusal.
    """
    says = getattr(driver, "simulator_speedup", None)
    found = says() if callable(says) else None
    if found is not None and math.isclose(found, speedup, rel_tol=1e-9):
        return
    what = ("does not say it is a simulator" if found is None
            else f"says it simulates at {found:g}x")
    with contextlib.suppress(Exception):
        driver.close()
    raise UsageError(f"driver {name}: speedup {speedup:g} rehearses a simulated rig faster "
                     f"than real time, and the device {what} (a real device runs at 1x; "
                     "rig-sim --speedup N serves one at N)")
