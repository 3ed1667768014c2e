"""The loop's noise level, measured after switch-in, and the adaptation dead zone from it.

Eq 7's controller step learns from every eps(k) = ym(k) - y(k). Where a random
disturbance or sensor noise moves y, part of eps(k) is that noise's innovation, which no
command could have removed: a step taken on it moves NNC's weights, and with them the
command, from one sample to the next (Example 5 noisy, eq 37-38: the weight updates made
about two thirds of the command's motion, doc/results.md). The dead zone of robust
adaptive control leaves those steps out: no learning while |eps| is within the noise's
bound.

The bound is measured by the controller from its own inputs. The warm-up cannot show
it: its excitation moves y far more than the noise does, and what a simple model leaves
unexplained there is the plant's nonlinearity (Example 5 and 5 noisy leave the same
residual, 0.017 gal). Once NNC tracks, y moves little from one sample to the next, a
noise-free plant is linear to rounding over a short window, and the residual of a
least-squares ARX(2, 2) fit (``core.arx.arx_residual``) over NOISE_WINDOW samples is
what noise adds: at most 5e-9 of y's scale on every noise-free config of ``config/``,
4e-4 to 7e-4 on Example 5 noisy. It is also what a second-order model misses of a
plant of higher order, or of a nonlinearity the loop moves across; then, unlike noise,
it is a small part of the error the controller sees: the residual's RMS is 0.83-0.95
of eps's on Example 5 noisy and the rig at 1 ms, 0.43-0.74 on the rig at 4 ms
(``config/example5_modbus.yaml``, seeds 0-4), 0.03-0.07 on the holdout's third-order
lag and Wiener plant (which a first form of this rule, without the share, took for
noisy). NOISE_SHARE lies between, near the geometric middle of 0.07 and 0.43.

After NOISE_WINDOWS windows the controller chooses. An output is noisy when its
smallest window RMS residual is NOISE_RATIO of its scale or more and the residual's
median share of eps's RMS over the windows is NOISE_SHARE or more (the error is mostly
the noise's: only then does a dead zone of the noise's size leave out steps the
controller could not have used). Its dead zone is the bound of its noise as measured:
the median, over the windows, of each window's largest residual (the windows so far,
then the last NOISE_HISTORY, refreshed with every window: a step of the reference makes
a few windows' residuals larger, the median keeps to the quiet ones). No noisy output:
no dead zone, and nothing more is measured. Three times the RMS residual instead (a
Gaussian innovation's bound) left Example 5 noisy smooth on 9 of 10 seeds: its noise is
held 10 ms and scales with the pump's flow, so its largest values lie further out than
a Gaussian's.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from neuro_mrac.core.arx import arx_residual

__all__ = ["NOISE_HISTORY", "NOISE_RATIO", "NOISE_SHARE", "NOISE_WINDOW", "NOISE_WINDOWS",
           "NoiseProbe", "dead_zone_eps"]

# Samples of each ARX fit, and how many fits after switch-in the choice is made from.
NOISE_WINDOW = 200
NOISE_WINDOWS = 5
# Smallest window residual, as a fraction of y's scale (Remark 2), from which an output
# is noisy: rounding leaves 1e-16 to 5e-9 on the noise-free configs.
NOISE_RATIO = 1e-6
# The median share of eps's RMS the residual must reach for the error to be the noise's.
NOISE_SHARE = 0.2
# The windows the dead zone's median is over.
NOISE_HISTORY = 100


class NoiseProbe:
    """Windows of y(k) and u(k-1) after switch-in, and the dead zone chosen from them.

    ``y_scale`` per output (Remark 2's), ``delay`` the known dead time d (the fit's u taps
    are u(k-d), u(k-d-1), as ``core.arx``'s).
    """

    def __init__(self, y_scale: Sequence[float], delay: int = 0) -> None:
        self.y_scale = tuple(float(s) for s in y_scale)
        self.delay = delay
        self._y: list[list[float]] = []
        self._u: list[list[float]] = []
        self._e: list[list[float]] = []
        # per window, per output: the residual's RMS over eps's (the first NOISE_WINDOWS)
        self.share: list[tuple[float, ...]] = []
        # per window, per output: the RMS and the largest residual (the last NOISE_HISTORY)
        self.rms: deque[tuple[float, ...]] = deque(maxlen=NOISE_HISTORY)
        self.peak: deque[tuple[float, ...]] = deque(maxlen=NOISE_HISTORY)
        self.windows = 0
        self.noisy = np.zeros(len(self.y_scale), dtype=bool)

    def add(self, y: Sequence[float], u_prev: Sequence[float], eps: Sequence[float]
            ) -> bool:
        """Keep y(k), u(k-1) and eps(k); True when a window completed, NOISE_WINDOWS in."""
        self._y.append(list(y))
        self._u.append(list(u_prev))
        self._e.append(list(eps))
        if len(self._y) < NOISE_WINDOW:
            return False
        rms, peak = arx_residual(np.asarray(self._y, dtype=float),
                                 np.asarray(self._u, dtype=float), self.delay)
        self.rms.append(rms)
        self.peak.append(peak)
        if self.windows < NOISE_WINDOWS:
            e = np.asarray(self._e, dtype=float)
            e_rms = np.sqrt(np.nanmean(e * e, axis=0))
            with np.errstate(divide="ignore", invalid="ignore"):
                self.share.append(tuple(float(v) for v in np.asarray(rms) / e_rms))
        self.interrupt()
        self.windows += 1
        return self.windows >= NOISE_WINDOWS

    def interrupt(self) -> None:
        """Drop the window under way: the loop left NNC (a re-excitation, a gap)."""
        self._y.clear()
        self._u.clear()
        self._e.clear()

    def zone(self) -> tuple[float, ...]:
        """The dead zone per output: the median of the windows' largest residuals (0: none)."""
        bound = np.median(np.asarray(self.peak, dtype=float), axis=0)
        return tuple(float(v) if z else 0.0 for v, z in zip(bound, self.noisy, strict=True))

    def choose(self) -> tuple[tuple[float, ...], str]:
        """(the dead zone per output, 0 where not noisy; the log line of the choice)."""
        smallest = np.asarray(self.rms, dtype=float).min(axis=0) / np.asarray(self.y_scale)
        share = np.median(np.asarray(self.share, dtype=float), axis=0)
        seen_noise = np.isfinite(smallest) & (smallest >= NOISE_RATIO)
        self.noisy = seen_noise & np.isfinite(share) & (share >= NOISE_SHARE)
        zone = self.zone()
        one = len(zone) == 1
        seen = (f"smallest RMS residual of ARX(2, 2) fits {_fmt(smallest, one)} of y's "
                f"scale over {self.windows} windows of {NOISE_WINDOW} samples after "
                "switch-in")
        if not seen_noise.any():
            return zone, f"none: {seen} < {NOISE_RATIO:g} (no noise seen)"
        shared = f"the residual's median share of eps's RMS {_fmt(share, one)}"
        if not self.noisy.any():
            return zone, (f"none: {seen} >= {NOISE_RATIO:g}, but {shared} < "
                          f"{NOISE_SHARE:g} (the error is not the noise's)")
        return zone, (f"no learning step while |eps| <= {_fmt(np.asarray(zone), one)} (the "
                      "median of the windows' largest residuals; then of the last "
                      f"{NOISE_HISTORY} windows): {seen} >= {NOISE_RATIO:g} and {shared} "
                      f">= {NOISE_SHARE:g} (noise)")


def _fmt(values: np.ndarray, one: bool) -> str:
    return f"{values[0]:.4g}" if one else "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def dead_zone_eps(y: Sequence[float], ym: Sequence[float], zone: Sequence[float]
                  ) -> list[float] | None:
    """ym(k) for the learning step with the dead zone applied, or None: no step.

    An output whose |eps_i(k)| is within its zone (> 0) is learned from as eps_i = 0 (ym_i
    taken as y_i); None when every output is within its zone (the step is left out). A
    zone of 0 holds nothing; a non-finite eps is never within a zone (the step itself
    ignores it).

    >>> dead_zone_eps([1.0], [1.01], [0.02]) is None
    True
    >>> dead_zone_eps([1.0, 2.0], [1.01, 2.5], [0.02, 0.02])
    [1.0, 2.5]
    """
    out, inside = list(ym), 0
    for i, z in enumerate(zone):
        if z > 0.0 and abs(ym[i] - y[i]) <= z:
            out[i] = y[i]
            inside += 1
    return None if inside == len(out) else out
