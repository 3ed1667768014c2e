import numpy as np
import pytest

from neuro_mrac.core.mlp import MLP

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)


@pytest.fixture(params=[True, False], ids=["kernel", "numpy"])
def net(request):
    """The same network, on the compiled kernel (when built) and on the numpy reference."""
    return MLP(4, 6, 1, np.random.default_rng(3), compiled=request.param)


def loss(net, x, target):
    return float((net.forward(x)[0] - target) ** 2)


def test_backward_matches_finite_differences(net):
    """the parameter gradient of eq 9-10 equals a central finite difference."""
    rng = np.random.default_rng(0)
    x, target = rng.normal(size=4), 0.7
    out = net.forward(x)[0]
    grad = net.backward(2.0 * (out - target)).copy()
    h = 1e-6
    numeric = np.empty_like(grad)
    for i in range(net.size):
        net.params[i] += h
        f_plus = loss(net, x, target)
        net.params[i] -= 2 * h
        f_minus = loss(net, x, target)
        net.params[i] += h
        numeric[i] = (f_plus - f_minus) / (2 * h)
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-8)


def test_input_jacobian_matches_finite_differences(net):
    """d out / d x equals a central finite difference."""
    x = np.random.default_rng(1).normal(size=4)
    net.forward(x)
    jac = net.input_jacobian()[0].copy()
    h = 1e-6
    numeric = []
    for i in range(4):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        numeric.append((net.forward(xp)[0] - net.forward(xm)[0]) / (2 * h))
    np.testing.assert_allclose(jac, numeric, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "numpy"])
def test_train_step_is_eq8_by_hand(compiled):
    """two momentum steps equal eq 8 computed by hand on a 1-1-1 network."""
    net = MLP(1, 1, 1, np.random.default_rng(0), compiled=compiled)
    net.W1[:] = 0.5
    net.b1[:] = 0.1
    net.W2[:] = -0.3
    net.b2[:] = 0.2
    alpha, gamma, x, s2 = 0.1, 0.25, 0.8, 0.6
    a1 = np.tanh(0.5 * x + 0.1)
    # dF/d[W1, b1, W2, b2] = [s1 x, s1, s2 a1, s2], s1 = (1 - a1^2) W2 s2 (eq 10)
    s1 = (1 - a1 ** 2) * -0.3 * s2
    g = np.array([s1 * x, s1, s2 * a1, s2])
    dw1 = -(1 - gamma) * alpha * g
    net.forward(np.array([x]))
    net.train_step(s2, alpha, gamma)
    np.testing.assert_allclose([net.W1[0, 0], net.b1[0], net.W2[0, 0], net.b2[0]],
                               np.array([0.5, 0.1, -0.3, 0.2]) + dw1, rtol=1e-12)
    # second step: same gradient input, momentum carries gamma * previous change
    w = np.array([net.W1[0, 0], net.b1[0], net.W2[0, 0], net.b2[0]])
    a1 = np.tanh(w[0] * x + w[1])
    s1 = (1 - a1 ** 2) * w[2] * s2
    g = np.array([s1 * x, s1, s2 * a1, s2])
    dw2 = gamma * dw1 - (1 - gamma) * alpha * g
    net.forward(np.array([x]))
    net.train_step(s2, alpha, gamma)
    np.testing.assert_allclose([net.W1[0, 0], net.b1[0], net.W2[0, 0], net.b2[0]], w + dw2,
                               rtol=1e-12)


def test_wire_layout_round_trip(net):
    """weights written in the wire layout read back to the same network."""
    flat = np.empty(net.size)
    net.write_weights(flat)
    other = MLP(4, 6, 1, np.random.default_rng(99), compiled=net._k is not None)
    other.read_weights(flat)
    x = np.arange(4.0)
    assert other.forward(x)[0] == net.forward(x)[0]
    h, n = 6, 4
    np.testing.assert_array_equal(flat[:h * n].reshape(h, n), net.W1)
    np.testing.assert_array_equal(flat[h * n:h * n + h], net.b1)


@pytest.mark.parametrize("bad", [{"n_in": 0}, {"hidden": 0}, {"n_out": 0}])
def test_rejects_empty_layers(bad):
    """a layer of size zero is a clear ValueError naming it."""
    sizes = {"n_in": 2, "hidden": 3, "n_out": 1, **bad}
    with pytest.raises(ValueError, match=next(iter(bad))):
        MLP(sizes["n_in"], sizes["hidden"], sizes["n_out"], np.random.default_rng(0))
