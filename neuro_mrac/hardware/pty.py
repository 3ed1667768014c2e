"""The rig simulator's serial ports: a device, a pty pair, a null modem of two ptys.

:class:`Device` is a serial device opened by path; :class:`Pty` a pty pair (the master
for the simulator, the slave's path for the driver), optionally named by a symlink that
survives :meth:`Pty.unplug` and :meth:`Pty.plug`, as udev names a USB adapter across a
replug. :func:`null_modem` relays
two ptys' masters, so a server that opens a device path (pymodbus's serial server) and a
driver each get one end of a cable.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time


class Device:
    """A serial device the simulator serves on (opened by path), read and written raw."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.master: int | None = os.open(path, os.O_RDWR | os.O_NOCTTY)

    def read(self, timeout: float) -> bytes | None:
        """What the driver sent (b"" if nothing within timeout; None while unplugged)."""
        fd = self.master
        if fd is None:
            time.sleep(timeout)
            return None
        try:
            ready, _, _ = select.select([fd], [], [], timeout)
            return os.read(fd, 4096) if ready else b""
        except (OSError, ValueError):    # unplugged meanwhile, or no driver on the other end
            time.sleep(0.01)
            return None

    def write(self, data: bytes) -> None:
        """Send to the driver (lost while unplugged)."""
        fd = self.master
        if fd is not None:
            with contextlib.suppress(OSError):
                os.write(fd, data)


class Pty(Device):
    """A pty pair the simulator serves on: the master here, the slave for the driver.

    ``link`` (optional) is a symlink naming the slave, repointed by :meth:`plug`, so a
    driver reopening that name after :meth:`unplug` finds the new pty.
    """

    def __init__(self, link: str | None = None) -> None:
        self.link = link
        self.master: int | None = None
        self.slave: int | None = None
        self.plug()

    @property
    def path(self) -> str:
        """What the driver opens: the link, or the slave's device."""
        return self.link or os.ttyname(self.slave)

    def plug(self) -> None:
        """A new pty pair (raw), named by the link."""
        import tty
        if self.master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)
        if self.link:
            tmp = f"{self.link}.new"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self.link)
        # the slave stays open here too: a pty whose slave nobody holds reads EIO
        self.master, self.slave = master, slave

    def unplug(self) -> None:
        """Close the pair: the driver's open slave hangs up (its reads and writes fail)."""
        master, slave, self.master, self.slave = self.master, self.slave, None, None
        for fd in (slave, master):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)


def null_modem(server_side: Pty, driver_side: Pty, stop: threading.Event) -> None:
    """Relay bytes between two ptys' masters in both directions, as a null-modem cable."""
    def relay(src: Pty, dst: Pty) -> None:
        while not stop.is_set():
            data = src.read(0.05)
            if data:
                dst.write(data)
    for src, dst in ((server_side, driver_side), (driver_side, server_side)):
        threading.Thread(target=relay, args=(src, dst), daemon=True, name="null-modem").start()
