"""The plant Jacobian through the identifier, and the controller's error gradient (section 2.6).

The true ``dy(k+1)/du(k)`` is unknown; the scheme replaces it by
``dy_hat(k+1)/du(k)``, back-propagated through NNI at the weights W(k) and the
regressor x(k) that produced the prediction y_hat(k+1) (eq 11, Fig. 8). For a plant of
n outputs and r inputs it is the n x r matrix J(k), carried row-major as n r floats;
for a SISO plant one float.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from neuro_mrac.core import kernel
from neuro_mrac.core.params import SensitivityParams
from neuro_mrac.core.rollout import HORIZON_POINTS, PayloadNetwork, horizon_block, horizon_points
from neuro_mrac.core.schema import TIMEOUT_MIN_SAMPLES, samples_of_seconds

__all__ = [
    "Sensitivity", "Shapes", "controller_error_gradient", "identifier_jacobian",
    "payload_jacobian", "u_slot_error", "weights_shapes_error",
]


def identifier_jacobian(W1: np.ndarray, b1: np.ndarray, W2: np.ndarray, x: np.ndarray,
                        slots: Sequence[int], u_scale: Sequence[float],
                        y_scale: Sequence[float]) -> np.ndarray:
    """``J = d y_hat / d u`` (n x r) for a normalised regressor whose entries ``slots`` are u.

    Notes
    -----
    ``out = W2 tanh(W1 x + b1) + b2``, back-propagated through NNI (section 2.6, Fig. 8)
    for every output at once: ``d out / d x[slots] = W2 diag(1 - a1∘a1) W1[:, slots]``,
    de-normalised as ``J_ij = y_scale_i / u_scale_j d out_i / d x_slot_j``. The matrix form
    the tests hold ``Sensitivity`` to.
    """
    a1 = np.tanh(W1 @ x + b1)
    d = (W2 * (1.0 - a1 * a1)) @ W1[:, list(slots)]
    return (np.asarray(y_scale)[:, None] / np.asarray(u_scale)[None, :]) * d


def payload_jacobian(views: tuple[np.ndarray, ...], slots: Sequence[int], u: Sequence[float],
                     u_offset: Sequence[float], u_scale: Sequence[float],
                     y_scale: Sequence[float], x: np.ndarray, work: np.ndarray
                     ) -> tuple[list[float], list[float]]:
    """``(dy_hat/du row-major, normalised prediction)`` of a weights payload's network.

    ``views`` = (W1, b1, W2, b2, x(k)) of the payload; x(k) with its entries ``slots`` set
    to u(k) normalised (Remark 2) is written into ``x``; the Jacobian is de-normalised
    (``y_scale_i / u_scale_j d out_i / d x_slot_j``). The compiled kernel's
    ``payload_sensitivity`` where it was built, else these numpy steps of the same sums.
    """
    W1, b1, W2, b2, x_src = views
    x[:] = x_src
    for c, slot in enumerate(slots):
        x[slot] = (u[c] - u_offset[c]) / u_scale[c]
    a1 = work
    np.dot(W1, x, out=a1)
    a1 += b1
    np.tanh(a1, out=a1)
    pred = [float(np.dot(W2[k], a1)) + float(b2[k]) for k in range(len(b2))]
    np.multiply(a1, a1, out=a1)
    np.subtract(1.0, a1, out=a1)          # tanh' = 1 - a1^2
    jac = []
    for k in range(len(b2)):
        row = a1 * W2[k]
        for c, slot in enumerate(slots):
            jac.append(y_scale[k] / u_scale[c] * float(np.dot(row, W1[:, slot])))
    return jac, pred


Shapes = tuple[tuple[int, ...], ...]


def weights_shapes_error(shapes: Shapes, n: int = 1, r: int = 1) -> str | None:
    """What is wrong with a weights payload's block shapes for n outputs, r inputs, or None.

    The blocks are W1 (h, nx), b1 (h,), W2 (n, h), b2 (n,), the regressor (nx,) and
    u_slot (3 r + n,) (for a SISO plant (4,): index, u offset, u scale, y scale); the
    regressor feeds W1.
    """
    if len(shapes) != 6:
        return f"{len(shapes)} blocks, expected 6 (W1, b1, W2, b2, regressor, u_slot)"
    w1, b1, w2, b2, x, meta = (tuple(int(v) for v in s) for s in shapes)
    if len(w1) != 2 or min(w1) < 1:
        return f"W1 has shape {w1}, expected (hidden, inputs)"
    h, nx = w1
    want = {"b1": ((h,), b1), "W2": ((n, h), w2), "b2": ((n,), b2), "regressor": ((nx,), x),
            "u_slot": ((3 * r + n,), meta)}
    sizes = "" if n == r == 1 else f" (n = {n}, r = {r})"
    for name, (expect, got) in want.items():
        if got != expect:
            return f"{name} has shape {got}, expected {expect} with W1 {w1}{sizes}"
    return None


def u_slot_error(meta: np.ndarray | Sequence[float], nx: int, n: int = 1,
                 r: int = 1) -> str | None:
    """What is wrong with a payload's ``u_slot`` block, or None.

    ``u_slot`` = (r indices of u in x, r u offsets, r u scales, n y scales); for a SISO
    plant (index, u offset, u scale, y scale). Each index must be an integer entry of the
    ``nx``-long regressor (a negative one would wrap in numpy and address another entry),
    the scales positive and every value finite (Remark 2's normalisation divides by them).
    """
    values = [float(v) for v in meta]
    if not all(math.isfinite(v) for v in values):
        return f"u_slot {values} is not finite"
    for slot in values[:r]:
        if slot != int(slot) or not 0 <= slot < nx:
            return f"u_slot index {slot!r} is not an index into the {nx}-entry regressor"
    u_scale, y_scale = values[2 * r:3 * r], values[3 * r:3 * r + n]
    if min(u_scale) <= 0.0 or min(y_scale) <= 0.0:
        shown = (lambda v: v[0] if len(v) == 1 else v)    # noqa: E731 - a SISO plant's floats
        return f"u_slot scales (u {shown(u_scale)!r}, y {shown(y_scale)!r}) must be positive"
    return None


def controller_error_gradient(eps: Sequence[float], jacobian: Sequence[float],
                              r: int = 1) -> list[float]:
    """``dF_c/du(k)`` for ``F_c = eps(k+1)^T eps(k+1)`` (eq 7, 11): ``-2 J^T eps(k+1)``.

    ``eps`` has n entries, ``jacobian`` = dy_hat(k+1)/du(k) n x r row-major; r entries
    (for a SISO plant ``-2 eps J``).
    """
    n = len(eps)
    out = []
    for j in range(r):
        g = (-2.0 * eps[0]) * jacobian[j]
        for i in range(1, n):
            g += (-2.0 * eps[i]) * jacobian[i * r + j]
        out.append(g)
    return out


class Sensitivity:
    """Completes the identifier's regressor with u(k) and returns J(k) = dy_hat(k+1)/du(k).

    Jacobian sanity gate (``gate_error_ratio`` > 0): the weights payload alone
    tells how good the identifier is. Its regressor holds the normalised y_i(k), so
    the prediction of y(k) this block computed at k-1 from W(k-1), x(k-1) and u(k-1) is
    scored here, against the outputs' own change y(k) - y(k-1) (mean squares over the
    outputs). Until the RMS of the first is below ``gate_error_ratio`` times the RMS of
    the second (over ``gate_window`` samples), or until ``gate_timeout`` seconds, J = 0
    is published: "no trusted sensitivity yet", which keeps the controller in its
    warm-up (``Controller``'s ``warmup_max``).
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any], n: int = 1, r: int = 1) -> Sensitivity:
        """The block of a resolved ``sensitivity`` section for n outputs, r inputs."""
        return cls(SensitivityParams.of(params), n, r)

    def __init__(self, params: SensitivityParams, n: int = 1, r: int = 1) -> None:
        self.params = params
        self.n, self.r = n, r
        self._buf: np.ndarray | None = None
        self._views: tuple = ()
        self.gate_ratio = params.gate_error_ratio
        window = params.gate_window
        self.gate_timeout = samples_of_seconds(params.gate_timeout, params.sample_time,
                                               TIMEOUT_MIN_SAMPLES)
        self.gate_open = self.gate_ratio <= 0.0
        # h > 1: J(k) is followed by the horizon block (core.rollout.horizon_block).
        self.horizon = params.horizon
        m = len(horizon_points(self.horizon, HORIZON_POINTS))
        self._extra = (m - 1) * (n * r + n + 1)
        self._net: PayloadNetwork | None = None
        self._net_buf: np.ndarray | None = None
        self._forget = 1.0 / max(1, window)
        self._count = 0
        self._min_count = window
        self._err2 = self._dy2 = 0.0
        # Dead time d: the prediction made at k-1 is of y(k+d); y(k) scores the one made
        # d+1 samples earlier, against the outputs' change over those d+1 samples.
        self._past: deque[tuple[list[float] | None, list[float]]] = deque(
            [(None, [])] * (params.input_delay + 1))

    def _parse(self, payload: np.ndarray, shapes: Shapes) -> tuple:
        # The payload's views and its u_slot block, checked once per buffer: cached while
        # the caller reuses one buffer (the in-process loop does; a node decodes a fresh
        # buffer per message).
        if payload is self._buf and self._views:
            return self._views
        n, r = self.n, self.r
        problem = weights_shapes_error(shapes, n, r)
        (h, nx) = shapes[0] if problem is None else (1, 1)
        size = h * (nx + 1) + n * h + n + nx + 3 * r + n
        if problem is None and payload.shape != (size,):
            problem = f"payload of shape {payload.shape} for blocks {shapes}"
        meta = payload[-(3 * r + n):]
        if problem is None:
            problem = u_slot_error(meta, nx, n, r)
        if problem is not None:
            raise ValueError(f"identifier weights: {problem}")
        i = h * nx
        W1 = payload[:i].reshape(h, nx)
        b1 = payload[i:i + h]
        W2 = payload[i + h:i + h + n * h].reshape(n, h)
        b2 = payload[i + h + n * h:i + h + n * h + n]
        x_src = payload[i + h + n * h + n:i + h + n * h + n + nx]
        values = meta.tolist()
        slots = tuple(int(s) for s in values[:r])
        u_offset, u_scale = values[r:2 * r], values[2 * r:3 * r]
        y_scale = values[3 * r:]
        # y_i(k) is entry i ny of x, ny = the first u slot / n
        y_slots = tuple(i * (slots[0] // n) for i in range(n))
        self._buf = payload
        self._views = (h, nx, slots, u_offset, u_scale, y_scale, y_slots,
                       (W1, b1, W2, b2, x_src), np.empty(nx), np.empty(h))
        return self._views

    def jacobian(self, weights_payload: np.ndarray, u: Sequence[float],
                 shapes: Shapes) -> list[float]:
        """J(k) = dy_hat(k+1)/du(k) (n r floats, row-major) from a weights payload and u(k).

        With ``horizon`` h > 1 the horizon block follows (``core.rollout.horizon_block``;
        zeros while the gate is closed). ``shapes`` are the payload's block shapes (W1,
        b1, W2, b2, x, u_slot), as the weights message's layout carries them.

        Raises
        ------
        ValueError
            if the shapes are inconsistent or u_slot is out of its domain
            (:func:`weights_shapes_error`, :func:`u_slot_error`).
        """
        (h, nx, slots, u_offset, u_scale, y_scale, y_slots, views, x,
         work) = self._parse(weights_payload, shapes)
        if kernel.compiled is not None:
            # The same sums in one compiled call (see the kernel note of core/mlp.py).
            jac, pred = kernel.compiled.payload_sensitivity(
                weights_payload, h, nx, self.n, slots, u, u_offset, u_scale, y_scale, x)
        else:
            jac, pred = payload_jacobian(views, slots, u, u_offset, u_scale, y_scale, x, work)
        if not self.gate_open:
            x_src = views[4]
            self._score([float(x_src[s]) for s in y_slots], pred)
            if not self.gate_open:
                return [0.0] * (self.n * self.r + self._extra)
        if self.horizon > 1:
            # The identifier rolled forward from x(k) with u(k) held (core.rollout).
            if self._net is None or self._net_buf is not weights_payload:
                self._net = PayloadNetwork.of(weights_payload, shapes)
                self._net_buf = weights_payload
            jac = jac + horizon_block(self._net, np.asarray(u, dtype=float), self.horizon)
        return jac

    def _score(self, yn: list[float], pred_next: list[float]) -> None:
        """Update the gate from y(k) and its prediction made at k-1-d; keep ``pred_next``.

        ``yn`` is y(k) normalised (from the regressor), ``pred_next`` this sample's
        prediction of y(k+1+d), both one per output.
        """
        pred, y_prev = self._past.popleft()
        if self._count > 0 and pred is not None:
            n = len(yn)
            err = yn[0] - pred[0]
            dy = yn[0] - y_prev[0]
            finite = math.isfinite(err)
            err2, dy2 = err * err, dy * dy
            for i in range(1, n):
                err, dy = yn[i] - pred[i], yn[i] - y_prev[i]
                finite = finite and math.isfinite(err)
                err2 += err * err
                dy2 += dy * dy
            if finite:
                err2, dy2 = err2 / n, dy2 / n
                f = self._forget
                self._err2 += f * (err2 - self._err2)
                self._dy2 += f * (dy2 - self._dy2)
        self._count += 1
        self._past.append((pred_next, yn))
        if ((self._count > self._min_count
             and self._err2 <= self.gate_ratio * self.gate_ratio * self._dy2)
                or 0 < self.gate_timeout <= self._count):
            self.gate_open = True
