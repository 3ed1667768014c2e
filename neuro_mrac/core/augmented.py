"""The augmented output ym that shapes the tracking error (eq 4, eq 12)."""

from __future__ import annotations

from typing import Any

import numpy as np

from neuro_mrac.core.config import ConfigError


def augmented_output(yd_next: np.ndarray, e: np.ndarray, e_prev: np.ndarray,
                     A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Eq 4: ``ym(k+1) = yd(k+1) - A e(k) - B e(k-1)``, with ``e = yd - y``.

    Notes
    -----
    With the modified error ``eps(k) = ym(k) - y(k)``, the tracking error obeys
    ``e(k+1) = eps(k+1) + A e(k) + B e(k-1)`` (eq 12): when the controller drives
    eps to zero, e decays as long as the roots of ``z^2 - A z - B`` lie inside
    the unit disc.

    Examples
    --------
    >>> augmented_output(np.array([1.0]), np.array([0.5]), np.array([0.2]),
    ...                  np.array([[0.1]]), np.array([[0.05]]))
    array([0.94])
    """
    return yd_next - A @ e - B @ e_prev


def square_matrix(where: str, values: list[float]) -> np.ndarray:
    """A row-major flat list as an n x n matrix."""
    n = int(round(len(values) ** 0.5))
    if n * n != len(values) or n == 0:
        raise ConfigError(f"augmented_output: '{where}' must hold n*n numbers, got "
                          f"{len(values)}")
    return np.asarray(values, dtype=float).reshape(n, n)


def is_stable(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether ``e(k+1) = A e(k) + B e(k-1)`` is asymptotically stable."""
    n = len(A)
    companion = np.block([[A, B], [np.eye(n), np.zeros((n, n))]])
    return bool(np.max(np.abs(np.linalg.eigvals(companion))) < 1.0)


class AugmentedOutput:
    """Computes ym(k+1) once per sample, keeping e(k-1) between calls."""

    def __init__(self, params: dict[str, Any]) -> None:
        self.A = square_matrix("A", params["A"])
        self.B = square_matrix("B", params["B"])
        if self.A.shape != self.B.shape:
            raise ConfigError("augmented_output: 'A' and 'B' must have the same size")
        if not is_stable(self.A, self.B):
            raise ConfigError("augmented_output: z^2 - A z - B has a root outside the unit "
                              "disc, so the error dynamics of eq 12 would be unstable")
        self.n = len(self.A)
        self.e_prev = np.zeros(self.n)
        self.a, self.b = float(self.A[0, 0]), float(self.B[0, 0])
        self.e_prev_scalar = 0.0
        self._fresh = False

    def resync(self) -> None:
        """Samples were skipped: the next update takes e(k-1) = e(k) (the gap is unseen)."""
        self._fresh = True

    def update(self, y: float | np.ndarray, yd: float | np.ndarray,
               yd_next: float | np.ndarray) -> float | np.ndarray:
        """ym(k+1) from y(k), yd(k), yd(k+1) (and the stored e(k-1))."""
        if self.n == 1 and isinstance(y, float | int):
            # SISO: the same eq 4 in scalars, ~20x cheaper than 1x1 matrix products.
            e = float(yd) - float(y)
            if self._fresh:
                self._fresh = False
                self.e_prev_scalar = e
            ym = float(yd_next) - self.a * e - self.b * self.e_prev_scalar
            self.e_prev_scalar = e
            return ym
        e = np.atleast_1d(np.asarray(yd, dtype=float) - np.asarray(y, dtype=float))
        if self._fresh:
            self._fresh = False
            self.e_prev = e
        ym = augmented_output(np.atleast_1d(np.asarray(yd_next, dtype=float)), e, self.e_prev,
                              self.A, self.B)
        self.e_prev = e
        return float(ym[0]) if self.n == 1 and np.ndim(y) == 0 else ym
