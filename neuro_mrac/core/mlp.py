"""One-hidden-layer perceptron with momentum back-propagation (section 2.2, eq 8-10).

``out = W2 tanh(W1 x + b1) + b2``: tanh hidden units, linear output.

Layout, chosen so one sample costs a handful of numpy calls and no allocation:
each layer's weights and bias sit side by side, ``[W1 | b1]`` acting on
``[x; 1]`` and ``[W2 | b2]`` on ``[a1; 1]``, so a layer is one product and its
gradient one outer product; both layers live in one flat vector (and their
momentum terms in another), so eq 8 updates every parameter with three
in-place vector operations.

Kernel: a network runs its per-sample steps in the compiled kernel
(:mod:`neuro_mrac.core.kernel`) when it was built, on these same buffers: each
step is then one call instead of 5-12 numpy calls of ~0.5 us overhead on a
handful of numbers. A single-output network (this package's SISO ones) passes
its output sensitivity as a float, a network of m outputs through ``s2``. The
numpy methods here are the reference it is tested against
(``NEURO_MRAC_KERNEL=numpy`` selects them); the two agree to rounding.
"""

from __future__ import annotations

import numpy as np

from neuro_mrac.core import kernel

__all__ = ["KERNEL", "MLP", "input_jacobian_at"]

KERNEL = kernel.NAME


def input_jacobian_at(W1: np.ndarray, b1: np.ndarray, W2: np.ndarray, b2: np.ndarray,
                      x: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(d out / d x[inputs], out)`` of ``out = W2 tanh(W1 x + b1) + b2`` at ``x``.

    The numpy reference of the kernel's ``payload_jacobians`` (an identifier's weights
    payload, section 2.6): shapes ``(m, len(inputs))`` and ``(m,)``.

    Notes
    -----
    ``d out / d x = W2 diag(1 - a1∘a1) W1``, a1 = tanh(W1 x + b1); its columns
    ``inputs`` are the entries of x that hold u(k), so for an n-output identifier
    and r inputs it is the n×r Jacobian dy_hat(k+1)/du(k) in normalised units.
    """
    a1 = np.tanh(W1 @ x + b1)
    return (W2 * (1.0 - a1 * a1)) @ W1[:, inputs], W2 @ a1 + b2


def _scalar(v: np.ndarray | float) -> float:
    """The output sensitivity of a single-output network as a float."""
    return v if isinstance(v, float) else float(np.asarray(v).reshape(-1)[0])


class MLP:
    """A two-layer network ``n_in -> hidden (tanh) -> n_out (linear)``.

    Parameters
    ----------
    n_in, hidden, n_out : int
        Layer sizes (the paper's "5-5-1" is ``MLP(5, 5, 1)``).
    rng : numpy.random.Generator
        Draws the initial weights.
    init_scale : float
        Weights are uniform in ``±init_scale / sqrt(fan_in)``; biases start at 0.
    compiled : bool
        Run the per-sample steps in the compiled kernel when it was built; False
        runs the numpy reference.

    Examples
    --------
    >>> net = MLP(2, 3, 1, np.random.default_rng(0))
    >>> net.forward(np.array([0.1, -0.2])).shape
    (1,)
    """

    def __init__(self, n_in: int, hidden: int, n_out: int, rng: np.random.Generator,
                 init_scale: float = 1.0, compiled: bool = True) -> None:
        for name, v in (("n_in", n_in), ("hidden", hidden), ("n_out", n_out)):
            if int(v) < 1:
                raise ValueError(f"{name} must be >= 1, got {v!r}")
        self.n_in, self.hidden, self.n_out = n, h, m = int(n_in), int(hidden), int(n_out)
        # Shapes of W1, b1, W2, b2 as they travel (row-major, in that order).
        self.shapes = ((h, n), (h,), (m, h), (m,))
        self.size = h * (n + 1) + m * (h + 1)
        self.params = np.zeros(self.size)
        self.velocity = np.zeros(self.size)   # ΔW(k-1) of eq 8
        self.grad = np.zeros(self.size)
        self.L1, self.L2 = self._layers(self.params)      # [W1|b1], [W2|b2]
        self.G1, self.G2 = self._layers(self.grad)
        self.W1, self.b1 = self.L1[:, :n], self.L1[:, n]
        self.W2, self.b2 = self.L2[:, :h], self.L2[:, h]
        self.W1[:] = rng.uniform(-init_scale, init_scale, (h, n)) / np.sqrt(n)
        self.W2[:] = rng.uniform(-init_scale, init_scale, (m, h)) / np.sqrt(h)
        # Work buffers of the last forward pass, reused by backward and the Jacobian.
        self.xa = np.zeros(n + 1)            # [x; 1]
        self.xa[n] = 1.0
        self.x = self.xa[:n]
        self.aa = np.ones(h + 1)             # [a1; 1]
        self.a1 = self.aa[:h]
        self.d1 = np.zeros(h)                # tanh'(z) = 1 - a1^2
        self.out = np.zeros(m)
        self.s1 = np.zeros(h)
        self.s2 = np.zeros(m)
        self._s1_col, self._xa_row = self.s1[:, None], self.xa[None, :]
        self._s2_col, self._aa_row = self.s2[:, None], self.aa[None, :]
        self._w2_row, self._g2_row = self.W2[0], self.G2[0]   # single-output fast path
        net = (kernel.compiled.Net(self.params, self.velocity, self.grad, self.xa, self.aa,
                                   self.d1, self.out, self.s1, n, h, m, self.s2)
               if compiled and kernel.compiled is not None else None)
        # The compiled net of any size, and by output count: the single-output methods
        # test _k alone (their path as it always was), the m-output ones _km.
        self._net = net
        self._k = net if m == 1 else None
        self._km = net if m > 1 else None

    def _layers(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, n, m = self.hidden, self.n_in, self.n_out
        return (flat[:h * (n + 1)].reshape(h, n + 1), flat[h * (n + 1):].reshape(m, h + 1))

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Network output for input ``x``; keeps the activations for ``backward``.

        The returned array is a work buffer, overwritten by the next call. An owner
        may build its regressor in ``self.x`` directly and pass it, saving a copy.
        """
        if x is not self.x:
            self.x[:] = x
        if self._net is not None:
            self._net.forward()
            return self.out
        np.dot(self.L1, self.xa, out=self.a1)
        np.tanh(self.a1, out=self.a1)
        np.multiply(self.a1, self.a1, out=self.d1)
        np.subtract(1.0, self.d1, out=self.d1)
        np.dot(self.L2, self.aa, out=self.out)
        return self.out

    def forward1(self, x: np.ndarray) -> float:
        """``forward`` of a single-output network, as a float."""
        if x is not self.x:
            self.x[:] = x
        if self._k is not None:
            return self._k.forward()
        return float(self.forward(x)[0])

    def backward(self, s2: np.ndarray | float, scale: float = 1.0) -> np.ndarray:
        """Gradient of the loss w.r.t. every parameter, for the last forward pass.

        Notes
        -----
        ``s2 = dF/d(out)`` is the output sensitivity (linear output layer, eq 9);
        the hidden sensitivity is eq 10, ``s1 = (1 - a1∘a1) ∘ (W2^T s2)``, and
        the gradients are ``dF/dW^m = s^m (a^(m-1))^T``, ``dF/db^m = s^m``.
        Returns the flat gradient times ``scale`` (a work buffer).
        """
        if self.n_out == 1:
            s2 = _scalar(s2) * scale
            if self._k is not None:
                self._k.backward(s2)
                return self.grad
            np.multiply(self._w2_row, s2, out=self.s1)
            np.multiply(self.aa, s2, out=self._g2_row)
        else:
            self.s2[:] = s2
            if self._km is not None:
                self._km.backward_s2(scale)
                return self.grad
            self.s2 *= scale
            np.dot(self.W2.T, self.s2, out=self.s1)
            np.multiply(self._s2_col, self._aa_row, out=self.G2)
        self.s1 *= self.d1
        np.multiply(self._s1_col, self._xa_row, out=self.G1)
        return self.grad

    def train_step(self, s2: np.ndarray | float, learning_rate: float,
                   momentum: float) -> None:
        """Back-propagate ``s2 = dF/d(out)`` and apply one momentum step, eq 8.

        Notes
        -----
        ``ΔW(k) = γ ΔW(k-1) - (1-γ) α dF/dW``, then ``W(k+1) = W(k) + ΔW(k)``,
        for every weight and bias at once (``α`` = learning_rate, ``γ`` = momentum).
        The factor ``(1-γ) α`` is folded into ``s2``: the gradient is linear in it.
        """
        if self._k is not None:
            self._k.train_step(_scalar(s2) * ((1.0 - momentum) * learning_rate), momentum)
            return
        if self._km is not None:
            self.s2[:] = s2
            self._km.train_step_s2((1.0 - momentum) * learning_rate, momentum)
            return
        self.backward(s2, (1.0 - momentum) * learning_rate)
        self.velocity *= momentum
        self.velocity -= self.grad
        self.params += self.velocity

    def normalised_step(self, error: float, gain: float, step: float, delta: float,
                        momentum: float) -> None:
        """One NLMS-scaled eq 8 momentum step on ``F = error^2``, ``dF/d out = -2 error gain``.

        Notes
        -----
        With ``g = d out / d w`` at the last forward pass, the rate
        ``alpha = step / (2 (delta + gain^2 |g|^2))`` makes one step change
        ``gain * out`` by about ``step * error`` (the normalised LMS of adaptive
        filtering): the step is independent of the scales of x, out and gain.
        """
        if self._k is not None:
            self._k.normalised_step(error, gain, step, delta, momentum)
            return
        g = self.backward(1.0)
        gg = float(np.dot(g, g))
        # (1 - gamma) alpha s2 with s2 = -2 error gain: the eq 8 increment is -coef * g.
        coef = -(1.0 - momentum) * step * error * gain / (delta + gain * gain * gg)
        g *= coef
        self.velocity *= momentum
        self.velocity -= g
        self.params += self.velocity

    def normalised_step_matrix(self, error: np.ndarray, gain: np.ndarray, step: float,
                               delta: float, momentum: float) -> None:
        """``normalised_step`` for a vector error through a matrix gain (n errors, m outputs).

        Notes
        -----
        ``F = |error - gain d out|^2`` with ``gain`` n x m: the eq 8 gradient is
        ``-2 G^T gain^T error``, ``G = d out / d w`` (m x P), and the NLMS rate
        divides it by ``2 (delta + |gain G|_F^2)``. ``|gain G|_F^2 = sum(gain^T gain *
        Gram)`` with ``Gram = <g_j, g_l> = |aa|^2 I + |xa|^2 S S^T``, ``S = W2 diag(1 -
        a1∘a1)``, so it costs one backward pass. For n = m = 1 this is ``normalised_step``.
        The numpy reference only (a network built with ``compiled=False``).
        """
        s = gain.T @ error
        S = self.W2 * self.d1
        gram = float(self.xa @ self.xa) * (S @ S.T) + float(self.aa @ self.aa) * np.eye(
            self.n_out)
        norm = delta + float(np.sum((gain.T @ gain) * gram))
        g = self.backward(s if self.n_out > 1 else float(s[0]))
        g *= (1.0 - momentum) * step / norm
        self.velocity *= momentum
        self.velocity += g
        self.params += self.velocity

    def input_jacobian(self, inputs: np.ndarray | None = None) -> np.ndarray:
        """``d out / d x[inputs]`` at the last forward pass (section 2.6).

        ``W2 diag(1 - a1∘a1) W1``, the chain rule through the tanh layer, shape
        ``(n_out, n_in)``; with ``inputs`` (indices into x) its columns of those
        entries, shape ``(n_out, len(inputs))`` (e.g. the u(k) entries: the n×r
        Jacobian an n-output identifier gives).
        """
        if inputs is None:
            return (self.W2 * self.d1) @ self.W1
        cols = np.asarray(inputs, dtype=np.int64).reshape(-1)
        if self._net is not None:
            out = np.empty((self.n_out, len(cols)))
            self._net.input_jacobian(cols, out)
            return out
        bad = [int(c) for c in cols if not 0 <= c < self.n_in]
        if len(cols) == 0 or bad:
            raise ValueError(f"input_jacobian: input index {bad[0] if bad else None} is not "
                             f"an index into the {self.n_in} inputs")
        return (self.W2 * self.d1) @ self.W1[:, cols]

    def write_weights(self, out: np.ndarray) -> None:
        """Write W1, b1, W2, b2 row-major and concatenated (the wire layout) into ``out``.

        ``out`` may be longer: its first ``size`` entries are written.
        """
        if self._net is not None:
            self._net.write_weights(out)
            return
        h, n, m = self.hidden, self.n_in, self.n_out
        i = h * n
        out[:i].reshape(h, n)[:] = self.W1
        out[i:i + h] = self.b1
        i += h
        out[i:i + m * h].reshape(m, h)[:] = self.W2
        out[i + m * h:i + m * h + m] = self.b2

    def read_weights(self, flat: np.ndarray) -> None:
        """Overwrite every parameter from a vector in the wire layout of ``write_weights``."""
        if flat.shape != (self.size,):
            raise ValueError(f"weights have shape {flat.shape}, expected ({self.size},)")
        h, n, m = self.hidden, self.n_in, self.n_out
        i = h * n
        self.W1[:] = flat[:i].reshape(h, n)
        self.b1[:] = flat[i:i + h]
        i += h
        self.W2[:] = flat[i:i + m * h].reshape(m, h)
        self.b2[:] = flat[i + m * h:i + m * h + m]
