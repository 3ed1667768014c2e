"""The identifier rolled forward on its own predictions: free response and step sensitivities.

Eq 11 trains NNC with the one-step sensitivity ``J(k) = dy_hat(k+1)/du(k)``
(section 2.6). Where the plant's one-step gain is tiny beside its gain a few
samples on (a plant of relative degree two sampled at an ordinary rate: the
oscillator at 10 ms, 2e-4 on a sampling zero at -0.9987), or points the other
way (a non-minimum-phase coupling: the quadruple tank's P+ setting), the
controller needs the identifier's prediction further ahead. This module rolls
NNI forward from the regressor the sensitivity block already completes with
u(k), on its own predictions, with the command held at u(k) (a control horizon
of one move), and carries the tangent along (forward mode):

    x(k+j) = shift(x(k+j-1)) with y_hat(k+j) in the y taps, u(k) in the u taps
    y_hat(k+j+1) = NNI(x(k+j)),  t(k+j) = d x(k+j) / d u(k)
    S_j = d y_hat(k+j) / d u(k) = NNI'(x(k+j-1)) t(k+j-1)

``S_j`` (n x r) is the identifier's step response to a held move of u(k), and
``S_1`` is eq 11's J(k). Everything runs on the identifier's weights payload
(``identifier/weights``): its network already holds the increment form's skip
connection (``core.identifier.SKIP_GAIN``), so y_hat(k+1) = y(k) + s NNI(x) is
rolled as it predicts, and its meta block gives the tap layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HORIZON_POINTS", "PayloadNetwork", "Rollout", "horizon_block", "horizon_points",
           "rollout"]

# The horizon's coincidence points: the rollout runs every step to h, but the controller's
# least squares sees this many of them (1, then spread evenly to h), so its cost per
# sample is bounded whatever h is.
HORIZON_POINTS = 8


@dataclass(frozen=True)
class PayloadNetwork:
    """The identifier's network, regressor and tap layout, read from one weights payload.

    ``y_heads[i]`` is the regressor entry of y_i(k) (its taps follow it, ``y_taps``
    of them), ``u_slots[j]`` the entry of u_j(k) (``u_taps`` taps follow it, the
    dead time's extra taps included); every entry is normalised (Remark 2).
    """

    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    x: np.ndarray
    y_heads: np.ndarray
    y_taps: int
    u_slots: np.ndarray
    u_taps: int
    u_offset: np.ndarray
    u_scale: np.ndarray
    y_scale: np.ndarray

    @classmethod
    def of(cls, payload: np.ndarray, shapes: tuple[tuple[int, ...], ...]) -> PayloadNetwork:
        """Views of one weights payload whose block ``shapes`` were checked.

        The meta block is (u slot, u offset, u scale, y scale) for one output and
        input, (r slots, r offsets, r scales, n y scales) otherwise; the outputs'
        taps come first in x, each ``slots[0] / n`` long, then the inputs'.
        """
        (h, nx), _, (n, _), _, _, (nm,) = shapes
        r = (nm - n) // 3
        i = h * nx
        W1 = payload[:i].reshape(h, nx)
        b1 = payload[i:i + h]
        W2 = payload[i + h:i + h + n * h].reshape(n, h)
        j = i + h + n * h
        b2 = payload[j:j + n]
        x = payload[j + n:j + n + nx]
        meta = payload[j + n + nx:j + n + nx + nm]
        slots = meta[:r].astype(int)
        ny = int(slots[0]) // n
        nu = (nx - n * ny) // r
        return cls(W1, b1, W2, b2, x, ny * np.arange(n), ny, slots, nu,
                   meta[r:2 * r], meta[2 * r:3 * r], meta[3 * r:3 * r + n])

    @property
    def n(self) -> int:
        return len(self.y_heads)

    @property
    def r(self) -> int:
        return len(self.u_slots)


@dataclass(frozen=True)
class Rollout:
    """The identifier's prediction at the horizon points, u held at u(k).

    ``steps`` (m,) are the points j (1 first); ``y_free[p]`` (n,) is
    ``y_hat(k+j_p) - y_hat(k+1)`` and ``S[p]`` (n x r) ``d y_hat(k+j_p) / d u(k)``,
    both in the plant's units.
    """

    steps: np.ndarray
    y_free: np.ndarray
    S: np.ndarray


def horizon_points(h: int, points: int) -> np.ndarray:
    """The j of the horizon's ``points`` coincidence points: 1, then spread evenly to h.

    Every step 1..h when h <= points; otherwise 1 and ``points - 1`` steps rounded
    from an even spread ending at h (distinct, increasing).

    Examples
    --------
    >>> horizon_points(4, 8).tolist()
    [1, 2, 3, 4]
    >>> horizon_points(100, 5).tolist()
    [1, 25, 50, 75, 100]
    """
    if h < 1 or points < 1:
        raise ValueError(f"horizon_points: h = {h} and points = {points} must be >= 1")
    if h <= points:
        return np.arange(1, h + 1)
    if points == 1:
        return np.array([1])
    rest = np.round(np.arange(1, points) * h / (points - 1)).astype(int)
    return np.unique(np.concatenate([[1], np.maximum(rest, 2)]))


def _shift(v: np.ndarray, heads: np.ndarray, taps: int) -> None:
    """Shift each tap line starting at ``heads`` by one entry (rows of a 2-D ``v`` too)."""
    if taps > 1:
        for s in heads:
            v[s + 1:s + taps] = v[s:s + taps - 1].copy()


def rollout(net: PayloadNetwork, u: np.ndarray, steps: np.ndarray) -> Rollout:
    """Roll ``net`` forward from its regressor completed with u(k), to ``steps[-1]``.

    Parameters
    ----------
    net : PayloadNetwork
        W(k) and x(k) (its u(k) entries still to be filled) of the weights payload.
    u : array (r,)
        u(k), in the plant's units.
    steps : array of int
        The horizon points j (increasing, the first 1), ``horizon_points``.

    Returns
    -------
    Rollout

    Notes
    -----
    With ``a = tanh(W1 x + b1)``, ``NNI'(x) = W2 diag(1 - a∘a) W1`` (section 2.6);
    the tangent ``t = dx/du(k)`` (normalised units, nx x r) starts as the unit
    columns of the u(k) slots, its y heads take ``NNI'(x) t`` after each step and
    its u heads 1 (the command is held). De-normalised,
    ``S_j = diag(y_scale) (d out_j / d un) diag(1 / u_scale)``; for j = 1 this
    is ``core.sensitivity.identifier_jacobian_matrix``.

    Examples
    --------
    A linear identifier y_hat(k+1) = 0.5 y(k) + u(k) (one tanh unit in its linear
    range): the held step's response is 1, 1.5, 1.75.

    >>> g = 1e-6
    >>> p = np.array([0.5 * g, g, 0.0, 1 / g, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0])
    >>> net = PayloadNetwork.of(p, ((1, 2), (1,), (1, 1), (1,), (2,), (4,)))
    >>> ro = rollout(net, np.array([0.0]), np.array([1, 2, 3]))
    >>> np.round(ro.S[:, 0, 0], 6).tolist()
    [1.0, 1.5, 1.75]
    """
    steps = np.asarray(steps, dtype=int)
    h = int(steps[-1])
    n, r = net.n, net.r
    x = net.x.copy()
    un = (np.asarray(u, dtype=float).reshape(r) - net.u_offset) / net.u_scale
    x[net.u_slots] = un
    t = np.zeros((len(x), r))
    t[net.u_slots, np.arange(r)] = 1.0
    out = np.empty((h, n))
    dout = np.empty((h, n, r))
    for j in range(h):
        a = np.tanh(net.W1 @ x + net.b1)
        out[j] = net.W2 @ a + net.b2
        dout[j] = net.W2 @ ((1.0 - a * a)[:, None] * (net.W1 @ t))
        if j == h - 1:
            break
        _shift(x, net.y_heads, net.y_taps)
        _shift(t, net.y_heads, net.y_taps)
        x[net.y_heads] = out[j]
        t[net.y_heads] = dout[j]
        _shift(x, net.u_slots, net.u_taps)
        _shift(t, net.u_slots, net.u_taps)
        x[net.u_slots] = un
        t[net.u_slots, np.arange(r)] = 1.0
    pick = steps - 1
    y_free = net.y_scale * (out[pick] - out[0])
    S = net.y_scale[None, :, None] * dout[pick] / net.u_scale[None, None, :]
    return Rollout(steps, y_free, S)


def horizon_block(net: PayloadNetwork, u: np.ndarray, h: int) -> list[float]:
    """The floats the sensitivity block appends to J(k) for a horizon h > 1.

    ``S_2 .. S_m`` (each n x r row-major), ``y_free_2 .. y_free_m`` (n each) and the
    points ``j_2 .. j_m`` of ``horizon_points(h, HORIZON_POINTS)``: (m - 1)(n r + n + 1)
    floats. J(k) itself (``S_1``, ``y_free_1 = 0``, ``j_1 = 1``) comes first, as h = 1
    gives it; ``core.horizon.split_block`` reads the whole back.
    """
    steps = horizon_points(h, HORIZON_POINTS)
    ro = rollout(net, u, steps)
    return [*ro.S[1:].ravel().tolist(), *ro.y_free[1:].ravel().tolist(),
            *(float(j) for j in steps[1:])]
