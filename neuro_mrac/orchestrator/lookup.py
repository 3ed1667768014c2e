"""Where the installed package and its node executables are, as ``ros2 run`` finds them."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from neuro_mrac.errors import UsageError

__all__ = ["PACKAGE", "executable", "package_prefix"]

PACKAGE = "neuro_mrac"


def package_prefix() -> Path:
    """The install prefix ``ros2 run`` would find the package under."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in paths:
        paths.append(sys.prefix)
    saved = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(paths)
    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        raise UsageError(f"package {PACKAGE} is not installed under {os.pathsep.join(paths)} "
                         "(pip install --no-deps .)") from None
    finally:
        if saved is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = saved


def executable(prefix: Path, exe: str) -> Path:
    """``<prefix>/lib/neuro_mrac/<exe>``, as ``ros2 run`` finds it."""
    path = prefix / "lib" / PACKAGE / exe
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise UsageError(f"{path}: no such executable (reinstall the package)")
    return path
