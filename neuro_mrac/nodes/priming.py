"""What a node process pays before sample 0, so that no realtime sample pays it mid-run."""

from __future__ import annotations

import numpy as np

__all__ = ["prime_numpy"]


def prime_numpy() -> None:
    """Pay numpy's lazy first-use costs now, before sample 0.

    numpy imports ``numpy.ma`` on the first ``np.median`` or ``np.percentile`` (8-16 ms
    here, 14 ms inside a controller process): the controller's dead-zone choice
    (``core.noise``, a few seconds after switch-in) and the first /diagnostics report's
    latency percentiles paid it mid-run, a stall of 3-4 samples at Ts = 4 ms. LAPACK's
    first least-squares solve (the warm-up's and the noise probe's ARX fits) costs
    0.5 ms more than the next.
    """
    import numpy.ma  # noqa: F401  (the import np.median and np.percentile make)

    np.linalg.lstsq(np.eye(3), np.ones(3), rcond=None)
