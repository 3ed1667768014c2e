"""The augmented output ym that shapes the tracking error (eq 4, eq 12), and eq 15."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core.params import AugmentedParams
from neuro_mrac.core.schema import ConfigError

__all__ = ["AugmentedOutput", "augmented_output", "eq15_margin", "is_stable", "square_matrix"]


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


def eq15_margin(eps_next: float | np.ndarray, e: float | np.ndarray,
                A_e: float | np.ndarray, B_e_prev: float | np.ndarray) -> float:
    """Left minus right side of eq 15 for the step e(k) -> e(k+1): > 0 when it holds.

    Parameters
    ----------
    eps_next : float or array
        eps(k+1) = ym(k+1) - y(k+1), the modified error.
    e : float or array
        e(k) = yd(k) - y(k).
    A_e, B_e_prev : float or array
        The two terms of eq 4, A e(k) and B e(k-1).

    Notes
    -----
    With ``V = e^T e`` (eq 13) and ``e(k+1) = eps(k+1) + A e(k) + B e(k-1)`` (eq 12),
    eq 14 expands ``Delta V = e^T(k+1) e(k+1) - e^T(k) e(k)`` as
    ``e^T Q e + 2 eps^T A e + 2 eps^T B e(k-1) + 2 e^T A^T B e(k-1)
    + e^T(k-1) B^T B e(k-1) + eps^T eps``, ``Q = A^T A - I`` (the paper's A^2 - I).
    Eq 15 is ``-e^T Q e > 2 eps^T A e + 2 eps^T B e(k-1) + 2 e^T A^T B e(k-1)
    + e^T(k-1) B^T B e(k-1) + eps^T eps``, under which Delta V < 0. This returns
    the left side minus the right side, term by term as printed; where eq 12 holds
    it equals ``-Delta V`` (up to rounding), so eq 15 holds exactly when |e| shrank.

    Examples
    --------
    A = 0.5, B = 0.2, e(k) = 1, e(k-1) = 0.5, eps(k+1) = 0.1: the left side is
    1 - 0.25 = 0.75, the right side 0.1 + 0.02 + 0.1 + 0.01 + 0.01 = 0.24.

    >>> round(eq15_margin(0.1, 1.0, 0.5 * 1.0, 0.2 * 0.5), 12)
    0.51
    """
    if isinstance(e, float):
        # SISO, every sample of the loop: the same sums in scalars (no numpy call overhead).
        eps, a, b = float(eps_next), float(A_e), float(B_e_prev)
        return (e * e - a * a) - (2.0 * eps * a + 2.0 * eps * b + 2.0 * a * b + b * b
                                  + eps * eps)
    eps, e = np.atleast_1d(eps_next), np.atleast_1d(e)
    a, b = np.atleast_1d(A_e), np.atleast_1d(B_e_prev)
    lhs = float(e @ e - a @ a)                     # -e^T Q e, Q = A^T A - I
    rhs = float(2.0 * (eps @ a) + 2.0 * (eps @ b) + 2.0 * (a @ b) + b @ b + eps @ eps)
    return lhs - rhs


def square_matrix(where: str, values: tuple[float, ...] | list[float]) -> np.ndarray:
    """A row-major flat list as an n x n matrix."""
    n = int(round(len(values) ** 0.5))
    if n * n != len(values) or n == 0:
        raise ConfigError(f"augmented_output: '{where}' must hold n*n numbers, got "
                          f"{len(values)}")
    return np.asarray(values, dtype=float).reshape(n, n)


def is_stable(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether ``e(k+1) = A e(k) + B e(k-1)`` is asymptotically stable (eq 12).

    The eigenvalues of the 2n x 2n companion matrix ``[[A, B], [I, 0]]`` of the
    state ``(e(k), e(k-1))`` must lie inside the unit disc; for n = 1 they are the
    roots of ``z^2 - A z - B``.
    """
    n = len(A)
    companion = np.block([[A, B], [np.eye(n), np.zeros((n, n))]])
    return bool(np.max(np.abs(np.linalg.eigvals(companion))) < 1.0)


class AugmentedOutput:
    """Computes ym(k+1) once per sample, keeping e(k-1) between calls."""

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> AugmentedOutput:
        """The block of a resolved ``augmented_output`` section (``Config.params``)."""
        return cls(AugmentedParams.of(params))

    def __init__(self, params: AugmentedParams) -> None:
        self.params = params
        self.A = square_matrix("A", params.A)
        self.B = square_matrix("B", params.B)
        if self.A.shape != self.B.shape:
            raise ConfigError("augmented_output: 'A' and 'B' must have the same size")
        if not is_stable(self.A, self.B):
            raise ConfigError("augmented_output: z^2 - A z - B has a root outside the unit "
                              "disc, so the error dynamics of eq 12 would be unstable")
        self.n = len(self.A)
        self.e_prev = np.zeros(self.n)
        self.a, self.b = float(self.A[0, 0]), float(self.B[0, 0])
        self.e_prev_scalar = 0.0
        # A e(k) and B e(k-1) of the last update: the terms eq 15 is written in.
        self.terms: tuple[Any, Any] = (0.0, 0.0)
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
            a_e, b_e = self.a * e, self.b * self.e_prev_scalar
            ym = float(yd_next) - a_e - b_e
            self.terms = (a_e, b_e)
            self.e_prev_scalar = e
            return ym
        e = np.atleast_1d(np.asarray(yd, dtype=float) - np.asarray(y, dtype=float))
        if self._fresh:
            self._fresh = False
            self.e_prev = e
        ym = augmented_output(np.atleast_1d(np.asarray(yd_next, dtype=float)), e, self.e_prev,
                              self.A, self.B)
        a_e, b_e = self.A @ e, self.B @ self.e_prev
        # n > 1: the terms are n-vectors (augmented_output's A_e, B_e_prev fields).
        self.terms = (float(a_e[0]), float(b_e[0])) if self.n == 1 else (a_e, b_e)
        self.e_prev = e
        return float(ym[0]) if self.n == 1 and np.ndim(y) == 0 else ym
