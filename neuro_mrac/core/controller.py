"""NNC: the neural controller learned online through the identifier (section 2.4-2.6).

``updates_per_sample`` (Example 1's 0.1 ms controller at 1 ms sampling: 10): y,
r, ym and J are sampled once per plant sample, so between two samples nothing the
controller sees changes; its n updates per sample are n learning steps on eps(k)
with J(k-1) at x_c(k-1) (each after a forward pass at the weights the previous step
left), then one command u(k), the one the plant applies over [k, k+1). Its u taps
hold the commands the plant applied.

``u(k) = NNC(x_c(k))``, ``x_c(k) = [y(k) .., u(k-1) .., r(k) ..]`` normalised
(Remark 2), de-normalised as ``u = u_offset + u_scale out`` and saturated to the
actuator limits. Trained on ``F_c = eps(k+1)^2`` (eq 7) with the gradient
through the identifier's Jacobian (eq 11), at the adaptive rate
``alpha_c = a0 exp(a1 |e(k)|)``. For the first ``warmup`` seconds it outputs
seeded random excitation instead and does not learn (Remark 1).

Robustness options (``core.schema.SCHEMA``; all off in ``config/paper/``), each
using only this block's inputs y(k), r(k), yd(k), ym(k), J(k-1):

- ``excitation_range_fraction``: warm-up amplitude from the actuator range.
- ``u_normalisation``: Remark 2 for u from the actuator range.
- ``rate_normalisation``: NLMS step (``MLP.normalised_step``) with gain
  ``J u_scale / y_scale``: ``rate_a0`` is the fraction of eps removed per step.
- ``init_output_scale``: the output layer starts small (u near u_offset at switch-in).
- Jacobian sanity (section 2.6): the warm-up is extended (up to ``warmup_max``)
  until J(k-1) is non-zero with a consistent sign; after switch-in ``J`` is
  floored at ``jacobian_floor`` of its switch-in magnitude, with its learned sign;
  with ``jacobian_floor_window`` the floor's magnitude and the sign follow running
  means of |J| and J over that window instead (a J that drifts low for a while,
  weakly excited, cannot drag the eq 11 step's eps/J up with it).
- ``stability_check``: a heuristic of this package, not the paper's: the rate
  shrinks when |e| grew (Delta V = e(k)^2 - e(k-1)^2 > 0) outside a dead zone, and
  recovers while it did not. Eq 13-15 prescribe no rate rule; eq 15 itself is
  evaluated every sample (``eq15_margin``, ``core.augmented.eq15_margin``) and
  reported, not acted on.
- ``anti_windup``: no step that would push NNC's output further past a limit
  its last command was clipped at (the plant never saw the unclipped command).
- ``weight_limit``: non-finite or runaway weights, a non-finite Jacobian or
  input switch to ``safe_command`` and set ``failure``.
- ``step_rule: gauss_newton``: the eq 11 gradient ``-2 eps J`` is replaced by the
  Jacobian-normalised (Gauss-Newton) target ``Delta u = alpha_c eps(k) / J(k-1)``,
  ``|J|`` floored at ``jacobian_min`` with its sign kept, ``u(k-1) + Delta u``
  clipped to the actuator range; one NLMS step then moves NNC's output at
  x_c(k-1) toward it. The step no longer collapses where the plant's gain is
  small (a flat pump map, eq 35), and never asks for a command the actuator
  cannot give (anti-windup by construction).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.actuator import saturate
from neuro_mrac.core.augmented import eq15_margin
from neuro_mrac.core.identifier import (
    NORM_CHECK_EVERY,
    PROBE_SAMPLES,
    actuator_normalisation,
    arx_poles,
    output_normalisation,
    uses_actuator_range,
)
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.params import ControllerParams
from neuro_mrac.core.schema import (
    TIMEOUT_MIN_SAMPLES,
    WARMUP_MIN_SAMPLES,
    WINDOW_MIN_SAMPLES,
    samples_of_seconds,
)
from neuro_mrac.core.sensitivity import controller_error_gradient

__all__ = ["FEEDBACK_INIT_SCALE", "UNSTABLE_RADIUS", "Controller", "Excitation",
           "feedback_choice"]

# feedback_detection: NNC's first-layer weights on its y and u taps are multiplied by this
# when the warm-up shows an unstable plant, and the spectral radius from which it is.
FEEDBACK_INIT_SCALE = 0.1
UNSTABLE_RADIUS = 1.0


def feedback_choice(radius: float, samples: int) -> str:
    """The log line of feedback_detection's choice for the ARX spectral ``radius``."""
    if radius >= UNSTABLE_RADIUS:
        return (f"y and u taps' first-layer weights x {FEEDBACK_INIT_SCALE:g}: ARX spectral "
                f"radius {radius:.4g} >= {UNSTABLE_RADIUS:g} over the first {samples} samples "
                "(the plant is unstable)")
    return (f"as drawn: ARX spectral radius {radius:.4g} < {UNSTABLE_RADIUS:g} over the "
            f"first {samples} samples")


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

    @classmethod
    def from_params(cls, params: Mapping[str, Any], seed: int) -> Controller:
        """The controller of a resolved ``controller`` section (``Config.params``)."""
        return cls(ControllerParams.of(params), seed)

    def __init__(self, params: ControllerParams, seed: int) -> None:
        p = self.params = params
        self.ny, self.nu, self.nr = p.y_taps, p.u_taps, p.r_taps
        self.y_offset, self.y_scale = output_normalisation(p)
        self.u_min, self.u_max = p.u_min, p.u_max
        self.u_offset, self.u_scale = actuator_normalisation(p)
        # r is the reference of y: with a stated output range it is normalised as y is.
        ranged = p.y_max > p.y_min
        self.r_offset, self.r_scale = ((self.y_offset, self.y_scale) if ranged else
                                       (p.r_offset, p.r_scale))
        self.safe_command = p.safe_command
        self.rate_a0, self.rate_a1 = p.rate_a0, p.rate_a1
        self.momentum = p.momentum
        ts = p.sample_time
        self.warmup_samples = samples_of_seconds(p.warmup, ts, WARMUP_MIN_SAMPLES)
        self.warmup_max_samples = max(self.warmup_samples, samples_of_seconds(
            p.warmup_max, ts, TIMEOUT_MIN_SAMPLES))
        self.normalised = p.rate_normalisation
        self.rate_delta = p.rate_delta
        self.rate_max = p.rate_max
        self.weight_limit = p.weight_limit
        self.j_forget = 1.0 / max(1, samples_of_seconds(p.jacobian_window, ts,
                                                        WINDOW_MIN_SAMPLES))
        # Re-excitation: NNC's command held at an actuator limit this many samples in a
        # row (0: never) sends the loop back to the warm-up (Remark 1) to re-identify.
        self.stuck_samples = samples_of_seconds(p.limit_reexcite, ts, WARMUP_MIN_SAMPLES)
        self._at_limit = 0
        self._warmup_start = 0
        self.choices: dict[str, str] = {}
        self.j_consistency = p.jacobian_consistency
        self.j_floor_fraction = p.jacobian_floor
        # jacobian_floor_window > 0: the floor's reference and the sign follow slow running
        # means of |J| and J (from the first non-zero J on), not the switch-in snapshot: the
        # 0.1 s mean at switch-in still holds the zeros the sensitivity gate published, and a
        # J that drifts low for a few seconds (weak excitation while tracking) would
        # otherwise drag the floor and the sign with it.
        window = p.jacobian_floor_window
        self.j_slow_forget = min(1.0, ts / window) if window > 0.0 else 0.0
        self.j_slow = self.j_abs_slow = 0.0
        self._j_count = 0
        self.stability = p.stability_check
        self.dead_zone2 = (p.stability_dead_zone * self.y_scale) ** 2
        self.shrink = p.stability_shrink
        self.recover = p.stability_recover
        self.min_factor = p.stability_min_factor
        self.anti_windup = p.anti_windup
        self.updates = p.updates_per_sample
        self.gauss_newton = p.step_rule == "gauss_newton"
        self.j_min = p.jacobian_min
        self._clipped = 0.0     # +1 / -1: NNC's output at k-1 was above u_max / below u_min
        self.net = MLP(p.inputs, p.hidden, 1,
                       seeds.generator(seed, seeds.CONTROLLER_WEIGHTS), p.init_scale)
        self.net.W2 *= p.init_output_scale
        # Automatic choice of weak initial feedback paths from the first PROBE_SAMPLES
        # samples of the warm-up (y(k) and this block's own u(k-1)).
        self.detect_feedback = p.feedback_detection
        self._probe: list[tuple[float, float]] = []
        amplitude = p.excitation_amplitude
        fraction = p.excitation_range_fraction
        if fraction > 0.0:
            amplitude = fraction * 0.5 * (self.u_max - self.u_min)
        # Remark 1 around the middle of the actuator range when Remark 2 takes u from it
        # (a pump that only fills, u in [0, 10], is excited about 5 V, not clipped at 0).
        center = p.excitation_center
        if center == 0.0 and uses_actuator_range(p):
            center = self.u_offset
        self.excitation = Excitation(p.excitation, center, amplitude, p.excitation_hold,
                                     seeds.generator(seed, seeds.EXCITATION))
        # Dead time d: eps(k) was caused by u(k-1-d), so the step pairs it with J(k-1-d)
        # = dy_hat(k)/du(k-1-d) and back-propagates at x_c(k-1-d), both kept here.
        self.delay = p.input_delay
        self._past: deque[tuple[np.ndarray, float, float]] = deque(maxlen=self.delay + 1)
        self._j_past: deque[float] = deque(maxlen=self.delay + 1)
        self._u_cause = 0.0      # the command eps(k) is paired with: u(k-1-d)
        # x_c(k), built in the network's input buffer (no copy) unless a delayed regressor
        # must be replayed through the network.
        self.x = self.net.x if not self.delay else np.zeros(p.inputs)
        self.k = 0
        self.u_prev = 0.0
        self.learning_rate = 0.0
        self.lyapunov_dv = 0.0
        self._v_prev = 0.0
        self.stability_factor = 1.0
        self.stability_failures = 0
        self.eq15_margin = 0.0
        self._e_prev: float | None = None      # e(k-1), for eq 15
        self.j_mean = self.j_abs_mean = 0.0
        self.switch_k: int | None = None       # the first sample NNC drives the plant
        self.j_sign, self.j_floor = 1.0, 0.0
        self.safe = False
        self.failure: str | None = None
        self._fresh = False       # the next step starts the regressor afresh (a resync)
        self.learn_from = 0       # no learning step before this sample

    def resync(self, k: int, u_applied: float, learn_from: int) -> None:
        """Continue at sample ``k`` after a gap the controller did not see.

        The weights are kept. The regressor x_c(k) is rebuilt from sample k alone
        (taps held at y(k), r(k) and the command the plant held, as at k = 0), and
        no learning step is taken before ``learn_from``: a step at sample k uses
        eps(k) with the gradient back-propagated at x_c(k-1) through J(k-1) (eq 11),
        and across a gap neither belongs to a command this controller computed. The
        first error learned from is eps(k+1) (eps(k+2) with J(k-2), pipelined):
        the error of u(k), the first command computed after the gap, through the
        Jacobian the sensitivity computed for that very command.
        """
        self.k = k
        self.u_prev = u_applied
        self._fresh = True
        self._clipped = 0.0
        self.learn_from = learn_from

    @property
    def status(self) -> tuple[float, float, float, float, float]:
        """The ``controller/status`` payload of the last sample (``topics.CONTROLLER_STATUS``).

        (alpha_c(k), V(k) - V(k-1) of eq 13, 1.0 while in the safe output, eq 15's
        margin for e(k-1) -> e(k), 1.0 once NNC drives the plant).
        """
        return (self.learning_rate, self.lyapunov_dv, 1.0 if self.safe else 0.0,
                self.eq15_margin, 0.0 if self.switch_k is None else 1.0)

    def _regressor(self, y: float, r: float) -> None:
        x, ny, nu = self.x, self.ny, self.nu
        if self.k == 0 or self._fresh:
            self._fresh = False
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

    def _track_jacobian(self, jacobian: float) -> None:
        """Running means of J and |J| (Jacobian sanity, section 2.6)."""
        f = self.j_forget
        self.j_mean += f * (jacobian - self.j_mean)
        self.j_abs_mean += f * (abs(jacobian) - self.j_abs_mean)
        if self.j_slow_forget > 0.0 and (self._j_count or jacobian != 0.0):
            # A plain mean until the window is full, then exponential forgetting.
            self._j_count += 1
            fs = max(self.j_slow_forget, 1.0 / self._j_count)
            self.j_slow += fs * (jacobian - self.j_slow)
            self.j_abs_slow += fs * (abs(jacobian) - self.j_abs_slow)

    def _jacobian_consistent(self) -> bool:
        return (self.j_abs_mean > 0.0
                and abs(self.j_mean) >= self.j_consistency * self.j_abs_mean)

    def _maybe_switch_in(self, k: int) -> None:
        """Remark 1's switch-in, delayed (up to warmup_max) until J is sane."""
        if k - self._warmup_start < self.warmup_samples:
            return
        if (k - self._warmup_start < self.warmup_max_samples
                and not self._jacobian_consistent()):
            return
        self.switch_k = k
        if self.j_mean != 0.0:
            self.j_sign = 1.0 if self.j_mean > 0.0 else -1.0
        self.j_floor = self.j_floor_fraction * abs(self.j_mean)

    def _decide_feedback(self) -> None:
        """Weak initial feedback paths for an unstable plant, chosen from the warm-up.

        The same ARX(2, 2) fit as the identifier's increment choice, over y(k) and this
        block's own commands. With its spectral radius at UNSTABLE_RADIUS or above (the
        plant does not forget u, Example 4), the loop's stability rests on NNC's
        dependence on its y and u taps, and the random first layer would hand it an
        arbitrary feedback gain from the first output-layer step on: those columns of W1
        start FEEDBACK_INIT_SCALE times as large, so that gain is learned, not inherited.
        NNC has not learned yet (it learns from switch-in), so this is its initial state.
        """
        self.detect_feedback = False
        ratio, radius = arx_poles(self._probe, self.delay)
        n = len(self._probe)
        if radius >= UNSTABLE_RADIUS:
            self.net.W1[:, :self.ny + self.nu] *= FEEDBACK_INIT_SCALE
        self.choices["feedback_init"] = feedback_choice(radius, n)

    def _reexcite(self, k: int, u: float) -> None:
        """Back to the warm-up from sample k+1: the command sat at a limit too long.

        A command held at a limit excites nothing, so the identifier cannot correct a
        Jacobian that points the wrong way (the usual cause: the step then pushes into
        the limit, which anti-windup refuses); the warm-up's excitation re-identifies it
        and the sign is taken afresh at the next switch-in.
        """
        self.switch_k = None
        self._warmup_start = k + 1
        self._at_limit = 0
        self._clipped = 0.0
        n = len([c for c in self.choices if c.startswith("reexcite")])
        self.choices[f"reexcite{n + 1}"] = (
            f"at sample {k}: u held at {u:g} for {self.stuck_samples} samples; "
            "warm-up restarted")

    def _sane_jacobian(self, jacobian: float) -> float:
        """J with its learned sign and at least the floor's magnitude."""
        if self.j_slow_forget > 0.0 and self.j_abs_slow > 0.0:
            self.j_sign = 1.0 if self.j_slow >= 0.0 else -1.0
            floor = self.j_floor_fraction * self.j_abs_slow
            return self.j_sign * max(self.j_sign * jacobian, floor)
        if self.j_floor <= 0.0:
            return jacobian
        if self.j_mean != 0.0:
            self.j_sign = 1.0 if self.j_mean > 0.0 else -1.0
        return self.j_sign * max(self.j_sign * jacobian, self.j_floor)

    def _check_stability(self, v: float) -> None:
        """The rate heuristic (not eq 15): shrink the rate when |e| grew outside the dead zone."""
        if self.lyapunov_dv > 0.0 and v > self.dead_zone2:
            self.stability_failures += 1
            self.stability_factor = max(self.min_factor, self.stability_factor * self.shrink)
        else:
            self.stability_factor += self.recover * (1.0 - self.stability_factor)

    def learn(self, e: float, eps: float, jacobian: float) -> None:
        """One momentum-BP step of NNC at x_c(k-1) for eps(k) and J(k-1) (eq 7, 8, 11)."""
        if self._clipped and self._clipped * eps * jacobian > 0.0:
            # u(k-1) was saturated and the step would push NNC further past the limit:
            # the plant never saw that command, so the eq 11 gradient is void (anti-windup).
            self.learning_rate = 0.0
            return
        rate = self.rate_a0 * math.exp(min(self.rate_a1 * abs(e), 50.0))
        if self.gauss_newton:
            self.learning_rate = min(rate, self.rate_max) * self.stability_factor
            self._gauss_newton_step(eps, jacobian)
            return
        if self.normalised:
            rate = min(rate, self.rate_max)
            self.learning_rate = rate * self.stability_factor
            self.net.normalised_step(eps / self.y_scale,
                                     jacobian * self.u_scale / self.y_scale,
                                     self.learning_rate, self.rate_delta, self.momentum)
            return
        self.learning_rate = rate * self.stability_factor
        dF_du = controller_error_gradient(eps / self.y_scale, jacobian)
        self.net.train_step(dF_du * self.u_scale, self.learning_rate, self.momentum)

    def _gauss_newton_step(self, eps: float, jacobian: float) -> None:
        """Move NNC's output at x_c(k-1) toward u(k-1) + alpha_c eps(k) / J(k-1), clipped."""
        sign = 1.0 if jacobian >= 0.0 else -1.0
        j = sign * max(abs(jacobian), self.j_min)
        if j == 0.0:
            return
        # u(k-1) is the command the plant saw (clipped); NNC's raw output may lie past it.
        target = saturate(self._u_cause + self.learning_rate * eps / j, self.u_min, self.u_max)
        out = float(self.net.out[0])          # NNC(x_c(k-1)): the last forward pass
        err = (target - self.u_offset) / self.u_scale - out
        # Unit NLMS step on F = err^2: the output moves by ~err |g|^2 / (delta + |g|^2).
        self.net.normalised_step(err, 1.0, 1.0, self.rate_delta, self.momentum)

    def _fail(self, reason: str) -> None:
        self.safe = True
        self.failure = self.failure or reason

    def _weights_ran_away(self) -> bool:
        if self.weight_limit <= 0.0 or self.k % NORM_CHECK_EVERY:
            return False
        p = self.net.params
        norm2 = float(np.dot(p, p))
        return not norm2 <= self.weight_limit * self.weight_limit   # NaN included

    def step(self, k: int, y: float, r: float, yd: float, ym: float | None,
             jacobian: float | None, ym_terms: tuple[float, float] | None = None,
             u_applied: float | None = None) -> float:
        """Learn from sample k's error, then return u(k) within [u_min, u_max].

        ``ym_terms`` = (A e(k-1), B e(k-2)), the terms of ym(k) (eq 4), for eq 15.
        ``u_applied``, where the plant reports it, is the command it held over
        [k-1, k): when it is not the u(k-1) this controller sent (a late command
        held over, the watchdog's safe command), eps(k) is not the error of that
        command and no step is taken (eq 11 assumes u(k-1) was applied).
        """
        if k != self.k:
            raise ValueError(f"controller sample {k} given, expected {self.k}")
        e = yd - y
        v = e * e
        if self._fresh:
            self._v_prev = v    # Delta V of eq 13 spans no gap
        self.lyapunov_dv, self._v_prev = v - self._v_prev, v
        self.eq15_margin = 0.0
        if ym is not None and ym_terms is not None and self._e_prev is not None:
            self.eq15_margin = eq15_margin(ym - y, self._e_prev, *ym_terms)
        self._e_prev = e
        if not self.safe and not (math.isfinite(v) and math.isfinite(r)):
            self._fail(f"non-finite input at sample {k}")
        if jacobian is not None and not self.safe:
            if not math.isfinite(jacobian):
                self._fail(f"non-finite Jacobian at sample {k}")
            else:
                self._track_jacobian(jacobian)
        if self.detect_feedback and self.switch_k is None and math.isfinite(y):
            self._probe.append((y, self.u_prev))
            if len(self._probe) >= PROBE_SAMPLES:
                self._decide_feedback()
        if self.switch_k is None:
            self._maybe_switch_in(k)
        switched = self.switch_k is not None
        self._u_cause = self.u_prev
        if self.delay:
            if jacobian is not None:
                self._j_past.append(jacobian)
            jacobian = self._j_past[0] if len(self._j_past) > self.delay else None
        learning = (not self.safe and ym is not None and jacobian is not None
                    and switched and k > self.switch_k + self.delay and k >= self.learn_from
                    and (u_applied is None or u_applied == self.u_prev))
        if learning and self.delay:
            # Replay x_c(k-1-d) through NNC: the step below is taken at that input.
            x_old, self._u_cause, self._clipped = self._past[0]
            self.net.forward1(x_old)
        if learning:
            if self.stability:
                self._check_stability(v)
            eps = ym - y
            if math.isfinite(eps):
                j = self._sane_jacobian(jacobian)
                for i in range(self.updates):
                    if i:
                        self.net.forward1(self.x)    # x_c(k-1) at the weights just updated
                    self.learn(e, eps, j)
        self._regressor(y, r)
        out = self.u_offset + self.u_scale * self.net.forward1(self.x)
        if self.safe:
            u = self.safe_command
        elif not switched:
            u = self.excitation(k)
        elif not math.isfinite(out) or self._weights_ran_away():
            # Non-finite weights show here first: any NaN weight reaches the output.
            self._fail(f"controller weights diverged at sample {k}")
            u = self.safe_command
        else:
            u = out
        if self.anti_windup and not self.safe and switched:
            self._clipped = 1.0 if out > self.u_max else (-1.0 if out < self.u_min else 0.0)
        u = saturate(u, self.u_min, self.u_max)
        if self.stuck_samples and switched and not self.safe:
            self._at_limit = self._at_limit + 1 if u in (self.u_min, self.u_max) else 0
            if self._at_limit >= self.stuck_samples:
                self._reexcite(k, u)
        self.u_prev = u
        if self.delay:
            self._past.append((self.x.copy(), u, self._clipped))
        self.k += 1
        return u
