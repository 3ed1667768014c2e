"""Suite plants whose input map is not monotonic over the actuator range.

``NonMonotonic``: ``y(k+1) = 0.95 y(k) + 0.05 sin u(k)``, u in [-4, 4] in its suite config
(``config/suite/nonmonotonic.yaml``). The gain dy(k+1)/du(k) = 0.05 cos u changes sign
at u = -pi/2 and +pi/2, between the limits, and the map at either limit gives the
opposite of what it gives near the middle (sin 4 = -0.76): a command pushed past the
peak at pi/2 drives y the wrong way, further the harder it pushes. Slow: its pole 0.95
at Ts = 0.1 s is a 2 s time constant, and its one-step gain is at most 0.05.
"""

from __future__ import annotations

import math

from neuro_mrac.core.first_order import FirstOrder

__all__ = ["NonMonotonic"]


class NonMonotonic(FirstOrder):
    """``y(k+1) = 0.95 y(k) + 0.05 sin u(k)``, resting at ``y0``."""

    POLE = 0.95

    def step(self, u: float) -> float:
        """One sample: the sine input map through the 0.95 pole."""
        self.y = self.POLE * self.y + (1.0 - self.POLE) * math.sin(u)
        return self.y
