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
    -R_o n_o(xi_oi) (Section 5, CONVENTIONS 1)."""
    with g.stage("internal force f_N = grasp_force (I - G^+ G) f_normal (Section 5)"):
        f_normal = sympy.Matrix.vstack(*inward_normals)
        proj = null_projection(g, G, Gp, f_normal, "fNu")
        return g.let_matrix("fN", proj * grasp_force)
