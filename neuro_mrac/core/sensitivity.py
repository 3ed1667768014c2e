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
        self._buf: np.ndarray | None = None
        self._views: tuple = ()

    def _parse(self, payload: np.ndarray, shapes: tuple[tuple[int, ...], ...]) -> tuple:
        # Views into the payload, cached while the caller reuses one buffer (the
        # in-process loop does; a node decodes a fresh buffer per message).
        if payload is self._buf and self._views:
            return self._views
        (h, n), _, (m, _), _, _, _ = shapes
        i = h * n
        W1 = payload[:i].reshape(h, n)
        b1 = payload[i:i + h]
        i += h
        w2 = payload[i:i + h]        # first output row of W2 (SISO)
        i += m * h + m
        x_src = payload[i:i + n]
        meta = payload[i + n:i + n + 4]
        self._buf = payload
        self._views = (W1, b1, w2, x_src, meta, np.empty(n), np.empty(h))
        return self._views

    def jacobian(self, weights_payload: np.ndarray, u: float,
                 shapes: tuple[tuple[int, ...], ...]) -> float:
        """dy_hat(k+1)/du(k) from one identifier weights payload and u(k).

        ``shapes`` are the payload's block shapes (W1, b1, W2, b2, x, u_slot), as
        the weights message's layout carries them.
        """
        W1, b1, w2, x_src, meta, x, a1 = self._parse(weights_payload, shapes)
        slot, u_offset, u_scale, y_scale = meta.tolist()
        slot = int(slot)
        x[:] = x_src
        x[slot] = (u - u_offset) / u_scale
        # identifier_jacobian, in place (this runs every sample).
        np.dot(W1, x, out=a1)
        a1 += b1
        np.tanh(a1, out=a1)
        np.multiply(a1, a1, out=a1)
        np.subtract(1.0, a1, out=a1)
        a1 *= w2
        return y_scale / u_scale * float(np.dot(a1, W1[:, slot]))
