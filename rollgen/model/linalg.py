"""Staged closed-form linear algebra for the small matrices of the method.

No symbolic inverse of a matrix of full expressions is ever formed: the entries are Graph
placeholders, the inverse is the adjugate times one reciprocal of the determinant, and the
determinant is guarded (``Graph.guard``) so that emitted code returns a status instead of
dividing by (nearly) zero.

Guard scales are homogeneous of the determinant's degree, so the test is scale-free:
- 2x2 A: |det A| > tol * |A|_F^2 / 2  (the ratio is 2 / (cond + 1/cond) for the 2-norm cond);
- 3x3 SPD S: det S > tol * S00 S11 S22  (Hadamard: the ratio is in (0, 1]);
- general 3x3 A (spatial J-bar blocks): |det A| > tol * |A|_F |adj A|_F / 2 (a Frobenius
  condition-number test; notes above ``inverse_3x3``);
- 6x6 SPD S (spatial G G^T and M_o + G Mc G^T): det S > tol * S00 ... S55, computed through a
  3+3 Schur complement (``spd6_factor``).
"""

from __future__ import annotations

from dataclasses import dataclass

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
    return _inverse_sym3_det(g, S, name, code, what)[0]


def _inverse_sym3_det(g: Graph, S: sympy.Matrix, name: str, code: str, what: str):
    """``inverse_sym3``'s definitions (in its order) and its determinant: (S^-1, det S)."""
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
    return inv, det


def symmetric(g: Graph, M: sympy.Matrix, name: str) -> sympy.Matrix:
    """Name the upper triangle of a symmetric matrix once and mirror it."""
    n = M.rows
    up = {(i, j): g.let(f"{name}_{i}_{j}", M[i, j]) for i in range(n) for j in range(i, n)}
    return sympy.Matrix(n, n, lambda i, j: up[(min(i, j), max(i, j))])


def block_diag(blocks: list[sympy.Matrix]) -> sympy.Matrix:
    return sympy.diag(*blocks) if blocks else sympy.zeros(0, 0)


# -- spatial hands (issue 11): a general 3x3 inverse and a staged 6x6 SPD solve -------------------
#
# Guards of the spatial matrices, scale-free like the planar ones:
# - general 3x3 A (a spatial J-bar block): |det A| > tol * |A|_F |adj A|_F / 2, i.e. the Frobenius
#   condition number |A|_F |A^-1|_F = |A|_F |adj A|_F / |det A| stays below 2 / tol.  For 2x2
#   matrices |adj A|_F = |A|_F and this is exactly the planar test above; in 3x3
#   cond_2 + 1 + 1/cond_2 <= cond_F <= sqrt(2 cond_2^2 + 5 + 2/cond_2^2), so with the planar
#   J-bar tolerance 2 / (L + 1/L) a block passes only if cond_2 < L - 1 and always passes if
#   cond_2 < (L + 1/L) / sqrt(2) (L = 1e5: every block with cond_2 >= 99999 is refused, every
#   block with cond_2 <= 70710 accepted).  Two square roots, no eigenvalues; a companion test
#   |adj A|_F > tol |A|_F^2 / (2 sqrt 3), implied by it in exact arithmetic, catches the rank <= 1
#   matrices whose cofactors are rounding noise.
# - 6x6 SPD S = [[A, B], [B^T, C]] (G G^T, M_o + G Mc G^T): det S = det A det(C - B^T A^-1 B) >
#   tol * S00 ... S55 (Hadamard: the ratio is in (0, 1] and invariant under S -> D S D, so the force
#   and the moment rows may have any units), as the planar 3x3 test; the guards of the two 3x3
#   inverses on the way (A and the Schur complement) are implied by it (Fischer's inequality) and
#   sit before their reciprocals.


def inverse_3x3(g: Graph, A: sympy.Matrix, name: str, code: str, what: str) -> sympy.Matrix:
    """A^-1 = adj(A) / det(A) for a general 3x3 A (a spatial J-bar block, CHS 3.8 with 3 joints),
    one reciprocal of det A, guarded by the Frobenius condition number (module notes):

        cof_ij = the (i, j) cofactor,  det A = sum_j A_0j cof_0j,
        |adj A|_F > tol * |A|_F^2 / (2 sqrt 3),  |det A| > tol * |A|_F |adj A|_F / 2,
        A^-1 = cof^T / det A.

    The first guard follows from the second in exact arithmetic (|adj A|_F >= s1 s2 >= s1 s3 and
    the second gives s3 > tol |A|_F / 2, s the singular values); in floating point it refuses the
    rank <= 1 matrices (a stretched finger whose joints all move the contact along one line),
    whose cofactors are rounding noise and whose noisy ratio |det| / (|A|_F |adj A|_F) can be
    O(1).  Once it passes, the cofactors are accurate to eps / tol and so is the second test.

    Inputs: the Graph, A (3x3 of placeholders or numbers), a name for the intermediates
    (``cof_<name>_i_j``, ``det_<name>``, ``idet_<name>``, ``inv_<name>_i_j``), the guard's status
    code and description.  Output: A^-1 (3x3).  Raises ``SingularError`` when det A is
    identically zero.
    Example: A = [[2, 0, 0], [0, 1, 1], [0, 0, 1]] gives [[1/2, 0, 0], [0, 1, -1], [0, 0, 1]]
    (det 2, |A|_F^2 = 7, |adj A|_F^2 = 13: the second guard's ratio 2 |det| / sqrt(91) = 0.42,
    i.e. cond_F = 4.77)."""
    with g.stage(f"closed-form inverse by cofactors: {what}, one reciprocal"):
        a = lambda i, j: A[i, j]  # noqa: E731
        cof = {}
        for i in range(3):
            for j in range(3):
                i1, i2 = [k for k in range(3) if k != i]
                j1, j2 = [k for k in range(3) if k != j]
                sign = 1 if (i + j) % 2 == 0 else -1
                cof[i, j] = g.let(f"cof_{name}_{i}_{j}", sign * (a(i1, j1) * a(i2, j2) - a(i1, j2) * a(i2, j1)))
        det = g.let(f"det_{name}", sum((a(0, j) * cof[0, j] for j in range(3)), sympy.Integer(0)), own=True)
        if det == 0 or sympy.expand(sympy.Matrix(A).det(method="berkowitz")) == 0:  # entries: placeholders
            raise SingularError(f"{what} is identically zero: the joints cannot move the contact point in "
                                "three independent directions")
        if isinstance(det, sympy.Symbol) and det in g.defs:
            f2 = g.let(f"fro2_{name}", sum((e * e for e in A), sympy.Integer(0)))
            fro = g.let(f"fro_{name}", sympy.sqrt(f2))
            adj = g.let(f"adjfro_{name}", sympy.sqrt(sum((e * e for e in cof.values()), sympy.Integer(0))), own=True)
            # rank <= 1 leaves adj A (and det A) pure rounding noise, where the ratio below means
            # nothing: |adj A|_F > tol |A|_F^2 / (2 sqrt 3) first (implied by it in exact arithmetic)
            g.guard(adj, f2 / (2 * sympy.sqrt(3)), code, f"{what} (adjugate)")
            g.guard(det, fro * adj / 2, code, what)
            g.companions[adj] = [s for s in (f2,) if isinstance(s, sympy.Symbol) and s in g.defs]
            g.companions[det] = [adj] + [s for s in (fro,) if isinstance(s, sympy.Symbol) and s in g.defs]
        idet = g.let(f"idet_{name}", 1 / det)
        return sympy.Matrix(3, 3, lambda i, j: g.let(f"inv_{name}_{i}_{j}", cof[j, i] * idet))



@dataclass(frozen=True)
class SPD6:
    """A 6x6 symmetric positive definite S = [[A, B], [B^T, C]] (3x3 blocks) factored by its Schur
    complement: S^-1 [r1; r2] = [z1 - X y2; y2] with z1 = A^-1 r1, X = A^-1 B, Sc = C - B^T X,
    y2 = Sc^-1 (r2 - B^T z1).  All entries are Graph placeholders (or numbers)."""

    name: str
    A_inv: sympy.Matrix  # 3x3, symmetric
    B: sympy.Matrix  # 3x3, the upper right block of S
    X: sympy.Matrix  # A^-1 B
    Sc_inv: sympy.Matrix  # (C - B^T A^-1 B)^-1, symmetric
    det: sympy.Expr  # det S = det A det Sc (guarded)


def spd6_factor(g: Graph, S: sympy.Matrix, name: str, code: str, what: str) -> SPD6:
    """Factor a 6x6 SPD matrix of placeholders by the Schur complement of its upper left 3x3
    block (block LDL^T with 3x3 pivots), reusing the planar cofactor inverse ``inverse_sym3``
    twice; structure is exploited for free: a constant A (G G^T's is nc I_3) makes A^-1 and X
    constants times placeholders, zeros stay zeros.

        A^-1 (guard det A > tol A00 A11 A22), X = A^-1 B, Sc = C - B^T X (symmetric),
        Sc^-1 (guard det Sc > tol Sc00 Sc11 Sc22), det S = det A det Sc,
        guard |det S| > tol * S00 S11 ... S55 (the binding test; the two before it follow from
        it by Fischer's inequality and protect their reciprocals).

    Inputs: the Graph, S (6x6; only the upper triangle is read), a name (``<name>_A``,
    ``<name>_Sc``, ``X_<name>``, ``det_<name>``), the status code and description of the
    guards.  Output: ``SPD6`` (use ``spd6_solve`` / ``spd6_inverse``).
    Example: S = diag(2, 2, 2, 3, 3, 3) gives A^-1 = I/2, X = 0, Sc^-1 = I/3, det S = 216."""
    with g.stage(f"6x6 SPD {what}: Schur complement of the 3x3 force block"):
        s = lambda i, j: S[min(i, j), max(i, j)]  # noqa: E731
        A = sympy.Matrix(3, 3, lambda i, j: s(i, j))
        B = sympy.Matrix(3, 3, lambda i, j: s(i, 3 + j))
        C = sympy.Matrix(3, 3, lambda i, j: s(3 + i, 3 + j))
        A_inv, det_A = _inverse_sym3_det(g, A, f"{name}_A", code, f"{what}: upper left 3x3 block")
        X = g.let_matrix(f"X_{name}", A_inv * B)
        Sc = symmetric(g, C - B.T * X, f"{name}_Sc")
        Sc_inv, det_Sc = _inverse_sym3_det(g, Sc, f"{name}_Sc", code, f"{what}: Schur complement")
        det = g.let(f"det_{name}", det_A * det_Sc, own=True)
        diag = sympy.Mul(*[s(i, i) for i in range(6)])
        g.guard(det, diag, code, what)
        if isinstance(det_Sc, sympy.Symbol) and det_Sc in g.defs:  # checked whenever S^-1 is used
            g.companions.setdefault(det_Sc, []).append(det)
        return SPD6(name, A_inv, B, X, Sc_inv, det)


def spd6_solve(g: Graph, F: SPD6, r: sympy.Matrix, name: str) -> sympy.Matrix:
    """y = S^-1 r for the factored 6x6 S (``spd6_factor``), staged without forming S^-1:

        z1 = A^-1 r1,   y2 = Sc^-1 (r2 - B^T z1),   y1 = z1 - X y2.

    Inputs: the Graph, the factor, r (6x1), a name (``<name>_z``, ``<name>``).  Output: y (6x1).
    Example: S = diag(2, 2, 2, 3, 3, 3), r = (2, 0, 0, 3, 0, 6) gives y = (1, 0, 0, 1, 0, 2)."""
    with g.stage(f"solve with the 6x6 {F.name} (block back-substitution)"):
        r = sympy.Matrix(r)
        z1 = g.let_matrix(f"{name}_z", F.A_inv * r[0:3, 0])
        y2 = g.let_matrix(f"{name}_y2", F.Sc_inv * (r[3:6, 0] - F.B.T * z1))
        y1 = g.let_matrix(f"{name}_y1", z1 - F.X * y2)
        return sympy.Matrix.vstack(y1, y2)


def spd6_inverse(g: Graph, F: SPD6, name: str) -> sympy.Matrix:
    """S^-1 (6x6, symmetric) from the factor: [[A^-1 + W X^T, -W], [-W^T, Sc^-1]] with
    W = X Sc^-1; for outputs that need the whole inverse (``spd6_solve`` is cheaper for a few
    right-hand sides).  Example: S = diag(2, 2, 2, 3, 3, 3) gives diag(1/2, 1/2, 1/2, 1/3, 1/3, 1/3)."""
    with g.stage(f"inverse of the 6x6 {F.name} from its Schur factor"):
        W = g.let_matrix(f"W_{name}", F.X * F.Sc_inv)
        top = F.A_inv + W * F.X.T
        full = sympy.Matrix(sympy.BlockMatrix([[top, -W], [-W.T, F.Sc_inv]]).as_explicit())
        return symmetric(g, full, f"inv_{name}")


# -- eigenvalues of a symmetric matrix by a fixed number of Jacobi sweeps --------------------------
JACOBI_SWEEPS = 6  # 6 x 6: converged to ~1e-12 relative (5 suffice for eigenvalue ratios up to 1e4)


def symmetric_eigenvalues_jacobi(g: Graph, S: sympy.Matrix, name: str, sweeps: int = JACOBI_SWEEPS) -> list:
    """The eigenvalues of a symmetric n x n S by ``sweeps`` cyclic Jacobi sweeps, unrolled
    (straight-line code, no data-dependent loop): each rotation in the (p, q) plane zeroes S_pq
    with the stable tangent (Numerical Recipes' sign convention)

        d = S_qq - S_pp,  t = 2 S_pq sgn(d) / (|d| + sqrt(d^2 + 4 S_pq^2)),  c = 1/sqrt(1 + t^2), s = t c,
        S_pp -= t S_pq,  S_qq += t S_pq,  S_kp, S_kq <- c S_kp - s S_kq, s S_kp + c S_kq  (k != p, q),

    sgn(0) = +1 and a floor of 1e-30 in the denominator (representable in float), so an already
    diagonal pair gives t = 0.
    Jacobi converges quadratically; for 6 x 6 six sweeps reach round-off (tests/test_spatial_quality.py
    against numpy's eigvalsh).  Output: the n diagonal entries after the last sweep (unordered).
    Example: [[2, 1], [1, 2]] gives 1 and 3 after one rotation."""
    n = S.rows
    A = {(i, j): S[min(i, j), max(i, j)] for i in range(n) for j in range(n)}
    k = 0
    with g.stage(f"eigenvalues of the symmetric {n}x{n} {name}: {sweeps} Jacobi sweeps, unrolled"):
        for _ in range(sweeps):
            for p in range(n):
                for q in range(p + 1, n):
                    k += 1
                    app, aqq, apq = A[p, p], A[q, q], A[p, q]
                    d = g.let(f"{name}_d{k}", aqq - app)
                    sg = sympy.Piecewise((sympy.Integer(1), d >= 0), (sympy.Integer(-1), True))
                    t = g.let(f"{name}_t{k}", 2 * apq * sg / (sympy.Abs(d) + sympy.sqrt(d * d + 4 * apq * apq)
                                                              + sympy.Float(1e-30)))
                    c = g.let(f"{name}_c{k}", 1 / sympy.sqrt(1 + t * t))
                    s = g.let(f"{name}_s{k}", t * c)
                    new = {(p, p): g.let(f"{name}_{k}_{p}{p}", app - t * apq),
                           (q, q): g.let(f"{name}_{k}_{q}{q}", aqq + t * apq), (p, q): sympy.Integer(0)}
                    for r in range(n):
                        if r in (p, q):
                            continue
                        arp, arq = A[r, p], A[r, q]
                        new[r, p] = g.let(f"{name}_{k}_{r}{p}", c * arp - s * arq)
                        new[r, q] = g.let(f"{name}_{k}_{r}{q}", s * arp + c * arq)
                    for (i, j), v in new.items():
                        A[i, j] = A[j, i] = v
    return [A[i, i] for i in range(n)]


def cholesky_solve(g: Graph, H: sympy.Matrix, b: sympy.Matrix, name: str) -> sympy.Matrix:
    """x with H x = b for a symmetric positive definite n x n H, by an unrolled Cholesky
    factorization H = L L^T (one reciprocal square root per pivot, no guard: the caller's H must
    be positive definite by construction, e.g. a damped Gauss-Newton matrix J^T J + lambda D^2).
    Entries that are exactly zero stay zero and cost nothing, so an arrow-shaped H ordered with
    its dense block last factors without fill-in.
    Example: H = [[4, 2], [2, 3]], b = (2, 1): L = [[2, 0], [1, sqrt 2]], x = (1/2, 0)."""
    n = H.rows
    L = [[sympy.Integer(0)] * n for _ in range(n)]
    inv = []
    for j in range(n):
        piv = g.let(f"{name}_piv{j}", H[j, j] - sympy.Add(*[L[j][p] ** 2 for p in range(j)]))
        inv.append(g.let(f"{name}_inv{j}", 1 / sympy.sqrt(piv)))
        for i in range(j + 1, n):
            L[i][j] = g.let(f"{name}_{i}_{j}", (H[i, j] - sympy.Add(*[L[i][p] * L[j][p] for p in range(j)])) * inv[j])
    w = []
    for i in range(n):
        w.append(g.let(f"{name}_w{i}", (b[i] - sympy.Add(*[L[i][p] * w[p] for p in range(i)])) * inv[i]))
    x = [sympy.Integer(0)] * n
    for i in reversed(range(n)):
        x[i] = g.let(f"{name}_x{i}", (w[i] - sympy.Add(*[L[p][i] * x[p] for p in range(i + 1, n)])) * inv[i])
    return sympy.Matrix(x)
