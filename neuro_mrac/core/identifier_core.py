"""The identifier's per-sample numbers: u(k-1) into x, the prediction scored, eq 8, the shift.

``Identifier.observe`` decides what a sample does (the first sample and the one after a
gap rebuild the regressor, dead time picks the regressor scored); its arithmetic on the
regressor and the networks runs here, over lists of floats:

- ``complete``: u(k-1) into x(k-1)'s u(k) entries (Remark 2);
- ``score``: y_hat(k) from the regressor scored, its normalised error, the divergence
  guard (a finite prediction, the weights' norm, the healthy snapshot) and one eq 8 step
  of every network on its own outputs' errors;
- ``advance``: x(k): one shift of every tap line, y(k) at the heads, u(k) entries 0;
- ``write_payload``: the weights message's W(k) and x(k) into its buffer.

This class is the reference; the compiled kernel's ``IdentifierCore`` computes the same
numbers (value for value), and the identifier runs it where it was built.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["GUARD_OK", "NON_FINITE", "RAN_AWAY", "IdentifierCore"]

Floats = Sequence[float]

# score()'s verdict of the divergence guard.
GUARD_OK = 0
NON_FINITE = 1
RAN_AWAY = 2


class IdentifierCore:
    """NNI's per-sample arithmetic for n outputs and r inputs (the compiled core's reference).

    Built from its identifier (``ident``): its sizes, Remark 2's scales, its networks (one
    input buffer), their healthy snapshots and its regressor ``x``; a new core is built
    whenever the identifier's networks or the increment choice change.
    """

    def __init__(self, ident: Any) -> None:
        self.n, self.r, self.ny, self.nu, self.nx = (ident.n, ident.r, ident.ny, ident.nu,
                                                     ident.nx)
        self.y_slots, self.u_slots = ident.y_slots, ident.u_slots
        self.y_offset, self.y_scale = ident.y_offset, ident.y_scale
        self.u_offset, self.u_scale = ident.u_offset, ident.u_scale
        self.out_scale = tuple(ident.out_scale)
        self.increment = tuple(ident.increment)
        self.nets, self.healthy = ident.nets, ident._healthy
        self.x, self.input = ident.x, ident._input
        self.learning_rate, self.momentum = ident.learning_rate, ident.momentum
        self.normalised, self.rate_delta = ident.normalised, ident.rate_delta
        self.payload, self.blocks, self.x_at = ident._payload, ident._blocks, ident._x_at
        self.last_error = [math.nan] * self.n

    def retune(self, learning_rate: float, momentum: float) -> None:
        """Eq 8's rate and momentum from the next learning step on (``ros2 param set``)."""
        self.learning_rate, self.momentum = learning_rate, momentum

    def write_payload(self) -> np.ndarray:
        """The weights payload written: every network's block (W1, b1, W2, b2), then x(k)."""
        payload = self.payload
        for net, block in zip(self.nets, self.blocks, strict=True):
            net.write_block(payload, *block)
        payload[self.x_at:self.x_at + self.nx] = self.x
        return payload

    def complete(self, u: Floats) -> None:
        """u(k-1) into x(k-1)'s u entries, normalised (Remark 2)."""
        x = self.x
        for j in range(self.r):
            x[self.u_slots[j]] = (u[j] - self.u_offset[j]) / self.u_scale[j]

    def predict(self, x: np.ndarray) -> list[float]:
        """y_hat (n floats) for a normalised regressor ``x`` (de-normalised)."""
        if x is not self.input:
            self.input[:] = x
        out: list[float] = []
        for net in self.nets:
            if net.n_out == 1:
                out.append(net.forward1())
            else:
                out.extend(net.forward().tolist())
        y_hat = []
        for i in range(self.n):
            if self.increment[i]:
                # Skip connection: y_i(k) (de-normalised) plus the scaled increment.
                y_hat.append(self.y_offset[i] + self.y_scale[i] * float(x[self.y_slots[i]])
                             + self.out_scale[i] * out[i])
            else:
                y_hat.append(self.y_offset[i] + self.y_scale[i] * out[i])
        return y_hat

    def learn(self, err: Floats) -> None:
        """One eq 8 step of every network on its normalised errors, at the last forward pass."""
        lr, mom, i = self.learning_rate, self.momentum, 0
        for net in self.nets:
            mine = list(err[i:i + net.n_out])
            i += net.n_out
            if self.normalised:
                net.nlms(mine, None, lr, self.rate_delta, mom)
            else:
                net.train_step([-2.0 * e for e in mine], lr, mom)

    def score(self, y: Floats, scored: np.ndarray | None, learning: bool, limit2: float,
              snapshot: bool) -> tuple[list[float], int, float]:
        """Score y(k) against the prediction from ``scored``, guard, learn.

        Returns (y_hat, the guard's verdict, |w|^2 where the norm was checked).

        ``scored`` is x(k-1-d) (None: none yet, under dead time: NaN predictions). While
        ``learning``: a non-finite prediction is ``NON_FINITE``; with ``limit2`` >= 0 (the
        squared weight limit, on the samples the norm is checked) weights of a larger
        norm are ``RAN_AWAY``; else, with ``snapshot``, the weights are the new healthy
        ones, and the networks take their step if the errors are finite. A verdict other
        than ``GUARD_OK`` leaves the weights as they were (the identifier then restores
        the healthy ones).
        """
        n = self.n
        y_hat = self.predict(scored) if scored is not None else [math.nan] * n
        err = [(y[i] - y_hat[i]) / self.out_scale[i] for i in range(n)]
        self.last_error = [y[i] - y_hat[i] for i in range(n)]
        verdict, norm2 = GUARD_OK, 0.0
        if scored is not None and learning:
            if not all(math.isfinite(v) for v in y_hat):
                return y_hat, NON_FINITE, norm2
            if limit2 >= 0.0:
                norm2 = sum(float(np.dot(net.params, net.params)) for net in self.nets)
                if not norm2 <= limit2:   # also catches NaN
                    return y_hat, RAN_AWAY, norm2
            if snapshot:
                for net, healthy in zip(self.nets, self.healthy, strict=True):
                    healthy[:] = net.params
            if all(math.isfinite(e) for e in err):
                self.learn(err)
        return y_hat, verdict, norm2

    def advance(self, y: Floats) -> None:
        """x(k) = [y(k), y(k-1).., u(k)=0, u(k-1)..] from x(k-1).

        One shift of every tap line (each line's oldest tap moves into the next line's head,
        overwritten), y(k) at the heads.
        """
        x = self.x
        x[1:] = x[:-1]
        for i in range(self.n):
            x[self.y_slots[i]] = (y[i] - self.y_offset[i]) / self.y_scale[i]
        for j in range(self.r):
            x[self.u_slots[j]] = 0.0
