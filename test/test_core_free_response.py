"""The horizon's free response from a linear model fitted online (core.free_response)."""

import numpy as np
import pytest
from conftest import ROOT

from neuro_mrac.core.config import load_config
from neuro_mrac.core.free_response import P0, LinearFreeResponse
from neuro_mrac.core.horizon import HorizonTarget, extrapolate_reference, horizon_errors
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.plants import zoh_discretize
from neuro_mrac.core.schema import ConfigError

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

STEPS = np.array([1, 2, 5, 30, 100])
# A coupled, stable 2 x 2 ARX(2, 2): A1, A2, B1, B2
COUPLED = (np.array([[1.5, 0.1], [-0.05, 1.2]]), np.array([[-0.6, 0.0], [0.02, -0.3]]),
           np.array([[0.5, 0.1], [0.0, 0.3]]), np.array([[0.2, 0.0], [0.1, -0.1]]))


def arx_run(A1, A2, B1, B2, u, y0=None):
    """y(k) = A1 y(k-1) + A2 y(k-2) + B1 u(k-1) + B2 u(k-2), u[k] = u(k)."""
    n = len(A1)
    y = np.zeros((len(u), n)) if y0 is None else np.tile(y0, (len(u), 1))
    for k in range(2, len(u)):
        y[k] = A1 @ y[k - 1] + A2 @ y[k - 2] + B1 @ u[k - 1] + B2 @ u[k - 2]
    return y


def learned(y, u, **kw):
    """A model fed y(k) and u(k-1) of every sample."""
    n, r = y.shape[1], u.shape[1]
    f = LinearFreeResponse(n, r, [0.0] * n, [1.0] * n, [0.0] * r, [1.0] * r, **kw)
    for k in range(1, len(y)):
        f.observe(y[k], u[k - 1])
    return f


def test_rls_finds_a_two_by_two_arx_in_increment_form():
    """dy(k) = -A2 dy(k-1) + (A1 + A2 - I) y(k-1) + B1 u(k-1) + B2 u(k-2), from
    noise-free data of a coupled 2 x 2 ARX(2, 2) under random commands."""
    rng = np.random.default_rng(0)
    A1, A2, B1, B2 = COUPLED
    u = rng.normal(size=(600, 2))
    f = learned(arx_run(A1, A2, B1, B2, u), u, forgetting=1.0)
    want = np.vstack([-A2.T, (A1 + A2 - np.eye(2)).T, B1.T, B2.T, np.zeros((1, 2))])
    np.testing.assert_allclose(f.theta, want, atol=1e-4)   # P0 I: a prior of weight 1e-4


def test_the_free_run_is_the_models_own_with_u_held():
    """The free run from y(k), y(k-1) with u(k-1) held, against the ARX itself continued
    by hand (2 x 2, points j = 1 ..)."""
    rng = np.random.default_rng(1)
    A1 = np.array([[1.6, 0.05], [0.0, 1.1]])
    A2 = np.array([[-0.65, 0.0], [0.0, -0.2]])
    B1, B2 = np.array([[0.3, 0.1], [0.05, 0.2]]), np.array([[0.1, 0.0], [0.0, 0.1]])
    u = rng.normal(size=(500, 2))
    y = arx_run(A1, A2, B1, B2, u)
    f = learned(y, u, forgetting=1.0)       # the last y seen is y(N-1), u(N-2) held
    yk, yk1, held = y[-1], y[-2], u[-2]
    run = [yk1, yk]
    for _ in range(int(STEPS[-1])):
        run.append(A1 @ run[-1] + A2 @ run[-2] + (B1 + B2) @ held)
    want = np.array([run[j] for j in STEPS]) - yk
    np.testing.assert_allclose(f.free(STEPS), want, rtol=1e-6, atol=1e-8)


def test_the_step_response_is_the_arxs_own():
    """S_j = dy(k-1+j)/du(k-1), u held: the identified 2 x 2 model's against the ARX's
    response from rest to a unit step of each input at k-1, in plant units (scales
    2 and 5 on y, 0.5 and 4 on u)."""
    rng = np.random.default_rng(4)
    A1, A2, B1, B2 = COUPLED
    u = rng.normal(size=(800, 2))
    y = arx_run(A1, A2, B1, B2, u)
    f = LinearFreeResponse(2, 2, [0.0, 1.0], [2.0, 5.0], [0.1, 0.0], [0.5, 4.0],
                           forgetting=1.0)
    for k in range(1, len(y)):
        f.observe(y[k], u[k - 1])
    want = np.empty((len(STEPS), 2, 2))
    for col in range(2):
        step = np.zeros((int(STEPS[-1]) + 2, 2))
        step[1:, col] = 1.0                              # u(k-1) = 1 from index 1 = k-1
        resp = arx_run(A1, A2, B1, B2, step)             # resp[1 + j] = y(k-1+j)
        want[:, :, col] = resp[1 + STEPS]
    np.testing.assert_allclose(f.step_response(STEPS), want, rtol=1e-4, atol=1e-6)


def test_the_oscillators_free_response_at_10_ms_is_its_own():
    """4 / (s^2 + 0.4 s + 4), ZOH at 10 ms (a sampling zero at -0.9987, A1 ~ 2, A2 ~ -1):
    learned through Remark 2's scales from 10 s of random commands, the free run with
    u held equals the plant's own from its state to 1e-5 of its size over 300 samples."""
    Ad, Bd, C, _ = zoh_discretize((4.0,), (1.0, 0.4, 4.0), 0.01)
    Bd, C = Bd[:, 0], C[0]
    rng = np.random.default_rng(2)
    u = np.repeat(rng.uniform(-5, 5, size=100), 10)
    x, y = np.zeros(2), [0.0]
    f = LinearFreeResponse(1, 1, [0.5], [2.0], [0.0], [5.0], forgetting=1.0)
    for k in range(len(u)):
        x = Ad @ x + Bd * u[k]
        y.append(float(C @ x))
        f.observe([y[-1]], [u[k]])
    steps = np.array([1, 2, 10, 100, 157, 300])
    xs, free = x.copy(), []
    for _ in range(int(steps[-1]) - 1):
        xs = Ad @ xs + Bd * u[-1]
        free.append(float(C @ xs) - y[-1])
    want = np.array([0.0] + free)[steps - 1]
    assert np.max(np.abs(want)) > 0.5
    # (the prior P0 I weighs on the fit as a few samples would: 1e-5, not rounding)
    np.testing.assert_allclose(f.free(steps)[:, 0], want, atol=1e-5 * np.max(np.abs(want)))


def test_a_bad_sample_is_skipped_and_the_covariance_stays_bounded():
    """A NaN y restarts the taps without touching the model (as ``restart`` does after a
    gap); with no excitation at all (a constant y and u, forgetting 0.99) P's trace
    never exceeds its start's."""
    f = LinearFreeResponse(1, 1, [0.0], [1.0], [0.0], [1.0], forgetting=0.99)
    for k in range(5):
        f.observe([0.1 * k], [1.0])
    theta, updates = f.theta.copy(), f.updates
    f.observe([float("nan")], [1.0])
    np.testing.assert_array_equal(f.theta, theta)
    assert f.updates == updates and not f.free(STEPS).any()      # taps restarted
    for _ in range(2000):
        f.observe([1.0], [1.0])
    assert np.all(np.isfinite(f.theta))
    assert np.trace(f.P) <= P0 * 5 * (1 + 1e-12)
    assert np.all(np.isfinite(f.free(STEPS)))
    f.restart()                       # after a gap: the taps again, the model kept
    assert not f.free(STEPS).any() and f.updates > updates
    with pytest.raises(ValueError, match="forgetting"):
        LinearFreeResponse(1, 1, [0.0], [1.0], [0.0], [1.0], forgetting=0.0)


def test_the_horizon_target_takes_the_models_free_response():
    """With a free model, eps_j is taken against y(k) plus the model's free run (the
    block's own free response unused); a dead time is refused in one line."""
    model = LinearFreeResponse(1, 1, [0.0], [1.0], [0.0], [1.0])
    model.theta[:, 0] = [0.9, -0.01, 0.02, 0.01, 0.0]
    hz = HorizonTarget(1, 1, 0, model)
    steps = np.array([1, 3, 6])
    S = np.array([0.1, 0.4, 0.9])
    block = [S[0], *S[1:], 7.0, -7.0, *steps[1:].astype(float)]   # a wrong block free
    for yd, y in zip([0.0, 0.1, 0.2, 0.3], [0.0, 0.1, 0.2, 0.35], strict=True):
        hz.observe([yd], [y], [0.3])
    J = hz.reduce(block)
    y, ym = np.array([0.35]), np.array([0.4])
    got = np.asarray(hz.target(y.tolist(), ym.tolist())) - y
    yd2, yd1, yd0 = hz._yd
    eps = horizon_errors(y, ym, extrapolate_reference(yd2, yd1, yd0, steps + 1),
                         model.free(steps))
    assert got[0] == pytest.approx(float(S @ eps[:, 0]) / np.linalg.norm(S), rel=1e-12)
    assert J[0] == pytest.approx(np.linalg.norm(S), rel=1e-12)
    with pytest.raises(ValueError, match="horizon_free linear needs input_delay 0"):
        HorizonTarget(1, 1, 2, model)


def test_a_dead_time_with_the_linear_free_response_is_a_config_error():
    """The config is refused at load, in one line naming both parameters; with the
    identifier's free response, or h = 1, it loads."""
    path = ROOT / "config/example6_delay.yaml"
    with pytest.raises(ConfigError, match="'horizon_free' linear needs 'input_delay' 0"):
        load_config(path, {"horizon": 30})
    load_config(path, {"horizon": 30, "horizon_free": "identifier"})
    load_config(path)


def test_the_oscillator_at_10_ms_tracks_with_the_linear_free_response():
    """h = 30, 20 s: with the linear free response the 10 ms oscillator tracks (rmse
    over the last third within 1 % of yd's range, u's total variation small); with the
    identifier's own free run it does not (errors of the order of yd's range)."""
    runs = {}
    for free in ("linear", "identifier"):
        cfg = load_config(ROOT / "config/suite/evidence/oscillator_10ms.yaml",
                          {"horizon": 30, "duration": 20.0, "horizon_free": free})
        tr = run_loop(cfg, record_weights=False)
        assert tr.failure is None and np.all(np.abs(tr.u) <= 5.0)
        runs[free] = tr.summary()
    lin, ident = runs["linear"], runs["identifier"]
    assert lin["rmse_last_third"] < 0.01 * lin["yd_peak_to_peak"]
    assert lin["u_total_variation_per_s_last_third"] < 2.0
    assert ident["rmse_last_third"] > 0.1 * ident["yd_peak_to_peak"]
