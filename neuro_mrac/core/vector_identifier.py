"""NNI for a plant of n outputs and r inputs (section 2.3, 2.5): one network or n of them.

``y_hat(k+1) = NNI(x(k))``, ``x(k) = [y_1(k) .. y_1(k-ny+1), .., y_n(k) .., u_1(k) ..
u_1(k-nu+1), .., u_r(k) ..]``: the taps of every output, then of every input,
each signal normalised by its own offset and scale (Remark 2, one per entry),
trained every sample on ``F_i = sum_i ((y_i(k+1) - y_hat_i(k+1)) / scale_i)^2``.
With n = r = 1 this is ``core.identifier.Identifier``'s scheme; the SISO loop
keeps that class, whose numbers the trajectory hashes pin.

``networks``: ``shared`` is one network with n outputs (n x hidden output weights on
one hidden layer); ``per_output`` is n single-output networks of ``hidden`` units each on
the same regressor, each trained on its own output's error (its own NLMS step). Their
payload is the one network they make together: the hidden layers stacked, W2
block-diagonal, so the sensitivity and the wire do not tell them apart. For n = 1
both are one network. ``doc/results.md`` (Example 6) measures the two.

Every robustness option of the identifier, in its vector form:

- ``u_normalisation``, ``y_min``/``y_max``: per input and per output.
- ``rate_normalisation``: the NLMS step of ``MLP.normalised_step_matrix`` (the
  rate divided by ``2 (delta + |G|_F^2)``, G = d out / d w, n x P).
- ``predict_increment``: per output, ``y_hat_i(k+1) = y_i(k) + scale_i NNI_i(x)``;
  ``increment_detection`` chooses it output by output from the ARX(2, 2) fit of
  the warm-up (``arx_fit``): on where ``a1_ii + a2_ii >= INCREMENT_POLE``, with
  the output's largest |y_i(k+1) - y_i(k)| as its scale.
- ``weight_limit``, ``init_output_scale``: as for one output.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.identifier import (
    INCREMENT_POLE,
    PROBE_SAMPLES,
    SKIP_GAIN,
    UNBOUNDED,
    Identifier,
)
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.params import ControllerParams, IdentifierParams
from neuro_mrac.core.sizes import entries

__all__ = ["VectorIdentifier", "arx_fit", "vector_actuator_normalisation",
           "vector_output_normalisation", "vector_uses_actuator_range"]

Network = IdentifierParams | ControllerParams


def vector_uses_actuator_range(p: Network, r: int) -> np.ndarray:
    """``uses_actuator_range`` input by input (``auto``: where that input's range was given)."""
    lo, hi = entries(p.u_min, r), entries(p.u_max, r)
    given = (lo > -UNBOUNDED) | (hi < UNBOUNDED)
    return np.full(r, p.u_normalisation == "actuator") | ((p.u_normalisation == "auto") & given)


def vector_actuator_normalisation(p: Network, r: int) -> tuple[np.ndarray, np.ndarray]:
    """Remark 2 for u, input by input: ``(u_offset, u_scale)`` of ``actuator_normalisation``."""
    lo, hi = entries(p.u_min, r), entries(p.u_max, r)
    use = vector_uses_actuator_range(p, r)
    offset = np.where(use, 0.5 * (lo + hi), entries(p.u_offset, r))
    scale = np.where(use, 0.5 * (hi - lo), entries(p.u_scale, r))
    return offset, scale


def vector_output_normalisation(p: Network, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Remark 2 for y, output by output: the stated range's centre and half-width, or as given."""
    lo, hi = entries(p.y_min, n), entries(p.y_max, n)
    ranged = hi > lo
    return (np.where(ranged, 0.5 * (lo + hi), entries(p.y_offset, n)),
            np.where(ranged, 0.5 * (hi - lo), entries(p.y_scale, n)))


def arx_fit(y: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
    """``(a1_ii + a2_ii per output, spectral radius)`` of a least-squares vector ARX(2, 2).

    ``y[k] = y(k)`` (N, n), ``u[k] = u(k-1)`` (N, r); the fit is ``y(k+1) = A1 y(k) +
    A2 y(k-1) + B1 u(k) + B2 u(k-1) + c``. The radius is the largest eigenvalue modulus
    of the companion ``[[A1, A2], [I, 0]]``; for n = 1 both are ``identifier.arx_poles``'s.
    Zeros when the probe is too short, NaN when the fit is not finite.
    """
    n = y.shape[1]
    k = np.arange(2, len(y))
    if len(k) <= 2 * (n + u.shape[1]) + 3:
        return np.zeros(n), 0.0
    rows = np.column_stack([y[k - 1], y[k - 2], u[k], u[k - 1], np.ones(len(k))])
    coef = np.linalg.lstsq(rows, y[k], rcond=None)[0]      # (2n + 2r + 1, n)
    if not np.all(np.isfinite(coef)):
        return np.full(n, np.nan), float("nan")
    a1, a2 = coef[:n].T, coef[n:2 * n].T
    companion = np.block([[a1, a2], [np.eye(n), np.zeros((n, n))]])
    radius = float(np.max(np.abs(np.linalg.eigvals(companion))))
    return np.diag(a1) + np.diag(a2), radius


class VectorIdentifier:
    """The online identifier of a plant of n outputs and r inputs.

    Per sample, ``observe(y(k), u(k-1))`` (n- and r-vectors) scores the prediction
    made at k-1, learns, and shifts the regressor; ``weights_payload()`` then holds
    W(k) and x(k) with the u(k) entries 0 (``core.sensitivity.VectorSensitivity``
    completes them).
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any], seed: int, n: int,
                    r: int) -> VectorIdentifier:
        """The identifier of a resolved ``identifier`` section for n outputs, r inputs."""
        return cls(IdentifierParams.of(params), seed, n, r)

    def __init__(self, params: IdentifierParams, seed: int, n: int, r: int) -> None:
        self.params, self.n, self.r, self._seed = params, n, r, seed
        self.ny, self.nu = params.y_taps, params.u_taps
        self.nx = n * self.ny + r * self.nu
        self.y_offset, self.y_scale = vector_output_normalisation(params, n)
        self.u_offset, self.u_scale = vector_actuator_normalisation(params, r)
        self.learning_rate, self.momentum = params.learning_rate, params.momentum
        self.normalised, self.rate_delta = params.rate_normalisation, params.rate_delta
        self.weight_limit = params.weight_limit
        self.increment = np.full(n, params.predict_increment)
        self.out_scale = np.where(self.increment, params.increment_scale, self.y_scale)
        self.detect = params.increment_detection and not params.predict_increment
        self._probe_y: list[np.ndarray] = []
        self._probe_u: list[np.ndarray] = []
        self.choices: dict[str, str] = {}
        self._new_net()
        self.learning = True
        self.failure: str | None = None
        self.Y = np.zeros((n, self.ny))      # normalised taps, column 0 = sample k
        self.U = np.zeros((r, self.nu))
        self.k = 0
        self.last_error = np.full(n, np.nan)
        # The payload: NNI plus one skip unit per output (zero weights where that output
        # predicts y itself), so its output is (y_hat - y_offset) / y_scale whatever the
        # choice, and dy_hat/du through it is exact (the skip units read no u).
        self.skip = bool(params.predict_increment or self.detect)
        h = params.hidden * (1 if self.shared else n) + (n if self.skip else 0)
        self.weights_shapes = ((h, self.nx), (h,), (n, h), (n,), (self.nx,), (3 * r + n,))
        self.u_slots = n * self.ny + self.nu * np.arange(r)
        self._meta = np.concatenate([self.u_slots, self.u_offset, self.u_scale, self.y_scale])

    @property
    def shared(self) -> bool:
        """One network with n outputs (else one network per output)."""
        return self.params.networks == "shared" or self.n == 1

    def _new_net(self) -> None:
        p = self.params
        rng = seeds.generator(self._seed, seeds.IDENTIFIER_WEIGHTS)
        # per output: each a SISO-sized network, so the compiled kernel runs it
        self.nets = ([MLP(self.nx, p.hidden, self.n, rng, p.init_scale, compiled=False)]
                     if self.shared else
                     [MLP(self.nx, p.hidden, 1, rng, p.init_scale) for _ in range(self.n)])
        for net in self.nets:
            net.W2 *= p.init_output_scale
        self._healthy = [net.params.copy() for net in self.nets]
        self._out = np.zeros(self.n)

    @property
    def net(self) -> MLP:
        """The network of ``networks: shared``."""
        if not self.shared:
            raise AttributeError("networks: per_output has one network per output (nets)")
        return self.nets[0]

    def _forward(self, x: np.ndarray) -> np.ndarray:
        if self.shared:
            return self.nets[0].forward(x)
        for i, net in enumerate(self.nets):
            self._out[i] = net.forward1(x)
        return self._out

    def _learn(self, err: np.ndarray) -> None:
        """One eq 8 step on the normalised errors (n,), at the last forward pass."""
        lr, mom = self.learning_rate, self.momentum
        if self.shared:
            if self.normalised:
                self.nets[0].normalised_step_matrix(err, np.eye(self.n), lr, self.rate_delta,
                                                    mom)
            else:
                self.nets[0].train_step(-2.0 * err, lr, mom)
            return
        for e, net in zip(err, self.nets, strict=True):
            if self.normalised:
                net.normalised_step(float(e), 1.0, lr, self.rate_delta, mom)
            else:
                net.train_step(-2.0 * float(e), lr, mom)

    def _weights_norm2(self) -> float:
        return float(sum(np.dot(net.params, net.params) for net in self.nets))

    def _snapshot(self) -> None:
        for net, healthy in zip(self.nets, self._healthy, strict=True):
            healthy[:] = net.params

    def _layers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """W1, b1, W2, b2 of the network the payload carries (per output: stacked)."""
        if self.shared:
            net = self.nets[0]
            return net.W1, net.b1, net.W2, net.b2
        h = self.params.hidden
        w2 = np.zeros((self.n, self.n * h))
        for i, net in enumerate(self.nets):
            w2[i, i * h:(i + 1) * h] = net.W2[0]
        return (np.vstack([net.W1 for net in self.nets]),
                np.concatenate([net.b1 for net in self.nets]), w2,
                np.concatenate([net.b2 for net in self.nets]))

    def _decide_increment(self) -> None:
        """Choose predict_increment per output from the warm-up's ARX fit (see the module)."""
        y, u = np.asarray(self._probe_y), np.asarray(self._probe_u)
        ratio, _ = arx_fit(y, u)
        step = np.max(np.abs(np.diff(y, axis=0)), axis=0)
        on = (ratio >= INCREMENT_POLE) & (step > 0.0) & np.isfinite(ratio)
        for i in range(self.n):
            self.choices[f"predict_increment.{i}"] = (
                f"on, increment_scale {step[i]:.3g}: ARX a1 + a2 = {ratio[i]:.4g} >= "
                f"{INCREMENT_POLE:g}" if on[i] else
                f"off: ARX a1 + a2 = {ratio[i]:.4g} < {INCREMENT_POLE:g}") + (
                f" over the first {len(y)} samples")
        if on.any():
            self.increment = on
            self.out_scale = np.where(on, step, self.y_scale)
            self._new_net()

    def predict(self, x: np.ndarray) -> np.ndarray:
        """y_hat (n,) for a normalised regressor ``x`` (de-normalised)."""
        out = self._forward(x)
        y_now = self.y_offset + self.y_scale * x[self.ny * np.arange(self.n)]
        return np.where(self.increment, y_now + self.out_scale * out,
                        self.y_offset + self.y_scale * out)

    def _fail(self, reason: str) -> None:
        for net, healthy in zip(self.nets, self._healthy, strict=True):
            net.params[:] = healthy
            net.velocity[:] = 0.0
        self.learning = False
        self.failure = self.failure or reason

    def _guard(self, y_hat: np.ndarray) -> bool:
        """Divergence guard: whether the weights are healthy (snapshotting them if so)."""
        if not np.all(np.isfinite(y_hat)):
            self._fail(f"identifier prediction became non-finite at sample {self.k}")
            return False
        return Identifier._guard_weights(self)  # type: ignore[arg-type]

    @property
    def regressor(self) -> np.ndarray:
        """The normalised regressor of sample k (its u(k) entries 0 after ``observe``)."""
        return np.concatenate([self.Y.ravel(), self.U.ravel()])

    def observe(self, y: np.ndarray, u_applied: np.ndarray) -> np.ndarray | None:
        """Take y(k) and u(k-1); learn; return the prediction of y(k) made at k-1 (None at 0)."""
        y = np.asarray(y, dtype=float)
        if self.detect:
            self._probe_y.append(y.copy())
            self._probe_u.append(np.asarray(u_applied, dtype=float).copy())
            if len(self._probe_y) >= PROBE_SAMPLES:
                self.detect = False
                self._decide_increment()
        yn = (y - self.y_offset) / self.y_scale
        y_hat = None
        if self.k == 0:
            self.Y[:] = yn[:, None]
        else:
            self.U[:, 0] = (np.asarray(u_applied, dtype=float) - self.u_offset) / self.u_scale
            x = self.regressor
            y_hat = self.predict(x)
            err = (y - y_hat) / self.out_scale
            self.last_error = y - y_hat
            if self.learning and self._guard(y_hat) and np.all(np.isfinite(err)):
                self._learn(err)
            self.Y[:, 1:] = self.Y[:, :-1]
            self.Y[:, 0] = yn
            self.U[:, 1:] = self.U[:, :-1]
        self.U[:, 0] = 0.0
        self.k += 1
        return y_hat

    def weights_payload(self) -> np.ndarray:
        """W1, b1, W2, b2, x(k), then the meta block (u slots, u offsets, u scales, y scales).

        With a skip connection the payload's network is NNI with output row i times
        ``out_scale_i / y_scale_i`` where output i predicts its increment, plus n skip
        units (unit i reads y_i(k), ``SKIP_GAIN``, and writes output i, ``1/SKIP_GAIN``).
        """
        W1, b1, W2, b2 = self._layers()
        n, h = self.n, len(b1)
        if not self.skip:
            return np.concatenate([W1.ravel(), b1, W2.ravel(), b2, self.regressor, self._meta])
        ratio = np.where(self.increment, self.out_scale / self.y_scale, 1.0)
        w1 = np.zeros((h + n, self.nx))
        w1[:h] = W1
        w1[h + np.arange(n), self.ny * np.arange(n)] = np.where(self.increment, SKIP_GAIN, 0.0)
        w2 = np.zeros((n, h + n))
        w2[:, :h] = W2 * ratio[:, None]
        w2[np.arange(n), h + np.arange(n)] = np.where(self.increment, 1.0 / SKIP_GAIN, 0.0)
        return np.concatenate([w1.ravel(), np.concatenate([b1, np.zeros(n)]), w2.ravel(),
                               b2 * ratio, self.regressor, self._meta])

