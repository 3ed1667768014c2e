"""Robustness options of core/schema.py: each changes behaviour as claimed; quick sweeps."""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from neuro_mrac.core.config import from_dict, load_config, resolve
from neuro_mrac.core.controller import Controller
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.sensitivity import Sensitivity
from neuro_mrac.errors import UsageError
from neuro_mrac.sweep import parse_seeds, sweep, tracks

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

# eq 11's Jacobian alone: the sensitivity block without its sanity gate.
UNGATED = resolve("sensitivity", {"gate_error_ratio": 0.0})


ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "config"
sys.path.insert(0, str(Path(__file__).resolve().parent))   # user_plant


def raw(name: str) -> dict:
    return yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())


def run(raw_cfg: dict, **shared) -> dict:
    raw_cfg["/**"]["ros__parameters"].update(shared)
    return run_loop(from_dict(raw_cfg), record_weights=False)


# Shortened runs where the dynamics allow; the tracking threshold is never loosened.
# Example 5's 12 s covers the 5 -> 8 gal step at 10 s: >= 61 samples of full fill put
# the floor of rmse_last_third at ~0.21 gal (measured 0.218-0.223), the threshold 0.3.
# Example 4's 12 s: NNC switches in at ~2 s, the last third (8-12 s) is past the transient.
# Example 2's 8 s: with eq 4's A chosen by the block (0.6), seeds 1 and 2 are still in
# their transient at 4-6 s (rmse 0.19-0.22, u TV ~70 /s), settled over 5.3-8 s (0.011-0.013).
QUICK = [("example1", 6.0), ("example2", 8.0), ("example3", 12.0), ("example4", 12.0),
         ("example5", 12.0), ("example5_noisy", 12.0)]


@pytest.mark.parametrize("name, duration", QUICK)
def test_quick_sweep_tracks(name, duration):
    """a few seeds per example, shortened: every one tracks (not diverged, <= 5 % of ptp)."""
    result = sweep(CONFIGS / f"{name}.yaml", [1, 2, 3], duration, jobs=2)
    bad = [(r["seed"], r["rmse_last_third"], r["failure"]) for r in result["runs"]
           if not r["tracks"]]
    assert not bad


def test_sweep_json_shape_and_seed_parsing():
    """runs in seed order with a tracks flag; median row; bad seed ranges refused."""
    result = sweep(CONFIGS / "example1.yaml", [0, 1], 1.0, jobs=1)
    assert [r["seed"] for r in result["runs"]] == [0, 1]
    assert {"tracks", "rmse_last_third", "identifier_rmse_last_third"} <= set(result["runs"][0])
    assert result["median"]["seeds"] == 2
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    for bad in ("5-2", "x", "-1", "1-"):
        with pytest.raises(UsageError):
            parse_seeds(bad)


def test_user_plant_tracks_with_default_rates():
    """a user plant (test/user_plant.py): only plant, reference and actuator range set."""
    cfg = {"/**": {"ros__parameters": {"duration": 8.0, "u_min": -3.0, "u_max": 3.0,
                                       "seed": 0}},
           "plant_sim": {"ros__parameters": {"model": "user_plant:SaturatingPlant"}},
           "reference_model": {"ros__parameters": {"signal": "sin", "amplitude": 0.5}}}
    for seed in (0, 1):
        s = run(cfg, seed=seed).summary()
        assert tracks(s), s


def test_divergence_guard_gives_safe_output_and_reports_failure():
    """a controller forced to diverge: safe output, no NaN, failure named, no warnings."""
    cfg = raw("example1")
    c = cfg.setdefault("controller", {"ros__parameters": {}})["ros__parameters"]
    c.update(rate_normalisation=False, rate_a0=100.0, stability_check=False, anti_windup=False,
             step_rule="gradient")
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no RuntimeWarning flood either
        traj = run(cfg, duration=1.0)
    assert traj.failure and "controller" in traj.failure
    assert traj.summary()["diverged"]
    u = traj.u[np.isfinite(traj.y)]
    assert np.isfinite(u).all()
    assert (traj.field("controller/status", "safe")[-10:] == 1.0).all()
    assert (u[-10:] == 0.0).all()               # safe_command


def test_identifier_guard_keeps_weights_finite():
    """an identifier forced to diverge restores healthy weights, stops, reports failure."""
    ident = Identifier.from_params(resolve("identifier", {"rate_normalisation": False,
                                              "learning_rate": 100.0, "weight_limit": 1e4}), 0)
    rng = np.random.default_rng(0)
    y = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(200):
            ident.observe([y], [float(rng.uniform(-1, 1))])
            y = float(rng.uniform(-1, 1))
    assert ident.failure and not ident.learning
    assert np.isfinite(ident.weights_payload()).all()


def test_nlms_step_corrects_a_fixed_fraction_whatever_the_scale():
    """rate_normalisation: one step removes ~step of the error, for any input scale."""
    for scale in (0.01, 1.0, 100.0):
        net = MLP(3, 5, 1, np.random.default_rng(1))
        x = scale * np.array([0.3, -0.2, 0.5])
        before = float(net.forward(x)[0])
        net.normalised_step(1e-3, 1.0, 0.5, 1e-12, 0.0)
        after = float(net.forward(x)[0])
        assert (after - before) / 1e-3 == pytest.approx(0.5, rel=0.05)


def controller(**kw) -> Controller:
    # 250 and 300 samples at 1 ms: above the warm-up's 200-sample floor.
    p = resolve("controller", {"u_min": -2.0, "u_max": 2.0, "warmup": 0.25,
                               "warmup_max": 0.3, **kw})
    return Controller.from_params(p, 0)


def test_actuator_normalisation_and_excitation_from_range():
    """Remark 2 and the warm-up amplitude come from [u_min, u_max]."""
    c = controller(excitation_range_fraction=0.5)
    assert (c.u_offset, c.u_scale) == ((0.0,), (2.0,))
    us = [c.step(k, [0.0], [0.0], [0.0], None, None)[0] for k in range(10)]
    assert max(abs(u) for u in us) <= 1.0 and max(abs(u) for u in us) > 0.5
    assert Controller.from_params(resolve("controller", {}), 0).u_scale == (1.0,)   # manual


def test_init_output_scale_zero_starts_at_u_offset():
    """NNC's output layer starts at zero: no random kick at switch-in."""
    c = controller(init_output_scale=0.0, warmup=0.0, warmup_max=0.0)
    assert c.step(0, [0.3], [0.5], [0.2], None, None) == [0.0]


def test_warmup_extends_until_the_jacobian_is_sane():
    """J = 0 (gate closed) keeps the excitation on up to warmup_max; a steady J ends it."""
    c = controller()
    for k in range(320):
        c.step(k, [0.0], [0.0], [0.0], [0.0], [0.0])
    assert c.switch_k == 300                       # warmup_max / Ts
    c = controller()
    for k in range(320):
        c.step(k, [0.0], [0.0], [0.0], [0.0], [0.8])
    assert c.switch_k == 250                       # warmup / Ts


def test_jacobian_floor_keeps_the_learned_sign():
    """after switch-in a wrong-signed or tiny J is replaced by sign * floor."""
    c = controller(jacobian_floor=0.1)
    for k in range(260):
        c.step(k, [0.0], [0.0], [0.0], [0.0], [0.8])
    [floor] = c.core.floor
    assert c.core.sane([-0.5]) == [pytest.approx(floor)]
    assert c.core.sane([0.6]) == [0.6]
    assert floor > 0.0 and c.core.sane([0.0]) == [floor]


def test_jacobian_floor_window_follows_the_slow_mean_not_the_gate_zeros():
    """jacobian_floor_window: floor and sign come from plain means of |J| and J since the first
    non-zero J (until the window fills), not from the 0.1 s mean at switch-in, which still
    holds the zeros the closed gate published."""
    def fed(js, **kw):
        c = controller(jacobian_floor=0.5, **kw)
        for k, j in enumerate(js):
            c.step(k, [0.0], [0.0], [0.0], None, [j])
        return c

    def sane(c, v):
        return c.core.sane([v])[0]
    js = [0.0] * 260 + [0.8] * 30                  # gate closed for 260 samples, then J = 0.8
    plain, slow = fed(js), fed(js, jacobian_floor_window=1.0)
    assert plain.switch_k == slow.switch_k == 260   # consistent at the first non-zero J
    assert sane(plain, 0.01) < 0.05        # 0.5 x a mean diluted by the zeros
    assert sane(slow, 0.01) == pytest.approx(0.4)
    assert sane(slow, -0.3) == pytest.approx(0.4)     # the learned sign is kept
    slow = fed(js + [-0.2] * 20, jacobian_floor_window=1.0)    # a short wrong-signed spell
    assert sane(slow, 0.01) == pytest.approx(0.5 * (30 * 0.8 + 20 * 0.2) / 50)
    assert sane(slow, -0.2) > 0.0          # mean J (30 x 0.8 - 20 x 0.2) / 50 > 0


def test_sensitivity_gate_publishes_zero_until_the_identifier_predicts():
    """the gate holds J = 0 while the identifier's error is large, opens once it is small."""
    p = resolve("identifier", {"learning_rate": 0.5})
    ident = Identifier.from_params(p, 0)
    sens = Sensitivity.from_params(resolve("sensitivity", {
        "gate_window": 50, "gate_error_ratio": 0.2, "gate_timeout": 0.0}))
    rng = np.random.default_rng(0)
    y, u, js, opened = 0.0, 0.0, [], None
    for k in range(4000):
        ident.observe([y], [u])
        u = float(rng.uniform(-1, 1))
        js.append(sens.jacobian(ident.weights_payload(), [u], ident.weights_shapes)[0])
        if sens.gate_open and opened is None:
            opened = k
        y = 0.5 * y + u
    assert opened is not None and opened > 50
    assert all(j == 0.0 for j in js[:opened]) and js[-1] != 0.0


def test_stability_check_reduces_the_rate_when_delta_v_fails():
    """eq 13-15: a growing |e| (Delta V > 0) shrinks alpha_c; a shrinking one restores it."""
    def rates(errors, check):
        c = controller(warmup=0.0, warmup_max=0.0, stability_check=check, rate_a1=0.0,
                       stability_dead_zone=0.0, anti_windup=False)
        out = []
        for k, e in enumerate(errors):
            c.step(k, [-e], [0.0], [0.0], [0.01], [0.5])
            out.append(c.learning_rate)
        return out, c
    growing = [0.1 * 1.05 ** k for k in range(30)]
    on, c = rates(growing, True)
    off, _ = rates(growing, False)
    assert on[-1] < 0.2 * off[-1] and c.core.stability_failures > 20
    assert math.isclose(off[-1], 0.3)
    shrinking = growing + [growing[-1] * 0.9 ** k for k in range(1, 300)]
    on, _ = rates(shrinking, True)
    assert on[-1] > 0.9 * 0.3


def test_anti_windup_skips_steps_past_the_limit():
    """a saturated command is not pushed further: the step is skipped (rate 0)."""
    c = controller(warmup=0.0, warmup_max=0.0, init_output_scale=0.0, stability_check=False)
    c.net.b2[:] = 5.0                          # out = 10 > u_max = 2: clipped high
    c.step(0, [0.0], [0.0], [0.0], None, None)
    c.step(1, [0.0], [0.0], [1.0], [1.0], [0.5])     # eps > 0, J > 0: wants more u
    assert c.learning_rate == 0.0
    c.step(2, [0.0], [0.0], [-1.0], [-1.0], [0.5])   # wants less u: learns
    assert c.learning_rate > 0.0


def test_paper_configs_keep_every_option_off():
    """config/paper/ runs the scheme as printed: the robustness options are off."""
    for path in sorted((CONFIGS / "paper").glob("*.yaml")):
        cfg = load_config(path)
        c, i = cfg.params("controller"), cfg.params("identifier")
        assert not c["rate_normalisation"] and not i["rate_normalisation"]
        assert not c["stability_check"] and not c["anti_windup"]
        assert c["jacobian_floor"] == 0.0 and c["excitation_range_fraction"] == 0.0
        assert c["jacobian_floor_window"] == 0.0
        assert c["u_normalisation"] == i["u_normalisation"] == "manual"
        assert cfg.params("sensitivity")["gate_error_ratio"] == 0.0


def increment_identifier(**kw) -> Identifier:
    return Identifier.from_params(resolve("identifier", {"hidden": 4, "predict_increment": True,
                                             "increment_scale": 0.05, "y_offset": 5.0,
                                             "y_scale": 5.0, "u_min": -10.0, "u_max": 10.0,
                                             **kw}), 3)


def fed_increment_identifier() -> Identifier:
    """An increment identifier after some samples of the eq 34-35 tank."""
    from neuro_mrac.core.plants import pump_flow
    ident = increment_identifier()
    rng = np.random.default_rng(2)
    y, u = 4.0, 0.0
    for _ in range(300):
        ident.observe([y], [u])
        u = float(rng.uniform(-10, 10))
        y += pump_flow(u)
    return ident


def test_increment_identifier_sensitivity_matches_finite_difference():
    """predict_increment: J from the weights payload = d y_hat(k+1)/du(k) of the identifier."""
    ident = fed_increment_identifier()
    payload = ident.weights_payload().copy()
    sens = Sensitivity.from_params(UNGATED)
    for u in (-9.0, -0.3, -0.005, 0.0, 0.4, 6.0):
        [jac] = sens.jacobian(payload, [u], ident.weights_shapes)

        def y_hat(uu):
            x = ident.x.copy()
            x[ident.ny] = (uu - ident.u_offset[0]) / ident.u_scale[0]
            return ident.predict(x)[0]
        h = 1e-4
        fd = (y_hat(u + h) - y_hat(u - h)) / (2 * h)
        assert jac == pytest.approx(fd, rel=1e-5, abs=1e-12)
        assert jac != 0.0


def test_increment_payload_network_outputs_the_prediction():
    """the payload, read as one network, gives (y_hat(k+1) - y_offset)/y_scale: the gate
    scores the identifier's real prediction."""
    ident = fed_increment_identifier()
    payload = ident.weights_payload()
    (h, n), _, _, _, _, _ = ident.weights_shapes
    assert h == ident.net.hidden + 1
    W1 = payload[:h * n].reshape(h, n)
    b1 = payload[h * n:h * n + h]
    w2 = payload[h * n + h:h * n + 2 * h]
    b2 = payload[h * n + 2 * h]
    [y_offset], [y_scale] = ident.y_offset, ident.y_scale
    assert payload[-1] == y_scale
    for u in (-5.0, 0.0, 3.0):
        x = ident.x.copy()
        x[ident.ny] = (u - ident.u_offset[0]) / ident.u_scale[0]
        out = float(w2 @ np.tanh(W1 @ x + b1) + b2)
        [y_hat] = ident.predict(x)
        assert y_offset + y_scale * out == pytest.approx(y_hat, abs=1e-6)
        assert y_hat - (y_offset + y_scale * x[0]) != 0.0


def test_increment_identifier_learns_the_pump_map():
    """the skip connection makes the eq 35 increment the network's whole output: it is
    learned to a fraction of y's own change, several times better than without."""
    from neuro_mrac.core.plants import pump_flow
    errs = {}
    for increment in (False, True):
        ident = Identifier.from_params(resolve("identifier", {
            "hidden": 6, "predict_increment": increment, "increment_scale": 0.05,
            "y_offset": 5.0, "y_scale": 5.0, "u_min": -10.0, "u_max": 10.0}), 0)
        rng = np.random.default_rng(0)
        y, u, e, dy = 5.0, 0.0, [], []
        for _ in range(10000):
            y_hat = ident.observe([y], [u])
            if y_hat is not None:
                e.append(y - y_hat[0])
            u = float(rng.uniform(0.0, 10.0))
            u = u if y < 5.0 else -u                      # keep the level near 5 gal
            dy.append(pump_flow(u))
            y += dy[-1]
        errs[increment] = float(np.sqrt(np.mean(np.square(e[-1000:]))))
    rms_dy = float(np.sqrt(np.mean(np.square(dy))))
    # Measured: 0.0073 with the skip connection, 0.0188 without (which stalls there).
    assert errs[True] < 0.25 * rms_dy and errs[True] < 0.5 * errs[False], (errs, rms_dy)


def test_gauss_newton_step_moves_u_by_eps_over_j():
    """step_rule gauss_newton: u(k) - u(k-1) = alpha_c eps / J, |J| floored, clipped."""
    def moved(eps, jac, **kw):
        c = controller(warmup=0.0, warmup_max=0.0, step_rule="gauss_newton",
                       rate_a1=0.0, rate_a0=0.5, stability_check=False, jacobian_floor=0.0,
                       rate_delta=1e-9, momentum=0.0, **kw)
        [u0] = c.step(0, [0.0], [0.0], [0.0], None, None)
        [u1] = c.step(1, [0.0], [0.0], [0.0], [eps], [jac])   # y, r unchanged but the u taps
        return u0, u1
    u0, u1 = moved(0.01, 0.02)
    assert u0 == 0.0 and u1 == pytest.approx(0.5 * 0.01 / 0.02, rel=0.05)
    _, u1 = moved(0.01, 1e-5, jacobian_min=0.01)     # a flat map: the step does not blow up
    assert u1 == pytest.approx(0.5, rel=0.05)
    _, u1 = moved(-0.01, -1e-5, jacobian_min=0.01)   # the sign of J is kept
    assert u1 == pytest.approx(0.5, rel=0.05)
    _, u1 = moved(1.0, 0.01)                          # target 50 V: clipped to u_max = 2
    assert u1 == pytest.approx(2.0, rel=0.05)
