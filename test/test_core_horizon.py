"""The controller's horizon target (core.horizon): targets, errors and the held move."""

import numpy as np
import pytest
from conftest import ROOT
from test_core_rollout import random_payload

from neuro_mrac.core.augmented import augmented_output
from neuro_mrac.core.config import load_config, resolve
from neuro_mrac.core.horizon import (
    HorizonTarget,
    decayed_errors,
    extrapolate_reference,
    gauss_newton_move,
    horizon_errors,
    horizon_gradient,
    split_block,
)
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.rollout import PayloadNetwork, horizon_points, rollout
from neuro_mrac.core.sensitivity import Sensitivity, controller_error_gradient

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

STEPS = np.array([1, 2, 3, 7, 20])


def test_a_first_order_approach_is_extrapolated_exactly():
    """yd(k+1) = a yd(k) + (1 - a) r with r held: the extrapolation is the model's own."""
    a, r = 0.9, np.array([2.0, -1.0])
    yd = [np.array([0.5, 0.3])]
    for _ in range(30):
        yd.append(a * yd[-1] + (1 - a) * r)
    got = extrapolate_reference(yd[4], yd[5], yd[6], STEPS)
    np.testing.assert_allclose(got, np.array([yd[4 + j] for j in STEPS]), rtol=1e-12)


def test_a_ramp_continues_and_a_turn_is_held():
    """a steady ramp continues linearly (ratio 1); where yd turns it is held (ratio < 0)."""
    ramp = extrapolate_reference(np.array([0.0]), np.array([1.0]), np.array([2.0]), STEPS)
    np.testing.assert_allclose(ramp[:, 0], STEPS.astype(float))
    turn = extrapolate_reference(np.array([0.0]), np.array([1.0]), np.array([0.5]), STEPS)
    np.testing.assert_allclose(turn[:, 0], [1.0, 0.5, 0.5, 0.5, 0.5])
    flat = extrapolate_reference(np.array([1.0]), np.array([1.0]), np.array([1.0]), STEPS)
    np.testing.assert_allclose(flat[:, 0], 1.0)


def test_decayed_errors_follow_eq_4s_error_dynamics():
    """e*(k) = A e(k-1) + B e(k-2) = yd(k) - ym(k) (eq 4), then e*(i+1) = A e*(i) + B e*(i-1)."""
    A = np.array([[0.5, 0.1], [0.0, 0.3]])
    B = np.array([[0.05, 0.0], [0.02, 0.01]])
    e1, e2 = np.array([1.0, -0.5]), np.array([0.2, 0.4])
    got = decayed_errors(e1, e2, A, B, STEPS)
    seq = [e2, e1]
    for _ in range(int(STEPS[-1])):
        seq.append(A @ seq[-1] + B @ seq[-2])
    np.testing.assert_allclose(got, np.array([seq[1 + j] for j in STEPS]), rtol=1e-12)
    yd = np.array([0.7, 0.1])
    ym = augmented_output(yd, e1, e2, A, B)
    np.testing.assert_allclose(yd - got[0], ym, rtol=1e-12)


def test_the_first_error_is_eq_7s_bit_for_bit():
    """eps_1 = ym(k) - y(k) exactly, whatever the targets and the free response say there."""
    y, ym = np.array([0.1234567]), np.array([0.3456789])
    targets = np.array([[9.0], [1.0], [2.0]])
    free = np.array([[5.0], [0.2], [0.3]])
    eps = horizon_errors(y, ym, targets, free)
    assert eps[0, 0] == ym[0] - y[0]
    np.testing.assert_allclose(eps[1:, 0], [1.0 - 0.1234567 - 0.2, 2.0 - 0.1234567 - 0.3])


def test_the_held_move_is_the_least_squares_one():
    """du minimises sum_j |eps_j - S_j du|^2 (one input: sum S eps / sum S^2; r inputs: lstsq)."""
    rng = np.random.default_rng(0)
    S, eps = rng.normal(size=(6, 2, 3)), rng.normal(size=(6, 2))
    want = np.linalg.lstsq(S.reshape(12, 3), eps.reshape(12), rcond=None)[0]
    np.testing.assert_allclose(gauss_newton_move(S, eps), want, rtol=1e-10)
    S1, eps1 = rng.normal(size=(6, 1, 1)), rng.normal(size=(6, 1))
    want1 = float(S1.ravel() @ eps1.ravel()) / float(S1.ravel() @ S1.ravel())
    assert gauss_newton_move(S1, eps1)[0] == pytest.approx(want1, rel=1e-14)


def test_one_point_is_the_one_step_rule():
    """for one point the move is eps / J and the gradient eq 11's -2 eps J (-2 J^T eps)."""
    J, eps = np.array([[[0.25]]]), np.array([[0.5]])
    assert gauss_newton_move(J, eps)[0] == 0.5 / 0.25
    assert horizon_gradient(J, eps)[0] == controller_error_gradient([0.5], [0.25])[0]
    Jm, epsm = np.array([[[1.0, 2.0], [0.5, -1.0]]]), np.array([[0.3, -0.2]])
    np.testing.assert_allclose(horizon_gradient(Jm, epsm),
                               controller_error_gradient(epsm[0].tolist(),
                                                         Jm[0].ravel().tolist(), 2))


def test_the_floor_bounds_the_move_and_zero_sensitivity_gives_none():
    """singular values below the floor are raised to it; S = 0 everywhere gives no move."""
    S, eps = np.array([[[1e-6]], [[1e-6]]]), np.array([[1.0], [1.0]])
    free = gauss_newton_move(S, eps)[0]
    floored = gauss_newton_move(S, eps, floor=1e-2)[0]
    assert free == pytest.approx(1e6) and floored == pytest.approx(2e-6 / (np.sqrt(2e-12) * 1e-2))
    assert gauss_newton_move(np.zeros((3, 2, 2)), np.ones((3, 2))) is None
    assert gauss_newton_move(np.zeros((3, 1, 1)), np.ones((3, 1))) is None


@pytest.mark.parametrize("n, r", [(1, 1), (2, 2), (3, 2)])
def test_the_reduced_step_is_the_horizons_step(n, r):
    """R in J's place and Q^T eps in eps's give the horizon's gradient and held move."""
    rng = np.random.default_rng(n + 10 * r)
    payload, shapes = random_payload(n, r, seed=n + r)
    sens = Sensitivity.from_params(resolve("sensitivity", {"gate_error_ratio": 0.0,
                                                           "horizon": 25}), n, r)
    u = rng.normal(size=r)
    block = sens.jacobian(payload, u.tolist(), shapes)
    S, free, steps = split_block(block, n, r)
    hz = HorizonTarget(n, r)
    for yd in rng.normal(size=(3, n)):
        hz.observe(yd.tolist())
    J = np.reshape(hz.reduce(block), (n, r))
    y, ym = rng.normal(size=n), rng.normal(size=n)
    eps_eff = np.asarray(hz.target(y.tolist(), ym.tolist())) - y
    yd2, yd1, yd0 = hz._yd
    eps = horizon_errors(y, ym, extrapolate_reference(yd2, yd1, yd0, steps + 1), free)
    np.testing.assert_allclose(controller_error_gradient(eps_eff.tolist(), J.ravel().tolist(), r),
                               horizon_gradient(S, eps), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.linalg.lstsq(J, eps_eff, rcond=None)[0],
                               gauss_newton_move(S, eps), rtol=1e-8)
    # R's diagonal takes the sign of the summed step response's
    assert np.all(np.sign(np.diag(J[:r])) == np.sign(np.diag(S.sum(axis=0)[:r])))
    np.testing.assert_array_equal(J[r:], 0.0)


def test_the_sensitivity_block_is_the_rollouts_and_zero_while_gated():
    """h > 1: J(k) then S_j, y_free_j and j of the points after the first; zeros, same
    length, while the gate is closed; h = 1: J alone."""
    payload, shapes = random_payload(2, 2)
    u = [0.3, -0.2]
    one = Sensitivity.from_params(resolve("sensitivity", {"gate_error_ratio": 0.0}), 2, 2)
    sens = Sensitivity.from_params(resolve("sensitivity", {"gate_error_ratio": 0.0,
                                                           "horizon": 40}), 2, 2)
    J = one.jacobian(payload, u, shapes)
    block = sens.jacobian(payload, u, shapes)
    assert len(J) == 4 and block[:4] == J
    S, free, steps = split_block(block, 2, 2)
    ro = rollout(PayloadNetwork.of(payload, shapes), np.array(u), horizon_points(40, 8))
    np.testing.assert_array_equal(steps, ro.steps)
    np.testing.assert_allclose(S, ro.S, rtol=1e-12)
    np.testing.assert_allclose(free, ro.y_free, rtol=1e-12, atol=1e-15)
    gated = Sensitivity.from_params(resolve("sensitivity", {"horizon": 40}), 2, 2)
    closed = gated.jacobian(payload, u, shapes)
    assert len(closed) == len(block) and not any(closed)


def test_bad_blocks_and_sizes_are_named():
    """a block of no horizon's length, and a horizon for fewer outputs than inputs."""
    with pytest.raises(ValueError, match="no horizon block of n = 1, r = 1"):
        split_block([0.1, 0.2], 1, 1)
    with pytest.raises(ValueError, match="needs n >= r"):
        HorizonTarget(1, 2)


def test_a_loop_with_a_horizon_records_j_and_commands_within_limits():
    """horizon > 1 in a loop: the oscillator at 10 ms runs 10 s with J recorded as J(k)
    (n r columns) and the commands within the actuator's limits."""
    cfg = load_config(ROOT / "config/suite/evidence/oscillator_10ms.yaml",
                      {"horizon": 30, "duration": 10.0})
    tr = run_loop(cfg, record_weights=False)
    assert tr.failure is None
    u = tr.u
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 5.0)
    assert tr.signals["sensitivity"].shape == (tr.samples, 1)
