"""Spatial dynamics and the spatial control law (issue 11; CHS Section 4 in R^3 with ERRATA E8).

The planar ``dynamics`` and ``control`` modules, written for 3-joint fingers holding a rigid body
in space, staged over plain SymPy inputs like ``spatial``:

- finger dynamics (CHS 4.4): M_i = sum_k m_k Jv_k^T Jv_k + Jw_k^T R_k I_k R_k^T Jw_k from the
  link Jacobians of ``spatial.link_jacobian``; N_i = Coriolis and centrifugal terms by the
  Christoffel symbols of M_i (differentiated through the Graph) + gravity + viscous damping;
- object dynamics (ERRATA E8): M_o = blockdiag(m I_3, I_w), I_w = R_o I_body R_o^T, the
  gyroscopic term omega x I_w omega and the gravity wrench (m g, 0), centre of mass at the body
  origin;
- the grasp: G G^T factored by a 3+3 Schur complement (``linalg.spd6_factor``), G^+ applied by
  solves (never formed unless asked for), the heuristic internal force; Gdot and J-bardot by
  ``Graph.rate`` along the rolling motion (quaternion rate, joint rates, ERRATA E7 contact rates);
- the control law of ERRATA E8 (geometric orientation error, gyroscopic feed-forward) and the
  plant's forward dynamics under the rolling constraints, one 6x6 SPD solve.

Object twist X = (v, omega): v the velocity of the centre of mass, omega base-frame (CHS 2.3).
Contact forces f_c = (f_1, ..., f_m), 3 per contact, base frame, finger on object.  The equations
the law and the plant share:

    M_o Xdot + h_o = G f_c + F_g,          h_o = (0, omega x I_w omega),  F_g = (m g, 0)
    M qdd + N = tau - Jbar^T f_c           (CHS 4.5)
    Jbar qdd + Jbardot qdot = G^T Xdot + Gdot^T X     (CHS 4.9)

Every function stages its results with ``Graph.let`` / ``let_matrix`` (or ``space.stage_matrix``
where constant entries should stay inline); nothing is simplified (the one exception is an
optional exact reduction of the finger inertia modulo sin^2 + cos^2 = 1, as the planar M) and
no matrix of expressions is inverted symbolically: J-bar blocks by ``linalg.inverse_3x3``, the
6x6 SPD matrices by ``linalg.spd6_factor``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import sympy

from . import space, spatial, surface
from .graph import Graph
from .linalg import (SPD6, block_diag, inverse_3x3, spd6_factor, spd6_inverse, spd6_solve, symmetric,
                     symmetric_eigenvalues_jacobi)
from .space import as_vector, cross, stage_matrix

SINGULAR_JBAR = "SINGULAR_JBAR"
SINGULAR_GRASP = "SINGULAR_GRASP"
SINGULAR_DYNAMICS = "SINGULAR_DYNAMICS"


def _is_isotropic(I: sympy.Matrix) -> bool:
    return I.is_diagonal() and I[0, 0] == I[1, 1] == I[2, 2]


# == finger dynamics (CHS 4.4) ===================================================================
def link_jacobians(g: Graph, kin: spatial.SpatialFingerKinematics, name: str) -> list[sympy.Matrix]:
    """The 6 x n Jacobian of every link's centre-of-mass frame, (v_com, omega_link) = J qdot
    (``spatial.link_jacobian``, k = 1..n).  Input: the finger's kinematics.  Output: list of 6 x n.
    Example: the abduction link of the Salisbury-type finger: v rows zero, omega column 1 its
    base z axis, columns 2 and 3 zero."""
    return [spatial.link_jacobian(g, kin, k, name) for k in range(1, len(kin.kinds) + 1)]


def rotated_inertia(g: Graph, R: sympy.Matrix, I_body, name: str) -> sympy.Matrix:
    """I_w = R I_body R^T: a body inertia tensor (about the centre of mass, body axes) in
    base-frame axes, staged as the upper triangle ``<name>_i_j`` after ``R I`` (``RI_<name>``).
    An isotropic I_body = j I_3 is returned as it is (exact for any rotation R).

    Inputs: R (3x3 rotation), I_body (3x3, symmetric), a name.  Output: 3x3 symmetric.
    Example: R = Rz(90 deg), I_body = diag(1, 2, 3) gives diag(2, 1, 3)."""
    I = sympy.Matrix(I_body)
    if _is_isotropic(I):
        return I
    RI = stage_matrix(g, f"RI_{name}", R * I)
    return symmetric(g, RI * R.T, name)


def finger_mass_matrix(
    g: Graph, kin: spatial.SpatialFingerKinematics, Jcom: Sequence[sympy.Matrix], masses: Sequence,
    inertias: Sequence, name: str, reduce: bool = True,
) -> sympy.Matrix:
    """M_i(q) = sum_k m_k Jv_k^T Jv_k + Jw_k^T R_k I_k R_k^T Jw_k (CHS 4.4): the finger's joint-space
    inertia, Jv_k / Jw_k the velocity / angular rows of link k's centre-of-mass Jacobian
    (``link_jacobians``), R_k the link's rotation, I_k its inertia about the centre of mass in the
    link frame.  The angular part is formed in the link frame, Jb_k = R_k^T Jw_k and
    Jb_k^T I_k Jb_k (equal, and cheaper for a constant I_k); an isotropic I_k = j I_3 gives
    j Jw_k^T Jw_k.  With ``reduce`` the entries are reduced modulo s^2 + c^2 = 1 of the joint angles
    (``Graph.reduce_trig``: exact; entries too large for it stay as they are), as the planar M.

    Inputs: the finger kinematics, its link Jacobians, masses, inertias (3x3 each), a name.
    Output: M_<name> (n x n, symmetric placeholders).  Symmetric positive definite when every
    joint moves some mass.
    Example: one revolute joint about z carrying a point mass m at distance l and a link of
    inertia diag(a, b, c): M = m l^2 + c."""
    with g.stage(f"finger inertia M_{name}(q) = sum m Jv^T Jv + Jw^T R I R^T Jw (CHS 4.4)"):
        n = Jcom[0].cols
        M = sympy.zeros(n, n)
        for k, (J, m, I_k) in enumerate(zip(Jcom, masses, inertias), start=1):
            Jv, Jw = J[0:3, :], J[3:6, :]
            I_k = sympy.Matrix(I_k)
            if m != 0:
                M += m * (Jv.T * Jv)
            if I_k == sympy.zeros(3, 3):
                continue
            if _is_isotropic(I_k):
                M += I_k[0, 0] * (Jw.T * Jw)
            else:
                Jb = stage_matrix(g, f"Jb_{name}_{k}", kin.links[k - 1].R.T * Jw)
                M += Jb.T * I_k * Jb
        if reduce:
            M = M.applyfunc(g.reduce_trig)
        return symmetric(g, M, f"M_{name}")


def finger_potential(
    g: Graph, kin: spatial.SpatialFingerKinematics, masses: Sequence, gravity, name: str
) -> sympy.Expr:
    """V_i(q) = -sum_k m_k gravity . p_com,k, the links' gravitational potential (base frame;
    gravity is the acceleration vector, e.g. (0, 0, -9.81)), staged as ``V_<name>``.
    Example: a link of mass m with its centre at height z under (0, 0, -9.81): V = 9.81 m z."""
    gv = as_vector(gravity)
    with g.stage(f"potential V_{name} = -sum m g . p_com"):
        V = -sum((m * (gv.T * c.p)[0] for m, c in zip(masses, kin.coms)), sympy.Integer(0))
        return g.let(f"V_{name}", V)


def finger_gravity_torque(g: Graph, Jcom: Sequence[sympy.Matrix], masses: Sequence, gravity, name: str) -> sympy.Matrix:
    """dV/dq = -sum_k m_k Jv_k^T gravity (the gravity part of N_i, CHS 4.4), from the link
    Jacobians (Jv_k = d p_com,k / dq: no differentiation needed), staged ``gq_<name>``.
    Example: one revolute joint about z under gravity (0, 0, -9.81): zero."""
    gv = as_vector(gravity)
    with g.stage(f"gravity torques gq_{name} = -sum m Jv^T g (CHS 4.4)"):
        n = Jcom[0].cols
        t = sympy.zeros(n, 1)
        for J, m in zip(Jcom, masses):
            t -= m * (J[0:3, :].T * gv)
        return g.let_matrix(f"gq_{name}", t)


def christoffel_symbols(g: Graph, M: sympy.Matrix, q: Sequence[sympy.Symbol], name: str) -> dict:
    """Gamma_kij = (dM_ki/dq_j + dM_kj/dq_i - dM_ij/dq_k) / 2, the Christoffel symbols of the first
    kind of M_i (the derivatives by ``Graph.d`` through the staged M, as the planar N), staged as
    ``Gamma_<name>_k_i_j`` for i <= j (symmetric in i, j).

    Inputs: M (n x n placeholders), the joint symbols, a name.  Output: {(k, i, j): Gamma_kij}
    for all k, i, j.  The Coriolis and centrifugal torques are c_k = sum_ij Gamma_kij qd_i qd_j.
    Example: M = diag(1, q1^2) (a point on a polar arm): Gamma_122 = -q1, Gamma_212 = q1."""
    with g.stage(f"Christoffel symbols of M_{name} (Coriolis and centrifugal, CHS 4.4)"):
        n = len(q)
        dM = [g.d_matrix(M, qk) for qk in q]  # dM[k][i, j] = dM_ij / dq_k
        gam = {}
        for k in range(n):
            for i in range(n):
                for j in range(i, n):
                    e = (dM[j][k, i] + dM[i][k, j] - dM[k][i, j]) / 2
                    gam[k, i, j] = gam[k, j, i] = g.let(f"Gamma_{name}_{k}_{i}_{j}", e)
        return gam


def finger_bias(
    g: Graph, M: sympy.Matrix, q: Sequence[sympy.Symbol], qd: Sequence[sympy.Symbol], gravity_torque: sympy.Matrix,
    damping: Sequence, name: str,
) -> sympy.Matrix:
    """N_i(q, qdot) of M qdd + N = tau - Jbar^T f_c (CHS 4.4), from the Lagrangian
    L = qdot^T M qdot / 2 - V:

        N_k = sum_ij Gamma_kij qd_i qd_j + dV/dq_k + b_k qd_k

    (Christoffel symbols ``christoffel_symbols``; gravity ``finger_gravity_torque``; viscous
    joint friction B = diag(damping)).  Staged ``cor_<name>`` (Coriolis/centrifugal), ``N_<name>``.
    Example: a single joint (M constant) under no gravity: N = b qd."""
    gam = christoffel_symbols(g, M, q, name)
    with g.stage(f"N_{name}(q, qdot): Coriolis, centrifugal, gravity, friction by Lagrange (CHS 4.4)"):
        n = len(q)
        cor = []
        for k in range(n):
            e = sum((gam[k, i, i] * qd[i] * qd[i] for i in range(n)), sympy.Integer(0))
            e += sum((2 * gam[k, i, j] * qd[i] * qd[j] for i in range(n) for j in range(i + 1, n)), sympy.Integer(0))
            cor.append(e)
        cor = g.let_matrix(f"cor_{name}", sympy.Matrix(cor))
        N = [cor[k] + gravity_torque[k] + damping[k] * qd[k] for k in range(n)]
        return g.let_matrix(f"N_{name}", sympy.Matrix(N))


def kinetic_energy(g: Graph, M: sympy.Matrix, qd: Sequence[sympy.Symbol], name: str) -> sympy.Expr:
    """T_i = qdot^T M_i qdot / 2, staged as ``T_<name>``.  Example: M = diag(2, 4), qdot = (1, 1): 3."""
    qv = as_vector(qd)
    with g.stage(f"kinetic energy T_{name} = qdot^T M qdot / 2"):
        return g.let(f"T_{name}", (qv.T * M * qv)[0] / 2)


# == object dynamics (ERRATA E8) =================================================================
def object_mass_matrix(mass, I_w: sympy.Matrix) -> sympy.Matrix:
    """M_o = blockdiag(m I_3, I_w) (6x6; ERRATA E8, the spatial CHS 4.1), I_w the base-frame
    inertia about the centre of mass (``rotated_inertia`` of R_o).
    Example: m = 2, I_w = diag(1, 2, 3): diag(2, 2, 2, 1, 2, 3)."""
    return sympy.diag(mass * sympy.eye(3), sympy.Matrix(I_w))


def gyroscopic_torque(g: Graph, omega, I_w: sympy.Matrix, name: str = "o") -> sympy.Matrix:
    """omega x I_w omega (ERRATA E8), staged ``Iw_omega_<name>`` then ``gyro_<name>``; exactly zero
    for an isotropic I_w = j I_3 (a sphere's), without definitions.
    Example: I_w = diag(1, 2, 3), omega = (1, 1, 0): (0, 0, 1)."""
    w, I_w = as_vector(omega), sympy.Matrix(I_w)
    if _is_isotropic(I_w):
        return sympy.zeros(3, 1)
    with g.stage("gyroscopic torque omega x I omega of the object (ERRATA E8)"):
        Iw = stage_matrix(g, f"Iw_omega_{name}", I_w * w)
        return stage_matrix(g, f"gyro_{name}", cross(w, Iw))


def object_bias(gyro: sympy.Matrix) -> sympy.Matrix:
    """h_o = (0, omega x I_w omega) (6x1): the velocity term of M_o Xdot + h_o = G f_c + F_g
    (ERRATA E8).  Example: gyro = (0, 0, 1) gives (0, 0, 0, 0, 0, 1)."""
    return sympy.Matrix.vstack(sympy.zeros(3, 1), gyro)


def object_gravity_wrench(mass, gravity) -> sympy.Matrix:
    """F_g = (m g, 0) (6x1): gravity on the object at its centre of mass (ERRATA E8).
    Example: m = 0.1, gravity (0, 0, -9.81): (0, 0, -0.981, 0, 0, 0)."""
    return sympy.Matrix.vstack(mass * as_vector(gravity), sympy.zeros(3, 1))


# == grasp (CHS 3.1, 4.3, Section 5) =============================================================
def grasp_gram(g: Graph, G: sympy.Matrix) -> SPD6:
    """G G^T (6x6 SPD when G is onto) staged as its upper triangle ``GGt_i_j`` and factored by
    ``linalg.spd6_factor`` (status SINGULAR_GRASP).  With U_oi = [I | -(r_i x)] its force block is
    m I_3 (constant, so the first 3x3 inverse is free) and its Schur complement
    sum (|r_i|^2 I - r_i r_i^T) - (|s|^2 I - s s^T) / m, s = sum r_i: the contact points' second
    moment about their centroid (singular when the contacts are collinear: CHS 3.1, ERRATA E3).
    Example: three contacts at unit distance 120 deg apart in a plane through the centre:
    G G^T = diag(3, 3, 3, 1.5, 1.5, 3)."""
    with g.stage("G G^T (6x6, symmetric; CHS 4.3)"):
        S = symmetric(g, G * G.T, "GGt")
    return spd6_factor(g, S, "GGt", SINGULAR_GRASP, "det(G G^T)")


def apply_grasp_pinv(g: Graph, G: sympy.Matrix, gram: SPD6, w: sympy.Matrix, name: str) -> sympy.Matrix:
    """G^+ w = G^T (G G^T)^-1 w (CHS 4.3) by one solve with the factored G G^T (no G^+ formed),
    staged ``<name>`` (3m x 1).  Example: three contacts in a plane through the centre of mass,
    120 deg apart: G^+ (F, 0) = (F/3, F/3, F/3)."""
    y = spd6_solve(g, gram, w, f"{name}_y")
    with g.stage("G^+ w = G^T (G G^T)^-1 w (CHS 4.3)"):
        return g.let_matrix(name, G.T * y)


def grasp_pinv(g: Graph, G: sympy.Matrix, gram: SPD6) -> sympy.Matrix:
    """G^+ = G^T (G G^T)^-1 (3m x 6, CHS 4.3), formed explicitly from ``linalg.spd6_inverse`` (for
    outputs and the optimal internal force; the control law uses ``apply_grasp_pinv``), staged
    ``Gp_i_j``.  Example: the three symmetric contacts of ``grasp_gram``: the force columns are
    I_3 / 3 per contact."""
    inv = spd6_inverse(g, gram, "GGt")
    with g.stage("G^+ = G^T (G G^T)^-1 (CHS 4.3)"):
        return g.let_matrix("Gp", G.T * inv)


def inward_normal(g: Graph, R_o: sympy.Matrix, so: surface.SurfaceAt, name: str) -> sympy.Matrix:
    """-R_o n_o(xi_o): the unit inward object normal at a contact (base frame), ``nin_<name>``.
    Example: R_o = I on a sphere at (0, 0): (-1, 0, 0)."""
    with g.stage(f"inward object normal -R_o n_o at contact {name}"):
        return stage_matrix(g, f"nin_{name}", -(R_o * so.normal))


def heuristic_internal_force(
    g: Graph, G: sympy.Matrix, gram: SPD6, inward_normals: Sequence[sympy.Matrix], grasp_force
) -> sympy.Matrix:
    """f_N = grasp_force (I - G^+ G) f_normal (Section 5), f_normal the stacked unit inward normals
    -R_o n_o; staged as f_normal - G^+ (G f_normal) (one solve, no 3m x 3m matrix): ``fN``.
    G f_N = 0 exactly up to rounding.
    Example: three contacts on a sphere's equator 120 deg apart: G f_normal = 0 (the normals
    already squeeze), so f_N = grasp_force f_normal."""
    with g.stage("internal force f_N = grasp_force (I - G^+ G) f_normal (Section 5)"):
        f = sympy.Matrix.vstack(*inward_normals)
        Gf = g.let_matrix("Gf_fNu", G * f)
    proj = apply_grasp_pinv(g, G, gram, Gf, "GpGf_fNu")
    with g.stage("internal force f_N = grasp_force (I - G^+ G) f_normal (Section 5)"):
        return g.let_matrix("fN", (f - proj) * grasp_force)


# == rates along the rolling motion (CHS 4.9) ====================================================
def grasp_map_rate(g: Graph, G: sympy.Matrix, Q: Sequence[sympy.Symbol], Q_dot: sympy.Matrix,
                   xi_o: Sequence[sympy.Symbol], xi_o_dot: Sequence) -> sympy.Matrix:
    """Gdot = dG/dt along the motion (CHS 4.9): ``Graph.rate`` through R_o(Q) with the quaternion
    rate Q_dot (``space.quaternion_rate``) and through the object contact parameters with their
    rolling rates (ERRATA E7).  Staged ``Gdot_i_j`` (zeros inline).  Contact i's columns of G are
    U_oi^T = [I; (r_i x)], so its columns of Gdot are [0; (r_i_dot x)] with
    r_i_dot = omega x r_i + R_o (dc_o/dxi) xi_o_dot.
    Inputs: G (6 x 3m), the quaternion symbols and rates, the object contact parameter symbols
    (u_o1, v_o1, ...) and their rates.  Output: 6 x 3m.
    Example: an object turning with omega whose contact parameters are at rest: contact i's
    moment rows of Gdot are ((omega x r_i) x)."""
    with g.stage("Gdot: chain rule through Q (Qdot) and the object contact rates (CHS 4.9, ERRATA E7)"):
        rates = {**dict(zip(Q, list(Q_dot))), **dict(zip(xi_o, list(xi_o_dot)))}
        return stage_matrix(g, "Gdot", g.rate(G, rates))


def hand_jacobian_rate(g: Graph, Jbar_i: sympy.Matrix, q: Sequence[sympy.Symbol], qd: Sequence[sympy.Symbol],
                       xi_f: Sequence[sympy.Symbol], xi_f_dot: Sequence, name: str) -> sympy.Matrix:
    """J-bar_i dot along the motion (CHS 4.9): ``Graph.rate`` through the joint angles (qdot) and
    the fingertip contact parameters (their rolling rates, ERRATA E7); staged ``Jbardot_<name>``.
    Inputs: J-bar_i (3x3), the finger's joint symbols and rates, (u_f, v_f) and their rates.
    Output: 3x3.  Example: a finger at rest whose contact does not roll: 0."""
    with g.stage(f"Jbardot_{name}: chain rule through q and the fingertip contact rates (CHS 4.9)"):
        rates = {**dict(zip(q, qd)), **dict(zip(xi_f, list(xi_f_dot)))}
        return stage_matrix(g, f"Jbardot_{name}", g.rate(Jbar_i, rates))


def velocity_product_term(g: Graph, omega: sympy.Matrix, contacts: Sequence) -> sympy.Matrix:
    """b = Gdot^T X - Jbardot qdot (3m), the velocity-product term of the acceleration constraint
    Jbar qdd = G^T Xdot + b (CHS 4.9), per contact as vectors instead of through the matrices
    Gdot and Jbardot: with U (v, w) = v + w x r (CHS 2.5),

        (Gdot^T X)_i      = omega x r_o_dot,          r_o_dot = omega x r_o + T_o xi_o_dot
        (Jbardot qdot)_i  = a_b + alpha_b x r_f + w_f x r_f_dot,  r_f_dot = w_f x r_f + T_f xi_f_dot

    (r = R c the contact offsets, T = R dc/dxi, xi_dot the rolling rates of ERRATA E7, (a_b,
    alpha_b) = Jdot qdot the fingertip's bias acceleration ``spatial.frame_bias_acceleration``,
    w_f its angular velocity).  ``contacts``: per contact (r_o, T_o, xi_o_dot, r_f, T_f, xi_f_dot,
    w_f, a_b, alpha_b).  Staged ``b``; equal to the matrix form (tests/test_spatial_dynamics.py).
    Example: hand and object at rest: b = 0."""
    with g.stage("b = Gdot^T X - Jbardot qdot (CHS 4.9), by contact-point accelerations"):
        out = []
        for i, (r_o, T_o, xo, r_f, T_f, xf, w_f, a_b, al_b) in enumerate(contacts):
            ro_dot = stage_matrix(g, f"rdot_o_{i}", cross(omega, r_o) + T_o * xo)
            rf_dot = stage_matrix(g, f"rdot_f_{i}", cross(w_f, r_f) + T_f * xf)
            out.append(cross(omega, ro_dot) - a_b - cross(al_b, r_f) - cross(w_f, rf_dot))
        return g.let_matrix("b", sympy.Matrix.vstack(*out))


# == the hand's shared terms =====================================================================
@dataclass(frozen=True)
class FingerData:
    """One spatial finger as plain SymPy inputs (what ``hand_terms`` consumes)."""

    name: str
    joints: Sequence  # (kind, xyz, rpy, axis) per joint, ``spatial.finger_forward_kinematics``
    coms: Sequence  # each link's centre of mass in its link frame
    masses: Sequence
    inertias: Sequence  # 3x3 each, about the centre of mass, link-frame axes
    damping: Sequence  # viscous joint friction b_k
    mount: tuple  # (xyz, rpy) of the fingertip frame on the last link
    tip: surface.Surface
    base: space.RigidFrame | None = None


@dataclass(frozen=True)
class SpatialState:
    """The spatial state symbols, in the layout p(3), Q(4), v(3), omega(3), q, qdot, xi_o, xi_f
    (contact-major (u, v) pairs); length 13 + 2 NQ + 4 NC."""

    p: list
    Q: list
    v: list
    omega: list
    q: list  # per finger, a list of joint symbols
    qd: list
    xi_o: list  # per contact, (u_o, v_o)
    xi_f: list  # per contact, (u_f, v_f)

    def vector(self) -> list[sympy.Symbol]:
        """[p, Q, v, omega, q_1..q_NQ, qdot_1..qdot_NQ, u_o1, v_o1, ..., u_f1, v_f1, ...]."""
        flat = lambda groups: [s for grp in groups for s in grp]  # noqa: E731
        return [*self.p, *self.Q, *self.v, *self.omega, *flat(self.q), *flat(self.qd), *flat(self.xi_o),
                *flat(self.xi_f)]


def state_symbols(finger_names: Sequence[str], joints: int = 3) -> SpatialState:
    """State symbols for fingers ``finger_names``: x y z, qw qx qy qz, xdot ydot zdot, wx wy wz,
    q_<f>_k, qdot_<f>_k, u_o_<f>, v_o_<f>, u_f_<f>, v_f_<f>."""
    S = lambda n: sympy.Symbol(n, real=True)  # noqa: E731
    return SpatialState(
        [S(n) for n in ("x", "y", "z")], [S(n) for n in ("qw", "qx", "qy", "qz")],
        [S(n) for n in ("xdot", "ydot", "zdot")], [S(n) for n in ("wx", "wy", "wz")],
        [[S(f"q_{f}_{k}") for k in range(1, joints + 1)] for f in finger_names],
        [[S(f"qdot_{f}_{k}") for k in range(1, joints + 1)] for f in finger_names],
        [(S(f"u_o_{f}"), S(f"v_o_{f}")) for f in finger_names],
        [(S(f"u_f_{f}"), S(f"v_f_{f}")) for f in finger_names])


@dataclass(frozen=True)
class SpatialReference:
    """ref = [p_d(3), Q_d(4), v_d(3), omega_d(3), a_d(3), alpha_d(3)] (NREF = 19)."""

    p_d: list
    Q_d: list
    v_d: list
    omega_d: list
    a_d: list
    alpha_d: list

    def vector(self) -> list[sympy.Symbol]:
        return [*self.p_d, *self.Q_d, *self.v_d, *self.omega_d, *self.a_d, *self.alpha_d]


def reference_symbols() -> SpatialReference:
    S = lambda names: [sympy.Symbol(n, real=True) for n in names.split()]  # noqa: E731
    return SpatialReference(S("x_d y_d z_d"), S("qw_d qx_d qy_d qz_d"), S("xdot_d ydot_d zdot_d"),
                            S("wx_d wy_d wz_d"), S("xddot_d yddot_d zddot_d"), S("wxdot_d wydot_d wzdot_d"))


@dataclass(frozen=True)
class SpatialHandTerms:
    """What the control law and the plant share (Graph symbols)."""

    G: sympy.Matrix  # 6 x 3m (CHS 3.1)
    gram: SPD6  # G G^T factored
    Gdot: sympy.Matrix  # 6 x 3m
    Jbar_blocks: list  # 3x3 each (CHS 3.8)
    Jbar_inv_blocks: list
    Jbardot_blocks: list
    M_blocks: list  # finger inertias (CHS 4.4)
    N_blocks: list
    M_o: sympy.Matrix  # 6x6 blockdiag(m I, I_w)
    I_w: sympy.Matrix  # 3x3, base-frame object inertia
    h_o: sympy.Matrix  # (0, omega x I_w omega)
    F_g: sympy.Matrix  # (m g, 0)
    b: sympy.Matrix  # Gdot^T X - Jbardot qdot
    X: sympy.Matrix  # (v, omega)
    qdot: sympy.Matrix
    R_o: sympy.Matrix
    Q_dot: sympy.Matrix
    inward: list  # -R_o n_o per contact
    xi_dot: sympy.Matrix  # [xi_o_dot (2m), xi_f_dot (2m)] (ERRATA E7)
    residual: sympy.Matrix  # contact residual (6m), zero on the grasp manifold
    V: list  # finger potentials
    T: list  # finger kinetic energies
    Jcom: list  # per finger, the link Jacobians
    extra: dict  # per-finger quantities for inspection (J, kinematics, surfaces, rolling)

    @property
    def Jbar(self) -> sympy.Matrix:
        return block_diag(self.Jbar_blocks)

    @property
    def Jbar_inv(self) -> sympy.Matrix:
        return block_diag(self.Jbar_inv_blocks)

    @property
    def Jbardot(self) -> sympy.Matrix:
        return block_diag(self.Jbardot_blocks)

    @property
    def M(self) -> sympy.Matrix:
        return block_diag(self.M_blocks)

    @property
    def N(self) -> sympy.Matrix:
        return sympy.Matrix.vstack(*self.N_blocks)


def hand_terms(
    g: Graph, fingers: Sequence[FingerData], obj: surface.Surface, obj_mass, obj_inertia, gravity,
    st: SpatialState, reduce: bool = True,
) -> SpatialHandTerms:
    """Every shared term of a spatial hand in ``g``: the object rotation R_o(Q) and quaternion rate;
    per finger the kinematics, J_i, the surfaces at the contact, U_o, U_f, J-bar_i and its guarded
    inverse (SINGULAR_JBAR, ``linalg.inverse_3x3``), the rolling rates (ERRATA E7), M_i, N_i,
    J-bar_i dot; then G, G G^T (SINGULAR_GRASP), Gdot, b, M_o, h_o, F_g.

    Inputs: the Graph, the fingers (``FingerData``), the object surface, mass and inertia (3x3
    about the centre of mass, object axes), the gravity vector, the state symbols
    (``state_symbols``; their names are reserved in ``g``: reserve the reference, parameter and
    torque names too before staging, or an intermediate may take an input's name).  Output:
    ``SpatialHandTerms``.  Example: tests/test_spatial_dynamics.py builds the three-finger
    Salisbury-type hand of docs/interface.md §7.4 holding a sphere and an ellipsoid."""
    g.reserve(*(s.name for s in st.vector()))
    R_o = space.rotation_from_quaternion(g, st.Q, "o")
    Q_dot = space.quaternion_rate(g, st.Q, st.omega, "o")
    omega = sympy.Matrix(st.omega)
    obj_frame = space.RigidFrame(R_o, sympy.Matrix(st.p))
    U_o, blocks, invs, dots, Ms, Ns, inward, res, rates_o, rates_f, Vs, Ts, Jcoms, bterms = ([] for _ in range(14))
    extra = {}
    for i, f in g.each_finger(fingers):
        name = f.name
        q, qd = st.q[i], st.qd[i]
        kin = spatial.finger_forward_kinematics(g, f.joints, q, f.coms, f.mount[0], f.mount[1], name, base=f.base)
        J = spatial.finger_jacobian(g, kin, name)
        v_f, w_f = spatial.frame_twist(g, J, qd, name)
        so = surface.surface_at(g, obj, st.xi_o[i][0], st.xi_o[i][1], f"o_{name}")
        sf = surface.surface_at(g, f.tip, st.xi_f[i][0], st.xi_f[i][1], f"f_{name}")
        r_o = spatial.contact_offset(g, R_o, so, f"ro_{name}")
        r_f = spatial.contact_offset(g, kin.tip.R, sf, f"rf_{name}")
        Uo, Uf = spatial.U_matrix(r_o), spatial.U_matrix(r_f)
        Jb = spatial.hand_jacobian_block(g, Uf, J, name)
        Jb_inv = inverse_3x3(g, Jb, f"Jbar_{name}", SINGULAR_JBAR, f"det(J-bar_{name})")
        rr = spatial.rolling_rates(g, R_o, so, kin.tip.R, sf, omega, w_f, name)
        res.append(spatial.contact_residual(g, obj_frame, so, kin.tip, sf, name))
        inward.append(inward_normal(g, R_o, so, name))
        Jc = link_jacobians(g, kin, name)
        M_i = finger_mass_matrix(g, kin, Jc, f.masses, f.inertias, name, reduce=reduce)
        gq = finger_gravity_torque(g, Jc, f.masses, gravity, name)
        N_i = finger_bias(g, M_i, q, qd, gq, f.damping, name)
        Vs.append(finger_potential(g, kin, f.masses, gravity, name))
        Ts.append(kinetic_energy(g, M_i, qd, name))
        dots.append(hand_jacobian_rate(g, Jb, q, qd, st.xi_f[i], rr.xi_f_dot, name))
        a_b, al_b = spatial.frame_bias_acceleration(g, kin, qd, v_f, name)
        bterms.append((r_o, rr.obj.T, rr.xi_o_dot, r_f, rr.tip.T, rr.xi_f_dot, w_f, a_b, al_b))
        U_o.append(Uo)
        blocks.append(Jb)
        invs.append(Jb_inv)
        Ms.append(M_i)
        Ns.append(N_i)
        rates_o.append(rr.xi_o_dot)
        rates_f.append(rr.xi_f_dot)
        Jcoms.append(Jc)
        extra[name] = dict(kin=kin, J=J, w_f=w_f, so=so, sf=sf, U_o=Uo, U_f=Uf, rolling=rr, r_o=r_o)
    G = spatial.grasp_map(U_o)
    gram = grasp_gram(g, G)
    xi_o = [s for c in st.xi_o for s in c]
    xi_o_dot = [e for r in rates_o for e in r]
    Gdot = grasp_map_rate(g, G, st.Q, Q_dot, xi_o, xi_o_dot)
    X = sympy.Matrix([*st.v, *st.omega])
    qdot = sympy.Matrix([s for f in st.qd for s in f])
    b = velocity_product_term(g, omega, bterms)
    with g.stage("object inertia in the base frame I_w = R_o I R_o^T (ERRATA E8)"):
        I_w = rotated_inertia(g, R_o, obj_inertia, "Iw_o")
    M_o = object_mass_matrix(obj_mass, I_w)
    h_o = object_bias(gyroscopic_torque(g, omega, I_w, "o"))
    F_g = object_gravity_wrench(obj_mass, gravity)
    xi_dot = sympy.Matrix([*xi_o_dot, *(e for r in rates_f for e in r)])
    return SpatialHandTerms(G, gram, Gdot, blocks, invs, dots, Ms, Ns, M_o, I_w, h_o, F_g, b, X, qdot, R_o,
                            Q_dot, inward, xi_dot, sympy.Matrix.vstack(*res), Vs, Ts, Jcoms, extra)


# == the control law (ERRATA E8) =================================================================
@dataclass(frozen=True)
class PoseErrors:
    e_p: sympy.Matrix  # p_d - p
    e_v: sympy.Matrix  # v_d - v
    e_w: sympy.Matrix  # omega_d - omega
    e_R: sympy.Matrix  # (R_d R^T - R R_d^T)^vee / 2


def pose_errors(g: Graph, p, Q, v, omega, p_d, Q_d, v_d, omega_d) -> PoseErrors:
    """e_p = p_d - p, e_v = v_d - v, e_w = omega_d - omega and the geometric orientation error
    e_R = (R_d R_o^T - R_o R_d^T)^vee / 2 (ERRATA E8), from the quaternions
    (``space.orientation_error_of_quaternions``), all base frame; staged ``e_p``, ``e_v``, ``e_w``,
    ``eR_o``.  Example: p = p_d, Q = (1, 0, 0, 0), Q_d the turn by phi about z: e_p = 0,
    e_R = (0, 0, sin phi)."""
    with g.stage("object errors e_p = p_d - p, e_v = v_d - v, e_w = omega_d - omega (ERRATA E8)"):
        e_p = g.let_matrix("e_p", as_vector(p_d) - as_vector(p))
        e_v = g.let_matrix("e_v", as_vector(v_d) - as_vector(v))
        e_w = g.let_matrix("e_w", as_vector(omega_d) - as_vector(omega))
    e_R = space.orientation_error_of_quaternions(g, Q_d, Q, "o")
    return PoseErrors(e_p, e_v, e_w, e_R)


def commanded_acceleration(g: Graph, e: PoseErrors, a_d, alpha_d, kp, kv) -> sympy.Matrix:
    """(a, alpha) = (a_d + kv e_v + kp e_p, alpha_d + kv e_w + kp e_R) (ERRATA E8): the object
    acceleration the law commands (6x1), staged ``acc_cmd``.
    Example: zero errors: (a_d, alpha_d)."""
    with g.stage("commanded a = a_d + kv e_v + kp e_p, alpha = alpha_d + kv e_w + kp e_R (ERRATA E8)"):
        a = as_vector(a_d) + kv * e.e_v + kp * e.e_p
        al = as_vector(alpha_d) + kv * e.e_w + kp * e.e_R
        return g.let_matrix("acc_cmd", sympy.Matrix.vstack(a, al))


def object_wrench_command(g: Graph, h: SpatialHandTerms, A: sympy.Matrix) -> sympy.Matrix:
    """W = M_o (a, alpha) + (0, omega x I_w omega) - (m g, 0): the net contact wrench that gives the
    object the acceleration A (ERRATA E8), staged ``Wo``.  Example: an object at rest (A = 0,
    omega = 0) under gravity: W = (-m g, 0), the fingers carry its weight."""
    with g.stage("object wrench W = M_o (a, alpha) + (0, omega x I omega) - (m g, 0) (ERRATA E8)"):
        return g.let_matrix("Wo", h.M_o * A + h.h_o - h.F_g)


def contact_force_command(g: Graph, h: SpatialHandTerms, W: sympy.Matrix, f_N) -> tuple[sympy.Matrix, sympy.Matrix]:
    """(f_c, f_N) with f_c = G^+ W + f_N (CHS 4.3, ERRATA E8): the least-norm contact forces
    producing W plus the internal force (G f_N = 0); G^+ by one solve (``apply_grasp_pinv``).
    ``f_N`` is a vector or a function of f_A = G^+ W (the optimal internal force).  Staged ``fA``,
    ``fc``.  Example: the three symmetric contacts of ``grasp_gram``, W = (F, 0), f_N = 0: F/3 each."""
    f_A = apply_grasp_pinv(g, h.G, h.gram, W, "fA")
    if callable(f_N):
        f_N = f_N(f_A)
    with g.stage("contact forces f_c = G^+ W + f_N (CHS 4.3, ERRATA E8)"):
        return g.let_matrix("fc", f_A + f_N), f_N


def joint_acceleration_command(g: Graph, h: SpatialHandTerms, A: sympy.Matrix) -> sympy.Matrix:
    """qdd_d = Jbar^-1 (G^T (a, alpha) + b) (CHS 4.10, ERRATA E8): the joint accelerations that
    realise A under the rolling constraint, block by block; staged ``qdd_d``.  Example: hand and
    object at rest, A = 0: qdd_d = 0."""
    with g.stage("joint accelerations qdd_d = Jbar^-1 (G^T (a, alpha) + b) (CHS 4.10)"):
        rhs = g.let_matrix("Gta_b", h.G.T * A + h.b)
        out, k = [], 0
        for Ji in h.Jbar_inv_blocks:
            out.append(Ji * rhs[k:k + Ji.cols, 0])
            k += Ji.cols
        return g.let_matrix("qdd_d", sympy.Matrix.vstack(*out))


def control_torque(g: Graph, h: SpatialHandTerms, qdd_d: sympy.Matrix, f_c: sympy.Matrix) -> sympy.Matrix:
    """tau = M qdd_d + N + Jbar^T f_c (ERRATA E8; the staged form of the corrected CHS 4.12),
    block by block; staged ``tau_cmd``.  Example: at rest without gravity, qdd_d = 0 and f_c = 0:
    tau = 0."""
    with g.stage("tau = M qdd_d + N + Jbar^T f_c (ERRATA E8)"):
        out, k = [], 0
        for Mi, Ni, Jb in zip(h.M_blocks, h.N_blocks, h.Jbar_blocks):
            n = Mi.rows
            out.append(Mi * qdd_d[k:k + n, 0] + Ni + Jb.T * f_c[3 * len(out):3 * len(out) + 3, 0])
            k += n
        return g.let_matrix("tau_cmd", sympy.Matrix.vstack(*out))


@dataclass(frozen=True)
class ControlLaw:
    errors: PoseErrors
    A: sympy.Matrix  # (a, alpha)
    W: sympy.Matrix  # M_o A + h_o - F_g
    f_N: sympy.Matrix
    f_c: sympy.Matrix
    qdd_d: sympy.Matrix
    tau: sympy.Matrix


def control_law(g: Graph, h: SpatialHandTerms, st: SpatialState, ref: SpatialReference, kp, kv,
                f_N) -> ControlLaw:
    """The spatial computed-torque law (ERRATA E8):

        e_p, e_v, e_w, e_R = 1/2 (R_d R^T - R R_d^T)^vee;  a = a_d + kv e_v + kp e_p,
        alpha = alpha_d + kv e_w + kp e_R;  qdd_d = Jbar^-1 (G^T (a, alpha) + b);
        f_c = G^+ (M_o (a, alpha) + (0, omega x I omega) - (m g, 0)) + f_N;
        tau = M qdd_d + N + Jbar^T f_c,

    which gives v_dot = a and omega_dot = alpha exactly.  Inputs: the shared terms, the state and
    reference symbols, the gains, the internal force f_N (``heuristic_internal_force``, zeros, or a
    function of f_A = G^+ W such as ``internal.optimal_internal_force``).
    Output: ``ControlLaw``.  Example: hand and object at rest at the desired pose, a_d = alpha_d = 0,
    no gravity, f_N = 0: tau = 0; with gravity, tau = Jbar^T G^+ (-m g, 0) + the fingers' gravity
    torques."""
    e = pose_errors(g, st.p, st.Q, st.v, st.omega, ref.p_d, ref.Q_d, ref.v_d, ref.omega_d)
    A = commanded_acceleration(g, e, ref.a_d, ref.alpha_d, kp, kv)
    W = object_wrench_command(g, h, A)
    f_c, f_N = contact_force_command(g, h, W, f_N)
    qdd_d = joint_acceleration_command(g, h, A)
    tau = control_torque(g, h, qdd_d, f_c)
    return ControlLaw(e, A, W, f_N, f_c, qdd_d, tau)


# == forward dynamics of the plant ================================================================
@dataclass(frozen=True)
class PlantAccelerations:
    Xdot: sympy.Matrix  # (v_dot, omega_dot)
    qdd: sympy.Matrix
    f_c: sympy.Matrix  # contact forces the plant's constraints carry


def forward_dynamics(g: Graph, h: SpatialHandTerms, tau: sympy.Matrix) -> PlantAccelerations:
    """Solve M_o Xdot + h_o = G f_c + F_g (ERRATA E8), M qdd + N = tau - Jbar^T f_c (CHS 4.5) and
    Jbar qdd + Jbardot qdot = G^T Xdot + Gdot^T X (CHS 4.9) for Xdot = (v_dot, omega_dot), qdd,
    f_c.  Eliminating qdd = Jbar^-1 (G^T Xdot + b) and f_c leaves one 6x6 SPD system:

        (M_o + G Mc G^T) Xdot = G gc + F_g - h_o,
        Mc = Jbar^-T M Jbar^-1 (block by block: the fingers' inertia at the contacts),
        gc = Jbar^-T (tau - N - M Jbar^-1 b),

    solved by ``linalg.spd6_factor`` (SINGULAR_DYNAMICS); then qdd and f_c = gc - Mc G^T Xdot.
    Inputs: the shared terms, tau (NQ symbols or expressions).  Output: ``PlantAccelerations``.
    Example: tau from ``control_law`` gives Xdot = (a, alpha) and f_c = the commanded forces
    (ERRATA E8; tests/test_spatial_dynamics.py)."""
    tau = sympy.Matrix(tau)
    with g.stage("Mc_i = Jbar_i^-T M_i Jbar_i^-1, gc_i = Jbar_i^-T (tau_i - N_i - M_i Jbar_i^-1 b_i)"):
        Mcs, gcs, k, c = [], [], 0, 0
        for i, (Mi, Ni, Ji) in enumerate(zip(h.M_blocks, h.N_blocks, h.Jbar_inv_blocks)):
            n, m = Mi.rows, Ji.cols
            Mcs.append(symmetric(g, Ji.T * Mi * Ji, f"Mc_{i}"))
            u = g.let_matrix(f"Jib_{i}", Ji * h.b[c:c + m, 0])
            gcs.append(g.let_matrix(f"gc_{i}", Ji.T * (tau[k:k + n, 0] - Ni - Mi * u)))
            k, c = k + n, c + m
        Mc, gc = block_diag(Mcs), sympy.Matrix.vstack(*gcs)
    with g.stage("M_o + G Mc G^T (6x6, symmetric)"):
        A = symmetric(g, h.M_o + h.G * Mc * h.G.T, "Aeff")
        rhs = g.let_matrix("rhs_dyn", h.G * gc + h.F_g - h.h_o)
    F = spd6_factor(g, A, "Aeff", SINGULAR_DYNAMICS, "det(M_o + G Mc G^T)")
    Xd = spd6_solve(g, F, rhs, "Xdd")
    with g.stage("qdd = Jbar^-1 (G^T Xdot + b) (CHS 4.10); f_c = gc - Mc G^T Xdot"):
        GtX = g.let_matrix("GtXacc", h.G.T * Xd)
        out, c = [], 0
        for Ji in h.Jbar_inv_blocks:
            m = Ji.cols
            out.append(Ji * (GtX[c:c + m, 0] + h.b[c:c + m, 0]))
            c += m
        qdd = g.let_matrix("qdd", sympy.Matrix.vstack(*out))
        fc = g.let_matrix("fc_plant", gc - Mc * GtX)
    return PlantAccelerations(Xd, qdd, fc)


# == grasp quality (CHS 3.12-3.13) ===============================================================
def grasp_quality(g: Graph, h: SpatialHandTerms) -> sympy.Matrix:
    """[sigma_min, sigma_max] of G Jbar^-T (6 x 3m) -- the manipulability and force-closure indices
    of CHS 3.12-3.13 -- and the 2-norm condition number of the whole Jbar:

        S = (G Jbar^-T)(G Jbar^-T)^T (6 x 6),  sigma = sqrt(eigenvalues of S) by Jacobi sweeps
        (``linalg.symmetric_eigenvalues_jacobi``);  cond(Jbar) = max_i sigma_max(Jbar_i) /
        min_i sigma_min(Jbar_i) over the 3x3 blocks, from the closed-form eigenvalues of Jbar_i^T Jbar_i
        (``grasp.symmetric3_eigenvalues``).

    Staged ``sigma_min_GJiT``, ``sigma_max_GJiT``, ``cond_Jbar``.  Example: three fingers with
    Jbar_i = I holding a sphere r on its equator: S = G G^T = diag(3/2, 3/2, 3, 3r^2, 3r^2, ...)."""
    from .grasp import symmetric3_eigenvalues

    with g.stage("G Jbar^-T and its Gram matrix (CHS 3.12-3.13)"):
        H = g.let_matrix("GJiT", h.G * h.Jbar_inv.T)
        S = symmetric(g, H * H.T, "GJS")
    lam = symmetric_eigenvalues_jacobi(g, S, "GJS")
    smax, smin = [], []
    for i, B in enumerate(h.Jbar_blocks):
        with g.stage(f"Jbar_{i}^T Jbar_{i} for cond(Jbar)"):
            BtB = symmetric(g, B.T * B, f"JtJ_{i}")
        lmax, lmin = symmetric3_eigenvalues(g, BtB, f"JtJ_{i}")
        smax.append(sympy.sqrt(sympy.Max(0, lmax)))
        smin.append(sympy.sqrt(sympy.Max(0, lmin)))
    with g.stage("singular values and cond(Jbar)"):
        return sympy.Matrix([g.let("sigma_min_GJiT", sympy.sqrt(sympy.Max(0, sympy.Min(*lam)))),
                             g.let("sigma_max_GJiT", sympy.sqrt(sympy.Max(0, *lam))),
                             g.let("cond_Jbar", sympy.Max(*smax) / sympy.Min(*smin))])
