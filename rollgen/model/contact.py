"""Contact kinematics: the U matrices (CHS 2.13), J-bar_i (CHS 3.8) and rolling (ERRATA E2)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from ..spec.load import Shape
from . import geometry
from .graph import Graph
from .kinematics import Frame

J2 = sympy.Matrix([[0, -1], [1, 0]])  # planar cross product with the z axis (CHS 2.13)


@dataclass(frozen=True)
class CurveAt:
    """A body curve at one contact parameter xi, as Graph symbols."""

    xi: sympy.Symbol
    point: sympy.Matrix  # c(xi), body frame
    tangent: sympy.Matrix  # c'(xi)
    speed: sympy.Expr  # |c'(xi)|
    inv_speed: sympy.Expr  # 1 / |c'(xi)|
    normal: sympy.Matrix  # outward unit normal, body frame
    curvature: sympy.Expr  # signed curvature kappa(xi)


def curve_at(g: Graph, shape: Shape, xi: sympy.Symbol, name: str) -> CurveAt:
    """Instantiate the curve geometry (``geometry``) at the contact parameter ``xi``.

    sin(xi) and cos(xi) become placeholders computed once; |c'| is computed once and its
    reciprocal once, and the normal and curvature reuse them."""
    with g.stage(f"curve {name}: c, c', |c'|, outward normal, curvature (ERRATA E2)"):
        return _curve_at(g, shape, xi, name)


def _curve_at(g: Graph, shape: Shape, xi: sympy.Symbol, name: str) -> CurveAt:
    s = shape.s
    at = lambda e: sympy.sympify(e).subs(s, xi)  # noqa: E731
    point, tangent = geometry.curve_point(shape), geometry.curve_tangent(shape)
    uses_trig = any(e.has(sympy.sin(s)) or e.has(sympy.cos(s)) for e in (*point, *tangent))
    if uses_trig:
        g.sincos(name, xi)  # registers sin(xi), cos(xi) so later expressions reuse them
    P = g.let_matrix(f"c_{name}", point.applyfunc(at))
    T = g.let_matrix(f"dc_{name}", tangent.applyfunc(at))
    sp2 = g.let(f"sp2_{name}", at(geometry.curve_speed_squared(shape)))
    sp = g.let(f"sp_{name}", sympy.sqrt(sp2))
    isp = g.let(f"isp_{name}", 1 / sp)
    n = g.let_matrix(f"n_{name}", sympy.Matrix([T[1] * isp, -T[0] * isp]))
    kappa = g.let(f"kappa_{name}", at(geometry.curvature_numerator(shape)) * isp * isp * isp)
    return CurveAt(xi, P, T, sp, isp, n, kappa)


def rotated(g: Graph, frame: Frame, v: sympy.Matrix, name: str) -> sympy.Matrix:
    """R v: a body-frame vector in base-frame orientation (the R c of CHS 2.13)."""
    with g.stage("R c: contact point from the body origin, base orientation (CHS 2.13)"):
        return g.let_matrix(name, frame.R * v)


def U_matrix(r: sympy.Matrix) -> sympy.Matrix:
    """U = [I | J R c] (2 x 3) with r = R c the contact point relative to the body origin in
    base-frame orientation (CHS 2.13, docs/interface.md §1.3).  U [v; omega] is the velocity of the
    body's material point at the contact."""
    Jr = J2 * r
    return sympy.Matrix([[1, 0, Jr[0]], [0, 1, Jr[1]]])


def hand_jacobian_block(g: Graph, U_f: sympy.Matrix, J_i: sympy.Matrix, name: str) -> sympy.Matrix:
    """J-bar_i = U_fi J_i (2 x n_i): joint rates -> velocity of the fingertip's material point
    at the contact (CHS 3.8)."""
    with g.stage(f"J-bar_{name} = U_f J_{name} (CHS 3.8)"):
        return g.let_matrix(f"Jbar_{name}", U_f * J_i)


def rolling_rates(
    g: Graph, obj: CurveAt, tip: CurveAt, omega_o: sympy.Expr, omega_f: sympy.Expr, name: str
) -> tuple[sympy.Expr, sympy.Expr]:
    """Contact-point rates of a rolling contact with any regular parameters (ERRATA E2):

        |c_o'| xi_o_dot = -|c_f'| xi_f_dot
        (kappa_o + kappa_f) |c_o'| xi_o_dot = omega_f - omega_o

    The curvature sum is guarded: rolling needs kappa_o + kappa_f > 0 (zero leaves the rates
    undetermined; below zero the fingertip is flatter than the concavity it touches and the
    bodies overlap beside the contact point).
    Example: a disk r_o on a fixed disk r_f (omega_f = 0), both circles in angle parameters:
    xi_o_dot = -omega_o r_f / (r_o + r_f)."""
    with g.stage(f"rolling at contact {name}: contact parameter rates (ERRATA E2)"):
        ksum = g.let(f"ksum_{name}", obj.curvature + tip.curvature, own=True)
        g.guard(ksum, obj.curvature * obj.curvature + tip.curvature * tip.curvature,
                "DEGENERATE_ROLLING", f"kappa_o + kappa_f > 0 at contact {name}", positive=True)
        iks = g.let(f"iksum_{name}", 1 / ksum)
        xo = g.let(f"xidot_o_{name}", (omega_f - omega_o) * iks * obj.inv_speed)
        xf = g.let(f"xidot_f_{name}", -obj.speed * xo * tip.inv_speed)
        return xo, xf


def contact_residual(p_o: sympy.Matrix, n_o: sympy.Matrix, p_f: sympy.Matrix, n_f: sympy.Matrix) -> sympy.Matrix:
    """Residual of the contact constraints at one contact, zero exactly on the grasp manifold:
    the contact points coincide (CHS 2.6) and the outward unit normals are opposite
    (CHS 2.10).  Components, base frame: p_o - p_f (2) and R_o n_o + R_f n_f (2)."""
    return sympy.Matrix.vstack(p_o - p_f, n_o + n_f)
