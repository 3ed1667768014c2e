"""The error dynamics A, B of eq 4 and eq 12: their shape and their stability.

Apart from ``augmented.py`` so that validating a config (``core.config``) checks A and B
without importing the per-sample arithmetic of eq 4 and the compiled kernel it runs on.
A not given is the block's choice from the reference (``core.defaults``).
"""

from __future__ import annotations

import numpy as np

from neuro_mrac.core.defaults import ERROR_POLE_FLOOR
from neuro_mrac.core.params import AugmentedParams
from neuro_mrac.core.schema import ConfigError

__all__ = ["chosen", "error_matrices", "is_stable", "square_matrix"]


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


def chosen(params: AugmentedParams) -> bool:
    """Whether eq 4's A is the block's choice (``A`` not given: empty), not a designer's."""
    return len(params.A) == 0


def error_matrices(params: AugmentedParams, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A and B of an ``augmented_output`` section as n x n matrices, checked (eq 12).

    A not given (empty): the block chooses it (``core.defaults``); until it has, A is
    ``ERROR_POLE_FLOOR I``. B not given: 0. A B given without an A is refused: the
    stability of eq 12 could not be checked before the block chose A.
    """
    if chosen(params):
        if len(params.B):
            raise ConfigError("augmented_output: 'B' is given but 'A' is not: set A as "
                              "well, or neither (the block then chooses A and B = 0)")
        return ERROR_POLE_FLOOR * np.eye(n), np.zeros((n, n))
    A = square_matrix("A", params.A)
    B = square_matrix("B", params.B) if len(params.B) else np.zeros_like(A)
    if A.shape != B.shape:
        raise ConfigError("augmented_output: 'A' and 'B' must have the same size")
    if not is_stable(A, B):
        raise ConfigError("augmented_output: z^2 - A z - B has a root outside the unit "
                          "disc, so the error dynamics of eq 12 would be unstable")
    return A, B
