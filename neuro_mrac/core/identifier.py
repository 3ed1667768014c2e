"""NNI: the series-parallel neural identifier learned online (section 2.3, 2.5).

``y_hat(k+1) = NNI(x(k))`` with the regressor
``x(k) = [y(k) .. y(k-ny+1), u(k) .. u(k-nu+1)]``, each signal normalised as
``(s - offset) / scale`` (Remark 2), trained every sample by momentum
back-propagation (eq 8) on ``F_i = ((y(k+1) - y_hat(k+1)) / y_scale)^2``.

Robustness options (``core.schema.SCHEMA``; all off in ``config/paper/``):

- ``u_normalisation: auto|actuator``: Remark 2's command offset and scale taken
  from the actuator range (auto: when one was given), so the regressor is O(1)
  whatever the plant's volts.
- ``rate_normalisation``: the eq 8 step is divided by ``2 (delta + |g|^2)``,
  ``g = d out / d w`` (NLMS): ``learning_rate`` is then the fraction of the
  prediction error removed per sample, stable for any signal scale in (0, 2).
- ``init_output_scale``: the output layer's initial weights scaled.
- ``weight_limit``: a non-finite prediction, or weights of runaway norm, restore
  the last healthy weights, stop learning and set ``failure``; the published
  weights are never NaN.
- ``predict_increment`` (skip connection): ``y_hat(k+1) = y(k) + increment_scale
  NNI(x(k))``, trained on ``F_i = ((y(k+1) - y_hat(k+1)) / increment_scale)^2``.
  For an integrating plant (eq 34) the u-dependent part of y(k+1) is then the
  whole of the network's O(1) output instead of ~1 % of it, so dy_hat/du is
  learned from the part that depends on u.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.params import ControllerParams, IdentifierParams

__all__ = [
    "INCREMENT_POLE", "NORM_CHECK_EVERY", "PROBE_SAMPLES", "SKIP_GAIN", "SNAPSHOT_EVERY",
    "UNBOUNDED", "Identifier", "actuator_normalisation", "arx_poles", "output_normalisation",
    "uses_actuator_range",
]

# The shared default of |u_min|, |u_max|: no actuator range given.
UNBOUNDED = 1e3
# Healthy weights are snapshotted this often (samples): a copy, not an allocation.
SNAPSHOT_EVERY = 256
# Runaway weight norms are checked this often (samples; SNAPSHOT_EVERY is a multiple).
# A non-finite output is caught every sample; a norm growing past weight_limit within
# a few samples changes nothing before the next check.
NORM_CHECK_EVERY = 8
# predict_increment: the skip connection y(k) travels in the weights payload as one
# extra tanh unit with this input weight on x_0 = y_n(k) and output weight 1/SKIP_GAIN:
# tanh(g x)/g = x (1 - (g x)^2/3 + ..), off by ~3e-9 x^3 for |x| ~ 1, and it has no
# weight on u(k), so the payload's dy_hat/du is exactly the identifier's.
SKIP_GAIN = 1e-4
# increment_detection: outputs observed before predict_increment is chosen, and the
# sum of the fitted AR coefficients from which it is (see _decide_increment).
PROBE_SAMPLES = 100
INCREMENT_POLE = 0.8


# The two learning blocks, which normalise their signals alike (Remark 2).
Network = IdentifierParams | ControllerParams


def uses_actuator_range(params: Network) -> bool:
    """Whether Remark 2 for u comes from the actuator range (``u_normalisation``)."""
    mode, lo, hi = params.u_normalisation, params.u_min, params.u_max
    return mode == "actuator" or (mode == "auto" and (lo > -UNBOUNDED or hi < UNBOUNDED))


def actuator_normalisation(params: Network) -> tuple[float, float]:
    """Remark 2 for u: ``(u_offset, u_scale)``, from the actuator range or as given."""
    if uses_actuator_range(params):
        lo, hi = params.u_min, params.u_max
        return 0.5 * (lo + hi), 0.5 * (hi - lo)
    return params.u_offset, params.u_scale


def output_normalisation(params: Network) -> tuple[float, float]:
    """Remark 2 for y: ``(y_offset, y_scale)``, from the stated output range or as given.

    When the config states ``y_min < y_max`` (the output's expected operating range)
    the offset and scale are its centre and half-width, so the networks see O(1)
    signals; otherwise ``y_offset`` and ``y_scale`` as given (default 0 and 1).
    """
    lo, hi = params.y_min, params.y_max
    if hi > lo:
        return 0.5 * (lo + hi), 0.5 * (hi - lo)
    return params.y_offset, params.y_scale


def arx_poles(probe: list[tuple[float, float]], delay: int) -> tuple[float, float]:
    """``(a1 + a2, spectral radius)`` of a least-squares ARX(2, 2) fit over ``probe``.

    ``probe[k] = (y(k), u(k-1))``; the fit is ``y(k+1) = a1 y(k) + a2 y(k-1) + b1 u(k-d)
    + b2 u(k-d-1) + c``. ``a1 + a2`` is 1 for an integrator and the pole for a first-order
    plant; the spectral radius, the largest modulus of the roots of ``z^2 - a1 z - a2``,
    is 1 or more for a plant that does not forget its input (unstable, or integrating).
    (0, 0) when the probe is too short.
    """
    y = np.asarray([p[0] for p in probe])
    u = np.asarray([p[1] for p in probe])    # u[k] = u(k-1)
    # Rows k = d+2 .. n-1: target y(k), regressors y(k-1), y(k-2), u(k-1-d), u(k-2-d).
    k = np.arange(delay + 2, len(y))
    if len(k) <= 5:
        return 0.0, 0.0
    rows = np.column_stack([y[k - 1], y[k - 2], u[k - delay], u[k - delay - 1],
                            np.ones(len(k))])
    coef = np.linalg.lstsq(rows, y[k], rcond=None)[0]
    if not np.all(np.isfinite(coef)):
        return float("nan"), float("nan")
    roots = np.roots([1.0, -float(coef[0]), -float(coef[1])])
    return float(coef[0] + coef[1]), float(np.max(np.abs(roots)))


class Identifier:
    """The online identifier of one SISO plant.

    Per sample k, ``observe(y(k), u(k-1))`` scores the prediction of y(k) made
    at k-1, learns from it, and shifts the regressor; ``weights_payload()`` then
    holds W(k) and x(k) without u(k), which the sensitivity block completes.
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any], seed: int) -> Identifier:
        """The identifier of a resolved ``identifier`` section (``Config.params``)."""
        return cls(IdentifierParams.of(params), seed)

    def __init__(self, params: IdentifierParams, seed: int) -> None:
        self.params = params
        # Dead time d: x(k) = [y(k) .., u(k) .. u(k-nu-d+1)] predicts y(k+1+d), and y(k)
        # scores the regressor completed d+1 samples earlier (kept here).
        self.delay = params.input_delay
        self.ny, self.nu = params.y_taps, params.u_taps + self.delay
        self.y_offset, self.y_scale = output_normalisation(params)
        self.u_offset, self.u_scale = actuator_normalisation(params)
        self.learning_rate = params.learning_rate
        self.momentum = params.momentum
        self.normalised = params.rate_normalisation
        self.rate_delta = params.rate_delta
        self.weight_limit = params.weight_limit
        self.net = MLP(params.inputs, params.hidden, 1,
                       seeds.generator(seed, seeds.IDENTIFIER_WEIGHTS), params.init_scale)
        self.net.W2 *= params.init_output_scale
        self.increment = params.predict_increment
        # Output normalisation: y_scale, or the increment's own scale (skip connection).
        self.out_scale = params.increment_scale if self.increment else self.y_scale
        # Automatic choice of predict_increment from the first PROBE_SAMPLES outputs.
        self.detect = params.increment_detection and not self.increment
        self._probe: list[tuple[float, float]] = []
        self.choices: dict[str, str] = {}
        self._seed = seed
        self._healthy = self.net.params.copy()
        self.learning = True
        self.failure: str | None = None
        self._pending: deque[np.ndarray] = deque()
        # Normalised regressor x(k), built in the network's input buffer (no copy) unless
        # a delayed regressor must be replayed through the network.
        self.x = self.net.x if not self.delay else np.zeros(self.ny + self.nu)
        self.k = 0
        self._fresh = False      # the next observe starts the regressor afresh (a resync)
        self.last_error = float("nan")
        n = self.net
        nx = self.ny + self.nu
        # The payload is one one-hidden-layer network whose output is y_hat(k+1)
        # normalised by y_scale; with the skip connection it has one extra unit (zero
        # until the increment is chosen, when the choice is automatic).
        self.skip = self.increment or self.detect
        h = n.hidden + (1 if self.skip else 0)
        self.weights_shapes = ((h, nx), (h,), (1, h), (1,), (nx,), (4,))
        self._payload = np.zeros(h * (nx + 2) + 1 + nx + 4)
        self._payload[-4:] = (self.ny, self.u_offset, self.u_scale, self.y_scale)
        if self.skip:
            i = h * nx
            w1 = self._payload[:i].reshape(h, nx)
            self._skip_w = (w1[-1:, 0:1], self._payload[i + h + h - 1:i + h + h])
            # Views of the payload's W1 rows, b1, W2 row and b2 of the learned units.
            self._pw1 = w1[:-1]
            self._pb1 = self._payload[i:i + h - 1]
            self._pw2 = self._payload[i + h:i + 2 * h - 1]
            self._pb2 = self._payload[i + 2 * h:i + 2 * h + 1]
            self._set_skip()

    def _set_skip(self) -> None:
        """The skip unit's weights and the learned units' output ratio in the payload."""
        on = self.increment
        self._skip_w[0][:] = SKIP_GAIN if on else 0.0   # the skip unit reads y_n(k) only
        self._skip_w[1][:] = 1.0 / SKIP_GAIN if on else 0.0   # its output weight
        self._ratio = self.out_scale / self.y_scale if on else 1.0

    def _decide_increment(self) -> None:
        """Choose predict_increment from the probe: whether the plant integrates.

        A least-squares ARX fit ``y(k+1) = a1 y(k) + a2 y(k-1) + b1 u(k-d) + b2 u(k-d-1)
        + c`` over the probe (the warm-up's excitation) gives ``a1 + a2``, 1 for an
        integrator and the pole for a first-order plant. At INCREMENT_POLE or above (an
        integrating, unstable or finely sampled slow plant) the u-dependent part of
        y(k+1) is a small fraction of y, so NNI predicts the increment
        y(k+1) - y(k) (on the scale of the largest increment seen, times d+1 under
        dead time) and is restarted.
        """
        y = np.asarray([p[0] for p in self._probe])
        d = self.delay
        dy = np.diff(y)
        step = float(np.max(np.abs(dy))) * (d + 1) if len(dy) else 0.0
        ratio = arx_poles(self._probe, d)[0]
        if ratio >= INCREMENT_POLE and step > 0.0 and math.isfinite(ratio):
            self.increment = True
            self.out_scale = step
            self.net = MLP(self.params.inputs, self.params.hidden, 1,
                           seeds.generator(self._seed, seeds.IDENTIFIER_WEIGHTS),
                           self.params.init_scale)
            self.net.W2 *= self.params.init_output_scale
            if not self.delay:
                self.net.x[:] = self.x
                self.x = self.net.x
            self._healthy = self.net.params.copy()
            self._set_skip()
            self.choices["predict_increment"] = (
                f"on, increment_scale {step:.3g}: ARX a1 + a2 = {ratio:.4g} >= "
                f"{INCREMENT_POLE:g} over the first {len(y)} samples (the plant integrates)")
        else:
            self.choices["predict_increment"] = (
                f"off: ARX a1 + a2 = {ratio:.4g} < {INCREMENT_POLE:g} over the first "
                f"{len(y)} samples")

    def predict(self, x: np.ndarray) -> float:
        """y_hat for a normalised regressor ``x`` (de-normalised output)."""
        out = self.net.forward1(x)
        if self.increment:
            # Skip connection: y(k) (de-normalised x_0) plus the scaled increment.
            return self.y_offset + self.y_scale * float(x[0]) + self.out_scale * out
        return self.y_offset + self.y_scale * out

    def _fail(self, reason: str) -> None:
        # The last healthy weights keep the Jacobian finite and meaningful; learning stops.
        self.net.params[:] = self._healthy
        self.net.velocity[:] = 0.0
        self.learning = False
        self.failure = self.failure or reason

    def _guard(self, y_hat: float) -> bool:
        """Divergence guard: whether the weights are healthy (snapshotting them if so)."""
        if not math.isfinite(y_hat):
            self._fail(f"identifier prediction became non-finite at sample {self.k}")
            return False
        return self._guard_weights()

    def _guard_weights(self) -> bool:
        """The weight-norm half of the guard (every NORM_CHECK_EVERY samples), and the snapshot."""
        if self.weight_limit > 0.0 and self.k % NORM_CHECK_EVERY == 0:
            norm2 = self._weights_norm2()
            if not norm2 <= self.weight_limit * self.weight_limit:   # also catches NaN
                self._fail(f"identifier weights ran away at sample {self.k} "
                           f"(|w|^2 = {norm2:.3g})")
                return False
        if self.k % SNAPSHOT_EVERY == 0:
            self._snapshot()
        return True

    def _weights_norm2(self) -> float:
        p = self.net.params
        return float(np.dot(p, p))

    def _snapshot(self) -> None:
        self._healthy[:] = self.net.params

    def resync(self) -> None:
        """Samples were skipped: the next ``observe`` neither scores nor learns.

        Its prediction was made for a sample long gone; the regressor is rebuilt
        from that sample alone (y taps at y(k), u taps at the command the plant held).
        """
        self._fresh = True

    def observe(self, y: float, u_applied: float) -> float | None:
        """Take y(k) and u(k-1); learn; return the prediction of y(k) made at k-1-d.

        Returns None at k = 0, when no prediction exists yet (NaN for k <= d).
        """
        if self.detect:
            self._probe.append((y, u_applied))
            if len(self._probe) >= PROBE_SAMPLES:
                self.detect = False
                self._decide_increment()
        yn = (y - self.y_offset) / self.y_scale
        x = self.x
        y_hat = None
        if self.k == 0:
            x[:self.ny] = yn        # the past is taken to have rested at y(0)
        elif self._fresh:
            self._fresh = False
            x[:self.ny] = yn
            x[self.ny + 1:] = (u_applied - self.u_offset) / self.u_scale
            self.last_error = float("nan")
        else:
            x[self.ny] = (u_applied - self.u_offset) / self.u_scale   # completes x(k-1)
            scored = x
            if self.delay:
                self._pending.append(x.copy())
                scored = self._pending.popleft() if len(self._pending) > self.delay else None
            y_hat = self.predict(scored) if scored is not None else float("nan")
            err = (y - y_hat) / self.out_scale
            self.last_error = y - y_hat
            if (scored is not None and self.learning and self._guard(y_hat)
                    and math.isfinite(err)):
                if self.normalised:
                    self.net.normalised_step(err, 1.0, self.learning_rate, self.rate_delta,
                                             self.momentum)
                else:
                    self.net.train_step(-2.0 * err, self.learning_rate, self.momentum)
            # Shift: x(k) = [y(k), y(k-1).., u(k)=?, u(k-1)..]
            x[1:] = x[:-1]    # one shift of both tap lines (numpy handles the overlap)
            x[0] = yn
        x[self.ny] = 0.0
        self.k += 1
        return y_hat

    def weights_payload(self) -> np.ndarray:
        """W1, b1, W2, b2, x(k) (u(k) entry 0), and (u slot, u offset, u scale, y scale).

        With ``predict_increment`` the network written is NNI with its output layer
        times ``increment_scale / y_scale`` plus the skip unit, so its output is
        ``(y_hat(k+1) - y_offset) / y_scale`` as without it (eq 11 through it is exact).
        """
        nx = len(self.x)
        if self.skip:
            net = self.net
            self._pw1[:] = net.W1
            self._pb1[:] = net.b1
            np.multiply(net.W2[0], self._ratio, out=self._pw2)
            np.multiply(net.b2, self._ratio, out=self._pb2)
            self._payload[-4 - nx:-4] = self.x
            return self._payload
        n = self.net.size
        self.net.write_weights(self._payload)
        self._payload[n:n + nx] = self.x
        return self._payload
