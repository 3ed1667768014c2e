"""The plant command under test: started in its own session, stopped, its stderr kept."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from pathlib import Path

from neuro_mrac.errors import UsageError

__all__ = ["PlantProcess"]


class PlantProcess:
    """One plant command, its output in ``logs`` (``plant.out``, ``plant.err``)."""

    def __init__(self, cmd: list[str], env: dict[str, str], logs: Path) -> None:
        self.cmd = cmd
        self.out_path, self.err_path = logs / "plant.out", logs / "plant.err"
        try:
            self.files = (open(self.out_path, "wb"), open(self.err_path, "wb"))  # noqa: SIM115
            self.proc = subprocess.Popen(cmd, stdout=self.files[0], stderr=self.files[1],
                                         stdin=subprocess.DEVNULL, env=env,
                                         start_new_session=True)
        except OSError as exc:
            raise UsageError(f"cannot start the plant command {cmd[0]!r}: "
                             f"{exc.strerror}") from None

    def alive(self) -> bool:
        """Still running."""
        return self.proc.poll() is None

    def stop(self) -> None:
        """SIGINT, then SIGTERM, then SIGKILL to its process group, each with a timeout."""
        for signum, wait_s in ((signal.SIGINT, 3.0), (signal.SIGTERM, 1.0),
                               (signal.SIGKILL, 2.0)):
            if not self.alive():
                return
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signum)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=wait_s)

    def close_logs(self) -> None:
        """Close its output files."""
        for f in self.files:
            f.close()

    def stderr_tail(self, n: int = 8) -> list[str]:
        """The last ``n`` non-empty lines it wrote to stderr."""
        return [ln for ln in self.err_path.read_text(errors="replace").splitlines()
                if ln.strip()][-n:]
