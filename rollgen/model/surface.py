"""Surface geometry of spatial contact boundaries (CHS 2.1, 2.9-2.11, ERRATA E7).

Every body boundary of a spatial hand is a two-parameter surface c(u, v) in its body frame with
any regular parameters (not necessarily orthogonal or arc length).  The parameter order is
chosen so that the unit normal

    n = (c_u x c_v) / |c_u x c_v|

points out of the body.  ``surface_at`` instantiates a surface at a contact's (u, v) in a
Graph: the point, the tangents c_u and c_v, the area element |c_u x c_v| (guarded: a chart
with c_u x c_v = 0 is degenerate and the emitted code returns DEGENERATE_CHART), the normal and
its derivatives n_u, n_v -- the data of the shape operator that the rolling rates (ERRATA E7)
need.  This is the spatial counterpart of the planar curve geometry (``geometry`` and
``contact.curve_at``).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from .graph import Graph
from .space import cross, stage_matrix

DEGENERATE_CHART = "DEGENERATE_CHART"  # status-code name of a singular surface chart

# the shape's own parameters; ``surface_at`` replaces them by a contact's symbols
U = sympy.Symbol("u", real=True)
V = sympy.Symbol("v", real=True)


@dataclass(frozen=True)
class Surface:
    """c(u, v) = (x, y, z) in the body frame: three SymPy expressions in the symbols u, v."""

    kind: str
    c: sympy.Matrix  # 3x1
    u: sympy.Symbol
    v: sympy.Symbol
    normal: sympy.Matrix | None = None  # closed-form outward unit normal (3x1), when known




def surface(x, y, z, u: sympy.Symbol = U, v: sympy.Symbol = V, kind: str = "surface", normal=None) -> Surface:
    """A general surface c(u, v) = (x, y, z) in its body frame (CHS 2.1).

    Inputs: three expressions in the parameter symbols u, v (order them so that c_u x c_v
    points outward); optionally the outward unit normal in closed form (a sphere's c / r), which
    ``surface_at`` then uses instead of normalising c_u x c_v. Output: a ``Surface``.
    Example: surface(u, v, 0) is the plane z = 0 with outward normal +z."""
    return Surface(kind, sympy.Matrix([x, y, z]), u, v, None if normal is None else sympy.Matrix(normal))


def sphere(r) -> Surface:
    """Sphere of radius r about the body origin, u the longitude and v the latitude:

        c(u, v) = r (cos u cos v, sin u cos v, sin v),

    outward normal n = c / r, c_u x c_v = r^2 cos(v) (cos u cos v, sin u cos v, sin v).  The poles
    v = +-pi/2 are degenerate (c_u = 0).  Example: sphere(0.01) at (0, 0) is (0.01, 0, 0)."""
    e = ellipsoid(r, r, r, kind="sphere")
    return Surface("sphere", e.c, e.u, e.v, e.c / r)


def ellipsoid(a, b, c, kind: str = "ellipsoid") -> Surface:
    """Ellipsoid with semi-axes a, b, c along the body x, y, z axes:

        c(u, v) = (a cos u cos v, b sin u cos v, c sin v),

    c_u x c_v = cos(v) (b c cos u cos v, a c sin u cos v, a b sin v), outward for |v| < pi/2,
    so n is parallel to (x / a^2, y / b^2, z / c^2).  Poles v = +-pi/2 are degenerate.
    Example: ellipsoid(0.04, 0.035, 0.03) at (pi/2, 0) is (0, 0.035, 0) with n = (0, 1, 0)."""
    u, v = U, V
    return Surface(kind, sympy.Matrix([a * sympy.cos(u) * sympy.cos(v), b * sympy.sin(u) * sympy.cos(v),
                                       c * sympy.sin(v)]), u, v)


def surface_partials(surf: Surface) -> dict[str, sympy.Matrix]:
    """The partial derivatives of the (small) surface expression in its own parameters:
    c_u, c_v, c_uu, c_uv, c_vv (3x1 each; CHS 2.9 uses the first two, the normal's derivatives
    of CHS 2.11 the second ones).  Example: the sphere's c_u = r (-sin u cos v, cos u cos v, 0)."""
    c, u, v = surf.c, surf.u, surf.v
    d = lambda m, x: sympy.Matrix([sympy.diff(e, x) for e in m])  # noqa: E731
    cu, cv = d(c, u), d(c, v)
    return {"c": c, "c_u": cu, "c_v": cv, "c_uu": d(cu, u), "c_uv": d(cu, v), "c_vv": d(cv, v)}


@dataclass(frozen=True)
class SurfaceAt:
    """A body surface at one contact's parameters (u, v), as Graph symbols (body frame)."""

    u: sympy.Symbol
    v: sympy.Symbol
    point: sympy.Matrix  # c(u, v)
    c_u: sympy.Matrix
    c_v: sympy.Matrix
    cross: sympy.Matrix  # c_u x c_v
    area2: sympy.Expr  # |c_u x c_v|^2 (the guarded value)
    area: sympy.Expr | None  # |c_u x c_v| (None when the normal is known in closed form)
    inv_area: sympy.Expr | None  # 1 / |c_u x c_v|
    normal: sympy.Matrix  # outward unit normal n
    n_u: sympy.Matrix  # dn/du
    n_v: sympy.Matrix  # dn/dv

    @property
    def tangents(self) -> sympy.Matrix:
        """dc/dxi = [c_u | c_v] (3x2), body frame (CHS 2.9)."""
        return sympy.Matrix.hstack(self.c_u, self.c_v)

    @property
    def normal_derivatives(self) -> sympy.Matrix:
        """dn/dxi = [n_u | n_v] (3x2), body frame (CHS 2.11)."""
        return sympy.Matrix.hstack(self.n_u, self.n_v)


def surface_at(g: Graph, surf: Surface, u: sympy.Symbol, v: sympy.Symbol, name: str) -> SurfaceAt:
    """Instantiate a surface at the contact parameters (u, v) in ``g`` (CHS 2.1, 2.9-2.11).

    Staged: sin and cos of u and v once (``Graph.sincos``, when the surface uses them); the
    point c, the tangents c_u, c_v and the second partials; N = c_u x c_v; its squared length
    |N|^2 (= E G - F^2 of the first fundamental form, computed as N . N without cancellation),
    guarded with status DEGENERATE_CHART by the scale-free test

        |N|^2 > tol * ((|c_u|^2 + |c_v|^2) / 2)^2

    (the ratio is 4 det / tr^2 of the metric [[E, F], [F, G]], i.e. about 4 / its condition
    number: it fails where a tangent vanishes, as at a sphere's poles, or where c_u, c_v turn
    parallel); then |N| and one reciprocal, n = N / |N| and

        n_u = (N_u - n (n . N_u)) / |N|,   N_u = c_uu x c_v + c_u x c_uv,
        n_v = (N_v - n (n . N_v)) / |N|,   N_v = c_uv x c_v + c_u x c_vv

    (the derivative of N / |N| with the normal component removed; only the one reciprocal).
    A surface with a closed-form unit normal (a sphere: n = c / r) stages that and its partial
    derivatives instead, keeping N and the guard.

    Inputs: the Graph, a ``Surface``, the contact's parameter symbols, a name for the stage.
    Output: ``SurfaceAt``.
    Example: sphere(r) gives n = c / r, n_u = c_u / r, n_v = c_v / r and |N| = r^2 |cos v|."""
    with g.stage(f"surface {name}: c, c_u, c_v, |c_u x c_v|, outward normal and its derivatives (CHS 2.9-2.11)"):
        return _surface_at(g, surf, u, v, name)


def _surface_at(g: Graph, surf: Surface, u: sympy.Symbol, v: sympy.Symbol, name: str) -> SurfaceAt:
    parts = surface_partials(surf)
    sub = {surf.u: u, surf.v: v}
    for own, sym in ((surf.u, u), (surf.v, v)):
        if any(e.has(sympy.sin(own)) or e.has(sympy.cos(own)) for m in parts.values() for e in m):
            g.sincos(sym.name, sym)  # later definitions reuse the placeholders
    at = {k: m.xreplace(sub) for k, m in parts.items()}
    P = stage_matrix(g, f"c_{name}", at["c"])
    cu = stage_matrix(g, f"cu_{name}", at["c_u"])
    cv = stage_matrix(g, f"cv_{name}", at["c_v"])
    N = stage_matrix(g, f"N_{name}", cross(cu, cv))
    E = g.let(f"E_{name}", cu.dot(cu))
    G = g.let(f"G_{name}", cv.dot(cv))
    a2 = g.let(f"area2_{name}", N.dot(N), own=True)
    half = (E + G) / 2
    g.guard(a2, half * half, DEGENERATE_CHART,
            f"|c_u x c_v| > 0: the chart of surface {name} is regular", positive=True)
    if surf.normal is not None:  # the Gauss map in closed form: no square root, no quotient rule
        gauss = surf.normal.xreplace(sub)
        n = stage_matrix(g, f"n_{name}", gauss)
        nu = stage_matrix(g, f"nu_{name}", surf.normal.diff(surf.u).xreplace(sub))
        nv = stage_matrix(g, f"nv_{name}", surf.normal.diff(surf.v).xreplace(sub))
        return SurfaceAt(u, v, P, cu, cv, N, a2, None, None, n, nu, nv)
    area = g.let(f"area_{name}", sympy.sqrt(a2))
    iarea = g.let(f"iarea_{name}", 1 / area)
    n = stage_matrix(g, f"n_{name}", N * iarea)
    cuu = stage_matrix(g, f"cuu_{name}", at["c_uu"])
    cuv = stage_matrix(g, f"cuv_{name}", at["c_uv"])
    cvv = stage_matrix(g, f"cvv_{name}", at["c_vv"])
    Nu = stage_matrix(g, f"Nu_{name}", cross(cuu, cv) + cross(cu, cuv))
    Nv = stage_matrix(g, f"Nv_{name}", cross(cuv, cv) + cross(cu, cvv))
    du = g.let(f"ndNu_{name}", n.dot(Nu))
    dv = g.let(f"ndNv_{name}", n.dot(Nv))
    nu = stage_matrix(g, f"nu_{name}", (Nu - n * du) * iarea)
    nv = stage_matrix(g, f"nv_{name}", (Nv - n * dv) * iarea)
    return SurfaceAt(u, v, P, cu, cv, N, a2, area, iarea, n, nu, nv)
