"""The choices the learning blocks make from their own measurements, and the defaults
that carry over between sample times: each choice is made on a plant that needs it and
not on one that does not."""

from pathlib import Path

import numpy as np
import pytest

from neuro_mrac.core.arx import PROBE_SAMPLES
from neuro_mrac.core.augmented import AugmentedOutput
from neuro_mrac.core.branch import BRANCH_MIN_COUNT, RECHECK_EVERY, Branch, BranchKeeper
from neuro_mrac.core.config import load_config, resolve
from neuro_mrac.core.controller import Controller
from neuro_mrac.core.defaults import (
    ERROR_POLE_CEILING,
    ERROR_POLE_FLOOR,
    ReferenceProbe,
    error_dynamics,
)
from neuro_mrac.core.error_dynamics import is_stable
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.core.sensitivity import Sensitivity

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

CONFIGS = Path(__file__).resolve().parent.parent / "config"

# eq 11's Jacobian alone: the sensitivity block without its sanity gate.
UNGATED = resolve("sensitivity", {"gate_error_ratio": 0.0})


def choices(path: Path, samples: int = 2 * PROBE_SAMPLES, **overrides) -> dict:
    cfg = load_config(path, overrides)
    ts = cfg.experiment["sample_time"]
    short = load_config(path, {"duration": samples * ts, **overrides})
    return run_loop(short, record_weights=False).choices


@pytest.mark.parametrize("path", ["example5.yaml", "example4.yaml", "suite/tank.yaml",
                                  "suite/oscillator.yaml"])
@pytest.mark.parametrize("seed", [0, 1])
def test_increment_chosen_where_the_plant_integrates(path, seed):
    """eq 34's volume integrates the pump, Example 4 and the tank integrate at their
    sample rates: the identifier switches to predicting the increment."""
    why = choices(CONFIGS / path, seed=seed)["identifier.predict_increment"]
    assert why.startswith("on, increment_scale"), why


@pytest.mark.parametrize("path", ["example1.yaml", "example2.yaml", "example3.yaml",
                                  "suite/gain_drop.yaml"])
@pytest.mark.parametrize("seed", [0, 1])
def test_increment_not_chosen_for_static_gain_plants(path, seed):
    """plants whose output is mostly this sample's input keep the plain prediction."""
    why = choices(CONFIGS / path, seed=seed)["identifier.predict_increment"]
    assert why.startswith("off"), why


def test_increment_choice_by_hand_on_an_integrator():
    """the ARX fit of a pure integrator y(k+1) = y(k) + 0.1 u(k) gives a1 + a2 = 1, and the
    increment scale is the largest |y(k+1) - y(k)| of the probe; the payload then
    predicts y(k) + increment exactly as the identifier does."""
    ident = Identifier.from_params(resolve("identifier", {"u_min": -1.0, "u_max": 1.0}), 0)
    rng = np.random.default_rng(3)
    y, u, steps = 0.0, 0.0, []
    for _ in range(PROBE_SAMPLES + 1):
        ident.observe([y], [u])
        u = float(rng.uniform(-1.0, 1.0))
        steps.append(0.1 * abs(u))
        y += 0.1 * u
    assert ident.increment == [True]
    why = ident.choices["predict_increment"]
    assert "a1 + a2 = 1 " in why
    assert ident.out_scale == [pytest.approx(max(steps[:PROBE_SAMPLES - 1]))]
    sens = Sensitivity.from_params(UNGATED)
    [j] = sens.jacobian(ident.weights_payload(), [0.3], ident.weights_shapes)
    x = ident.x.copy()
    x[ident.ny] = 0.3
    h = 1e-6
    x2 = x.copy()
    x2[ident.ny] += h
    numeric = (ident.predict(x2)[0] - ident.predict(x)[0]) / h
    assert j == pytest.approx(numeric, rel=1e-4)


def test_durations_floored_in_samples_at_a_slow_sample_time():
    """0.2 s of warm-up at Ts = 1 s would be no sample: the warm-up is 200 samples, and
    the warm-up extension and the Jacobian gate's timeout 200; at 1 ms they stay 0.2 s
    and 2 s; 0 still disables."""
    slow = Controller.from_params(resolve("controller", {"sample_time": 1.0}), 0)
    assert (slow.warmup_samples, slow.warmup_max_samples) == (200, 200)
    fast = Controller.from_params(resolve("controller", {"sample_time": 1e-3}), 0)
    assert (fast.warmup_samples, fast.warmup_max_samples) == (200, 2000)
    assert Sensitivity.from_params(resolve("sensitivity", {"sample_time": 1.0,
                                               "gate_error_ratio": 0.5})).gate_timeout == 200
    fast_gate = Sensitivity.from_params(resolve("sensitivity", {"sample_time": 1e-3}))
    assert fast_gate.gate_timeout == 2000
    off = Controller.from_params(resolve("controller", {"sample_time": 1.0, "warmup_max": 0.0}), 0)
    assert off.warmup_max_samples == off.warmup_samples


def test_output_range_sets_remark2_and_excitation_sits_mid_actuator():
    """y_min/y_max give y's and r's offset and scale; a pump range [0, 10] V is excited
    about 5 V (not clipped at 0)."""
    p = {"sample_time": 0.1, "u_min": 0.0, "u_max": 10.0, "y_min": 0.0, "y_max": 20.0}
    ctrl = Controller.from_params(resolve("controller", p), 0)
    assert (ctrl.y_offset, ctrl.y_scale, ctrl.r_offset, ctrl.r_scale) == ((10.0,),) * 4
    ident = Identifier.from_params(
        resolve("identifier", {k: v for k, v in p.items() if k != "sample_time"}), 0)
    assert (ident.y_offset, ident.y_scale) == ((10.0,), (10.0,))
    u = [ctrl.step(k, [5.0], [8.0], [8.0], None, None)[0] for k in range(100)]
    assert 2.5 <= min(u) and max(u) <= 7.5 and np.mean(u) == pytest.approx(5.0, abs=0.5)


def test_reexcitation_after_the_command_sat_at_a_limit():
    """a Jacobian of the wrong sign drives u into a limit, where anti-windup freezes the
    step: after 200 samples there the controller returns to its warm-up, logged."""
    p = resolve("controller", {"sample_time": 0.01, "u_min": -1.0, "u_max": 1.0,
                               "warmup": 0.0, "warmup_max": 0.0})
    ctrl = Controller.from_params(p, 0)
    y, k = 0.0, 0
    while "reexcite1" not in ctrl.choices and k < 2000:
        [u] = ctrl.step(k, [y], [1.0], [1.0], [1.0], [-0.5])   # the plant's true gain is +0.5
        y = 0.5 * u
        k += 1
    assert "reexcite1" in ctrl.choices, "never re-excited"
    assert ctrl.switch_k is None
    assert "for 200 samples" in ctrl.choices["reexcite1"]


def test_no_reexcitation_where_the_loop_tracks():
    """Example 1 on seed 0 never sits at a limit for 2 s."""
    got = run_loop(load_config(CONFIGS / "example1.yaml", {"duration": 10.0}),
                   record_weights=False).choices
    assert not any(k.startswith("controller.reexcite") for k in got), got


def test_dead_time_jacobian_is_dy_k_plus_1_plus_d_du_k():
    """with input_delay 1 on y(k+1) = 0.9 y(k) + 0.2 u(k-1) the identifier predicts
    y(k+2) from u(k), so J(k) = dy_hat(k+2)/du(k) learns the true 0.2 (a one-step J of
    this plant is 0: the paper's scheme has no gradient). While tracking, u changes
    little from sample to sample, so NNI shares the gain among its 3 u taps: J is found
    between a third of 0.2 and 0.2, never 0 or negative. Measured with eq 4's A = 0.1,
    B = 0.01 set as a designer would (with the A the block chooses for this reference,
    0.7, the loop tracks too, and J at 10 s is 0.055: the u taps share more of it)."""
    tr = run_loop(load_config(CONFIGS / "suite" / "delay.yaml",
                              {"duration": 10.0, "A": [0.1], "B": [0.01]}),
                  record_weights=False)
    j = tr.signals["sensitivity"][:, 0]
    assert 0.2 / 3 * 0.9 <= np.median(j[-200:]) <= 0.2 * 1.1
    assert tr.summary()["rmse_last_third"] < 0.05


def test_dead_time_identifier_scores_the_regressor_d_plus_1_back():
    """on a noise-free linear dead-time plant the identifier's error falls to ~0: y(k) is
    scored against the prediction made from x(k-1-d), which holds u(k-1-d)."""
    ident = Identifier.from_params(resolve("identifier", {
        "u_min": -1.0, "u_max": 1.0, "input_delay": 2, "increment_detection": False,
        "learning_rate": 0.5}), 0)
    rng = np.random.default_rng(0)
    line, y, errs = [0.0, 0.0], 0.0, []
    u = 0.0
    for _ in range(6000):
        y_hat = ident.observe([y], [u])
        if y_hat is not None and np.isfinite(y_hat[0]):
            errs.append(y - y_hat[0])
        u = float(rng.uniform(-1.0, 1.0))
        line.insert(0, u)
        y = 0.5 * y + 0.4 * line.pop()
    assert np.sqrt(np.mean(np.square(errs[-500:]))) < 0.02
    assert len(ident.x) == ident.ny + ident.nu == 3 + 2 + 2


@pytest.mark.parametrize("seed", [0, 1])
def test_weak_feedback_chosen_for_the_unstable_plant(seed):
    """Example 4's G(s) = 2s/(s^2 - 1) has a pole at e^Ts = 1.01 at 10 ms: the controller's
    own ARX fit of the warm-up finds the plant unstable and starts NNC's y and u paths weak."""
    why = choices(CONFIGS / "example4.yaml", seed=seed)["controller.feedback_init"]
    assert why.startswith("y and u taps' first-layer weights x 0.1"), why
    assert "radius 1.01 " in why, why


@pytest.mark.parametrize("path", ["example1.yaml", "example2.yaml", "example3.yaml",
                                  "suite/gain_drop.yaml", "suite/tank.yaml",
                                  "suite/oscillator.yaml", "suite/delay.yaml"])
def test_weak_feedback_not_chosen_for_stable_or_integrating_plants(path):
    """static-gain, stable and leaky-integrating plants (tank 0.998, oscillator 0.98)
    keep NNC's first layer as drawn."""
    why = choices(CONFIGS / path)["controller.feedback_init"]
    assert why.startswith("as drawn"), why


@pytest.mark.parametrize("pole, weak", [(1.05, True), (0.5, False)])
def test_weak_feedback_choice_by_hand(pole, weak):
    """y(k+1) = pole y(k) + 0.1 u(k) under the warm-up's excitation: the ARX radius is the
    pole; at 1.05 the y and u columns of NNC's W1 are 0.1 x those of the same seed's
    network as drawn and the r columns unchanged, at 0.5 all are as drawn."""
    p = {"sample_time": 0.01, "u_min": -1.0, "u_max": 1.0}
    ctrl = Controller.from_params(resolve("controller", p), 0)
    drawn = Controller.from_params(resolve("controller", {**p, "feedback_detection": False}), 0)
    w1 = drawn.net.W1.copy()
    y = 0.0
    for k in range(PROBE_SAMPLES):
        [u] = ctrl.step(k, [y], [0.0], [0.0], None, None)
        y = pole * y + 0.1 * u
    assert f"radius {pole:.4g} " in ctrl.choices["feedback_init"]
    fb = ctrl.ny + ctrl.nu
    assert np.array_equal(ctrl.net.W1[:, fb:], w1[:, fb:])
    assert np.allclose(ctrl.net.W1[:, :fb], w1[:, :fb] * (0.1 if weak else 1.0), rtol=1e-12)
    assert "feedback_init" not in drawn.choices


def probe_reference(path: Path) -> tuple[float | None, int | None]:
    """(pole, sample at which the probe completed) of a config's reference, as the
    augmented-output block receives it."""
    cfg = load_config(path)
    ref = ReferenceModel.from_params(cfg.params("reference_model"), cfg.n_outputs)
    probe = ReferenceProbe()
    for k in range(cfg.samples):
        if probe.observe(*ref.sample(k)):
            return probe.pole, k
    return probe.pole, None


@pytest.mark.parametrize("path, pole, at", [
    ("example1.yaml", 0.5583, 101),           # eq 19: z^2 - 0.2 z - 0.2
    ("example3.yaml", 0.0, 101),              # eq 28: yd = sin r, static
    ("example4.yaml", 0.0, 101),              # eq 32: yd = 5 sin r, static
    ("example5.yaml", None, None),            # yd = r: it moves at a step only
    ("suite/tank.yaml", 0.98, 101),
    ("suite/oscillator.yaml", 0.3487, 101),
    ("example6.yaml", 0.99005, 2100),         # at rest until h1's step at 200 s
])
def test_the_reference_pole_is_measured_from_r_and_yd(path, pole, at):
    """the probe fits the reference model from r(k) and yd(k) alone, over 100 samples in
    which yd moved: a difference model's slowest pole, 0 for a static one, none yet for
    a reference that does not move (yd = r between steps) or before it moves."""
    got, k = probe_reference(CONFIGS / path)
    assert k == at
    if pole is None:
        assert got is None
    else:
        assert got == pytest.approx(pole, abs=1e-4)


@pytest.mark.parametrize("pole, a", [(None, ERROR_POLE_FLOOR), (0.0, ERROR_POLE_FLOOR),
                                     (0.35, ERROR_POLE_FLOOR), (0.8, 0.8), (0.99, 0.99),
                                     (1.2, ERROR_POLE_CEILING)])
def test_eq4_a_follows_the_reference_pole_above_its_floor(pole, a):
    """A = a I with a = the reference pole, at least ERROR_POLE_FLOOR, below 1; B = 0;
    the error dynamics of eq 12 are then stable for every n."""
    for n in (1, 3):
        A, B = error_dynamics(pole, n)
        assert np.array_equal(A, a * np.eye(n)) and not B.any()
        assert is_stable(A, B)


def test_the_augmented_block_chooses_a_from_the_reference_it_receives():
    """with no A in its section the block starts at ERROR_POLE_FLOOR I and B = 0, and
    once the reference has moved on 100 samples takes A = a I, a the pole measured (tank
    0.98, Example 1 0.558 floored to 0.6), logged as its choice; a designer's A (and B)
    is kept as given, and nothing is chosen."""
    assert "0.98 I, B = 0 at sample 101" in choices(CONFIGS / "suite/tank.yaml")[
        "augmented_output.A"]
    assert "= 0.6 I" in choices(CONFIGS / "example1.yaml")["augmented_output.A"]
    assert "augmented_output.A" not in choices(CONFIGS / "suite/tank.yaml", A=[0.3], B=[0.1])
    cfg = load_config(CONFIGS / "example6.yaml")
    aug = AugmentedOutput.from_params(cfg.params("augmented_output"), 2)
    ref = ReferenceModel.from_params(cfg.params("reference_model"), 2)
    for k in range(2101):
        r, yd, yd_next = ref.sample(k)
        if k == 2100:
            assert np.array_equal(aug.A, ERROR_POLE_FLOOR * np.eye(2)) and not aug.B.any()
        aug.update(yd, yd, yd_next, r)
    assert aug.A == pytest.approx(0.99005 * np.eye(2), abs=1e-5) and not aug.B.any()
    given = AugmentedOutput.from_params(resolve("augmented_output", {"A": [0.3]}))
    assert given.A.tolist() == [[0.3]] and given.B.tolist() == [[0.0]] and given.probe is None


def test_the_branch_keeper_clips_the_command_to_the_branch_and_calls_its_edge_a_limit():
    """a gain cos u over [-4, 4] seen everywhere: a command of 3 from u(k-1) = 0 is kept at
    1.6 (the branch's edge), NNC's output past it is clipped there for the anti-windup,
    the narrowing is reported once, and the edges are the limits the re-excitation sees;
    a command inside the branch is left alone."""
    keeper = BranchKeeper([-4.0], [4.0], 1)
    for u in np.linspace(-4.0, 4.0, 4001):
        keeper.observe([float(u)], [float(np.cos(u))])
    u, clipped = [3.0], [0.0]
    assert keeper.keep(u, [0.0], [1.0], [3.2], clipped) == [(0, -1.6, 1.6)]
    assert u == [1.6] and clipped == [1.0] and (keeper.lo, keeper.hi) == ([-1.6], [1.6])
    u, clipped = [1.0], [0.0]
    assert keeper.keep(u, [0.5], [1.0], [1.0], clipped) == [] and u == [1.0]
    assert clipped == [0.0]


def branch_of(gain, seen: tuple[float, float], u0: float = 0.0) -> tuple[float, float]:
    """The branch around u0 after the gain was seen at every command of ``seen``."""
    b = Branch(-4.0, 4.0)
    for u in np.linspace(*seen, 4001):
        b.observe(float(u), float(gain(u)))
    return b.interval(u0, 1.0)


def test_the_branch_ends_where_the_identified_gain_reverses():
    """a gain cos u seen over the whole range: the branch around 0 ends in the bins where
    cos changes sign (bins of 0.4: -1.6 .. 1.6), and around 3 it is the outer branch's
    own bins; a monotonic gain (1 + u^2), one that is weak and of either sign over a
    dead zone, or cos u seen only where it is positive give the whole range."""
    assert branch_of(np.cos, (-4.0, 4.0)) == (-1.6, 1.6)
    assert branch_of(lambda u: 1.0 + u * u, (-4.0, 4.0)) == (-4.0, 4.0)
    assert branch_of(lambda u: 0.1 * np.sin(40 * u) if abs(u) < 0.3 else 1.0,
                     (-4.0, 4.0), 1.0) == (-4.0, 4.0)
    assert branch_of(np.cos, (-1.2, 1.2)) == (-4.0, 4.0)


def test_a_bin_is_reversed_after_enough_samples_only():
    """BRANCH_MIN_COUNT samples of a reversed gain in one bin cut the branch there (worked
    out again every RECHECK_EVERY gains); one fewer, or J = 0 (the sensitivity gate
    closed), do not. A column of gains (n = 2) is judged along the learned signs."""
    for sign, good, bad in ((1.0, 1.0, -1.0), ([1.0, -1.0], [0.5, -0.5], [-0.5, 0.5])):
        b = Branch(-4.0, 4.0)
        for u in np.linspace(-1.0, 1.0, 200):
            b.observe(float(u), good)
        for _ in range(BRANCH_MIN_COUNT - 1):
            b.observe(2.1, bad)
            b.observe(2.1, 0.0 if sign == 1.0 else [0.0, 0.0])
        for _ in range(RECHECK_EVERY):
            b.observe(0.0, good)
        assert b.interval(0.0, sign) == (-4.0, 4.0)
        b.observe(2.1, bad)
        for _ in range(RECHECK_EVERY):
            b.observe(0.0, good)
        assert b.interval(0.0, sign) == (-4.0, 2.0)
