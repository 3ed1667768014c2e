"""Plants of n outputs and r inputs: sizes at load, eq 4 with matrices, the loop, metrics.

The blocks over a matrix of shapes are test_core_shapes.py.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

from neuro_mrac import topics
from neuro_mrac.cli import main as cli_main
from neuro_mrac.core.arx import arx_fit
from neuro_mrac.core.augmented import AugmentedOutput, augmented_output
from neuro_mrac.core.config import from_dict, load_config, resolve
from neuro_mrac.core.error_dynamics import is_stable
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.metrics import summarize_vector
from neuro_mrac.core.params import PlantParams
from neuro_mrac.core.schema import ConfigError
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


def test_per_output_networks_learn_each_from_its_own_output():
    """networks: per_output: n single-output networks on one input buffer; an error on
    output 0 alone moves network 0 and leaves network 1 as it was, the payload's W2 stays
    block-diagonal, and its network's output is the identifier's prediction."""
    p = resolve("identifier", {"u_min": -2.0, "u_max": 3.0, "networks": "per_output",
                               "increment_detection": False})
    ident = Identifier.from_params(p, 3, 2, 2)
    rng = np.random.default_rng(1)
    for net in ident.nets:
        net.params[:] = rng.normal(0.0, 0.7, net.size)
    ident.x[:] = rng.normal(size=ident.nx)
    assert len(ident.nets) == 2 and all(net.n_out == 1 for net in ident.nets)
    assert ident.nets[0].xa is ident.nets[1].xa
    h = ident.params.hidden
    assert ident.weights_shapes[:4] == ((2 * h, ident.nx), (2 * h,), (2, 2 * h), (2,))
    with pytest.raises(AttributeError, match="per_output"):
        ident.net   # noqa: B018 - the shared network's accessor refuses
    before = [net.params.copy() for net in ident.nets]
    x = ident.x.copy()
    ident.predict(x)                        # the forward pass the step learns at
    ident._learn([0.3, 0.0])
    assert not np.array_equal(ident.nets[0].params, before[0])
    np.testing.assert_array_equal(ident.nets[1].params, before[1])
    payload = ident.weights_payload()
    sizes = [int(np.prod(s)) for s in ident.weights_shapes[:4]]
    W1, b1, W2, b2 = (payload[a:a + n].reshape(shape) for a, n, shape in
                      zip(np.cumsum([0, *sizes[:-1]]), sizes, ident.weights_shapes[:4],
                          strict=True))
    assert not W2[0, h:].any() and not W2[1, :h].any()
    out = W2 @ np.tanh(W1 @ x + b1) + b2
    np.testing.assert_allclose(np.array(ident.y_offset) + np.array(ident.y_scale) * out,
                               ident.predict(x), rtol=1e-12)


def test_per_output_is_the_shared_network_for_one_output():
    """For n = 1 both choices are one network: the same predictions, bit for bit."""
    a, b = (Identifier.from_params(resolve("identifier", {"networks": kind,
                                                          "increment_detection": False}), 3)
            for kind in ("shared", "per_output"))
    assert len(b.nets) == 1 and b.nets[0].n_out == 1
    for k in range(50):
        y, u = [np.sin(0.1 * k)], [np.cos(0.07 * k)]
        assert a.observe(y, u) == b.observe(y, u)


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
    block.update([0.0, 0.0], e_prev.tolist(), yd_next.tolist())   # y = 0: e(k-1) = e_prev
    ym = block.update([2.0, 1.0], [3.0, -1.0], yd_next.tolist())   # e = (1, -2)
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


def test_a_float_plant_runs_with_floats_and_adapters_give_each_form():
    """a 1 x 1 plant of the float form runs the loop ((N,) signals), stepped with floats;
    ScalarAdapter gives it the vector form, ScalarView a 1 x 1 vector plant the float one."""
    c = load_config(ROOT / "config" / "example2.yaml", {"duration": 0.5})
    traj = run_loop(c, record_weights=False)
    assert traj.y.shape == (traj.samples,) and traj.u.shape == (traj.samples,)
    plant = as_vector(type("P", (), {"reset": lambda s: 1.5, "step": lambda s, u: 2 * u})())
    assert isinstance(plant, ScalarAdapter)
    assert plant.reset().tolist() == [1.5] and plant.step(np.array([2.0])).tolist() == [4.0]
    view = as_scalar(Decoupled(PlantParams.of(resolve("plant_sim", {"model": "decoupled",
                                                                   "channels": 1}))))
    assert isinstance(view, ScalarView) and isinstance(view.reset(), float)
    assert view.step(1.0) == pytest.approx(0.1)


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
    ARX fit is the scalar least squares of y(k) on y(k-1), y(k-2), u(k-1-d), u(k-2-d) (a1 + a2,
    and the largest root of z^2 - a1 z - a2)."""
    p = config_of(DECOUPLED, plant_sim={"coupling": 0.5}).params("plant_sim")
    plant = Decoupled(type("P", (), p)(), None)
    plant.reset()
    np.testing.assert_allclose(plant.step(np.array([1.0, 0.0])), [0.1, 0.05])
    rng = np.random.default_rng(0)
    y, u = rng.normal(size=(300, 1)), rng.normal(size=(300, 1))
    for d in (0, 2):
        ratios, radius = arx_fit(y, u, d)
        k = np.arange(d + 2, 300)       # y(k) on y(k-1), y(k-2), u(k-1-d), u(k-2-d), 1
        rows = np.column_stack([y[k - 1, 0], y[k - 2, 0], u[k - d, 0], u[k - d - 1, 0],
                                np.ones(len(k))])
        a1, a2 = np.linalg.lstsq(rows, y[k, 0], rcond=None)[0][:2]
        assert ratios == pytest.approx((a1 + a2,), rel=1e-9)
        assert radius == pytest.approx(max(abs(np.roots([1.0, -a1, -a2]))), rel=1e-9)


def test_a_realtime_mimo_config_is_not_refused_at_load(tmp_path, capsys):
    """neuro-mrac run of a MIMO config in realtime passes the checks a config must pass before
    anything starts (the vector blocks resynchronise after a gap like the SISO ones did):
    here the bad --domain-id, checked after them, is the one line and exit 2."""
    path = tmp_path / "dec.yaml"
    path.write_text(yaml.safe_dump(DECOUPLED))
    assert cli_main(["run", str(path), "--mode", "realtime", "--domain-id", "999"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--domain-id 999: must be within 0-232" in err and "\n" not in err, err


@pytest.mark.parametrize("section, values", [
    ("controller", {"step_rule": "gradient"}),
    ("controller", {"step_rule": "gradient", "rate_normalisation": False, "rate_a0": 0.01}),
    ("controller", {"stability_check": True, "jacobian_floor_window": 2.0}),
    ("controller", {"updates_per_sample": 3, "excitation": "prbs", "jacobian_min": 0.05}),
    ("controller", {"limit_reexcite": 0.0, "anti_windup": False, "feedback_detection": False}),
    ("identifier", {"predict_increment": True, "increment_scale": 0.5}),
    ("identifier", {"rate_normalisation": False, "learning_rate": 0.05,
                    "increment_detection": False}),
    ("identifier", {"networks": "shared"}),
    ("/**", {"input_delay": 1}),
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


def test_one_number_for_a_and_b_is_that_number_times_the_identity():
    """A: [0.5], B: [0.1] for a plant of n = 2 outputs is 0.5 I and 0.1 I (as a number is
    the same for every entry of a per-entry parameter); the default (none given: the block
    chooses A) loads for n = 2, and starts the block at the floor times I."""
    cfg = config_of(DECOUPLED, augmented_output={"A": [0.5], "B": [0.1]})
    assert cfg.params("augmented_output")["A"] == [0.5, 0.0, 0.0, 0.5]
    assert cfg.params("augmented_output")["B"] == [0.1, 0.0, 0.0, 0.1]
    default = {k: v for k, v in DECOUPLED.items() if k != "augmented_output"}
    params = config_of(default).params("augmented_output")
    assert params["A"] == [] and params["B"] == []
    aug = AugmentedOutput.from_params(params, 2)
    assert aug.A.tolist() == [[0.6, 0.0], [0.0, 0.6]] and not aug.B.any()


def test_a_graph_runs_missing_commands_are_samples_not_recorded_not_a_divergence():
    """missing="skip" (a realtime run read back): a resync's NaN commands are not a runaway."""
    y, yd, u = np.ones((300, 2)), np.full((300, 2), 1.01), np.ones((300, 2))
    u[100:120] = np.nan      # commands a stopped controller never sent
    u[250:260] = np.nan      # ... in the last third too
    s = summarize_vector(y, yd, u, None, 0.1, missing="skip")
    assert not s["diverged"]
    assert [i["u_total_variation_per_s_last_third"] for i in s["inputs"]] == [0.0, 0.0]
    assert s["rmse_last_third"] == pytest.approx(0.01)
    assert summarize_vector(y, yd, u, None, 0.1)["diverged"]      # one process: computed NaN
