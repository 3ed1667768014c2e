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
from neuro_mrac.core.sensitivity import Sensitivity, identifier_jacobian, payload_jacobian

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
                 lambda: net.input_jacobian(np.array([0]), np.zeros(1)),
                 lambda: net.nlms([1.0], None, 0.5, 0.1, 0.0),
                 lambda: net.write_block(np.zeros(40), 0, 0, 0, 1, 0, 1.0)):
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
    jac = kernel.compiled.payload_sensitivity
    one = ([0.0], [1.0], [1.0])      # u offset, u scale, y scale
    for bad in (("6", 5, 1, [0], [0.1]), (6, 5.5, 1, [0], [0.1]), (6, 5, 1, [None], [0.1]),
                (6, 5, 1, [0], ["u"]), (6, 5, 1, [2**80], [0.1]), (6, 5, 1, 0, [0.1])):
        with pytest.raises((TypeError, OverflowError)):
            jac(payload, *bad, *one, x)
    for slot in (-1, 5):
        with pytest.raises(ValueError, match="u_slot index"):
            jac(payload, 6, 5, 1, [slot], [0.1], *one, x)
    with pytest.raises(ValueError, match="u has 2 values, expected 1"):
        jac(payload, 6, 5, 1, [0], [0.1, 0.2], *one, x)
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
    [j] = Sensitivity.from_params(UNGATED).jacobian(payload, [u], shapes)
    xu = x.copy()
    xu[slot] = (u - u_offset) / u_scale
    expect = identifier_jacobian(W1, b1, W2, xu, [slot], [u_scale], [y_scale])
    assert j == pytest.approx(float(expect[0, 0]), rel=1e-12)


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
def test_payload_sensitivity_matches_the_reference_and_finite_differences(n, h, m):
    """the m x r Jacobian of a payload (row-major) and its output equal the numpy reference
    (``sensitivity.payload_jacobian``) to 1e-12, and the Jacobian central differences."""
    payload, (W1, b1, W2, b2, x) = payload_of(h, n, m, seed=m)
    cols = [1, 3, 4][:min(3, m + 1)]
    r = len(cols)
    u = [0.3, -0.7, 1.1][:r]
    u_offset, u_scale, y_scale = [0.5] * r, [2.0] * r, [1.5] * m
    xu = np.empty(n)
    jac, pred = kernel.compiled.payload_sensitivity(payload, h, n, m, cols, u, u_offset,
                                                    u_scale, y_scale, xu)
    expect_x = x.copy()
    expect_x[cols] = (np.array(u) - 0.5) / 2.0
    np.testing.assert_array_equal(xu, expect_x)
    ref_jac, ref_pred = payload_jacobian((W1, b1, W2, b2, x), cols, u, u_offset, u_scale,
                                         y_scale, np.empty(n), np.empty(h))
    np.testing.assert_allclose(jac, ref_jac, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred, ref_pred, rtol=0, atol=1e-12)

    def out(v):
        return W2 @ np.tanh(W1 @ v + b1) + b2
    fd = finite_difference(out, expect_x, cols) * 1.5 / 2.0      # dy/du = y_scale/u_scale d out
    np.testing.assert_allclose(np.reshape(jac, (m, r)), fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("n,h,m", MULTI_SIZES)
@pytest.mark.parametrize("errors, with_gain", [(1, True), (2, True), (3, True), (0, False)])
def test_nlms_matches_the_numpy_reference(n, h, m, errors, with_gain):
    """the NLMS step of several errors through a gain matrix (or the identity) agrees with
    numpy to 1e-12 over 100 steps, for any number of outputs."""
    fast, ref = pair_m(n, h, m)
    rng = np.random.default_rng(5)
    ne = errors if with_gain else m
    for _ in range(100):
        x = rng.normal(size=n)
        fast.forward(x)
        ref.forward(x)
        e = rng.normal(size=ne).tolist()
        gain = rng.normal(size=ne * m).tolist() if with_gain else None
        fast.nlms(e, gain, 0.4, 0.05, 0.2)
        ref.nlms(e, gain, 0.4, 0.05, 0.2)
        np.testing.assert_allclose(fast.params, ref.params, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.velocity, ref.velocity, rtol=0, atol=1e-12)


def test_nlms_of_one_error_is_the_single_output_step_exactly():
    """nlms([e], [g]) and nlms([e], None) of a single-output network are normalised_step's
    numbers, bit for bit, on the kernel and on numpy."""
    for compiled in (True, False):
        a, b, c = (MLP(5, 4, 1, np.random.default_rng(2), compiled=compiled) for _ in range(3))
        rng = np.random.default_rng(3)
        for _ in range(50):
            x = rng.normal(size=5)
            for net in (a, b, c):
                net.forward(x)
            e, g = float(rng.normal()), float(rng.normal())
            a.normalised_step(e, g, 0.5, 0.1, 0.01)
            b.nlms([e], [g], 0.5, 0.1, 0.01)
            c.normalised_step(e, 1.0, 0.5, 0.1, 0.01)
            np.testing.assert_array_equal(a.params, b.params)
            b.params[:] = a.params       # the identity path against the float gain 1.0
            b.velocity[:] = a.velocity
            b.forward(x)
            c.forward(x)
            b.nlms([e], None, 0.5, 0.1, 0.01)
            c.params[:] = a.params
            c.velocity[:] = a.velocity
            c.forward(x)
            c.normalised_step(e, 1.0, 0.5, 0.1, 0.01)
            np.testing.assert_array_equal(b.params, c.params)
            a.params[:] = b.params
            a.velocity[:] = b.velocity


def test_nlms_step_moves_gain_out_by_the_step_times_the_error():
    """the normalised step to first order: with A = gain d out / d w (ne x P), one step
    (no momentum, delta ~ 0) moves gain out by step A A^T e / |A|_F^2 (for one error and
    one output: by step e)."""
    for m, ne in ((1, 1), (2, 2), (3, 2)):
        net = MLP(4, 6, m, np.random.default_rng(7), compiled=False)
        x = np.random.default_rng(8).normal(size=4)
        gain = np.random.default_rng(9).normal(size=(ne, m))
        e = 1e-5 * np.random.default_rng(10).normal(size=ne)
        before = net.forward(x).copy()
        G = np.zeros((m, net.size))
        for j in range(m):
            net._output_gradient(j, G[j])
        A = gain @ G
        net.nlms(e.tolist(), gain.ravel().tolist(), 0.5, 1e-12, 0.0)
        moved = gain @ (net.forward(x) - before)
        np.testing.assert_allclose(moved, 0.5 * (A @ A.T) @ e / np.sum(A * A), rtol=1e-3)


@pytest.mark.parametrize("m", [1, 3])
def test_write_block_is_the_reference(m):
    """the kernel writes W1, b1, W2 and b2 (rows times their ratios) where the numpy
    reference does, and nothing else."""
    fast, ref = pair_m(5, 4, m)
    a, b = np.full(200, -1.0), np.full(200, -1.0)
    ratios = 0.7 if m == 1 else [0.7, 1.0, 2.5]
    for net, out in ((fast, a), (ref, b)):
        net.write_block(out, 3, 40, 60, 9, 100, ratios)
    np.testing.assert_array_equal(a, b)
    assert np.array_equal(a[3:23].reshape(4, 5), fast.W1) and (a[:3] == -1.0).all()
    np.testing.assert_allclose(a[60:64], fast.W2[0] * 0.7, rtol=0, atol=0)
    with pytest.raises(ValueError, match="offsets do not fit"):
        fast.write_block(np.zeros(20), 3, 40, 60, 9, 100, ratios)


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
    with pytest.raises(ValueError, match="nlms: errors has 3 values, expected 2"):
        k.nlms([1.0, 2.0, 3.0], None, 0.5, 0.1, 0.0)
    with pytest.raises(ValueError, match="nlms: gain has 2 values, expected 4"):
        k.nlms([1.0, 2.0], [1.0, 0.0], 0.5, 0.1, 0.0)
    with pytest.raises(TypeError):
        k.nlms([1.0, "e"], None, 0.5, 0.1, 0.0)
    buffers = [np.zeros(s) for s in (37, 37, 37, 5, 6, 5, 2, 5)]
    with pytest.raises(TypeError, match="needs its s2 buffer"):
        kernel.compiled.Net(*buffers, 4, 5, 2)
    with pytest.raises(ValueError, match="s2 must be 2"):
        kernel.compiled.Net(*buffers, 4, 5, 2, np.zeros(3))
    single = kernel.compiled.Net(*(np.zeros(s) for s in (31, 31, 31, 5, 6, 5, 1, 5)), 4, 5)
    with pytest.raises(ValueError, match="needs the Net's s2 buffer"):
        single.backward_s2(1.0)


def test_payload_sensitivity_conversions_are_checked():
    """wrong types are TypeErrors; sizes and input indices out of range are ValueErrors."""
    h, n, m = 6, 5, 2
    payload, _ = payload_of(h, n, m, seed=0)
    cols, u, x = [0, 4], [0.0, 0.0], np.empty(n)
    scales = ([0.0] * 2, [1.0] * 2, [1.0] * m)
    f = kernel.compiled.payload_sensitivity
    for bad in (("6", n, m), (h, 5.5, m), (h, n, None)):
        with pytest.raises(TypeError):
            f(payload, *bad, cols, u, *scales, x)
    with pytest.raises(TypeError, match="10 arguments"):
        f(payload, h, n, m, cols, u, x)
    with pytest.raises(ValueError, match="u_slot index 5"):
        f(payload, h, n, m, [0, 5], u, *scales, x)
    with pytest.raises(ValueError, match="at least 55"):      # 6*5 + 6 + 2*6 + 2 + 5
        f(payload[:54], h, n, m, cols, u, *scales, x)
    with pytest.raises(ValueError, match="x must be 5"):
        f(payload, h, n, m, cols, u, *scales, np.empty(4))
    with pytest.raises(ValueError, match="u has 3 values, expected 2"):
        f(payload, h, n, m, cols, [0.0] * 3, *scales, x)
    with pytest.raises(ValueError, match="y_scale has 1 values, expected 2"):
        f(payload, h, n, m, cols, u, scales[0], scales[1], [1.0], x)
    with pytest.raises(ValueError, match="must be >= 1"):
        f(payload, h, n, 0, cols, u, *scales, x)
