"""The core for plants of n outputs and r inputs: sizes, the vector blocks, the loop, metrics."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from neuro_mrac import topics
from neuro_mrac.cli import main as cli_main
from neuro_mrac.core.augmented import AugmentedOutput, augmented_output, is_stable
from neuro_mrac.core.config import from_dict, load_config, resolve
from neuro_mrac.core.identifier import arx_poles
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.params import PlantParams
from neuro_mrac.core.schema import ConfigError
from neuro_mrac.core.sensitivity import VectorSensitivity, controller_error_gradient
from neuro_mrac.core.vector_controller import VectorController, floored_pinv
from neuro_mrac.core.vector_identifier import VectorIdentifier, arx_fit
from neuro_mrac.core.vector_plants import (
    Decoupled,
    ScalarAdapter,
    ScalarView,
    as_scalar,
    as_vector,
)
from neuro_mrac.sweep import sweep, tracks

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

ROOT = Path(__file__).resolve().parent.parent

# Two first-order channels, Ts = 0.05 s: steps of both outputs, each through its own
# first-order model yd(k+1) = 0.9 yd(k) + 0.1 r(k).
DECOUPLED = {
    "/**": {"ros__parameters": {"sample_time": 0.05, "duration": 90.0, "u_min": -10.0,
                                "u_max": 10.0}},
    "plant_sim": {"ros__parameters": {"model": "decoupled", "channels": 2}},
    "reference_model": {"ros__parameters": {
        "signal": "steps", "levels": [1.0, -1.0, 2.0, 0.5, 0.0, 1.5], "step_period": 15.0,
        "model": "difference", "a": [0.9], "b": [0.1]}},
    "augmented_output": {"ros__parameters": {"A": [0.1, 0.0, 0.0, 0.1],
                                             "B": [0.0, 0.0, 0.0, 0.0]}},
}


def config_of(raw: dict, **sections):
    """``raw`` with ``sections`` merged into its sections' parameters."""
    out = yaml.safe_load(yaml.safe_dump(raw))
    for name, values in sections.items():
        out.setdefault(name, {"ros__parameters": {}})["ros__parameters"].update(values)
    return from_dict(out, Path("x.yaml"))


def identifier(n: int = 2, r: int = 2, **given) -> VectorIdentifier:
    p = resolve("identifier", {"u_min": -2.0, "u_max": 3.0, **given})
    ident = VectorIdentifier.from_params(p, 3, n, r)
    rng = np.random.default_rng(1)
    for net in ident.nets:
        net.params[:] = rng.normal(0.0, 0.7, net.size)
    ident.Y[:] = rng.normal(size=ident.Y.shape)
    ident.U[:] = rng.normal(size=ident.U.shape)
    ident.U[:, 0] = 0.0
    return ident


@pytest.mark.parametrize("networks", ["shared", "per_output"])
@pytest.mark.parametrize("increment", [False, True])
def test_jacobian_is_the_finite_difference_of_the_identifier(increment, networks):
    """J = dyhat(k+1)/du(k), n x r from the weights payload, equals central differences of
    NNI's de-normalised prediction in u (with and without the per-output skip units; one
    network, or one per output carried as one block network)."""
    ident = identifier(predict_increment=increment, increment_scale=0.3,
                       increment_detection=False, networks=networks)
    sens = VectorSensitivity.from_params(resolve("sensitivity", {"gate_error_ratio": 0.0}))
    u = np.array([0.4, -1.1])
    J = sens.jacobian(ident.weights_payload(), u, ident.weights_shapes)
    assert J.shape == (2, 2)

    def predict(u_vec):
        x = ident.regressor
        x[ident.u_slots] = (u_vec - ident.u_offset) / ident.u_scale
        return ident.predict(x)

    h = 1e-6
    fd = np.column_stack([(predict(u + h * e) - predict(u - h * e)) / (2 * h)
                          for e in np.eye(2)])
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-9)


def test_per_output_networks_learn_each_from_its_own_output():
    """networks: per_output: n single-output networks; an error on output 0 alone moves
    network 0 and leaves network 1 as it was, the payload's W2 stays block-diagonal, and
    each network's prediction is the payload network's output row."""
    ident = identifier(networks="per_output", increment_detection=False)
    assert len(ident.nets) == 2 and all(net.n_out == 1 for net in ident.nets)
    h = ident.params.hidden
    assert ident.weights_shapes[:4] == ((2 * h, ident.nx), (2 * h,), (2, 2 * h), (2,))
    with pytest.raises(AttributeError, match="per_output"):
        ident.net   # noqa: B018 - the shared network's accessor refuses
    before = [net.params.copy() for net in ident.nets]
    x = ident.regressor
    ident.predict(x)                        # the forward pass the step learns at
    ident._learn(np.array([0.3, 0.0]))
    assert not np.array_equal(ident.nets[0].params, before[0])
    np.testing.assert_array_equal(ident.nets[1].params, before[1])
    payload = ident.weights_payload()
    sizes = [int(np.prod(s)) for s in ident.weights_shapes[:4]]
    W1, b1, W2, b2 = (payload[a:a + n].reshape(shape) for a, n, shape in
                      zip(np.cumsum([0, *sizes[:-1]]), sizes, ident.weights_shapes[:4],
                          strict=True))
    assert not W2[0, h:].any() and not W2[1, :h].any()
    out = W2 @ np.tanh(W1 @ x + b1) + b2
    np.testing.assert_allclose(ident.y_offset + ident.y_scale * out, ident.predict(x),
                               rtol=1e-12)


def test_per_output_is_the_shared_network_for_one_output():
    """For n = 1 both choices are one network: the same predictions, bit for bit."""
    a = identifier(1, 1, networks="shared", increment_detection=False)
    b = identifier(1, 1, networks="per_output", increment_detection=False)
    assert len(b.nets) == 1 and b.nets[0].n_out == 1
    for k in range(50):
        y, u = np.array([np.sin(0.1 * k)]), np.array([np.cos(0.07 * k)])
        ya, yb = a.observe(y, u), b.observe(y, u)
        assert (ya is None and yb is None) or np.array_equal(ya, yb)


def test_controller_gradient_is_the_finite_difference_of_eps_squared():
    """-2 J^T eps (eq 11 with F_c = eps^T eps) back-propagated through NNC equals central
    differences of F_c = |eps - J (u(w) - u(w0))|^2 in NNC's weights."""
    p = resolve("controller", {"u_min": -1.0, "u_max": 2.0, "init_output_scale": 1.0})
    ctrl = VectorController.from_params(p, 0, 2, 2)
    net, rng = ctrl.net, np.random.default_rng(4)
    x = rng.normal(size=net.n_in)
    J, eps = np.array([[0.8, -0.3], [0.2, 1.1]]), np.array([0.5, -0.25])
    u0 = ctrl.u_offset + ctrl.u_scale * net.forward(x).copy()

    def cost(w):
        saved = net.params.copy()
        net.params[:] = w
        d = eps - J @ (ctrl.u_offset + ctrl.u_scale * net.forward(x) - u0)
        net.params[:] = saved
        return float(d @ d)

    net.forward(x)
    dF_du = controller_error_gradient(eps, J)
    np.testing.assert_allclose(dF_du, -2.0 * J.T @ eps)
    grad = net.backward(dF_du * ctrl.u_scale).copy()
    w0, h = net.params.copy(), 1e-6
    fd = np.array([(cost(w0 + h * e) - cost(w0 - h * e)) / (2 * h) for e in np.eye(net.size)])
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-8)


def test_augmented_output_with_2x2_matrices_by_hand():
    """eq 4 with A, B 2 x 2: ym(k+1) = yd(k+1) - A e(k) - B e(k-1), worked by hand."""
    A = np.array([[0.1, 0.2], [0.0, 0.3]])
    B = np.array([[0.05, 0.0], [0.01, 0.02]])
    e, e_prev, yd_next = np.array([1.0, -2.0]), np.array([0.5, 1.0]), np.array([3.0, 4.0])
    # A e = (0.1 - 0.4, -0.6) = (-0.3, -0.6); B e(k-1) = (0.025, 0.005 + 0.02) = (0.025, 0.025)
    np.testing.assert_allclose(augmented_output(yd_next, e, e_prev, A, B),
                               [3.0 + 0.3 - 0.025, 4.0 + 0.6 - 0.025])
    block = AugmentedOutput.from_params(resolve("augmented_output", {
        "A": A.ravel().tolist(), "B": B.ravel().tolist()}))
    block.update(np.array([0.0, 0.0]), e_prev, yd_next)        # y = 0: e(k-1) = e_prev
    ym = block.update(np.array([2.0, 1.0]), np.array([3.0, -1.0]), yd_next)   # e = (1, -2)
    np.testing.assert_allclose(ym, [3.275, 4.575])
    np.testing.assert_allclose(block.terms[0], [-0.3, -0.6])


def test_eigenvalue_check_refuses_an_unstable_2x2_pair():
    """A = 0.5 I and B with zero diagonal pass entry by entry, but z^2 - 0.5 z - 0.8 (B's
    eigenvalue 0.8) has a root at 1.18: the companion matrix's eigenvalues refuse it."""
    A, B = 0.5 * np.eye(2), np.array([[0.0, 0.8], [0.8, 0.0]])
    assert not is_stable(A, B)
    assert is_stable(A, 0.1 * B)
    with pytest.raises(ConfigError, match="root outside the unit"):
        config_of(DECOUPLED, augmented_output={"A": A.ravel().tolist(),
                                               "B": B.ravel().tolist()})


@pytest.mark.parametrize("raw, sections, match", [
    ("siso", {"augmented_output": {"A": [0.1, 0.0, 0.0, 0.1], "B": [0.0] * 4}},
     r"augmented_output: 'A' is 2 x 2; eq 4 needs it n x n = 1 x 1"),
    ("mimo", {"/**": {"u_min": [-1.0, -1.0, -1.0]}},
     r"'u_min' has 3 entries; the plant has 2 inputs"),
    ("mimo", {"identifier": {"y_scale": [1.0]}}, r"'y_scale' has 1 entries; the plant has 2 "
     "outputs"),
    ("mimo", {"/**": {"input_delay": 1}}, r"'input_delay' = 1 is refused for n = 2, r = 2"),
    ("mimo", {"/**": {"u_min": [-1.0, 5.0], "u_max": [1.0, 4.0]}},
     r"'u_min' = \[-1.0, 5.0\] must be below 'u_max'"),
    ("mimo", {"reference_model": {"levels": [1.0, 2.0, 3.0]}}, "not a whole number of 2-vectors"),
    ("mimo", {"reference_model": {"model": "state_space"}}, "state_space' is single-output"),
])
def test_size_errors_are_one_line_at_load(raw, sections, match):
    """every cross-size mistake is a one-line ConfigError naming the key, at load."""
    base = {"siso": {}, "mimo": DECOUPLED}[raw]
    with pytest.raises(ConfigError, match=match) as info:
        config_of(base, **{("/**" if k == "/**" else k): v for k, v in sections.items()})
    assert "\n" not in str(info.value)


def test_sizes_come_from_the_plant_and_one_entry_lists_are_numbers():
    """decoupled declares N x N; a 1 x 1 plant's one-entry list is the plain number."""
    c = config_of(DECOUPLED, plant_sim={"channels": 3}, augmented_output={
        "A": (0.1 * np.eye(3)).ravel().tolist(), "B": [0.0] * 9})
    assert (c.n_outputs, c.n_inputs) == (3, 3)
    siso = config_of({}, **{"/**": {"u_min": [-2.0], "u_max": [2.0]}})
    assert (siso.n_outputs, siso.n_inputs) == (1, 1)
    assert siso.params("controller")["u_min"] == -2.0


def test_topic_columns_are_todays_fields_for_siso():
    """n = r = 1: every topic's columns are exactly its fields; n = r = 2: sized."""
    for t in topics.DATA_TOPICS:
        assert t.columns(1, 1) == t.fields
    assert topics.PLANT_OUTPUT.columns(2, 3) == ("y.0", "y.1", "u_applied.0", "u_applied.1",
                                                 "u_applied.2")
    assert topics.SENSITIVITY.columns(2, 2) == ("dyhat_du.0.0", "dyhat_du.0.1",
                                                "dyhat_du.1.0", "dyhat_du.1.1")


def test_a_float_plant_still_runs_and_runs_through_the_adapter():
    """a 1 x 1 plant of today's float form runs the SISO loop ((N,) signals) as before, and
    the vector loop through ScalarAdapter."""
    c = load_config(ROOT / "config" / "example2.yaml", {"duration": 0.5})
    siso = run_loop(c, record_weights=False)
    assert siso.y.shape == (siso.samples,) and siso.u.shape == (siso.samples,)
    vec = run_loop(c, record_weights=False, vector=True)
    assert vec.y.shape == (vec.samples,) and np.all(np.isfinite(vec.y))   # 1 x 1: (N,)
    np.testing.assert_array_equal(vec.y[:5], siso.y[:5])    # the same warm-up start
    plant = as_vector(type("P", (), {"reset": lambda s: 1.5, "step": lambda s, u: 2 * u})())
    assert isinstance(plant, ScalarAdapter)
    assert plant.reset().tolist() == [1.5] and plant.step(np.array([2.0])).tolist() == [4.0]


def test_decoupled_two_channels_track_in_sim():
    """decoupled N = 2, facts only besides A and B: every output's rmse_last_third within
    5 % of its own yd range, no input chattering; the summary carries both outputs."""
    traj = run_loop(config_of(DECOUPLED), record_weights=False)
    assert traj.y.shape == (traj.samples, 2) and traj.u.shape == (traj.samples, 2)
    s = traj.summary()
    assert len(s["outputs"]) == 2 and len(s["inputs"]) == 2
    assert s["rmse_last_third"] == max(o["rmse_last_third"] for o in s["outputs"])
    assert tracks(s), s


def test_decoupled_plant_and_arx_fit():
    """the plant's one-step Jacobian is 0.1 (I + c (ones - I)/(N - 1)); for one output the
    vector ARX fit is the identifier's ARX(2, 2) (a1 + a2 and the spectral radius)."""
    p = config_of(DECOUPLED, plant_sim={"coupling": 0.5}).params("plant_sim")
    plant = Decoupled(type("P", (), p)(), None)
    plant.reset()
    np.testing.assert_allclose(plant.step(np.array([1.0, 0.0])), [0.1, 0.05])
    rng = np.random.default_rng(0)
    y, u = rng.normal(size=(300, 1)), rng.normal(size=(300, 1))
    ratio, radius = arx_fit(y, u)
    want = arx_poles(list(zip(y[:, 0], u[:, 0], strict=True)), 0)
    assert (float(ratio[0]), radius) == pytest.approx(want, rel=1e-9)


def test_floored_pseudo_inverse():
    """1 x 1: sign kept, |J| floored; a zero Jacobian gives no step."""
    np.testing.assert_allclose(floored_pinv(np.array([[-0.01]]), 0.5), [[-2.0]])
    assert floored_pinv(np.zeros((2, 2)), 0.0) is None
    J = np.array([[2.0, 0.0], [0.0, 4.0]])
    np.testing.assert_allclose(floored_pinv(J, 0.0), np.linalg.inv(J))


def test_node_graph_refuses_a_realtime_mimo_config(tmp_path, capsys):
    """neuro-mrac run of a MIMO config in realtime: one line at load, exit 2, nothing started.

    (In lockstep the graph runs it: test_graph_mimo.)
    """
    path = tmp_path / "dec.yaml"
    path.write_text(yaml.safe_dump(DECOUPLED))
    assert cli_main(["run", str(path), "--mode", "realtime"]) == 2
    err = capsys.readouterr().err.strip()
    assert "n = 2, r = 2 runs as a node graph in lockstep mode only" in err, err
    assert "\n" not in err


@pytest.mark.parametrize("section, values", [
    ("controller", {"step_rule": "gradient"}),
    ("controller", {"step_rule": "gradient", "rate_normalisation": False, "rate_a0": 0.01}),
    ("controller", {"stability_check": True, "jacobian_floor_window": 2.0}),
    ("controller", {"updates_per_sample": 3, "excitation": "prbs", "jacobian_min": 0.05}),
    ("controller", {"limit_reexcite": 0.0, "anti_windup": False, "feedback_detection": False}),
    ("identifier", {"predict_increment": True, "increment_scale": 0.5}),
    ("identifier", {"rate_normalisation": False, "learning_rate": 0.05,
                    "increment_detection": False}),
    ("sensitivity", {"gate_error_ratio": 0.0}),
    ("/**", {"pipelined": True, "u_min": [-10.0, -5.0], "u_max": [10.0, 5.0],
             "y_min": [-3.0, -3.0], "y_max": 3.0}),
])
def test_every_option_runs_in_vector_form(section, values):
    """each robustness option away from its default runs the vector loop to the end with
    finite signals (no option takes a SISO-only path for n = r = 2)."""
    c = config_of(DECOUPLED, **{section: values, "/**": {"duration": 20.0,
                                                         **(values if section == "/**"
                                                            else {})}})
    traj = run_loop(c, record_weights=False)
    assert traj.failure is None
    assert np.all(np.isfinite(traj.y)) and np.all(np.isfinite(traj.u))
    assert np.all(traj.u >= np.asarray(c.params("controller")["u_min"]))


def test_sweep_json_carries_every_output(tmp_path):
    """the sweep's runs carry `outputs` (per output) beside the overall figures."""
    path = tmp_path / "dec.yaml"
    path.write_text(yaml.safe_dump(DECOUPLED))
    result = sweep(path, [0], duration=30.0, jobs=1)
    run = result["runs"][0]
    assert [set(o) >= {"rmse_last_third", "rmse", "yd_peak_to_peak"} for o in run["outputs"]] \
        == [True, True]
    assert run["rmse_last_third"] == max(o["rmse_last_third"] for o in run["outputs"])


def test_a_sinusoid_drives_every_output_alike():
    """signal: sin (its default levels are no n-vectors, and need not be) in a 2x2 loop."""
    cfg = config_of(DECOUPLED, reference_model={"signal": "sin", "amplitude": 1.0,
                                                "frequency": 0.5}, **{"/**": {"duration": 2.0}})
    yd = run_loop(cfg, record_weights=False).yd
    assert yd.shape == (40, 2) and np.array_equal(yd[:, 0], yd[:, 1])
    assert np.ptp(yd[:, 0]) > 0.0


def test_a_one_by_one_plant_of_the_vector_form_runs_the_siso_loop():
    """``decoupled`` with one channel (reset() -> shape (1,), step takes shape (1,)) is a
    1 x 1 plant: the SISO loop steps it through ``as_scalar`` and tracks; the vector loop
    runs it as it is, from the same start."""
    cfg = config_of(DECOUPLED, plant_sim={"channels": 1},
                    augmented_output={"A": [0.1], "B": [0.0]})
    assert (cfg.n_outputs, cfg.n_inputs) == (1, 1)
    siso = run_loop(cfg, record_weights=False)
    assert siso.y.shape == (siso.samples,)
    s = siso.summary()
    assert not s["diverged"] and s["rmse_last_third"] < 0.05 * s["yd_peak_to_peak"], s
    vec = run_loop(cfg, record_weights=False, vector=True)
    np.testing.assert_array_equal(vec.y[:5], siso.y[:5])
    view = as_scalar(Decoupled(PlantParams.of(resolve("plant_sim", {"model": "decoupled",
                                                                   "channels": 1}))))
    assert isinstance(view, ScalarView) and isinstance(view.reset(), float)
    assert view.step(1.0) == pytest.approx(0.1)
