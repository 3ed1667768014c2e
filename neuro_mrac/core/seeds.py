"""One seeded generator per purpose, so changing one never shifts another.

Every node builds its own generators from the experiment seed, exactly as the
in-process loop does, which is what makes a distributed run reproduce it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CONTROLLER_WEIGHTS", "DISTURBANCE", "EXCITATION", "IDENTIFIER_WEIGHTS", "generator"]

IDENTIFIER_WEIGHTS = 1
CONTROLLER_WEIGHTS = 2
EXCITATION = 3
DISTURBANCE = 4


def generator(seed: int, purpose: int) -> np.random.Generator:
    """The generator for ``purpose`` (one of the constants above) under ``seed``."""
    return np.random.default_rng([int(seed), int(purpose)])
