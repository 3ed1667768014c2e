"""The quadruple-tank plant (core/quadruple_tank.py) against Johansson (IEEE TCST 2000)."""

import numpy as np
import pytest

from neuro_mrac.core.config import resolve
from neuro_mrac.core.params import PlantParams
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.quadruple_tank import SETTINGS, QuadrupleTank
from neuro_mrac.core.schema import ConfigError

TS = 0.1
SETTING_NAMES = tuple(SETTINGS)
# Johansson's table of the linearisation's time constants T1..T4 (s), whole seconds.
PUBLISHED_T = {"minimum_phase": (62, 90, 23, 30), "nonminimum_phase": (63, 91, 39, 56)}
# Half a unit of the last published digit of each value (levels and the P- voltage 3.0
# have one decimal, the P+ voltage 3.15, valves and pump gains two, outlets three).
HALF_UNIT = {"h": 0.05, "gamma": 0.005, "k": 0.005, "a": 0.0005,
             "v": {"minimum_phase": 0.05, "nonminimum_phase": 0.005}}


def tank(setting: str = "minimum_phase", model: type = QuadrupleTank, **kw) -> QuadrupleTank:
    return model(PlantParams.of(resolve(
        "plant_sim", {"model": "quadruple_tank", "sample_time": TS, "qt_setting": setting,
                      **kw})))


def rate_at(setting: str, h=None, v=None, gamma=None, k=None, outlet=None) -> np.ndarray:
    """dh/dt of the model with any of the published values replaced."""
    s = SETTINGS[setting]
    model = QuadrupleTank if outlet is None else type(
        "Outlets", (QuadrupleTank,), {"OUTLET": np.asarray(outlet)})
    plant = tank(setting, model, qt_gamma=list(gamma or s.gamma), qt_k=list(k or s.k))
    return plant.rate(np.asarray(h or s.h0), np.asarray(v or s.v0))


def rounding_tolerance(setting: str) -> np.ndarray:
    """|dh_i/dt| the published rounding allows: sum over each value p of |df_i/dp| dp.

    Central differences over dp = half a unit of p's last digit, to first order.
    """
    s = SETTINGS[setting]
    values = {"h": list(s.h0), "v": list(s.v0), "gamma": list(s.gamma), "k": list(s.k),
              "outlet": list(QuadrupleTank.OUTLET)}
    tol = np.zeros(4)
    for name, vec in values.items():
        half = HALF_UNIT["a" if name == "outlet" else name]
        half = half[setting] if isinstance(half, dict) else half
        for i in range(len(vec)):
            up, down = list(vec), list(vec)
            up[i] += half
            down[i] -= half
            tol += np.abs(rate_at(setting, **{name: up}) - rate_at(setting, **{name: down})) / 2
    return tol


@pytest.mark.parametrize("setting", SETTING_NAMES)
def test_operating_point_is_an_equilibrium_to_the_published_rounding(setting):
    """at the published levels and voltages dh/dt is within what their rounding allows.

    The bound is 5.7-13.1e-3 cm/s per tank (P-), 4.5-8.9e-3 (P+); the residual is at most
    0.94 of it (P- tank 3, 7.1e-3 cm/s: with its voltage read as 3.00 rather than 3.0 it
    would not balance; the model's own rest level there is h3 = 1.63 cm).
    """
    residual = np.abs(rate_at(setting))
    tol = rounding_tolerance(setting)
    assert np.all(residual <= tol), (residual, tol)
    assert np.all(tol < 0.015)


@pytest.mark.parametrize("setting", SETTING_NAMES)
def test_exact_equilibrium_is_near_the_published_point(setting):
    """the model's exact rest levels at the setting's voltages: dh/dt = 0, within 0.2 cm."""
    s = SETTINGS[setting]
    plant = tank(setting)
    h_eq = plant.equilibrium(np.array(s.v0))
    np.testing.assert_allclose(plant.rate(h_eq, np.array(s.v0)), 0.0, atol=1e-14)
    np.testing.assert_allclose(h_eq, s.h0, atol=0.2)


@pytest.mark.parametrize("setting", SETTING_NAMES)
def test_time_constants_match_johansson(setting):
    """T_i = (A_i/a_i) sqrt(2 h_i/g) as the table gives them, in whole seconds cut down.

    The table's figures are the T of levels that round to the published ones, truncated:
    T over h_i +- 0.05 cm meets [T_pub, T_pub + 1) for every tank (rounding to the nearest
    second does not fit P-'s T3 = 23: 23.6 .. 24.2 s).
    """
    s = SETTINGS[setting]
    plant = tank(setting)
    low = plant.time_constants(np.array(s.h0) - HALF_UNIT["h"])
    high = plant.time_constants(np.array(s.h0) + HALF_UNIT["h"])
    published = np.array(PUBLISHED_T[setting], dtype=float)
    assert np.all(high >= published) and np.all(low < published + 1.0), (low, high)
    np.testing.assert_allclose(plant.time_constants(s.h0), published, atol=1.0)


def linear_step(A: np.ndarray, B: np.ndarray, du: np.ndarray, samples: int) -> np.ndarray:
    """x(k) of dx/dt = A x + B du from 0, exactly at the samples (ZOH of the step)."""
    from neuro_mrac.core.plants import expm
    n = len(A)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A * TS, B @ du * TS
    E = expm(M)
    x, out = np.zeros(n), []
    for _ in range(samples):
        x = E[:n, :n] @ x + E[:n, n]
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("setting", SETTING_NAMES)
@pytest.mark.parametrize("pump", [0, 1])
def test_small_step_follows_the_linearisation(setting, pump):
    """a 0.1 V step from rest: h - h_eq is the linear model's within 2 % of its peak.

    The linearisation error of sqrt about h^0 is ~ dh^2 / (8 h^0^2) of the flow, so the
    response's error is ~ dh_i / (4 h_i^0) of it: dh <= 0.6 cm of h >= 1.4 cm gives
    up to ~1.1 %; the bound keeps a factor ~2.
    """
    s = SETTINGS[setting]
    plant = tank(setting)
    v0 = np.array(s.v0)
    h_eq = plant.equilibrium(v0)
    plant.h = h_eq.copy()
    du = np.zeros(2)
    du[pump] = 0.1
    samples = 3000                                # 300 s, several time constants
    nonlinear = np.array([plant.step(v0 + du) for _ in range(samples)]) - h_eq[:2]
    A, B, C = plant.linearised(h_eq)
    linear = linear_step(A, B, du, samples) @ C.T
    peak = np.max(np.abs(linear))
    assert peak > 0.05
    assert np.max(np.abs(nonlinear - linear)) <= 0.02 * peak


def run(plant: QuadrupleTank, u: np.ndarray, samples: int) -> np.ndarray:
    plant.reset()
    return np.array([plant.step(u) for _ in range(samples)])


def test_rk4_substeps_converge():
    """the error against 32 sub-steps, over 30 s from P-'s point: ~16x less from 1 to 2
    sub-steps while the flows are smooth (RK4's order 4); with the pumps off, the upper
    tanks running empty (sqrt(h) is not smooth at 0), still <= 1e-6 cm at the default 4
    (measured against 64: 1 sub-step 2.4e-6 cm, 4: 4.3e-7)."""
    def errors(u: np.ndarray, substeps: tuple[int, ...]) -> list[float]:
        reference = run(tank(qt_substeps=32), u, 300)
        return [float(np.max(np.abs(run(tank(qt_substeps=n), u, 300) - reference)))
                for n in substeps]

    one, two = errors(np.array([0.5, 0.5]), (1, 2))
    assert one / two > 8.0
    default = resolve("plant_sim", {})["qt_substeps"]
    assert errors(np.zeros(2), (default,))[0] <= 1e-6


@pytest.mark.parametrize("setting, right_half_plane", [("minimum_phase", False),
                                                       ("nonminimum_phase", True)])
def test_transmission_zero_side(setting, right_half_plane):
    """det G(s) = 0 at a zero of (1+T3 s)(1+T4 s) - (1-g1)(1-g2)/(g1 g2) (eq 6-7).

    P+ (g1 + g2 < 1) has one zero in the right half plane, P- (g1 + g2 > 1) none.
    """
    s = SETTINGS[setting]
    plant = tank(setting)
    h_eq = plant.equilibrium(np.array(s.v0))
    T = plant.time_constants(h_eq)
    g1, g2 = s.gamma
    eta = (1 - g1) * (1 - g2) / (g1 * g2)
    zeros = np.roots([T[2] * T[3], T[2] + T[3], 1.0 - eta])
    assert (np.max(zeros.real) > 0) == right_half_plane
    A, B, C = plant.linearised(h_eq)
    for z in zeros:
        G = C @ np.linalg.solve(z * np.eye(4) - A, B)
        assert abs(np.linalg.det(G)) < 1e-9 * np.linalg.norm(G) ** 2


def test_pumps_and_levels_are_clipped():
    """pumps give 0 .. 10 V; a tank overflows at 20 cm and empties to 0, never below."""
    clipped = run(tank(), np.array([-5.0, 20.0]), 50)
    np.testing.assert_array_equal(clipped, run(tank(), np.array([0.0, 10.0]), 50))
    full = tank()
    levels = run(full, np.array([10.0, 10.0]), 3000)     # the lower tanks overflow
    assert np.all(levels[-1] == QuadrupleTank.HEIGHT) and np.max(full.h) == QuadrupleTank.HEIGHT
    empty = tank()
    levels = [empty.h.copy()]
    for _ in range(3000):                          # 300 s: each tank empties within 80 s
        empty.step(np.zeros(2))
        levels.append(empty.h.copy())
    assert np.min(levels) == 0.0 and np.all(empty.h == 0.0)
    assert np.all(np.isfinite(levels))


def test_vector_form_through_make_plant():
    """make_plant builds it; reset/step give (h1, h2) arrays of shape (2,), sizes declared."""
    section = resolve("plant_sim", {"model": "quadruple_tank", "sample_time": TS,
                                    "qt_setting": "nonminimum_phase"})
    plant = make_plant(section, np.random.default_rng(0))
    assert (plant.n_outputs, plant.n_inputs) == (2, 2)
    y0 = plant.reset()
    assert y0.shape == (2,) and tuple(y0) == SETTINGS["nonminimum_phase"].h0[:2]
    assert plant.step(np.array([3.15, 3.15])).shape == (2,)


def test_overrides_replace_the_setting():
    """qt_gamma, qt_k and qt_h0 win over the setting's values."""
    plant = tank(qt_gamma=[0.5, 0.5], qt_k=[3.0, 3.0], qt_h0=[5.0, 6.0, 1.0, 2.0])
    assert plant.gamma == (0.5, 0.5) and plant.k == (3.0, 3.0)
    assert tuple(plant.reset()) == (5.0, 6.0)


@pytest.mark.parametrize("kw, match", [
    ({"qt_gamma": [0.5]}, "'qt_gamma' = \\[0.5\\] must hold 2 values"),
    ({"qt_gamma": [0.5, 1.5]}, "valve fractions lie in \\[0, 1\\]"),
    ({"qt_k": [3.0, 0.0]}, "pump gains must be positive"),
    ({"qt_h0": [1.0, 2.0, 3.0]}, "'qt_h0' = .* must hold 4 values"),
    ({"qt_h0": [1.0, 2.0, 3.0, 25.0]}, "levels lie in \\[0, 20\\] cm"),
    ({"qt_setting": "p_plus"}, "'qt_setting' must be one of"),
])
def test_bad_settings_are_refused_in_one_line(kw, match):
    """a bad override is a one-line ConfigError naming the key."""
    with pytest.raises(ConfigError, match=match):
        tank(**kw)
