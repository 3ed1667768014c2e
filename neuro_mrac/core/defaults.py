"""Eq 4's A and B chosen from what the augmented-output block measures: the reference.

The paper gives A and B per example (section 5), found by trial. With eps -> 0 the
tracking error obeys e(k+1) = A e(k) + B e(k-1) (eq 12): A and B set how fast the error
is asked to decay, sample by sample, and the controller's step is sized by it (its
Gauss-Newton target moves u by alpha_c eps(k) / J, and eps(k) = e(k) - A e(k-1) -
B e(k-2)). Measured over examples 1-5 and config/suite/ (doc/results.md):

- a deadbeat error (A near 0) asks NNC to undo the whole error in one sample through an
  estimated J; an error in J then overshoots, and Examples 4 and 5 chatter (A = 0:
  9 and 5 of 10 seeds smooth);
- an error asked to decay much slower than the reference model responds leaves NNC
  too little to learn from: at A = 0.9-0.98 the oscillator (reference pole 0.35) and the
  dead-time plant (0.7) stop tracking on some seeds;
- a slow plant behind a slow reference needs A near the reference's pole: the
  non-monotonic suite plant (reference pole 0.95) jumps across its map's peak at
  A = 0.6-0.8 and tracks at 0.95.

So ``B = 0`` and ``A = a I``, ``a = max(ERROR_POLE_FLOOR, p)``, p the reference model's
slowest pole as the block measures it from r and yd (``reference_pole``): the error
decays as fast as the reference model itself responds, and never by more than 40 % in
one sample. A designer's A and B (the ``augmented_output`` parameters) override it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ERROR_POLE_CEILING", "ERROR_POLE_FLOOR", "REFERENCE_PROBE_SAMPLES",
           "STATIC_RESIDUAL", "ReferenceProbe", "error_dynamics", "error_pole",
           "reference_pole"]

# The least per-sample decay factor A asks of the error, and the largest (a stable
# reference model's poles lie inside the unit disc; eq 12 needs A inside it too).
ERROR_POLE_FLOOR = 0.6
ERROR_POLE_CEILING = 0.995
# Samples in which the reference moved that the fit needs before A is chosen.
REFERENCE_PROBE_SAMPLES = 100
# yd(k+1) is a function of r(k+1) alone (a static reference model: eq 28, eq 32, yd = r)
# when a cubic in r(k+1) fits it to this fraction of yd's own spread.
STATIC_RESIDUAL = 1e-3


def _relative_residual(X: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    coef = np.linalg.lstsq(X, y, rcond=None)[0]
    spread = float(np.std(y))
    return float(np.std(y - X @ coef)) / spread if spread > 0.0 else 0.0, coef


def reference_pole(rows: np.ndarray) -> float:
    """The slowest pole of the reference model behind ``rows``, 0 for a static one.

    Parameters
    ----------
    rows : array (N, 6)
        One row per sample k: r(k-1), r(k), r(k+1), yd(k-1), yd(k), yd(k+1).

    Returns
    -------
    float
        0 when yd(k+1) is a static function of r(k+1) (a cubic in r(k+1) fits it to
        STATIC_RESIDUAL of its spread: ``static_sin``, ``identity``); otherwise the
        spectral radius of ``z^2 - a1 z - a2`` from the least-squares fit
        ``yd(k+1) = a1 yd(k) + a2 yd(k-1) + b0 r(k) + b1 r(k-1) + c`` (a ``difference``
        model of up to two poles is fitted exactly).

    Notes
    -----
    The static test comes first: a smooth yd is also predicted from its own past
    (``yd(k+1) ~ 2 yd(k) - yd(k-1)``, a radius of 1) whatever model produced it.

    Examples
    --------
    ``yd(k+1) = 0.9 yd(k) + 0.1 r(k)`` driven by a sine, and ``yd = sin r``:

    >>> k = np.arange(300)
    >>> r = np.sin(0.05 * k)
    >>> yd = np.zeros(300)
    >>> for i in range(299):
    ...     yd[i + 1] = 0.9 * yd[i] + 0.1 * r[i]
    >>> rows = lambda r, yd: np.column_stack([r[:-2], r[1:-1], r[2:], yd[:-2], yd[1:-1],
    ...                                       yd[2:]])
    >>> round(reference_pole(rows(r, yd)), 6), reference_pole(rows(r, np.sin(r)))
    (0.9, 0.0)
    """
    rows = np.asarray(rows, dtype=float)
    r_prev, r, r_next, yd_prev, yd, yd_next = rows.T
    ones = np.ones(len(rows))
    static, _ = _relative_residual(np.column_stack([r_next, r_next ** 2, r_next ** 3, ones]),
                                   yd_next)
    if static <= STATIC_RESIDUAL:
        return 0.0
    _, coef = _relative_residual(np.column_stack([yd, yd_prev, r, r_prev, ones]), yd_next)
    if not np.all(np.isfinite(coef)):
        return 0.0
    return float(np.max(np.abs(np.roots([1.0, -coef[0], -coef[1]]))))


def error_pole(pole: float | None) -> float:
    """A's per-sample decay factor for a reference pole (None: not measured yet)."""
    if pole is None or not np.isfinite(pole):
        return ERROR_POLE_FLOOR
    return float(min(max(pole, ERROR_POLE_FLOOR), ERROR_POLE_CEILING))


def error_dynamics(pole: float | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Eq 4's (A, B) for n outputs: ``A = error_pole(pole) I``, ``B = 0``.

    Examples
    --------
    >>> A, B = error_dynamics(0.98, 2)
    >>> A.tolist(), B.tolist()
    ([[0.98, 0.0], [0.0, 0.98]], [[0.0, 0.0], [0.0, 0.0]])
    """
    return error_pole(pole) * np.eye(n), np.zeros((n, n))


class ReferenceProbe:
    """Rows of ``reference_pole`` from the reference as a block receives it, sample by sample.

    ``observe(r(k), yd(k), yd(k+1))`` once per sample (n outputs: arrays; each output's
    copy of the model gives its own rows). A row is kept for sample k-1 when r(k) has
    arrived and the reference moved at k-1 (yd(k) differs from yd(k-1) or from yd(k+1)
    of k-1): a reference at rest says nothing of its speed. ``pole`` is None until
    REFERENCE_PROBE_SAMPLES rows are kept.
    """

    def __init__(self, samples: int = REFERENCE_PROBE_SAMPLES) -> None:
        self.samples = samples
        self.rows: list[np.ndarray] = []
        self._last: list[np.ndarray] = []     # (r, yd, yd_next) of k-2 and k-1
        self.pole: float | None = None
        self.kept = 0

    @property
    def done(self) -> bool:
        return self.pole is not None

    def forget(self) -> None:
        """Samples were skipped: no row spans the gap (the rows kept so far stay)."""
        self._last = []

    def observe(self, r: float | np.ndarray, yd: float | np.ndarray,
                yd_next: float | np.ndarray) -> bool:
        """Take sample k; True when this sample completed the probe (``pole`` is set)."""
        if self.done:
            return False
        now = np.stack([np.atleast_1d(np.asarray(v, dtype=float)) for v in (r, yd, yd_next)])
        if len(self._last) == 2:
            (r2, yd2, _), (r1, yd1, yd1_next) = self._last
            if np.any(yd1_next != yd1) and np.all(np.isfinite(now)):
                self.rows.append(np.column_stack([r2, r1, now[0], yd2, yd1, yd1_next]))
                self.kept += 1
        self._last = (self._last + [now])[-2:]
        if self.kept >= self.samples:
            self.pole = reference_pole(np.concatenate(self.rows))
            self.rows = []
            return True
        return False
