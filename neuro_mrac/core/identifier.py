"""NNI: the series-parallel neural identifier learned online (section 2.3, 2.5).

For a plant of n outputs and r inputs, ``y_hat(k+1) = NNI(x(k))`` with the regressor
``x(k) = [y_1(k) .. y_1(k-ny+1), .., y_n(k) .., u_1(k) .. u_1(k-nu+1), .., u_r(k) ..]``:
the taps of every output, then of every input, each signal normalised as ``(s - offset)
/ scale`` by its own offset and scale (Remark 2), trained every sample by momentum
back-propagation (eq 8) on ``F_i = sum_i ((y_i(k+1) - y_hat_i(k+1)) / y_scale_i)^2``.
A SISO plant is n = r = 1 of it.

``networks``: ``per_output`` (the default) is n single-output networks of ``hidden``
units on the one regressor, each trained on its own output's error; ``shared`` is one
network with n outputs. For n = 1 both are one network. The weights payload carries
either as one network (per output: the hidden layers stacked, W2 block-diagonal), so
the sensitivity and the wire do not tell them apart.

Robustness options (``core.schema.SCHEMA``; all off in ``config/paper/``):

- ``u_normalisation: auto|actuator``: Remark 2's command offset and scale taken
  from the actuator range (auto: where one was given), so the regressor is O(1)
  whatever the plant's volts; ``y_min``/``y_max`` alike for the outputs.
- ``rate_normalisation``: the eq 8 step is divided by ``2 (delta + |g|^2)``,
  ``g = d out / d w`` (NLMS, ``MLP.nlms``): ``learning_rate`` is then the fraction of
  the prediction error removed per sample, stable for any signal scale in (0, 2).
- ``init_output_scale``: the output layer's initial weights scaled.
- ``weight_limit``: a non-finite prediction, or weights of runaway norm, restore
  the last healthy weights, stop learning and set ``failure``; the published
  weights are never NaN.
- ``predict_increment`` (skip connection), output by output: ``y_hat_i(k+1) = y_i(k) +
  increment_scale_i NNI_i(x(k))``, trained on the error over increment_scale_i. For an
  integrating plant (eq 34) the u-dependent part of y(k+1) is then the whole of the
  network's O(1) output instead of ~1 % of it, so dy_hat/du is learned from the part
  that depends on u. ``increment_detection`` chooses it from the warm-up's ARX fit
  (``core.arx``), output by output.
- ``input_delay`` d: u(k) first reaches y(k+1+d), so each input has d more taps and
  y(k) scores the prediction made d+1 samples earlier (from x(k-1-d)).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from neuro_mrac.core import kernel, seeds
from neuro_mrac.core.arx import Probe
from neuro_mrac.core.identifier_core import NON_FINITE, RAN_AWAY, IdentifierCore
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.normalisation import actuator_normalisation, output_normalisation
from neuro_mrac.core.params import IdentifierParams

__all__ = ["INCREMENT_POLE", "NORM_CHECK_EVERY", "SKIP_GAIN", "SNAPSHOT_EVERY",
           "Identifier"]

# Healthy weights are snapshotted this often (samples): a copy, not an allocation.
SNAPSHOT_EVERY = 256
# Runaway weight norms are checked this often (samples; SNAPSHOT_EVERY is a multiple).
# A non-finite output is caught every sample; a norm growing past weight_limit within
# a few samples changes nothing before the next check.
NORM_CHECK_EVERY = 8
# predict_increment: the skip connection y_i(k) travels in the weights payload as one
# extra tanh unit per output with this input weight on x = y_i(k) and output weight
# 1/SKIP_GAIN: tanh(g x)/g = x (1 - (g x)^2/3 + ..), off by ~3e-9 x^3 for |x| ~ 1, and
# it has no weight on u(k), so the payload's dy_hat/du is exactly the identifier's.
SKIP_GAIN = 1e-4
# increment_detection: the sum of the fitted AR coefficients from which predict_increment
# is chosen (see _decide_increment).
INCREMENT_POLE = 0.8


class Identifier:
    """The online identifier of a plant of n outputs and r inputs.

    Per sample k, ``observe(y(k), u(k-1))`` (n and r floats) scores the prediction of
    y(k) made at k-1, learns from it, and shifts the regressor; ``weights_payload()``
    then holds W(k) and x(k) with its u(k) entries 0, which the sensitivity completes.
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any], seed: int, n: int = 1,
                    r: int = 1) -> Identifier:
        """The identifier of a resolved ``identifier`` section for n outputs, r inputs."""
        return cls(IdentifierParams.of(params), seed, n, r)

    def __init__(self, params: IdentifierParams, seed: int, n: int = 1, r: int = 1) -> None:
        p = self.params = params
        self.n, self.r, self._seed = n, r, seed
        # Dead time d: x(k) = [y(k) .., u(k) .. u(k-nu-d+1)] predicts y(k+1+d), and y(k)
        # scores the regressor completed d+1 samples earlier (kept in a ring).
        self.delay = p.input_delay
        self.ny, self.nu = p.y_taps, p.u_taps + self.delay
        self.nx = nx = p.inputs(n, r)
        self.y_slots = tuple(i * self.ny for i in range(n))            # y_i(k) in x
        self.u_slots = tuple(n * self.ny + j * self.nu for j in range(r))   # u_j(k) in x
        self.y_offset, self.y_scale = output_normalisation(p, n)
        self.u_offset, self.u_scale = actuator_normalisation(p, r)
        self.learning_rate, self.momentum = p.learning_rate, p.momentum
        self.normalised, self.rate_delta = p.rate_normalisation, p.rate_delta
        self.weight_limit = p.weight_limit
        self.increment = [p.predict_increment] * n
        # Output normalisation: y_scale, or the increment's own scale (skip connection).
        self.out_scale = [p.increment_scale if p.predict_increment else s
                          for s in self.y_scale]
        # Automatic choice of predict_increment from the first PROBE_SAMPLES samples.
        self.detect = p.increment_detection and not p.predict_increment
        self._probe = Probe()
        self.choices: dict[str, str] = {}
        # The networks' one input buffer [x; 1]: every network reads the regressor there.
        self._xa = np.zeros(nx + 1)
        self._input = self._xa[:nx]
        self._new_nets()
        self.learning = True
        self.failure: str | None = None
        # The normalised regressor x(k): the networks' input itself, unless a delayed
        # regressor must be replayed through them.
        self.x = self._input if not self.delay else np.zeros(nx)
        self._ring = np.zeros((self.delay + 1, nx))   # the last d+1 completed regressors
        self._ring_count = 0
        self.k = 0
        self._fresh = False      # the next observe starts the regressor afresh (a resync)
        self._layout()
        self._new_core()

    @property
    def shared(self) -> bool:
        """One network with n outputs (else one network per output)."""
        return self.params.networks == "shared" or self.n == 1

    @property
    def net(self) -> MLP:
        """The one network (``networks: shared``, or one output)."""
        if not self.shared:
            raise AttributeError("networks: per_output has one network per output (nets)")
        return self.nets[0]

    def _new_core(self) -> None:
        """The per-sample arithmetic for the networks and choices as they are.

        Compiled where the kernel was built (from the reference's constants), else the
        reference itself.
        """
        core = IdentifierCore(self)
        self.core = (kernel.compiled.IdentifierCore(core)
                     if kernel.compiled is not None and all(net.compiled for net in self.nets)
                     else core)

    @property
    def last_error(self) -> list[float]:
        """y(k) - y_hat(k) of the last sample scored (NaN when none was)."""
        return self.core.last_error

    def _new_nets(self) -> None:
        """NNI as drawn from the seed: one network of n outputs, or n of one."""
        p = self.params
        rng = seeds.generator(self._seed, seeds.IDENTIFIER_WEIGHTS)
        outputs = [self.n] if self.shared else [1] * self.n
        self.nets = [MLP(self.nx, p.hidden, m, rng, p.init_scale, xa=self._xa) for m in outputs]
        for net in self.nets:
            net.W2 *= p.init_output_scale
        self._healthy = [net.params.copy() for net in self.nets]

    # ------------------------------------------------------------ the weights payload
    def _layout(self) -> None:
        """The payload's blocks, and where each network writes its own (W1, b1, W2, b2).

        One one-hidden-layer network whose output is y_hat(k+1) normalised by y_scale;
        with the skip connection it has n extra units (zero until the increment is
        chosen, where the choice is automatic).
        """
        n, nx, hidden = self.n, self.nx, self.params.hidden
        self.skip = bool(self.params.predict_increment or self.detect)
        self._learned = learned = hidden * (1 if self.shared else n)
        h = learned + (n if self.skip else 0)
        self.weights_shapes = ((h, nx), (h,), (n, h), (n,), (nx,), (3 * self.r + n,))
        self._b1_at, self._w2_at = h * nx, h * (nx + 1)
        self._b2_at = self._w2_at + n * h
        self._x_at = self._b2_at + n
        self._payload = np.zeros(self._x_at + nx + 3 * self.r + n)
        self._payload[self._x_at + nx:] = (*self.u_slots, *self.u_offset, *self.u_scale,
                                           *self.y_scale)
        self._set_skip()

    def _set_skip(self) -> None:
        """The skip units' weights in the payload and each network's block (with its ratio)."""
        n, nx, hidden, h = self.n, self.nx, self.params.hidden, self.weights_shapes[0][0]
        ratios = [self.out_scale[i] / self.y_scale[i] if self.increment[i] else 1.0
                  for i in range(n)]
        if self.skip:
            w1 = self._payload[:h * nx].reshape(h, nx)
            w2 = self._payload[self._w2_at:self._b2_at].reshape(n, h)
            for i in range(n):
                on = self.increment[i]
                w1[self._learned + i, self.y_slots[i]] = SKIP_GAIN if on else 0.0
                w2[i, self._learned + i] = 1.0 / SKIP_GAIN if on else 0.0
        if self.shared:
            self._blocks = [(0, self._b1_at, self._w2_at, h, self._b2_at,
                             ratios[0] if n == 1 else ratios)]
        else:
            self._blocks = [(i * hidden * nx, self._b1_at + i * hidden,
                             self._w2_at + i * h + i * hidden, h, self._b2_at + i, ratios[i])
                            for i in range(n)]

    def weights_payload(self) -> np.ndarray:
        """W1, b1, W2, b2, x(k) (u(k) entries 0), then (u slots, u offsets, u scales, y scales).

        With ``predict_increment`` the network written is NNI with output row i times
        ``increment_scale_i / y_scale_i`` where output i predicts its increment, plus
        the skip units, so its output is ``(y_hat(k+1) - y_offset) / y_scale`` as
        without it (eq 11 through it is exact). The buffer is reused every sample.
        """
        return self.core.write_payload()

    # ------------------------------------------------------------ choices
    def _decide_increment(self) -> None:
        """Choose predict_increment from the probe, output by output: whether it integrates.

        A least-squares ARX fit ``y(k+1) = A1 y(k) + A2 y(k-1) + B1 u(k-d) + B2 u(k-d-1)
        + c`` over the probe (the warm-up's excitation) gives ``a1 + a2`` of each output,
        1 for an integrator and the pole for a first-order plant. At INCREMENT_POLE or
        above (an integrating, unstable or finely sampled slow plant) the u-dependent part
        of y(k+1) is a small fraction of y, so NNI predicts the increment y(k+1) - y(k)
        (on the scale of the largest increment seen, times d+1 under dead time), and
        NNI is restarted.
        """
        self.detect = False
        d, samples = self.delay, len(self._probe)
        ratios, _ = self._probe.fit(d)
        y = np.asarray(self._probe.y, dtype=float)
        dy = np.abs(np.diff(y, axis=0))
        on = []
        for i in range(self.n):
            step = float(np.max(dy[:, i])) * (d + 1) if len(dy) else 0.0
            ratio = ratios[i]
            chosen = ratio >= INCREMENT_POLE and step > 0.0 and math.isfinite(ratio)
            on.append(chosen)
            if chosen:
                self.out_scale[i] = step
            key = "predict_increment" if self.n == 1 else f"predict_increment.{i}"
            self.choices[key] = (
                f"on, increment_scale {step:.3g}: ARX a1 + a2 = {ratio:.4g} >= "
                f"{INCREMENT_POLE:g} over the first {samples} samples (the plant integrates)"
                if chosen else f"off: ARX a1 + a2 = {ratio:.4g} < {INCREMENT_POLE:g} over "
                f"the first {samples} samples")
        if any(on):
            self.increment = on
            self._new_nets()
            self._set_skip()
            self._new_core()

    # ------------------------------------------------------------ prediction
    def predict(self, x: np.ndarray) -> list[float]:
        """y_hat (n floats) for a normalised regressor ``x`` (de-normalised)."""
        return self.core.predict(x)

    def _learn(self, err: list[float]) -> None:
        """One eq 8 step of every network on its normalised errors, at the last forward pass."""
        self.core.learn(err)

    # ------------------------------------------------------------ divergence guard
    def _fail(self, reason: str) -> None:
        # The last healthy weights keep the Jacobian finite and meaningful; learning stops.
        for net, healthy in zip(self.nets, self._healthy, strict=True):
            net.params[:] = healthy
            net.velocity[:] = 0.0
        self.learning = False
        self.failure = self.failure or reason

    # ------------------------------------------------------------ one sample
    def retune(self, changes: Mapping[str, Any]) -> None:
        """New values of the dynamic parameters (``Param.dynamic``), from the next step on.

        ``learning_rate`` and ``momentum``: eq 8's rate and momentum, for every network
        (``IdentifierCore.retune``, the compiled core's too; a core built later takes them
        from here).
        """
        p = self.params = self.params.retuned(changes)
        self.learning_rate, self.momentum = p.learning_rate, p.momentum
        self.core.retune(p.learning_rate, p.momentum)

    def resync(self) -> None:
        """Samples were skipped: the next ``observe`` neither scores nor learns.

        Its prediction was made for a sample long gone; the regressor is rebuilt
        from that sample alone (y taps at y(k), u taps at the command the plant held),
        and under dead time no regressor from before the gap is scored.
        """
        self._fresh = True
        self._ring_count = 0

    def observe(self, y: Sequence[float], u_applied: Sequence[float]) -> list[float] | None:
        """Take y(k) (n) and u(k-1) (r); learn; return the prediction of y(k) made at k-1-d.

        Returns None at k = 0 (and after a resync), when no prediction exists yet (NaN
        while fewer than d+1 regressors were completed).
        """
        n, ny = self.n, self.ny
        if self.detect and self._probe.add(y, u_applied):
            self._decide_increment()
        x, core = self.x, self.core
        y_hat = None
        if self.k == 0 or self._fresh:
            # the past is taken to have rested at y(k) (and the command the plant held)
            for i in range(n):
                x[i * ny:(i + 1) * ny] = (y[i] - self.y_offset[i]) / self.y_scale[i]
            if self._fresh:
                self._fresh = False
                for j in range(self.r):
                    slot = self.u_slots[j]
                    x[slot + 1:slot + self.nu] = ((u_applied[j] - self.u_offset[j])
                                                  / self.u_scale[j])
            for slot in self.u_slots:
                x[slot] = 0.0
        else:
            core.complete(u_applied)         # completes x(k-1)
            scored = x
            if self.delay:
                ring = self._ring
                ring[self._ring_count % len(ring)] = x
                self._ring_count += 1
                scored = (ring[self._ring_count % len(ring)]
                          if self._ring_count > self.delay else None)
            check = self.weight_limit > 0.0 and self.k % NORM_CHECK_EVERY == 0
            y_hat, verdict, norm2 = core.score(
                y, scored, self.learning,
                self.weight_limit * self.weight_limit if check else -1.0,
                self.k % SNAPSHOT_EVERY == 0)
            if verdict == NON_FINITE:
                self._fail(f"identifier prediction became non-finite at sample {self.k}")
            elif verdict == RAN_AWAY:
                self._fail(f"identifier weights ran away at sample {self.k} "
                           f"(|w|^2 = {norm2:.3g})")
            core.advance(y)
        self.k += 1
        return y_hat
