"""The computed-torque control law (CHS 4.12 as corrected by ERRATA E1) and the plant's forward
dynamics (CHS 4.1, 4.2, 4.5, 4.9), both staged over Graph placeholders."""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from .graph import Graph
from .linalg import inverse_sym3, symmetric


@dataclass(frozen=True)
class HandTerms:
    """The quantities both the controller and the plant use (all Graph symbols)."""

    G: sympy.Matrix  # 3 x 2NC (CHS 3.1)
    Gp: sympy.Matrix  # G^+ = G^T (G G^T)^-1 (CHS 4.3)
    Jbar: sympy.Matrix  # 2NC x NQ block diagonal (CHS 3.10)
    Jbar_inv: sympy.Matrix  # NQ x 2NC block diagonal, closed-form 2x2 blocks
    M: sympy.Matrix  # NQ x NQ block diagonal (CHS 4.5)
    N: sympy.Matrix  # NQ (CHS 4.5)
    M_o: sympy.Matrix  # 3 x 3 (CHS 4.1)
    F_g: sympy.Matrix  # gravity wrench on the object
    b: sympy.Matrix  # Gdot^T Xdot - Jbardot qdot (2NC), the velocity-product term of (4.9)
    Xdot: sympy.Matrix
    qdot: sympy.Matrix


def error_acceleration(g: Graph, X, Xdot, ref, kp, kv) -> sympy.Matrix:
    """a = Xd_ddot + K_v Edot + K_p E with E = X_d - X (CHS 4.12): the object acceleration the
    control law commands, so that Eddot + K_v Edot + K_p E = 0 (CHS 4.15)."""
    with g.stage("commanded object acceleration a = Xd_ddot + Kv Edot + Kp E, E = X_d - X (CHS 4.12)"):
        E = g.let_matrix("E", sympy.Matrix(ref[0:3]) - X)
        Ed = g.let_matrix("Edot", sympy.Matrix(ref[3:6]) - Xdot)
        return g.let_matrix("a", sympy.Matrix(ref[6:9]) + kv * Ed + kp * E)


def manipulation_force(g: Graph, h: HandTerms, a: sympy.Matrix) -> sympy.Matrix:
    """f_A = G^+ (M_o a - F_g) (CHS 4.3): the least-norm contact forces that give the object
    the acceleration a."""
    with g.stage("manipulation force f_A = G^+ (M_o a - F_g) (CHS 4.3)"):
        Fo = g.let_matrix("Fo", h.M_o * a - h.F_g)
        return g.let_matrix("fA", h.Gp * Fo)


def contact_force_command(g: Graph, f_A: sympy.Matrix, f_N: sympy.Matrix) -> sympy.Matrix:
    """f_c = G^+ (M_o a - F_g) + f_N (CHS 4.3 with ERRATA E1): plus the internal force f_N
    (G f_N = 0)."""
    with g.stage("contact forces f_c = f_A + f_N (CHS 4.3, ERRATA E1)"):
        return g.let_matrix("fc", f_A + f_N)


def control_law(g: Graph, h: HandTerms, a: sympy.Matrix, f_c: sympy.Matrix) -> sympy.Matrix:
    """The corrected control law (ERRATA E1):

        tau = (M Jbar^-1 G^T + Jbar^T G^+ M_o) a + N + M Jbar^-1 (Gdot^T Xdot - Jbardot qdot)
              - Jbar^T G^+ F_g + Jbar^T f_N

    staged as tau = M qddot_d + N + Jbar^T f_c with qddot_d = Jbar^-1 (G^T a + b) the joint
    acceleration that realises a under the rolling constraint (CHS 4.10) and
    f_c = G^+ (M_o a - F_g) + f_N."""
    with g.stage("joint accelerations qdd_d = Jbar^-1 (G^T a + b) (CHS 4.10)"):
        qdd = g.let_matrix("qdd_d", h.Jbar_inv * (h.G.T * a + h.b))
    with g.stage("tau = M qdd_d + N + Jbar^T f_c (ERRATA E1)"):
        return g.let_matrix("tau", h.M * qdd + h.N + h.Jbar.T * f_c)


def forward_dynamics(g: Graph, h: HandTerms, tau: sympy.Matrix) -> tuple[sympy.Matrix, sympy.Matrix, sympy.Matrix]:
    """Solve M_o Xddot = G f_c + F_g (4.1-4.2), M qddot + N = tau - Jbar^T f_c (4.5) and
    Jbar qddot + Jbardot qdot = G^T Xddot + Gdot^T Xdot (4.9) for Xddot, qddot, f_c.

    Eliminating qddot = Jbar^-1 (G^T Xddot + b) and f_c leaves one 3x3 SPD system:

        (M_o + G Mc G^T) Xddot = G Jbar^-T (tau - N - M Jbar^-1 b) + F_g,
        Mc = Jbar^-T M Jbar^-1 (the fingers' inertia seen at the contacts),

    then f_c = Jbar^-T (tau - N - M qddot)."""
    JiT = h.Jbar_inv.T
    with g.stage("Mc = Jbar^-T M Jbar^-1 and gc = Jbar^-T (tau - N - M Jbar^-1 b)"):
        Mc = symmetric(g, JiT * h.M * h.Jbar_inv, "Mc")
        gc = g.let_matrix("gc", JiT * (tau - h.N - h.M * (h.Jbar_inv * h.b)))
    with g.stage("M_o + G Mc G^T (3x3)"):
        A = symmetric(g, h.M_o + h.G * Mc * h.G.T, "Aeff")
    Ainv = inverse_sym3(g, A, "Aeff", "SINGULAR_DYNAMICS", "det(M_o + G Mc G^T)")
    with g.stage("Xddot from the 3x3 solve; qddot (CHS 4.10); f_c = gc - Mc G^T Xddot"):
        Xdd = g.let_matrix("Xdd", Ainv * (h.G * gc + h.F_g))
        qdd = g.let_matrix("qdd", h.Jbar_inv * (h.G.T * Xdd + h.b))
        fc = g.let_matrix("fc_plant", gc - Mc * (h.G.T * Xdd))
    return Xdd, qdd, fc
