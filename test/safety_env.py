"""ROS domains 200-229 for the plant-contract, safety and two-host tests.

Claimed with a lock file (as conftest's are), so two pytest sessions never share
one; whatever still runs on a domain after its test is killed, and fails it.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import kill_domain

DOMAINS = range(200, 230)
_LOCK_DIR = Path(tempfile.gettempdir()) / "neuro_mrac-test-domains"
_held: list[int] = []


def claim() -> int:
    """A domain in 200-229 nobody else is using (held until pytest ends)."""
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for d in DOMAINS:
        fd = os.open(_LOCK_DIR / f"{d}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held.append(fd)
        return d
    raise RuntimeError("no free ROS domain in 200-229")


@pytest.fixture
def safety_domain() -> Iterator[int]:
    """A private ROS domain in 200-229; processes left on it fail the test."""
    d = claim()
    yield d
    time.sleep(0.2)
    left = kill_domain(d)
    assert not left, f"processes outlived the test on domain {d}: {left}"
