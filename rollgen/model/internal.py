"""The optimal internal force: the small second-order cone program the memo leaves to "ongoing
research" (Section 5), for planar and spatial hands alike.

Choose f_N in the null space of G with the least norm |f_N| such that every contact force
f_c = f_A + f_N (f_A = G^+ (M_o a - F_g), the particular solution) satisfies

    f_n >= f_min   and   |f_t| <= (mu_i - mu_margin) f_n      (mu_i: contact i's friction coefficient),

a friction cone being a second-order cone (CHS 3.3; in the plane, the memo's two lines).  The
null space is spanned by "squeeze" forces along the lines joining contacts (an internal force
pair +d, -d along p_j - p_i has zero net force and moment) on the edges of a minimally rigid
graph: ``squeeze_basis``.  With that basis N and W = N^T N = L L^T, f_N = N z and y = L^T z give
|f_N| = |y|, and each contact force is affine in y.  The problem in y goes to ``model/conic.py``
(the opaque node ``ConicSolve``), whose interior-point kernels every backend emits.
"""

from __future__ import annotations

import sympy

from ..errors import SpecError
from . import conic
from .graph import Graph


def squeeze_edges(nc: int, dim: int) -> list[tuple[int, int]]:
    """Edges of a minimally rigid graph on the contacts: in the plane (0, 1), then each further
    contact to 0 and 1 (2 nc - 3 edges); in space (0, 1), (0, 2), (1, 2), then each further contact
    to 0, 1 and 2 (3 nc - 6), and the single pair (0, 1) for two contacts (the squeeze along the
    line through them, ERRATA E3)."""
    if dim == 2 or nc == 2:
        return [(0, 1)] + [(i, j) for j in range(2, nc) for i in (0, 1)]
    return [(0, 1), (0, 2), (1, 2)] + [(i, j) for j in range(3, nc) for i in (0, 1, 2)]


def squeeze_basis(points: list[sympy.Matrix]) -> sympy.Matrix:
    """N (dim NC x #edges): columns are squeeze pairs +d, -d along d = p_j - p_i on
    ``squeeze_edges`` -- a basis of the internal forces N(G) for contacts in general position.
    Example: two planar contacts at (-1, 0), (1, 0): N = (2, 0, -2, 0)^T."""
    nc, dim = len(points), points[0].rows
    cols = []
    for i, j in squeeze_edges(nc, dim):
        dvec = points[j] - points[i]
        col = sympy.zeros(dim * nc, 1)
        col[dim * i: dim * i + dim, 0] = dvec
        col[dim * j: dim * j + dim, 0] = -dvec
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


def tangent_basis(g: Graph, n: sympy.Matrix, name: str) -> list[sympy.Matrix]:
    """Unit tangents orthogonal to the unit normal n: in the plane t = (-n_y, n_x); in space the
    branch-free basis of Duff et al. (2017), s = sign n_z, a = -1 / (s + n_z), b = n_x n_y a:
    t1 = (1 + s n_x^2 a, s b, -s n_x), t2 = (b, s + n_y^2 a, -n_y).  |f_t| does not depend on the
    choice.  Example: n = (0, 0, 1) gives t1 = (1, 0, 0), t2 = (0, 1, 0)."""
    if n.rows == 2:
        return [sympy.Matrix([-n[1], n[0]])]
    s = g.let(f"{name}_sgn", sympy.Piecewise((1, n[2] >= 0), (-1, True)))
    a = g.let(f"{name}_a", -1 / (s + n[2]))
    b = g.let(f"{name}_b", n[0] * n[1] * a)
    return [sympy.Matrix([1 + s * n[0] ** 2 * a, s * b, -s * n[0]]), sympy.Matrix([b, s + n[1] ** 2 * a, -n[1]])]


def optimal_internal_force(g: Graph, f_A: sympy.Matrix, normals: list[sympy.Matrix], points: list[sympy.Matrix],
                           mu_eff: list, f_min) -> sympy.Matrix:
    """f_N of least norm keeping every contact force in its (tightened) friction cone;
    ``mu_eff[i]`` = mu_i - mu_margin is contact i's (each finger may have its own mu).
    Inputs: f_A (dim NC), the unit inward normals and contact points (base frame).  Output f_N,
    staged ``fN``; the solve's status flags INFEASIBLE_INTERNAL_FORCE (the least-violating force
    is used) and INACCURATE_INTERNAL_FORCE."""
    nc, dim = len(normals), normals[0].rows
    if nc < 2:
        raise SpecError("internal_force", "the optimal internal force needs at least 2 contacts "
                        "(a single contact has no internal forces)")
    with g.stage("optimal internal force: squeeze basis N of N(G), W = N^T N = L L^T"):
        N = g.let_matrix("Nsq", squeeze_basis(points))
        k = N.cols
        W = sympy.Matrix(k, k, lambda i, j: g.let(f"Wsq_{min(i, j)}_{max(i, j)}", (N[:, i].T * N[:, j])[0]))
        L, Linv = cholesky_lower(g, W, "Lsq")
    with g.stage("optimal internal force: B = N L^-T (forward substitution), |f_N| = |y|"):
        B = sympy.zeros(N.rows, k)
        for r in range(N.rows):
            for j in range(k):
                B[r, j] = g.let(f"Bsq_{r}_{j}", (N[r, j] - sum((L[j, p] * B[r, p] for p in range(j)), sympy.Integer(0)))
                                * Linv[j])
    with g.stage("optimal internal force: cone data in units of F_s = rms |f_A,i| + f_min"):
        F_s = g.let("Fs", sympy.sqrt(sum((e ** 2 for e in f_A), sympy.Integer(0)) / nc + f_min ** 2)
                    + conic.TOLERANCES["double"]["TINY"])
        inv_F = g.let("Fs_inv", 1 / F_s)
        data = []
        for i, _ in g.each_finger(range(nc)):
            mu_i = g.let(f"mu_eff_{i}", mu_eff[i], own=True)
            g.guard(mu_i, sympy.Integer(1), "EMPTY_FRICTION_CONE", "mu - mu_margin <= 0 (an empty "
                    "tightened cone)", positive=True)
            n = normals[i]
            T = tangent_basis(g, n, f"tb{i}")
            a = f_A[dim * i: dim * i + dim, 0]
            Bi = B[dim * i: dim * i + dim, :]
            data.append(g.let(f"cone_alpha_{i}", (n.T * a)[0] * inv_F))
            data += [g.let(f"cone_at_{i}_{r}", (t.T * a)[0] * inv_F) for r, t in enumerate(T)]
            data += [g.let(f"cone_beta_{i}_{j}", (n.T * Bi[:, j])[0]) for j in range(k)]
            data += [g.let(f"cone_Bt_{i}_{r}_{j}", (t.T * Bi[:, j])[0]) for r, t in enumerate(T) for j in range(k)]
            data.append(mu_i)
        data.append(g.let("cone_fmin", f_min * inv_F))
    shape = conic.Shape(nc, dim - 1, k)
    with g.stage("optimal internal force: the cone program by the interior-point kernels (model/conic.py)"):
        args = [sympy.Integer(shape.nc), sympy.Integer(shape.dt), sympy.Integer(shape.k), *data]
        y = [g.let(f"socp_y_{i}", conic.ConicSolve(sympy.Integer(i), *args), own=True) for i in range(k)]
        # flagged in this order, so that INFEASIBLE (the graver) is the status when both hold
        inaccurate = g.let("socp_inaccurate", conic.ConicSolve(sympy.Integer(-2), *args), own=True)
        infeasible = g.let("socp_infeasible", conic.ConicSolve(sympy.Integer(-1), *args), own=True)
        g.flag(inaccurate, "INACCURATE_INTERNAL_FORCE", "the cone program stopped before its tolerance")
        g.flag(infeasible, "INFEASIBLE_INTERNAL_FORCE", "no internal force keeps every contact in its cone")
        for yi in y:  # whoever uses the solution also reports its status
            g.companions[yi] = [infeasible, inaccurate]
    with g.stage("optimal internal force: z = L^-T (F_s y) (back substitution), f_N = N z"):
        z = [None] * k
        for j in reversed(range(k)):
            z[j] = g.let(f"zsq_{j}", (F_s * y[j] - sum((L[p, j] * z[p] for p in range(j + 1, k)), sympy.Integer(0)))
                         * Linv[j])
        return g.let_matrix("fN", N * sympy.Matrix(z))
