"""The base of the plants whose only state is their output y.

Eq 23's plant and the suite's dead-zone and non-monotonic plants rest at ``y0``; each
subclass defines ``step``.
"""

from __future__ import annotations

import numpy as np

from neuro_mrac.core.params import PlantParams

__all__ = ["FirstOrder"]


class FirstOrder:
    """A plant whose state is its output y, resting at ``y0``; subclasses define ``step``."""

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        self.y0 = params.y0
        self.reset()

    def reset(self) -> float:
        """Rest at y0."""
        self.y = self.y0
        return self.y
