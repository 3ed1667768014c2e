"""The compiled per-sample steps of :mod:`neuro_mrac.core.mlp` (``_mlp_kernel.c``).

``compiled`` is the extension module, or ``None`` where it was not built or
``NEURO_MRAC_KERNEL=numpy`` selects the numpy reference methods; ``NAME`` says
which (``"c"`` or ``"numpy"``). The two agree to rounding, not to the last bit,
so an exact trajectory comparison records ``NAME`` next to its hashes.
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["NAME", "compiled"]


def _load() -> ModuleType | None:
    if os.environ.get("NEURO_MRAC_KERNEL", "") == "numpy":
        return None
    try:
        from neuro_mrac.core import _mlp_kernel
    except ImportError:
        return None
    return _mlp_kernel


compiled: ModuleType | None = _load()
NAME = "c" if compiled is not None else "numpy"
