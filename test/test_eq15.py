"""Eq 15 with the measured eps is Delta V < 0 restated, and the summary names the figure for
what it is; the controller's updates per plant sample (Example 1's 0.1 ms)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from neuro_mrac.core.augmented import eq15_margin
from neuro_mrac.core.config import load_config
from neuro_mrac.core.controller import Controller
from neuro_mrac.core.loop import run_loop

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)


@pytest.mark.parametrize("e_next, margin", [(0.7, 0.51), (1.2, -0.44)])
def test_eq15_margin_matches_a_hand_computation(e_next, margin):
    """A = 0.5, B = 0.2, e(k) = 1, e(k-1) = 0.5, by hand: eps(k+1) = e(k+1) - 0.5 - 0.1
    (eq 12); left side -e Q e = (1 - 0.25) 1 = 0.75; right side 2 eps 0.5 + 2 eps 0.1
    + 2 (0.5)(0.1) + 0.1^2 + eps^2. e(k+1) = 0.7: eps 0.1, right 0.24, margin 0.51 (held);
    e(k+1) = 1.2: eps 0.6, right 0.6 + 0.12 + 0.1 + 0.01 + 0.36 = 1.19, margin -0.44."""
    A, B, e, e_prev = 0.5, 0.2, 1.0, 0.5
    eps = e_next - A * e - B * e_prev
    assert eq15_margin([eps], [e], [A * e], [B * e_prev]) == pytest.approx(margin, abs=1e-12)
    # and the sign says what eq 15 promises: Delta V = e(k+1)^2 - e(k)^2 < 0 iff it held
    assert (margin > 0) == (e_next ** 2 < e ** 2)


def test_eq15_margin_is_minus_delta_v_for_matrices():
    """MIMO, A not symmetric (Q = A^T A - I): the printed terms sum to -Delta V (eq 14)."""
    rng = np.random.default_rng(3)
    A, B = rng.uniform(-0.5, 0.5, (2, 2)), rng.uniform(-0.3, 0.3, (2, 2))
    e, e_prev, eps = (rng.standard_normal(2) for _ in range(3))
    e_next = eps + A @ e + B @ e_prev               # eq 12
    assert eq15_margin(eps, e, A @ e, B @ e_prev) == pytest.approx(
        e @ e - e_next @ e_next, abs=1e-12)


def test_the_summary_counts_the_samples_where_the_error_shrank():
    """example 1, 2 s: the status' eq 15 margin at k, computed from ym(k)'s terms, equals
    -(V(k) - V(k-1)) (eq 12 holds by construction, so eq 15 with the measured eps says no
    more than Delta V < 0); the summary's error_shrank_fraction equals a recount from y and
    yd alone (samples after switch-in where |e(k)| < |e(k-1)|)."""
    traj = run_loop(load_config(CONFIGS / "example1.yaml", {"duration": 2.0}),
                    record_weights=False)
    margin = traj.field("controller/status", "eq15_margin")
    dv = traj.field("controller/status", "lyapunov_dv")
    np.testing.assert_allclose(margin[1:], -dv[1:], rtol=0, atol=1e-12 * np.max(np.abs(dv)))
    switched = traj.field("controller/status", "switched_in")
    e = traj.yd - traj.y
    after = np.flatnonzero(switched[:-1] == 1.0) + 1
    assert len(after) > 1000
    s = traj.summary()
    assert s["error_shrank_samples"] == len(after)
    assert s["error_shrank_fraction"] == pytest.approx(
        np.mean(np.abs(e[after]) < np.abs(e[after - 1])), abs=1e-12)
    assert 0.0 < s["error_shrank_fraction"] < 1.0
    assert "eq15_held_fraction" not in s


def controller_move(updates: int) -> float:
    """How far one learning sample moves NNC's output at x_c(0) (paper example 1 values,
    no warm-up, no momentum)."""
    p = load_config(CONFIGS / "paper" / "example1.yaml").params("controller")
    p.update(updates_per_sample=updates, warmup=0.0, momentum=0.0)
    ctrl = Controller.from_params(p, seed=0)
    ctrl.step(0, [0.0], [0.5], [0.3], None, None)
    x0, out0 = ctrl.x.copy(), float(ctrl.net.out[0])
    ctrl.step(1, [0.1], [0.5], [0.3], [0.4], [0.8])      # eps(1) = 0.3, J(0) = 0.8
    return ctrl.net.forward1(x0) - out0


def test_ten_updates_per_sample_take_ten_learning_steps_on_the_sample_error():
    """updates_per_sample 10: NNC's output at x_c(k-1) moves ~10x as far as with one step
    (small steps at the printed rate, each at the updated weights), in the same direction."""
    one, ten = controller_move(1), controller_move(10)
    assert one != 0.0
    assert ten / one == pytest.approx(10.0, rel=0.05)
