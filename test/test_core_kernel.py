"""The compiled per-sample kernel computes what the numpy reference computes.

The kernel is optional (the install goes on without a C compiler): where it is
absent these tests skip and say why, except on CI (``CI=true``) with the kernel
not deselected, whose set-up has a compiler, so there a missing kernel fails.
"""

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS

from neuro_mrac.core import kernel, mlp
from neuro_mrac.core.config import load_config, resolve
from neuro_mrac.core.loop import run_loop
from neuro_mrac.core.mlp import MLP
from neuro_mrac.core.sensitivity import Sensitivity, identifier_jacobian

SIZES = [(1, 1), (5, 5), (6, 5), (9, 12)]
REQUIRED = os.environ.get("CI") == "true" and os.environ.get("NEURO_MRAC_KERNEL") != "numpy"
pytestmark = pytest.mark.skipif(kernel.compiled is None and not REQUIRED,
                                reason=f"no compiled kernel: {kernel.REASON}")

# eq 11's Jacobian alone: the sensitivity block without its sanity gate.
UNGATED = resolve("sensitivity", {"gate_error_ratio": 0.0})


def pair(n: int, h: int, seed: int = 0) -> tuple[MLP, MLP]:
    return (MLP(n, h, 1, np.random.default_rng(seed), compiled=True),
            MLP(n, h, 1, np.random.default_rng(seed), compiled=False))


def test_the_kernel_is_built():
    """the set-up compiled the kernel, so the loop runs on it (not the numpy reference)."""
    assert mlp.KERNEL == "c", f"no compiled kernel: {kernel.REASON}"
    assert kernel.REASON is None and kernel.problem(kernel.compiled) is None
    assert MLP(2, 3, 1, np.random.default_rng(0))._k is not None


def test_a_stale_kernel_is_refused_with_a_reason(tmp_path):
    """a .so built from another _mlp_kernel.c is not used: one line says so, numpy runs."""
    pkg = Path(mlp.__file__).resolve().parent.parent
    copy = tmp_path / "neuro_mrac"
    shutil.copytree(pkg, copy, ignore=shutil.ignore_patterns("__pycache__"))
    source = copy / "core" / "_mlp_kernel.c"
    source.write_text(source.read_text() + "/* edited after the build */\n")
    code = "from neuro_mrac.core import mlp; print(mlp.KERNEL)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(tmp_path)))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "numpy"
    assert "is stale: built from a _mlp_kernel.c with SHA-256" in out.stderr
    assert "running the numpy reference instead" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_methods_of_an_uninitialised_net_raise():
    """Net() whose __init__ failed or never ran refuses every method (no NULL dereference)."""
    net = kernel.compiled.Net.__new__(kernel.compiled.Net)
    for call in (net.forward, lambda: net.backward(1.0), lambda: net.train_step(1.0, 0.1),
                 lambda: net.normalised_step(1.0, 1.0, 0.5, 0.1, 0.0),
                 lambda: net.write_weights(np.zeros(40)), lambda: net.backward_s2(1.0),
                 lambda: net.train_step_s2(1.0, 0.1),
                 lambda: net.input_jacobian(np.array([0]), np.zeros(1))):
        with pytest.raises(RuntimeError, match="not initialised"):
            call()
    half = kernel.compiled.Net.__new__(kernel.compiled.Net)
    with pytest.raises(ValueError, match="velocity"):
        half.__init__(np.zeros(31), np.zeros(3), *(np.zeros(s) for s in (31, 5, 6, 5, 1, 5)),
                      4, 5)
    with pytest.raises(RuntimeError, match="not initialised"):
        half.forward()


def test_conversions_are_checked():
    """wrong argument types are TypeErrors, an out-of-range u_slot a ValueError naming it."""
    payload, x = np.zeros(6 * 7 + 1 + 5), np.zeros(5)
    jac = kernel.compiled.payload_jacobian
    for bad in (("6", 5, 0, 0.1), (6, 5.5, 0, 0.1), (6, 5, None, 0.1), (6, 5, 0, "u"),
                (6, 5, 2**80, 0.1)):
        with pytest.raises((TypeError, OverflowError)):
            jac(payload, *bad, x)
    for slot in (-1, 5):
        with pytest.raises(ValueError, match="u_slot index"):
            jac(payload, 6, 5, slot, 0.1, x)
    net = MLP(4, 5, 1, np.random.default_rng(0))._k
    with pytest.raises(TypeError):
        net.backward("s2")
    with pytest.raises(TypeError):
        net.train_step(1.0)


@pytest.mark.parametrize("n,h", SIZES)
def test_steps_match_the_numpy_reference(n, h):
    """forward, backward, eq 8 and the NLMS step agree with numpy to rounding over 50 steps."""
    fast, ref = pair(n, h)
    assert fast._k is not None and ref._k is None
    rng = np.random.default_rng(1)
    for i in range(50):
        x = rng.normal(size=n)
        np.testing.assert_allclose(fast.forward(x), ref.forward(x), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(fast.d1, ref.d1, rtol=1e-12, atol=1e-14)
        assert fast.forward1(x) == float(fast.out[0])
        np.testing.assert_allclose(fast.backward(0.3, 0.5), ref.backward(0.3, 0.5),
                                   rtol=1e-12, atol=1e-14)
        if i % 2:
            fast.train_step(0.2, 0.1, 0.3)
            ref.train_step(0.2, 0.1, 0.3)
        else:
            fast.normalised_step(0.4, 1.5, 0.5, 0.1, 0.2)
            ref.normalised_step(0.4, 1.5, 0.5, 0.1, 0.2)
        np.testing.assert_allclose(fast.params, ref.params, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(fast.velocity, ref.velocity, rtol=1e-10, atol=1e-13)


def test_write_weights_is_the_wire_layout():
    """the kernel writes W1, b1, W2, b2 exactly as the reference, leaving the rest alone."""
    fast, ref = pair(5, 7)
    a, b = np.full(fast.size + 3, -1.0), np.full(fast.size + 3, -1.0)
    fast.write_weights(a)
    ref.write_weights(b)
    np.testing.assert_array_equal(a, b)
    assert (a[fast.size:] == -1.0).all()


def test_kernel_rejects_wrong_buffers():
    """a buffer of the wrong size or type is a ValueError naming it, not a crash."""
    with pytest.raises(ValueError, match="xa"):
        kernel.compiled.Net(*(np.zeros(s) for s in (31, 31, 31, 3, 6, 5, 1, 5)), 4, 5)
    net = MLP(4, 5, 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="out must hold"):
        net.write_weights(np.zeros(3))
    with pytest.raises(ValueError, match="out must hold"):
        net.write_weights(np.zeros(40, dtype=np.float32))


@pytest.mark.parametrize("slot", [0, 3, 4])
def test_payload_jacobian_matches_the_reference(slot):
    """Sensitivity's compiled Jacobian equals identifier_jacobian (numpy) on a payload."""
    rng = np.random.default_rng(slot)
    h, n = 6, 5
    W1, b1, W2, b2, x = (rng.normal(size=s) for s in ((h, n), h, (1, h), 1, n))
    u_offset, u_scale, y_scale = 0.5, 4.0, 2.0
    payload = np.concatenate([W1.ravel(), b1, W2.ravel(), b2, x,
                              [slot, u_offset, u_scale, y_scale]])
    shapes = ((h, n), (h,), (1, h), (1,), (n,), (4,))
    u = 1.7
    j = Sensitivity.from_params(UNGATED).jacobian(payload, u, shapes)
    xu = x.copy()
    xu[slot] = (u - u_offset) / u_scale
    expect = identifier_jacobian(W1, b1, W2, xu, slot, u_scale, y_scale)
    assert j == pytest.approx(expect, rel=1e-12)


def test_a_whole_run_matches_the_numpy_reference():
    """Example 3 on the kernel and on the numpy reference (another process): the same run."""
    cfg = load_config(CONFIGS / "example3.yaml", {"duration": 5.0})
    y = run_loop(cfg, record_weights=False).y
    code = ("import sys, numpy as np; from neuro_mrac.core.config import load_config; "
            "from neuro_mrac.core.loop import run_loop; "
            "cfg = load_config(sys.argv[1], {'duration': 5.0}); "
            "np.save(sys.stdout.buffer, run_loop(cfg, record_weights=False).y)")
    env = dict(os.environ, NEURO_MRAC_KERNEL="numpy")
    out = subprocess.run([sys.executable, "-c", code, str(CONFIGS / "example3.yaml")],
                         capture_output=True, env=env, check=True, timeout=120)
    y_ref = np.load(io.BytesIO(out.stdout))
    assert len(y) == len(y_ref) == cfg.samples
    np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-9)


# ------------------------------------------------------- networks of several outputs

MULTI_SIZES = [(1, 1, 2), (3, 4, 2), (6, 5, 4), (9, 12, 4)]


def pair_m(n: int, h: int, m: int, seed: int = 0) -> tuple[MLP, MLP]:
    return (MLP(n, h, m, np.random.default_rng(seed), compiled=True),
            MLP(n, h, m, np.random.default_rng(seed), compiled=False))


@pytest.mark.parametrize("n,h,m", MULTI_SIZES)
def test_multi_output_steps_match_the_numpy_reference(n, h, m):
    """forward, backward and eq 8 of an m-output net agree with numpy to 1e-12, 300 steps.

    Each step is compared as it is taken, on the states both reached (no resync).
    """
    fast, ref = pair_m(n, h, m)
    assert fast._km is not None and fast._k is None and ref._net is None
    a, b = np.full(fast.size + 2, -1.0), np.full(fast.size + 2, -1.0)
    fast.write_weights(a)          # the wire layout, exactly
    ref.write_weights(b)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(2)
    for _ in range(300):
        x = rng.normal(size=n)
        s2 = rng.normal(size=m)
        np.testing.assert_allclose(fast.forward(x), ref.forward(x), rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.d1, ref.d1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.backward(s2, 0.7), ref.backward(s2, 0.7),
                                   rtol=0, atol=1e-12)
        fast.train_step(s2, 0.05, 0.3)
        ref.train_step(s2, 0.05, 0.3)
        np.testing.assert_allclose(fast.params, ref.params, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.velocity, ref.velocity, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.input_jacobian(range(n)), ref.input_jacobian(),
                                   rtol=0, atol=1e-12)


def finite_difference(f, x: np.ndarray, cols, step: float = 1e-6) -> np.ndarray:
    """Central differences of the vector f at x along the entries ``cols``: (len(f), len(cols))."""
    columns = []
    for c in cols:
        up, down = x.copy(), x.copy()
        up[c] += step
        down[c] -= step
        columns.append((f(up) - f(down)) / (2 * step))
    return np.array(columns).T


@pytest.mark.parametrize("n,h,m", MULTI_SIZES)
@pytest.mark.parametrize("compiled", [True, False])
def test_input_jacobian_of_chosen_inputs_against_finite_differences(n, h, m, compiled):
    """d out / d x[cols], m x len(cols), is the finite-difference Jacobian of forward."""
    net = MLP(n, h, m, np.random.default_rng(3), compiled=compiled)
    x = np.random.default_rng(4).normal(size=n)
    cols = [n - 1, 0] if n > 1 else [0]
    net.forward(x)
    J = net.input_jacobian(cols)
    assert J.shape == (m, len(cols))
    fd = finite_difference(lambda v: net.forward(v).copy(), x, cols)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)


def payload_of(h: int, n: int, m: int, seed: int) -> tuple[np.ndarray, tuple]:
    """An identifier weights payload (W1, b1, W2, b2, x, 4 trailing values) and its blocks."""
    rng = np.random.default_rng(seed)
    W1, b1, W2, b2, x = (rng.normal(size=s) for s in ((h, n), h, (m, h), m, n))
    return np.concatenate([W1.ravel(), b1, W2.ravel(), b2, x, np.zeros(4)]), (W1, b1, W2, b2, x)


@pytest.mark.parametrize("n,h,m", [(5, 6, 1), (5, 6, 2), (8, 5, 4)])
def test_payload_jacobians_match_the_reference_and_finite_differences(n, h, m):
    """the n x r Jacobian of a payload equals input_jacobian_at (numpy) and differences."""
    payload, (W1, b1, W2, b2, x) = payload_of(h, n, m, seed=m)
    cols = np.array([1, 3, 4][:min(3, m + 1)], dtype=np.int64)
    u_n = np.array([0.3, -0.7, 1.1][:len(cols)])
    xu, jac, pred = np.empty(n), np.empty((m, len(cols))), np.empty(m)
    kernel.compiled.payload_jacobians(payload, h, n, m, cols, u_n, xu, jac, pred)
    expect_x = x.copy()
    expect_x[cols] = u_n
    np.testing.assert_array_equal(xu, expect_x)
    J_ref, out_ref = mlp.input_jacobian_at(W1, b1, W2, b2, expect_x, cols)
    np.testing.assert_allclose(jac, J_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred, out_ref, rtol=0, atol=1e-12)
    fd = finite_difference(lambda v: mlp.input_jacobian_at(W1, b1, W2, b2, v, cols)[1],
                           expect_x, cols)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-8)
    if m == 1:
        # one output, one input: the single-output payload_jacobian's numbers
        one = kernel.compiled.payload_jacobian(payload, h, n, int(cols[0]), float(u_n[0]),
                                               np.empty(n))
        xs, j1, p1 = np.empty(n), np.empty((1, 1)), np.empty(1)
        kernel.compiled.payload_jacobians(payload, h, n, 1, cols[:1], u_n[:1], xs, j1, p1)
        assert one == pytest.approx((j1[0, 0], p1[0]), rel=1e-14)


def test_multi_output_calls_are_checked():
    """an m-output Net refuses the float-s2 steps; bad buffers and indices are ValueErrors."""
    net = MLP(4, 5, 2, np.random.default_rng(0))
    k = net._km
    for call in (lambda: k.backward(1.0), lambda: k.train_step(1.0, 0.1),
                 lambda: k.normalised_step(1.0, 1.0, 0.5, 0.1, 0.0)):
        with pytest.raises(ValueError, match="single-output Net; this one has 2 outputs"):
            call()
    with pytest.raises(TypeError):
        k.backward_s2("scale")
    with pytest.raises(TypeError):
        k.train_step_s2(1.0)
    with pytest.raises(ValueError, match="input index 4 is not an index into the 4 inputs"):
        net.input_jacobian([0, 4])
    with pytest.raises(ValueError, match="input index 4 is not an index into the 4 inputs"):
        MLP(4, 5, 2, np.random.default_rng(0), compiled=False).input_jacobian([0, 4])
    with pytest.raises(ValueError, match="int64 indices"):
        k.input_jacobian(np.array([0.0, 1.0]), np.empty(4))
    with pytest.raises(ValueError, match="out must be 4 contiguous float64"):
        k.input_jacobian(np.array([0, 1]), np.empty(3))
    buffers = [np.zeros(s) for s in (37, 37, 37, 5, 6, 5, 2, 5)]
    with pytest.raises(TypeError, match="needs its s2 buffer"):
        kernel.compiled.Net(*buffers, 4, 5, 2)
    with pytest.raises(ValueError, match="s2 must be 2"):
        kernel.compiled.Net(*buffers, 4, 5, 2, np.zeros(3))
    single = kernel.compiled.Net(*(np.zeros(s) for s in (31, 31, 31, 5, 6, 5, 1, 5)), 4, 5)
    with pytest.raises(ValueError, match="needs the Net's s2 buffer"):
        single.backward_s2(1.0)


def test_payload_jacobians_conversions_are_checked():
    """wrong types are TypeErrors; sizes and input indices out of range are ValueErrors."""
    h, n, m = 6, 5, 2
    payload, _ = payload_of(h, n, m, seed=0)
    cols, u_n = np.array([0, 4]), np.zeros(2)
    outs = (np.empty(n), np.empty((m, 2)), np.empty(m))
    f = kernel.compiled.payload_jacobians
    for bad in (("6", n, m), (h, 5.5, m), (h, n, None)):
        with pytest.raises(TypeError):
            f(payload, *bad, cols, u_n, *outs)
    with pytest.raises(TypeError, match="9 arguments"):
        f(payload, h, n, m, cols, u_n, *outs[:2])
    with pytest.raises(ValueError, match="input index 5"):
        f(payload, h, n, m, np.array([0, 5]), u_n, *outs)
    with pytest.raises(ValueError, match="at least 55"):      # 6*5 + 6 + 2*6 + 2 + 5
        f(payload[:54], h, n, m, cols, u_n, *outs)
    with pytest.raises(ValueError, match="jac must be 4"):
        f(payload, h, n, m, cols, u_n, outs[0], np.empty(3), outs[2])
    with pytest.raises(ValueError, match="u_n must be 2"):
        f(payload, h, n, m, cols, np.zeros(3), *outs)
    with pytest.raises(ValueError, match="must be >= 1"):
        f(payload, h, n, 0, cols, u_n, *outs)
