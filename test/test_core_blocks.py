import numpy as np
import pytest

from neuro_mrac.core.augmented import AugmentedOutput, augmented_output
from neuro_mrac.core.config import resolve
from neuro_mrac.core.error_dynamics import is_stable
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.core.schema import ConfigError
from neuro_mrac.core.sensitivity import Sensitivity, controller_error_gradient

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

# eq 11's Jacobian alone: the sensitivity block without its sanity gate.
UNGATED = resolve("sensitivity", {"gate_error_ratio": 0.0})


def test_augmented_output_eq4_and_error_dynamics():
    """eq 4 and eq 12: with eps = 0 the error obeys e(k+1) = A e(k) + B e(k-1)."""
    A, B = np.array([[0.3]]), np.array([[0.1]])
    e, e_prev, yd_next = np.array([0.5]), np.array([-0.2]), np.array([1.0])
    ym = augmented_output(yd_next, e, e_prev, A, B)
    y_next = ym  # eps(k+1) = ym - y = 0
    np.testing.assert_allclose(yd_next - y_next, A @ e + B @ e_prev)


def test_augmented_block_of_one_output_is_eq4_in_floats():
    """n = 1: ym(k+1) = yd(k+1) - A e(k) - B e(k-1) exactly as the float expression."""
    blk = AugmentedOutput.from_params(resolve("augmented_output", {"A": [0.1], "B": [0.05]}))
    got = [blk.update([y], [yd], [ydn]) for y, yd, ydn in [(0.1, 0.3, 0.4), (0.2, 0.5, 0.6)]]
    e0, e1 = 0.3 - 0.1, 0.5 - 0.2
    assert got[0] == [0.4 - 0.1 * e0 - 0.05 * 0.0]
    assert got[1] == [0.6 - 0.1 * e1 - 0.05 * e0]
    assert blk.terms == ([0.1 * e1], [0.05 * e0])


def test_unstable_error_dynamics_rejected():
    """A, B whose z^2 - Az - B has a root outside the unit disc are refused."""
    assert not is_stable(np.array([[1.5]]), np.array([[0.0]]))
    with pytest.raises(ConfigError, match="unit disc"):
        AugmentedOutput.from_params(resolve("augmented_output", {"A": [1.2], "B": [0.1]}))


def test_switching_reference_model_eq19_20():
    """Example 1's model switches coefficients at t = 8 s."""
    p = resolve("reference_model", {"sample_time": 1.0, "a": [0.2, 0.2], "b": [1.0],
                                    "switch_time": 2.0, "a_after": [0.5], "b_after": [0.5],
                                    "signal": "steps", "levels": [1.0], "step_period": 100.0})
    ref = ReferenceModel.from_params(p)
    yd = [ref.sample(k)[2][0] for k in range(4)]
    assert yd[0] == 1.0                     # 0.2*0 + 0.2*0 + 1
    assert yd[1] == pytest.approx(0.2 * 1.0 + 1.0)
    assert yd[2] == pytest.approx(0.5 * 1.2 + 0.5)   # switched at t = 2
    assert yd[3] == pytest.approx(0.5 * 1.1 + 0.5)


@pytest.mark.parametrize("signal, t, expected", [
    ("example3", 2.0, 0.5 * (0.5 * np.sin(2.0) + np.cos(0.4))),
    ("example4", 2.0, 0.5 * np.sin(2.0) + np.cos(0.4)),
])
def test_static_sin_models(signal, t, expected):
    """eq 27-28 and 31-32: yd = gain sin(r(t))."""
    ref = ReferenceModel.from_params(resolve("reference_model", {
        "signal": signal, "model": "static_sin", "gain": 5.0, "sample_time": 1.0}))
    for k in range(int(t)):
        ref.sample(k)
    assert ref.sample(int(t))[1][0] == pytest.approx(5.0 * np.sin(expected), rel=1e-12)


def test_state_space_reference_eq6():
    """x(k+1) = A x + B r, yd = C x."""
    ref = ReferenceModel.from_params(resolve("reference_model", {
        "model": "state_space", "ss_A": [0.5], "ss_B": [1.0], "ss_C": [2.0],
        "signal": "steps", "levels": [1.0], "sample_time": 1.0}))
    assert [ref.sample(k)[2][0] for k in range(3)] == pytest.approx([2.0, 3.0, 3.5])


def identifier(**kw):
    return Identifier.from_params(resolve("identifier", {"hidden": 4, **kw}), seed=5)


def test_sensitivity_is_the_identifier_derivative():
    """dy_hat(k+1)/du(k) from the weights message equals a finite difference of NNI."""
    ident = identifier(u_scale=2.0, u_offset=0.3, y_scale=1.5, y_offset=-0.2)
    for y, u in [(0.1, 0.0), (0.3, 0.5), (0.2, -0.4), (0.25, 0.1)]:
        ident.observe([y], [u])
    payload = ident.weights_payload().copy()
    u = 0.7
    [jac] = Sensitivity.from_params(UNGATED).jacobian(payload, [u], ident.weights_shapes)
    slot = ident.ny

    def y_hat(uu):
        x = ident.x.copy()
        x[slot] = (uu - ident.u_offset[0]) / ident.u_scale[0]
        return ident.predict(x)[0]

    h = 1e-6
    assert jac == pytest.approx((y_hat(u + h) - y_hat(u - h)) / (2 * h), rel=1e-6)


def test_identifier_learns_a_linear_plant():
    """online MBP brings the one-step prediction error of y(k+1)=0.5y+u down."""
    ident = identifier(learning_rate=0.05, momentum=0.1)
    rng = np.random.default_rng(0)
    y, u_prev, errors = 0.0, 0.0, []
    for _ in range(6000):
        y_hat = ident.observe([y], [u_prev])
        if y_hat is not None:
            errors.append(abs(y - y_hat[0]))
        u = rng.uniform(-1, 1)
        y, u_prev = 0.5 * y + u, u
    assert np.mean(errors[-500:]) < 0.2 * np.mean(errors[:500])


def test_controller_error_gradient_sign():
    """dF_c/du = -2 eps J: a positive error and Jacobian push u up (gradient negative)."""
    assert controller_error_gradient([0.5], [2.0]) == [-2.0]
