"""One-hidden-layer perceptron with momentum back-propagation (section 2.2, eq 8-10).

``out = W2 tanh(W1 x + b1) + b2``: tanh hidden units, linear output. All four
parameter blocks are views into one flat vector, and their momentum terms into
another, so one momentum step (eq 8) updates every weight with three in-place
vector operations and allocates nothing.
"""

from __future__ import annotations

import numpy as np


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

    Examples
    --------
    >>> net = MLP(2, 3, 1, np.random.default_rng(0))
    >>> net.forward(np.array([0.1, -0.2])).shape
    (1,)
    """

    def __init__(self, n_in: int, hidden: int, n_out: int, rng: np.random.Generator,
                 init_scale: float = 1.0) -> None:
        for name, v in (("n_in", n_in), ("hidden", hidden), ("n_out", n_out)):
            if int(v) < 1:
                raise ValueError(f"{name} must be >= 1, got {v!r}")
        self.n_in, self.hidden, self.n_out = int(n_in), int(hidden), int(n_out)
        h, n, m = self.hidden, self.n_in, self.n_out
        self.shapes = ((h, n), (h,), (m, h), (m,))
        self.size = h * n + h + m * h + m
        self.params = np.zeros(self.size)
        self.velocity = np.zeros(self.size)   # ΔW(k-1) of eq 8
        self.grad = np.zeros(self.size)
        self.W1, self.b1, self.W2, self.b2 = self._views(self.params)
        self.gW1, self.gb1, self.gW2, self.gb2 = self._views(self.grad)
        self.W1[:] = rng.uniform(-init_scale, init_scale, (h, n)) / np.sqrt(n)
        self.W2[:] = rng.uniform(-init_scale, init_scale, (m, h)) / np.sqrt(h)
        # Work buffers of the last forward pass, reused by backward/jacobian.
        self.x = np.zeros(n)
        self.a1 = np.zeros(h)
        self.d1 = np.zeros(h)        # tanh'(z) = 1 - a1^2
        self.out = np.zeros(m)
        self._s1 = np.zeros(h)

    def _views(self, flat: np.ndarray) -> tuple[np.ndarray, ...]:
        out, i = [], 0
        for shape in self.shapes:
            n = int(np.prod(shape))
            out.append(flat[i:i + n].reshape(shape))
            i += n
        return tuple(out)

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Network output for input ``x``; keeps the activations for ``backward``.

        The returned array is a work buffer, overwritten by the next call.
        """
        self.x[:] = x
        np.dot(self.W1, self.x, out=self.a1)
        self.a1 += self.b1
        np.tanh(self.a1, out=self.a1)
        np.multiply(self.a1, self.a1, out=self.d1)
        np.subtract(1.0, self.d1, out=self.d1)
        np.dot(self.W2, self.a1, out=self.out)
        self.out += self.b2
        return self.out

    def backward(self, s2: np.ndarray | float) -> np.ndarray:
        """Gradient of the loss w.r.t. every parameter, for the last forward pass.

        Notes
        -----
        ``s2 = dF/d(out)`` is the output sensitivity (linear output layer);
        the hidden sensitivity is eq 10, ``s1 = (1 - a1∘a1) ∘ (W2^T s2)``, and
        the gradients are ``dF/dW^m = s^m (a^(m-1))^T``, ``dF/db^m = s^m``.
        Returns the flat gradient (a work buffer).
        """
        s2 = np.atleast_1d(s2)
        np.dot(self.W2.T, s2, out=self._s1)
        self._s1 *= self.d1
        np.outer(self._s1, self.x, out=self.gW1)
        self.gb1[:] = self._s1
        np.outer(s2, self.a1, out=self.gW2)
        self.gb2[:] = s2
        return self.grad

    def momentum_step(self, learning_rate: float, momentum: float,
                      grad: np.ndarray | None = None) -> None:
        """Apply one momentum back-propagation step, eq 8.

        Notes
        -----
        ``ΔW(k) = γ ΔW(k-1) - (1-γ) α dF/dW``, then ``W(k+1) = W(k) + ΔW(k)``,
        for every weight and bias at once (``α`` = learning_rate, ``γ`` = momentum).
        """
        g = self.grad if grad is None else grad
        self.velocity *= momentum
        self.velocity -= ((1.0 - momentum) * learning_rate) * g
        self.params += self.velocity

    def input_jacobian(self) -> np.ndarray:
        """``d out / d x`` at the last forward pass, shape ``(n_out, n_in)`` (section 2.6).

        ``W2 diag(1 - a1∘a1) W1``: the chain rule through the tanh layer.
        """
        return (self.W2 * self.d1) @ self.W1

    def flat_weights(self) -> np.ndarray:
        """W1, b1, W2, b2 flattened row-major and concatenated (a view)."""
        return self.params

    def load_flat_weights(self, flat: np.ndarray) -> None:
        """Overwrite every parameter from a flat vector laid out as ``flat_weights``."""
        if flat.shape != (self.size,):
            raise ValueError(f"flat weights have shape {flat.shape}, expected ({self.size},)")
        self.params[:] = flat
