"""NNC: the neural controller learned online through the identifier (section 2.4-2.6).

For a plant of n outputs and r inputs, ``u(k) = NNC(x_c(k))``, ``x_c(k) = [y_1(k) ..,
y_n(k) .., u_1(k-1) .., u_r(k-1) .., r_1(k) .., r_n(k) ..]`` (the taps of each signal in
turn, each normalised by its own offset and scale, Remark 2), de-normalised as
``u = u_offset + u_scale out`` and saturated to the actuator limits, input by input.
NNC is one network with r outputs, trained on ``F_c = eps(k+1)^T eps(k+1)`` (eq 7)
through the n x r Jacobian J(k) = dy_hat(k+1)/du(k) of the identifier (eq 11: ``dF_c/du
= -2 J^T eps``), at the adaptive rate ``alpha_c = a0 exp(a1 ||e(k)||_inf)`` (the worst
output's error sets it, the rule the metrics use too). A SISO plant is n = r = 1 of it.

``updates_per_sample`` (Example 1's 0.1 ms controller at 1 ms sampling: 10): y, r, ym
and J are sampled once per plant sample, so between two samples nothing the controller
sees changes; its updates per sample are that many learning steps on eps(k) with J(k-1)
at x_c(k-1) (each after a forward pass at the weights the previous step left), then one
command u(k), the one the plant applies over [k, k+1). Its u taps hold the commands the
plant applied.

This class decides what each sample does, in the paper's order; the warm-up (Remark 1:
excitation, switch-in, re-excitation, the first feedback paths) is ``core.warmup``; the
per-sample arithmetic (errors, eq 15, the learning step with every rule of it, x_c(k),
the command) is ``core.controller_core`` (compiled where the kernel was built), with
its bookkeeping of J (running means, switch-in sign and floor) from ``core.jacobian``.

Robustness options (``core.schema.SCHEMA``; all off in ``config/paper/``), each using
only this block's inputs y(k), r(k), yd(k), ym(k), J(k-1):

- ``excitation_range_fraction``: warm-up amplitude from the actuator range.
- ``u_normalisation``: Remark 2 for u from the actuator range.
- ``rate_normalisation``: NLMS step (``MLP.nlms``) of ``eps / y_scale`` through the gain
  ``diag(1/y_scale) J diag(u_scale)``: ``rate_a0`` is the fraction of eps removed per step.
- ``init_output_scale``: the output layer starts small (u near u_offset at switch-in).
- Jacobian sanity (section 2.6, ``core.jacobian``): the warm-up is extended (up to
  ``warmup_max``) until J(k-1) is non-zero with a consistent sign; after switch-in J is
  floored entry by entry, with its learned sign.
- ``stability_check``: a heuristic of this package, not the paper's: the rate shrinks
  when |e| grew (Delta V = V(k) - V(k-1) > 0, V = e^T e) outside a dead zone on
  |e / y_scale|, and recovers while it did not. Eq 13-15 prescribe no rate rule; eq 15
  itself is evaluated every sample (``eq15_margin``) and reported, not acted on.
- ``anti_windup``: no step for an input whose last command was clipped at a limit and
  whose part of the step would push it further past (the plant never saw the unclipped
  command); no step at all when that is every input.
- ``weight_limit``: non-finite or runaway weights, a non-finite Jacobian or input
  switch to ``safe_command`` and set ``failure``.
- ``step_rule: gauss_newton``: the eq 11 gradient is replaced by the Jacobian-normalised
  target ``u(k-1) + alpha_c J^+ eps(k)``, J's singular values floored at
  ``jacobian_min`` (for 1 x 1: |J| floored, sign kept; ``core.pseudo_inverse``),
  clipped input by input; one unit NLMS step then moves NNC's output at x_c(k-1) toward
  it. The step no longer collapses where the plant's gain is small (a flat pump map,
  eq 35), and never asks for a command the actuator cannot give.
- ``branch_keeping`` (``core.branch``): the identified gain is kept per bin of each
  input's range; after switch-in the command is clipped to the run of bins around
  u(k-1) where that gain keeps its learned sign, so a step never crosses a peak of a
  non-monotonic input map into the branch where the plant answers the other way.
- ``horizon`` h > 1: J(k-1) comes with the identifier's held-step rollout; the step
  rule takes the least-squares held move over h samples in eq 11's place
  (``core.horizon.HorizonTarget``: R for J, Q^T eps for eps), the free response from
  a linear model fitted online (``horizon_free``, ``core.free_response``).
- the dead zone of adaptation (``core.noise``): no learning step while every |eps_i(k)|
  is within its output's zone (an output inside its zone is learned from as eps_i = 0),
  so the part of eps that noise causes is not learned from and the weights (and with
  them the command) do not follow the noise sample by sample. Chosen
  (``noise_detection``) from ARX residuals of the first windows after switch-in: none
  where no noise is seen; or stated (``adaptation_dead_zone``).
- ``input_delay`` d: eps(k) was caused by u(k-1-d), so the step pairs it with J(k-1-d)
  and back-propagates at x_c(k-1-d); it is taken when the plant applied u(k-1-d).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from neuro_mrac.core import kernel, seeds
from neuro_mrac.core.arx import Probe
from neuro_mrac.core.branch import BranchKeeper
from neuro_mrac.core.controller_core import ControllerCore, finite
from neuro_mrac.core.free_response import LinearFreeResponse
from neuro_mrac.core.horizon import HorizonTarget
from neuro_mrac.core.identifier import NORM_CHECK_EVERY
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.noise import NoiseProbe, dead_zone_eps
from neuro_mrac.core.normalisation import (
    actuator_normalisation,
    output_normalisation,
    reference_normalisation,
    uses_actuator_range,
)
from neuro_mrac.core.params import ControllerParams
from neuro_mrac.core.sizes import per_entry
from neuro_mrac.core.warmup import FEEDBACK_INIT_SCALE, UNSTABLE_RADIUS, WarmUp, feedback_choice

__all__ = ["Controller"]

Floats = Sequence[float]


class Controller:
    """The online neuro-controller of a plant of n outputs and r inputs.

    Per sample, ``step(k, y(k), r(k), yd(k), ym(k), J(k-1))`` (n floats each, J n r floats
    row-major) first learns from ``eps(k) = ym(k) - y(k)`` (through ``J(k-1) =
    dy_hat(k)/du(k-1)``, back-propagated at x_c(k-1)), then returns the saturated command
    u(k) (r floats).
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any], seed: int, n: int = 1,
                    r: int = 1) -> Controller:
        """The controller of a resolved ``controller`` section for n outputs, r inputs."""
        return cls(ControllerParams.of(params), seed, n, r)

    def __init__(self, params: ControllerParams, seed: int, n: int = 1, r: int = 1) -> None:
        p = self.params = params
        self.n, self.r = n, r
        self.ny, self.nu, self.nr = p.y_taps, p.u_taps, p.r_taps
        self._r_at = n * self.ny + r * self.nu   # x_c's y and u taps come before it
        self.y_offset, self.y_scale = output_normalisation(p, n)
        self.u_min, self.u_max = per_entry(p.u_min, r), per_entry(p.u_max, r)
        self.u_offset, self.u_scale = actuator_normalisation(p, r)
        self.r_offset, self.r_scale = reference_normalisation(p, n)
        self.safe_command = list(per_entry(p.safe_command, r))
        self.weight_limit = p.weight_limit
        self.stability = p.stability_check
        self.anti_windup = p.anti_windup
        self.net = MLP(p.inputs(n, r), p.hidden, r,
                       seeds.generator(seed, seeds.CONTROLLER_WEIGHTS), p.init_scale)
        self.net.W2 *= p.init_output_scale
        # Remark 1 about the middle of an input's range when Remark 2 takes u from it (a
        # pump that only fills, u in [0, 10], is excited about 5 V, not clipped at 0).
        amplitude = list(per_entry(p.excitation_amplitude, r))
        if p.excitation_range_fraction > 0.0:
            amplitude = [p.excitation_range_fraction * 0.5 * (hi - lo)
                         for lo, hi in zip(self.u_min, self.u_max, strict=True)]
        center = [self.u_offset[j] if c == 0.0 and use else c
                  for j, (c, use) in enumerate(zip(per_entry(p.excitation_center, r),
                                                   uses_actuator_range(p, r), strict=True))]
        self.warmup = WarmUp(p, center, amplitude, seeds.generator(seed, seeds.EXCITATION))
        # Automatic choice of weak initial feedback paths from the first PROBE_SAMPLES
        # samples of the warm-up (y(k) and this block's own u(k-1)).
        self.detect_feedback = p.feedback_detection
        self._probe = Probe()
        self.choices: dict[str, str] = {}
        # The dead zone of adaptation (core.noise): stated, or chosen from the noise the
        # first windows after switch-in show (noise_detection).
        self.dead_zone = per_entry(p.adaptation_dead_zone, n)
        self._noise = None
        if any(self.dead_zone):
            zone = (f"{self.dead_zone[0]:g}" if n == 1
                    else f"{[round(v, 9) for v in self.dead_zone]}")
            self.choices["dead_zone"] = (f"no learning step while |eps| <= {zone} "
                                         "(adaptation_dead_zone, stated)")
        elif p.noise_detection:
            self._noise = NoiseProbe(output_normalisation(p, n)[1], p.input_delay)
        self.dead_zone_skips = 0   # learning steps the dead zone left out
        # The branch of a non-monotonic input map (core.branch): J is seen with the command
        # it belongs to, u(k-1) (u(k-2) pipelined), from the warm-up on.
        self.branch = (BranchKeeper(self.u_min, self.u_max, n) if p.branch_keeping
                       else None)
        self._u_sent: deque[list[float]] = deque(maxlen=2 if p.pipelined else 1)
        # Dead time d: eps(k) was caused by u(k-1-d), so the step is taken at x_c(k-1-d)
        # with that command's clip state and J(k-1-d), when the plant applied it (kept for
        # d+1 samples).
        self.delay = p.input_delay
        self._ring = np.zeros((self.delay + 1, self.net.n_in))
        self._past: deque[tuple[int, list[float], list[float]]] = deque(maxlen=self.delay + 1)
        self._j_past: deque[Floats] = deque(maxlen=self.delay + 1)
        self._applied: deque[bool] = deque(maxlen=self.delay + 1)
        # x_c(k), built in the network's input buffer (no copy) unless a delayed regressor
        # must be replayed through the network.
        self.x = self.net.x if not self.delay else np.zeros(self.net.n_in)
        scales = (self.y_offset, self.y_scale, self.u_offset, self.u_scale, self.r_offset,
                  self.r_scale, self.u_min, self.u_max)
        # The per-sample arithmetic: compiled where the kernel was built (its twin, from the
        # reference's constants), else the reference itself.
        core = ControllerCore(p, n, r, self.net, self.x, scales)
        self.core = (kernel.compiled.ControllerCore(core)
                     if kernel.compiled is not None and self.net.compiled else core)
        # h > 1: the step is the held move over the identifier's horizon (core.horizon).
        # Its free response from a linear model of y and u fitted online (core.free_response),
        # or from the identifier's own rollout (horizon_free: identifier).
        self.horizon = None
        if p.horizon > 1:
            free = (LinearFreeResponse(n, r, self.y_offset, self.y_scale, self.u_offset,
                                       self.u_scale) if p.horizon_free == "linear" else None)
            self.horizon = HorizonTarget(n, r, self.delay, free)
        self.k = 0
        self.u_prev = [0.0] * r
        self.switch_k: int | None = None       # the first sample NNC drives the plant
        self.safe = False
        self.failure: str | None = None
        self._fresh = False       # the next step starts the regressor afresh (a resync)
        self.learn_from = 0       # no learning step before this sample

    def retune(self, changes: Mapping[str, Any]) -> None:
        """New values of the dynamic parameters (``Param.dynamic``), from the next step on.

        ``rate_a0``, ``rate_a1``, ``rate_max`` and ``momentum`` shape eq 8's step from the
        next learning step (``ControllerCore.retune``, the compiled core's too);
        ``safe_command`` is the output from then on if the controller fails. The same for
        every n and r.
        """
        p = self.params = self.params.retuned(changes)
        self.safe_command = list(per_entry(p.safe_command, self.r))
        self.core.retune(p.rate_a0, p.rate_a1, p.rate_max, p.momentum)

    @property
    def warmup_samples(self) -> int:
        """Remark 1's warm-up in samples."""
        return self.warmup.warmup_samples

    @property
    def warmup_max_samples(self) -> int:
        """The longest warm-up, extended until J is sane, in samples."""
        return self.warmup.warmup_max_samples

    def resync(self, k: int, u_applied: Floats, learn_from: int) -> None:
        """Continue at sample ``k`` after a gap the controller did not see.

        The weights are kept. The regressor x_c(k) is rebuilt from sample k alone
        (taps held at y(k), r(k) and the command the plant held, as at k = 0), and
        no learning step is taken before ``learn_from`` (plus the dead time d): a step
        at sample k uses eps(k) with the gradient back-propagated at x_c(k-1-d) through
        J(k-1-d) (eq 11), and across a gap neither belongs to a command this controller
        computed. The first error learned from is eps(k+1+d) (eps(k+2+d) with J(k-2-d),
        pipelined): the error of u(k), the first command computed after the gap, through
        the Jacobian the sensitivity computed for that very command.
        """
        self.k = k
        self.u_prev = list(u_applied)
        self._fresh = True
        if self._noise is not None:
            self._noise.interrupt()
        self.core.clipped = [0.0] * self.r
        self.learn_from = learn_from + self.delay
        self._past.clear()
        self._j_past.clear()
        self._applied.clear()
        self._u_sent.clear()
        if self.horizon is not None and self.horizon.free_model is not None:
            self.horizon.free_model.restart()    # no regression across the gap

    @property
    def status(self) -> tuple[float, float, float, float, float]:
        """The ``controller/status`` payload of the last sample (``topics.CONTROLLER_STATUS``).

        (alpha_c(k), V(k) - V(k-1) of eq 13 with V = e^T e, 1.0 while in the safe
        output, eq 15's margin for e(k-1) -> e(k), 1.0 once NNC drives the plant).
        """
        c = self.core
        return (c.learning_rate, c.lyapunov_dv, 1.0 if self.safe else 0.0, c.eq15_margin,
                0.0 if self.switch_k is None else 1.0)

    @property
    def learning_rate(self) -> float:
        """alpha_c of the last learning step (0: none taken)."""
        return self.core.learning_rate

    # ------------------------------------------------------------ warm-up choices
    def _decide_feedback(self) -> None:
        """Weak initial feedback paths for an unstable plant, chosen from the warm-up.

        The ARX(2, 2) fit of the identifier's increment choice (``core.arx``), over y(k)
        and this block's own commands. With its spectral radius at UNSTABLE_RADIUS or
        above (the plant does not forget u, Example 4), the loop's stability rests on
        NNC's dependence on its y and u taps, and the random first layer would hand it an
        arbitrary feedback gain from the first output-layer step on: those columns of W1
        start FEEDBACK_INIT_SCALE times as large, so that gain is learned, not inherited.
        NNC has not learned yet (it learns from switch-in), so this is its initial state.
        """
        self.detect_feedback = False
        _, radius = self._probe.fit(self.delay)
        if radius >= UNSTABLE_RADIUS:
            self.net.W1[:, :self._r_at] *= FEEDBACK_INIT_SCALE
        self.choices["feedback_init"] = feedback_choice(radius, len(self._probe))

    def _reexcite(self, k: int, u: list[float]) -> None:
        """Back to the warm-up from sample k+1: an input's command sat at a limit too long."""
        why = self.warmup.restart(k)
        self.switch_k = None
        if self._noise is not None:
            self._noise.interrupt()
        if self.branch is not None:
            # the plant is identified afresh, and so is its branch (a J that pointed the
            # wrong way before the limit would have bounded it on the wrong side)
            self.branch = BranchKeeper(self.u_min, self.u_max, self.n)
        self.core.clipped = [0.0] * self.r
        held = f"{u[0]:g}" if self.r == 1 else f"{[round(v, 6) for v in u]}"
        self.choices[f"reexcite{self.warmup.restarts}"] = f"at sample {k}: u {held} {why}"

    # ------------------------------------------------------------ the dead zone
    def _dead_zone(self, y: Floats, ym: Floats, ym_learn: Floats) -> Floats | None:
        """The ym(k) the step learns from, or None: every |eps_i(k)| is in its dead zone.

        With a horizon the target is the horizon's: the step is only left out or taken.
        """
        if not any(self.dead_zone):
            return ym_learn
        kept = dead_zone_eps(y, ym, self.dead_zone)
        if kept is None:
            self.dead_zone_skips += 1
            return None
        return ym_learn if self.horizon is not None else kept

    def _observe_noise(self, y: Floats, ym: Floats) -> None:
        """One sample of y(k), u(k-1), eps(k) for the noise probe; the choice once due."""
        noise = self._noise
        if not noise.add(y, self.u_prev, [ym[i] - y[i] for i in range(self.n)]):
            return
        if "dead_zone" in self.choices:
            self.dead_zone = noise.zone()       # a noisy loop's zone, from every window
            return
        self.dead_zone, why = noise.choose()
        self.choices["dead_zone"] = f"at sample {self.k}: {why}"
        if not any(self.dead_zone):
            self._noise = None                  # no noise seen: nothing more to measure

    # ------------------------------------------------------------ the branch
    def _observe_branch(self, jacobian: Floats | None) -> None:
        """J (J(k-1), or J(k-2) pipelined) with the command it is the gain of."""
        if (self.branch is not None and jacobian is not None
                and len(self._u_sent) == self._u_sent.maxlen):
            self.branch.observe(self._u_sent[0], jacobian)

    def _limits(self) -> tuple[Floats, Floats]:
        """The limits a held command is judged at: the actuator's, or the branch's edges."""
        if self.branch is None:
            return self.u_min, self.u_max
        return self.branch.lo, self.branch.hi

    def _keep_branch(self, k: int, u: list[float], out: Floats) -> None:
        """u(k) clipped (in place) to each input's branch around u(k-1); logged once."""
        clipped = list(self.core.clipped)
        for j, lo, hi in self.branch.keep(u, self.u_prev, self.core.sign, out, clipped):
            name = "branch" if self.r == 1 else f"branch{j + 1}"
            self.choices[name] = (f"at sample {k}: u kept in [{lo:g}, {hi:g}] (the "
                                  "identified gain reverses past it)")
        if self.anti_windup:
            self.core.clipped = clipped

    # ------------------------------------------------------------ divergence guard
    def _fail(self, reason: str) -> None:
        self.safe = True
        self.failure = self.failure or reason

    def _weights_ran_away(self) -> bool:
        if self.weight_limit <= 0.0:
            return False
        p = self.net.params
        norm2 = float(np.dot(p, p))
        return not norm2 <= self.weight_limit * self.weight_limit   # NaN included

    def _horizon(self, yd: Floats, y: Floats, ym: Floats | None, block: Floats | None
                 ) -> tuple[Floats | None, Floats | None]:
        """(R in J's place, the ym' of the held move) for this sample (``core.horizon``)."""
        hz = self.horizon
        hz.observe(yd, y, self.u_prev)
        if block is None:
            return None, ym
        if not finite(block):
            return block[:self.n * self.r], ym       # sense() names it non-finite
        J = hz.reduce(block)
        target = hz.target(y, ym) if ym is not None else None
        return J, target if target is not None else ym

    # ------------------------------------------------------------ one sample
    def step(self, k: int, y: Floats, r: Floats, yd: Floats, ym: Floats | None,
             jacobian: Floats | None, ym_terms: tuple[Floats, Floats] | None = None,
             u_applied: Floats | None = None) -> list[float]:
        """Learn from sample k's error, then return u(k) (r floats) within [u_min, u_max].

        ``ym_terms`` = (A e(k-1), B e(k-2)), the terms of ym(k) (eq 4), for eq 15.
        ``u_applied``, where the plant reports it, is the command it held over
        [k-1, k): when it is not the u(k-1) this controller sent (a late command
        held over, the watchdog's safe command), the error that command causes is not
        the error of the one sent, and no step is taken for it (eq 11 assumes it was
        applied).
        """
        if k != self.k:
            raise ValueError(f"controller sample {k} given, expected {self.k}")
        core, fresh = self.core, self._fresh or k == 0
        if not fresh:
            self._observe_branch(jacobian)
        ym_learn = ym
        if self.horizon is not None:
            jacobian, ym_learn = self._horizon(yd, y, ym, jacobian)
        e, inputs_ok, j_ok = core.sense(y, r, yd, ym, jacobian, ym_terms, self._fresh,
                                        not self.safe)
        if not self.safe and not inputs_ok:
            self._fail(f"non-finite input at sample {k}")
        if jacobian is not None and not self.safe and not j_ok:
            self._fail(f"non-finite Jacobian at sample {k}")
        if (self.detect_feedback and self.switch_k is None and finite(y)
                and self._probe.add(y, self.u_prev)):
            self._decide_feedback()
        if self.switch_k is None and self.warmup.due(k, core.consistent):
            self.switch_k = k
            core.switch_in()
        switched = self.switch_k is not None
        u_cause = self.u_prev
        self._applied.append(u_applied is None or list(u_applied) == self.u_prev)
        if self.delay:
            if jacobian is not None:
                self._j_past.append(jacobian)
            jacobian = self._j_past[0] if len(self._j_past) > self.delay else None
        if (not self.safe and ym is not None and jacobian is not None and switched
                and k > self.switch_k + self.delay and k >= self.learn_from and self._applied[0]
                and (ym_learn := self._dead_zone(y, ym, ym_learn)) is not None):
            x_learn = self.x
            if self.delay:
                # Replay x_c(k-1-d) through NNC: the step is taken at that input.
                row, u_cause, core.clipped = self._past[0]
                x_learn = self._ring[row]
                self.net.forward(x_learn)
            core.learn(y, ym_learn, e, jacobian, u_cause, x_learn, self.stability)
        if (self._noise is not None and switched and not self.safe and finite(y)
                and ym is not None):
            self._observe_noise(y, ym)
        self._fresh = False
        out = core.act(y, r, self.u_prev, fresh)
        if self.safe:
            u = self.safe_command
        elif not switched:
            u = self.warmup.excite(k)
        elif not finite(out) or (k % NORM_CHECK_EVERY == 0 and self._weights_ran_away()):
            # Non-finite weights show here first: any NaN weight reaches the output.
            self._fail(f"controller weights diverged at sample {k}")
            u = self.safe_command
        else:
            u = out
        u = core.finish(u, out, self.anti_windup and not self.safe and switched)
        if self.branch is not None and switched and not self.safe:
            self._keep_branch(k, u, out)
        if (switched and not self.safe
                and self.warmup.held_at_limit(u, *self._limits())):
            self._reexcite(k, u)
        self.u_prev = u
        self._u_sent.append(u)
        if self.delay:
            row = k % len(self._ring)
            self._ring[row] = self.x
            self._past.append((row, u, core.clipped))
        self.k += 1
        return u
