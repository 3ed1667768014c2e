"""Plants of every shape the tests run: y(k+1) = 0.9 y(k) + 0.1 G u(k-d), G n x r fixed.

``FirstOrder`` is the 1 x 1 one in the float form (floats in and out, no sizes
declared); the others declare their sizes (the vector form). Each honours
``input_delay`` d.
"""

from __future__ import annotations

import numpy as np

GAINS = {
    (1, 1): [[1.0]],
    (1, 2): [[1.0, 0.5]],
    (2, 1): [[1.0], [0.6]],
    (2, 2): [[1.0, 0.2], [-0.1, 0.8]],
    (3, 3): [[1.0, 0.2, 0.0], [0.1, 0.9, -0.2], [0.0, 0.1, 1.1]],
}


class FirstOrder:
    """y(k+1) = 0.9 y(k) + 0.1 u(k-d), in the float form."""

    def __init__(self, params, rng=None):
        self.d = int(params["input_delay"])
        self.reset()

    def reset(self):
        self.y, self.line = 0.0, [0.0] * self.d
        return self.y

    def step(self, u):
        self.line.insert(0, u)
        self.y = 0.9 * self.y + 0.1 * self.line.pop()
        return self.y


class Linear:
    """The vector form: y(k+1) = 0.9 y(k) + 0.1 G u(k-d)."""

    n_outputs = n_inputs = 1

    def __init__(self, params, rng=None):
        self.G = np.array(GAINS[(self.n_outputs, self.n_inputs)])
        self.d = int(params["input_delay"])
        self.reset()

    def reset(self):
        self.y = np.zeros(self.n_outputs)
        self.line = [np.zeros(self.n_inputs)] * self.d
        return self.y.copy()

    def step(self, u):
        self.line.insert(0, np.asarray(u, dtype=float))
        self.y = 0.9 * self.y + 0.1 * self.G @ self.line.pop()
        return self.y.copy()


class Linear1x1(Linear):
    n_outputs, n_inputs = 1, 1


class Linear1x2(Linear):
    n_outputs, n_inputs = 1, 2


class Linear2x1(Linear):
    n_outputs, n_inputs = 2, 1


class Linear2x2(Linear):
    n_outputs, n_inputs = 2, 2


class Linear3x3(Linear):
    n_outputs, n_inputs = 3, 3
