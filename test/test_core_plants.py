import math

import numpy as np
import pytest

from neuro_mrac.core import plants
from neuro_mrac.core.config import resolve
from neuro_mrac.core.input_maps import NonMonotonic
from neuro_mrac.core.params import PlantParams
from neuro_mrac.core.schema import ConfigError


def params(**kw) -> PlantParams:
    return PlantParams.of(resolve("plant_sim", kw))


def test_example1_by_hand():
    """eq 18 from y(k)=0.5, y(k-1)=0.2 with u=0.3."""
    p = plants.Example1(params(model="example1"))
    p.y, p.y1 = 0.5, 0.2
    expected = 0.5 * 0.2 * (0.5 + 2.5) / (1 + 0.25 + 0.04) + 0.3
    assert p.step(0.3) == pytest.approx(expected, rel=1e-15)
    assert p.y1 == 0.5


def test_example2_by_hand():
    """eq 23: y/(1+y^2) + (0.2u)^3."""
    p = plants.Example2(params(model="example2", y0=0.5))
    assert p.step(2.0) == pytest.approx(0.5 / 1.25 + 0.4 ** 3, rel=1e-15)


def test_example3_f_by_hand():
    """eq 26 at a hand-picked point."""
    x = (0.3, -0.2, 0.5, 0.7, -0.4)
    expected = (0.3 * -0.2 * 0.5 * -0.4 * (0.5 - 1) + 0.7) / (1 + 0.04 + 0.25)
    assert plants.example3_f(*x) == pytest.approx(expected, rel=1e-15)


def test_example3_disturbance_is_held_for_its_period():
    """D is redrawn every disturbance_period and stays within +-amplitude."""
    p = plants.Example3(params(model="example3", disturbance_amplitude=0.3,
                               disturbance_period=0.003), np.random.default_rng(0))
    ds = []
    for _ in range(9):
        p.step(0.0)
        ds.append(p.d)
    assert ds[0] == ds[1] == ds[2] and ds[3] == ds[4] == ds[5] and ds[0] != ds[3]
    assert all(abs(d) <= 0.3 for d in ds)


def test_pump_map_is_continuous_with_matching_slopes():
    """eq 35 is continuous at u=-0.05 and u=0 and its slopes match there.

    The paper prints its coefficients to three digits, so both hold to that
    precision (0.5 %), not to machine precision.
    """
    h = 1e-9
    for u0 in (-0.05, 0.0):
        left, right = plants.pump_flow(u0 - h), plants.pump_flow(u0)
        assert abs(left - right) <= 5e-3 * abs(right)
        h = 1e-7
        slope_l = (plants.pump_flow(u0 - h) - plants.pump_flow(u0 - 2 * h)) / h
        slope_r = (plants.pump_flow(u0 + 2 * h) - plants.pump_flow(u0 + h)) / h
        assert slope_l == pytest.approx(slope_r, rel=5e-3)


def test_pump_map_values():
    """eq 35: drains for negative u, fills for positive u, saturates near 0.0488."""
    assert plants.pump_flow(-10.0) == pytest.approx(-0.0389, abs=1e-4)
    assert plants.pump_flow(10.0) == pytest.approx(0.0488, abs=1e-4)
    assert abs(plants.pump_flow(0.0)) < 1e-4


def test_two_tank_integrates_the_pump():
    """eq 34: L(k+1) = L(k) + fp(u(k))."""
    p = plants.TwoTank(params(model="two_tank", y0=2.0), np.random.default_rng(0))
    assert p.step(3.0) == pytest.approx(2.0 + plants.pump_flow(3.0), rel=1e-15)


def test_rig_dead_band_full_drain_and_bounds():
    """the rig: nothing below the dead band, full drain for any negative u, 0 <= L <= capacity."""
    p = plants.TwoTankRig(params(model="two_tank_rig", y0=0.01, capacity=1.0, dead_band=1.0,
                                 u_min=-10.0, u_max=10.0), np.random.default_rng(0))
    assert p.step(0.9) == 0.01
    assert p.step(-0.001) == 0.0          # full drain empties, never below zero
    for _ in range(100):
        y = p.step(10.0)
    assert y == 1.0


def test_lti_zoh_matches_closed_form():
    """Example 4's G(s)=2s/(s^2-1): ZOH step response equals 2 sinh(t) at the samples."""
    ts = 0.01
    p = plants.LTI(params(model="lti", sample_time=ts, lti_num=[2.0, 0.0],
                          lti_den=[1.0, 0.0, -1.0]))
    p.reset()
    ys = [p.step(1.0) for _ in range(50)]
    t = ts * np.arange(1, 51)
    np.testing.assert_allclose(ys, 2 * np.sinh(t), rtol=1e-9)


def test_user_plant_by_reference():
    """a config may name a plant class as package.module:Class."""
    cls = plants.load_plant_class("neuro_mrac.core.plants:Example2")
    assert cls is plants.Example2


@pytest.mark.parametrize("model, match", [
    ("nonsense", "neither a built-in plant"),
    ("no_such_module_xyz:Plant", "cannot import"),
    ("neuro_mrac.core.plants:Nope", "has no class"),
    ("math:pi", "lacks reset"),
])
def test_bad_plant_reference(model, match):
    """a bad plant reference is a one-line config error naming it."""
    with pytest.raises(ConfigError, match=match):
        plants.load_plant_class(model)


def test_expm_matches_closed_form():
    """the matrix exponential of [[0,1],[1,0]] t is cosh t I + sinh t A."""
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    t = 3.0
    np.testing.assert_allclose(plants.expm(A * t),
                               math.cosh(t) * np.eye(2) + math.sinh(t) * A, rtol=1e-12)


# ----------------------------------------------------------------- the public suite

def test_tank_torricelli_drain_and_equilibrium_by_hand():
    """pump off: sqrt(h) falls linearly, a sqrt(2g)/(2A) per second; at u = a sqrt(2gh)/k
    the level holds; the level stays in [0, 20] cm and a negative u pumps nothing."""
    T = plants.Tank
    p = T(params(model="tank", sample_time=0.1, y0=9.0))
    assert p.reset() == 9.0
    ys = [p.step(0.0) for _ in range(100)]          # 10 s
    slope = T.OUTLET * math.sqrt(2.0 * T.GRAVITY) / (2.0 * T.AREA)
    assert ys[-1] == pytest.approx((3.0 - slope * 10.0) ** 2, rel=1e-6)
    h = 12.0
    u_eq = T.OUTLET * math.sqrt(2.0 * T.GRAVITY * h) / T.PUMP_GAIN
    p = T(params(model="tank", sample_time=0.1, y0=h))
    assert [p.step(u_eq) for _ in range(50)][-1] == pytest.approx(h, abs=1e-9)
    p = T(params(model="tank", sample_time=0.1, y0=19.9))
    assert max(p.step(10.0) for _ in range(200)) == T.HEIGHT
    p = T(params(model="tank", sample_time=0.1, y0=0.01))
    assert min(p.step(-5.0) for _ in range(50)) == 0.0


def test_oscillator_zoh_step_response_by_hand():
    """G(s) = 4/(s^2 + 0.4 s + 4): y(t) = 1 - e^{-0.2t} (cos wd t + 0.2/wd sin wd t)."""
    ts = 0.01
    p = plants.Oscillator(params(model="oscillator", sample_time=ts))
    p.reset()
    ys = np.array([p.step(1.0) for _ in range(500)])
    t = ts * np.arange(1, 501)
    wd = math.sqrt(4.0 - 0.04)
    exact = 1.0 - np.exp(-0.2 * t) * (np.cos(wd * t) + 0.2 / wd * np.sin(wd * t))
    np.testing.assert_allclose(ys, exact, atol=1e-9)


def test_deadzone_by_hand():
    """y(k+1) = 0.8 y(k) + 0.4 dz(u), dz(u) = sign(u) max(|u| - 0.3, 0)."""
    p = plants.DeadZone(params(model="deadzone", y0=1.0))
    assert p.reset() == 1.0
    assert p.step(0.25) == pytest.approx(0.8)
    assert p.step(-1.3) == pytest.approx(0.64 - 0.4)
    assert plants.dead_zone(0.3) == 0.0 and plants.dead_zone(-2.0) == pytest.approx(-1.7)


def test_gain_drop_halves_the_run():
    """g = 1 for samples k < N/2, 0.3 from N/2 on (N = duration / Ts)."""
    p = plants.GainDrop(params(model="gain_drop", sample_time=0.01, duration=1.0))
    p.reset()
    ys = [p.step(1.0) for _ in range(100)]
    y = 0.0
    for k in range(100):
        y = 0.5 * y + (1.0 if k < 50 else 0.3) * math.tanh(1.0)
        assert ys[k] == pytest.approx(y)


@pytest.mark.parametrize("d", [0, 1, 3])
def test_delay_by_hand(d):
    """y(k+1) = 0.9 y(k) + 0.2 u(k-d): a pulse at k = 0 first shows in y(d+1)."""
    p = plants.Delay(params(model="delay", input_delay=d))
    p.reset()
    ys = [p.step(1.0 if k == 0 else 0.0) for k in range(d + 4)]
    assert ys[:d] == [0.0] * d
    assert ys[d] == pytest.approx(0.2)
    assert ys[d + 1] == pytest.approx(0.18)


def test_nonmonotonic_map_by_hand():
    """y(k+1) = 0.95 y(k) + 0.05 sin u: the gain changes sign at +-pi/2, and at u = 4 the
    map gives the opposite of its middle."""
    def y_next(u, y0=0.5):
        p = NonMonotonic(params(model="nonmonotonic", y0=y0))
        assert p.reset() == y0
        return p.step(u)

    assert y_next(1.0) == pytest.approx(0.475 + 0.05 * math.sin(1.0))
    gain = [(y_next(u + 1e-6) - y_next(u)) / 1e-6 for u in (1.5, 1.65)]
    assert gain[0] > 0.0 > gain[1]
    assert y_next(4.0) < 0.475 < y_next(1.0)


# ------------------------------------------------------- the ZOH against scipy's
# The hand-written expm stays (README, design): scipy's agrees to rounding, not to the
# bit, and would move the trajectories of every lti and oscillator config.

@pytest.mark.parametrize("num, den, ts", [
    ([2.0, 0.0], [1.0, 0.0, -1.0], 1e-3),      # Example 4
    ([2.0, 0.0], [1.0, 0.0, -1.0], 0.1),
    (plants.Oscillator.NUM, plants.Oscillator.DEN, 1e-2),
    ([1.0, 3.0, 2.0], [1.0, 6.0, 11.0, 6.0], 0.05),
    ([5.0], [1.0, 2.0, 50.0, 10.0], 0.5),    # scaling and squaring at work
])
def test_zoh_matches_scipy(num, den, ts):
    """expm and the ZOH discretisation agree with scipy.linalg.expm / cont2discrete."""
    linalg = pytest.importorskip("scipy.linalg")
    signal = pytest.importorskip("scipy.signal")
    Ad, Bd, C, D = plants.zoh_discretize(num, den, ts)
    ss = signal.cont2discrete(signal.tf2ss(num, den), ts, method="zoh")
    # Both in controllable canonical form (scipy's tf2ss is the same realisation).
    for ours, theirs in zip((Ad, Bd, C), ss[:3], strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-14)
    assert D == pytest.approx(float(ss[3][0, 0]), abs=1e-15)
    n = len(den) - 1
    M = np.zeros((n + 1, n + 1))               # [A B; 0 0] Ts of the canonical form
    M[:n, :n] = np.eye(n, k=-1) * ts
    M[0, :n] = -np.asarray(den[1:], dtype=float) / den[0] * ts
    M[0, n] = ts
    np.testing.assert_allclose(plants.expm(M), linalg.expm(M), rtol=1e-12, atol=1e-14)
