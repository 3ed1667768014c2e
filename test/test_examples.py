"""The shipped examples and the public suite, facts only: each meets its target on the
seeds run here (the full sweeps over seeds 0-9 are in doc/results.md); the paper's values
score as measured.

Targets: Examples 1-3 rmse_last_third <= 0.03; Example 5 (noise-free) <= 5 % of the
commanded volume range; Example 4 bounded, within 5 % of yd's range, smooth; Example 6 (the
quadruple tank, 2 x 2) each output within 5 % of its own yd range; each suite plant
tracks with u's total variation within its bound. Every run must also `track` in the
sweep's sense (neuro_mrac.sweep.tracks).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tv_need

from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.metrics import command_smoothness
from neuro_mrac.sweep import tracks

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "config"


def summary(path: Path, **overrides) -> dict:
    return run_loop(load_config(path, {"seed": 0, **overrides}), record_weights=False).summary()


@pytest.mark.parametrize("name", ["example1", "example2", "example3"])
def test_examples_1_to_3_track_within_0_03(name):
    """seed 0, full duration: rmse over the last third <= 0.03, no divergence."""
    s = summary(CONFIGS / f"{name}.yaml")
    assert not s["diverged"], s["failure"]
    assert s["rmse_last_third"] <= 0.03, s
    assert tracks(s)


def test_example3_command_is_within_five_times_what_its_disturbed_reference_needs():
    """Example 3, seed 0: u's total variation per second over the last third is at most 5 x
    that of the exact command along yd for this seed's disturbance draws (test/tv_need.py;
    the bound of doc/results.md), and that command really makes y follow yd."""
    u, y, yd, ts = tv_need.exact_command(CONFIGS / "example3.yaml", 0)
    inside = np.abs(u) < 2.0 - 1e-9                      # not clipped at the actuator range
    assert inside.mean() > 0.99
    assert np.max(np.abs(y[inside] - yd[inside])) < 1e-9
    u3 = u[len(u) - len(u) // 3:]
    bound = tv_need.NEED_FACTOR * float(np.sum(np.abs(np.diff(u3))) / (len(u3) * ts))
    assert bound == pytest.approx(1.753, abs=1e-3)       # doc/results.md, seed 0
    s = summary(CONFIGS / "example3.yaml")
    assert s["u_total_variation_per_s_last_third"] <= bound, (s, bound)


# Control activity in the last third, V/s: two saturated steps (about 20 V each) make
# ~4 V/s; +-10 V bang-bang on even 1 % of the samples would add 200 V/s. Measured on
# seeds 0-19: at most 22 (noise-free) and 90 (noisy: the controller rejects the D2
# random walk, u moving within about -0.4..1 V), before the dead zone of adaptation
# (core.noise); with it, noisy 28-45 on seeds 0-9.
TV_LIMIT = {"example5": 30.0, "example5_noisy": 150.0}


@pytest.mark.parametrize("name", ["example5", "example5_noisy"])
def test_example5_tracks_within_5_percent_of_the_volume_range(name):
    """two tanks, eq 34-35 and eq 37-38: rmse_last_third <= 5 % of the commanded range,
    with no chattering command in the last third."""
    s = summary(CONFIGS / f"{name}.yaml")
    assert not s["diverged"], s["failure"]
    assert s["rmse_last_third"] <= 0.05 * s["yd_peak_to_peak"], s
    assert s["u_total_variation_per_s_last_third"] <= TV_LIMIT[name], s
    assert tracks(s)


@pytest.mark.parametrize("name", ["example6", "example6_delay"])
def test_example6_quadruple_tank_tracks_every_output(name):
    """Johansson's quadruple tank P- (2 x 2, facts only), seed 0, full duration: each output's
    rmse_last_third within 5 % of its own yd range, no input chattering; with one sample of
    dead time on the pumps (input_delay: 1) too."""
    s = summary(CONFIGS / f"{name}.yaml")
    assert not s["diverged"], s["failure"]
    assert [o["rmse_last_third"] <= 0.05 * o["yd_peak_to_peak"] for o in s["outputs"]] \
        == [True, True], s
    assert tracks(s)


def test_example4_is_stabilised_and_tracks_without_chattering():
    """the unstable G(s) = 2s/(s^2-1) with facts only: bounded, rmse_last_third <= 5 % of
    yd's range on seed 0, and u's total variation within its 9.45 /s bound (5 x the 1.89 /s
    that u = y'/2 - (1/2) int y dt needs for this yd). The controller chose weak initial
    feedback paths from its warm-up (the plant is unstable); with NNC's first layer as
    drawn (feedback_detection off) seed 0 chatters at 35 /s."""
    s = summary(CONFIGS / "example4.yaml")
    assert not s["diverged"], s["failure"]
    assert s["rmse_last_third"] <= 0.05 * s["yd_peak_to_peak"], s
    assert s["u_total_variation_per_s_last_third"] <= 9.45, s
    assert "controller.feedback_init y and u taps'" in s["choices"], s["choices"]
    assert tracks(s)


# The paper's values (config/paper/), full durations, as measured for the README's
# "paper values" column (`neuro-mrac sweep config/paper/exampleN.yaml --seeds 0-9`):
# (seed, tracks, diverged, rmse_last_third or None when it ran away). The tests run these
# seeds only (seed 0 of each, and a seed of Example 1 that does track); the 0-9 counts
# are the sweep's. Tolerance 5 % on rmse_last_third: the runs are deterministic, the
# margin covers rounding differences between machines, not a change of behaviour.
PAPER_MEASURED = [
    ("example1", 0, False, False, 22.44),
    ("example1", 2, True, False, 0.01493),
    ("example2", 0, False, False, 8.141),
    ("example3", 0, False, True, None),
    ("example4", 0, False, True, None),
    ("example5", 0, False, False, 976.4),
    ("example5_noisy", 0, False, False, 975.7),
]


@pytest.mark.parametrize("name, seed, tracked, diverged, rmse", PAPER_MEASURED,
                         ids=[f"{n}-seed{s}" for n, s, *_ in PAPER_MEASURED])
def test_paper_values_score_as_measured(name, seed, tracked, diverged, rmse):
    """config/paper/ (Remark 2 on, printed rates and sizes, Example 1's controller at
    0.1 ms): each run tracks, diverges and scores as the README reports, within 5 %."""
    s = summary(CONFIGS / "paper" / f"{name}.yaml", seed=seed)
    assert tracks(s) == tracked, s
    assert s["diverged"] == diverged, s
    if rmse is not None:
        assert s["rmse_last_third"] == pytest.approx(rmse, rel=0.05), s


# The public suite, facts only: u's total variation per second over the last third is
# bounded by max(5 x what the exact command along yd needs, 0.1 x the actuator span per
# second) (doc/results.md derives each need from the reference's motion).
SUITE_TV_LIMIT = {"tank": 1.0, "oscillator": 1.5, "deadzone": 1.06, "gain_drop": 2.14,
                  "delay": 1.57}


@pytest.mark.parametrize("name", sorted(SUITE_TV_LIMIT))
@pytest.mark.parametrize("seed", [0, 1])
def test_suite_tracks_without_chattering(name, seed):
    """every suite plant, full duration: tracks, and its command stays within the bound."""
    s = summary(CONFIGS / "suite" / f"{name}.yaml", seed=seed)
    assert tracks(s), s
    assert s["u_total_variation_per_s_last_third"] <= SUITE_TV_LIMIT[name], s


def test_oscillator_at_10_ms_rings():
    """the evidence for the oscillator's 0.1 s: at 10 ms (one-step gain 2e-4, sampling
    zero at -0.9987) the same defaults do not give a smooth command (seed 0, 20 s): with
    the A the block chooses for this reference (0.9) y comes within 5 % of yd's range,
    but the command rings (u's total variation 381 /s, four times the bound sweep
    computes from the command's own moving average)."""
    cfg = load_config(CONFIGS / "suite" / "evidence" / "oscillator_10ms.yaml",
                      {"seed": 0, "duration": 20.0})
    traj = run_loop(cfg, record_weights=False)
    smooth = command_smoothness(traj.u, traj.sample_time, -5.0, 5.0)
    assert not smooth["smooth"], smooth


def test_the_nonmonotonic_plant_tracks_and_is_smooth():
    """suite/nonmonotonic (gain sin u changes sign at +-pi/2 inside u in [-4, 4]), seeds
    0-1, full duration: tracks, and smooth as sweep judges it."""
    for seed in (0, 1):
        cfg = load_config(CONFIGS / "suite" / "nonmonotonic.yaml", {"seed": seed})
        traj = run_loop(cfg, record_weights=False)
        assert tracks(traj.summary()), traj.summary()
        assert command_smoothness(traj.u, traj.sample_time, -4.0, 4.0)["smooth"]


USER = ROOT / "test" / "data" / "user"


@pytest.mark.parametrize("name", ["periodic", "nonmonotonic", "cubic", "saturating"])
def test_the_1_s_plants_track(name):
    """the plants of test/user_plant.py (written as plants no config was tuned on, since
    used to choose defaults: doc/results.md), sampled at 1 s, facts only: tracks on seed 0
    with a slow command (0.1 x the span per second)."""
    s = summary(USER / f"{name}.yaml")
    assert tracks(s), s
    assert s["u_total_variation_per_s_last_third"] <= 0.4, s
