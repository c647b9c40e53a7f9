"""Finger dynamics (CHS 4.4) by Lagrange, and object dynamics (CHS 4.1)."""

from __future__ import annotations

import sympy

from ..spec.load import Link
from .graph import Graph
from .kinematics import Frame
from .linalg import symmetric


def finger_mass_matrix(g: Graph, coms: list[Frame], links: list[Link], q: list[sympy.Symbol], name: str) -> sympy.Matrix:
    """M_i(q_i) = sum_k m_k Jv_k^T Jv_k + I_k Jw_k^T Jw_k over the links (CHS 4.4), with Jv_k the
    Jacobian of link k's centre of mass and Jw_k that of its angle.  Symmetric positive
    definite when every joint moves some mass.

    Example: a rail finger (prismatic carriage 0.2 kg, then a centred disk 0.05 kg of inertia
    5.625e-4) has M_i = diag(0.25, 5.625e-4)."""
    with g.stage(f"finger inertia M_{name}(q) (CHS 4.4)"):
        n = len(q)
        M = sympy.zeros(n, n)
        for com, link in zip(coms, links):
            Jv = sympy.Matrix([[g.d(com.p[r], qk) for qk in q] for r in range(2)])
            Jw = sympy.Matrix([[sympy.diff(com.angle, qk) for qk in q]])
            M += link.mass * (Jv.T * Jv) + link.inertia * (Jw.T * Jw)
        # in joint-relative form: c1 c12 + s1 s12 -> c2 (exact, modulo s^2 + c^2 = 1)
        M = M.applyfunc(g.reduce_trig)
        return symmetric(g, M, f"M_{name}")


def finger_potential(coms: list[Frame], links: list[Link], gravity) -> sympy.Expr:
    """V(q) = -sum_k m_k gravity . p_com,k, the gravitational potential of the links."""
    return -sum((link.mass * (gravity[0] * c.p[0] + gravity[1] * c.p[1]) for c, link in zip(coms, links)),
                sympy.Integer(0))


def finger_bias(
    g: Graph, M: sympy.Matrix, V: sympy.Expr, damping: list, q: list[sympy.Symbol], qd: list[sympy.Symbol], name: str
) -> sympy.Matrix:
    """N_i(q, qdot) of M qddot + N = tau - Jbar^T f_c (CHS 4.4), from the Lagrangian
    L = qdot^T M qdot / 2 - V:

        N = Mdot qdot - (1/2) d(qdot^T M qdot)/dq + dV/dq + B qdot

    (Coriolis and centrifugal terms, gravity, viscous joint friction B = diag(damping))."""
    with g.stage(f"N_{name}(q, qdot): Coriolis, centrifugal, gravity, friction by Lagrange (CHS 4.4)"):
        qdv = sympy.Matrix(qd)
        Mdot = g.rate(M, dict(zip(q, qd)))
        N = []
        for k, qk in enumerate(q):
            dM = g.d_matrix(M, qk)
            N.append((Mdot[k, :] * qdv)[0] - (qdv.T * dM * qdv)[0] / 2 + g.d(V, qk) + damping[k] * qd[k])
        return g.let_matrix(f"N_{name}", sympy.Matrix(N))


def object_mass_matrix(mass, inertia) -> sympy.Matrix:
    """M_o = diag(m_o, m_o, j_o) (CHS 4.1)."""
    return sympy.diag(mass, mass, inertia)


def object_gravity_wrench(mass, gravity) -> sympy.Matrix:
    """The gravity wrench on the object at its centre: M_o Xddot = G f_c + F_g (CHS 4.1)."""
    return sympy.Matrix([mass * gravity[0], mass * gravity[1], 0])
