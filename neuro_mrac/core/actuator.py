"""The actuator's limits: a command saturated to [u_min, u_max].

The controller clips what it sends, the controller node what it publishes and
the plant what it applies; all three use this one function, so a command is
saturated the same way wherever it is.
"""

from __future__ import annotations

__all__ = ["saturate"]


def saturate(u: float, u_min: float, u_max: float) -> float:
    """``u`` clipped to ``[u_min, u_max]`` (a NaN comes out as ``u_min``).

    Examples
    --------
    >>> saturate(12.0, -10.0, 10.0), saturate(-0.5, 0.0, 10.0), saturate(3.0, 0.0, 10.0)
    (10.0, 0.0, 3.0)
    """
    return min(u_max, max(u_min, u))
