"""Staged closed-form linear algebra for the small matrices of the method.

No symbolic inverse of a matrix of full expressions is ever formed: the entries are Graph
placeholders, the inverse is the adjugate times one reciprocal of the determinant, and the
determinant is guarded (``Graph.guard``) so that emitted code returns a status instead of
dividing by (nearly) zero.

Guard scales are homogeneous of the determinant's degree, so the test is scale-free:
- 2x2 A: |det A| > tol * |A|_F^2 / 2  (the ratio is 2 / (cond + 1/cond) for the 2-norm cond);
- 3x3 SPD S: det S > tol * S00 S11 S22  (Hadamard: the ratio is in (0, 1]).
"""

from __future__ import annotations

import sympy

from ..errors import SingularError
from .graph import Graph


def inverse_2x2(g: Graph, A: sympy.Matrix, name: str, code: str, what: str) -> sympy.Matrix:
    """A^-1 = adj(A) / det(A) for a 2x2 block, one reciprocal of the determinant."""
    with g.stage(f"closed-form inverse: {what}, one reciprocal"):
        return _inverse_2x2(g, A, name, code, what)


def _inverse_2x2(g: Graph, A: sympy.Matrix, name: str, code: str, what: str) -> sympy.Matrix:
    a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    det = g.let(f"det_{name}", a * d - b * c, own=True)
    if det == 0:
        raise SingularError(f"{what} is identically zero: the joints cannot move the contact point in "
                            "two independent directions (e.g. two revolute joints on one axis)")
    g.guard(det, (a * a + b * b + c * c + d * d) / 2, code, what)
    idet = g.let(f"idet_{name}", 1 / det)
    return g.let_matrix(f"inv_{name}", sympy.Matrix([[d * idet, -b * idet], [-c * idet, a * idet]]))


def inverse_sym3(g: Graph, S: sympy.Matrix, name: str, code: str, what: str) -> sympy.Matrix:
    """S^-1 for a symmetric positive definite 3x3 S: cofactors, one reciprocal of det S."""
    with g.stage(f"closed-form inverse by cofactors: {what}, one reciprocal"):
        return _inverse_sym3(g, S, name, code, what)


def _inverse_sym3(g: Graph, S: sympy.Matrix, name: str, code: str, what: str) -> sympy.Matrix:
    s = lambda i, j: S[min(i, j), max(i, j)]  # noqa: E731  (use the upper triangle only)
    c00 = g.let(f"cof_{name}_0_0", s(1, 1) * s(2, 2) - s(1, 2) * s(1, 2))
    c01 = g.let(f"cof_{name}_0_1", s(0, 2) * s(1, 2) - s(0, 1) * s(2, 2))
    c02 = g.let(f"cof_{name}_0_2", s(0, 1) * s(1, 2) - s(0, 2) * s(1, 1))
    c11 = g.let(f"cof_{name}_1_1", s(0, 0) * s(2, 2) - s(0, 2) * s(0, 2))
    c12 = g.let(f"cof_{name}_1_2", s(0, 1) * s(0, 2) - s(0, 0) * s(1, 2))
    c22 = g.let(f"cof_{name}_2_2", s(0, 0) * s(1, 1) - s(0, 1) * s(0, 1))
    det = g.let(f"det_{name}", s(0, 0) * c00 + s(0, 1) * c01 + s(0, 2) * c02, own=True)
    if det == 0:
        raise SingularError(f"{what} is identically zero")
    g.guard(det, s(0, 0) * s(1, 1) * s(2, 2), code, what)
    idet = g.let(f"idet_{name}", 1 / det)
    cof = sympy.Matrix([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
    inv = sympy.Matrix(3, 3, lambda i, j: g.let(f"inv_{name}_{min(i, j)}_{max(i, j)}", cof[i, j] * idet))
    return inv


def symmetric(g: Graph, M: sympy.Matrix, name: str) -> sympy.Matrix:
    """Name the upper triangle of a symmetric matrix once and mirror it."""
    n = M.rows
    up = {(i, j): g.let(f"{name}_{i}_{j}", M[i, j]) for i in range(n) for j in range(i, n)}
    return sympy.Matrix(n, n, lambda i, j: up[(min(i, j), max(i, j))])


def block_diag(blocks: list[sympy.Matrix]) -> sympy.Matrix:
    return sympy.diag(*blocks) if blocks else sympy.zeros(0, 0)
