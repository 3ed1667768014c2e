"""The branch of the input map the controller keeps its command on.

Eq 11 steps the controller through the identified gain J = dy_hat(k+1)/du(k), whose
sign it takes at switch-in (``Controller.j_sign``). Where a plant's input map is not
monotonic over the actuator range (its gain changes sign between the limits), a step
past a peak of the map lands where the gain has the other sign: the plant answers the
wrong way, the error grows, the next step pushes further, and the command ends at a
limit, or bangs from one to the other.

``Branch`` keeps, per bin of the actuator range, the running mean of the identified
gain at the commands applied in it (J(k-1) at u(k-1): the warm-up's excitation scans
the middle of the range, the commands after switch-in the rest). A bin is reversed when
its mean gain, over at least BRANCH_MIN_COUNT samples, has the sign opposite to the
learned one by more than BRANCH_REVERSAL of the strongest gain of the learned sign seen
in any bin (a weak gain of either sign, a dead zone's, is not a reversal). The branch
is the run of bins around the operating point up to the nearest reversed bin on either
side, or the limit: the controller clips its command to it, so it does not cross a
peak of the map it has identified. A plant whose identified gain keeps its sign over
the range has one branch, the whole range.

For a plant of n outputs, one ``Branch`` per input j keeps the column J[:, j] (the
gains of every output to that input) per bin, and the gain it judges is that column
projected on the learned signs of J[:, j] (their sum, each entry with its sign): for
n = 1 it is J times its sign.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BRANCH_BINS", "BRANCH_MIN_COUNT", "BRANCH_REVERSAL", "BRANCH_WINDOW", "RECHECK_EVERY",
           "Branch"]

# Bins of the actuator range; the samples a bin needs before its mean can count as
# reversed; how strongly reversed, as a fraction of the strongest gain of the learned
# sign; the samples its running mean averages over (then exponential forgetting).
BRANCH_BINS = 20
BRANCH_MIN_COUNT = 20
BRANCH_REVERSAL = 0.2
BRANCH_WINDOW = 200
# The branch is worked out again after this many gains observed (cheap per sample).
RECHECK_EVERY = 10


class Branch:
    """Running means of the identified gain per bin of [u_min, u_max], and the branch.

    Parameters
    ----------
    u_min, u_max : float
        The actuator range.
    bins, min_count, window : int
        See BRANCH_BINS, BRANCH_MIN_COUNT, BRANCH_WINDOW.

    Examples
    --------
    A gain cos(u) over [-4, 4], seen at every command: the branch around 0 ends where
    cos changes sign (bins 0.4 wide: -1.6 .. 1.6); seen only on [-1, 1], it has not
    been seen reversed anywhere, and the branch is the whole range.

    >>> b = Branch(-4.0, 4.0)
    >>> for u in np.linspace(-4.0, 4.0, 4001):
    ...     b.observe(float(u), float(np.cos(u)))
    >>> b.interval(0.0, 1.0)
    (-1.6, 1.6)
    >>> b = Branch(-4.0, 4.0)
    >>> for u in np.linspace(-1.0, 1.0, 4001):
    ...     b.observe(float(u), float(np.cos(u)))
    >>> b.interval(0.0, 1.0)
    (-4.0, 4.0)
    """

    def __init__(self, u_min: float, u_max: float, bins: int = BRANCH_BINS,
                 min_count: int = BRANCH_MIN_COUNT, window: int = BRANCH_WINDOW) -> None:
        self.u_min, self.u_max, self.bins = float(u_min), float(u_max), int(bins)
        self.width = (self.u_max - self.u_min) / self.bins
        self.min_count, self.window = int(min_count), int(window)
        self.mean: np.ndarray | None = None      # (bins, n): the mean column per bin
        self.count = np.zeros(self.bins, dtype=int)
        self._seen = 0
        self._cache: tuple[tuple[float, ...], tuple[float, float]] | None = None

    def bin_of(self, u: float) -> int:
        """The bin of command ``u`` (clipped to the range)."""
        i = int((u - self.u_min) / self.width)
        return min(max(i, 0), self.bins - 1)

    def observe(self, u: float, jacobian: float | np.ndarray) -> None:
        """Take the identified gain J(k-1) at the command u(k-1) that was applied.

        J is a number, or the column of the n outputs' gains for n outputs; an all-zero
        or non-finite J (none yet: the sensitivity gate is closed) is ignored.
        """
        if isinstance(jacobian, float):
            if jacobian == 0.0 or not math.isfinite(jacobian):
                return
        else:
            jacobian = np.asarray(jacobian, dtype=float).ravel()
            if not np.any(jacobian) or not np.all(np.isfinite(jacobian)):
                return
        if self.mean is None:
            self.mean = np.zeros((self.bins, np.size(jacobian)))
        i = self.bin_of(u)
        self.count[i] += 1
        self.mean[i] += (jacobian - self.mean[i]) / min(self.count[i], self.window)
        self._seen += 1
        if self._seen % RECHECK_EVERY == 0:
            self._cache = None

    def reversed(self, sign: float | np.ndarray) -> np.ndarray:
        """Bins whose mean gain is reversed with respect to ``sign`` (see the module).

        The gain of a bin is its mean column projected on ``sign`` (the learned sign of
        each entry); reversed: negative by more than BRANCH_REVERSAL of the strongest
        positive one, over at least BRANCH_MIN_COUNT samples.
        """
        if self.mean is None:
            return np.zeros(self.bins, dtype=bool)
        gain = self.mean @ np.broadcast_to(np.asarray(sign, dtype=float), self.mean.shape[1:])
        counted = self.count >= self.min_count
        strongest = float(np.max(gain[counted], initial=0.0))
        return counted & (gain < -BRANCH_REVERSAL * strongest) & (strongest > 0.0)

    def interval(self, u: float, sign: float | np.ndarray) -> tuple[float, float]:
        """The branch around the operating point ``u``, as a command range.

        From the nearest reversed bin below to the one above (the limits where there is
        none); a reversed bin(u) is a branch of its own width.
        """
        key = (float(u), *np.atleast_1d(sign).tolist())
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        rev = self.reversed(sign)
        i = self.bin_of(u)
        if rev[i]:
            lo_bin = hi_bin = i
        else:
            below = np.flatnonzero(rev[:i])
            above = np.flatnonzero(rev[i + 1:])
            lo_bin = below[-1] + 1 if len(below) else 0
            hi_bin = i + above[0] if len(above) else self.bins - 1
        lo = self.u_min + lo_bin * self.width
        hi = self.u_min + (hi_bin + 1) * self.width
        out = (round(float(lo), 12), round(float(hi), 12))
        self._cache = (key, out)
        return out
