"""The serial-line driver (pyserial): an ASCII request/response protocol.

For Arduino-class DAQ boards. Every exchange is one request line and one response
line, each ended by ``line_terminator`` (default a newline). The defaults::

    R            ->  Y 3.217      read: the response carries y
    U 4.5000     ->  OK           write: u, answered by an acknowledgement

``read_request``, ``read_response``, ``write_request`` and ``write_response`` are
Python format strings: ``{u}`` (or ``{u0}``, ``{u1}``, ...) in a request takes the
command (with a format spec: ``{u:.4f}``), ``{y}`` (or ``{y0}``, ...) in a response
matches a number. ``write_safe`` sends the write request with ``safe_command``.
No complete response within ``io_timeout`` s is a timeout, a line that does not
match is malformed; both raise :class:`DeviceError` and are counted (``stats()``).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from neuro_mrac.errors import UsageError
from neuro_mrac.hardware.driver import DeviceError

NUMBER = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?nan|[-+]?inf)"


def response_pattern(fmt: str, prefix: str) -> tuple[re.Pattern[str], list[int]]:
    """A regex for a response format (``{y}``, ``{y0}``, ...) and the index of each group."""
    parts = re.split(r"\{(" + prefix + r")(\d*)(?::[^}]*)?\}", fmt)
    out, idx = "", []
    for i, part in enumerate(parts):
        if i % 3 == 0:
            out += re.escape(part)
        elif i % 3 == 1:
            out += NUMBER
        else:
            idx.append(int(part) if part else 0)
    return re.compile(r"\s*" + out + r"\s*$", re.IGNORECASE), idx


def request(fmt: str, u: np.ndarray) -> str:
    """A request line from its format, u[i] as ``{u}`` / ``{ui}``."""
    values = {"u": float(u[0])} if len(u) else {}
    values.update({f"u{i}": float(v) for i, v in enumerate(u)})
    return fmt.format(**values)


class SerialDriver:
    """One request/response per read and per write over a serial line."""

    def open(self, params: dict[str, Any]) -> None:
        """Check the formats and open the port."""
        import serial

        self.term = str(params["line_terminator"]).encode().decode("unicode_escape").encode()
        if not self.term:
            raise UsageError("plant_hw: 'line_terminator' must not be empty")
        self.read_req = str(params["read_request"])
        self.read_pat, self.read_idx = response_pattern(str(params["read_response"]), "y")
        if not self.read_idx:
            raise UsageError(f"plant_hw: 'read_response' = {params['read_response']!r} has no "
                             "{y} field")
        self.write_req = str(params["write_request"])
        try:
            request(self.write_req, np.zeros(1))
            request(self.read_req, np.zeros(1))
        except (KeyError, IndexError, ValueError) as exc:
            raise UsageError(f"plant_hw: bad request format: {exc}") from None
        self.write_pat, _ = response_pattern(str(params["write_response"]), "y")
        self.safe = np.array([float(params["safe_command"])])
        self.where = str(params["serial_device"])
        self.malformed = self.timeouts = 0
        self.n = 1 + max(self.read_idx)
        try:
            self.port = serial.Serial(self.where, baudrate=int(params["serial_baudrate"]),
                                      timeout=float(params["io_timeout"]),
                                      write_timeout=float(params["io_timeout"]))
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"cannot open {self.where}: {exc}") from None

    def connect(self) -> None:
        """Reopen the port after a fault."""
        import serial
        try:
            if self.port.is_open:
                self.port.close()
            self.port.open()
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"cannot open {self.where}: {exc}") from None

    def _exchange(self, line: str, pattern: re.Pattern[str], what: str) -> re.Match[str]:
        import termios

        import serial
        try:
            self.port.reset_input_buffer()   # a late answer to an earlier request is stale
            self.port.write(line.encode() + self.term)
            raw = self.port.read_until(self.term)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"{what} on {self.where}: {exc}") from None
        except termios.error as exc:         # the flush on a device that went away (EIO)
            reason = exc.args[1] if len(exc.args) == 2 else exc
            raise DeviceError(f"{what} on {self.where}: {reason} (device gone?)") from None
        if not raw.endswith(self.term):
            self.timeouts += 1
            raise DeviceError(f"{what} on {self.where}: no answer to {line!r} within "
                              f"{self.port.timeout:g} s (got {raw!r})")
        text = raw[:-len(self.term)].decode(errors="replace")
        m = pattern.match(text)
        if m is None:
            self.malformed += 1
            raise DeviceError(f"{what} on {self.where}: malformed answer {text!r} to {line!r}")
        return m

    def read(self) -> np.ndarray:
        """Send the read request, parse y."""
        m = self._exchange(request(self.read_req, self.safe), self.read_pat, "reading")
        y = np.empty(self.n)
        for group, i in enumerate(self.read_idx, start=1):
            y[i] = float(m.group(group))
        if not np.isfinite(y).all():
            self.malformed += 1
            raise DeviceError(f"reading on {self.where}: non-finite y {y.tolist()}")
        return y

    def write(self, u: np.ndarray) -> None:
        """Send the write request, expect the acknowledgement."""
        if not all(math.isfinite(v) for v in u):
            raise DeviceError(f"writing on {self.where}: non-finite u {list(u)}")
        self._exchange(request(self.write_req, u), self.write_pat, "writing")

    def write_safe(self) -> None:
        """Write safe_command."""
        self.write(self.safe)

    def stats(self) -> dict[str, int]:
        """Malformed lines and timeouts so far."""
        return {"malformed_lines": self.malformed, "timeouts": self.timeouts}

    def close(self) -> None:
        """Close the port."""
        port = getattr(self, "port", None)
        if port is not None:
            port.close()
