"""The augmented output ym that shapes the tracking error (eq 4, eq 12), and eq 15.

A and B are a designer's choice when the ``augmented_output`` section gives them; when
it does not, the block chooses them from the reference it receives (r(k), yd(k),
yd(k+1): ``core.defaults``): ``A = ERROR_POLE_FLOOR I``, ``B = 0`` until the reference
has moved on REFERENCE_PROBE_SAMPLES samples, then ``A = a I`` with a the reference
model's slowest pole as measured (at least ERROR_POLE_FLOOR), logged in ``choices``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from neuro_mrac.core import kernel
from neuro_mrac.core.defaults import ReferenceProbe, error_dynamics, error_pole
from neuro_mrac.core.error_dynamics import chosen, error_matrices
from neuro_mrac.core.params import AugmentedParams

__all__ = ["AugmentedOutput", "augmented_output", "augmented_step", "eq15_margin"]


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


def augmented_step(A: Sequence[float], B: Sequence[float], y: Sequence[float],
                   yd: Sequence[float], yd_next: Sequence[float], e_prev: Sequence[float]
                   ) -> tuple[list[float], list[float], list[float], list[float]]:
    """Eq 4 over lists: ``(ym(k+1), A e(k), B e(k-1), e(k))``, A and B n x n row-major.

    The reference of the compiled kernel's ``augmented_step`` (every sum from its first
    term: for one output exactly ``yd(k+1) - a e(k) - b e(k-1)``).
    """
    n = len(y)
    e = [yd[i] - y[i] for i in range(n)]
    a_e = [_dot(A[i * n:(i + 1) * n], e) for i in range(n)]
    b_e = [_dot(B[i * n:(i + 1) * n], e_prev) for i in range(n)]
    return [yd_next[i] - a_e[i] - b_e[i] for i in range(n)], a_e, b_e, e


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    """``a . b`` from its first term (one entry: exactly ``a b``)."""
    acc = a[0] * b[0]
    for i in range(1, len(a)):
        acc += a[i] * b[i]
    return acc


def eq15_margin(eps_next: Sequence[float], e: Sequence[float], A_e: Sequence[float],
                B_e_prev: Sequence[float]) -> float:
    """Left minus right side of eq 15 for the step e(k) -> e(k+1): > 0 when it holds.

    Parameters
    ----------
    eps_next : sequence of float
        eps(k+1) = ym(k+1) - y(k+1), the modified error (n entries).
    e : sequence of float
        e(k) = yd(k) - y(k).
    A_e, B_e_prev : sequence of float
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

    >>> round(eq15_margin([0.1], [1.0], [0.5 * 1.0], [0.2 * 0.5]), 12)
    0.51
    """
    eps, a, b = eps_next, A_e, B_e_prev
    lhs = _dot(e, e) - _dot(a, a)                 # -e^T Q e, Q = A^T A - I
    rhs = (2.0 * _dot(eps, a) + 2.0 * _dot(eps, b) + 2.0 * _dot(a, b) + _dot(b, b)
           + _dot(eps, eps))
    return lhs - rhs


class AugmentedOutput:
    """Computes ym(k+1) once per sample, keeping e(k-1) between calls (n outputs)."""

    @classmethod
    def from_params(cls, params: Mapping[str, Any], n: int = 1) -> AugmentedOutput:
        """The block of a resolved ``augmented_output`` section for n outputs."""
        return cls(AugmentedParams.of(params), n)

    def __init__(self, params: AugmentedParams, n: int = 1) -> None:
        self.params = params
        self.A, self.B = error_matrices(params, n)
        self.n = len(self.A)
        self._set_matrices(self.A, self.B)
        self._step = (kernel.compiled.augmented_step if kernel.compiled is not None
                      else augmented_step)
        self.e_prev = [0.0] * self.n
        # A e(k) and B e(k-1) of the last update: the terms eq 15 is written in.
        self.terms: tuple[list[float], list[float]] = ([0.0] * self.n, [0.0] * self.n)
        self._fresh = False
        # What the block chose from its inputs, and why (option -> reason).
        self.choices: dict[str, str] = {}
        self.probe = ReferenceProbe() if chosen(params) else None
        self.k = 0

    def _set_matrices(self, A: np.ndarray, B: np.ndarray) -> None:
        self.A, self.B = A, B
        self._a, self._b = A.ravel().tolist(), B.ravel().tolist()   # row-major

    def resync(self) -> None:
        """Samples were skipped: the next update takes e(k-1) = e(k) (the gap is unseen)."""
        self._fresh = True
        if self.probe is not None:
            self.probe.forget()

    def _choose(self, r: Sequence[float], yd: Sequence[float],
                yd_next: Sequence[float]) -> None:
        """Eq 4's A from the reference once the probe has seen it move (``core.defaults``)."""
        if self.probe.observe(r, yd, yd_next):
            pole = self.probe.pole
            self._set_matrices(*error_dynamics(pole, self.n))
            self.choices["A"] = (f"= {error_pole(pole):.6g} I, B = 0 at sample {self.k} "
                                 f"(the reference model's "
                                 f"slowest pole {pole:.6g}, measured over "
                                 f"{self.probe.samples} samples of a moving reference; "
                                 f"at least {error_pole(0.0):g})")
            self.probe = None

    def update(self, y: Sequence[float], yd: Sequence[float], yd_next: Sequence[float],
               r: Sequence[float] | None = None) -> list[float]:
        """ym(k+1) (n floats) from y(k), yd(k), yd(k+1) (and the stored e(k-1)): eq 4.

        ``r`` = r(k), the reference model's input, from which the block chooses A when
        the section does not give it (until then, and without r, A stays as it is).
        """
        if self.probe is not None and r is not None:
            self._choose(r, yd, yd_next)
        if self._fresh:
            self._fresh = False
            self.e_prev = [yd[i] - y[i] for i in range(self.n)]
        ym, a_e, b_e, self.e_prev = self._step(self._a, self._b, y, yd, yd_next, self.e_prev)
        self.terms = (a_e, b_e)
        self.k += 1
        return ym
