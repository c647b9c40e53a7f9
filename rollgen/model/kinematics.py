"""Finger forward kinematics and the finger Jacobian J_i (CHS 3.7).

A planar frame is kept as its origin p, the cosine and sine of its absolute angle, and the angle
itself.  Rotations compose by the angle-addition formulas on these placeholders, so each joint
angle's sine and cosine is computed once and no sin(q1 + q2) is ever formed.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from ..spec.load import Finger, Link
from .graph import Graph


@dataclass(frozen=True)
class Frame:
    """A planar frame: origin ``p`` (2x1) and rotation R = [[c, -s], [s, c]] of angle ``angle``."""

    p: sympy.Matrix
    c: sympy.Expr
    s: sympy.Expr
    angle: sympy.Expr

    @property
    def R(self) -> sympy.Matrix:
        return sympy.Matrix([[self.c, -self.s], [self.s, self.c]])

    def point(self, local: sympy.Matrix) -> sympy.Matrix:
        """Base coordinates of a point given in this frame (CHS 2.1): p + R local."""
        return self.p + self.R * local


def rotate(g: Graph, frame: Frame, c: sympy.Expr, s: sympy.Expr, dangle: sympy.Expr, name: str) -> Frame:
    """The frame turned by an angle with cosine c and sine s (angle addition)."""
    if c == 1 and s == 0:
        return frame
    cn = g.let(f"c_{name}", frame.c * c - frame.s * s)
    sn = g.let(f"s_{name}", frame.s * c + frame.c * s)
    return Frame(frame.p, cn, sn, frame.angle + dangle)


def translate(g: Graph, frame: Frame, local: sympy.Matrix, name: str) -> Frame:
    """The frame moved by ``local`` (given in the frame's own axes)."""
    if local == sympy.zeros(2, 1):
        return frame
    return Frame(g.let_matrix(f"p_{name}", frame.point(local)), frame.c, frame.s, frame.angle)


def place(g: Graph, frame: Frame, position, angle, tname: str, rname: str) -> Frame:
    """A fixed planar pose on ``frame``: moved by ``position`` (in the frame's axes), then turned
    by ``angle`` -- a joint's origin, a fingertip's mount.  The zero pose is the frame itself."""
    moved = translate(g, frame, sympy.Matrix(position), tname)
    return rotate(g, moved, sympy.cos(angle), sympy.sin(angle), angle, rname)


def body_frame(g: Graph, frame: Frame, com, name: str) -> Frame:
    """The frame of a rigid body's centre of mass at ``com`` (in ``frame``'s axes), with the
    angle of the body it is rigid on (for M_i, CHS 4.4)."""
    return Frame(g.let_matrix(f"pcom_{name}", frame.point(sympy.Matrix(com))), frame.c, frame.s, frame.angle)


@dataclass(frozen=True)
class FingerKinematics:
    """Frames of one finger: each link's centre of mass frame, the fingertip frame C_f and, when
    the fingertip has mass or inertia, its centre of mass frame."""

    link_coms: tuple[Frame, ...]
    tip: Frame
    chain: tuple[sympy.Matrix, ...]  # base, each joint and link end, the tip origin (for drawing)
    tip_com: Frame | None = None

    def bodies(self, finger: Finger) -> tuple[list[Frame], list[Link]]:
        """The finger's rigid bodies for its dynamics (CHS 4.4): each link at its centre of mass,
        then the fingertip body (rigid on the last link) if it has one."""
        frames, links = list(self.link_coms), [j.link for j in finger.joints]
        if self.tip_com is not None:
            frames.append(self.tip_com)
            links.append(finger.tip_body)
        return frames, links


def finger_forward_kinematics(g: Graph, finger: Finger, q: list[sympy.Symbol]) -> FingerKinematics:
    """Forward kinematics of a planar joint chain (CHS 3.7).

    Joint k's frame is its ``origin`` pose on the end of the previous link (the first joint's on
    the base frame; default the identity), so a joint may sit off the link's axis and at a fixed
    angle to it.  Revolute joint k then turns by q_k (the first relative to the base angle); a
    prismatic joint moves by q_k along its axis (in the origin's axes).  Link k then extends
    ``length`` along its x axis; its centre of mass sits at ``com`` in the joint frame.  The
    fingertip frame is the mount pose on the end of the last link; the fingertip body's centre
    of mass sits at its ``com`` in the fingertip frame.

    Example (memo example 1, E4): unit links, base at the origin, tip at the end of link 2:
    p_f = (c1 + c12, s1 + s12), angle q1 + q2."""
    with g.stage(f"forward kinematics of finger {finger.name} (CHS 3.7)"):
        return _chain(g, finger, q)


def _chain(g: Graph, finger: Finger, q: list[sympy.Symbol]) -> FingerKinematics:
    fname = finger.name
    bc, bs = sympy.cos(finger.base_angle), sympy.sin(finger.base_angle)
    frame = Frame(sympy.Matrix(finger.base_position), bc, bs, finger.base_angle)
    coms, chain = [], [frame.p]
    for k, (joint, qk) in enumerate(zip(finger.joints, q), start=1):
        placed = place(g, frame, joint.origin_position, joint.origin_angle, f"{fname}_o{k}", f"{fname}_o{k}")
        if placed.p != frame.p:  # a joint off the previous link's end: draw the bend
            chain.append(placed.p)
        frame = placed
        if joint.kind == "revolute":
            sq, cq = g.sincos(qk.name, qk)
            frame = rotate(g, frame, cq, sq, qk, f"{fname}_{k}")
        else:
            frame = translate(g, frame, sympy.Matrix(joint.axis) * qk, f"{fname}_j{k}")
        link = joint.link
        coms.append(body_frame(g, frame, link.com, f"{fname}_{k}"))
        chain.append(frame.p)
        frame = translate(g, frame, sympy.Matrix([link.length, 0]), f"{fname}_{k}")
        chain.append(frame.p)
    tip = place(g, frame, finger.mount_position, finger.mount_angle, f"{fname}_mount", f"{fname}_f")
    chain.append(tip.p)
    tip_com = None if finger.tip_body is None else body_frame(g, tip, finger.tip_body.com, f"{fname}_tip")
    return FingerKinematics(tuple(coms), tip, tuple(chain), tip_com)


def finger_jacobian(g: Graph, tip: Frame, q: list[sympy.Symbol], name: str) -> sympy.Matrix:
    """J_i(q_i) (3 x n_i): [v_f; omega_f] = J_i qdot_i for the fingertip frame (CHS 3.7).

    Rows: d(p_f)/dq (2 rows) and d(angle_f)/dq.  Example (E4): unit 2-link finger,
    columns (-s1 - s12, c1 + c12, 1) and (-s12, c12, 1)."""
    with g.stage(f"finger Jacobian J_{name} = d(x_f, y_f, theta_f)/dq (CHS 3.7)"):
        rows = [list(tip.p), [tip.angle]]
        J = sympy.Matrix([[g.d(e, qk) for qk in q] for r in rows for e in r])
        return g.let_matrix(f"J_{name}", J)
