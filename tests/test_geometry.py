"""Curve geometry against closed forms (ERRATA E2, docs/interface.md §1.2)."""

import math

import numpy as np
import pytest
import sympy

from rollgen.model import geometry
from rollgen.spec.load import Shape, load_spec_text
from conftest import spec_variant

XI = np.linspace(-3.0, 3.0, 13)


def _num(expr, s, xi):
    return float(expr.subs(s, xi))


@pytest.mark.parametrize("a,b", [(0.6, 0.4), (0.2, 0.1), (1.0, 3.0)])
def test_ellipse_curvature_and_speed_closed_form(a, b):
    s = sympy.Symbol("s", real=True)
    A, B = sympy.Rational(repr(a)), sympy.Rational(repr(b))
    shape = Shape("ellipse", A * sympy.cos(s), B * sympy.sin(s), s)
    kappa, speed = geometry.signed_curvature(shape), geometry.curve_speed(shape)
    n = geometry.outward_normal(shape)
    for xi in XI:
        d = a * a * math.sin(xi) ** 2 + b * b * math.cos(xi) ** 2
        assert _num(kappa, s, xi) == pytest.approx(a * b / d ** 1.5, rel=1e-13)
        assert _num(speed, s, xi) == pytest.approx(math.sqrt(d), rel=1e-13)
        # outward: the normal points away from the centre, and is unit
        p = np.array([a * math.cos(xi), b * math.sin(xi)])
        nv = np.array([_num(n[0], s, xi), _num(n[1], s, xi)])
        assert np.linalg.norm(nv) == pytest.approx(1.0, abs=1e-14)
        assert nv @ p > 0


def test_custom_curve_written_as_circle_gives_circle_values():
    # a circle of radius 0.3 in a non-arc-length, non-angle parameter u (angle = 2u + 0.1); it runs
    # around twice over [0, 2 pi], which the loader refuses for a body boundary, so the geometry
    # functions get the curve directly
    from rollgen.spec.load import Shape

    u_ = sympy.Symbol("u", real=True)
    shape = Shape("curve", sympy.Rational(3, 10) * sympy.cos(2 * u_ + sympy.Rational(1, 10)),
                  sympy.Rational(3, 10) * sympy.sin(2 * u_ + sympy.Rational(1, 10)), u_)
    kappa, speed = geometry.signed_curvature(shape), geometry.curve_speed(shape)
    for u in XI:
        assert _num(kappa, shape.s, u) == pytest.approx(1 / 0.3, rel=1e-13)
        assert _num(speed, shape.s, u) == pytest.approx(0.6, rel=1e-13)


def test_concave_curve_has_negative_curvature():
    # clockwise traversal of a circle = the boundary of a hole: kappa = -1/r
    s = sympy.Symbol("s", real=True)
    shape = Shape("curve", 2 * sympy.cos(-s), 2 * sympy.sin(-s), s)
    assert _num(geometry.signed_curvature(shape), s, 0.3) == pytest.approx(-0.5, rel=1e-13)
