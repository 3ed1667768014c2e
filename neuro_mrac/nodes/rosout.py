"""A node's log lines, rate-limited: to stderr and, unless switched off, to /rosout.

The loop nodes log their choices, drops (once per topic and cause), stalls, watchdog
engagements and failures through rclpy's logger, created with ``enable_rosout``: each
line reaches stderr and ``/rosout`` (rqt_console, ``ros2 topic echo /rosout``, a bag
of /rosout). ``--ros-args --disable-rosout-logs`` (the orchestrator's ``rosout:
false``) switches /rosout off, as for any ROS node.

A line published on /rosout costs a publish per reader, so a node that would log in a
burst must not pay for it per sample: :class:`RateLimitedLogger` lets at most
``RATE`` lines a second through after a burst of ``BURST`` (a token bucket), counts the
rest, and says how many it held back in one line once the bucket allows again.
"""

from __future__ import annotations

import os
import time
from typing import Any

__all__ = ["BURST", "RATE", "RateLimitedLogger"]

BURST = 50        # lines that may come at once (a node logs fewer than 10 in a normal run)
RATE = 10.0       # lines per second after that


def _skip_this_module_as_caller() -> None:
    """Let rclpy's logger look past this module for the file, line and function of a line.

    rclpy walks up the stack past its own files (``_internal_callers``, which its comment
    leaves open to third parties) to find the caller it records on /rosout and ties to
    one severity; without this every line would name this module.
    """
    try:
        from rclpy.impl import rcutils_logger
    except ImportError:
        return
    callers = getattr(rcutils_logger, "_internal_callers", None)
    here = os.path.realpath(__file__)
    if isinstance(callers, list) and here not in callers:
        callers.append(here)


class RateLimitedLogger:
    """``info``, ``warning``, ``error``, ``debug`` of an rclpy logger, at most RATE/s.

    Lines beyond the budget are counted per severity (``suppressed``), and one line
    saying how many precedes the next line let through. A line with rclpy's own filters
    (``skip_first``, ``once``, ``throttle_duration_sec``) goes to rclpy as it is: they
    bound it already (``LoopNode.prime_logging``'s line prints nothing).
    """

    def __init__(self, logger: Any, burst: int = BURST, rate: float = RATE) -> None:
        self.logger = logger
        _skip_this_module_as_caller()
        self.burst, self.rate = float(burst), float(rate)
        self.tokens = self.burst
        self.t = time.monotonic()
        self.suppressed: dict[str, int] = {}
        self._held = 0        # suppressed since the last line that was let through

    def _allow(self, emit: Any) -> bool:
        """Whether a line may go now; the count held back before it goes first, by ``emit``.

        The count takes the line's own severity: rclpy ties a caller's line to one.
        """
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        if self._held:
            held, self._held = self._held, 0
            emit(f"{held} log line(s) held back by the rate limit ({self.rate:g}/s after a "
                 f"burst of {self.burst:g})")
        return True

    def _log(self, severity: str, text: str, **filters: Any) -> None:
        # rclpy ties a call site to one severity: this module is skipped when it looks
        # for the call site, so the site is the node's own line
        emit = getattr(self.logger, severity)
        if filters:   # rclpy's own filters (skip_first, once, throttle) bound the line
            emit(text, **filters)
        elif self._allow(emit):
            emit(text)
        else:
            self.suppressed[severity] = self.suppressed.get(severity, 0) + 1
            self._held += 1

    def debug(self, text: str, **filters: Any) -> None:
        """A debug line (rclpy's level decides whether it shows)."""
        self._log("debug", text, **filters)

    def info(self, text: str, **filters: Any) -> None:
        """An info line."""
        self._log("info", text, **filters)

    def warning(self, text: str, **filters: Any) -> None:
        """A warning line."""
        self._log("warning", text, **filters)

    def error(self, text: str, **filters: Any) -> None:
        """An error line."""
        self._log("error", text, **filters)
