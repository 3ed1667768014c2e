"""What the plant contract expects of a plant, from its config section, and a clause's result.

The timing constants of the check are here too: how long each clause waits, and the
tolerances it allows (doc/plant_contract.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["LOCKSTEP_STEPS", "QUIET_S", "REALTIME_MATCH", "REALTIME_WINDOW_S", "Result",
           "START_TIMEOUT_S", "STEP_TIMEOUT_S", "STOP_TIMEOUT_S", "Spec", "TOL",
           "WATCHDOG_MARGIN_S"]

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
