"""Plant models of the paper's examples, and the interface a user plant implements.

A plant is anything with this shape (see ``Plant``)::

    class MyPlant:
        def __init__(self, params: dict, rng: numpy.random.Generator): ...
        def reset(self) -> float:          # y(0)
        def step(self, u: float) -> float:  # apply u(k) over [k, k+1), return y(k+1)

``params`` is the resolved ``plant_sim`` section (``sample_time``, ``y0``,
``u_min``, ``u_max``, ...). ``rng`` is the plant's own disturbance generator,
seeded from the experiment seed. Name it in a config as
``model: "package.module:MyPlant"``. The built-in plants below implement the
same interface, built from the section as a typed record (``PlantParams``).

That is the 1 x 1 form. The vector form, for n outputs and r inputs (sizes as
python-control names them): class attributes ``n_outputs``, ``n_inputs`` (or a
class method ``sizes(params) -> (n, r)``), ``reset() -> ndarray (n,)`` and
``step(u: ndarray (r,)) -> ndarray (n,)``; see ``core.vector_plants``
(``decoupled``) and ``core.quadruple_tank``.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from neuro_mrac.core.first_order import FirstOrder
from neuro_mrac.core.input_maps import NonMonotonic
from neuro_mrac.core.integrate import rk4_step
from neuro_mrac.core.params import PlantParams
from neuro_mrac.core.quadruple_tank import QuadrupleTank
from neuro_mrac.core.schema import PLANT_MODELS, SCHEMA, ConfigError
from neuro_mrac.core.vector_plants import Decoupled

__all__ = [
    "BUILT_IN", "LTI", "BandLimitedNoise", "DeadZone", "Delay", "Example1", "Example2",
    "Example3", "GainDrop", "Oscillator", "Plant", "Tank", "TwoTank",
    "TwoTankRig", "check_lti", "dead_zone", "example3_f", "expm", "import_class",
    "load_plant_class", "make_plant", "plant_params", "pump_flow", "zoh_discretize",
]


@runtime_checkable
class Plant(Protocol):
    """The plant interface: ``reset() -> y(0)`` and ``step(u(k)) -> y(k+1)``."""

    def reset(self) -> float:
        """Return the initial output y(0) and clear any internal state."""
        ...

    def step(self, u: float) -> float:
        """Apply ``u`` over one sample and return the next output."""
        ...


class Example1:
    """Eq 17-18: ``y(k+1) = y(k) y(k-1) (y(k) + 2.5) / (1 + y(k)^2 + y(k-1)^2) + u(k)``."""

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        self.y0 = params.y0
        self.reset()

    def reset(self) -> float:
        """Rest at y0."""
        self.y, self.y1 = self.y0, self.y0
        return self.y

    def step(self, u: float) -> float:
        """One sample of eq 18."""
        y, y1 = self.y, self.y1
        y_next = y * y1 * (y + 2.5) / (1.0 + y * y + y1 * y1) + u
        self.y, self.y1 = y_next, y
        return y_next


class Example2(FirstOrder):
    """Eq 23: ``y(k+1) = y(k) / (1 + y(k)^2) + (0.2 u(k))^3`` (input enters non-linearly)."""

    def step(self, u: float) -> float:
        """One sample of eq 23."""
        v = 0.2 * u
        self.y = self.y / (1.0 + self.y * self.y) + v * v * v
        return self.y


def example3_f(x1: float, x2: float, x3: float, x4: float, x5: float) -> float:
    """Eq 26: ``f = (x1 x2 x3 x5 (x3 - 1) + x4) / (1 + x2^2 + x3^2)``."""
    return (x1 * x2 * x3 * x5 * (x3 - 1.0) + x4) / (1.0 + x2 * x2 + x3 * x3)


class Example3:
    """Eq 25-26: ``y(k+1) = f(y(k), y(k-1), y(k-2), u(k), u(k-1)) + D``.

    ``D ~ U(-a, a)`` is redrawn every ``disturbance_period`` seconds (the paper:
    a = 0.3, every 3 s), from the plant's own generator.
    """

    def __init__(self, params: PlantParams, rng: np.random.Generator) -> None:
        self.y0 = params.y0
        self.amplitude = params.disturbance_amplitude
        self.redraw_every = max(1, int(round(params.disturbance_period / params.sample_time)))
        self.rng = rng
        self.reset()

    def reset(self) -> float:
        """Rest at y0 with no disturbance drawn yet."""
        self.y = [self.y0, self.y0, self.y0]
        self.u1 = 0.0
        self.k = 0
        self.d = 0.0
        return self.y0

    def step(self, u: float) -> float:
        """One sample of eq 25."""
        if self.k % self.redraw_every == 0 and self.amplitude > 0.0:
            self.d = float(self.rng.uniform(-self.amplitude, self.amplitude))
        y0, y1, y2 = self.y
        y_next = example3_f(y0, y1, y2, u, self.u1) + self.d
        self.y = [y_next, y0, y1]
        self.u1 = u
        self.k += 1
        return y_next


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small matrices)."""
    norm = np.linalg.norm(M, np.inf)
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    A = M / (2.0 ** s)
    E = np.eye(len(M))
    term = np.eye(len(M))
    for n in range(1, 20):
        term = term @ A / n
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def zoh_discretize(num: Sequence[float], den: Sequence[float], sample_time: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Zero-order-hold discretisation of a strictly proper or proper SISO ``G(s)``.

    Returns ``(Ad, Bd, C, D)`` of ``x(k+1) = Ad x(k) + Bd u(k)``, ``y = C x + D u``,
    from the controllable canonical form, with ``[Ad Bd; 0 1] = expm([A B; 0 0] Ts)``.
    """
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    if len(den) < 2:
        raise ConfigError("plant_sim: 'lti_den' must have degree >= 1")
    if len(num) > len(den):
        raise ConfigError("plant_sim: 'lti_num' must not have a higher degree than 'lti_den'")
    num, den = num / den[0], den / den[0]
    n = len(den) - 1
    num = np.concatenate([np.zeros(n + 1 - len(num)), num])
    D = num[0]
    c = num[1:] - D * den[1:]                 # strictly proper remainder
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = c.reshape(1, n)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * sample_time
    M[:n, n:] = B * sample_time
    E = expm(M)
    return E[:n, :n], E[:n, n:], C, float(D)


def check_lti(num: Sequence[float], den: Sequence[float], y0: float) -> None:
    """Refuse an ``lti`` plant ``G(s) = num/den`` starting at ``y0`` the loop cannot run.

    Raises
    ------
    ConfigError
        ``lti_den`` of degree 0, ``lti_num`` zero or of a degree not below
        ``lti_den``'s (biproper: y(k) = C x(k) + D u(k) would need u(k) before y(k) is
        published, while the plant contract gives u(k) only after y(k)), or ``y0`` not 0
        (the plant starts at rest, where y(0) = 0).
    """
    given = (list(num), list(den))
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    if len(den) < 2:
        raise ConfigError("'lti_den' must have degree >= 1")
    if len(num) == 0:
        raise ConfigError("'lti_num' is zero: the output would never move")
    if len(num) >= len(den):
        raise ConfigError(f"G(s) = {given[0]}/{given[1]} is not "
                          "strictly proper: y(k) would depend on u(k), which a plant only "
                          "receives after publishing y(k); lti_num needs a lower degree than "
                          "lti_den")
    if y0 != 0.0:
        raise ConfigError(f"'y0' = {y0:g}: an lti plant starts at rest, y(0) = 0")


class LTI:
    """A continuous, strictly proper SISO transfer function ``lti_num/lti_den``, ZOH at Ts.

    Example 4 of the paper is ``G(s) = 2s / (s^2 - 1)``: unstable (pole at +1).
    """

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        check_lti(params.lti_num, params.lti_den, params.y0)
        self.Ad, self.Bd, self.C, self.D = zoh_discretize(
            params.lti_num, params.lti_den, params.sample_time)
        self.Bd = self.Bd[:, 0]
        self.C = self.C[0]
        self.reset()

    def reset(self) -> float:
        """Zero state (y(0) = 0: the output of the canonical form at rest)."""
        self.x = np.zeros(len(self.Ad))
        return float(self.C @ self.x)

    def step(self, u: float) -> float:
        """Hold ``u`` for one sample."""
        self.x = self.Ad @ self.x + self.Bd * u
        return float(self.C @ self.x + self.D * u)


def pump_flow(u: float) -> float:
    """Eq 35: combined pump map fp(u), volume change per sample (gallons).

    Continuous, with matching slopes at both break points (u = -0.05 and 0).
    """
    if u < -0.05:
        return 0.0333 * math.tanh(8.5 * (u + 0.045)) - 0.0056
    if u < 0.0:
        v = 1.68 * u - 1.42e-4
        return -v * v + 6.63e-5
    return 0.0488 * (math.tanh(3.6 * u - 3.3) / 2.0 + 0.5)


class BandLimitedNoise:
    """White noise of a given std, held constant for ``hold`` samples (band-limited)."""

    def __init__(self, std: float, hold: int, rng: np.random.Generator) -> None:
        self.std, self.hold, self.rng = std, max(1, hold), rng
        self.k, self.value = 0, 0.0

    def __call__(self) -> float:
        """The noise value of this sample."""
        if self.std > 0.0 and self.k % self.hold == 0:
            self.value = float(self.rng.normal(0.0, self.std))
        self.k += 1
        return self.value


class TwoTank:
    """Two-tank volume process, eq 34: ``L(k+1) = L(k) + fp(u(k))``.

    With ``noise_input``/``noise_output`` > 0 it is the noisy model, eq 37-38:
    ``L(k+1) = L(k) + fp(u(k)(1 + D1)) + D2``, D1 = 0 when u = 0.
    """

    def __init__(self, params: PlantParams, rng: np.random.Generator) -> None:
        self.y0 = params.y0
        hold = int(round(params.noise_hold / params.sample_time))
        self.d1 = BandLimitedNoise(params.noise_input, hold, rng)
        self.d2 = BandLimitedNoise(params.noise_output, hold, rng)
        self.reset()

    def reset(self) -> float:
        """Start at volume y0."""
        self.level = self.y0
        return self.level

    def flow(self, u: float) -> float:
        """Volume change over one sample for command u."""
        d1 = self.d1()
        return pump_flow(u * (1.0 + d1) if u != 0.0 else 0.0)

    def step(self, u: float) -> float:
        """One sample of eq 34 (eq 37 with noise)."""
        self.level = self.level + self.flow(u) + self.d2()
        return self.level


class TwoTankRig(TwoTank):
    """The rig as section 5.5.1 describes it, harsher than eq 35.

    The DC pump gives nothing below ``dead_band`` volts, and above it follows eq 35's
    upper branch; the AC pump runs at full power for any negative u; the fill tank
    holds between 0 and ``capacity`` gallons. Noise as in the noisy model.
    """

    def __init__(self, params: PlantParams, rng: np.random.Generator) -> None:
        self.capacity = params.capacity
        self.dead_band = params.dead_band
        self.full_drain = pump_flow(params.u_min)
        super().__init__(params, rng)

    def flow(self, u: float) -> float:
        """DC pump with dead band, on/off AC pump."""
        d1 = self.d1()
        if u < 0.0:
            return self.full_drain * (1.0 + d1)
        if u < self.dead_band:
            return 0.0
        return pump_flow(u * (1.0 + d1))

    def step(self, u: float) -> float:
        """One sample; the volume is clamped to the tank, D2 is measurement noise only."""
        self.level = min(self.capacity, max(0.0, self.level + self.flow(u)))
        return self.level + self.d2()


# --------------------------------------------------------------- the public suite
# Plants none of the paper's examples is: config/suite/ runs each with the default
# learning configuration (doc/results.md).

class Tank:
    """One tank of a quadruple-tank rig (Torricelli): ``A dh/dt = k u - a sqrt(2 g h)``.

    A = 28 cm^2, a = 0.071 cm^2, k = 3.33 cm^3/(V s), g = 981 cm/s^2; the level is
    held in [0, height] (it cannot hold less than nothing or more than its height),
    the pump only fills (u < 0 gives no flow). The ODE is integrated over each sample
    by ``substeps`` fixed RK4 steps.
    """

    AREA, OUTLET, PUMP_GAIN, GRAVITY, HEIGHT = 28.0, 0.071, 3.33, 981.0, 20.0

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None,
                 substeps: int = 10) -> None:
        self.y0 = params.y0
        self.dt = params.sample_time / substeps
        self.substeps = substeps
        self.reset()

    def reset(self) -> float:
        """Start at y0 (cm)."""
        self.h = min(self.HEIGHT, max(0.0, self.y0))
        return self.h

    def rate(self, h: float, u: float) -> float:
        """dh/dt (cm/s) at level h under pump voltage u."""
        out = self.OUTLET * math.sqrt(2.0 * self.GRAVITY * max(h, 0.0))
        return (self.PUMP_GAIN * max(u, 0.0) - out) / self.AREA

    def step(self, u: float) -> float:
        """Hold u for one sample (RK4 sub-steps), level clamped to the tank."""
        h = self.h
        for _ in range(self.substeps):
            h = min(self.HEIGHT, max(0.0, rk4_step(lambda x: self.rate(x, u), h, self.dt)))
        self.h = h
        return h


class Oscillator(LTI):
    """A lightly damped second-order plant ``G(s) = 4 / (s^2 + 0.4 s + 4)``, ZOH at Ts."""

    NUM, DEN = (4.0,), (1.0, 0.4, 4.0)

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        super().__init__(dataclasses.replace(params, lti_num=self.NUM, lti_den=self.DEN), rng)


def dead_zone(u: float, width: float = 0.3) -> float:
    """``dz(u) = sign(u) max(|u| - width, 0)``."""
    return math.copysign(max(abs(u) - width, 0.0), u)


class DeadZone(FirstOrder):
    """``y(k+1) = 0.8 y(k) + 0.4 dz(u(k))``, dz a dead zone of half-width 0.3."""

    def step(self, u: float) -> float:
        """One sample."""
        self.y = 0.8 * self.y + 0.4 * dead_zone(u)
        return self.y


class GainDrop:
    """``y(k+1) = 0.5 y(k) + g tanh(u(k))``, g = 1 for the first half of the run, 0.3 after."""

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        self.y0 = params.y0
        self.half = int(round(params.duration / params.sample_time)) // 2
        self.reset()

    def reset(self) -> float:
        """Rest at y0, full gain."""
        self.y, self.k = self.y0, 0
        return self.y

    def gain(self, k: int) -> float:
        """The gain g of sample k."""
        return 1.0 if k < self.half else 0.3

    def step(self, u: float) -> float:
        """One sample; y(k+1) uses the gain of sample k."""
        self.y = 0.5 * self.y + self.gain(self.k) * math.tanh(u)
        self.k += 1
        return self.y


class Delay:
    """``y(k+1) = 0.9 y(k) + 0.2 u(k-d)``, d = ``input_delay`` whole samples of dead time."""

    def __init__(self, params: PlantParams, rng: np.random.Generator | None = None) -> None:
        self.y0 = params.y0
        self.d = params.input_delay
        self.reset()

    def reset(self) -> float:
        """Rest at y0 with u = 0 in the dead-time line."""
        self.y = self.y0
        self.line = [0.0] * self.d      # u(k-1) .. u(k-d)
        return self.y

    def step(self, u: float) -> float:
        """One sample: u(k) enters the line, u(k-d) acts."""
        self.line.insert(0, u)
        acting = self.line.pop()
        self.y = 0.9 * self.y + 0.2 * acting
        return self.y


# two_tank and two_tank_noisy are one model, eq 34 with eq 37-38's D1 and D2 (noise_input,
# noise_output; 0 by default, when it is eq 34 exactly): the two names are the paper's two
# experiments (section 5.5), so a config says which one it reproduces; the noise it states
# is what makes the difference.
BUILT_IN: dict[str, type] = {
    "example1": Example1, "example2": Example2, "example3": Example3, "lti": LTI,
    "two_tank": TwoTank, "two_tank_noisy": TwoTank, "two_tank_rig": TwoTankRig,
    "tank": Tank, "oscillator": Oscillator, "deadzone": DeadZone, "gain_drop": GainDrop,
    "delay": Delay, "decoupled": Decoupled, "quadruple_tank": QuadrupleTank,
    "nonmonotonic": NonMonotonic,
}
assert set(BUILT_IN) == set(PLANT_MODELS)


def import_class(target: str, where: str, what: str, error: type[Exception]) -> type:
    """The class a ``package.module:Class`` reference names (``error`` says what is wrong)."""
    module_name, _, cls_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise error(f"{where}cannot import {what} {module_name!r}: {exc}") from None
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise error(f"{where}module {module_name!r} has no class {cls_name!r}")
    return cls


def load_plant_class(model: str) -> type:
    """The plant class for a built-in name or a ``package.module:Class`` reference."""
    if model in BUILT_IN:
        return BUILT_IN[model]
    if ":" not in model:
        raise ConfigError(f"plant_sim: 'model' = {model!r} is neither a built-in plant "
                          f"({', '.join(BUILT_IN)}) nor 'package.module:Class'")
    cls = import_class(model, "plant_sim: ", "plant module", ConfigError)
    if not (callable(getattr(cls, "reset", None)) and callable(getattr(cls, "step", None))):
        raise ConfigError(f"plant_sim: {model!r} lacks reset() and step(u)")
    return cls


def plant_params(params: Mapping[str, Any]) -> PlantParams:
    """A built-in plant's record of a section: its ``plant_sim`` keys, SCHEMA's for the rest.

    The resolved ``plant_sim`` section has every key. A device driver that wraps a model
    (doc/hardware.md) passes its ``plant_hw`` section, whose shared values (sample time,
    actuator range, seed) the model then reads, and SCHEMA's defaults stand for the
    plant_sim keys it lacks.
    """
    spec = SCHEMA["plant_sim"]
    return PlantParams.of({k: params[k] if k in params else p.default
                           for k, p in spec.items()})


def make_plant(params: Mapping[str, Any], rng: np.random.Generator) -> Plant:
    """Build the plant named by ``params['model']`` (a user plant gets ``params`` as given)."""
    cls = load_plant_class(params["model"])
    if params["model"] in BUILT_IN:
        return cls(plant_params(params), rng)
    return cls(params, rng)
