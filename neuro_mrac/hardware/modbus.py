"""The Modbus driver (pymodbus, TCP or RTU) for a PLC or I/O module.

Parameters (the ``plant_hw`` section): ``modbus_transport`` tcp or rtu; ``modbus_host``,
``modbus_port`` (tcp); ``serial_device``, ``serial_baudrate`` (rtu); ``modbus_unit``
(default device id); ``io_timeout`` (seconds a transaction may take); the register map
``outputs`` and ``inputs`` (``neuro_mrac.hardware.registers``). One transaction per
output per :meth:`read` and per actuator per :meth:`write`; a transaction that fails,
times out or returns a value out of its entry's range raises :class:`DeviceError`
naming the register.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from neuro_mrac.hardware.driver import DeviceError
from neuro_mrac.hardware.identity import speedup_of
from neuro_mrac.hardware.registers import Entry, parse_map

OPEN_TIMEOUT_S = 3.0


class ModbusDriver:
    """Reads the outputs' registers, writes the actuators' registers and coils."""

    def open(self, params: dict[str, Any]) -> None:
        """Parse the map and connect (raises DeviceError if the device does not answer)."""
        import logging

        from pymodbus.client import ModbusSerialClient, ModbusTcpClient

        # every failure is raised as a DeviceError and reported once by plant_hw
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

        self.outputs, self.inputs = parse_map(list(params["outputs"]), list(params["inputs"]),
                                              (float(params["u_min"]), float(params["u_max"])))
        self.unit = int(params["modbus_unit"])
        timeout = float(params["io_timeout"])
        if params["modbus_transport"] == "tcp":
            self.where = f"{params['modbus_host']}:{params['modbus_port']}"
            self.client = ModbusTcpClient(params["modbus_host"], port=int(params["modbus_port"]),
                                          timeout=timeout, retries=0)
        else:
            self.where = str(params["serial_device"])
            self.client = ModbusSerialClient(self.where, baudrate=int(params["serial_baudrate"]),
                                             timeout=timeout, retries=0)
        self.n = 1 + max(e.index for e in self.outputs)
        self.connect()
        # The first transactions of a connection can be slow (both ends set up): read
        # until one answer comes within io_timeout, for at most OPEN_TIMEOUT_S.
        deadline = time.monotonic() + OPEN_TIMEOUT_S
        while True:
            try:
                self.read()
                return
            except DeviceError:
                if time.monotonic() > deadline:
                    raise

    def connect(self) -> None:
        """(Re)connect the client; what the actuators hold is unknown until written again."""
        self.written: dict[str, Any] = {}
        self.client.close()
        if not self.client.connect():
            raise DeviceError(f"cannot connect to {self.where}")

    def _call(self, what: str, fn: Any, *args: Any, **kwargs: Any) -> Any:
        from pymodbus.exceptions import ModbusException
        try:
            rr = fn(*args, **kwargs)
        except ModbusException as exc:
            raise DeviceError(f"{what} at {self.where}: {exc}") from None
        except OSError as exc:
            raise DeviceError(f"{what} at {self.where}: {exc}") from None
        if rr.isError():
            raise DeviceError(f"{what} at {self.where}: {rr}")
        return rr

    def _unit(self, e: Entry) -> int:
        return self.unit if e.unit is None else e.unit

    def read(self) -> np.ndarray:
        """Every output register, decoded and range-checked."""
        y = np.empty(self.n)
        for e in self.outputs:
            fn = (self.client.read_input_registers if e.table == "input"
                  else self.client.read_holding_registers)
            rr = self._call(f"reading {e.table} register {e.address} ({e.name})", fn,
                            e.address, count=e.count, device_id=self._unit(e))
            value = e.decode(rr.registers)
            if not math.isfinite(value) or not e.lo <= value <= e.hi:
                raise DeviceError(f"{e.name} ({e.table} register {e.address}) reads {value!r}, "
                                  f"outside [{e.lo:g}, {e.hi:g}]")
            y[e.index] = value
        return y

    def _put(self, e: Entry, value: float, coil_state: bool | None = None,
             force: bool = False) -> None:
        """Write one actuator, unless it already holds exactly this (and not ``force``)."""
        data: Any = (e.coil_on(value) if coil_state is None else coil_state) \
            if e.table == "coil" else e.encode(value)
        if not force and self.written.get(e.name) == data:
            return
        self.written.pop(e.name, None)   # unknown until the device acknowledged it
        if e.table == "coil":
            self._call(f"writing coil {e.address} ({e.name})", self.client.write_coil,
                       e.address, data, device_id=self._unit(e))
        else:
            self._call(f"writing holding register {e.address} ({e.name})",
                       self.client.write_registers, e.address, data, device_id=self._unit(e))
        self.written[e.name] = data

    def write(self, u: np.ndarray) -> None:
        """Each actuator from its command u[index] (only those whose value changed)."""
        for e in self.inputs:
            self._put(e, float(u[e.index]))

    def write_safe(self) -> None:
        """Every actuator to its ``safe`` state, always written; the first failure is raised."""
        first: DeviceError | None = None
        for e in self.inputs:
            try:
                self._put(e, float(e.safe), coil_state=bool(e.safe) if e.table == "coil"
                          else None, force=True)
            except DeviceError as exc:
                first = first or exc
        if first is not None:
            raise first

    def simulator_speedup(self) -> float | None:
        """The speed-up the device says it simulates the plant at, or None (a real device).

        Modbus's Read Device Identification (function 43/14, regular objects): the rig
        simulator names itself and its speed-up there (``hardware.identity``); a real
        device names its own vendor or answers with an exception.
        """
        from pymodbus.exceptions import ModbusException
        try:
            rr = self.client.read_device_information(read_code=2, object_id=0,
                                                     device_id=self.unit)
        except (ModbusException, OSError):
            return None
        info = {} if rr.isError() else dict(getattr(rr, "information", None) or {})

        def text(obj: int) -> str:
            value = info.get(obj, b"")
            return value.decode(errors="replace") if isinstance(value, bytes) else str(value)
        return speedup_of(text(0), text(1), text(6))

    def close(self) -> None:
        """Close the connection."""
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
