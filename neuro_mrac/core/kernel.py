"""The compiled per-sample steps of :mod:`neuro_mrac.core.mlp` (``_mlp_kernel.c``).

``compiled`` is the extension module, or ``None`` where it was not built, where it
is stale (built from another version of ``_mlp_kernel.c``: the module carries the
SHA-256 of the file it was compiled from) or where ``NEURO_MRAC_KERNEL=numpy``
selects the numpy reference methods; ``REASON`` says why it is ``None`` and
``NAME`` which one runs (``"c"`` or ``"numpy"``). The two agree to rounding, not to
the last bit, so an exact trajectory comparison records ``NAME`` next to its hashes.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path
from types import ModuleType

__all__ = ["NAME", "REASON", "SOURCE", "compiled", "problem"]

SOURCE = Path(__file__).with_name("_mlp_kernel.c")


def problem(module: ModuleType, source: Path = SOURCE) -> str | None:
    """Why a compiled kernel must not be used, or None: it was built from ``source`` as it is.

    The module carries the SHA-256 of the C file it was compiled from; a module
    left over from another version of the file (a stale ``.so``) does not match.
    """
    try:
        want = hashlib.sha256(source.read_bytes()).hexdigest()
    except OSError as exc:
        return f"its source {source} cannot be read ({exc.strerror}) to check the build"
    built = getattr(module, "SOURCE_SHA256", "") or "unknown"
    if built != want:
        return (f"{getattr(module, '__file__', module)} is stale: built from a "
                f"_mlp_kernel.c with SHA-256 {built[:12]}, the source is {want[:12]}")
    return None


def _load() -> tuple[ModuleType | None, str | None]:
    """The compiled kernel, or None and why (the numpy reference then runs)."""
    if os.environ.get("NEURO_MRAC_KERNEL", "") == "numpy":
        return None, "NEURO_MRAC_KERNEL=numpy selects the numpy reference"
    try:
        # An optional extension: where it was not built the numpy reference runs.
        from neuro_mrac.core import _mlp_kernel as module
    except ImportError as exc:
        return None, f"the compiled kernel is not built ({exc})"
    why = problem(module)
    if why is not None:
        print(f"neuro_mrac: {why}; running the numpy reference instead "
              "(rebuild: pip install .)", file=sys.stderr, flush=True)
        return None, why
    return module, None


_LOADED = _load()
compiled: ModuleType | None = _LOADED[0]
REASON: str | None = _LOADED[1]
NAME = "c" if compiled is not None else "numpy"
