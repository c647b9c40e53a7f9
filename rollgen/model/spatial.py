"""The spatial symbolic core: finger kinematics and Jacobian (CHS 3.7), the U matrices (CHS 2.5),
J-bar_i (CHS 3.8), the grasp map (CHS 3.1), the rolling rates (CHS 2.12 in the closed form of
ERRATA E7) and the contact residual (CHS 2.6, 2.10).

Every function works on plain SymPy inputs (symbols, constant vectors, matrices) and stages its
results in a ``Graph``, so the spec loader meets it through a thin adapter and ``Graph.d`` /
``Graph.rate`` can differentiate everything later (G_dot, J-bar_dot, dynamics).  Frames and
signs: see ``space`` (rotations map body to base coordinates, base-frame angular velocities)
and ``surface`` (outward normals n = c_u x c_v / |c_u x c_v|).

A finger is a URDF-style chain.  Joint k has an origin (xyz, rpy): the fixed transform from the
previous link's frame (the finger's base frame for the first joint) to the joint frame; a unit
axis in the joint frame; and a kind: "revolute" (the link frame is the joint frame turned by
q_k about the axis) or "prismatic" (moved by q_k along it).  Each link has its centre of mass
at a point of its own frame; the fingertip frame is a fixed mount (xyz, rpy) on the last link.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import sympy

from . import contact, grasp
from .graph import Graph
from .linalg import inverse_2x2
from .space import (RigidFrame, as_vector, compose, cross, frame_from_xyz_rpy, hat, identity_frame,
                    rotate_vector, rotation_about_axis, stage_matrix, transform_point, unit_axis)
from .surface import DEGENERATE_CHART, SurfaceAt

DEGENERATE_ROLLING = "DEGENERATE_ROLLING"


class ChainJoint(NamedTuple):
    """One joint of a URDF-style chain: kind ("revolute" | "prismatic"), origin xyz and rpy
    (relative to the previous link frame), axis (unit, joint frame).  Plain tuples
    (kind, xyz, rpy, axis) are accepted wherever a ChainJoint is."""

    kind: str
    xyz: Sequence
    rpy: Sequence
    axis: Sequence


@dataclass(frozen=True)
class SpatialFingerKinematics:
    """Frames of one spatial finger (base-frame coordinates, Graph symbols)."""

    kinds: tuple[str, ...]
    joint_points: tuple[sympy.Matrix, ...]  # origin of each joint frame (a point on its axis)
    joint_axes: tuple[sympy.Matrix, ...]  # each joint's unit axis, base frame
    links: tuple[RigidFrame, ...]  # each link frame (joint frame after the joint's motion)
    coms: tuple[RigidFrame, ...]  # each link's centre-of-mass frame (link orientation)
    tip: RigidFrame  # the fingertip frame C_f
    chain: tuple[sympy.Matrix, ...]  # base, the joint origins, the tip origin (for drawing)


# -- (a) forward kinematics -------------------------------------------------------------------
def finger_forward_kinematics(
    g: Graph, joints: Sequence, q: Sequence[sympy.Symbol], com_xyz: Sequence, mount_xyz, mount_rpy,
    name: str, base: RigidFrame | None = None,
) -> SpatialFingerKinematics:
    """Forward kinematics of a URDF-style joint chain (CHS 3.7, the map whose derivative is J_i).

    Inputs: ``joints`` (ChainJoint or (kind, xyz, rpy, axis) per joint, constants), the joint
    symbols ``q``, each link's centre of mass ``com_xyz`` (in its link frame), the fingertip
    mount (xyz, rpy) on the last link, a name, and the finger's ``base`` frame (default: the
    base frame itself; a URDF chain may equally put the base pose in the first joint's origin).

    Per joint k: joint frame J_k = L_(k-1) * (xyz_k, rpy_k); revolute: L_k = J_k * (Rot(a_k, q_k),
    0) with Rot by Rodrigues on the placeholders s_q, c_q (``Graph.sincos``, once per angle);
    prismatic: L_k = J_k * (I, a_k q_k).  The constant origin rotation is multiplied into the
    joint's own rotation first (entries linear in s_q, c_q), then into the chain.  Output:
    ``SpatialFingerKinematics`` with the joint points and base-frame axes the Jacobian uses.

    Example (a Salisbury-type finger: abduction about z, two joints about y, links along z;
    base at the origin, unyawed, proximal length l1, tip at l2 on the distal link): the tip is at
    (c1 (l1 s2 + l2 s23), s1 (l1 s2 + l2 s23), l1 c2 + l2 c23)."""
    with g.stage(f"forward kinematics of finger {name} (CHS 3.7)"):
        return _chain(g, joints, list(q), com_xyz, mount_xyz, mount_rpy, name, base or identity_frame())


def _chain(g, joints, q, com_xyz, mount_xyz, mount_rpy, name, base):
    if len(joints) != len(q) or len(com_xyz) != len(q):
        raise ValueError(f"finger {name}: {len(joints)} joints, {len(q)} joint symbols and {len(com_xyz)} "
                         "centres of mass must agree")
    frame = base
    points, axes, links, coms, kinds, chain = [], [], [], [], [], [base.p]
    for k, (joint, qk) in enumerate(zip(joints, q), start=1):
        kind, xyz, rpy, axis = joint
        if kind not in ("revolute", "prismatic"):
            raise ValueError(f"finger {name} joint {k}: unknown kind {kind!r}")
        origin = frame_from_xyz_rpy(xyz, rpy, g, f"origin_{name}_{k}")
        a = unit_axis(axis)
        p_joint = transform_point(g, frame, origin.p, f"pj_{name}_{k}")
        a_base = rotate_vector(g, frame.R, origin.R * a, f"a_{name}_{k}")
        if kind == "revolute":
            s, c = g.sincos(qk.name, qk)
            local = stage_matrix(g, f"Rl_{name}_{k}", origin.R * rotation_about_axis(a, s, c))
            frame = compose(g, frame, RigidFrame(local, origin.p), f"{name}_{k}")
        else:
            frame = compose(g, frame, RigidFrame(origin.R, origin.p + origin.R * a * qk), f"{name}_{k}")
        points.append(p_joint)
        axes.append(a_base)
        links.append(frame)
        kinds.append(kind)
        chain.append(p_joint)
        coms.append(RigidFrame(frame.R, transform_point(g, frame, as_vector(com_xyz[k - 1]), f"pcom_{name}_{k}")))
    tip = compose(g, frame, frame_from_xyz_rpy(mount_xyz, mount_rpy, g, f"mount_{name}"), f"{name}_f")
    chain.append(tip.p)
    return SpatialFingerKinematics(tuple(kinds), tuple(points), tuple(axes), tuple(links), tuple(coms), tip,
                                   tuple(chain))


# -- (b) Jacobians ----------------------------------------------------------------------------
def point_jacobian(g: Graph, kin: SpatialFingerKinematics, point: sympy.Matrix, nlinks: int, name: str) -> sympy.Matrix:
    """Geometric Jacobian (6 x n) of a frame rigid on link ``nlinks`` (1-based) with origin
    ``point``: rows (v, omega), base frame, built from the joint axes and points (not by
    differentiating).  Column k <= nlinks: revolute [a_k x (point - p_k); a_k], prismatic
    [a_k; 0]; columns of later joints are zero.

    Example: a single revolute joint about z at the origin and a point (l, 0, 0): column
    (0, l, 0, 0, 0, 1)."""
    n = len(kin.kinds)
    cols = []
    for k in range(n):
        if k >= nlinks:
            cols.append(sympy.zeros(6, 1))
            continue
        a = kin.joint_axes[k]
        if kin.kinds[k] == "revolute":
            d = stage_matrix(g, f"d_{name}_{k + 1}", point - kin.joint_points[k])
            v = stage_matrix(g, f"axd_{name}_{k + 1}", cross(a, d))
            cols.append(sympy.Matrix.vstack(v, a))
        else:
            cols.append(sympy.Matrix.vstack(a, sympy.zeros(3, 1)))
    return sympy.Matrix.hstack(*cols)


def finger_jacobian(g: Graph, kin: SpatialFingerKinematics, name: str) -> sympy.Matrix:
    """J_i(q_i) (6 x n_i): (v_f, omega_f) = J_i qdot_i for the fingertip frame -- the velocity of
    its origin and its base-frame angular velocity (CHS 3.7 in space).  See ``point_jacobian``.

    Example (the Salisbury-type finger of ``finger_forward_kinematics``): the angular rows
    are (0, 0, 1), (-s1, c1, 0), (-s1, c1, 0) by columns."""
    with g.stage(f"finger Jacobian J_{name}: (v_f, omega_f) = J qdot from the joint axes (CHS 3.7)"):
        J = point_jacobian(g, kin, kin.tip.p, len(kin.kinds), name)
        return stage_matrix(g, f"J_{name}", J)


def link_jacobian(g: Graph, kin: SpatialFingerKinematics, k: int, name: str) -> sympy.Matrix:
    """Jacobian (6 x n) of link k's centre-of-mass frame (1-based k): (v_com, omega_link) = J qdot,
    columns of joints after k zero (``point_jacobian``); for the finger inertia
    M_i = sum_k m_k Jv^T Jv + Jw^T (R_k I_k R_k^T) Jw (CHS 4.4, next step).
    Example: link 1 of the Salisbury-type finger (centre at the abduction joint): the v rows
    are zero and the omega rows (0, 0, 1), 0, 0 by columns."""
    with g.stage(f"Jacobian of link {k} of finger {name} (centre of mass)"):
        return stage_matrix(g, f"Jcom_{name}_{k}", point_jacobian(g, kin, kin.coms[k - 1].p, k, f"com{k}_{name}"))


def frame_twist(g: Graph, J: sympy.Matrix, qdot: Sequence, name: str) -> tuple[sympy.Matrix, sympy.Matrix]:
    """(v_f, omega_f) = J qdot (CHS 3.7), staged as ``vf_<name>``, ``wf_<name>`` (3x1 each).
    Example: the single z joint above, qdot = 2: v = (0, 2 l, 0), omega = (0, 0, 2)."""
    with g.stage(f"fingertip twist (v_f, omega_f) = J_{name} qdot (CHS 3.7)"):
        t = J * as_vector(qdot)
        return stage_matrix(g, f"vf_{name}", t[0:3, 0]), stage_matrix(g, f"wf_{name}", t[3:6, 0])


def frame_bias_acceleration(g: Graph, kin: SpatialFingerKinematics, qdot: Sequence, v_tip: sympy.Matrix,
                            name: str) -> tuple[sympy.Matrix, sympy.Matrix]:
    """Jdot_i qdot_i of the fingertip frame: its origin's and its angular acceleration when
    qddot = 0 (the velocity-product part of the time derivative of CHS 3.7), by the joint
    recursion instead of differentiating J.  A joint axis a_k turns with the links before it,
    a_k_dot = w_(k-1) x a_k (w_(k-1) = sum of a_j qdot_j over the revolute joints j < k), and its
    point p_k moves with u_k = sum_(j<k) (revolute: a_j x (p_k - p_j); prismatic: a_j) qdot_j, so

        revolute k:  alpha += a_k_dot qdot_k,  a += (a_k_dot x (p_t - p_k) + a_k x (v_t - u_k)) qdot_k
        prismatic k: a += a_k_dot qdot_k

    with p_t, v_t the tip origin and its velocity.  Staged ``abias_<name>``, ``wbias_<name>``.
    Example: one revolute joint about z at the origin, tip at (l, 0, 0), qdot = w: a = (-l w^2, 0,
    0) (the centripetal acceleration), alpha = 0."""
    with g.stage(f"fingertip bias acceleration Jdot_{name} qdot (CHS 3.7, differentiated)"):
        qd = list(qdot)
        acc, alpha = sympy.zeros(3, 1), sympy.zeros(3, 1)
        w = sympy.zeros(3, 1)
        for k, kind in enumerate(kin.kinds):
            a, pk = kin.joint_axes[k], kin.joint_points[k]
            u = sympy.zeros(3, 1)
            for j in range(k):
                aj = kin.joint_axes[j]
                u += (cross(aj, pk - kin.joint_points[j]) if kin.kinds[j] == "revolute" else aj) * qd[j]
            a_dot = stage_matrix(g, f"adot_{name}_{k + 1}", cross(w, a))
            if kind == "revolute":
                alpha += a_dot * qd[k]
                acc += (cross(a_dot, kin.tip.p - pk) + cross(a, v_tip - u)) * qd[k]
                w = w + a * qd[k]
            else:
                acc += a_dot * qd[k]
        return stage_matrix(g, f"abias_{name}", acc), stage_matrix(g, f"wbias_{name}", alpha)


# -- (c)-(e) U, J-bar, G ----------------------------------------------------------------------
def contact_offset(g: Graph, R: sympy.Matrix, s: SurfaceAt, name: str) -> sympy.Matrix:
    """r = R c(xi): the contact point from the body origin in base-frame orientation (the R c
    of CHS 2.5), staged.  Example: R = I on a sphere r at (0, 0): (r, 0, 0)."""
    with g.stage("R c: contact point from the body origin, base orientation (CHS 2.5)"):
        return rotate_vector(g, R, s.point, name)


def U_matrix(r: sympy.Matrix) -> sympy.Matrix:
    """U = [I | -(r x)] (3 x 6, CHS 2.5) for r = R c, the contact point relative to the body
    origin in base-frame orientation: U (v, omega) = v + omega x r is the velocity of the body's
    material point at the contact.
    Example: r = (1, 0, 0): U (v, omega) = v + (0, omega_z, -omega_y)."""
    return sympy.Matrix.hstack(sympy.eye(3), -hat(r))


def hand_jacobian_block(g: Graph, U_f: sympy.Matrix, J_i: sympy.Matrix, name: str) -> sympy.Matrix:
    """J-bar_i = U_fi J_i (3 x 3 for a 3-joint finger, CHS 3.8): joint rates -> velocity of the
    fingertip's material point at the contact; each column is v_k + omega_k x R_f c_f.
    (The planar ``contact.hand_jacobian_block``, which is dimension-free.)
    Example: one z joint at the origin, tip frame at (l, 0, 0), contact at the tip origin:
    column (0, l, 0)."""
    return contact.hand_jacobian_block(g, U_f, J_i, name)


def grasp_map(U_o: Sequence[sympy.Matrix]) -> sympy.Matrix:
    """G = [U_o1^T ... U_om^T] (6 x 3m, CHS 3.1): contact forces (base frame, finger on object)
    -> the wrench on the object at its centre, rows force then moment r_i x f_i (CHS 3.2).
    (The planar ``grasp.grasp_map``, which is dimension-free.)
    Example: a sphere r with R_o = I touched at (r, 0, 0): the block [I; hat((r, 0, 0))]."""
    return grasp.grasp_map(list(U_o))


# -- (f) rolling ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SurfaceFrame:
    """A surface at a contact, in base-frame orientation: T = R dc/dxi, N = R dn/dxi (3x2) and
    the normal R n (3x1)."""

    T: sympy.Matrix
    N: sympy.Matrix
    n: sympy.Matrix


def surface_in_base(g: Graph, R: sympy.Matrix, s: SurfaceAt, name: str) -> SurfaceFrame:
    """T = R [c_u | c_v], N = R [n_u | n_v] and R n (ERRATA E7), staged as ``T_<name>``,
    ``Nb_<name>``, ``nb_<name>``.  Example: R = I on a sphere r: T = [c_u | c_v], N = T / r."""
    with g.stage(f"tangent basis and normal derivatives of {name}, base orientation (ERRATA E7)"):
        T = stage_matrix(g, f"T_{name}", R * s.tangents)
        N = stage_matrix(g, f"Nb_{name}", R * s.normal_derivatives)
        n = stage_matrix(g, f"nb_{name}", R * s.normal)
        return SurfaceFrame(T, N, n)


@dataclass(frozen=True)
class RollingRates:
    """The contact-parameter rates of one rolling contact (ERRATA E7) and the matrices on the way."""

    xi_o_dot: sympy.Matrix  # (2x1) (u_o, v_o)_dot
    xi_f_dot: sympy.Matrix  # (2x1) (u_f, v_f)_dot
    A: sympy.Matrix  # xi_f_dot = A xi_o_dot
    K: sympy.Matrix  # T_o^T (N_o + N_f A), the rolling matrix
    obj: SurfaceFrame
    tip: SurfaceFrame


def rolling_rates(
    g: Graph, R_o: sympy.Matrix, so: SurfaceAt, R_f: sympy.Matrix, sf: SurfaceAt, omega_o, omega_f, name: str
) -> RollingRates:
    """Contact-parameter rates of a rolling contact in space (CHS 2.12 in the closed form of
    ERRATA E7, Montana's contact equations for any regular parameters).  With the base-frame
    tangent bases T_o = R_o dc_o/dxi_o, T_f = R_f dc_f/dxi_f, normal derivatives
    N_o = R_o dn_o/dxi_o, N_f = R_f dn_f/dxi_f and the normal n = R_o n_o:

        A        = (T_o^T T_f)^-1 T_o^T T_o                         (CHS 2.9 projected)
        K        = T_o^T N_o + T_o^T N_f A                          (the rolling matrix)
        xi_o_dot = K^-1 T_o^T ((omega_f - omega_o) x n)              (CHS 2.11 projected)
        xi_f_dot = A xi_o_dot

    Both 2x2 inverses are closed-form with one reciprocal of a guarded determinant:
    T_o^T T_f (DEGENERATE_CHART: singular only where a chart degenerates, its determinant is
    negative on the grasp manifold because n_f = -n, so the test is on |det|, scale-free as in
    ``linalg.inverse_2x2``), and K (DEGENERATE_ROLLING, a sign test like the planar
    kappa_o + kappa_f > 0: on the grasp manifold K = II_o + A^T II_f A with II the second
    fundamental forms c_i . n_j, the relative curvature, positive definite when the contact is
    strictly convex relative to each other; so det K > tol (|P|_F^2 + |Q|_F^2) / 2 and
    tr K > tol (|tr P| + |tr Q|) with P = T_o^T N_o, Q = T_o^T N_f A: det K = 0 leaves the rates
    undetermined (conforming surfaces), det K < 0 or tr K < 0 means the fingertip crosses the
    object beside the contact).

    Inputs: R_o, R_f (3x3), the surfaces at the contact, omega_o, omega_f (3, base frame).
    Output: ``RollingRates``.
    Example: spheres r_o, r_f: T_o xi_o_dot = T_f xi_f_dot = r_o r_f / (r_o + r_f)
    (omega_f - omega_o) x n -- the contact point moves over each sphere at the angular rate
    r_other / (r_o + r_f) |(omega_f - omega_o)_tangential|."""
    with g.stage(f"rolling at contact {name}: contact parameter rates (ERRATA E7, CHS 2.12)"):
        o = surface_in_base(g, R_o, so, f"o_{name}")
        f = surface_in_base(g, R_f, sf, f"f_{name}")
        B = stage_matrix(g, f"ToTf_{name}", o.T.T * f.T)
        Goo = stage_matrix(g, f"ToTo_{name}", o.T.T * o.T)
        Binv = inverse_2x2(g, B, f"ToTf_{name}", DEGENERATE_CHART, f"det(T_o^T T_f) at contact {name}")
        A = stage_matrix(g, f"Aroll_{name}", Binv * Goo)
        P = stage_matrix(g, f"IIo_{name}", o.T.T * o.N)
        NfA = stage_matrix(g, f"NfA_{name}", f.N * A)
        Qm = stage_matrix(g, f"IIf_{name}", o.T.T * NfA)
        K = stage_matrix(g, f"Kroll_{name}", P + Qm)
        Kinv = _rolling_inverse(g, K, P, Qm, name)
        w = stage_matrix(g, f"wrel_{name}", as_vector(omega_f) - as_vector(omega_o))
        wxn = stage_matrix(g, f"wxn_{name}", cross(w, o.n))
        rhs = stage_matrix(g, f"rroll_{name}", o.T.T * wxn)
        xo = stage_matrix(g, f"xidot_o_{name}", Kinv * rhs)
        xf = stage_matrix(g, f"xidot_f_{name}", A * xo)
        return RollingRates(xo, xf, A, K, o, f)


def _rolling_inverse(g: Graph, K: sympy.Matrix, P: sympy.Matrix, Q: sympy.Matrix, name: str) -> sympy.Matrix:
    """K^-1 = adj(K) / det K with the sign guards of ``rolling_rates`` (one reciprocal)."""
    a, b, c, d = K[0, 0], K[0, 1], K[1, 0], K[1, 1]
    det = g.let(f"det_Kroll_{name}", a * d - b * c, own=True)
    fro = sum((e * e for e in (*P, *Q)), sympy.Integer(0))
    g.guard(det, fro / 2, DEGENERATE_ROLLING,
            f"det of the rolling matrix T_o^T (N_o + N_f A) > 0 at contact {name}", positive=True)
    tr = g.let(f"tr_Kroll_{name}", a + d, own=True)
    g.guard(tr, sympy.Abs(P[0, 0] + P[1, 1]) + sympy.Abs(Q[0, 0] + Q[1, 1]), DEGENERATE_ROLLING,
            f"trace of the rolling matrix > 0 at contact {name} (relative curvature positive)", positive=True)
    g.companions.setdefault(det, []).append(tr)  # no output uses the trace: check it wherever det is computed
    idet = g.let(f"idet_Kroll_{name}", 1 / det)
    return stage_matrix(g, f"inv_Kroll_{name}", sympy.Matrix([[d * idet, -b * idet], [-c * idet, a * idet]]))


# -- (g) contact residual ---------------------------------------------------------------------
def contact_residual(
    g: Graph, obj: RigidFrame, so: SurfaceAt, tip: RigidFrame, sf: SurfaceAt, name: str
) -> sympy.Matrix:
    """Residual of the contact constraints at one contact (6x1), zero exactly on the grasp
    manifold: the contact points coincide, p_o - p_f with p = x + R c(xi) (CHS 2.6), and the
    outward unit normals are opposite, R_o n_o + R_f n_f (CHS 2.10); base frame.  (Stacked by
    the planar ``contact.contact_residual``, which is dimension-free.)
    Example: two unit spheres centred at (0, 0, 0) and (2, 0, 0), R = I, touching at
    xi_o = (0, 0), xi_f = (pi, 0): the residual is 0."""
    with g.stage(f"contact {name}: points x + R c (CHS 2.6) and normals R n (CHS 2.10)"):
        p_o = transform_point(g, obj, so.point, f"pc_o_{name}")
        p_f = transform_point(g, tip, sf.point, f"pc_f_{name}")
        n_o = rotate_vector(g, obj.R, so.normal, f"nb_o_{name}")
        n_f = rotate_vector(g, tip.R, sf.normal, f"nb_f_{name}")
        return stage_matrix(g, f"res_{name}", contact.contact_residual(p_o, n_o, p_f, n_f))
