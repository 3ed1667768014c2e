"""Plants of the second holdout set (config/holdout2/README.md), in the README's plugin form.

Each is ``Plant(params, rng)`` with ``reset() -> y(0)`` and ``step(u) -> y(k+1)`` (the
two-output plants in the vector form: ``n_outputs``, ``n_inputs``, arrays in and out),
reading only the shared facts it needs from the resolved ``plant_sim`` section
(``sample_time``). Each integrates its continuous model with Euler sub-steps per sample.
Run the set with this directory on the import path:
``PYTHONPATH=config/holdout2 neuro-mrac sweep config/holdout2/*.yaml --seeds 0-9``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(float(x), lo), hi)


class FrictionCarriage:
    """A carriage's velocity under a motor force, with Coulomb friction and stiction.

    m dv/dt = u - b v - F(v, u): m = 1 kg, viscous b = 0.5 N s/m (a time constant of
    2 s: over a second, nearly a pure integrator), Coulomb friction Fc = 0.5 N against
    the motion; at rest the carriage sticks while |u| <= Fs = 0.8 N (stiction) and breaks
    away past it. The force u in [-2, 2] N (top speed 3 m/s), v in m/s, 20 Euler
    sub-steps per sample; a sub-step that would carry v through zero stops it there.
    """

    M, B, FC, FS, SUBSTEPS = 1.0, 0.5, 0.5, 0.8, 20

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.dt = float(params["sample_time"]) / self.SUBSTEPS
        self.reset()

    def reset(self) -> float:
        self.v = 0.0
        return self.v

    def step(self, u: float) -> float:
        u = _clip(u, -2.0, 2.0)
        for _ in range(self.SUBSTEPS):
            if self.v == 0.0 and abs(u) <= self.FS:
                continue                                  # stuck: friction holds u
            sign = math.copysign(1.0, self.v if self.v != 0.0 else u)
            v = self.v + self.dt * (u - self.B * self.v - self.FC * sign) / self.M
            self.v = 0.0 if v * sign < 0.0 else v         # friction stops, never reverses
        return self.v


class BacklashValve:
    """A flow loop whose valve stem has backlash (play) between actuator and plug.

    The plug position p follows the command u in [0, 1] only once the play of 0.06 (6 %
    of the stroke) is taken up: p = u - 0.03 sign(u - p) when |u - p| > 0.03, else p
    holds. The flow q (L/s) answers the plug with a first-order lag of 4 s: dq/dt =
    (2 p - q)/4 (2 L/s wide open), 10 Euler sub-steps per sample. Starts at rest with the
    plug at 0.
    """

    HALF_PLAY, GAIN, TAU, SUBSTEPS = 0.03, 2.0, 4.0, 10

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.dt = float(params["sample_time"]) / self.SUBSTEPS
        self.reset()

    def reset(self) -> float:
        self.p, self.q = 0.0, 0.0
        return self.q

    def step(self, u: float) -> float:
        u = _clip(u, 0.0, 1.0)
        if u - self.p > self.HALF_PLAY:
            self.p = u - self.HALF_PLAY
        elif self.p - u > self.HALF_PLAY:
            self.p = u + self.HALF_PLAY
        for _ in range(self.SUBSTEPS):
            self.q += self.dt * (self.GAIN * self.p - self.q) / self.TAU
        return self.q


def ph_of(na: float, cl: float, weak: float) -> float:
    """The pH of a solution from its charge balance, by bisection (the balance is monotonic).

    [H+] + [Na+] = [Cl-] + [OH-] + [A-], [OH-] = Kw/[H+], [A-] = weak Ka/(Ka + [H+]):
    a strong acid (Cl-), a strong base (Na+) and a weak acid of pKa 6.8 (total ``weak``),
    concentrations in mol/L, Kw = 1e-14 at 25 deg C.
    """
    ka, kw = 10.0 ** -6.8, 1e-14
    lo, hi = 0.0, 14.0
    for _ in range(50):
        ph = 0.5 * (lo + hi)
        h = 10.0 ** -ph
        if h + na - cl - kw / h - weak * ka / (ka + h) > 0.0:
            lo = ph                                       # too acid a guess: pH is higher
        else:
            hi = ph
    return 0.5 * (lo + hi)


class Neutraliser:
    """A stirred neutralisation tank, its pH measured (a titration curve after a slow lag).

    V = 10 L fed with an acid stream at 0.05 L/s (HCl 3e-3 mol/L with a weak acid buffer
    of pKa 6.8, 1e-3 mol/L) and the base u (NaOH 3e-3 mol/L) in [0, 0.1] L/s; it
    overflows at the total flow, so each concentration c obeys V dc/dt = sum(F_in c_in)
    - (0.05 + u) c (residence time 67-200 s), and the pH follows from the charge balance
    (``ph_of``): from 2.5 with no base to 10.8 at full base, steepest on either side
    of the buffer's range (pH 6-7.5). 10 Euler sub-steps per sample; starts at the steady
    state of u = 0.055 L/s (pH 6.43).
    """

    V, FA, CA, CW, CB, SUBSTEPS, U0 = 10.0, 0.05, 3e-3, 1e-3, 3e-3, 10, 0.055

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.dt = float(params["sample_time"]) / self.SUBSTEPS
        self.reset()

    def reset(self) -> float:
        f = self.FA + self.U0
        self.na, self.cl, self.weak = self.U0 * self.CB / f, self.FA * self.CA / f, \
            self.FA * self.CW / f
        return ph_of(self.na, self.cl, self.weak)

    def step(self, u: float) -> float:
        u = _clip(u, 0.0, 0.1)
        f = self.FA + u
        for _ in range(self.SUBSTEPS):
            self.na += self.dt * (u * self.CB - f * self.na) / self.V
            self.cl += self.dt * (self.FA * self.CA - f * self.cl) / self.V
            self.weak += self.dt * (self.FA * self.CW - f * self.weak) / self.V
        return ph_of(self.na, self.cl, self.weak)


class FoulingExchanger:
    """A steam heater whose heat-transfer gain falls as it fouls over the run.

    The outlet's temperature rise y (deg C over the inlet) answers the steam valve u in
    [0, 100] % with a first-order lag of 20 s: dy/dt = (g(t) 0.6 u - y)/20, the gain g
    falling linearly from 1 at t = 0 to 0.5 at t = 1200 s (held there after), t counted
    in samples of ``sample_time``. 10 Euler sub-steps per sample; starts cold (y = 0).
    """

    TAU, GAIN, DRIFT_END, SUBSTEPS = 20.0, 0.6, 1200.0, 10

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.ts = float(params["sample_time"])
        self.reset()

    def reset(self) -> float:
        self.y, self.k = 0.0, 0
        return self.y

    def step(self, u: float) -> float:
        u = _clip(u, 0.0, 100.0)
        g = 1.0 - 0.5 * min(self.k * self.ts / self.DRIFT_END, 1.0)
        dt = self.ts / self.SUBSTEPS
        for _ in range(self.SUBSTEPS):
            self.y += dt * (g * self.GAIN * u - self.y) / self.TAU
        self.k += 1
        return self.y


class EncoderMotor:
    """A DC motor's speed measured by counting encoder pulses per sample (quantised).

    The speed w (rad/s) answers the voltage u in [-12, 12] V with a first-order lag of
    0.2 s: dw/dt = (10 u - w)/0.2; the shaft angle integrates w. The encoder has 500
    counts per revolution, and the speed read is the counts gained over the last sample
    times 2 pi/(500 Ts): at Ts = 0.01 s one count is 1.26 rad/s (1 % of the 120 rad/s
    top speed), and the rounding carries from one sample to the next. 10 Euler
    sub-steps per sample; starts at rest.
    """

    TAU, GAIN, COUNTS, SUBSTEPS = 0.2, 10.0, 500, 10

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.ts = float(params["sample_time"])
        self.reset()

    def reset(self) -> float:
        self.w, self.angle, self.count = 0.0, 0.0, 0
        return 0.0

    def step(self, u: float) -> float:
        u = _clip(u, -12.0, 12.0)
        dt = self.ts / self.SUBSTEPS
        for _ in range(self.SUBSTEPS):
            self.w += dt * (self.GAIN * u - self.w) / self.TAU
            self.angle += dt * self.w
        count = math.floor(self.angle * self.COUNTS / (2.0 * math.pi))
        speed = (count - self.count) * 2.0 * math.pi / (self.COUNTS * self.ts)
        self.count = count
        return speed


class SlewValveLevel:
    """A tank level fed through a motorised valve of limited stroking speed.

    The valve position p moves toward the command u in [0, 1] at most 1/30 of its stroke
    per second (30 s from shut to open); the inflow 0.5 p L/s fills a tank of 20 L/m of
    level (cross-section 0.02 m^2) that drains through an outlet, q_out = 0.5 sqrt(h/1 m)
    L/s: dh/dt = (0.5 p - 0.5 sqrt(h))/20 (h in m, up to 1 m at a full valve; time
    constant 80 s at h = 1). 10 Euler sub-steps per sample; starts at h = 0.25 m, the
    valve at its steady 0.5.
    """

    RATE, AREA, SUBSTEPS = 1.0 / 30.0, 20.0, 10

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.dt = float(params["sample_time"]) / self.SUBSTEPS
        self.reset()

    def reset(self) -> float:
        self.p, self.h = 0.5, 0.25
        return self.h

    def step(self, u: float) -> float:
        u = _clip(u, 0.0, 1.0)
        for _ in range(self.SUBSTEPS):
            self.p += _clip(u - self.p, -self.RATE * self.dt, self.RATE * self.dt)
            self.h = max(self.h + self.dt * (0.5 * self.p - 0.5 * math.sqrt(self.h))
                         / self.AREA, 0.0)
        return self.h


class MixingTank:
    """A tank mixing hot (60 deg C) and cold (15 deg C) water: its level and temperature.

    Inputs: the hot and cold valve openings u in [0, 1] (0.2 L/s each wide open, linear
    valves); outputs: the level h (m) and the temperature T (deg C). A cross-section of
    0.02 m^2 and an outlet q_out = c sqrt(h), c = 0.2/sqrt(0.5) L/s: V = 20 h L,
    dV/dt = q_h + q_c - q_out, d(V T)/dt = 60 q_h + 15 q_c - q_out T. The tank is 1 m
    tall (it overflows above). The level answers both valves the same way, the
    temperature both in opposite ways: both outputs depend on both inputs. 10 Euler
    sub-steps per sample; starts at the steady state of u = (0.5, 0.5): h = 0.5 m, T =
    37.5 deg C.
    """

    n_outputs, n_inputs = 2, 2
    QMAX, AREA, TH, TC, SUBSTEPS = 0.2, 20.0, 60.0, 15.0, 10
    C = 0.2 / math.sqrt(0.5)

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.dt = float(params["sample_time"]) / self.SUBSTEPS
        self.reset()

    def reset(self) -> np.ndarray:
        self.h, self.t = 0.5, 37.5
        return np.array([self.h, self.t])

    def step(self, u: np.ndarray) -> np.ndarray:
        qh = self.QMAX * _clip(u[0], 0.0, 1.0)
        qc = self.QMAX * _clip(u[1], 0.0, 1.0)
        for _ in range(self.SUBSTEPS):
            vol = self.AREA * self.h
            q_out = self.C * math.sqrt(self.h)
            self.t += self.dt * (qh * (self.TH - self.t) + qc * (self.TC - self.t)) / vol
            self.h = _clip(self.h + self.dt * (qh + qc - q_out) / self.AREA, 0.01, 1.0)
        return np.array([self.h, self.t])


class ThermalPair:
    """Two heated zones that exchange heat (an extruder barrel's neighbouring zones).

    C dT_i/dt = P u_i/100 - (T_i - 25)/R - (T_i - T_j)/R12: C = 1500 J/K, heaters of
    P = 1000 W driven at u in [0, 100] % (they only heat), R = 0.25 K/W to the 25 deg C
    ambient, R12 = 0.2 K/W between the zones (time constants 375 s and 107 s). Outputs
    the two temperatures (deg C). 10 Euler sub-steps per sample; starts at ambient.
    """

    n_outputs, n_inputs = 2, 2
    C, P, R, R12, AMBIENT, SUBSTEPS = 1500.0, 1000.0, 0.25, 0.2, 25.0, 10

    def __init__(self, params: Any, rng: Any = None) -> None:
        self.dt = float(params["sample_time"]) / self.SUBSTEPS
        self.reset()

    def reset(self) -> np.ndarray:
        self.temp = np.full(2, self.AMBIENT)
        return self.temp.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        power = self.P * np.clip(np.asarray(u, dtype=float), 0.0, 100.0) / 100.0
        for _ in range(self.SUBSTEPS):
            t1, t2 = self.temp
            flow = (t1 - t2) / self.R12
            loss = (self.temp - self.AMBIENT) / self.R
            self.temp = self.temp + self.dt * (power - loss - np.array([flow, -flow])) / self.C
        return self.temp.copy()
