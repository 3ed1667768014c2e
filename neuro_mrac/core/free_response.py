"""The horizon's free response from a linear model of the measured signals (beyond eq 11).

Over a horizon (``core.horizon``) the controller needs, besides the step sensitivities
S_j, the free response: where y goes with the command held at u(k-1). The identifier
rolled forward on its own predictions (``core.rollout``) gives one, but at a fast
sample rate its one-step error is of the order of y's change per sample, and rolled
h steps that error is the drift the held move then chases (doc/results.md: with the
plant's free response and the identifier's own S_j the 10 ms oscillator tracks; with
the identifier's free response it does not).

``LinearFreeResponse`` takes the free response from a linear model fitted online, by
recursive least squares with forgetting, to the signals the controller sees (y(k) and
the command the plant held), in increment (velocity) form, output by output:

    dy(k) = a dy(k-1) + c y(k-1) + b1 u(k-1) + b2 u(k-2) + e,   dy(k) = y(k) - y(k-1)

(``core.arx``'s ARX(2, 2), ``y(k) = A1 y(k-1) + A2 y(k-2) + B1 u(k-1) + B2 u(k-2) + e``
with ``a = -A2``, ``c = A1 + A2 - I``; for n outputs a, c are n x n, b1, b2 n x r). The
increment form keeps the regression conditioned where A1 ~ 2 I and A2 ~ -I (a plant
sampled many times per time constant). The free run starts from the measured y(k),
y(k-1) and holds u(k-1), so it needs no bias correction: ``y_pred_1 = y(k)``. Signals
are regressed normalised (the controller's Remark 2 offsets and scales).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

__all__ = ["FORGETTING", "LinearFreeResponse"]

# RLS forgetting factor: data about 1 / (1 - FORGETTING) = 1000 samples old weighs 1/e.
FORGETTING = 0.999
# The covariance starts at P0 I (normalised signals) and its trace is never let past that
# start's: with forgetting and no excitation P would otherwise grow without bound.
P0 = 1e8


class LinearFreeResponse:
    """RLS of the increment-form ARX(2, 2) and its free run with u(k-1) held.

    Parameters
    ----------
    n, r : int
        Outputs and inputs.
    y_offset, y_scale, u_offset, u_scale : sequences of float
        Remark 2's normalisation of y (n) and u (r).
    forgetting : float
        RLS forgetting factor lambda in (0, 1].
    """

    def __init__(self, n: int, r: int, y_offset: Sequence[float], y_scale: Sequence[float],
                 u_offset: Sequence[float], u_scale: Sequence[float],
                 forgetting: float = FORGETTING) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting {forgetting} is not in (0, 1]")
        self.n, self.r = n, r
        self.y_offset, self.y_scale = np.asarray(y_offset, float), np.asarray(y_scale, float)
        self.u_offset, self.u_scale = np.asarray(u_offset, float), np.asarray(u_scale, float)
        self.forgetting = forgetting
        p = 2 * n + 2 * r + 1
        self.theta = np.zeros((p, n))       # rows: dy(k-1), y(k-1), u(k-1), u(k-2), 1
        self.P = P0 * np.eye(p)
        self._trace_max = P0 * p
        self._y: deque[np.ndarray] = deque(maxlen=3)      # y(k-2), y(k-1), y(k)
        self._u: deque[np.ndarray] = deque(maxlen=2)      # u(k-2), u(k-1)
        self.updates = 0

    def _regressor(self, dy: np.ndarray, y: np.ndarray, u1: np.ndarray, u2: np.ndarray
                   ) -> np.ndarray:
        return np.concatenate([dy, y, u1, u2, [1.0]])

    def restart(self) -> None:
        """Forget the taps (the model is kept): the next samples follow a gap."""
        self._y.clear()
        self._u.clear()

    def observe(self, y: Sequence[float], u_prev: Sequence[float]) -> None:
        """y(k) and u(k-1), the command the plant held over [k-1, k); one RLS step.

        A non-finite sample is not learned from and restarts the taps (the model is kept).
        """
        yv = (np.asarray(y, float) - self.y_offset) / self.y_scale
        uv = (np.asarray(u_prev, float) - self.u_offset) / self.u_scale
        if not (np.all(np.isfinite(yv)) and np.all(np.isfinite(uv))):
            self.restart()
            return
        self._y.append(yv)
        self._u.append(uv)
        if len(self._y) < 3 or len(self._u) < 2:
            return
        y2, y1, y0 = self._y
        phi = self._regressor(y1 - y2, y1, self._u[1], self._u[0])
        Pphi = self.P @ phi
        gain = Pphi / (self.forgetting + phi @ Pphi)
        theta = self.theta + np.outer(gain, (y0 - y1) - phi @ self.theta)
        P = (self.P - np.outer(gain, Pphi)) / self.forgetting
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(P))):
            return
        trace = float(np.trace(P))
        if trace > self._trace_max:
            P *= self._trace_max / trace
        self.theta, self.P = theta, 0.5 * (P + P.T)
        self.updates += 1

    def _transition(self, held: np.ndarray) -> np.ndarray:
        """M of the model with u held: ``z(i+1) = M z(i)``, z = [y, dy, 1, I_r] (rows).

        ``dy(i+1) = a dy(i) + c y(i) + (b1 + b2) u + e``, ``y(i+1) = y(i) + dy(i+1)``; the
        constant row carries the held command's term, the I_r rows the tangent's
        ``b1 + b2`` per input.
        """
        n, r = self.n, self.r
        th = self.theta
        a, c = th[:n].T, th[n:2 * n].T
        b = th[2 * n:2 * n + r].T + th[2 * n + r:2 * n + 2 * r].T
        const = b @ held + th[-1]
        M = np.zeros((2 * n + 1 + r, 2 * n + 1 + r))
        dy_row = np.hstack([c, a, const[:, None], b])
        M[:n] = dy_row
        M[:n, :n] += np.eye(n)                 # y(i+1) = y(i) + dy(i+1)
        M[n:2 * n] = dy_row
        M[2 * n:, 2 * n:] = np.eye(1 + r)
        return M

    def _run(self, z0: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """``M^(j-1) z0`` at the points j (m, rows of z0, columns of z0), by powers of M.

        Cost in matrix products about log2 of each gap between points, whatever h is.
        """
        steps = np.maximum(np.asarray(steps, dtype=int), 1)
        M = self._transition(self._u[-1] if self._u else np.zeros(self.r))
        out = np.empty((len(steps), *z0.shape))
        order = np.argsort(steps, kind="stable")
        z, at = z0, 1
        for p in order:
            j = int(steps[p])
            if j > at:
                z = np.linalg.matrix_power(M, j - at) @ z
                at = j
            out[p] = z
        return out

    def step_response(self, steps: np.ndarray) -> np.ndarray:
        """The model's ``S_j = dy(k-1+j)/du(k-1)`` (m, n, r, plant units), u(k-1) held.

        ``S_1 = b1``; then the increment form's tangent: ``dS(i+1) = a dS(i) + c S(i) +
        b1 + b2``, ``S(i+1) = S(i) + dS(i+1)``.

        Examples
        --------
        >>> f = LinearFreeResponse(1, 1, [0.0], [1.0], [0.0], [1.0])
        >>> f.theta[:, 0] = [0.5, 0.0, 1.0, 0.0, 0.0]     # dy(k) = 0.5 dy(k-1) + u(k-1)
        >>> f.step_response(np.array([1, 2, 3])).ravel().tolist()
        [1.0, 2.5, 4.25]
        """
        n, r = self.n, self.r
        b1 = self.theta[2 * n:2 * n + r].T
        T1 = np.vstack([b1, b1, np.zeros((1, r)), np.eye(r)])   # S_1 = dS_1 = b1
        S = self._run(T1, steps)[:, :n]
        return S * self.y_scale[:, None] / self.u_scale[None, :]

    def free(self, steps: np.ndarray) -> np.ndarray:
        """``y(k-1+j) - y(k)`` (m, n, plant units) at the points j, u held at u(k-1).

        The model run from the measured y(k), y(k-1) with u(k) = u(k+1) = .. = u(k-1);
        j = 1 is 0. Zeros before two samples came, or where the run is not finite.

        Examples
        --------
        >>> f = LinearFreeResponse(1, 1, [0.0], [1.0], [0.0], [1.0])
        >>> f.theta[:, 0] = [0.5, 0.0, 0.0, 0.0, 0.0]     # dy(k) = 0.5 dy(k-1)
        >>> f.observe([0.0], [0.0]); f.observe([1.0], [0.0])
        >>> f.free(np.array([1, 2, 3])).ravel().tolist()
        [0.0, 0.5, 0.75]
        """
        out = np.zeros((len(steps), self.n))
        if len(self._y) < 2 or not self._u:
            return out
        y = self._y[-1]
        z0 = np.concatenate([y, y - self._y[-2], [1.0], np.zeros(self.r)])
        free = (self._run(z0, steps)[:, :self.n] - y) * self.y_scale
        if np.all(np.isfinite(free)):
            out[:] = free
        return out
