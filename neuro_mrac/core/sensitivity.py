"""The plant Jacobian through the identifier, and the controller's error gradient (section 2.6).

The true ``dy(k+1)/du(k)`` is unknown; the scheme replaces it by
``dy_hat(k+1)/du(k)``, back-propagated through NNI at the weights W(k) and the
regressor x(k) that produced the prediction y_hat(k+1) (eq 11, Fig. 8).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core import kernel
from neuro_mrac.core.params import SensitivityParams
from neuro_mrac.core.schema import TIMEOUT_MIN_SAMPLES, samples_of_seconds

__all__ = [
    "Sensitivity", "Shapes", "VectorSensitivity", "controller_error_gradient",
    "identifier_jacobian", "identifier_jacobian_matrix", "u_slot_error", "weights_shapes_error",
]


def identifier_jacobian_matrix(W1: np.ndarray, b1: np.ndarray, W2: np.ndarray, x: np.ndarray,
                               slots: np.ndarray, u_scale: np.ndarray,
                               y_scale: np.ndarray) -> np.ndarray:
    """``J = d y_hat / d u`` (n x r) for a normalised regressor whose entries ``slots`` are u.

    Notes
    -----
    Back-propagated through NNI (section 2.6, Fig. 8), every output at once:
    ``d out / d x[slots] = W2 diag(1 - a1∘a1) W1[:, slots]``, de-normalised as
    ``J_ij = y_scale_i / u_scale_j d out_i / d x_slot_j``. For n = r = 1 it is
    :func:`identifier_jacobian`.
    """
    a1 = np.tanh(W1 @ x + b1)
    return (y_scale[:, None] * ((W2 * (1.0 - a1 * a1)) @ W1[:, slots])) / u_scale[None, :]


def identifier_jacobian(W1: np.ndarray, b1: np.ndarray, W2: np.ndarray, x: np.ndarray,
                        slot: int, in_scale: float, out_scale: float) -> float:
    """``d y_hat / d u`` for a normalised regressor ``x`` whose entry ``slot`` is u.

    Notes
    -----
    ``out = W2 tanh(W1 x + b1) + b2`` gives ``d out / d x_slot =
    W2 diag(1 - a1∘a1) W1[:, slot]``; de-normalising, ``d y_hat / d u =
    (out_scale / in_scale) d out / d x_slot``.
    """
    a1 = np.tanh(W1 @ x + b1)
    return out_scale / in_scale * float(np.dot(W2[0] * (1.0 - a1 * a1), W1[:, slot]))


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


def u_slot_error(meta: np.ndarray | list[float], n: int) -> str | None:
    """What is wrong with ``u_slot = (index of u in x, u offset, u scale, y scale)``, or None.

    The index must be an integer entry of the ``n``-long regressor (a negative one
    would wrap in numpy and address another entry), the scales positive and every
    value finite (Remark 2's normalisation divides by u scale).
    """
    slot, u_offset, u_scale, y_scale = (float(v) for v in meta)
    if not all(math.isfinite(v) for v in (slot, u_offset, u_scale, y_scale)):
        return f"u_slot {list(map(float, meta))} is not finite"
    if slot != int(slot) or not 0 <= slot < n:
        return f"u_slot index {slot!r} is not an index into the {n}-entry regressor"
    if u_scale <= 0.0 or y_scale <= 0.0:
        return f"u_slot scales (u {u_scale!r}, y {y_scale!r}) must be positive"
    return None


def controller_error_gradient(eps: float | np.ndarray, jacobian: float | np.ndarray
                              ) -> float | np.ndarray:
    """``dF_c/du(k)`` for ``F_c = eps(k+1)^T eps(k+1)`` (eq 7, 11): ``-2 J^T eps(k+1)``.

    ``J = dy_hat(k+1)/du(k)``: a float for one output and input (then ``-2 eps J``),
    else the n x r matrix with ``eps`` an n-vector (the result an r-vector).
    """
    if isinstance(jacobian, np.ndarray):
        return -2.0 * (jacobian.T @ eps)
    return -2.0 * eps * jacobian


class Sensitivity:
    """Completes the identifier's regressor with u(k) and returns dy_hat(k+1)/du(k).

    Jacobian sanity gate (``gate_error_ratio`` > 0): the weights payload alone
    tells how good the identifier is. Its regressor's first entry is the
    normalised y(k), so the prediction of y(k) this block computed at k-1 from
    W(k-1), x(k-1) and u(k-1) is scored here, against the output's own change
    y(k) - y(k-1). Until the RMS of the first is below ``gate_error_ratio``
    times the RMS of the second (over ``gate_window`` samples), or until
    ``gate_timeout`` seconds, J = 0 is published: "no trusted sensitivity yet",
    which keeps the controller in its warm-up (``Controller``'s ``warmup_max``).
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> Sensitivity:
        """The block of a resolved ``sensitivity`` section (``Config.params``)."""
        return cls(SensitivityParams.of(params))

    def __init__(self, params: SensitivityParams) -> None:
        self.params = params
        self._buf: np.ndarray | None = None
        self._compiled = False
        self._views: tuple = ()
        self.gate_ratio = params.gate_error_ratio
        window = params.gate_window
        self.gate_timeout = samples_of_seconds(params.gate_timeout, params.sample_time,
                                               TIMEOUT_MIN_SAMPLES)
        self.gate_open = self.gate_ratio <= 0.0
        self._forget = 1.0 / max(1, window)
        self._count = 0
        self._min_count = window
        self._err2 = self._dy2 = 0.0
        # Dead time d: the prediction made at k-1 is of y(k+d); y(k) scores the one made
        # d+1 samples earlier, against the output's change over those d+1 samples.
        self._past: deque[tuple[float, float]] = deque(
            [(float("nan"), float("nan"))] * (params.input_delay + 1))

    def _parse(self, payload: np.ndarray, shapes: Shapes) -> tuple:
        # Views into the payload, cached while the caller reuses one buffer (the
        # in-process loop does; a node decodes a fresh buffer per message).
        if payload is self._buf and self._views:
            return self._views
        problem = weights_shapes_error(shapes)
        (h, n), _, (m, _), _, _, _ = shapes if problem is None else ((1, 1),) * 6
        if problem is None and payload.shape != (h * (n + 2) + 1 + n + 4,):
            problem = f"payload of shape {payload.shape} for blocks {shapes}"
        if problem is None:
            problem = u_slot_error(payload[-4:], n)
        if problem is not None:
            raise ValueError(f"identifier weights: {problem}")
        i = h * n
        W1 = payload[:i].reshape(h, n)
        b1 = payload[i:i + h]
        i += h
        w2 = payload[i:i + h]        # first output row of W2 (SISO)
        i += m * h + m
        self._b2 = payload[i - m:i]
        x_src = payload[i:i + n]
        meta = payload[i + n:i + n + 4]
        self._buf = payload
        slot, u_offset, u_scale, y_scale = meta.tolist()
        self._views = (W1, b1, w2, x_src, (int(slot), u_offset, u_scale, y_scale), np.empty(n),
                       np.empty(h))
        self._compiled = kernel.compiled is not None and m == 1
        return self._views

    def jacobian(self, weights_payload: np.ndarray, u: float, shapes: Shapes) -> float:
        """dy_hat(k+1)/du(k) from one identifier weights payload and u(k).

        ``shapes`` are the payload's block shapes (W1, b1, W2, b2, x, u_slot), as
        the weights message's layout carries them.

        Raises
        ------
        ValueError
            if the shapes are inconsistent or u_slot is out of its domain
            (:func:`weights_shapes_error`, :func:`u_slot_error`).
        """
        W1, b1, w2, x_src, meta, x, a1 = self._parse(weights_payload, shapes)
        # The loop reuses one payload buffer whose u_slot entries never change, so they
        # are read (and checked) once with the views.
        slot, u_offset, u_scale, y_scale = meta
        if self._compiled:
            # The same sums in one compiled call (see the kernel note of core/mlp.py).
            h, n = len(a1), len(x)
            jac, pred = kernel.compiled.payload_jacobian(weights_payload, h, n, slot,
                                                         (u - u_offset) / u_scale, x)
            if not self.gate_open:
                self._score(float(x_src[0]), pred)
                if not self.gate_open:
                    return 0.0
            return y_scale / u_scale * jac
        x[:] = x_src
        x[slot] = (u - u_offset) / u_scale
        # identifier_jacobian, in place (this runs every sample).
        np.dot(W1, x, out=a1)
        a1 += b1
        np.tanh(a1, out=a1)
        if not self.gate_open:
            # y_hat(k+1), normalised: w2 . tanh(W1 x + b1) + b2 (a1 holds tanh here).
            self._score(float(x_src[0]), float(np.dot(w2, a1)) + float(self._b2[0]))
            if not self.gate_open:
                return 0.0
        np.multiply(a1, a1, out=a1)
        np.subtract(1.0, a1, out=a1)
        a1 *= w2
        return y_scale / u_scale * float(np.dot(a1, W1[:, slot]))

    def _score(self, yn: float, pred_next: float) -> None:
        """Update the gate from y(k) and its prediction made at k-1; keep ``pred_next``.

        ``yn`` is y(k) normalised (the regressor's first entry), ``pred_next`` this
        sample's prediction of y(k+1).
        """
        pred, y_prev = self._past.popleft()
        if self._count > 0:
            err, dy = yn - pred, yn - y_prev
            if math.isfinite(err):
                self._update_gate(err * err, dy * dy)
        self._advance_gate(pred_next, yn)

    def _update_gate(self, err2: float, dy2: float) -> None:
        """The running means of the squared one-step error and the squared change."""
        f = self._forget
        self._err2 += f * (err2 - self._err2)
        self._dy2 += f * (dy2 - self._dy2)

    def _advance_gate(self, pred_next: Any, yn: Any) -> None:
        """Keep this sample's prediction; open the gate once the error is small or at timeout."""
        self._count += 1
        self._past.append((pred_next, yn))
        if ((self._count > self._min_count
             and self._err2 <= self.gate_ratio * self.gate_ratio * self._dy2)
                or 0 < self.gate_timeout <= self._count):
            self.gate_open = True


class VectorSensitivity(Sensitivity):
    """``Sensitivity`` for an identifier of n outputs and r inputs: J(k) is n x r.

    The payload's blocks are W1 (h, nx), b1 (h,), W2 (n, h), b2 (n,), x (nx,) and the
    meta block (r u slots, r u offsets, r u scales, n y scales); y_i(k) sits at entry
    i ny of x (ny = the first slot / n). The gate compares the RMS over the outputs of
    the normalised one-step error with that of the outputs' own change.
    """

    def __init__(self, params: SensitivityParams) -> None:
        super().__init__(params)
        self._past = deque([(np.array([np.nan]), np.array([np.nan]))])   # no prediction yet

    def jacobian(self, weights_payload: np.ndarray, u: np.ndarray,   # type: ignore[override]
                 shapes: Shapes) -> np.ndarray:
        """dy_hat(k+1)/du(k), n x r, from one weights payload and u(k) (r,)."""
        (h, nx), _, (n, _), _, _, (nm,) = shapes
        r = (nm - n) // 3
        i = h * nx
        W1 = weights_payload[:i].reshape(h, nx)
        b1 = weights_payload[i:i + h]
        W2 = weights_payload[i + h:i + h + n * h].reshape(n, h)
        b2 = weights_payload[i + h + n * h:i + h + n * h + n]
        j = i + h + n * h + n
        x = weights_payload[j:j + nx].copy()
        meta = weights_payload[j + nx:]
        slots = meta[:r].astype(int)
        u_offset, u_scale, y_scale = meta[r:2 * r], meta[2 * r:3 * r], meta[3 * r:]
        x[slots] = (np.asarray(u, dtype=float) - u_offset) / u_scale
        if not self.gate_open:
            yn = x[(slots[0] // n) * np.arange(n)]
            self._score_vector(yn, W2 @ np.tanh(W1 @ x + b1) + b2)
            if not self.gate_open:
                return np.zeros((n, r))
        return identifier_jacobian_matrix(W1, b1, W2, x, slots, u_scale, y_scale)

    def _score_vector(self, yn: np.ndarray, pred_next: np.ndarray) -> None:
        """``_score`` with the mean over the outputs of the squared errors and changes."""
        pred, y_prev = self._past.popleft()
        if self._count > 0 and pred.shape == yn.shape:
            err2, dy2 = float(np.mean((yn - pred) ** 2)), float(np.mean((yn - y_prev) ** 2))
            if math.isfinite(err2):
                self._update_gate(err2, dy2)
        self._advance_gate(pred_next, yn)
