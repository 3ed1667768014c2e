"""The identifier rolled forward on its own predictions (core.rollout): values and tangents."""

import numpy as np
import pytest

from neuro_mrac.core.config import resolve
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.rollout import PayloadNetwork, horizon_points, rollout
from neuro_mrac.core.sensitivity import Sensitivity

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

UNGATED = resolve("sensitivity", {"gate_error_ratio": 0.0})


def random_payload(n: int, r: int, ny: int = 3, nu: int = 2, hidden: int = 7,
                   seed: int = 1) -> tuple[np.ndarray, tuple]:
    """A weights payload of n outputs and r inputs with random weights, regressor and scales."""
    rng = np.random.default_rng(seed)
    nx = n * ny + r * nu
    W1 = rng.normal(size=(hidden, nx)) * 0.4
    b1 = rng.normal(size=hidden) * 0.1
    W2 = rng.normal(size=(n, hidden)) * 0.4
    b2 = rng.normal(size=n) * 0.1
    x = rng.normal(size=nx) * 0.5
    slots = n * ny + nu * np.arange(r)
    x[slots] = 0.0
    if n == r == 1:
        meta = np.array([float(ny), 0.5, 2.0, 1.5])
    else:
        meta = np.concatenate([slots, rng.normal(size=r), rng.uniform(0.5, 3.0, r),
                               rng.uniform(0.5, 3.0, n)])
    shapes = ((hidden, nx), (hidden,), (n, hidden), (n,), (nx,), (3 * r + n,))
    return np.concatenate([W1.ravel(), b1, W2.ravel(), b2, x, meta]), shapes


def predictions(net: PayloadNetwork, u: np.ndarray, h: int) -> np.ndarray:
    """y_hat(k+1) .. y_hat(k+h) (normalised), u held: the rollout's values, stepped by hand."""
    x = net.x.copy()
    un = (u - net.u_offset) / net.u_scale
    out = []
    for _ in range(h):
        x[net.u_slots] = un
        y = net.W2 @ np.tanh(net.W1 @ x + net.b1) + net.b2
        out.append(y)
        for heads, taps, new in ((net.y_heads, net.y_taps, y), (net.u_slots, net.u_taps, un)):
            for i, s in enumerate(heads):
                x[s + 1:s + taps] = x[s:s + taps - 1].copy()
                x[s] = new[i]
    return net.y_scale * np.array(out)


@pytest.mark.parametrize("n, r", [(1, 1), (2, 2), (2, 1), (1, 3)])
def test_step_sensitivities_are_the_finite_differences_of_the_held_rollout(n, r):
    """S_j = d y_hat(k+j) / d u(k), u held, equals central differences of the predictions."""
    payload, shapes = random_payload(n, r)
    net = PayloadNetwork.of(payload, shapes)
    u = np.linspace(-0.4, 0.7, r)
    steps = horizon_points(40, 9)
    ro = rollout(net, u, steps)
    assert ro.S.shape == (len(steps), n, r) and ro.y_free.shape == (len(steps), n)
    du = 1e-6
    for c in range(r):
        e = du * np.eye(r)[c]
        fd = (predictions(net, u + e, 40) - predictions(net, u - e, 40)) / (2 * du)
        np.testing.assert_allclose(ro.S[:, :, c], fd[steps - 1], rtol=1e-6, atol=1e-9)
    y = predictions(net, u, 40)
    np.testing.assert_allclose(ro.y_free, y[steps - 1] - y[0], rtol=1e-12, atol=1e-12)


def test_the_first_step_is_eq_11s_jacobian():
    """S_1 is the sensitivity block's J(k) = dy_hat(k+1)/du(k), one input and output or n x r."""
    payload, shapes = random_payload(1, 1)
    ro = rollout(PayloadNetwork.of(payload, shapes), np.array([0.3]), np.array([1, 2]))
    j = Sensitivity.from_params(UNGATED).jacobian(payload.copy(), [0.3], shapes)
    assert ro.S[0, 0, 0] == pytest.approx(j[0], rel=1e-12)
    payload, shapes = random_payload(2, 2)
    u = np.array([0.3, -0.2])
    ro = rollout(PayloadNetwork.of(payload, shapes), u, np.array([1]))
    J = Sensitivity.from_params(UNGATED, 2, 2).jacobian(payload.copy(), u.tolist(), shapes)
    np.testing.assert_allclose(ro.S[0], np.reshape(J, (2, 2)), rtol=1e-12)


@pytest.mark.parametrize("increment", [False, True])
def test_a_real_identifiers_payload_rolls_as_the_identifier_predicts(increment):
    """The payload of a learned identifier (its increment form's skip unit included) rolls
    forward as the identifier's own predict() stepped on its own predictions."""
    p = resolve("identifier", {"u_min": -2.0, "u_max": 2.0, "predict_increment": increment,
                               "increment_scale": 0.2, "increment_detection": False})
    ident = Identifier.from_params(p, 3)
    rng = np.random.default_rng(0)
    y, u = 0.0, 0.0
    for _ in range(300):
        ident.observe([y], [u])
        u = float(rng.uniform(-2, 2))
        y = 0.8 * y + 0.3 * np.tanh(u)
    ident.observe([y], [u])
    net = PayloadNetwork.of(ident.weights_payload(), ident.weights_shapes)
    u_k = 0.6
    ro = rollout(net, np.array([u_k]), np.arange(1, 13))
    x = ident.x.copy()
    un = (u_k - ident.u_offset[0]) / ident.u_scale[0]
    want = []
    for _ in range(12):
        x[ident.ny] = un
        y_hat = ident.predict(x)[0]
        want.append(y_hat)
        x[1:ident.ny] = x[:ident.ny - 1].copy()
        x[0] = (y_hat - ident.y_offset[0]) / ident.y_scale[0]
        x[ident.ny + 1:] = x[ident.ny:-1].copy()
    want = np.array(want)
    # the skip unit is tanh(g x) / g, exact to ~(g x)^2 / 3 (core.identifier.SKIP_GAIN)
    np.testing.assert_allclose(ro.y_free[:, 0], want - want[0], rtol=1e-6, atol=1e-9)


def test_horizon_points_start_at_one_and_end_at_h():
    """every step up to the number of points, else 1 and an even spread to h, increasing."""
    assert horizon_points(1, 5).tolist() == [1]
    assert horizon_points(3, 3).tolist() == [1, 2, 3]
    for h, m in [(4, 2), (30, 20), (1000, 20), (7, 6)]:
        pts = horizon_points(h, m)
        assert pts[0] == 1 and pts[-1] == h and len(pts) <= m
        assert np.all(np.diff(pts) > 0)
    with pytest.raises(ValueError, match="must be >= 1"):
        horizon_points(0, 3)
