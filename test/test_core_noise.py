"""The dead zone of adaptation (core.noise): the noise level measured after switch-in, the
choice made from it on the plant that is noisy and not on the ones that are not, and the
learning steps it leaves out."""

from pathlib import Path

import numpy as np
import pytest

from neuro_mrac.core.arx import arx_residual
from neuro_mrac.core.config import load_config, resolve
from neuro_mrac.core.controller import Controller
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.metrics import command_smoothness
from neuro_mrac.core.noise import (
    NOISE_RATIO,
    NOISE_SHARE,
    NOISE_WINDOW,
    NOISE_WINDOWS,
    NoiseProbe,
    dead_zone_eps,
)

CONFIGS = Path(__file__).resolve().parent.parent / "config"


def first_order_loop(samples: int, noise: float, seed: int = 0, moves: float = 0.05
                     ) -> tuple[np.ndarray, np.ndarray]:
    """y(k+1) = 0.9 y(k) + 0.2 u(k) + w(k) under a small, smooth command: (y, u(k-1)).

    The same seed draws the same w (``innovation``)."""
    rng = np.random.default_rng(seed)
    u = moves * np.sin(0.01 * np.arange(samples))
    w = rng.normal(0.0, noise, samples) if noise else np.zeros(samples)
    y = np.zeros(samples)
    for k in range(1, samples):
        y[k] = 0.9 * y[k - 1] + 0.2 * u[k - 1] + w[k - 1]
    u_prev = np.concatenate([[0.0], u[:-1]])
    return y, u_prev


def innovation(samples: int, noise: float, seed: int = 0) -> np.ndarray:
    """w(k-1), the part of y(k) that y(k-1) and u(k-1) do not tell (first_order_loop's)."""
    w = np.random.default_rng(seed).normal(0.0, noise, samples)
    return np.concatenate([[0.0], w[:-1]])


def fed(probe: NoiseProbe, y: np.ndarray, u_prev: np.ndarray, noise: float = 0.0,
        eps: float | None = None) -> bool:
    """Every sample into the probe; eps(k) = -w(k-1), the noise's innovation (all of the
    error the noise's, as where NNC tracks), or the constant ``eps``."""
    w = innovation(len(y), noise) if noise else np.zeros(len(y))
    due = False
    for k, (yk, uk) in enumerate(zip(y, u_prev, strict=True)):
        e = float(-w[k]) if eps is None else eps
        due = probe.add([float(yk)], [float(uk)], [e]) or due
    return due


def test_arx_residual_is_rounding_without_noise_and_the_innovation_with_it():
    """a linear plant's own ARX fit leaves rounding; with an innovation of std 0.01 the RMS
    residual is 0.01 within 10 % and its largest value 2-4 times that."""
    y, u = first_order_loop(NOISE_WINDOW, 0.0)
    rms, peak = arx_residual(y[:, None], u[:, None])
    assert rms[0] < 1e-12 and peak[0] < 1e-11
    y, u = first_order_loop(20 * NOISE_WINDOW, 0.01)
    rms, peak = arx_residual(y[:, None], u[:, None])
    assert rms[0] == pytest.approx(0.01, rel=0.1)
    assert 2.0 * rms[0] < peak[0] < 4.5 * rms[0]


def test_no_noise_no_dead_zone():
    """a noise-free loop: the choice is due after NOISE_WINDOWS windows, and is none."""
    probe = NoiseProbe([1.0])
    y, u = first_order_loop(NOISE_WINDOWS * NOISE_WINDOW, 0.0)
    assert not fed(probe, y[:-1], u[:-1])          # one sample short of the last window
    assert probe.add([float(y[-1])], [float(u[-1])], [0.0])
    zone, why = probe.choose()
    assert zone == (0.0,)
    assert why.startswith("none: ") and f"< {NOISE_RATIO:g} (no noise seen)" in why


def test_noise_gives_a_dead_zone_of_the_largest_residual():
    """an innovation of std 0.01: the zone is the median window's largest residual,
    2-4.5 x the std, and the log line names it."""
    probe = NoiseProbe([1.0])
    y, u = first_order_loop(NOISE_WINDOWS * NOISE_WINDOW, 0.01)
    assert fed(probe, y, u, 0.01)
    zone, why = probe.choose()
    assert 0.02 < zone[0] < 0.045
    assert f"|eps| <= {zone[0]:.4g}" in why and "(noise)" in why


def test_a_residual_that_is_a_small_part_of_the_error_is_not_noise():
    """the same residual beside an error 100 times its size (what a plant of higher order
    than the fit leaves while the loop is far off): no dead zone, and why."""
    probe = NoiseProbe([1.0])
    y, u = first_order_loop(NOISE_WINDOWS * NOISE_WINDOW, 0.01)
    assert fed(probe, y, u, 0.01, eps=1.0)
    zone, why = probe.choose()
    assert zone == (0.0,)
    assert why.startswith("none: ") and f"< {NOISE_SHARE:g} (the error is not the noise's)" \
        in why


def test_the_zone_of_each_output_is_its_own():
    """two outputs, one noisy: only that one gets a zone."""
    probe = NoiseProbe([1.0, 1.0])
    y1, u = first_order_loop(NOISE_WINDOWS * NOISE_WINDOW, 0.01)
    y2, _ = first_order_loop(NOISE_WINDOWS * NOISE_WINDOW, 0.0)
    w = innovation(len(u), 0.01)
    for k in range(len(u)):
        probe.add([float(y1[k]), float(y2[k])], [float(u[k]), float(u[k])],
                  [float(-w[k]), 0.0])
    zone, why = probe.choose()
    assert zone[0] > 0.02 and zone[1] == 0.0
    assert "no learning step while |eps| <= [" in why


def test_an_interrupted_window_is_dropped():
    """a re-excitation mid-window: the samples before it form no window."""
    probe = NoiseProbe([1.0])
    y, u = first_order_loop(NOISE_WINDOW, 0.0)
    fed(probe, y[:NOISE_WINDOW - 1], u[:NOISE_WINDOW - 1])
    probe.interrupt()
    assert probe.windows == 0
    fed(probe, y, u)
    assert probe.windows == 1


def test_dead_zone_eps_leaves_out_or_zeroes_what_lies_inside():
    assert dead_zone_eps([1.0], [1.01], [0.02]) is None
    assert dead_zone_eps([1.0], [1.03], [0.02]) == [1.03]
    assert dead_zone_eps([1.0, 2.0], [1.01, 2.5], [0.02, 0.02]) == [1.0, 2.5]
    assert dead_zone_eps([1.0], [1.0], [0.0]) == [1.0]       # a zone of 0 holds nothing
    assert dead_zone_eps([1.0], [float("nan")], [0.02]) is not None


def run(path: Path, **overrides):
    cfg = load_config(path, {"seed": 0, **overrides})
    return run_loop(cfg, record_weights=False)


@pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)
def test_example5_noisy_chooses_a_dead_zone_and_its_command_is_smooth():
    """Example 5 noisy (eq 37-38), seed 0, full 30 s: the controller sees the noise in its
    first windows after switch-in, chooses a zone of 0.01-0.05 gal, and its command is
    smooth by the sweep's rule (without the dead zone it is not: u TV 85 /s against 78)."""
    t = run(CONFIGS / "example5_noisy.yaml")
    why = t.choices["controller.dead_zone"]
    assert "(noise)" in why, why
    zone = float(why.split("|eps| <= ")[1].split(" ")[0])
    assert 0.01 < zone < 0.05, why
    s = t.summary()
    assert s["rmse_last_third"] <= 0.05 * s["yd_peak_to_peak"], s
    assert command_smoothness(t.u, t.sample_time, *t.u_range)["smooth"], s
    off = run(CONFIGS / "example5_noisy.yaml", noise_detection=False)
    assert "controller.dead_zone" not in off.choices
    assert not command_smoothness(off.u, off.sample_time, *off.u_range)["smooth"]


@pytest.mark.parametrize("path, duration", [("example5.yaml", 3.0), ("example1.yaml", 3.0),
                                            ("suite/delay.yaml", 20.0)])
def test_noise_free_plants_choose_none_and_run_as_without_the_rule(path, duration):
    """Example 5 and 1 and the dead-time plant, noise-free: "none" is chosen, and every
    signal equals the run with noise_detection off, bit for bit."""
    on = run(CONFIGS / path, duration=duration)
    assert ": none: " in on.choices["controller.dead_zone"], on.choices
    off = run(CONFIGS / path, duration=duration, noise_detection=False)
    assert "controller.dead_zone" not in off.choices
    for topic, a in on.signals.items():
        assert np.array_equal(a, off.signals[topic], equal_nan=True), topic


def test_a_stated_dead_zone_wins_over_the_choice():
    """adaptation_dead_zone stated: logged as stated, nothing measured, and a step is left
    out exactly where every |eps| is within it."""
    p = resolve("controller", {"adaptation_dead_zone": 0.5, "u_min": -1.0, "u_max": 1.0})
    ctrl = Controller.from_params(p, 0)
    assert ctrl.choices["dead_zone"] == ("no learning step while |eps| <= 0.5 "
                                         "(adaptation_dead_zone, stated)")
    assert ctrl._noise is None
    assert ctrl._dead_zone([1.0], [1.4], [1.4]) is None
    assert ctrl._dead_zone([1.0], [1.6], [1.6]) == [1.6]
    assert ctrl._dead_zone([1.0], [0.5], [0.5]) is None
    assert ctrl.dead_zone_skips == 2
    off = Controller.from_params(resolve("controller", {"noise_detection": False}), 0)
    assert off._noise is None and "dead_zone" not in off.choices
    assert off._dead_zone([1.0], [1.0], [1.0]) == [1.0]


def test_example5_noisy_with_a_stated_dead_zone():
    """the designer's zone (0.015 gal) on Example 5 noisy, seed 0: used as stated, smooth."""
    t = run(CONFIGS / "example5_noisy.yaml", adaptation_dead_zone=0.015)
    assert t.choices["controller.dead_zone"].endswith("(adaptation_dead_zone, stated)")
    assert command_smoothness(t.u, t.sample_time, *t.u_range)["smooth"]
