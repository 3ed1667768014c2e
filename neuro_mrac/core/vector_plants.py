"""Vector-form plants, and the adapter that gives a 1 x 1 plant the vector form.

The vector form (``core.plants`` describes both forms): class attributes
``n_outputs`` and ``n_inputs`` (or a ``sizes(params)`` class method where they
depend on the parameters), ``reset() -> ndarray (n,)`` and
``step(u: ndarray (r,)) -> ndarray (n,)``. The loop calls a plant with arrays
only when it declares sizes; ``as_vector`` wraps any other plant.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core.params import PlantParams

__all__ = ["DeadTime", "Decoupled", "EntryPlant", "ScalarAdapter", "ScalarView", "as_entries",
           "as_scalar", "as_vector", "declares_sizes"]


def declares_sizes(plant: Any) -> bool:
    """Whether ``plant`` is of the vector form (it declares its sizes)."""
    cls = type(plant)
    return callable(getattr(cls, "sizes", None)) or hasattr(cls, "n_outputs")


class ScalarAdapter:
    """A 1 x 1 plant (``reset() -> float``, ``step(float) -> float``) in the vector form."""

    n_outputs = 1
    n_inputs = 1

    def __init__(self, plant: Any) -> None:
        self.plant = plant

    def reset(self) -> np.ndarray:
        """y(0) as a 1-vector."""
        return np.array([float(self.plant.reset())])

    def step(self, u: np.ndarray) -> np.ndarray:
        """The wrapped plant's step with the float u(k); y(k+1) as a 1-vector."""
        return np.array([float(self.plant.step(float(u[0])))])


def as_vector(plant: Any) -> Any:
    """``plant`` itself when it declares sizes, else wrapped in a ``ScalarAdapter``."""
    return plant if declares_sizes(plant) else ScalarAdapter(plant)


class ScalarView:
    """A 1 x 1 plant of the vector form seen as a float plant (for the SISO loop)."""

    def __init__(self, plant: Any) -> None:
        self.plant = plant

    def reset(self) -> float:
        """y(0) as a float."""
        return float(np.asarray(self.plant.reset(), dtype=float).reshape(1)[0])

    def step(self, u: float) -> float:
        """The wrapped plant's step with u(k) as a 1-vector; y(k+1) as a float."""
        return float(np.asarray(self.plant.step(np.array([float(u)])),
                                dtype=float).reshape(1)[0])


def as_scalar(plant: Any) -> Any:
    """A 1 x 1 ``plant`` in the float form: itself, or its ``ScalarView`` if it declares sizes.

    The SISO loop (``core.loop``, ``plant_sim``) steps floats; a plant written in the
    vector form with n = r = 1 (``decoupled`` with one channel, say) runs there too.
    """
    return ScalarView(plant) if declares_sizes(plant) else plant


class EntryPlant:
    """Any plant as the loop steps it: u(k) and y(k+1) as lists of r and n floats.

    A plant of the float form (no sizes declared) is called with floats, exactly as it
    was written; one of the vector form with arrays of its sizes.
    """

    def __init__(self, plant: Any, n: int) -> None:
        self.plant, self.n = plant, n
        self.vector = declares_sizes(plant)

    def reset(self) -> list[float]:
        """y(0)."""
        if self.vector:
            return np.asarray(self.plant.reset(), dtype=float).reshape(self.n).tolist()
        return [float(self.plant.reset())]

    def step(self, u: list[float]) -> list[float]:
        """y(k+1) after u(k)."""
        if self.vector:
            return np.asarray(self.plant.step(np.array(u, dtype=float)),
                              dtype=float).reshape(self.n).tolist()
        return [float(self.plant.step(u[0]))]


def as_entries(plant: Any, n: int) -> EntryPlant:
    """``plant`` (float or vector form) stepped with lists of floats (``EntryPlant``)."""
    return EntryPlant(plant, n)


class DeadTime:
    """A vector plant's dead time of d whole samples (``input_delay``).

    The command u(k) acts over [k+d, k+d+1); before the start the line holds ``rest``.
    """

    def __init__(self, d: int, rest: np.ndarray) -> None:
        self.d, self.rest = d, np.asarray(rest, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Every command in the line at rest."""
        self.line: deque[np.ndarray] = deque(self.rest.copy() for _ in range(self.d))

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """u(k) enters the line; the command that acts now, u(k-d), leaves it."""
        if not self.d:
            return u
        self.line.append(np.array(u, dtype=float))
        return self.line.popleft()


class Decoupled:
    """N stable first-order plants ``y_i(k+1) = 0.9 y_i(k) + 0.1 (u_i(k-d) + c m_i(k-d))``.

    ``m_i`` is the mean of the other inputs and ``c`` = ``coupling`` (0: N independent
    loops); N = ``channels``, so n = r = N; d = ``input_delay`` samples of dead time (0
    by default). A synthetic vector plant for tests and cost curves: its one-step
    Jacobian (d = 0) is 0.1 (I + c (ones - I) / (N - 1)).
    """

    POLE = 0.9
    GAIN = 0.1

    @classmethod
    def sizes(cls, params: Mapping[str, Any]) -> tuple[int, int]:
        """(N, N)."""
        return int(params["channels"]), int(params["channels"])

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        self.channels = params.channels
        self.coupling = params.coupling
        y0 = params.y0
        self.y0 = np.full(self.channels, y0) if isinstance(y0, float) else np.asarray(y0)
        self.dead_time = DeadTime(params.input_delay, np.zeros(self.channels))
        self.reset()

    def reset(self) -> np.ndarray:
        """Rest at y0 (u = 0 in the dead-time line)."""
        self.y = self.y0.astype(float).copy()
        self.dead_time.reset()
        return self.y.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        """One sample of every copy."""
        u = self.dead_time(np.asarray(u, dtype=float))
        n = self.channels
        others = (u.sum() - u) / (n - 1) if n > 1 else np.zeros(n)
        self.y = self.POLE * self.y + self.GAIN * (u + self.coupling * others)
        return self.y.copy()
