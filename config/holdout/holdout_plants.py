"""Plants of the holdout set (config/holdout/README.md), in the README's plugin form.

Each is ``Plant(params, rng)`` with ``reset() -> y(0)`` and ``step(u) -> y(k+1)``,
reading only the shared facts it needs from the resolved ``plant_sim`` section.
Run the set with this directory on the import path:
``PYTHONPATH=config/holdout neuro-mrac sweep config/holdout/*.yaml --seeds 0-9``.
"""

from __future__ import annotations

import math
from typing import Any


class ValveLag:
    """A quick-opening valve feeding a first-order process (Hammerstein).

    y(k+1) = 0.9 y(k) + 0.2 sqrt(u(k)), u the valve opening in [0, 1]: the static
    gain dy/du = 1/sqrt(u) is unbounded at a closed valve and ten times smaller wide
    open. Steady state y = 2 sqrt(u).
    """

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.y0 = float(params["y0"])
        self.reset()

    def reset(self) -> float:
        self.y = self.y0
        return self.y

    def step(self, u: float) -> float:
        self.y = 0.9 * self.y + 0.2 * math.sqrt(min(max(u, 0.0), 1.0))
        return self.y


class WienerLag:
    """A double-pole linear lag read through a saturating sensor (Wiener).

    x(k+1) = 1.6 x(k) - 0.64 x(k-1) + 0.04 u(k) (a double pole at 0.8, unit DC gain),
    y(k) = tanh(x(k)): the output gain falls as |y| nears 1.
    """

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.y0 = float(params["y0"])
        self.reset()

    def reset(self) -> float:
        self.x = self.x_prev = math.atanh(max(min(self.y0, 0.99), -0.99))
        return math.tanh(self.x)

    def step(self, u: float) -> float:
        self.x, self.x_prev = 1.6 * self.x - 0.64 * self.x_prev + 0.04 * u, self.x
        return math.tanh(self.x)


class Heater:
    """A heated vessel whose heating gain falls as it nears the heater's temperature.

    dT/dt = -(T - 20)/60 + u (100 - T)/600 (T in deg C, u the heater power in [0, 10]),
    integrated with 10 Euler steps per sample: bilinear in T and u, its time constant
    60 s cold and 30 s at full power. Steady state T = (200 + 100 u)/(10 + u).
    """

    SUBSTEPS = 10

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.y0 = float(params["y0"])
        self.dt = float(params["sample_time"]) / self.SUBSTEPS
        self.reset()

    def reset(self) -> float:
        self.y = self.y0
        return self.y

    def step(self, u: float) -> float:
        for _ in range(self.SUBSTEPS):
            self.y += self.dt * (-(self.y - 20.0) / 60.0 + u * (100.0 - self.y) / 600.0)
        return self.y
