"""The plant Jacobian through the identifier, and the controller's error gradient (section 2.6).

The true ``dy(k+1)/du(k)`` is unknown; the scheme replaces it by
``dy_hat(k+1)/du(k)``, back-propagated through NNI at the weights W(k) and the
regressor x(k) that produced the prediction y_hat(k+1) (eq 11, Fig. 8).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def identifier_jacobian(W1: np.ndarray, b1: np.ndarray, W2: np.ndarray, x: np.ndarray,
                        slot: int, in_scale: float, out_scale: float) -> float:
    """``d y_hat / d u`` for a normalised regressor ``x`` whose entry ``slot`` is u.

    Notes
    -----
    ``out = W2 tanh(W1 x + b1) + b2`` gives ``d out / d x_slot =
    W2 diag(1 - a1∘a1) W1[:, slot]``; de-normalising, ``d y_hat / d u =
    (out_scale / in_scale) d out / d x_slot``.
    """
    a1 = np.tanh(W1 @ x + b1)
    return out_scale / in_scale * float(np.dot(W2[0] * (1.0 - a1 * a1), W1[:, slot]))


def controller_error_gradient(eps: float, jacobian: float) -> float:
    """``dF_c/du(k)`` for ``F_c = eps(k+1)^2`` (eq 7, 11): ``-2 eps(k+1) dy_hat(k+1)/du(k)``."""
    return -2.0 * eps * jacobian


class Sensitivity:
    """Completes the identifier's regressor with u(k) and returns dy_hat(k+1)/du(k)."""

    def __init__(self, params: dict[str, Any] | None = None) -> None:
        self._layout: tuple[int, int] | None = None

    def jacobian(self, weights_payload: np.ndarray, u: float,
                 shapes: tuple[tuple[int, ...], ...]) -> float:
        """dy_hat(k+1)/du(k) from one identifier weights payload and u(k).

        ``shapes`` are the payload's block shapes (W1, b1, W2, b2, x, u_slot), as
        the weights message's layout carries them.
        """
        (h, n), _, (m, _), _, _, _ = shapes
        i = 0
        W1 = weights_payload[i:i + h * n].reshape(h, n)
        i += h * n
        b1 = weights_payload[i:i + h]
        i += h
        W2 = weights_payload[i:i + m * h].reshape(m, h)
        i += m * h + m
        x = weights_payload[i:i + n].copy()
        slot, u_offset, u_scale, y_scale = weights_payload[i + n:i + n + 4]
        slot = int(slot)
        x[slot] = (u - u_offset) / u_scale
        return identifier_jacobian(W1, b1, W2, x, slot, u_scale, y_scale)
