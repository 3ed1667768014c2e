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
from neuro_mrac.core.sizes import per_entry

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
    """Desired output yd(k) of a stable reference model driven by r(k), for n outputs.

    ``model``:

    - ``difference``: ``yd(k+1) = sum_i a_i yd(k-i) + sum_j b_j r(k-j)``; with
      ``switch_time >= 0`` the coefficients become ``a_after``/``b_after`` from then
      on (Example 1, eq 19-20).
    - ``static_sin``: ``yd(k) = gain sin(r(k))`` (eq 28, eq 32).
    - ``identity``: ``yd(k) = r(k)`` (Example 5: no reference model).
    - ``state_space``: ``x(k+1) = A x(k) + B r(k)``, ``yd(k) = C x(k)`` (eq 6; one output).

    Each output runs its own copy (its own state, from its own ``yd0``). Call
    ``sample(k)`` with k = 0, 1, 2, ... in order.
    """

    @classmethod
    def from_params(cls, params: Mapping[str, Any], n: int = 1) -> ReferenceModel:
        """The model of a resolved ``reference_model`` section for ``n`` outputs."""
        return cls(ReferenceParams.of(params), n)

    def __init__(self, params: ReferenceParams, n: int = 1) -> None:
        self.params = params
        self.n = n
        self.ts = params.sample_time
        self.kind = params.model
        self.k = 0
        # steps: whole n-vectors (checked at load); any other signal drives every output
        self.levels = ([list(params.levels[j:j + n]) for j in range(0, len(params.levels), n)]
                       if params.signal == "steps" else [])
        if self.kind == "state_space":
            B = np.asarray(params.ss_B, dtype=float)
            m = len(B)
            A = np.asarray(params.ss_A, dtype=float)
            C = np.asarray(params.ss_C, dtype=float)
            if A.size != m * m or C.size != m:
                raise ConfigError(f"reference_model: ss_A must be {m}x{m} and ss_C 1x{m} for "
                                  f"an ss_B of {m} entries")
            self.A, self.B, self.C = A.reshape(m, m), B, C
            self.x = np.zeros(m)
        elif self.kind == "difference":
            for key, value in (("b", params.b), ("b_after", params.b_after)):
                if not value:
                    raise ConfigError(f"reference_model: '{key}' needs at least one entry")
        depth = max(len(params.a), len(params.a_after), 1)
        rdepth = max(len(params.b), len(params.b_after), 1)
        # per output: yd(k), yd(k-1), ...; r(k), r(k-1), ...
        self.yd_hist = [[y0] * depth for y0 in per_entry(params.yd0, n)]
        self.r_hist = [[0.0] * rdepth for _ in range(n)]
        self._r = self._input(0.0)       # r(k) of the next sample
        self.yd = (self._output(self._r) if self.kind != "difference"
                   else [hist[0] for hist in self.yd_hist])

    def _input(self, t: float) -> list[float]:
        """r(t) of every output."""
        if self.levels:
            return list(self.levels[int(t / self.params.step_period + 1e-9)
                                    % len(self.levels)])
        return [reference_input(self.params, t)] * self.n

    def _output(self, r: list[float]) -> list[float]:
        """The yd of a static model (static_sin, identity) for the reference r; state_space's."""
        if self.kind == "static_sin":
            return [self.params.gain * math.sin(v) for v in r]
        if self.kind == "identity":
            return list(r)
        return [float(self.C @ self.x)]

    def _coefficients(self, k: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Eq 19 before ``switch_time``, eq 20 from then on."""
        p = self.params
        if 0.0 <= p.switch_time <= k * self.ts:
            return p.a_after, p.b_after
        return p.a, p.b

    def sample(self, k: int) -> tuple[list[float], list[float], list[float]]:
        """``(r(k), yd(k), yd(k+1))``, n floats each, for the next sample index.

        ``k`` must equal the count of samples so far.
        """
        if k != self.k:
            raise ValueError(f"reference sample {k} requested, expected {self.k}")
        r = self._r
        yd = self.yd
        if self.kind == "difference":
            a, b = self._coefficients(k)
            yd_next = []
            for i in range(self.n):
                r_hist, yd_hist = self.r_hist[i], self.yd_hist[i]
                r_hist.insert(0, r[i])
                r_hist.pop()
                # Left to right, as sum() would: the same rounding in every process.
                acc = 0.0
                for ai, yi in zip(a, yd_hist, strict=False):
                    acc += ai * yi
                acc_r = 0.0
                for bj, rj in zip(b, r_hist, strict=False):
                    acc_r += bj * rj
                yd_hist.insert(0, acc + acc_r)
                yd_hist.pop()
                yd_next.append(acc + acc_r)
        self._r = self._input((k + 1) * self.ts)
        if self.kind == "state_space":
            self.x = self.A @ self.x + self.B * r[0]
            yd_next = [float(self.C @ self.x)]
        elif self.kind != "difference":
            yd_next = self._output(self._r)
        self.yd = yd_next
        self.k += 1
        return r, yd, yd_next
