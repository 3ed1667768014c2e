"""The controller's warm-up (Remark 1): excitation, switch-in, re-excitation, first feedback.

NNC drives nothing at first: for ``warmup`` seconds (at least WARMUP_MIN_SAMPLES
samples) the plant gets seeded random excitation, each input its own draw about its own
centre, while the identifier learns; NNC is switched in after it, once the Jacobian it
will learn through is sane (``core.jacobian``), or at ``warmup_max`` regardless. A
command held at an actuator limit for ``limit_reexcite`` seconds sends the loop back to
the warm-up (re-excitation); the warm-up's first PROBE_SAMPLES samples choose NNC's
initial feedback paths (``feedback_detection``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from neuro_mrac.core.params import ControllerParams
from neuro_mrac.core.schema import TIMEOUT_MIN_SAMPLES, WARMUP_MIN_SAMPLES, samples_of_seconds

__all__ = ["FEEDBACK_INIT_SCALE", "UNSTABLE_RADIUS", "Excitation", "WarmUp", "feedback_choice"]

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
    """Warm-up excitation (Remark 1), input by input: uniform random or PRBS.

    About each input's centre, each value held for ``hold`` samples.
    """

    def __init__(self, kind: str, center: list[float], amplitude: list[float], hold: int,
                 rng: np.random.Generator) -> None:
        self.kind, self.center, self.amplitude, self.hold = kind, center, amplitude, hold
        self.rng = rng
        self.value = list(center)

    def __call__(self, since: int) -> list[float]:
        """The excitation ``since`` samples after the warm-up (re)started."""
        if since % self.hold == 0:
            r = len(self.center)
            if self.kind == "prbs":
                draw = [1.0 if v < 0.5 else -1.0 for v in self.rng.random(r).tolist()]
            else:
                draw = self.rng.uniform(-1.0, 1.0, r).tolist()
            self.value = [c + a * d for c, a, d in zip(self.center, self.amplitude, draw,
                                                       strict=True)]
        return self.value


class WarmUp:
    """When the warm-up runs, what it sends, and when the loop goes back to it.

    ``start`` is the sample the current warm-up began at (0, or the sample after a
    re-excitation); the switch-in itself is the controller's (``Controller.switch_k``).
    """

    def __init__(self, params: ControllerParams, center: list[float],
                 amplitude: list[float], rng: np.random.Generator) -> None:
        p = params
        ts = p.sample_time
        self.warmup_samples = samples_of_seconds(p.warmup, ts, WARMUP_MIN_SAMPLES)
        self.warmup_max_samples = max(self.warmup_samples, samples_of_seconds(
            p.warmup_max, ts, TIMEOUT_MIN_SAMPLES))
        # Re-excitation: NNC's command held at an actuator limit this many samples in a
        # row (0: never) sends the loop back to the warm-up to re-identify.
        self.stuck_samples = samples_of_seconds(p.limit_reexcite, ts, WARMUP_MIN_SAMPLES)
        self.excitation = Excitation(p.excitation, center, amplitude, p.excitation_hold, rng)
        self.start = 0
        self._at_limit = [0] * len(center)
        self.restarts = 0

    def excite(self, k: int) -> list[float]:
        """u(k) during the warm-up."""
        return self.excitation(k - self.start)

    def due(self, k: int, sane: Callable[[], bool]) -> bool:
        """Whether NNC is switched in at sample k.

        The warm-up is over and J is ``sane()``, or the extension up to warmup_max ran out.
        """
        since = k - self.start
        if since < self.warmup_samples:
            return False
        return since >= self.warmup_max_samples or sane()

    def held_at_limit(self, u: list[float], u_min: tuple[float, ...],
                      u_max: tuple[float, ...]) -> bool:
        """Count NNC's command at a limit, input by input: True once one sat there too long.

        Too long: ``stuck_samples`` in a row (the warm-up is then restarted: ``restart``).
        """
        if not self.stuck_samples:
            return False
        held = False
        for j, v in enumerate(u):
            self._at_limit[j] = self._at_limit[j] + 1 if v in (u_min[j], u_max[j]) else 0
            held = held or self._at_limit[j] >= self.stuck_samples
        return held

    def restart(self, k: int) -> str:
        """Back to the warm-up from sample k+1; the log line of why.

        A command held at a limit excites nothing, so the identifier cannot correct a
        Jacobian that points the wrong way (the usual cause: the step then pushes into
        the limit, which anti-windup refuses); the warm-up's excitation re-identifies it
        and the sign is taken afresh at the next switch-in.
        """
        self.start = k + 1
        self._at_limit = [0] * len(self._at_limit)
        self.restarts += 1
        return f"held at a limit for {self.stuck_samples} samples; warm-up restarted"
