"""The quadruple-tank process of Johansson (IEEE TCST 8(3), 2000), a 2x2 vector plant.

Two pumps fill four tanks; each pump's flow is split by a valve between a lower
tank and the upper tank diagonally across, and each upper tank drains into the
lower tank below it. Johansson's eq 1, with Torricelli outflows::

    dh1/dt = -a1/A1 sqrt(2 g h1) + a3/A1 sqrt(2 g h3) + g1 k1/A1 v1
    dh2/dt = -a2/A2 sqrt(2 g h2) + a4/A2 sqrt(2 g h4) + g2 k2/A2 v2
    dh3/dt = -a3/A3 sqrt(2 g h3) + (1 - g2) k2/A3 v2
    dh4/dt = -a4/A4 sqrt(2 g h4) + (1 - g1) k1/A4 v1

Levels h_i in cm (tanks 1, 2 the lower ones), pump voltages v_j in V, the
output y = (h1, h2) in cm, the input u = (v1, v2) in V. The constants:

    A1 = A3 = 28 cm^2, A2 = A4 = 32 cm^2    tank cross-sections
    a1 = a3 = 0.071 cm^2, a2 = a4 = 0.057 cm^2  outlet holes
    g = 981 cm/s^2

and the two settings of Johansson's Table II (valve fractions g_j, pump gains
k_j in cm^3/(V s), the operating point h^0 in cm at v^0 in V):

    minimum_phase (P-):     g = (0.70, 0.60), k = (3.33, 3.35),
                            h^0 = (12.4, 12.7, 1.8, 1.4) at v^0 = (3.0, 3.0)
    nonminimum_phase (P+):  g = (0.43, 0.34), k = (3.14, 3.29),
                            h^0 = (12.6, 13.0, 4.8, 4.9) at v^0 = (3.15, 3.15)

With g1 + g2 > 1 the linearisation's transmission zero is in the left half
plane (P-), with g1 + g2 < 1 in the right half plane (P+): Johansson eq 6-7.

Physical limits: a pump gives 0 .. 10 V (it cannot run backwards); a tank holds
0 .. 20 cm (below empty there is nothing to drain, above 20 cm it overflows and
the level stays at the rim). Within each sample the ODE is integrated by
``qt_substeps`` fixed RK4 steps, the levels clipped to the tanks after each.
With ``input_delay`` d the pumps act d samples late (a transport delay, Example 6
with ``input_delay: 1``): u(k) drives the tanks over [k+d, k+d+1), and before the
start the pumps ran at the setting's v^0.
This is the vector form of the plant protocol (``core.plants``): class sizes
``n_outputs``, ``n_inputs``; ``reset()`` and ``step(u)`` give arrays of shape (2,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from neuro_mrac.core.integrate import rk4_step
from neuro_mrac.core.params import PlantParams
from neuro_mrac.core.schema import ConfigError
from neuro_mrac.core.vector_plants import DeadTime

__all__ = ["SETTINGS", "QuadrupleTank", "Setting", "check_quadruple_tank"]


@dataclass(frozen=True)
class Setting:
    """One of Johansson's operating settings: valves, pump gains, operating point."""

    gamma: tuple[float, float]               # valve fractions g1, g2 (to the lower tanks)
    k: tuple[float, float]                   # pump gains, cm^3/(V s)
    h0: tuple[float, float, float, float]    # operating levels h1..h4, cm
    v0: tuple[float, float]                  # operating pump voltages, V


SETTINGS: dict[str, Setting] = {
    "minimum_phase": Setting((0.70, 0.60), (3.33, 3.35), (12.4, 12.7, 1.8, 1.4), (3.0, 3.0)),
    "nonminimum_phase": Setting((0.43, 0.34), (3.14, 3.29), (12.6, 13.0, 4.8, 4.9),
                                (3.15, 3.15)),
}


def check_quadruple_tank(params: PlantParams) -> None:
    """Refuse ``qt_gamma``, ``qt_k``, ``qt_h0`` overrides the model cannot run.

    Raises
    ------
    ConfigError
        An override neither empty nor of its length (2, 2, 4), a valve fraction outside
        [0, 1], a pump gain not positive, or a level outside the tanks' [0, 20] cm.
    """
    for name, value, size in (("qt_gamma", params.qt_gamma, 2), ("qt_k", params.qt_k, 2),
                              ("qt_h0", params.qt_h0, 4)):
        if value and len(value) != size:
            raise ConfigError(f"plant_sim: '{name}' = {list(value)} must hold {size} values "
                              "(or none: the setting's)")
    if not all(0.0 <= g <= 1.0 for g in params.qt_gamma):
        raise ConfigError(f"plant_sim: 'qt_gamma' = {list(params.qt_gamma)}: valve fractions "
                          "lie in [0, 1]")
    if not all(k > 0.0 for k in params.qt_k):
        raise ConfigError(f"plant_sim: 'qt_k' = {list(params.qt_k)}: pump gains must be "
                          "positive")
    if not all(0.0 <= h <= QuadrupleTank.HEIGHT for h in params.qt_h0):
        raise ConfigError(f"plant_sim: 'qt_h0' = {list(params.qt_h0)}: levels lie in "
                          f"[0, {QuadrupleTank.HEIGHT:g}] cm")


class QuadrupleTank:
    """Johansson's quadruple tank (eq 1): y = (h1, h2) cm, u = (v1, v2) V, a vector plant.

    Parameters
    ----------
    params : PlantParams
        ``qt_setting`` names the setting (``SETTINGS``); ``qt_gamma``, ``qt_k``,
        ``qt_h0`` override its valves, pump gains and initial levels when not
        empty; ``qt_substeps`` RK4 steps per ``sample_time``. ``y0`` is not read
        (y(0) = the initial h1, h2) nor ``u_min``/``u_max`` (the pumps' own 0 .. 10 V
        hold: a config states them as its actuator range).
    rng : numpy.random.Generator, optional
        Unused: the model is deterministic.

    Raises
    ------
    ConfigError
        A bad override (``check_quadruple_tank``).

    Example
    -------
    >>> from neuro_mrac.core.config import resolve
    >>> p = PlantParams.of(resolve("plant_sim", {"model": "quadruple_tank",
    ...                                          "sample_time": 0.1}))
    >>> plant = QuadrupleTank(p)
    >>> plant.reset()
    array([12.4, 12.7])
    """

    n_outputs = 2
    n_inputs = 2
    AREA = np.array([28.0, 32.0, 28.0, 32.0])         # A1..A4, cm^2
    OUTLET = np.array([0.071, 0.057, 0.071, 0.057])   # a1..a4, cm^2
    GRAVITY = 981.0                                   # cm/s^2
    HEIGHT = 20.0                                     # cm, each tank
    V_MAX = 10.0                                      # V, each pump
    # Where each tank's outflow goes: tank 3 drains into tank 1, tank 4 into tank 2.
    DRAIN = np.array([[-1.0, 0.0, 1.0, 0.0],
                      [0.0, -1.0, 0.0, 1.0],
                      [0.0, 0.0, -1.0, 0.0],
                      [0.0, 0.0, 0.0, -1.0]])

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        check_quadruple_tank(params)
        setting = SETTINGS[params.qt_setting]
        g1, g2 = params.qt_gamma or setting.gamma
        k1, k2 = params.qt_k or setting.k
        self.gamma = (g1, g2)
        self.k = (k1, k2)
        self.h0 = np.array(params.qt_h0 or setting.h0, dtype=float)
        # Pump flow into each tank, cm^3/s per V: eq 1's input terms.
        self.pumps = np.array([[g1 * k1, 0.0],
                               [0.0, g2 * k2],
                               [0.0, (1.0 - g2) * k2],
                               [(1.0 - g1) * k1, 0.0]])
        # eq 1 as dh/dt = drain @ sqrt(h) + feed @ v: each tank's outflow a_i sqrt(2 g h_i)
        # routed by DRAIN, every flow over the area of the tank it enters.
        self.drain = self.DRAIN * (self.OUTLET * np.sqrt(2.0 * self.GRAVITY)) / self.AREA[:, None]
        self.feed = self.pumps / self.AREA[:, None]
        self.substeps = params.qt_substeps
        self.dt = params.sample_time / params.qt_substeps
        self.dead_time = DeadTime(params.input_delay, np.array(setting.v0))
        self.reset()

    def reset(self) -> np.ndarray:
        """Start at the configured levels; return y(0) = (h1, h2)."""
        self.h = self.h0.copy()
        self.dead_time.reset()
        return self.h[:2].copy()

    def rate(self, h: np.ndarray, v: np.ndarray) -> np.ndarray:
        """dh/dt (cm/s) of eq 1 at levels ``h`` (4,) under pump voltages ``v`` (2,), as given."""
        return self._rate(h, self.feed @ v)

    def _rate(self, h: np.ndarray, inflow: np.ndarray) -> np.ndarray:
        # dh/dt with the pumps' part, constant over a sample, computed once
        return self.drain @ np.sqrt(np.maximum(h, 0.0)) + inflow

    def equilibrium(self, v: np.ndarray) -> np.ndarray:
        """The levels (4,) at which eq 1 rests under constant pump voltages ``v`` (2,).

        Each outflow a_i sqrt(2 g h_i) equals the tank's inflow, upper tanks first;
        levels past the rim are not clipped (the point is then outside the tanks).
        """
        inflow = self.pumps @ np.asarray(v, dtype=float)
        inflow[:2] += inflow[2:]            # the upper tanks' outflow enters the lower
        return (inflow / self.OUTLET) ** 2 / (2.0 * self.GRAVITY)

    def time_constants(self, h: np.ndarray) -> np.ndarray:
        """Johansson's T_i = (A_i / a_i) sqrt(2 h_i / g) (s) of the linearisation at ``h``."""
        return self.AREA / self.OUTLET * np.sqrt(2.0 * np.asarray(h, dtype=float)
                                                 / self.GRAVITY)

    def linearised(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C)`` of eq 1 linearised at levels ``h`` (Johansson eq 2-3), y = C x.

        x = h - h^0, u = v - v^0: dx/dt = A x + B u, exact for small deviations about
        an equilibrium (``equilibrium``).
        """
        T = self.time_constants(h)
        A = np.diag(-1.0 / T)
        A[0, 2] = self.AREA[2] / (self.AREA[0] * T[2])
        A[1, 3] = self.AREA[3] / (self.AREA[1] * T[3])
        B = self.feed.copy()
        C = np.eye(2, 4)
        return A, B, C

    def step(self, u: np.ndarray) -> np.ndarray:
        """Hold the pump voltages ``u`` (2,) for one sample; return y(k+1) = (h1, h2).

        ``u`` is clipped to the pumps' 0 .. 10 V, the levels to the tanks' 0 .. 20 cm
        after every RK4 sub-step; under dead time the pumps get u(k-d).
        """
        u = self.dead_time(np.asarray(u, dtype=float).reshape(self.n_inputs))
        v = np.clip(u, 0.0, self.V_MAX)
        h, inflow = self.h, self.feed @ v
        for _ in range(self.substeps):
            h = np.minimum(np.maximum(rk4_step(lambda x: self._rate(x, inflow), h, self.dt),
                                      0.0), self.HEIGHT)
        self.h = h
        return h[:2].copy()
