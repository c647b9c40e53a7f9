"""Curve geometry of the contact boundaries (CHS Section 2.1, ERRATA E2, docs/interface.md §1.2).

Every body boundary is a plane curve c(xi) in its body frame, counter-clockwise, with any
regular parameter xi.  These functions work on one curve in its own parameter and return small
SymPy expressions; ``contact.curve_at`` instantiates them at a contact's xi in a Graph.
"""

from __future__ import annotations

import sympy

from ..spec.load import Shape

_SIMPLIFY_LIMIT = 200  # operation count up to which a curve quantity is trigsimp'ed


def _tidy(expr: sympy.Expr) -> sympy.Expr:
    """Simplify a small one-variable curve expression (e.g. a b (sin^2 + cos^2) -> a b).

    Only a polynomial in sines and cosines is given to ``trigsimp``: with other functions in it
    (a bump exp(40 (cos u - 1)) on a circle) trigsimp's factorisations can take minutes or, with
    some hash orders, hours, and gain nothing the common-subexpression pass would not."""
    if sympy.count_ops(expr) > _SIMPLIFY_LIMIT:
        return expr
    e = sympy.expand(expr)
    others = [f for f in e.atoms(sympy.Function) if not isinstance(f, (sympy.sin, sympy.cos))]
    roots = [p for p in e.atoms(sympy.Pow) if not p.exp.is_Integer]
    if others or roots:
        return e
    return sympy.trigsimp(e)


def curve_point(shape: Shape) -> sympy.Matrix:
    """c(xi) = (x(xi), y(xi)) in the body frame (CHS 2.1).

    Example: an ellipse a = 0.6, b = 0.4 gives (0.6 cos s, 0.4 sin s)."""
    return sympy.Matrix([shape.x, shape.y])


def curve_tangent(shape: Shape) -> sympy.Matrix:
    """c'(xi) = dc/dxi, the (not unit) tangent (CHS 2.9)."""
    return curve_point(shape).diff(shape.s)


def curve_speed_squared(shape: Shape) -> sympy.Expr:
    """|c'(xi)|^2; the ellipse's is a^2 sin^2 xi + b^2 cos^2 xi (ERRATA E2)."""
    t = curve_tangent(shape)
    return _tidy(t[0] ** 2 + t[1] ** 2)


def curve_speed(shape: Shape) -> sympy.Expr:
    """|c'(xi)|, the metric of the parameter (ERRATA E2)."""
    return sympy.sqrt(curve_speed_squared(shape))


def outward_normal(shape: Shape) -> sympy.Matrix:
    """Unit outward normal n = (y', -x') / |c'| of a counter-clockwise curve (docs/interface.md §1.2)."""
    t = curve_tangent(shape)
    return sympy.Matrix([t[1], -t[0]]) / curve_speed(shape)


def signed_curvature(shape: Shape) -> sympy.Expr:
    """kappa = (x' y'' - y' x'') / |c'|^3, positive for a convex body (ERRATA E2).

    Example: the ellipse gives a b / (a^2 sin^2 xi + b^2 cos^2 xi)^(3/2)."""
    return curvature_numerator(shape) / curve_speed_squared(shape) ** sympy.Rational(3, 2)


def curvature_numerator(shape: Shape) -> sympy.Expr:
    """x' y'' - y' x'', the numerator of the signed curvature (a b for the ellipse)."""
    t = curve_tangent(shape)
    tt = t.diff(shape.s)
    return _tidy(t[0] * tt[1] - t[1] * tt[0])


