"""NNC: the neural controller learned online through the identifier (section 2.4-2.6).

``u(k) = NNC(x_c(k))``, ``x_c(k) = [y(k) .., u(k-1) .., r(k) ..]`` normalised
(Remark 2), de-normalised as ``u = u_offset + u_scale out`` and saturated to the
actuator limits. Trained on ``F_c = eps(k+1)^2`` (eq 7) with the gradient
through the identifier's Jacobian (eq 11), at the adaptive rate
``alpha_c = a0 exp(a1 |e(k)|)``. For the first ``warmup`` seconds it outputs
seeded random excitation instead and does not learn (Remark 1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.sensitivity import controller_error_gradient


class Excitation:
    """Warm-up excitation (Remark 1): uniform random or PRBS, held for ``hold`` samples."""

    def __init__(self, kind: str, center: float, amplitude: float, hold: int,
                 rng: np.random.Generator) -> None:
        self.kind, self.center, self.amplitude, self.hold = kind, center, amplitude, hold
        self.rng = rng
        self.value = center

    def __call__(self, k: int) -> float:
        """The excitation of sample k (k counted from the start of warm-up)."""
        if k % self.hold == 0:
            if self.kind == "prbs":
                self.value = self.center + self.amplitude * (1.0 if self.rng.random() < 0.5
                                                             else -1.0)
            else:
                self.value = self.center + self.amplitude * float(self.rng.uniform(-1.0, 1.0))
        return self.value


class Controller:
    """The online neuro-controller of one SISO loop.

    Per sample, ``step(k, y(k), r(k), yd(k), ym(k), J(k-1))`` first learns from
    ``eps(k) = ym(k) - y(k)`` (gradient through ``J(k-1) = dy_hat(k)/du(k-1)``,
    back-propagated at x_c(k-1)), then returns the saturated command u(k).
    """

    def __init__(self, params: dict[str, Any], seed: int) -> None:
        self.ny, self.nu, self.nr = (int(params[k]) for k in ("y_taps", "u_taps", "r_taps"))
        self.y_offset, self.y_scale = float(params["y_offset"]), float(params["y_scale"])
        self.u_offset, self.u_scale = float(params["u_offset"]), float(params["u_scale"])
        self.r_offset, self.r_scale = float(params["r_offset"]), float(params["r_scale"])
        self.u_min, self.u_max = float(params["u_min"]), float(params["u_max"])
        self.safe_command = float(params["safe_command"])
        self.rate_a0, self.rate_a1 = float(params["rate_a0"]), float(params["rate_a1"])
        self.momentum = float(params["momentum"])
        self.warmup_samples = int(round(float(params["warmup"]) / float(params["sample_time"])))
        self.net = MLP(self.ny + self.nu + self.nr, int(params["hidden"]), 1,
                       seeds.generator(seed, seeds.CONTROLLER_WEIGHTS),
                       float(params["init_scale"]))
        self.excitation = Excitation(params["excitation"], float(params["excitation_center"]),
                                     float(params["excitation_amplitude"]),
                                     int(params["excitation_hold"]),
                                     seeds.generator(seed, seeds.EXCITATION))
        self.x = self.net.x      # regressor x_c(k), built in the network's input buffer
        self.k = 0
        self.u_prev = 0.0
        self.learning_rate = 0.0
        self.lyapunov_dv = 0.0
        self._v_prev = 0.0
        self.safe = False
        self.failure: str | None = None

    @property
    def status(self) -> tuple[float, float, float]:
        """(alpha_c(k), V(k) - V(k-1) of eq 13, 1.0 while in the safe output)."""
        return self.learning_rate, self.lyapunov_dv, 1.0 if self.safe else 0.0

    def _regressor(self, y: float, r: float) -> None:
        x, ny, nu = self.x, self.ny, self.nu
        if self.k == 0:
            x[:ny] = (y - self.y_offset) / self.y_scale
            x[ny + nu:] = (r - self.r_offset) / self.r_scale
            x[ny:ny + nu] = (self.u_prev - self.u_offset) / self.u_scale
            return
        # One shift of all three tap lines; the head of each is then overwritten.
        x[1:] = x[:-1]
        x[0] = (y - self.y_offset) / self.y_scale
        if nu:
            x[ny] = (self.u_prev - self.u_offset) / self.u_scale
        if self.nr:
            x[ny + nu] = (r - self.r_offset) / self.r_scale

    def learn(self, e: float, eps: float, jacobian: float) -> None:
        """One momentum-BP step of NNC at x_c(k-1) for eps(k) and J(k-1) (eq 7, 8, 11)."""
        self.learning_rate = self.rate_a0 * math.exp(min(self.rate_a1 * abs(e), 50.0))
        dF_du = controller_error_gradient(eps / self.y_scale, jacobian)
        self.net.train_step(dF_du * self.u_scale, self.learning_rate, self.momentum)

    def _fail(self, reason: str) -> None:
        self.safe = True
        self.failure = self.failure or reason

    def step(self, k: int, y: float, r: float, yd: float, ym: float | None,
             jacobian: float | None) -> float:
        """Learn from sample k's error, then return u(k) within [u_min, u_max]."""
        if k != self.k:
            raise ValueError(f"controller sample {k} given, expected {self.k}")
        e = yd - y
        v = e * e
        self.lyapunov_dv, self._v_prev = v - self._v_prev, v
        learning = (not self.safe and ym is not None and jacobian is not None
                    and k > self.warmup_samples)
        if learning:
            self.learn(e, ym - y, jacobian)
        self._regressor(y, r)
        out = self.u_offset + self.u_scale * self.net.forward(self.x)[0].item()
        if self.safe:
            u = self.safe_command
        elif k < self.warmup_samples:
            u = self.excitation(k)
        elif not math.isfinite(out):
            # Non-finite weights show here first: any NaN weight reaches the output.
            self._fail("controller output became non-finite")
            u = self.safe_command
        else:
            u = out
        u = min(self.u_max, max(self.u_min, u))
        self.u_prev = u
        self.k += 1
        return u
