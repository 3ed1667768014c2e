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
from collections.abc import Sequence

import numpy as np

__all__ = ["BRANCH_BINS", "BRANCH_MIN_COUNT", "BRANCH_REVERSAL", "BRANCH_WINDOW", "RECHECK_EVERY",
           "Branch", "BranchKeeper"]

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
        self._cache: tuple[tuple[float, ...], list[tuple[float, float]]] | None = None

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

    def interval(self, u: float, sign: float | Sequence[float]) -> tuple[float, float]:
        """The branch around the operating point ``u``, as a command range.

        From the nearest reversed bin below to the one above (the limits where there is
        none). Where bin(u) is itself reversed the command is already past a peak: the
        whole range (held there, the controller re-identifies at the limit). Every bin's branch is
        worked out at once, again after RECHECK_EVERY gains (per sample: a look-up).
        """
        key = (float(sign),) if isinstance(sign, float | int) else tuple(sign)
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, self._spans(self.reversed(sign)))
        return self._cache[1][self.bin_of(u)]

    def _spans(self, rev: np.ndarray) -> list[tuple[float, float]]:
        """Each bin's branch (lo, hi) given the reversed bins."""
        out = []
        for i in range(self.bins):
            if rev[i]:
                lo_bin, hi_bin = 0, self.bins - 1
            else:
                below = np.flatnonzero(rev[:i])
                above = np.flatnonzero(rev[i + 1:])
                lo_bin = below[-1] + 1 if len(below) else 0
                hi_bin = i + above[0] if len(above) else self.bins - 1
            lo = self.u_min + lo_bin * self.width
            hi = self.u_min + (hi_bin + 1) * self.width
            out.append((round(float(lo), 12), round(float(hi), 12)))
        return out

class BranchKeeper:
    """The controller's branch: one ``Branch`` per input, and the command kept on it.

    Each sample the controller hands it the identified gain J it received with the
    command that gain belongs to (``observe``), and after NNC's command is saturated to
    the actuator range, ``keep`` clips each input to its branch around the command it
    held (u(k-1)), judged along J's learned signs. An edge of the branch is a limit as
    the anti-windup (the clip state ``keep`` sets) and the re-excitation (``lo``,
    ``hi``) see it: a command held there excites nothing either.

    Parameters
    ----------
    u_min, u_max : sequence of float
        The actuator range of each of the r inputs.
    n : int
        The plant's outputs (J is n x r, row-major).
    """

    def __init__(self, u_min: Sequence[float], u_max: Sequence[float], n: int) -> None:
        self.n, self.r = n, len(u_min)
        self.branches = [Branch(lo, hi) for lo, hi in zip(u_min, u_max, strict=True)]
        self.narrowed: list[tuple[float, float] | None] = [None] * self.r
        # The branch each input was last kept on: limits as the re-excitation sees them.
        self.lo = [b.u_min for b in self.branches]
        self.hi = [b.u_max for b in self.branches]

    def observe(self, u: Sequence[float], jacobian: Sequence[float]) -> None:
        """J (n r floats, row-major) identified for the command u (r floats) it belongs to."""
        n, r = self.n, self.r
        for j, b in enumerate(self.branches):
            b.observe(u[j], float(jacobian[j]) if n == 1 else
                      np.array([jacobian[i * r + j] for i in range(n)]))

    def keep(self, u: list[float], u_prev: Sequence[float], sign: Sequence[float],
             out: Sequence[float], clipped: list[float]) -> list[tuple[int, float, float]]:
        """Clip u (in place) to each input's branch around u_prev; the new narrowings.

        ``sign``: J's learned signs (n r, row-major); ``out``: NNC's command before
        saturation, whose clip state (``clipped``, set in place) becomes +1 / -1 where it
        lies past the branch. Returns (input, lo, hi) for each input whose branch is
        narrower than the range for the first time (the controller logs it).
        """
        n, r = self.n, self.r
        first = []
        for j, b in enumerate(self.branches):
            s = sign[j] if n == 1 else [sign[i * r + j] for i in range(n)]
            lo, hi = b.interval(u_prev[j], s)
            self.lo[j], self.hi[j] = lo, hi
            if (lo, hi) == (b.u_min, b.u_max):
                continue
            if self.narrowed[j] is None:
                self.narrowed[j] = (lo, hi)
                first.append((j, lo, hi))
            if u[j] > hi or u[j] < lo:
                u[j] = min(max(u[j], lo), hi)
                clipped[j] = 1.0 if out[j] > hi else (-1.0 if out[j] < lo else clipped[j])
        return first
