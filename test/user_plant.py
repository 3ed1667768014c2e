"""User plants in the README's plugin form, for the generality tests.

Written as plants none of the shipped configs was tuned on, they were then used to
choose defaults (doc/results.md), so they are part of the tuning set; the holdout is
config/holdout/.

First-order plants ``y(k+1) = f(y(k), u(k))``: a saturating, input-dependent gain
(``SaturatingPlant``), an odd periodic input map (``PeriodicInputPlant``) and a cubic
input gain (``CubicGainPlant``). Named in a config as ``model: "user_plant:SaturatingPlant"``
(``test/`` on the path); ``test/data/user/`` runs each at a 1 s sample time.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class _FirstOrder:
    """``y(k+1) = f(y(k), u(k))``, resting at y0; subclasses define ``f``."""

    def __init__(self, params: dict[str, Any], rng: np.random.Generator | None = None) -> None:
        self.y0 = float(params.get("y0", 0.0))
        self.y = self.y0

    def reset(self) -> float:
        """Rest at y0."""
        self.y = self.y0
        return self.y

    def step(self, u: float) -> float:
        """One sample."""
        self.y = self.f(self.y, u)
        return self.y


class SaturatingPlant(_FirstOrder):
    """``y(k+1) = 0.6 y + 0.3 sin y + 0.5 tanh u + 0.1 u``: dy/du in [0.1, 0.6]."""

    @staticmethod
    def f(y: float, u: float) -> float:
        """The map."""
        return 0.6 * y + 0.3 * math.sin(y) + 0.5 * math.tanh(u) + 0.1 * u


class PeriodicInputPlant(_FirstOrder):
    """``y(k+1) = 0.5 y + sin u``: an odd, periodic input map (monotonic on |u| < pi/2)."""

    @staticmethod
    def f(y: float, u: float) -> float:
        """The map."""
        return 0.5 * y + math.sin(u)


class CubicGainPlant(_FirstOrder):
    """``y(k+1) = y / (1 + y^2) + u^3``: a cubic input gain (dy/du = 3 u^2, 0 at u = 0)."""

    @staticmethod
    def f(y: float, u: float) -> float:
        """The map."""
        return y / (1.0 + y * y) + u * u * u
