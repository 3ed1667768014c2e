"""The warm-up's least-squares ARX(2, 2) fit, behind the blocks' choices made from it.

Both learning blocks watch the first PROBE_SAMPLES samples of the warm-up (Remark 1's
excitation) and fit ``y(k+1) = A1 y(k) + A2 y(k-1) + B1 u(k-d) + B2 u(k-d-1) + c`` to
them (n outputs, r inputs, d the known dead time): the identifier reads ``a1 + a2`` of
each output (1 for an integrator: predict the increment), the controller the spectral
radius (1 or more: the plant does not forget its input, start the feedback paths weak).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PROBE_SAMPLES", "Probe", "arx_fit", "arx_residual"]

# Samples of the warm-up each block observes before it chooses.
PROBE_SAMPLES = 100


def arx_fit(y: np.ndarray, u: np.ndarray, delay: int = 0) -> tuple[tuple[float, ...], float]:
    """``(a1_ii + a2_ii per output, spectral radius)`` of a least-squares ARX(2, 2) fit.

    Parameters
    ----------
    y : (N, n) array
        ``y[k] = y(k)``.
    u : (N, r) array
        ``u[k] = u(k-1)``: the command the plant held over [k-1, k).
    delay : int
        d: the fit is ``y(k+1) = A1 y(k) + A2 y(k-1) + B1 u(k-d) + B2 u(k-d-1) + c``.

    Returns
    -------
    ratios, radius
        ``a1 + a2`` of each output's own taps (the diagonals of A1 and A2: 1 for an
        integrator, the pole for a first-order plant) and the largest eigenvalue modulus
        of the companion ``[[A1, A2], [I, 0]]`` (for one output: the largest root of
        ``z^2 - a1 z - a2``). Zeros when the probe is too short, NaN when the fit is
        not finite.
    """
    n = y.shape[1]
    fitted = _least_squares(y, u, delay)
    if fitted is None:
        return (0.0,) * n, 0.0
    coef = fitted[0]
    if not np.all(np.isfinite(coef)):
        return (math.nan,) * n, math.nan
    a1, a2 = coef[:n].T, coef[n:2 * n].T
    companion = np.block([[a1, a2], [np.eye(n), np.zeros((n, n))]])
    radius = float(np.max(np.abs(np.linalg.eigvals(companion))))
    return tuple(float(a1[i, i] + a2[i, i]) for i in range(n)), radius


def _least_squares(y: np.ndarray, u: np.ndarray, delay: int
                   ) -> tuple[np.ndarray, np.ndarray] | None:
    """(coefficients (2n + 2r + 1, n), residuals (rows, n)) of the ARX(2, 2) fit, or None.

    Rows k = d+2 .. N-1: target y(k), regressors y(k-1), y(k-2), u(k-1-d), u(k-2-d), 1.
    None when there are no more rows than coefficients.
    """
    n, r = y.shape[1], u.shape[1]
    k = np.arange(delay + 2, len(y))
    if len(k) <= 2 * (n + r) + 1:
        return None
    rows = np.column_stack([y[k - 1], y[k - 2], u[k - delay], u[k - delay - 1],
                            np.ones(len(k))])
    coef = np.linalg.lstsq(rows, y[k], rcond=None)[0]
    return coef, y[k] - rows @ coef


def arx_residual(y: np.ndarray, u: np.ndarray, delay: int = 0
                 ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(RMS, largest magnitude) of the residual of each output's ARX(2, 2) fit.

    The least-squares fit of ``arx_fit``'s model.

    What of y(k) a linear model of its own last two outputs and inputs leaves
    unexplained: on a noise-free loop tracking smoothly, the rounding of the fit (the
    plant is locally linear over a short window); with noise, the noise's innovation.
    Zeros when the window is too short, NaN when the fit is not finite.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> u = rng.uniform(-1, 1, (200, 1)); y = np.zeros((200, 1))
    >>> for k in range(1, 200): y[k] = 0.9 * y[k - 1] + 0.2 * u[k]
    >>> arx_residual(y, u)[0][0] < 1e-12
    True
    >>> w = rng.normal(0, 0.01, 200)
    >>> for k in range(1, 200): y[k] = 0.9 * y[k - 1] + 0.2 * u[k] + w[k]
    >>> rms, peak = arx_residual(y, u)
    >>> 0.008 < rms[0] < 0.012 and 0.02 < peak[0] < 0.04
    True
    """
    n = y.shape[1]
    fitted = _least_squares(y, u, delay)
    if fitted is None:
        return (0.0,) * n, (0.0,) * n
    res = fitted[1]
    if not np.all(np.isfinite(res)):
        return (math.nan,) * n, (math.nan,) * n
    return (tuple(float(v) for v in np.sqrt(np.mean(res * res, axis=0))),
            tuple(float(v) for v in np.max(np.abs(res), axis=0)))


class Probe:
    """The first PROBE_SAMPLES samples of y(k) and u(k-1), for ``arx_fit``."""

    def __init__(self) -> None:
        self.y: list[list[float]] = []
        self.u: list[list[float]] = []

    def add(self, y: list[float], u_prev: list[float]) -> bool:
        """Keep one sample; True once PROBE_SAMPLES are in (the time to choose)."""
        self.y.append(list(y))
        self.u.append(list(u_prev))
        return len(self.y) >= PROBE_SAMPLES

    def __len__(self) -> int:
        return len(self.y)

    def fit(self, delay: int) -> tuple[tuple[float, ...], float]:
        """``arx_fit`` of the samples kept."""
        return arx_fit(np.asarray(self.y, dtype=float), np.asarray(self.u, dtype=float), delay)
