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
handful of numbers. A single-output network passes its output sensitivity as a
float, a network of m outputs through ``s2``; the NLMS step (``nlms``) takes any
number of errors through a gain matrix for any number of outputs. The numpy
methods here are the reference it is tested against (``NEURO_MRAC_KERNEL=numpy``
selects them); the two agree to rounding.

Networks may share one input buffer (``xa``): the identifier's n single-output
networks all read its one regressor, written once per sample.
"""

from __future__ import annotations

import numpy as np

from neuro_mrac.core import kernel

__all__ = ["KERNEL", "MLP"]

KERNEL = kernel.NAME


def _scalar(v: np.ndarray | float) -> float:
    """The output sensitivity of a single-output network as a float."""
    if isinstance(v, float):
        return v
    return float(v[0]) if isinstance(v, list | tuple) else float(np.asarray(v).reshape(-1)[0])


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
    xa : numpy.ndarray, optional
        The input buffer ``[x; 1]`` (``n_in + 1`` values, the last 1) to read, shared
        with other networks; by default the network's own.

    Examples
    --------
    >>> net = MLP(2, 3, 1, np.random.default_rng(0))
    >>> net.forward(np.array([0.1, -0.2])).shape
    (1,)
    """

    def __init__(self, n_in: int, hidden: int, n_out: int, rng: np.random.Generator,
                 init_scale: float = 1.0, compiled: bool = True,
                 xa: np.ndarray | None = None) -> None:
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
        if xa is None:
            xa = np.zeros(n + 1)              # [x; 1]
        elif xa.shape != (n + 1,) or xa.dtype != np.float64:
            raise ValueError(f"xa must be {n + 1} float64 values ([x; 1]), got {xa.shape}")
        self.xa = xa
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
        # nlms (numpy reference): the m output gradients d out_j / d w, one row each
        self._rows = np.zeros((m, self.size))
        net = (kernel.compiled.Net(self.params, self.velocity, self.grad, self.xa, self.aa,
                                   self.d1, self.out, self.s1, n, h, m, self.s2)
               if compiled and kernel.compiled is not None else None)
        # The compiled net of any size, and by output count: the single-output methods
        # test _k alone (their path as it always was), the m-output ones _km.
        self._net = net
        self._k = net if m == 1 else None
        self._km = net if m > 1 else None

    @property
    def compiled(self) -> bool:
        """Whether the per-sample steps run in the compiled kernel."""
        return self._net is not None

    def _layers(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, n, m = self.hidden, self.n_in, self.n_out
        return (flat[:h * (n + 1)].reshape(h, n + 1), flat[h * (n + 1):].reshape(m, h + 1))

    def forward(self, x: np.ndarray | None = None) -> np.ndarray:
        """Network output for input ``x``; keeps the activations for ``backward``.

        The returned array is a work buffer, overwritten by the next call. An owner
        may build its regressor in ``self.x`` directly and pass it (or None: the
        input buffer as it is), saving a copy.
        """
        if x is not None and x is not self.x:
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

    def forward1(self, x: np.ndarray | None = None) -> float:
        """``forward`` of a single-output network, as a float."""
        if x is not None and x is not self.x:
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
        """One NLMS-scaled eq 8 step on ``F = error^2`` through a float gain (single output).

        ``nlms`` of one error for a single-output network.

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
        self.nlms((error,), (gain,), step, delta, momentum)

    def nlms(self, errors: tuple[float, ...] | list[float], gain: tuple[float, ...] |
             list[float] | None, step: float, delta: float, momentum: float) -> None:
        """One NLMS-scaled eq 8 momentum step for ``ne`` errors through an ``ne x m`` gain.

        ``gain`` is row-major (``ne * m`` values); None is the identity (``ne = m``).

        Notes
        -----
        ``F = |e - gain d out|^2``: with ``G_j = d out_j / d w`` at the last forward
        pass, the eq 8 increment is ``(1 - gamma) step sum_j c_j G_j``, ``c = gain^T e /
        (delta + |gain G|_F^2)``, ``|gain G|_F^2 = sum_jl (gain^T gain)_jl <G_j, G_l>``:
        one step moves ``gain out`` by about ``step e``, whatever the scales. For one error
        and one output it is ``normalised_step``, and its numbers are that step's (every
        sum starts from its first term).
        """
        if self._net is not None:
            self._net.nlms(errors, gain, step, delta, momentum)
            return
        m = self.n_out
        if m == 1:
            rows = (self.backward(1.0),)    # d out / d w of the one output, in grad
        else:
            rows = self._rows
            for j in range(m):
                self._output_gradient(j, rows[j])
        gram = [[float(np.dot(rows[j], rows[el])) for el in range(m)] for j in range(m)]
        t = -(1.0 - momentum) * step
        ne = len(errors)
        if gain is None:
            num = [t * errors[j] for j in range(m)]
            norm = gram[0][0]
            for j in range(1, m):
                norm += gram[j][j]
        else:
            num = []
            norm = None
            for j in range(m):
                acc = (t * errors[0]) * gain[j]
                for i in range(1, ne):
                    acc += (t * errors[i]) * gain[i * m + j]
                num.append(acc)
                for el in range(m):
                    g2 = gain[j] * gain[el]
                    for i in range(1, ne):
                        g2 += gain[i * m + j] * gain[i * m + el]
                    term = g2 * gram[j][el]
                    norm = term if norm is None else norm + term
        den = delta + norm
        g = self.grad
        np.multiply(rows[0], num[0] / den, out=g)
        for j in range(1, m):
            g += rows[j] * (num[j] / den)
        self.velocity *= momentum
        self.velocity -= g
        self.params += self.velocity

    def _output_gradient(self, j: int, row: np.ndarray) -> None:
        """``d out_j / d w`` at the last forward pass into ``row`` (the params layout)."""
        h, n, m = self.hidden, self.n_in, self.n_out
        s1 = self.s1
        np.multiply(self.W2[j], self.d1, out=s1)
        np.multiply(s1[:, None], self._xa_row, out=row[:h * (n + 1)].reshape(h, n + 1))
        r2 = row[h * (n + 1):].reshape(m, h + 1)
        r2[:] = 0.0
        r2[j] = self.aa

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

    def write_block(self, payload: np.ndarray, w1_at: int, b1_at: int, w2_at: int,
                    w2_stride: int, b2_at: int, ratios: float | list[float]) -> None:
        """Write W1, b1, W2 and b2 into a weights payload at the given offsets.

        W1's h rows of n_in at ``w1_at`` (contiguous), b1 at ``b1_at``, W2's row k at
        ``w2_at + k w2_stride`` and b2 at ``b2_at``, both times ``ratios[k]`` (a float: the
        same for every row): one block of a payload carrying several networks as one.
        """
        if self._net is not None:
            self._net.write_block(payload, w1_at, b1_at, w2_at, w2_stride, b2_at, ratios)
            return
        h, n, m = self.hidden, self.n_in, self.n_out
        payload[w1_at:w1_at + h * n].reshape(h, n)[:] = self.W1
        payload[b1_at:b1_at + h] = self.b1
        for k in range(m):
            ratio = ratios if isinstance(ratios, float) else float(ratios[k])
            at = w2_at + k * w2_stride
            np.multiply(self.W2[k], ratio, out=payload[at:at + h])
            payload[b2_at + k] = self.b2[k] * ratio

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
