"""Fast DDS shared-memory segments under ``/dev/shm``: which a process maps, and cleanup.

A SIGKILLed participant never unlinks its segments; the orchestrator removes the
ones of its own children that died by a signal, and only once nobody owns them.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterable

__all__ = ["SHM_PREFIXES", "clean_shm", "shm_files_of"]

SHM_PREFIXES = ("fastdds_", "fastrtps_")   # Fast DDS 3 and 2 segment names


def shm_files_of(pid: int) -> set[str]:
    """Fast DDS shared-memory segments a live process maps (not the shared port files).

    A participant's own segment is mapped by its writers' peers too, so this is
    a superset of what the process owns; only files of dead processes are removed.
    """
    out: set[str] = set()
    try:
        with open(f"/proc/{pid}/maps") as f:
            for line in f:
                path = line.rstrip("\n").split(maxsplit=5)[-1]
                name = os.path.basename(path)
                if path.startswith("/dev/shm/") and name.startswith(SHM_PREFIXES) and \
                        "_port" not in name and not name.endswith("_el"):
                    out.add(path)
    except OSError:
        pass
    return out


def clean_shm(paths: Iterable[str]) -> int:
    """Remove the segments among ``paths`` whose owner is gone; return how many.

    A Fast DDS participant holds an flock on ``<segment>_el`` while it lives; a
    SIGKILLed one never unlinks its files. Taking that lock proves nobody owns it.
    """
    removed = 0
    for path in paths:
        lock_path = path + "_el"
        try:
            fd = os.open(lock_path, os.O_RDWR)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue   # its owner is alive
        try:
            for cand in (path, lock_path):
                with contextlib.suppress(OSError):
                    os.unlink(cand)
                    removed += 1
        finally:
            os.close(fd)
    return removed
