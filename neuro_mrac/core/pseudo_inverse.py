"""``J^+ w`` with J's singular values floored: the Gauss-Newton step's solve (eq 11's J).

The controller's Gauss-Newton target is ``u(k-1) + alpha_c J^+ eps(k)`` with J the n x r
Jacobian and its singular values floored at ``jacobian_min`` (a singular value 0 with
a floor of 0 left out: the Moore-Penrose pseudo-inverse). For a 1 x 1 J this is
``w / (sign(J) max(|J|, floor))``, and its numbers are exactly those.

The singular value decomposition is one-sided (Hestenes) Jacobi on J (or J^T when J is
wide): column rotations until the columns are orthogonal, ``B = J R``, so ``J = Q S R^T``
with the columns' norms S and directions Q. The compiled kernel runs it where it was
built; ``jacobi_solve`` here is the same steps in Python (the reference, and what runs
without the kernel), each sum from its first term so a 1 x 1 J divides w exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from neuro_mrac.core import kernel

__all__ = ["floored_solve", "jacobi_solve"]

# Two columns count as orthogonal when |<a, b>| <= this |a| |b|.
ORTHOGONAL = 1e-15
SWEEPS = 60


def floored_solve(J: Sequence[float], w: Sequence[float], n: int, r: int,
                  floor: float) -> list[float] | None:
    """``J^+ w`` (r floats) for J n x r (row-major), its singular values floored at ``floor``.

    None when every singular value is 0 and the floor is 0 (no step).
    """
    if kernel.compiled is not None:
        return kernel.compiled.floored_solve(J, w, n, r, floor)
    return jacobi_solve(J, w, n, r, floor)


def _norm(col: list[float]) -> float:
    top = max(abs(v) for v in col)
    if top == 0.0:
        return 0.0
    s = 0.0
    for v in col:
        q = v / top
        s += q * q
    return top * math.sqrt(s)


def jacobi_solve(J: Sequence[float], w: Sequence[float], n: int, r: int,
                 floor: float) -> list[float] | None:
    """``floored_solve`` in Python: the kernel's steps, value for value."""
    wide = r > n
    p, q = (r, n) if wide else (n, r)
    # B = J (tall) or J^T (wide), column by column
    B = [[float(J[k * r + j] if not wide else J[j * r + k]) for k in range(p)]
         for j in range(q)]
    R = [[1.0 if a == b else 0.0 for b in range(q)] for a in range(q)]   # R[row][col]
    for _ in range(SWEEPS if q > 1 else 0):     # one column is orthogonal as it is
        rotated = False
        for a in range(q):
            for b in range(a + 1, q):
                alpha = beta = gamma = 0.0
                for x, y in zip(B[a], B[b], strict=True):
                    alpha += x * x
                    beta += y * y
                    gamma += x * y
                if gamma == 0.0 or abs(gamma) <= ORTHOGONAL * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for k in range(p):
                    x, y = B[a][k], B[b][k]
                    B[a][k], B[b][k] = c * x - s * y, s * x + c * y
                for k in range(q):
                    x, y = R[k][a], R[k][b]
                    R[k][a], R[k][b] = c * x - s * y, s * x + c * y
        if not rotated:
            break
    sigma = [_norm(col) for col in B]
    have = [s > 0.0 for s in sigma]
    for j in range(q):
        if have[j]:
            B[j] = [v / sigma[j] for v in B[j]]
    # a zero singular value the floor keeps needs its column of Q: the first unit vector
    # not in the span of the columns there are, made orthogonal to them
    for j in range(q):
        for e in range(p):
            if floor <= 0.0 or have[j]:
                break
            col = [1.0 if k == e else 0.0 for k in range(p)]
            for el in range(q):
                if el != j and have[el]:
                    proj = B[el][e]
                    col = [col[k] - proj * B[el][k] for k in range(p)]
            size = _norm(col)
            if size > 0.5:
                B[j] = [v / size for v in col]
                have[j] = True
    # tall: x = R diag(1 / s) Q^T w; wide: x = Q diag(1 / s) R^T w
    t_vec, any_kept = [], False
    for j in range(q):
        s = max(sigma[j], floor)
        if not have[j] or s == 0.0:
            t_vec.append(0.0)
            continue
        any_kept = True
        left = [R[k][j] for k in range(n)] if wide else B[j]
        acc = left[0] * w[0]
        for k in range(1, n):
            acc += left[k] * w[k]
        t_vec.append(acc / s)
    if not any_kept:
        return None
    out = []
    for i in range(r):
        row = [B[j][i] for j in range(q)] if wide else R[i]
        acc = row[0] * t_vec[0]
        for j in range(1, q):
            acc += row[j] * t_vec[j]
        out.append(acc)
    return out
