"""NNI: the series-parallel neural identifier learned online (section 2.3, 2.5).

``y_hat(k+1) = NNI(x(k))`` with the regressor
``x(k) = [y(k) .. y(k-ny+1), u(k) .. u(k-nu+1)]``, each signal normalised as
``(s - offset) / scale`` (Remark 2), trained every sample by momentum
back-propagation (eq 8) on ``F_i = ((y(k+1) - y_hat(k+1)) / y_scale)^2``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.mlp import MLP


class Identifier:
    """The online identifier of one SISO plant.

    Per sample k, ``observe(y(k), u(k-1))`` scores the prediction of y(k) made
    at k-1, learns from it, and shifts the regressor; ``weights_payload()`` then
    holds W(k) and x(k) without u(k), which the sensitivity block completes.
    """

    def __init__(self, params: dict[str, Any], seed: int) -> None:
        self.ny, self.nu = int(params["y_taps"]), int(params["u_taps"])
        self.y_offset, self.y_scale = float(params["y_offset"]), float(params["y_scale"])
        self.u_offset, self.u_scale = float(params["u_offset"]), float(params["u_scale"])
        self.learning_rate = float(params["learning_rate"])
        self.momentum = float(params["momentum"])
        self.net = MLP(self.ny + self.nu, int(params["hidden"]), 1,
                       seeds.generator(seed, seeds.IDENTIFIER_WEIGHTS),
                       float(params["init_scale"]))
        self.x = self.net.x      # normalised regressor x(k), built in the network's input buffer
        self.k = 0
        self.last_error = float("nan")
        n = self.net
        self.weights_shapes = n.shapes + ((self.ny + self.nu,), (4,))
        self._payload = np.zeros(n.size + self.ny + self.nu + 4)
        self._payload[-4:] = (self.ny, self.u_offset, self.u_scale, self.y_scale)

    def predict(self, x: np.ndarray) -> float:
        """y_hat for a normalised regressor ``x`` (de-normalised output)."""
        return self.y_offset + self.y_scale * self.net.forward(x)[0].item()

    def observe(self, y: float, u_applied: float) -> float | None:
        """Take y(k) and u(k-1); learn; return the prediction of y(k) made at k-1.

        Returns None at k = 0, when no prediction exists yet.
        """
        yn = (y - self.y_offset) / self.y_scale
        x = self.x
        y_hat = None
        if self.k == 0:
            x[:self.ny] = yn        # the past is taken to have rested at y(0)
        else:
            x[self.ny] = (u_applied - self.u_offset) / self.u_scale   # completes x(k-1)
            y_hat = self.predict(x)
            err = (y - y_hat) / self.y_scale
            self.last_error = y - y_hat
            self.net.train_step(-2.0 * err, self.learning_rate, self.momentum)  # F_i = err^2
            # Shift: x(k) = [y(k), y(k-1).., u(k)=?, u(k-1)..]
            x[1:] = x[:-1]    # one shift of both tap lines (numpy handles the overlap)
            x[0] = yn
        x[self.ny] = 0.0
        self.k += 1
        return y_hat

    def weights_payload(self) -> np.ndarray:
        """W1, b1, W2, b2, x(k) (u(k) entry 0), and (u slot, u offset, u scale, y scale)."""
        n = self.net.size
        self.net.write_weights(self._payload[:n])
        self._payload[n:n + len(self.x)] = self.x
        return self._payload
