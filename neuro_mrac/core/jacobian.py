"""The controller's bookkeeping of the Jacobian it learns through (section 2.6's sanity).

NNC's step needs J(k-1) = dy_hat(k)/du(k-1) (n x r, row-major), which the identifier
gives; it is only as good as the identifier. Entry by entry, this block keeps

- running means of J and |J| over ``jacobian_window``: switch-in waits until J is
  non-zero with a consistent sign, ``|mean J|_F >= jacobian_consistency |mean |J||_F``;
- at switch-in, each entry's sign and a floor at ``jacobian_floor`` of its mean
  magnitude; after it J is replaced by ``sign max(sign J, floor)`` (the learned sign,
  at least the floor's magnitude; an entry with no floor as given); with
  ``jacobian_floor_window`` the floor and the sign follow slow running means of |J|
  and J instead (a plain mean from the first non-zero J until the window is full);
(under dead time d the controller pairs eps(k) with J(k-1-d), the Jacobian of the command
it belongs to).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from neuro_mrac.core.params import ControllerParams
from neuro_mrac.core.schema import WINDOW_MIN_SAMPLES, samples_of_seconds

__all__ = ["JacobianSanity", "norm"]


def norm(values: Sequence[float]) -> float:
    """The 2-norm ``max|v| sqrt(sum (v / max|v|)^2)``: exactly |v| for one value."""
    top = max(abs(v) for v in values)
    if not top > 0.0:
        return top
    s = 0.0
    for v in values:
        q = v / top
        s += q * q
    return top * math.sqrt(s)


class JacobianSanity:
    """Running means of J and |J|, the switch-in snapshot, the sane J (n x r, row-major)."""

    def __init__(self, params: ControllerParams, n: int, r: int) -> None:
        p = params
        ts = p.sample_time
        self.forget = 1.0 / max(1, samples_of_seconds(p.jacobian_window, ts,
                                                      WINDOW_MIN_SAMPLES))
        # jacobian_floor_window > 0: the floor's reference and the sign follow slow running
        # means of |J| and J (from the first non-zero J on), not the switch-in snapshot: the
        # 0.1 s mean at switch-in still holds the zeros the sensitivity gate published, and a
        # J that drifts low for a few seconds (weak excitation while tracking) would
        # otherwise drag the floor and the sign with it.
        window = p.jacobian_floor_window
        self.slow_forget = min(1.0, ts / window) if window > 0.0 else 0.0
        self.consistency = p.jacobian_consistency
        self.floor_fraction = p.jacobian_floor
        count = n * r
        self.mean = [0.0] * count
        self.abs_mean = [0.0] * count
        self.slow = [0.0] * count
        self.abs_slow = [0.0] * count
        self._slow_count = 0
        self.sign = [1.0] * count
        self.floor = [0.0] * count

    def track(self, J: Sequence[float]) -> None:
        """Fold J(k-1) into the running means."""
        f = self.forget
        mean, abs_mean = self.mean, self.abs_mean
        for i, v in enumerate(J):
            mean[i] += f * (v - mean[i])
            abs_mean[i] += f * (abs(v) - abs_mean[i])
        if self.slow_forget > 0.0 and (self._slow_count or any(v != 0.0 for v in J)):
            # A plain mean until the window is full, then exponential forgetting.
            self._slow_count += 1
            fs = max(self.slow_forget, 1.0 / self._slow_count)
            slow, abs_slow = self.slow, self.abs_slow
            for i, v in enumerate(J):
                slow[i] += fs * (v - slow[i])
                abs_slow[i] += fs * (abs(v) - abs_slow[i])

    def consistent(self) -> bool:
        """J is non-zero with a consistent sign: ``|mean J| >= consistency mean |J|``."""
        size = norm(self.abs_mean)
        return size > 0.0 and norm(self.mean) >= self.consistency * size

    def switch_in(self) -> None:
        """Take each entry's sign and floor from the running means at switch-in."""
        for i, m in enumerate(self.mean):
            if m != 0.0:
                self.sign[i] = 1.0 if m > 0.0 else -1.0
            self.floor[i] = self.floor_fraction * abs(m)

    def sane(self, J: Sequence[float]) -> list[float]:
        """J entry by entry with its learned sign and at least the floor's magnitude."""
        out = []
        for i, v in enumerate(J):
            if self.slow_forget > 0.0 and self.abs_slow[i] > 0.0:
                sign = self.sign[i] = 1.0 if self.slow[i] >= 0.0 else -1.0
                out.append(sign * max(sign * v, self.floor_fraction * self.abs_slow[i]))
            elif self.floor[i] <= 0.0:
                out.append(v)
            else:
                if self.mean[i] != 0.0:
                    self.sign[i] = 1.0 if self.mean[i] > 0.0 else -1.0
                sign = self.sign[i]
                out.append(sign * max(sign * v, self.floor[i]))
        return out
