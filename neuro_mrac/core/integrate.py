"""The fixed-step integrator of the continuous-time plants (``Tank``, ``QuadrupleTank``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

__all__ = ["rk4_step"]

X = TypeVar("X")  # a float or a numpy array: anything closed under + and * by a float


def rk4_step(rate: Callable[[X], X], x: X, dt: float) -> X:
    """One classical Runge-Kutta step of ``dx/dt = rate(x)`` from ``x`` over ``dt``."""
    k1 = rate(x)
    k2 = rate(x + 0.5 * dt * k1)
    k3 = rate(x + 0.5 * dt * k2)
    k4 = rate(x + dt * k3)
    return x + dt * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
