"""What the plant contract expects of a plant, from its config section, and a clause's result.

The timing constants of the check are here too: how long each clause waits, and the
tolerances it allows (doc/plant_contract.md). A plant of n outputs and r inputs has
u_min, u_max and safe_command per input (arrays of r entries; floats for n = r = 1),
and a signal of the check (a command, u_applied, y) is a float for one entry and an
array otherwise: :func:`same` and :func:`text` take either.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from neuro_mrac.core.sizes import entries

__all__ = ["LOCKSTEP_STEPS", "QUIET_S", "REALTIME_MATCH", "REALTIME_WINDOW_S", "Result",
           "START_TIMEOUT_S", "STEP_TIMEOUT_S", "STOP_TIMEOUT_S", "Signal", "Spec", "TOL",
           "WATCHDOG_MARGIN_S", "key", "same", "text"]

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

Signal = float | np.ndarray   # one entry: a float; n or r entries: an array


def same(a: Any, b: Any) -> bool:
    """Whether two signals agree entry by entry to TOL (False for a missing or odd value)."""
    try:
        x, y = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    except (TypeError, ValueError):
        return False
    return x.shape == y.shape and bool(np.all(np.abs(x - y) <= TOL))


def key(v: Signal) -> tuple[float, ...]:
    """A signal as a hashable tuple rounded to 1e-9 (to collect the values seen)."""
    return tuple(round(float(x), 9) for x in np.ravel(v))


def text(v: Any) -> str:
    """A signal for a message: ``1.5`` or ``[1.5, -2]``."""
    if v is None or isinstance(v, str):
        return str(v)
    a = np.ravel(np.asarray(v, dtype=float))
    return f"{a[0]:g}" if a.size == 1 and np.ndim(v) == 0 else \
        "[" + ", ".join(f"{x:g}" for x in a) + "]"


@dataclass(frozen=True)
class Spec:
    """What the contract expects of this plant, from the config."""

    mode: str
    sample_time: float
    samples: int
    u_min: Signal
    u_max: Signal
    safe_command: Signal
    watchdog_timeout: float
    n_outputs: int = 1
    n_inputs: int = 1

    @classmethod
    def of(cls, p: dict[str, Any], n: int = 1, r: int = 1) -> Spec:
        """From a resolved plant_sim section, for a plant of n outputs and r inputs."""
        ts = float(p["sample_time"])
        limits = ((float(np.ravel(p[k])[0]) for k in ("u_min", "u_max", "safe_command"))
                  if (n, r) == (1, 1) else
                  (entries(p[k], r) for k in ("u_min", "u_max", "safe_command")))
        return cls(str(p["mode"]), ts, max(1, int(round(float(p["duration"]) / ts))),
                   *limits, float(p["watchdog_timeout"]), n, r)

    @property
    def active(self) -> tuple[Signal, Signal]:
        """Two in-range commands away from safe_command (10% of the way to a limit, per input)."""
        if np.ndim(self.u_max) == 0:
            span = self.u_max - self.safe_command
            if span <= 0:
                span = self.u_min - self.safe_command
            return self.safe_command + 0.1 * span, self.safe_command + 0.05 * span
        span = self.u_max - self.safe_command
        span = np.where(span > 0, span, self.u_min - self.safe_command)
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
