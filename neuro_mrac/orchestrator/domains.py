"""Which ROS domain a run takes, and how far its nodes discover.

``DomainLock`` holds a ``ROS_DOMAIN_ID`` with an flock under ``LOCK_DIR`` so two runs
on the host (``neuro-mrac run``, ``neuro-mrac check-plant``) never share one;
``discovery_env``/``apply_discovery`` turn the config's ``discovery`` and
``static_peers`` into the variables the middleware reads.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import Any

from neuro_mrac.errors import UsageError

__all__ = ["DOMAIN_RANGE", "DomainLock", "LOCK_DIR", "apply_discovery", "discovery_env"]

DOMAIN_RANGE = range(50, 100)   # picked when none is given; tests use their own ranges
LOCK_DIR = Path("/tmp/neuro_mrac-domains")  # fixed: every run on the host must see the same


def discovery_env(exp: dict[str, Any]) -> dict[str, str]:
    """The discovery variables of the config's ``discovery`` and ``static_peers``.

    The config is authoritative (an inherited value is overridden): reaching off this
    host, where anything could command the plant, is an explicit setting.
    """
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE":
            "SUBNET" if exp.get("discovery") == "subnet" else "LOCALHOST",
            "ROS_STATIC_PEERS": str(exp.get("static_peers", "") or "")}


def apply_discovery(env: Any, exp: dict[str, Any]) -> None:
    """Set (or clear) the discovery variables in ``env`` (a dict or ``os.environ``)."""
    for key, value in discovery_env(exp).items():
        if value:
            env[key] = value
        else:
            env.pop(key, None)


class DomainLock:
    """Holds ``ROS_DOMAIN_ID`` for this run with an flock, so two runs never share one."""

    def __init__(self, requested: int | None) -> None:
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        self.fd: int | None = None
        if requested is not None:
            if not self._try(requested):
                raise UsageError(f"ROS domain {requested} is in use by another neuro-mrac run")
            self.domain = requested
            return
        for d in DOMAIN_RANGE:
            if self._try(d):
                self.domain = d
                return
        raise UsageError(f"no free ROS domain in {DOMAIN_RANGE.start}-{DOMAIN_RANGE.stop - 1}")

    def _try(self, domain: int) -> bool:
        fd = os.open(LOCK_DIR / f"{domain}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        self.fd = fd
        return True

    def release(self) -> None:
        """Give the domain back."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
