"""Reference inputs r(t) and reference models producing the desired output yd.

The reference model is driven by k alone (it does not see y), so the
reference-model node can run a sample ahead of the plant.

For a plant of n > 1 outputs there is one reference per output: r, yd, yd(k+1)
are n-vectors and each output goes through its own copy of the model (the same
coefficients, its own state, starting at its own ``yd0``). ``steps`` takes
``levels`` as n-vectors one after the other (level j of output i at index
j n + i, a flat list as a ROS parameter must be); ``sin``, ``example3`` and
``example4`` give every output the same r(t).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core.params import ReferenceParams
from neuro_mrac.core.schema import ConfigError
from neuro_mrac.core.sizes import entries

__all__ = ["ReferenceModel", "reference_input"]


def reference_input(params: ReferenceParams, t: float) -> float:
    """r(t) for the configured ``signal``.

    ``sin``: ``amplitude sin(frequency t)`` (Examples 1-2); ``example3``:
    ``0.5 (0.5 sin t + cos 0.2t)`` (eq 27); ``example4``: ``0.5 sin t + cos 0.2t``
    (eq 31); ``steps``: ``levels`` in turn, each for ``step_period`` seconds.
    """
    signal = params.signal
    if signal == "sin":
        return params.amplitude * math.sin(params.frequency * t)
    if signal == "example3":
        return 0.5 * (0.5 * math.sin(t) + math.cos(0.2 * t))
    if signal == "example4":
        return 0.5 * math.sin(t) + math.cos(0.2 * t)
    levels = params.levels
    return levels[int(t / params.step_period + 1e-9) % len(levels)]


class ReferenceModel:
    """Desired output yd(k) of a stable reference model driven by r(k).

    ``model``:

    - ``difference``: ``yd(k+1) = sum_i a_i yd(k-i) + sum_j b_j r(k-j)``; with
      ``switch_time >= 0`` the coefficients become ``a_after``/``b_after`` from then
      on (Example 1, eq 19-20).
    - ``static_sin``: ``yd(k) = gain sin(r(k))`` (eq 28, eq 32).
    - ``identity``: ``yd(k) = r(k)`` (Example 5: no reference model).
    - ``state_space``: ``x(k+1) = A x(k) + B r(k)``, ``yd(k) = C x(k)`` (eq 6).

    Call ``sample(k)`` with k = 0, 1, 2, ... in order.
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any], n: int = 1) -> ReferenceModel:
        """The model of a resolved ``reference_model`` section for ``n`` outputs."""
        return cls(ReferenceParams.of(params), n)

    def __init__(self, params: ReferenceParams, n: int = 1) -> None:
        self.params = params
        self.n = n
        if n > 1:
            self._init_vector(params, n)
            return
        self.ts = params.sample_time
        self.kind = params.model
        self.k = 0
        if self.kind == "state_space":
            B = np.asarray(params.ss_B, dtype=float)
            n = len(B)
            A = np.asarray(params.ss_A, dtype=float)
            C = np.asarray(params.ss_C, dtype=float)
            if A.size != n * n or C.size != n:
                raise ConfigError(f"reference_model: ss_A must be {n}x{n} and ss_C 1x{n} for "
                                  f"an ss_B of {n} entries")
            self.A, self.B, self.C = A.reshape(n, n), B, C
            self.x = np.zeros(n)
        elif self.kind == "difference":
            for key, value in (("b", params.b), ("b_after", params.b_after)):
                if not value:
                    raise ConfigError(f"reference_model: '{key}' needs at least one entry")
            depth = max(len(params.a), len(params.a_after))
            rdepth = max(len(params.b), len(params.b_after))
            self.yd_hist = [params.yd0] * max(depth, 1)   # yd(k), yd(k-1), ...
            self.r_hist = [0.0] * max(rdepth, 1)   # r(k), r(k-1), ...
        self.yd = self._output_at(0)
        self.r_next = reference_input(params, 0.0)

    def _output_at(self, k: int) -> float:
        if self.kind == "static_sin":
            return self.params.gain * math.sin(reference_input(self.params, k * self.ts))
        if self.kind == "identity":
            return reference_input(self.params, k * self.ts)
        if self.kind == "state_space":
            return float(self.C @ self.x)
        return self.yd_hist[0]

    def _coefficients(self, k: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Eq 19 before ``switch_time``, eq 20 from then on."""
        p = self.params
        if 0.0 <= p.switch_time <= k * self.ts:
            return p.a_after, p.b_after
        return p.a, p.b

    def _init_vector(self, params: ReferenceParams, n: int) -> None:
        """The n-output model: one copy of the scalar model per output."""
        self.ts, self.kind, self.k = params.sample_time, params.model, 0
        # steps: whole n-vectors (checked at load); any other signal drives every output
        self.levels = (np.asarray(params.levels, dtype=float).reshape(-1, n)
                       if params.signal == "steps" else np.zeros((0, n)))
        depth = max(len(params.a), len(params.a_after), 1)
        rdepth = max(len(params.b), len(params.b_after), 1)
        yd0 = entries(params.yd0, n)
        self.yd_hist = [yd0.copy() for _ in range(depth)]
        self.r_hist = [np.zeros(n) for _ in range(rdepth)]
        self.yd = self._vector_output(0) if self.kind != "difference" else yd0.copy()

    def _vector_input(self, t: float) -> np.ndarray:
        if self.params.signal == "steps":
            step = int(t / self.params.step_period + 1e-9) % len(self.levels)
            return self.levels[step].copy()
        return np.full(self.n, reference_input(self.params, t))

    def _vector_output(self, k: int) -> np.ndarray:
        r = self._vector_input(k * self.ts)
        return self.params.gain * np.sin(r) if self.kind == "static_sin" else r

    def _sample_vector(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self._vector_input(k * self.ts)
        yd = self.yd
        if self.kind == "difference":
            a, b = self._coefficients(k)
            self.r_hist.insert(0, r)
            self.r_hist.pop()
            yd_next = np.zeros(self.n)
            for ai, yi in zip(a, self.yd_hist, strict=False):
                yd_next += ai * yi
            for bj, rj in zip(b, self.r_hist, strict=False):
                yd_next += bj * rj
            self.yd_hist.insert(0, yd_next)
            self.yd_hist.pop()
        else:
            yd_next = self._vector_output(k + 1)
        self.yd = yd_next
        self.k += 1
        return r, yd, yd_next

    def sample(self, k: int) -> tuple[Any, Any, Any]:
        """``(r(k), yd(k), yd(k+1))`` for the next sample index (must equal the count so far).

        Floats for one output, n-vectors for n.
        """
        if k != self.k:
            raise ValueError(f"reference sample {k} requested, expected {self.k}")
        if self.n > 1:
            return self._sample_vector(k)
        r = reference_input(self.params, k * self.ts)
        yd = self.yd
        if self.kind == "difference":
            a, b = self._coefficients(k)
            r_hist, yd_hist = self.r_hist, self.yd_hist
            r_hist.insert(0, r)
            r_hist.pop()
            # Left to right, as sum() would: the same rounding in every process.
            acc = 0.0
            for ai, yi in zip(a, yd_hist, strict=False):
                acc += ai * yi
            acc_r = 0.0
            for bj, rj in zip(b, r_hist, strict=False):
                acc_r += bj * rj
            yd_next = acc + acc_r
            yd_hist.insert(0, yd_next)
            yd_hist.pop()
        elif self.kind == "state_space":
            self.x = self.A @ self.x + self.B * r
            yd_next = float(self.C @ self.x)
        else:
            yd_next = self._output_at(k + 1)
        self.yd = yd_next
        self.k += 1
        return r, yd, yd_next
