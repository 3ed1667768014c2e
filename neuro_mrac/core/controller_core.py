"""The controller's per-sample numbers: errors, the learning step (eq 7, 8, 11), the command.

``Controller.step`` decides what a sample does (warm-up or NNC, learn or not, the safe
output); its arithmetic runs here, in four calls per sample, over lists of floats (one
per output or input, J row-major):

- ``sense``: e(k) = yd(k) - y(k), V = e^T e and its change (eq 13), eq 15's margin,
  whether the inputs and J(k-1) are finite, and J's running means (``core.jacobian``);
- ``learn``: one learning step of NNC at x_c(k-1) for eps(k) and the sane J(k-1):
  the eq 11 gradient with eq 8's momentum step, its NLMS-scaled form, or the
  Gauss-Newton target (the one place every step rule is written);
- ``act``: x_c(k) (Remark 2) and NNC's output, de-normalised;
- ``finish``: the clip state of NNC's output (anti-windup) and the saturated command.

This class is the reference; the compiled kernel's ``ControllerCore`` computes the same
numbers (value for value: every sum from its first term, the operations in this order),
and the controller runs it where it was built.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from neuro_mrac.core import kernel
from neuro_mrac.core.actuator import saturate
from neuro_mrac.core.augmented import eq15_margin
from neuro_mrac.core.jacobian import JacobianSanity
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.params import ControllerParams
from neuro_mrac.core.pseudo_inverse import floored_solve
from neuro_mrac.core.sensitivity import controller_error_gradient

__all__ = ["ControllerCore", "Scales", "finite"]

Floats = Sequence[float]
# Remark 2's (offsets, scales) of y, u and r, and the actuator's (u_min, u_max).
Scales = tuple[tuple[float, ...], ...]


def _finite(values: Floats) -> bool:
    """Every value finite."""
    return all(math.isfinite(v) for v in values)


finite = kernel.compiled.all_finite if kernel.compiled is not None else _finite


class ControllerCore(JacobianSanity):
    """NNC's per-sample arithmetic for n outputs and r inputs (the compiled core's reference).

    ``scales`` = (y_offset, y_scale, u_offset, u_scale, r_offset, r_scale, u_min, u_max);
    ``x`` is the buffer x_c(k) is built in (NNC's own input, unless dead time replays an
    older one through it).
    """

    def __init__(self, params: ControllerParams, n: int, r: int, net: MLP, x: np.ndarray,
                 scales: Scales) -> None:
        super().__init__(params, n, r)
        p = params
        self.n, self.r, self.net, self.x = n, r, net, x
        self.ny, self.nu, self.nr = p.y_taps, p.u_taps, p.r_taps
        (self.y_offset, self.y_scale, self.u_offset, self.u_scale, self.r_offset,
         self.r_scale, self.u_min, self.u_max) = scales
        self._u_at, self._r_at = n * self.ny, n * self.ny + r * self.nu   # blocks of x_c
        self.rate_a0, self.rate_a1, self.rate_max = p.rate_a0, p.rate_a1, p.rate_max
        self.momentum, self.rate_delta = p.momentum, p.rate_delta
        self.normalised = p.rate_normalisation
        self.gauss_newton = p.step_rule == "gauss_newton"
        self.j_min = p.jacobian_min
        self.anti_windup = p.anti_windup
        self.updates = p.updates_per_sample
        self.dead_zone2 = p.stability_dead_zone ** 2
        self.shrink, self.recover = p.stability_shrink, p.stability_recover
        self.min_factor = p.stability_min_factor
        self.e_prev: list[float] | None = None      # e(k-1), for eq 15
        self.v_prev = 0.0
        self.clipped = [0.0] * r   # +1 / -1: NNC's output at k-1 above u_max / below u_min
        self.learning_rate = 0.0
        self.lyapunov_dv = 0.0
        self.eq15_margin = 0.0
        self.stability_factor = 1.0
        self.stability_failures = 0

    def retune(self, rate_a0: float, rate_a1: float, rate_max: float, momentum: float) -> None:
        """Eq 8's rate and momentum from the next learning step on (``ros2 param set``).

        alpha_c = rate_a0 exp(rate_a1 |e|), capped at rate_max where the step rule caps it.
        """
        self.rate_a0, self.rate_a1, self.rate_max = rate_a0, rate_a1, rate_max
        self.momentum = momentum

    # ------------------------------------------------------------ sense
    def sense(self, y: Floats, r: Floats, yd: Floats, ym: Floats | None, J: Floats | None,
              terms: tuple[Floats, Floats] | None, fresh: bool, track: bool
              ) -> tuple[list[float], bool, bool]:
        """e(k), and whether r and V (inputs) and J(k-1) are finite; J tracked if ``track``.

        Sets V's change (eq 13; none across a gap: ``fresh``) and eq 15's margin from
        ym(k)'s terms (0 before ym(k) exists). J is folded into the running means when
        ``track`` (not in the safe output) and the inputs and J are finite.
        """
        n = self.n
        e = [yd[i] - y[i] for i in range(n)]
        v = e[0] * e[0]
        for i in range(1, n):
            v += e[i] * e[i]
        if fresh:
            self.v_prev = v    # Delta V of eq 13 spans no gap
        self.lyapunov_dv, self.v_prev = v - self.v_prev, v
        self.eq15_margin = 0.0
        if ym is not None and terms is not None and self.e_prev is not None:
            self.eq15_margin = eq15_margin([ym[i] - y[i] for i in range(n)], self.e_prev,
                                           *terms)
        self.e_prev = e
        inputs_ok = math.isfinite(v) and finite(r)
        j_ok = J is None or finite(J)
        if track and inputs_ok and J is not None and j_ok:
            self.track(J)
        return e, inputs_ok, j_ok

    # ------------------------------------------------------------ learn (eq 7, 8, 11)
    def learn(self, y: Floats, ym: Floats, e: Floats, J: Floats, u_cause: Floats,
              x_learn: np.ndarray, stability: bool) -> None:
        """NNC's learning steps of one sample at x_c(k-1) (the last forward pass).

        eps(k) = ym(k) - y(k) with the sane J(k-1); ``updates_per_sample`` steps, each
        after a forward pass at ``x_learn`` at the weights the previous one left;
        ``u_cause`` = u(k-1), the command the plant held (clipped). Nothing when eps is
        not finite. ``stability``: the rate heuristic first (``stability_check``).
        """
        if stability:
            size2 = 0.0
            for i in range(self.n):
                q = e[i] / self.y_scale[i]
                size2 += q * q
            if self.lyapunov_dv > 0.0 and size2 > self.dead_zone2:
                self.stability_failures += 1
                self.stability_factor = max(self.min_factor,
                                            self.stability_factor * self.shrink)
            else:
                self.stability_factor += self.recover * (1.0 - self.stability_factor)
        eps = [ym[i] - y[i] for i in range(self.n)]
        if not finite(eps):
            return
        J = self.sane(J)
        for i in range(self.updates):
            if i:
                self.net.forward(x_learn)    # x_c(k-1) at the weights just updated
            self.step(e, eps, J, u_cause)

    def step(self, e: Floats, eps: Floats, J: Floats, u_cause: Floats) -> None:
        """One learning step of NNC at x_c(k-1) for eps(k) and J(k-1) (eq 7, 8, 11).

        The step rule is one of three: the eq 11 gradient ``-2 J^T eps`` with eq 8's
        momentum step (``step_rule: gradient``, ``rate_normalisation: false``, as printed),
        its NLMS-scaled form, or the Gauss-Newton target (``gauss_newton``, the default).
        """
        n, r = self.n, self.r
        push = [False] * r
        if self.anti_windup:
            for j in range(r):
                c = self.clipped[j]
                if c:
                    jt_eps = J[j] * eps[0]
                    for i in range(1, n):
                        jt_eps += J[i * r + j] * eps[i]
                    # u(k-1) was saturated and the step would push NNC further past the
                    # limit: the plant never saw that command, the eq 11 gradient is void.
                    push[j] = c * jt_eps > 0.0
            if all(push):
                self.learning_rate = 0.0
                return
        worst = abs(e[0])
        for i in range(1, n):
            worst = max(worst, abs(e[i]))
        rate = self.rate_a0 * math.exp(min(self.rate_a1 * worst, 50.0))
        if self.gauss_newton or self.normalised:
            rate = min(rate, self.rate_max)
        self.learning_rate = rate * self.stability_factor
        if self.gauss_newton:
            self._gauss_newton(eps, J, push, u_cause)
            return
        eps_n = [eps[i] / self.y_scale[i] for i in range(n)]
        if self.normalised:
            gain = [0.0 if push[j] else J[i * r + j] * self.u_scale[j] / self.y_scale[i]
                    for i in range(n) for j in range(r)]
            self.net.nlms(eps_n, gain, self.learning_rate, self.rate_delta, self.momentum)
            return
        dF_du = controller_error_gradient(eps_n, J, r)
        self.net.train_step([0.0 if push[j] else dF_du[j] * self.u_scale[j] for j in range(r)],
                            self.learning_rate, self.momentum)

    def _gauss_newton(self, eps: Floats, J: Floats, push: list[bool], u_cause: Floats) -> None:
        """Move NNC's output at x_c(k-1) toward u(k-1) + alpha_c J^+ eps(k), clipped."""
        lr = self.learning_rate
        du = floored_solve(J, [lr * v for v in eps], self.n, self.r, self.j_min)
        if du is None:
            return
        out = self.net.out                  # NNC(x_c(k-1)): the last forward pass
        err = []
        for j in range(self.r):
            # u(k-1) is the command the plant saw (clipped); NNC's raw output may lie past it.
            target = saturate(u_cause[j] + du[j], self.u_min[j], self.u_max[j])
            err.append(0.0 if push[j] else
                       (target - self.u_offset[j]) / self.u_scale[j] - float(out[j]))
        # Unit NLMS step on F = |err|^2: the output moves by ~err |g|^2 / (delta + |g|^2).
        self.net.nlms(err, None, 1.0, self.rate_delta, self.momentum)

    # ------------------------------------------------------------ act, finish
    def act(self, y: Floats, r: Floats, u_prev: Floats, fresh: bool) -> list[float]:
        """x_c(k) (Remark 2) and NNC's output there, de-normalised (r floats).

        ``fresh`` (k = 0, or the sample after a gap): every tap starts at its signal's
        value now; else one shift of every tap line and the heads overwritten.
        """
        x, n, ny, nu, nr = self.x, self.n, self.ny, self.nu, self.nr
        u_at, r_at = self._u_at, self._r_at
        if fresh:
            for i in range(n):
                x[i * ny:(i + 1) * ny] = (y[i] - self.y_offset[i]) / self.y_scale[i]
                x[r_at + i * nr:r_at + (i + 1) * nr] = (r[i] - self.r_offset[i]) / self.r_scale[i]
            for j in range(self.r):
                x[u_at + j * nu:u_at + (j + 1) * nu] = ((u_prev[j] - self.u_offset[j])
                                                        / self.u_scale[j])
        else:
            # One shift of every tap line; the head of each is then overwritten (each line's
            # oldest tap moved into the next line's head).
            x[1:] = x[:-1]
            for i in range(n):
                x[i * ny] = (y[i] - self.y_offset[i]) / self.y_scale[i]
            if nu:
                for j in range(self.r):
                    x[u_at + j * nu] = (u_prev[j] - self.u_offset[j]) / self.u_scale[j]
            if nr:
                for i in range(n):
                    x[r_at + i * nr] = (r[i] - self.r_offset[i]) / self.r_scale[i]
        out = self.net.forward(x).tolist()
        return [self.u_offset[j] + self.u_scale[j] * out[j] for j in range(self.r)]

    def finish(self, u: Floats, out: Floats, clip: bool) -> list[float]:
        """u(k) saturated to [u_min, u_max]; with ``clip``, NNC's output's clip state first."""
        if clip:
            self.clipped = [1.0 if o > hi else (-1.0 if o < lo else 0.0)
                            for o, lo, hi in zip(out, self.u_min, self.u_max, strict=True)]
        return [saturate(u[j], self.u_min[j], self.u_max[j]) for j in range(self.r)]
