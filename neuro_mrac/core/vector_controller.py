"""NNC for a plant of n outputs and r inputs: one network with r outputs (eq 3, 7, 11).

``u(k) = NNC(x_c(k))``, ``x_c(k) = [y_1(k) .., y_n(k) .., u_1(k-1) .., u_r(k-1) ..,
r_1(k) .., r_n(k) ..]`` (the taps of each signal in turn, each normalised by its
own offset and scale, Remark 2), trained on ``F_c = eps(k+1)^T eps(k+1)`` (eq 7)
through the n x r Jacobian J(k) = dy_hat(k+1)/du(k) of the identifier: the
output sensitivity is ``dF_c/du = -2 J^T eps`` (eq 11). With n = r = 1 this is
``core.controller.Controller``'s scheme; the SISO loop keeps that class.

The adaptive rate ``alpha_c = a0 exp(a1 ||e(k)||_inf)``: the worst output's
error sets it, so n outputs with equal errors learn at the rate one output with
that error would (the 2-norm would raise it by sqrt(n)), and it is the same
worst-output rule the metrics use; for n = 1 it is ``|e|``.

Every robustness option, in its vector form:

- Remark 1: the warm-up excitation draws each input independently about its
  own centre (``excitation_range_fraction`` of its own half-range).
- ``rate_normalisation``: ``MLP.normalised_step_matrix`` with the gain
  ``diag(1/y_scale) J diag(u_scale)``; ``step_rule: gauss_newton``: the target
  ``u(k-1) + alpha_c J^+ eps(k)``, J's singular values floored at
  ``jacobian_min`` (for 1 x 1: |J| floored, sign kept), clipped input by input,
  then one unit NLMS step toward it.
- Jacobian sanity: running means of J and |J| entry by entry; switch-in needs
  ``|mean J|_F >= jacobian_consistency |mean |J||_F``; the floor and the sign are
  per entry (``jacobian_floor``, ``jacobian_floor_window``).
- ``anti_windup``: an input clipped at a limit, whose part of ``J^T eps`` would
  push it further past, gets no step (its component of the step is zeroed).
- ``limit_reexcite``: any input held at a limit that long restarts the warm-up.
- ``feedback_detection``: the vector ARX(2, 2) fit's companion spectral radius
  (``vector_identifier.arx_fit``) decides the weak initial feedback paths.
- ``stability_check``: with ``V = e^T e`` and the dead zone on ``|e / y_scale|``.
- ``updates_per_sample``, ``pipelined``, ``weight_limit``: as for one output.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.augmented import eq15_margin
from neuro_mrac.core.controller import FEEDBACK_INIT_SCALE, UNSTABLE_RADIUS, feedback_choice
from neuro_mrac.core.identifier import NORM_CHECK_EVERY, PROBE_SAMPLES
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.params import ControllerParams
from neuro_mrac.core.schema import (
    TIMEOUT_MIN_SAMPLES,
    WARMUP_MIN_SAMPLES,
    WINDOW_MIN_SAMPLES,
    samples_of_seconds,
)
from neuro_mrac.core.sensitivity import controller_error_gradient
from neuro_mrac.core.sizes import entries
from neuro_mrac.core.vector_identifier import (
    arx_fit,
    vector_actuator_normalisation,
    vector_output_normalisation,
    vector_uses_actuator_range,
)

__all__ = ["VectorController", "floored_pinv"]


def floored_pinv(J: np.ndarray, floor: float) -> np.ndarray | None:
    """``J^+`` with J's singular values floored at ``floor`` (None when J is all zero).

    Singular values that are 0 with a floor of 0 are left out (the pseudo-inverse).
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    s = np.maximum(s, floor)
    keep = s > 0.0
    if not keep.any():
        return None
    return (Vt[keep].T / s[keep]) @ U[:, keep].T


class VectorController:
    """The online neuro-controller of a plant of n outputs and r inputs."""

    @classmethod
    def from_params(cls, params: Mapping[str, Any], seed: int, n: int,
                    r: int) -> VectorController:
        """The controller of a resolved ``controller`` section for n outputs, r inputs."""
        return cls(ControllerParams.of(params), seed, n, r)

    def __init__(self, params: ControllerParams, seed: int, n: int, r: int) -> None:
        p = self.params = params
        self.n, self.r = n, r
        self.y_offset, self.y_scale = vector_output_normalisation(p, n)
        self.u_min, self.u_max = entries(p.u_min, r), entries(p.u_max, r)
        self.u_offset, self.u_scale = vector_actuator_normalisation(p, r)
        ranged = entries(p.y_max, n) > entries(p.y_min, n)
        self.r_offset = np.where(ranged, self.y_offset, entries(p.r_offset, n))
        self.r_scale = np.where(ranged, self.y_scale, entries(p.r_scale, n))
        self.safe_command = entries(p.safe_command, r)
        ts = p.sample_time
        self.warmup_samples = samples_of_seconds(p.warmup, ts, WARMUP_MIN_SAMPLES)
        self.warmup_max_samples = max(self.warmup_samples, samples_of_seconds(
            p.warmup_max, ts, TIMEOUT_MIN_SAMPLES))
        self.j_forget = 1.0 / max(1, samples_of_seconds(p.jacobian_window, ts,
                                                        WINDOW_MIN_SAMPLES))
        window = p.jacobian_floor_window
        self.j_slow_forget = min(1.0, ts / window) if window > 0.0 else 0.0
        self.stuck_samples = samples_of_seconds(p.limit_reexcite, ts, WARMUP_MIN_SAMPLES)
        self.gauss_newton = p.step_rule == "gauss_newton"
        self.Y = np.zeros((n, p.y_taps))
        self.U = np.zeros((r, p.u_taps))
        self.R = np.zeros((n, p.r_taps))
        self.net = MLP(n * p.y_taps + r * p.u_taps + n * p.r_taps, p.hidden, r,
                       seeds.generator(seed, seeds.CONTROLLER_WEIGHTS), p.init_scale,
                       compiled=False)
        self._x_prev = self.x
        self.net.W2 *= p.init_output_scale
        amplitude = entries(p.excitation_amplitude, r)
        if p.excitation_range_fraction > 0.0:
            amplitude = p.excitation_range_fraction * 0.5 * (self.u_max - self.u_min)
        center = entries(p.excitation_center, r)
        # About the middle of an input's range where Remark 2 takes u from it (as for one).
        self.excitation_center = np.where((center == 0.0) & vector_uses_actuator_range(p, r),
                                          self.u_offset, center)
        self.excitation_amplitude = amplitude
        self._rng = seeds.generator(seed, seeds.EXCITATION)
        self._excite = self.excitation_center.copy()
        self.detect_feedback = p.feedback_detection
        self._probe_y: list[np.ndarray] = []
        self._probe_u: list[np.ndarray] = []
        self.choices: dict[str, str] = {}
        self.k, self._warmup_start = 0, 0
        self.u_prev = np.zeros(r)
        self._u_cause = np.zeros(r)
        self._clipped = np.zeros(r)
        self._at_limit = np.zeros(r, dtype=int)
        self.learning_rate = self.lyapunov_dv = self._v_prev = self.eq15_margin = 0.0
        self.stability_factor, self.stability_failures = 1.0, 0
        self._e_prev: np.ndarray | None = None
        self.j_mean = np.zeros((n, r))
        self.j_abs_mean = np.zeros((n, r))
        self.j_slow = np.zeros((n, r))
        self.j_abs_slow = np.zeros((n, r))
        self._j_count = 0
        self.j_sign, self.j_floor = np.ones((n, r)), np.zeros((n, r))
        self.switch_k: int | None = None
        self.safe = False
        self.failure: str | None = None

    @property
    def status(self) -> tuple[float, float, float, float, float]:
        """The ``controller/status`` payload: scalars, V = e^T e (eq 13)."""
        return (self.learning_rate, self.lyapunov_dv, 1.0 if self.safe else 0.0,
                self.eq15_margin, 0.0 if self.switch_k is None else 1.0)

    @property
    def x(self) -> np.ndarray:
        """The normalised regressor x_c(k)."""
        return np.concatenate([self.Y.ravel(), self.U.ravel(), self.R.ravel()])

    def _regressor(self, y: np.ndarray, r: np.ndarray) -> None:
        yn = (y - self.y_offset) / self.y_scale
        un = (self.u_prev - self.u_offset) / self.u_scale
        rn = (r - self.r_offset) / self.r_scale
        for taps, new in ((self.Y, yn), (self.U, un), (self.R, rn)):
            if not taps.shape[1]:
                continue
            if self.k == 0:
                taps[:] = new[:, None]
            else:
                taps[:, 1:] = taps[:, :-1]
                taps[:, 0] = new

    def _excitation(self, k: int) -> np.ndarray:
        """Remark 1 per input: uniform or PRBS about each input's centre, held."""
        p = self.params
        if (k - self._warmup_start) % p.excitation_hold == 0:
            if p.excitation == "prbs":
                draw = np.where(self._rng.random(self.r) < 0.5, 1.0, -1.0)
            else:
                draw = self._rng.uniform(-1.0, 1.0, self.r)
            self._excite = self.excitation_center + self.excitation_amplitude * draw
        return self._excite

    def _track_jacobian(self, J: np.ndarray) -> None:
        f = self.j_forget
        self.j_mean += f * (J - self.j_mean)
        self.j_abs_mean += f * (np.abs(J) - self.j_abs_mean)
        if self.j_slow_forget > 0.0 and (self._j_count or np.any(J != 0.0)):
            self._j_count += 1
            fs = max(self.j_slow_forget, 1.0 / self._j_count)
            self.j_slow += fs * (J - self.j_slow)
            self.j_abs_slow += fs * (np.abs(J) - self.j_abs_slow)

    def _jacobian_consistent(self) -> bool:
        abs_norm = float(np.linalg.norm(self.j_abs_mean))
        return abs_norm > 0.0 and (float(np.linalg.norm(self.j_mean))
                                   >= self.params.jacobian_consistency * abs_norm)

    def _maybe_switch_in(self, k: int) -> None:
        since = k - self._warmup_start
        if since < self.warmup_samples or (since < self.warmup_max_samples
                                           and not self._jacobian_consistent()):
            return
        self.switch_k = k
        self.j_sign = np.where(self.j_mean < 0.0, -1.0, 1.0)
        self.j_floor = self.params.jacobian_floor * np.abs(self.j_mean)

    def _sane_jacobian(self, J: np.ndarray) -> np.ndarray:
        """J entry by entry with its learned sign and at least the floor's magnitude."""
        fraction = self.params.jacobian_floor
        if self.j_slow_forget > 0.0 and np.any(self.j_abs_slow > 0.0):
            self.j_sign = np.where(self.j_slow < 0.0, -1.0, 1.0)
            return self.j_sign * np.maximum(self.j_sign * J, fraction * self.j_abs_slow)
        if fraction <= 0.0:
            return J
        self.j_sign = np.where(self.j_mean < 0.0, -1.0,
                               np.where(self.j_mean > 0.0, 1.0, self.j_sign))
        return self.j_sign * np.maximum(self.j_sign * J, self.j_floor)

    def _decide_feedback(self) -> None:
        """Weak initial feedback paths when the warm-up's vector ARX fit is unstable."""
        self.detect_feedback = False
        _, radius = arx_fit(np.asarray(self._probe_y), np.asarray(self._probe_u))
        if radius >= UNSTABLE_RADIUS:
            p = self.params
            self.net.W1[:, :self.n * p.y_taps + self.r * p.u_taps] *= FEEDBACK_INIT_SCALE
        self.choices["feedback_init"] = feedback_choice(radius, len(self._probe_y))

    def learn(self, e: np.ndarray, eps: np.ndarray, J: np.ndarray) -> None:
        """One step of NNC at x_c(k-1) for eps(k) and J(k-1) (eq 7, 8, 11)."""
        p = self.params
        push = self._clipped * (J.T @ eps) > 0.0 if p.anti_windup else np.zeros(self.r, bool)
        if push.all():
            self.learning_rate = 0.0
            return
        free = (~push).astype(float)
        rate = p.rate_a0 * math.exp(min(p.rate_a1 * float(np.max(np.abs(e))), 50.0))
        if self.gauss_newton or p.rate_normalisation:
            rate = min(rate, p.rate_max)
        self.learning_rate = rate * self.stability_factor
        if self.gauss_newton:
            inv = floored_pinv(J, p.jacobian_min)
            if inv is None:
                return
            target = np.clip(self._u_cause + self.learning_rate * (inv @ eps),
                             self.u_min, self.u_max)
            err = ((target - self.u_offset) / self.u_scale - self.net.out) * free
            self.net.normalised_step_matrix(err, np.eye(self.r), 1.0, p.rate_delta,
                                            p.momentum)
            return
        gain = (J / self.y_scale[:, None]) * (self.u_scale * free)[None, :]
        if p.rate_normalisation:
            self.net.normalised_step_matrix(eps / self.y_scale, gain, self.learning_rate,
                                            p.rate_delta, p.momentum)
            return
        dF_du = controller_error_gradient(eps / self.y_scale, J) * free
        self.net.train_step(dF_du * self.u_scale, self.learning_rate, p.momentum)

    def _check_stability(self, e: np.ndarray) -> None:
        p = self.params
        if self.lyapunov_dv > 0.0 and float(np.sum((e / self.y_scale) ** 2)) > (
                p.stability_dead_zone ** 2):
            self.stability_failures += 1
            self.stability_factor = max(p.stability_min_factor,
                                        self.stability_factor * p.stability_shrink)
        else:
            self.stability_factor += p.stability_recover * (1.0 - self.stability_factor)

    def _fail(self, reason: str) -> None:
        self.safe = True
        self.failure = self.failure or reason

    def _weights_ran_away(self) -> bool:
        limit = self.params.weight_limit
        if limit <= 0.0 or self.k % NORM_CHECK_EVERY:
            return False
        norm2 = float(np.dot(self.net.params, self.net.params))
        return not norm2 <= limit * limit

    def step(self, k: int, y: np.ndarray, r: np.ndarray, yd: np.ndarray,
             ym: np.ndarray | None, jacobian: np.ndarray | None,
             ym_terms: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Learn from sample k's error eps(k) = ym(k) - y(k), then return u(k) (r,)."""
        if k != self.k:
            raise ValueError(f"controller sample {k} given, expected {self.k}")
        p = self.params
        e = yd - y
        v = float(e @ e)
        self.lyapunov_dv, self._v_prev = v - self._v_prev, v
        self.eq15_margin = 0.0
        if ym is not None and ym_terms is not None and self._e_prev is not None:
            self.eq15_margin = eq15_margin(ym - y, self._e_prev, *ym_terms)
        self._e_prev = e
        if not self.safe and not (math.isfinite(v) and np.all(np.isfinite(r))):
            self._fail(f"non-finite input at sample {k}")
        if jacobian is not None and not self.safe:
            if not np.all(np.isfinite(jacobian)):
                self._fail(f"non-finite Jacobian at sample {k}")
            else:
                self._track_jacobian(jacobian)
        if self.detect_feedback and self.switch_k is None and np.all(np.isfinite(y)):
            self._probe_y.append(np.array(y, dtype=float))
            self._probe_u.append(self.u_prev.copy())
            if len(self._probe_y) >= PROBE_SAMPLES:
                self._decide_feedback()
        if self.switch_k is None:
            self._maybe_switch_in(k)
        switched = self.switch_k is not None
        self._u_cause = self.u_prev.copy()
        if (not self.safe and ym is not None and jacobian is not None and switched
                and k > self.switch_k):
            if p.stability_check:
                self._check_stability(e)
            eps = ym - y
            if np.all(np.isfinite(eps)):
                J = self._sane_jacobian(jacobian)
                for i in range(p.updates_per_sample):
                    if i:
                        self.net.forward(self._x_prev)
                    self.learn(e, eps, J)
        self._regressor(y, r)
        self._x_prev = self.x
        out = self.u_offset + self.u_scale * self.net.forward(self._x_prev)
        if self.safe:
            u = self.safe_command.copy()
        elif not switched:
            u = self._excitation(k).copy()
        elif not np.all(np.isfinite(out)) or self._weights_ran_away():
            self._fail(f"controller weights diverged at sample {k}")
            u = self.safe_command.copy()
        else:
            u = out.copy()
        if p.anti_windup and not self.safe and switched:
            self._clipped = np.where(out > self.u_max, 1.0, np.where(out < self.u_min, -1.0,
                                                                      0.0))
        u = np.clip(u, self.u_min, self.u_max)
        if self.stuck_samples and switched and not self.safe:
            held = (u == self.u_min) | (u == self.u_max)
            self._at_limit = np.where(held, self._at_limit + 1, 0)
            if np.any(self._at_limit >= self.stuck_samples):
                self._reexcite(k, u)
        self.u_prev = u
        self.k += 1
        return u

    def _reexcite(self, k: int, u: np.ndarray) -> None:
        """Back to the warm-up from sample k+1: an input sat at a limit too long."""
        self.switch_k = None
        self._warmup_start = k + 1
        self._at_limit[:] = 0
        self._clipped[:] = 0.0
        count = len([c for c in self.choices if c.startswith("reexcite")])
        self.choices[f"reexcite{count + 1}"] = (
            f"at sample {k}: u held at {np.round(u, 6).tolist()} with an input at a limit for "
            f"{self.stuck_samples} samples; warm-up restarted")
