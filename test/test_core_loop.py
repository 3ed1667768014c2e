from pathlib import Path

import numpy as np
import pytest

from neuro_mrac.core.config import load_config
from neuro_mrac.core.loop import run_loop

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper" / "example1.yaml"


def run(**over):
    return run_loop(load_config(CONFIG, {"duration": 0.5, **over}))


def test_same_seed_same_trajectory_bit_for_bit():
    """two runs with one seed are identical in every recorded signal."""
    a, b = run(seed=3), run(seed=3)
    for topic in a.signals:
        np.testing.assert_array_equal(a.signals[topic], b.signals[topic], err_msg=topic)


def test_other_seed_other_trajectory():
    """the seed drives the weights and the excitation."""
    assert not np.array_equal(run(seed=3).u, run(seed=4).u)


def test_trajectory_rows_line_up_with_the_topics():
    """row k of every topic is sample k; u_applied(k) is u(k-1); y_hat lines up with y."""
    tr = run()
    u = tr.u
    u_applied = tr.field("plant/output", "u_applied")
    assert u_applied[0] == 0.0
    np.testing.assert_array_equal(u_applied[1:], u[:-1])
    yd_next = tr.field("reference", "yd_next")
    np.testing.assert_array_equal(yd_next[:-1], tr.yd[1:])
    assert np.isnan(tr.y_hat[0]) and np.isfinite(tr.y_hat[1:]).all()


def test_pipelined_differs_but_stays_deterministic():
    """pipelined learning uses J(k-2): a different, equally reproducible run."""
    a, b = run(pipelined=True), run(pipelined=True)
    np.testing.assert_array_equal(a.u, b.u)
    assert not np.array_equal(a.u, run().u)


def test_commands_stay_within_actuator_limits():
    """u is always finite and within [u_min, u_max]."""
    tr = run(duration=2.0)
    assert np.isfinite(tr.u).all()
    assert tr.u.min() >= -10.0 and tr.u.max() <= 10.0
