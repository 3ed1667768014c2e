"""One learning core for every plant size: the blocks over a matrix of shapes (n x r).

Each block is written for n outputs and r inputs; these tests run it at 1 x 1, 1 x 2,
2 x 1, 2 x 2 and 3 x 3 (finite-difference Jacobians, the learning steps, the compiled
kernel against its reference, resynchronisation after a gap, dead time), and show that
a 1 x 1 plant in the vector form runs the very numbers of the float form.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from neuro_mrac.core import kernel
from neuro_mrac.core.augmented import AugmentedOutput
from neuro_mrac.core.config import from_dict, resolve
from neuro_mrac.core.controller import Controller
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.pseudo_inverse import floored_solve, jacobi_solve
from neuro_mrac.core.sensitivity import Sensitivity, controller_error_gradient, payload_jacobian
from neuro_mrac.sweep import tracks

sys.path.insert(0, str(Path(__file__).resolve().parent))   # shape_plants
from shape_plants import GAINS  # noqa: E402

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

SHAPES = [(1, 1), (1, 2), (2, 1), (2, 2), (3, 3)]
IDS = [f"{n}x{r}" for n, r in SHAPES]
UNGATED = resolve("sensitivity", {"gate_error_ratio": 0.0})


def identifier(n: int, r: int, seed: int = 1, **given) -> Identifier:
    """An identifier of n outputs and r inputs with random weights and regressor."""
    p = resolve("identifier", {"u_min": -2.0, "u_max": 3.0, "increment_detection": False,
                               **given})
    ident = Identifier.from_params(p, 3, n, r)
    rng = np.random.default_rng(seed)
    for net in ident.nets:
        net.params[:] = rng.normal(0.0, 0.7, net.size)
    ident.x[:] = rng.normal(size=ident.nx)
    for slot in ident.u_slots:
        ident.x[slot] = 0.0
    return ident


def predict_at(ident: Identifier, u: np.ndarray) -> np.ndarray:
    """NNI's de-normalised prediction with u(k) in its regressor."""
    x = ident.x.copy()
    for j, slot in enumerate(ident.u_slots):
        x[slot] = (u[j] - ident.u_offset[j]) / ident.u_scale[j]
    return np.array(ident.predict(x))


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
@pytest.mark.parametrize("networks", ["shared", "per_output"])
@pytest.mark.parametrize("increment", [False, True])
@pytest.mark.parametrize("delay", [0, 1])
def test_jacobian_is_the_finite_difference_of_the_identifier(n, r, networks, increment, delay):
    """J = dy_hat(k+1)/du(k), n x r from the weights payload, equals central differences of
    NNI's de-normalised prediction in u (one network or one per output, with and without
    the skip units, with dead time's extra u taps)."""
    ident = identifier(n, r, predict_increment=increment, increment_scale=0.3,
                       networks=networks, input_delay=delay)
    sens = Sensitivity.from_params({**UNGATED, "input_delay": delay}, n, r)
    u = np.linspace(-1.1, 0.9, r)
    J = np.reshape(sens.jacobian(ident.weights_payload(), u.tolist(), ident.weights_shapes),
                   (n, r))
    h = 1e-6
    fd = np.column_stack([(predict_at(ident, u + h * e) - predict_at(ident, u - h * e)) / (2 * h)
                          for e in np.eye(r)])
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
def test_compiled_payload_jacobian_equals_the_reference(n, r):
    """the kernel's payload Jacobian and prediction equal the numpy reference to 1e-12."""
    if kernel.compiled is None:
        pytest.skip(f"no compiled kernel: {kernel.REASON}")
    ident = identifier(n, r, networks="per_output")
    payload = ident.weights_payload()
    (h, nx) = ident.weights_shapes[0]
    i = h * nx
    views = (payload[:i].reshape(h, nx), payload[i:i + h],
             payload[i + h:i + h + n * h].reshape(n, h), payload[i + h + n * h:i + h + n * h + n],
             payload[i + h + n * h + n:i + h + n * h + n + nx])
    u = np.linspace(-0.5, 0.7, r).tolist()
    scales = (ident.u_offset, ident.u_scale, ident.y_scale)
    ref = payload_jacobian(views, ident.u_slots, u, *scales, np.empty(nx), np.empty(h))
    fast = kernel.compiled.payload_sensitivity(payload, h, nx, n, ident.u_slots, u, *scales,
                                               np.empty(nx))
    np.testing.assert_allclose(fast[0], ref[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast[1], ref[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
def test_controller_gradient_is_the_finite_difference_of_eps_squared(n, r):
    """-2 J^T eps (eq 11 with F_c = eps^T eps) back-propagated through NNC equals central
    differences of F_c = |eps - J (u(w) - u(w0))|^2 in NNC's weights."""
    p = resolve("controller", {"u_min": -1.0, "u_max": 2.0, "init_output_scale": 1.0})
    ctrl = Controller.from_params(p, 0, n, r)
    net, rng = ctrl.net, np.random.default_rng(4)
    x = rng.normal(size=net.n_in)
    J, eps = rng.normal(size=(n, r)), rng.normal(size=n)
    u_scale = np.array(ctrl.u_scale)

    def cost(w):
        saved = net.params.copy()
        net.params[:] = w
        d = eps - J @ (u_scale * (net.forward(x) - out0))
        net.params[:] = saved
        return float(d @ d)

    out0 = net.forward(x).copy()
    dF_du = np.array(controller_error_gradient(eps.tolist(), J.ravel().tolist(), r))
    np.testing.assert_allclose(dF_du, -2.0 * J.T @ eps, rtol=1e-14)
    net.forward(x)
    grad = net.backward(dF_du * u_scale).copy()
    w0, h = net.params.copy(), 1e-6
    fd = np.array([(cost(w0 + h * e) - cost(w0 - h * e)) / (2 * h) for e in np.eye(net.size)])
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-8)


def floored_reference(J: np.ndarray, w: np.ndarray, floor: float) -> np.ndarray | None:
    """J^+ w with J's singular values floored, by numpy's SVD."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    s = np.maximum(s, floor)
    keep = s > 0.0
    if not keep.any():
        return None
    return Vt[keep].T @ ((U[:, keep].T @ w) / s[keep])


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
@pytest.mark.parametrize("case", ["random", "rank_deficient", "floored", "tiny"])
def test_floored_solve_is_the_pseudo_inverse(n, r, case):
    """J^+ w with floored singular values: numpy's SVD to 1e-12, and the kernel equals the
    Python steps bit for bit."""
    rng = np.random.default_rng(len(case) + 10 * n + r)
    J = rng.normal(size=(n, r))
    floor = 0.0
    if case == "rank_deficient" and min(n, r) > 1:
        J[:, -1] = J[:, 0]                    # one singular value 0: left out
        J[:, -1] += 0.0
    if case == "floored":
        floor = 0.8
    if case == "tiny":
        J *= 1e-6
        floor = 1e-3
    w = rng.normal(size=n)
    ref = floored_reference(J, w, floor)
    got = jacobi_solve(J.ravel().tolist(), w.tolist(), n, r, floor)
    if case == "rank_deficient" and min(n, r) > 1:
        # the numerically zero singular value is ~1e-16: compare on the kept subspace
        U, s, Vt = np.linalg.svd(J)
        ref = Vt[:1].T @ ((U[:, :1].T @ w) / s[:1]) if min(n, r) == 2 else None
        if ref is None:
            return
        np.testing.assert_allclose(J @ np.array(got), J @ ref, rtol=1e-9, atol=1e-9)
    else:
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    assert floored_solve(J.ravel().tolist(), w.tolist(), n, r, floor) == got


def test_floored_solve_of_one_by_one_divides_exactly():
    """1 x 1: w / (sign(J) max(|J|, floor)) to the last bit; J = 0 with no floor: no step;
    J = 0 (or -0.0) with a floor: w / floor, the sign +."""
    for j, w, floor in ((0.37, 0.11, 0.0), (-0.37, 0.11, 0.0), (1e-5, -2.0, 0.01),
                        (-1e-5, 3.0, 0.01), (0.0, 0.5, 0.2), (-0.0, 0.5, 0.2)):
        sign = 1.0 if j >= 0.0 else -1.0
        expect = w / (sign * max(abs(j), floor))
        assert jacobi_solve([j], [w], 1, 1, floor) == [expect]
        assert floored_solve([j], [w], 1, 1, floor) == [expect]
    assert floored_solve([0.0], [0.5], 1, 1, 0.0) is None
    assert floored_solve([0.0] * 4, [1.0, 2.0], 2, 2, 0.0) is None


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
@pytest.mark.parametrize("networks", ["shared", "per_output"])
def test_identifier_learns_a_plant_of_every_shape(n, r, networks):
    """online NLMS on y(k+1) = 0.9 y(k) + 0.1 G u(k): after 4000 samples the one-step error
    is below half the output's own change per sample (what predicting y(k+1) = y(k) would
    miss), and a third of what it was at the start."""
    ident = Identifier.from_params(resolve("identifier", {
        "u_min": -1.0, "u_max": 1.0, "networks": networks, "increment_detection": False,
        "learning_rate": 0.3}), 0, n, r)
    G = np.array(GAINS[(n, r)])
    rng = np.random.default_rng(0)
    y, u, errors, changes = np.zeros(n), np.zeros(r), [], []
    for _ in range(4000):
        y_hat = ident.observe(y.tolist(), u.tolist())
        u = rng.uniform(-1.0, 1.0, r)
        y_next = 0.9 * y + 0.1 * G @ u
        if y_hat is not None:
            errors.append(y - y_hat)
        changes.append(y_next - y)
        y = y_next

    def rms(v):
        return float(np.sqrt(np.mean(np.square(v))))
    assert rms(errors[-500:]) < 0.5 * rms(changes[-500:])
    assert rms(errors[-500:]) < 0.35 * rms(errors[:200])


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
@pytest.mark.parametrize("rule", ["gauss_newton", "normalised", "gradient"])
def test_controller_step_moves_u_toward_the_error_s_correction(n, r, rule):
    """one learning step at x_c(k-1): NNC's output there moves so that J du reduces eps
    (Gauss-Newton: toward u(k-1) + alpha J^+ eps; NLMS and the eq 11 gradient: J du along
    eps), for every shape."""
    p = resolve("controller", {"u_min": -5.0, "u_max": 5.0, "warmup": 0.0, "warmup_max": 0.0,
                               "init_output_scale": 1.0, "momentum": 0.0, "anti_windup": False,
                               "step_rule": "gradient" if rule != "gauss_newton" else rule,
                               "rate_normalisation": rule == "normalised",
                               "rate_a0": 0.01 if rule == "gradient" else 0.3})
    ctrl = Controller.from_params(p, 2, n, r)
    rng = np.random.default_rng(5)
    J = rng.normal(size=(n, r)) + np.eye(n, r)
    y, ref, yd = rng.normal(size=n).tolist(), rng.normal(size=n).tolist(), [0.0] * n
    ctrl.step(0, y, ref, yd, None, None)
    x0 = ctrl.x.copy()
    u0 = np.array(ctrl.u_offset) + np.array(ctrl.u_scale) * ctrl.net.forward(x0)
    eps = 0.05 * rng.normal(size=n)
    ym = (np.array(y) + eps).tolist()
    ctrl.step(1, y, ref, yd, ym, J.ravel().tolist())
    u1 = np.array(ctrl.u_offset) + np.array(ctrl.u_scale) * ctrl.net.forward(x0)
    du = u1 - u0
    assert ctrl.learning_rate > 0.0
    assert float((J @ du) @ eps) > 0.0           # the step reduces |eps - J du|
    if rule == "gauss_newton":
        # toward alpha J^+ eps (all the way for one input: the unit NLMS step of one output)
        want = ctrl.learning_rate * np.linalg.pinv(J) @ eps
        assert float(du @ want) > 0.0
        if r == 1:
            np.testing.assert_allclose(du, want, rtol=0.05, atol=1e-4)


# ------------------------------------------------------------ a gap (realtime resync)

def switched_in(n: int, r: int, delay: int = 0) -> tuple[Controller, int]:
    """A controller of n x r past its switch-in (a constant J), and its next sample."""
    p = resolve("controller", {"u_min": -2.0, "u_max": 2.0, "sample_time": 0.01,
                               "input_delay": delay})
    ctrl = Controller.from_params(p, 0, n, r)
    J = (0.5 * np.eye(n, r) + 0.1).ravel().tolist()
    k = 0
    while ctrl.switch_k is None or k < ctrl.switch_k + delay + 3:
        s = math.sin(k / 20)
        ctrl.step(k, [0.1 * s] * n, [s] * n, [0.1] * n, [0.1] * n, J)
        k += 1
    return ctrl, k


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
@pytest.mark.parametrize("delay", [0, 2])
def test_controller_resync_keeps_weights_and_learns_again_after_the_dead_time(n, r, delay):
    """after resync(k) no step is taken until learn_from + d (the first error of a command
    computed after the gap); then it learns; the regressor restarts from sample k."""
    ctrl, k = switched_in(n, r, delay)
    J = (0.5 * np.eye(n, r) + 0.1).ravel().tolist()
    gap = k + 400
    ctrl.resync(gap, u_applied=[0.0] * r, learn_from=gap + 1)
    before = ctrl.net.params.copy()
    for i in range(1 + delay):
        ctrl.step(gap + i, [0.3] * n, [0.5] * n, [0.1] * n, [0.9] * n, J)
        assert np.array_equal(ctrl.net.params, before), i      # no step across the gap
        if i == 0:
            x = ctrl.x
            for i_out in range(n):                   # y taps held at y(k)
                assert np.all(x[i_out * ctrl.ny:(i_out + 1) * ctrl.ny] == x[i_out * ctrl.ny])
    ctrl.step(gap + 1 + delay, [0.3] * n, [0.5] * n, [0.1] * n, [0.9] * n, J)
    assert not np.array_equal(ctrl.net.params, before)        # learning again


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
def test_controller_learns_only_from_commands_the_plant_applied(n, r):
    """u_applied differs from the u(k-1) sent (held over, the watchdog's): no step at k."""
    ctrl, k = switched_in(n, r)
    J = (0.5 * np.eye(n, r) + 0.1).ravel().tolist()
    before = ctrl.net.params.copy()
    held = [v + 0.25 for v in ctrl.u_prev]
    ctrl.step(k, [0.3] * n, [0.5] * n, [0.1] * n, [-0.5] * n, J, u_applied=held)
    assert np.array_equal(ctrl.net.params, before)
    ctrl.step(k + 1, [0.3] * n, [0.5] * n, [0.1] * n, [-0.5] * n, J, u_applied=ctrl.u_prev)
    assert not np.array_equal(ctrl.net.params, before)


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
@pytest.mark.parametrize("delay", [0, 1, 3])
def test_identifier_resync_neither_scores_nor_learns_across_the_gap(n, r, delay):
    """after resync the first observe returns no prediction and leaves the weights; under
    dead time no regressor from before the gap is scored (d+1 samples of NaN)."""
    ident = Identifier.from_params(resolve("identifier", {"input_delay": delay}), 0, n, r)
    for k in range(50):
        ident.observe([math.sin(k / 10)] * n, [math.cos(k / 10)] * r)
    ident.resync()
    params = [net.params.copy() for net in ident.nets]
    assert ident.observe([2.0] * n, [0.5] * r) is None
    for i in range(delay):
        y_hat = ident.observe([2.0 + 0.01 * i] * n, [0.5] * r)
        assert all(math.isnan(v) for v in y_hat)
    assert all(np.array_equal(net.params, p) for net, p in zip(ident.nets, params, strict=True))
    y_hat = ident.observe([2.1] * n, [0.5] * r)
    assert all(math.isfinite(v) for v in y_hat)
    assert not all(np.array_equal(net.params, p)
                   for net, p in zip(ident.nets, params, strict=True))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_augmented_output_resync_restarts_eq4_from_the_sample_served(n):
    """after a gap e(k-1) is taken to be e(k): B e(k-1) is B e(k)."""
    A = (0.1 * np.eye(n)).ravel().tolist()
    B = (0.05 * np.eye(n) + 0.01).ravel().tolist()
    aug = AugmentedOutput.from_params(resolve("augmented_output", {"A": A, "B": B}))
    aug.update([0.0] * n, [1.0] * n, [1.0] * n)
    aug.resync()
    y, yd = [0.2 * (i + 1) for i in range(n)], [0.5] * n
    aug.update(y, yd, [0.6] * n)
    e = np.subtract(yd, y)
    np.testing.assert_allclose(aug.terms[1], np.reshape(B, (n, n)) @ e, rtol=1e-15)


# ------------------------------------------------------------ dead time

@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
def test_dead_time_identifier_scores_the_regressor_d_plus_1_back(n, r):
    """on a noise-free linear dead-time plant of every shape the identifier's error falls to
    ~0: y(k) is scored against the prediction made from x(k-1-d), which holds u(k-1-d)."""
    d = 2
    ident = Identifier.from_params(resolve("identifier", {
        "u_min": -1.0, "u_max": 1.0, "input_delay": d, "increment_detection": False,
        "learning_rate": 0.5}), 0, n, r)
    assert ident.nx == n * ident.params.y_taps + r * (ident.params.u_taps + d)
    G = 0.4 * np.array(GAINS[(n, r)])
    rng = np.random.default_rng(0)
    line = [np.zeros(r)] * d
    y, u, errs = np.zeros(n), np.zeros(r), []
    for _ in range(8000):
        y_hat = ident.observe(y.tolist(), u.tolist())
        if y_hat is not None and np.all(np.isfinite(y_hat)):
            errs.append(np.max(np.abs(y - y_hat)))
        u = rng.uniform(-1.0, 1.0, r)
        line.insert(0, u)
        y = 0.5 * y + G @ line.pop()
    assert np.sqrt(np.mean(np.square(errs[-500:]))) < 0.03


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
def test_dead_time_controller_steps_at_the_regressor_of_the_cause(n, r):
    """input_delay d: the step taken at sample k pairs eps(k) with J(k-1-d) and moves NNC's
    output at x_c(k-1-d) (Gauss-Newton: toward u(k-1-d) + alpha J^+ eps); the first step
    comes d samples after the first one could without dead time."""
    d = 2
    p = resolve("controller", {"u_min": -5.0, "u_max": 5.0, "warmup": 0.0, "warmup_max": 0.0,
                               "init_output_scale": 1.0, "momentum": 0.0, "anti_windup": False,
                               "input_delay": d, "feedback_detection": False})
    ctrl = Controller.from_params(p, 2, n, r)
    rng = np.random.default_rng(7)
    J = (np.eye(n, r) + 0.2 * rng.normal(size=(n, r))).ravel().tolist()
    xs, us = [], []
    for k in range(d + 1):
        y = rng.normal(size=n).tolist()
        u = ctrl.step(k, y, y, y, None if k == 0 else y, None if k == 0 else J)
        xs.append(ctrl.x.copy())
        us.append(u)
        assert ctrl.learning_rate == 0.0       # nothing caused by a command yet
    x_cause = xs[0]                            # x_c(k-1-d) for k = d + 1
    before = ctrl.net.forward(x_cause).copy()
    params = ctrl.net.params.copy()
    eps = 0.01 * rng.normal(size=n)
    y = rng.normal(size=n)
    ctrl.step(d + 1, y.tolist(), y.tolist(), y.tolist(), (y + eps).tolist(), J)
    assert not np.array_equal(ctrl.net.params, params)
    moved = np.array(ctrl.u_scale) * (ctrl.net.forward(x_cause) - before)
    assert float((np.reshape(J, (n, r)) @ moved) @ eps) > 0.0


def decoupled_config(n: int, **shared) -> dict:
    """The decoupled plant of n channels, steps on every output (the cost curve's)."""
    eye = np.eye(n).ravel()
    return {
        "/**": {"ros__parameters": {"sample_time": 0.05, "duration": 60.0, "u_min": -10.0,
                                    "u_max": 10.0, **shared}},
        "plant_sim": {"ros__parameters": {"model": "decoupled", "channels": n}},
        "reference_model": {"ros__parameters": {
            "signal": "steps", "levels": [v for k in range(4) for v in [[1.0, -1.0][k % 2]] * n],
            "step_period": 15.0, "model": "difference", "a": [0.9], "b": [0.1]}},
        "augmented_output": {"ros__parameters": {"A": (0.1 * eye).tolist(),
                                                 "B": [0.0] * (n * n)}}}


@pytest.mark.parametrize("n", [1, 2, 3])
def test_the_loop_tracks_a_dead_time_plant_of_every_size(n):
    """decoupled N with one sample of dead time, stated as input_delay: 1: the loop tracks
    (every output within 5 % of its yd range, no input chattering)."""
    traj = run_loop(from_dict(decoupled_config(n, input_delay=1), Path("dec.yaml")),
                    record_weights=False)
    assert traj.failure is None
    assert tracks(traj.summary()), traj.summary()


def test_a_one_by_one_vector_plant_equals_the_float_plant_over_the_whole_run():
    """y(k+1) = 0.9 y(k) + 0.1 u(k) written in the vector form (decoupled, one channel) and
    in the float form: every signal of the loop equal to the last bit, sample for sample,
    over the whole run, switch-in and learning included."""
    raw = decoupled_config(1, duration=60.0)
    vector = run_loop(from_dict(yaml.safe_load(yaml.safe_dump(raw)), Path("v.yaml")))
    raw["plant_sim"]["ros__parameters"] = {"model": "shape_plants:FirstOrder"}
    scalar = run_loop(from_dict(raw, Path("s.yaml")))
    switched = vector.field("controller/status", "switched_in")
    assert switched[-1] == 1.0 and np.argmax(switched) < vector.samples // 4
    assert vector.failure is None and not np.isnan(vector.y).any()
    for topic, rows in vector.signals.items():
        assert np.array_equal(rows, scalar.signals[topic], equal_nan=True), topic


@pytest.mark.parametrize("n, r", [(1, 2), (2, 1), (3, 3)], ids=["1x2", "2x1", "3x3"])
def test_the_loop_runs_plants_of_other_shapes(n, r):
    """a plant of n outputs and r inputs (n != r too) runs the loop to the end: finite, every
    command within its limits, topics at their sizes."""
    raw = decoupled_config(n, duration=60.0)
    raw["plant_sim"]["ros__parameters"] = {"model": f"shape_plants:Linear{n}x{r}"}
    traj = run_loop(from_dict(raw, Path("x.yaml")))
    assert traj.failure is None and traj.u.reshape(traj.samples, -1).shape[1] == r
    assert np.all(np.isfinite(traj.y)) and np.all(np.abs(traj.u) <= 10.0)
    assert traj.signals["sensitivity"].shape == (traj.samples, n * r)
    if n == r:
        assert tracks(traj.summary()), traj.summary()


# ------------------------------------------------------------ the compiled cores

class _NoKernel:
    """Stands for the kernel module where the blocks choose their cores: none compiled."""

    compiled = None


def reference_run(raw: dict, monkeypatch) -> object:
    """The loop with the controller's, the identifier's and eq 4's per-sample cores the
    Python references (the networks' own steps, and the sensitivity, still compiled: their
    numpy references sum in numpy's order)."""
    from neuro_mrac.core import augmented, controller, identifier
    with monkeypatch.context() as m:
        for module in (augmented, controller, identifier):
            m.setattr(module, "kernel", _NoKernel)
        return run_loop(from_dict(yaml.safe_load(yaml.safe_dump(raw)), Path("ref.yaml")))


OPTIONS = [
    {},
    {"controller": {"step_rule": "gradient", "rate_normalisation": False, "rate_a0": 0.02}},
    {"controller": {"step_rule": "gradient"}},
    {"controller": {"stability_check": True, "jacobian_floor_window": 2.0,
                    "updates_per_sample": 3, "excitation": "prbs", "jacobian_min": 0.05}},
    {"identifier": {"networks": "shared", "predict_increment": True, "increment_scale": 0.2}},
    {"identifier": {"rate_normalisation": False, "learning_rate": 0.05}},
    {"/**": {"input_delay": 2, "pipelined": True}},
]


@pytest.mark.parametrize("n, r", SHAPES, ids=IDS)
@pytest.mark.parametrize("options", OPTIONS, ids=range(len(OPTIONS)))
def test_compiled_cores_equal_their_reference_over_a_whole_run(n, r, options, monkeypatch):
    """the kernel's ControllerCore, IdentifierCore and eq 4 give a run equal to the last bit
    to the Python references', every signal and the weights, for every shape and the
    options (step rules, windows, delays, networks)."""
    if kernel.compiled is None:
        pytest.skip(f"no compiled kernel: {kernel.REASON}")
    raw = decoupled_config(n, duration=30.0)
    raw["plant_sim"]["ros__parameters"] = {"model": f"shape_plants:Linear{n}x{r}"}
    for section, values in options.items():
        raw.setdefault(section, {"ros__parameters": {}})["ros__parameters"].update(values)
    fast = run_loop(from_dict(yaml.safe_load(yaml.safe_dump(raw)), Path("fast.yaml")))
    ref = reference_run(raw, monkeypatch)
    assert fast.field("controller/status", "switched_in")[-1] == 1.0
    for topic, rows in fast.signals.items():
        assert np.array_equal(rows, ref.signals[topic], equal_nan=True), topic
