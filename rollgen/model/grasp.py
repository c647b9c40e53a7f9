"""The grasp map G (CHS 3.1), its pseudo-inverse (CHS 4.3) and the internal force (Section 5)."""

from __future__ import annotations

import sympy

from .graph import Graph
from .linalg import inverse_sym3, symmetric


def grasp_map(U_o: list[sympy.Matrix]) -> sympy.Matrix:
    """G = [U_o1^T ... U_om^T] (3 x 2m): contact forces -> net wrench on the object at its
    centre, F_o = G f_c (CHS 3.1, 3.2, 4.2).

    Example: a disk of radius r held at (-r, 0) and (r, 0) has G G^T = diag(2, 2, 2 r^2)."""
    return sympy.Matrix.hstack(*[U.T for U in U_o])


def grasp_gram_inverse(g: Graph, G: sympy.Matrix) -> sympy.Matrix:
    """(G G^T)^-1, staged: G G^T as a 3x3 of placeholders, then one guarded 3x3 inverse."""
    with g.stage("G G^T (3x3, symmetric)"):
        GGt = symmetric(g, G * G.T, "GGt")
    return inverse_sym3(g, GGt, "GGt", "SINGULAR_GRASP", "det(G G^T)")


def grasp_pinv(g: Graph, G: sympy.Matrix) -> sympy.Matrix:
    """G^+ = G^T (G G^T)^-1 (2m x 3), the right inverse used in f_c = G^+ M_o Xddot + f_I (CHS 4.3)."""
    inv = grasp_gram_inverse(g, G)
    with g.stage("G^+ = G^T (G G^T)^-1 (CHS 4.3)"):
        return g.let_matrix("Gp", G.T * inv)


def null_projection(g: Graph, G: sympy.Matrix, Gp: sympy.Matrix, f: sympy.Matrix, name: str) -> sympy.Matrix:
    """(I - G^+ G) f, the projection of f onto the internal forces N(G) (Section 5),
    staged as f - G^+ (G f) so that no 2m x 2m matrix is formed."""
    w = g.let_matrix(f"Gf_{name}", G * f)
    return g.let_matrix(f"{name}", f - Gp * w)


def heuristic_internal_force(
    g: Graph, G: sympy.Matrix, Gp: sympy.Matrix, inward_normals: list[sympy.Matrix], grasp_force
) -> sympy.Matrix:
    """f_N = grasp_force (I - G^+ G) f_normal, f_normal the stacked unit inward object normals
    -R_o n_o(xi_oi) (Section 5, docs/interface.md §1.6)."""
    with g.stage("internal force f_N = grasp_force (I - G^+ G) f_normal (Section 5)"):
        f_normal = sympy.Matrix.vstack(*inward_normals)
        proj = null_projection(g, G, Gp, f_normal, "fNu")
        return g.let_matrix("fN", proj * grasp_force)


def symmetric3_eigenvalues(g: Graph, S: sympy.Matrix, name: str) -> tuple[sympy.Expr, sympy.Expr]:
    """Largest and smallest eigenvalue of a symmetric 3x3 S in closed form (the trigonometric
    solution of the characteristic cubic; no iteration):

        q = tr S / 3,  p = sqrt(|S - qI|_F^2 / 6),  r = det((S - qI) / p) / 2,
        phi = acos(clamp(r, -1, 1)) / 3,
        lambda_max = q + 2 p cos(phi),  lambda_min = q + 2 p cos(phi + 2 pi / 3).

    A tiny floor on p keeps the isotropic case (S = qI, p = 0) finite."""
    with g.stage(f"eigenvalues of the symmetric 3x3 {name} in closed form (trigonometric)"):
        s = lambda i, j: S[min(i, j), max(i, j)]  # noqa: E731
        q = g.let(f"{name}_q", (s(0, 0) + s(1, 1) + s(2, 2)) / 3)
        d0, d1, d2 = (g.let(f"{name}_d{i}", s(i, i) - q) for i in range(3))
        p2 = g.let(f"{name}_p2", d0 * d0 + d1 * d1 + d2 * d2 + 2 * (s(0, 1) ** 2 + s(0, 2) ** 2 + s(1, 2) ** 2))
        p = g.let(f"{name}_p", sympy.sqrt(p2 / 6) + sympy.Float(1e-30))
        ip = g.let(f"{name}_ip", 1 / p)
        b00, b11, b22 = d0 * ip, d1 * ip, d2 * ip
        b01, b02, b12 = s(0, 1) * ip, s(0, 2) * ip, s(1, 2) * ip
        detB = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
        r = g.let(f"{name}_r", sympy.Max(-1, sympy.Min(1, detB / 2)))
        phi = g.let(f"{name}_phi", sympy.acos(r) / 3)
        lmax = g.let(f"{name}_lmax", q + 2 * p * sympy.cos(phi))
        lmin = g.let(f"{name}_lmin", q + 2 * p * sympy.cos(phi + 2 * sympy.pi / 3))
        return lmax, lmin


def grasp_quality(g: Graph, G: sympy.Matrix, Jbar_blocks: list[sympy.Matrix], Jbar_inv: sympy.Matrix) -> sympy.Matrix:
    """[sigma_min, sigma_max] of G Jbar^-T -- the manipulability and force closure indices of
    Section 3 (CHS 3.12, 3.13) -- and the 2-norm condition number of Jbar, in closed form:
    the singular values from the eigenvalues of the 3x3 (G Jbar^-T)(G Jbar^-T)^T, and each 2x2
    block's singular values from sigma^2 = (|B|_F^2 +- sqrt(|B|_F^4 - 4 det B^2)) / 2."""
    with g.stage("G Jbar^-T and its Gram matrix (Section 3)"):
        A = g.let_matrix("GJiT", G * Jbar_inv.T)
        S = symmetric(g, A * A.T, "GJS")
    lmax, lmin = symmetric3_eigenvalues(g, S, "GJS")
    with g.stage("singular values and cond(Jbar) block by block"):
        smax_all, smin_all = [], []
        for i, B in enumerate(Jbar_blocks):
            F = g.let(f"JbF_{i}", B[0, 0] ** 2 + B[0, 1] ** 2 + B[1, 0] ** 2 + B[1, 1] ** 2)
            det = B[0, 0] * B[1, 1] - B[0, 1] * B[1, 0]
            smax = g.let(f"Jbsmax_{i}", sympy.sqrt((F + sympy.sqrt(sympy.Max(0, F * F - 4 * det * det))) / 2))
            smax_all.append(smax)
            smin_all.append(g.let(f"Jbsmin_{i}", sympy.Abs(det) / smax))
        cond = g.let("cond_Jbar", sympy.Max(*smax_all) / sympy.Min(*smin_all))
        out = sympy.Matrix([g.let("sigma_min_GJiT", sympy.sqrt(sympy.Max(0, lmin))),
                            g.let("sigma_max_GJiT", sympy.sqrt(sympy.Max(0, lmax))), cond])
    return out
