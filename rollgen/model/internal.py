"""The optimal internal force: the exact small QP the memo leaves to "ongoing research" (Section 5).

Choose f_N in the null space of G with the least norm |f_N| such that every contact force
f_c = f_A + f_N (f_A = G^+ (M_o a - F_g), the particular solution) satisfies

    f_n >= f_min   and   |f_t| <= (mu_i - mu_margin) f_n      (mu_i: contact i's friction coefficient),

a planar friction cone being exactly two linear inequalities.  The null space is spanned by
"squeeze" forces along the lines joining contacts (an internal force pair +d, -d along
p_j - p_i has zero net force and moment), on the edges of a minimally rigid graph (contacts
0-1, then each further contact to 0 and 1): 2 NC - 3 of them, a basis of N(G).  With that basis
N and W = N^T N = L L^T, f_N = N z and y = L^T z turn the problem into

    minimise |y|^2  subject to  C' y >= d,      C' = C L^-T,

which the opaque node ``MinNormQP`` solves exactly (runtime/qp.py, and the same enumeration in
the generated C and CasADi).
"""

from __future__ import annotations

import sympy

from ..errors import SpecError
from .graph import Graph


class MinNormQP(sympy.Function):
    """MinNormQP(i, k, m, C[m*k row-major]..., d[m]...): component i of argmin |y|^2 subject
    to C y >= d; i = -1 gives the status (0 feasible, 1 infeasible).  Never evaluated
    symbolically: each backend implements it."""

    @classmethod
    def eval(cls, *args):
        return None


def squeeze_basis(points: list[sympy.Matrix]) -> sympy.Matrix:
    """N (2 NC x (2 NC - 3)): columns are squeeze pairs along p_j - p_i on the edges
    (0, 1), (0, j), (1, j) for j >= 2 -- a basis of the internal forces N(G)."""
    nc = len(points)
    edges = [(0, 1)] + [(i, j) for j in range(2, nc) for i in (0, 1)]
    cols = []
    for i, j in edges:
        dvec = points[j] - points[i]
        col = sympy.zeros(2 * nc, 1)
        col[2 * i: 2 * i + 2, 0] = dvec
        col[2 * j: 2 * j + 2, 0] = -dvec
        cols.append(col)
    return sympy.Matrix.hstack(*cols)


def cholesky_lower(g: Graph, W: sympy.Matrix, name: str) -> tuple[sympy.Matrix, list]:
    """(L, 1 / diag L) with W = L L^T for a small symmetric positive definite W of placeholders; each pivot
    is guarded (a degenerate basis: coincident or collinear contacts)."""
    k = W.rows
    L = sympy.zeros(k, k)
    invs: list = []
    for j in range(k):
        piv = g.let(f"{name}_piv_{j}", W[j, j] - sum((L[j, p] ** 2 for p in range(j)), sympy.Integer(0)), own=True)
        g.guard(piv, W[j, j], "SINGULAR_GRASP", f"internal-force basis pivot {j} (contacts collinear?)")
        L[j, j] = g.let(f"{name}_{j}_{j}", sympy.sqrt(piv))
        inv = g.let(f"{name}_inv_{j}", 1 / L[j, j])
        invs.append(inv)
        for i in range(j + 1, k):
            L[i, j] = g.let(f"{name}_{i}_{j}", (W[i, j] - sum((L[i, p] * L[j, p] for p in range(j)), sympy.Integer(0))) * inv)
    return L, invs


def cone_rows(n: sympy.Matrix, mu_eff, f_min) -> list[tuple[sympy.Matrix, sympy.Expr]]:
    """The three half-planes a . f >= b of one contact: f_n >= f_min and
    (mu' n -+ t) . f >= 0, with n the unit inward normal and t = J n the tangent."""
    t = sympy.Matrix([-n[1], n[0]])
    return [(n, f_min), (mu_eff * n - t, sympy.Integer(0)), (mu_eff * n + t, sympy.Integer(0))]


def optimal_internal_force(g: Graph, f_A: sympy.Matrix, normals: list[sympy.Matrix], points: list[sympy.Matrix],
                           mu_eff: list, f_min) -> sympy.Matrix:
    """f_N of least norm keeping every contact force in its (tightened) friction cone;
    ``mu_eff[i]`` = mu_i - mu_margin is contact i's (each finger may have its own mu)."""
    nc = len(normals)
    if nc < 2:
        raise SpecError("internal_force", "the optimal internal force needs at least 2 contacts "
                        "(a single contact has no internal forces)")
    with g.stage("optimal internal force: squeeze basis N of N(G), W = N^T N = L L^T"):
        N = g.let_matrix("Nsq", squeeze_basis(points))
        k = N.cols
        W = sympy.Matrix(k, k, lambda i, j: g.let(f"Wsq_{min(i, j)}_{max(i, j)}", (N[:, i].T * N[:, j])[0]))
        L, Linv = cholesky_lower(g, W, "Lsq")
    with g.stage("optimal internal force: cone rows C' y >= d, C' = C L^-T (forward substitution)"):
        Crows, d = [], []
        for i in range(nc):
            Ni = N[2 * i: 2 * i + 2, :]
            fi = f_A[2 * i: 2 * i + 2, 0]
            for a, b in cone_rows(normals[i], mu_eff[i], f_min):
                c = (a.T * Ni)  # 1 x k
                cp = []
                for j in range(k):  # L c'^T = c^T
                    cp.append(g.let(f"qpC_{len(d)}_{j}", (c[0, j] - sum((L[j, p] * cp[p] for p in range(j)), sympy.Integer(0)))
                                    * Linv[j]))
                Crows.append(cp)
                d.append(g.let(f"qpd_{len(d)}", b - (a.T * fi)[0]))
    m = len(d)
    with g.stage("optimal internal force: exact min-norm QP by active-set enumeration"):
        args = [sympy.Integer(k), sympy.Integer(m), *[c for row in Crows for c in row], *d]
        y = [g.let(f"qp_y_{i}", MinNormQP(sympy.Integer(i), *args), own=True) for i in range(k)]
        status = g.let("qp_status", MinNormQP(sympy.Integer(-1), *args), own=True)
        g.flag(status, "INFEASIBLE_INTERNAL_FORCE", "no internal force keeps every contact in its cone")
        for yi in y:  # whoever uses the solution also reports its status
            g.companions[yi] = [status]
    with g.stage("optimal internal force: z = L^-T y (back substitution), f_N = N z"):
        z = [None] * k
        for j in reversed(range(k)):
            z[j] = g.let(f"zsq_{j}", (y[j] - sum((L[p, j] * z[p] for p in range(j + 1, k)), sympy.Integer(0))) * Linv[j])
        return g.let_matrix("fN", N * sympy.Matrix(z))
