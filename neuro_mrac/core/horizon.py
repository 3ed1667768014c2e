"""The controller's learning target over a horizon of the identifier (beyond eq 11).

Eq 11 moves NNC's output at x_c(k-1) with the one-step sensitivity J(k-1) =
dy_hat(k)/du(k-1). With the horizon, the sensitivity block has rolled the
identifier forward from x(k-1) with u(k-1) held (``core.rollout``): at the
horizon points j it gives the free response ``y_free_j = y_hat(k-1+j) -
y_hat(k)`` and the step sensitivities ``S_j = dy_hat(k-1+j)/du(k-1)``. When
y(k) arrives the controller

- corrects the free response by the measured one-step error (the bias of
  dynamic matrix control): ``y_pred_j = y(k) + y_free_j``, so ``y_pred_1 = y(k)``;
- forms targets that generalise eq 4: the tracking error decays by eq 4's
  dynamics from the errors it had when u(k-1) was chosen, ``e*(k-1) = e(k-1)``,
  ``e*(k-2) = e(k-2)``, ``e*(i+1) = A e*(i) + B e*(i-1)``, and the target is
  ``y*_j = yd(k-1+j) - e*(k-1+j)``; ``y*_1 = ym(k)`` exactly (eq 4);
- takes the errors ``eps_j = y*_j - y_pred_j`` (``eps_1 = eps(k)``, eq 7's) and
  the Gauss-Newton move of the held command that removes them in least squares,
  ``du = (sum_j S_j^T S_j)^+ sum_j S_j^T eps_j``, or the gradient of
  ``sum_j eps_j^T eps_j``, ``-2 sum_j S_j^T eps_j`` (eq 11's ``-2 eps J`` for one
  point).

The reference is known one sample ahead (yd(k+1)); beyond it, ``extrapolate_reference``
continues yd's last increment geometrically.

``HorizonTarget`` is how the controller takes it (``horizon`` h > 1): the block J(k-1)
arrives with (``split_block``) is reduced to an r x r factor R of the stacked S_j
(``S = Q R``, R's rows signed as the summed S_j's diagonal), which the controller's J
bookkeeping and step rule see in J's place (the floor and the switch-in sign act on R's
singular values, those of the stacked S), and eps(k) to ``Q^T eps``: then
``R^T Q^T eps = sum_j S_j^T eps_j`` (the gradient rule's step) and ``R^-1 Q^T eps`` is
the held Gauss-Newton move, so every step rule of ``core.controller_core`` takes the
horizon's step unchanged. Past the first point the target is yd itself (the decay of
eq 4's error past one sample is not imposed).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from neuro_mrac.core.free_response import LinearFreeResponse

__all__ = ["HorizonTarget", "decayed_errors", "extrapolate_reference", "gauss_newton_move",
           "horizon_errors", "horizon_gradient", "split_block"]


def extrapolate_reference(yd_prev: np.ndarray, yd: np.ndarray, yd_next: np.ndarray,
                          steps: np.ndarray) -> np.ndarray:
    """yd(k-1+j) at the horizon points j (m, n), from yd(k-1), yd(k) and yd(k+1).

    j = 1 and 2 are yd(k) and yd(k+1); beyond, yd's increment d = yd(k+1) - yd(k)
    continues with the ratio ``rho = d / (yd(k) - yd(k-1))`` clipped to [0, 1]:
    ``yd(k+1+i) = yd(k+1) + d (rho + .. + rho^i)``. Exact for a first-order model
    approaching a held level (rho = its pole), linear for a steady ramp (rho = 1),
    held where yd turns (rho <= 0); per output.

    Examples
    --------
    >>> extrapolate_reference(np.array([0.0]), np.array([0.5]), np.array([0.75]),
    ...                       np.array([1, 2, 3, 4])).ravel().tolist()
    [0.5, 0.75, 0.875, 0.9375]
    """
    steps = np.asarray(steps)
    d1 = yd_next - yd
    d0 = yd - yd_prev
    safe = np.where(d0 != 0.0, d0, 1.0)
    rho = np.clip(np.where(d0 != 0.0, d1 / safe, 0.0), 0.0, 1.0)
    i = np.maximum(steps - 2, 0).astype(float)[:, None]          # increments past yd(k+1)
    # rho + .. + rho^i, with its limit i at rho = 1
    one = rho >= 1.0
    series = np.where(one, i, rho * (1.0 - rho ** i) / np.where(one, 1.0, 1.0 - rho))
    out = yd_next + d1 * series
    out[steps == 1] = yd
    return out


def decayed_errors(e_prev: np.ndarray, e_prev2: np.ndarray, A: np.ndarray, B: np.ndarray,
                   steps: np.ndarray) -> np.ndarray:
    """e*(k-1+j) at the horizon points j (m, n): eq 4's error dynamics from e(k-1), e(k-2).

    ``e*(i+1) = A e*(i) + B e*(i-1)`` (eq 12 with eps = 0), so ``e*(k) = A e(k-1) +
    B e(k-2) = yd(k) - ym(k)``.

    Examples
    --------
    >>> decayed_errors(np.array([1.0]), np.array([0.0]), np.array([[0.5]]),
    ...                np.array([[0.0]]), np.array([1, 3])).ravel().tolist()
    [0.5, 0.125]
    """
    steps = np.asarray(steps)
    out = np.empty((len(steps), len(e_prev)))
    cur, old = np.asarray(e_prev, dtype=float), np.asarray(e_prev2, dtype=float)
    p = 0
    for j in range(1, int(steps[-1]) + 1):
        cur, old = A @ cur + B @ old, cur
        if j == steps[p]:
            out[p] = cur
            p += 1
    return out


def horizon_errors(y: np.ndarray, ym: np.ndarray, targets: np.ndarray,
                   y_free: np.ndarray) -> np.ndarray:
    """``eps_j = y*_j - (y(k) + y_free_j)`` (m, n), the first point eq 7's ``ym(k) - y(k)``.

    ``targets`` are y*_j = yd(k-1+j) - e*(k-1+j) at the points; the first is replaced
    by ym(k) itself, so ``eps_1`` is the number eq 11 would use, bit for bit.
    """
    eps = targets - (y[None, :] + y_free)
    eps[0] = ym - y
    return eps


def horizon_gradient(S: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """``dF/du = -2 sum_j S_j^T eps_j`` (r,) for ``F = sum_j eps_j^T eps_j`` (eq 7, 11).

    For one point this is ``core.sensitivity.controller_error_gradient``.
    """
    return -2.0 * np.einsum("mnr,mn->r", S, eps)


def gauss_newton_move(S: np.ndarray, eps: np.ndarray, floor: float = 0.0) -> np.ndarray | None:
    """The held move ``du`` (r,) minimising ``sum_j |eps_j - S_j du|^2``, or None.

    ``(sum_j S_j^T S_j)^+ sum_j S_j^T eps_j`` through the stacked S's singular values,
    each floored at ``floor`` (0: the pseudo-inverse); None when every S_j is 0.
    For one point and r = 1 it is ``eps / J`` (the ``gauss_newton`` step rule).

    Examples
    --------
    >>> S = np.array([[[1.0]], [[2.0]]])
    >>> gauss_newton_move(S, np.array([[1.0], [2.0]])).tolist()
    [1.0]
    """
    m, n, r = S.shape
    stacked = S.reshape(m * n, r)
    if r == 1:
        # one input: the stacked S is a column, its singular value |S|
        g = stacked[:, 0]
        gg = float(g @ g)
        sigma = float(np.sqrt(gg))
        if max(sigma, floor) == 0.0:
            return None
        scale = gg if sigma >= floor else sigma * floor
        return np.array([float(g @ eps.reshape(m * n)) / scale])
    U, s, Vt = np.linalg.svd(stacked, full_matrices=False)
    s = np.maximum(s, floor)
    keep = s > 0.0
    if not keep.any():
        return None
    return (Vt[keep].T / s[keep]) @ (U[:, keep].T @ eps.reshape(m * n))


def split_block(block: Sequence[float], n: int, r: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S (m, n, r), y_free (m, n), steps (m,)) of a sensitivity message's floats.

    J(k) (n r floats, row-major) then ``core.rollout.horizon_block``'s
    (m - 1)(n r + n + 1): the horizon's points after the first.

    Raises
    ------
    ValueError
        if the length is no such block's.
    """
    nr = n * r
    extra, per = len(block) - nr, nr + n + 1
    if extra < 0 or extra % per:
        raise ValueError(f"sensitivity of {len(block)} floats is no horizon block of "
                         f"n = {n}, r = {r} (n r + (m - 1)(n r + n + 1))")
    m = 1 + extra // per
    v = np.asarray(block, dtype=float)
    S = v[:nr + (m - 1) * nr].reshape(m, n, r)
    free = np.zeros((m, n))
    free[1:] = v[m * nr:m * nr + (m - 1) * n].reshape(m - 1, n)
    steps = np.ones(m, dtype=int)
    steps[1:] = v[m * nr + (m - 1) * n:].astype(int)
    return S, free, steps


class HorizonTarget:
    """The controller's side of the horizon: J(k-1)'s block in, (R, ym') for the step out.

    ``reduce`` takes each block as it arrives (the J bookkeeping sees R); ``target``,
    at a learning step of sample k, the ym' whose ``ym' - y(k)`` is ``Q^T eps`` for the
    block of the command that caused eps(k) (``delay`` samples older with dead time).
    """

    def __init__(self, n: int, r: int, delay: int = 0,
                 free_model: LinearFreeResponse | None = None) -> None:
        if n < r:
            raise ValueError(f"horizon > 1 needs n >= r (n = {n} outputs, r = {r} inputs)")
        if free_model is not None and delay:
            raise ValueError(f"horizon_free linear needs input_delay 0 (it is {delay}); "
                             "horizon_free: identifier takes a dead time")
        self.n, self.r = n, r
        self.free_model = free_model
        self._yd: deque[np.ndarray] = deque(maxlen=3)     # yd(k-2), yd(k-1), yd(k)
        self._pending: deque[tuple] = deque(maxlen=delay + 1)
        self.delay = delay

    def observe(self, yd: Sequence[float], y: Sequence[float] | None = None,
                u_prev: Sequence[float] | None = None) -> None:
        """yd(k), once per sample (before ``target``); y(k) and u(k-1) for the free model."""
        if self.free_model is not None and y is not None and u_prev is not None:
            self.free_model.observe(y, u_prev)
        v = np.asarray(yd, dtype=float)
        while len(self._yd) < 2:
            self._yd.append(v)
        self._yd.append(v)

    def reduce(self, block: Sequence[float]) -> list[float]:
        """R (n x r row-major, rows past r zero) of the block's stacked S; kept for ``target``."""
        n, r = self.n, self.r
        S, free, steps = split_block(block, n, r)
        if len(steps) * n < r:
            raise ValueError(f"{len(steps)} horizon points cannot span r = {r} inputs")
        Q, R = np.linalg.qr(S.reshape(-1, r))
        diag = S.sum(axis=0)[np.arange(r), np.arange(r)]
        sign = np.where(diag < 0.0, -1.0, 1.0) * np.where(np.diag(R) < 0.0, -1.0, 1.0)
        Q, R = Q * sign[None, :], R * sign[:, None]
        self._pending.append((Q, free, steps))
        J = np.zeros((n, r))
        J[:r] = R
        return J.ravel().tolist()

    def target(self, y: Sequence[float], ym: Sequence[float]) -> list[float] | None:
        """Ym' = y(k) + Q^T eps (n floats, past r: y itself), or None before a block came."""
        if len(self._pending) <= self.delay:
            return None
        Q, free, steps = self._pending[0]
        yv, ymv = np.asarray(y, dtype=float), np.asarray(ym, dtype=float)
        yd2, yd1, yd0 = self._yd
        targets = extrapolate_reference(yd2, yd1, yd0, steps + 1)   # yd(k-1+j)
        if self.free_model is not None:
            free = self.free_model.free(steps)
        eps = horizon_errors(yv, ymv, targets, free)
        out = yv.copy()
        out[:self.r] += Q.T @ eps.ravel()
        return out.tolist()
