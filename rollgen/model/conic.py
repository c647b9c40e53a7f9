"""The optimal internal force's second-order cone program and the interior-point method that
solves it, written once as symbolic kernels that every backend emits (C, CasADi, Python).

The problem, in the whitened null-space coordinates y of ``internal.py`` (|f_N| = |y|) and in
units of a force scale F_s (so that its numbers are of order one for a 5 cm and a 1 m hand):

    minimise |y|^2   subject to, at every contact i,
        f_n,i(y) - f_min >= 0                      (a linear cone)
        (mu_i' f_n,i(y), f_t,i(y)) in Q^(1 + dt)    (|f_t| <= mu_i' f_n: a second-order cone)

with f_n,i = alpha_i + beta_i . y and f_t,i = at_i + Bt_i y the contact force's normal and
tangential parts (dt = 1 in the plane, 2 in space; a planar cone Q^2 is the memo's two lines).

It is solved in two phases by the same primal-dual interior-point iteration (Mehrotra
predictor-corrector with Nesterov-Todd scaling, the method of CVXOPT's coneqp, ECOS and QOCO):

* Phase I finds the least violation t* = min t such that every contact force, shifted by t
  along its normal (f_n + t), is in its cone, over |y| <= R (R = ``BALL_RADIUS`` force scales).
  It starts from y = 0 and a t that makes every cone strictly feasible, and stops as soon as
  t < -``FREEZE`` (strictly feasible with a margin).  It is skipped (``ray_point``) when the
  squeeze direction d = sum_i beta_i (the heuristic internal force) presses every contact
  strictly into its cone: y = lambda d with the least lambda holding every normal force
  ``RAY_MARGIN`` inside its cone is then strictly feasible in closed form, with t = -RAY_MARGIN / 2.
  (That needs d inside every cone, so an infeasible problem always goes through phase I.)
* Phase II minimises |y|^2 with the cones shifted by sigma = 0 when phase I found t < 0,
  else by sigma = t* + SHIFT_MARGIN (1 + t*) (10^-6 in double, 10^-3 in float; infeasible: the least-norm force whose worst
  violation is within a hair of the least possible).  It starts from phase I's point drawn back
  along the ray from 0 (``RESTART_BACK`` of the way from where that ray enters the cones; the
  least norm is the projection of 0 on them), which is strictly inside, and stays primal
  feasible at every iterate (the slacks are h - G x), so its output is strictly inside the
  (shifted) cones whatever the iteration count (the polished point below is inside them to
  POLISH_KKT, on the boundary of the active ones).

* The polish.  Phase II runs only to loose tolerances (POLISH_MU, POLISH_R); then Newton's
  method on the KKT conditions of the cones that iterate shows active (``active_cones``: a cone
  whose dual exceeds its slack's distance from the boundary), held as equalities, finds the
  optimum to rounding: at most POLISH_STEPS steps, each correcting the active set first (a cone
  whose multiplier went negative is dropped, one the point violates is added), until a step
  moves (y, lambda) by less than POLISH_STEP of their size with the active set unchanged.  The
  polished point is accepted when that happened and it is inside every cone, with multipliers
  >= 0, to POLISH_KKT; else phase II goes on to the tight tolerances (TOL_MU, TOL_R) and
  polishes again.  At a degenerate optimum, which the central path approaches slowly, this is
  what reaches the precision (the float build's interior iterate stopped 1e-3 of the force away
  there); elsewhere it replaces the last interior-point iterations (double, along the example
  motions of three_finger_ellipsoid and three_finger_rail: 8.5 and 7.2 phase II iterations per
  solve before, 3.3 and 3.7 now, with 2.4 and 2.0 Newton steps).

Each iteration is one kernel call: a fixed, straight-line program (the L D L' factorization of
the small reduced KKT matrix unrolled), so a solve costs at most ``PHASE_ITERATIONS`` calls (and
the polish twice).  Each call tests the point it steps to (duality measure and dual residual
below the tolerances, relative to the problem's own scale) and says so, so a phase ends with the
step that converges; the state carries that as ``done``, and an iterate that has converged is
returned unchanged.  Phase II's iterates stay strictly inside the cones; the polished point, on
their boundary, is carried beside them (y_polished).

Kernels (each a ``Function`` over its own ``Graph``; states x1 = (y, t, z, done),
x2 = (y, z, sigma, stage, y_polished, done), ``Shape.state_size``; the polish's xp = (y, lambda,
active, done), ``Shape.polish_size``):
    start(p) -> x1                    phase I's first iterate (done = 1: phase I skipped)
    step1(p, x1) -> (x1', flag)       one phase I iteration
    restart(p, x1) -> x2              phase II's first iterate (sigma carried in x2, stage 0, done = 0)
    step2(p, x2) -> (x2', flag)       one phase II iteration (loose tolerances at stage 0, tight after)
    polish_start(p, x2) -> xp         the active cones at x2, its point and their duals
    polish_step(p, x2, xp) -> (xp', flag)  one Newton step (after the active-set correction);
                                      flag 1: converged (unchanged when xp was done)
    polish_end(p, x2, xp) -> x2'      stage 2 with y_polished (accepted, done = 1), or stage 1
                                      (refused, done = 0); unchanged at stage 2
    finish(x1, x2, flag1, done2) -> (y, infeasible, inaccurate)
    warm_end(p, xp) -> (y, ok)        the warm start's KKT certificate (``run_warm``: polish steps
                                      from a previous solve's xp, on the unshifted cones)
flag: 0 stepped, 1 converged (x' the step's point, which meets the tolerances, or x unchanged
when x had converged already: done), 2 the step would leave the cones by rounding (x unchanged;
the phase stops there, inaccurate).  Callers stop a phase at the first nonzero flag, and need
not call step1 at all when start's done is 1 (step1 would return x1 with flag 1).

* The warm start (``run_warm``, the C's NAME_f_warm).  A controller's next problem is close to
  its last, so the polish's Newton steps started from the last solution (y, lambda and the
  active set, ``warm_state``) reach the new optimum in about two steps. The point is used only
  when ``warm_end`` certifies the KKT conditions, which for this convex problem makes it the
  optimum whatever the start was; otherwise the solve runs from the start.

The opaque node ``ConicSolve(i, nc, dt, k, *p)`` stands for one solve in a hand's graph.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy

from .graph import Graph

# Method settings (scaled units: forces in F_s).  The tolerances are per precision: the C
# source defines them as overridable macros; CasADi and Python use the double values.
BALL_RADIUS = 1000.0  # phase I: |y| <= R, the least violation is sought among |f_N| <= R F_s
FREEZE = 0.1  # phase I stops once t < -FREEZE: a strictly feasible point with margin 0.1 F_s
RAY_MARGIN = 0.25  # the closed-form start (``ray_point``) holds every normal force this far inside its cone,
RAY_CONE = 0.01  # ... used when every contact force along the squeeze direction has (mu' f_n)^2 - |f_t|^2 > this (mu' f_n)^2
RESTART_BACK = 0.5  # phase II starts this fraction of the way from the cones' boundary to phase I's point (ray from 0)
STEP_FRACTION = 0.99  # fraction of the step to the cone boundary
NEAR = 100.0  # a step that rounding would take outside ends a phase as converged once mu < NEAR TOL_MU scale
MU0_FRACTION = 0.1  # first duals: centred, at mu0 = max(least squares (phase II), floor, 0.1 max s)
MU0_FLOOR = 0.1  # ... floor: 1 in phase I, this in phase II
# at most this many iterations: phase I, phase II up to the polish, phase II after a refused polish
PHASE_ITERATIONS = {1: 20, 2: 25, 3: 15}
POLISH_STEPS = 4  # at most this many Newton steps per polish (each stops at POLISH_STEP)
TOLERANCES = {  # converged: mu < TOL_MU * scale and |r_x| < TOL_R * max(1, |z|), or mu < FLOOR * scale;
    # phase II first runs to the loose POLISH_MU, POLISH_R, then polishes (Newton steps until one
    # moves less than POLISH_STEP; accepted when the point is inside the cones to POLISH_KKT),
    # else goes on to TOL_MU, TOL_R;
    # infeasible: phase II's shift sigma = t* + SHIFT_MARGIN (1 + t*) (wide enough for the precision)
    "double": {"TOL_MU": 1e-11, "TOL_R": 1e-9, "FLOOR": 1e-14, "TINY": 1e-30, "DET_FLOOR": 1e-15,
               "SHIFT_MARGIN": 1e-6, "POLISH_MU": 1e-4, "POLISH_R": 1e-3, "POLISH_STEP": 1e-6, "POLISH_KKT": 1e-10},
    "float": {"TOL_MU": 1e-5, "TOL_R": 1e-4, "FLOOR": 1e-7, "TINY": 1e-30, "DET_FLOOR": 1e-7,
              "SHIFT_MARGIN": 1e-3, "POLISH_MU": 1e-3, "POLISH_R": 1e-2, "POLISH_STEP": 1e-3, "POLISH_KKT": 1e-5},
}
SHIFT_MARGIN = TOLERANCES["double"]["SHIFT_MARGIN"]
SETTINGS = {name: sympy.Symbol(f"IPM_{name}", positive=True) for name in TOLERANCES["double"]}


class ConicSolve(sympy.Function):
    """ConicSolve(i, nc, dt, k, p...): component i >= 0 of the scaled solution y of the problem
    with data p (``problem_data_size``); i = -1 is 1 when the cones are infeasible, i = -2 is 1
    when the iteration limit came before the tolerance.  Never evaluated symbolically."""

    @classmethod
    def eval(cls, *args):
        return None


@dataclass(frozen=True)
class Shape:
    """nc contacts with dt tangential components each, k null-space coordinates."""

    nc: int
    dt: int
    k: int

    @property
    def per_contact(self) -> int:  # alpha, at (dt), beta (k), Bt (dt x k), mu'
        return 2 + self.dt + self.k + self.dt * self.k

    @property
    def data_size(self) -> int:
        return self.nc * self.per_contact + 1  # + f_min

    def contact(self, p: list, i: int) -> dict:
        """Contact i's slice of the data vector p."""
        o = i * self.per_contact
        dt, k = self.dt, self.k
        at = p[o + 1: o + 1 + dt]
        beta = p[o + 1 + dt: o + 1 + dt + k]
        Bt = [p[o + 1 + dt + k + r * k: o + 1 + dt + k + (r + 1) * k] for r in range(dt)]
        return {"alpha": p[o], "at": at, "beta": beta, "Bt": Bt, "mu": p[o + self.per_contact - 1]}

    def f_min(self, p: list):
        return p[self.nc * self.per_contact]

    def blocks(self, phase: int) -> list[tuple[int, int]]:
        """(offset, size) of each cone of the phase: nc linear cones (size 1), nc Q^(1+dt), then
        phase I's ball Q^(1+k)."""
        out = [(i, 1) for i in range(self.nc)]
        o = self.nc
        for _ in range(self.nc):
            out.append((o, 1 + self.dt))
            o += 1 + self.dt
        if phase == 1:
            out.append((o, 1 + self.k))
        return out

    def rows(self, phase: int) -> int:
        return sum(size for _, size in self.blocks(phase))

    def variables(self, phase: int) -> int:
        return self.k + (1 if phase == 1 else 0)

    def state_size(self, phase: int) -> int:
        """phase I: (y, t, z, done); phase II: (y, z, sigma, stage, y_polished, done)."""
        return self.variables(phase) + self.rows(phase) + (3 + self.k if phase == 2 else 1)

    def phase2_parts(self) -> dict:
        """Phase II's state x2 by part: (offset, length) of y, z, sigma, stage, y_polished, done."""
        k, m = self.k, self.rows(2)
        out, o = {}, 0
        for part, size in (("y", k), ("z", m), ("sigma", 1), ("stage", 1), ("y_polished", k), ("done", 1)):
            out[part], o = (o, size), o + size
        return out

    def phase2(self, x2: list) -> dict:
        """Phase II's state x2 by part (``phase2_parts``): y, z and y_polished as lists, the
        others as scalars."""
        return {part: list(x2[o:o + size]) if part in ("y", "z", "y_polished") else x2[o]
                for part, (o, size) in self.phase2_parts().items()}

    @property
    def polish_size(self) -> int:  # the polish's iterate: (y, lambda and active (0/1) per cone, done)
        return self.k + 2 * len(self.blocks(2)) + 1


def graph_shape(graph: Graph) -> Shape | None:
    """The shape of the cone program a hand's graph solves (its ``ConicSolve`` node), None
    without one."""
    node = next((e for e in graph.defs.values() if isinstance(e, ConicSolve)), None)
    return Shape(*(int(a) for a in node.args[1:4])) if node is not None else None


def conic_problem(shape: Shape, p: list, phase: int, sigma=None):
    """(G, h, P, q) of one phase, s = h - G x in the cones: G as rows of n expressions."""
    n, k = shape.variables(phase), shape.k
    zero = sympy.Integer(0)
    lin, soc = [], []
    for i in range(shape.nc):
        c = shape.contact(p, i)
        shift = sigma if phase == 2 else zero
        tcol = [sympy.Integer(-1)] if phase == 1 else []
        # f_n - f_min (+ t) >= 0
        lin.append(([-b for b in c["beta"]] + tcol, c["alpha"] + shift - shape.f_min(p)))
        # (mu' (f_n + t), f_t) in Q^(1 + dt)
        soc.append(([-c["mu"] * b for b in c["beta"]] + [c["mu"] * x for x in tcol], c["mu"] * (c["alpha"] + shift)))
        for r in range(shape.dt):
            soc.append(([-b for b in c["Bt"][r]] + ([zero] if phase == 1 else []), c["at"][r]))
    rows = lin + soc
    if phase == 1:  # (R, y) in Q^(1 + k)
        rows.append(([zero] * n, sympy.Float(BALL_RADIUS)))
        for j in range(k):
            rows.append(([sympy.Integer(-1) if jj == j else zero for jj in range(n)], zero))
        P = [zero] * n
        q = [zero] * k + [sympy.Integer(1)]
    else:
        P = [sympy.Integer(2)] * n
        q = [zero] * n
    G = [r for r, _ in rows]
    h = [hh for _, hh in rows]
    return G, h, P, q


def slacks(g: Graph, shape: Shape, p: list, phase: int, x: list, tag: str, sigma=None, h=True) -> list:
    """s = h - G x of ``conic_problem`` (-G x without h), contact by contact: the normal force
    f_n = alpha + beta.y (+ t or sigma) once, then f_n - f_min and (mu' f_n, at + Bt y)."""
    k, zero = shape.k, sympy.Integer(0)
    y = x[:k]
    shift = (x[k] if phase == 1 else sigma) if h else (x[k] if phase == 1 else zero)
    lin, soc = [], []
    for i in range(shape.nc):
        c = shape.contact(p, i)
        fn = g.let(f"{tag}fn{i}", (c["alpha"] if h else zero) + shift + _dot(c["beta"], y))
        lin.append(g.let(f"{tag}{i}", fn - shape.f_min(p)) if h else fn)
        soc.append(g.let(f"{tag}{shape.nc + i * (1 + shape.dt)}", c["mu"] * fn))
        soc += [g.let(f"{tag}{shape.nc + i * (1 + shape.dt) + 1 + r}", (c["at"][r] if h else zero) + _dot(c["Bt"][r], y))
                for r in range(shape.dt)]
    ball = [sympy.Float(BALL_RADIUS) if h else zero] + list(y) if phase == 1 else []
    return lin + soc + ball


def g_transpose(g: Graph, shape: Shape, p: list, phase: int, z: list, tag: str) -> list:
    """G^T z of ``conic_problem``, contact by contact: the normal rows' weight z_lin + mu' z_soc,0
    once per contact."""
    k, nc, dt = shape.k, shape.nc, shape.dt
    out = [sympy.Integer(0)] * shape.variables(phase)
    for i in range(nc):
        c = shape.contact(p, i)
        o = nc + i * (1 + dt)
        wn = g.let(f"{tag}wn{i}", z[i] + c["mu"] * z[o])
        for j in range(k):
            out[j] += -c["beta"][j] * wn - sympy.Add(*[c["Bt"][r][j] * z[o + 1 + r] for r in range(dt)])
        if phase == 1:
            out[k] += -wn
    if phase == 1:
        o = nc * (2 + dt)
        for j in range(k):
            out[j] += -z[o + 1 + j]
    return out


def _max(*args):
    """max of the arguments, unevaluated (SymPy's Max compares every pair symbolically)."""
    return sympy.Max(*args, evaluate=False) if len(args) > 1 else sympy.sympify(args[0])


def _min(*args):
    return sympy.Min(*args, evaluate=False) if len(args) > 1 else sympy.sympify(args[0])


# -- Jordan algebra and scaling of the cones (per block: size 1 is linear, size >= 2 is Q^size) --
def _dot(a, b):
    return sympy.Add(*[x * y for x, y in zip(a, b)])


def _J(v):
    return [v[0]] + [-x for x in v[1:]]


class Scaling:
    """The Nesterov-Todd scaling W of one cone at (s, z): W z = W^-1 s = lambda.  For Q^p,
    W = eta W-bar with W-bar = [[w_0, w_1'], [w_1, I + w_1 w_1' / (1 + w_0)]] at the scaling point
    w (w' J w = 1); lambda in closed form (CVXOPT's compute_scaling); ``det`` = lambda' J lambda."""

    def __init__(self, g: Graph, s: list, z: list, name: str):
        T = SETTINGS
        self.size = len(s)
        if self.size == 1:  # s, z > 0: every iterate is checked strictly inside
            self.lam = [g.let(f"{name}_lam", sympy.sqrt(s[0] * z[0]))]
            self.iw = g.let(f"{name}_iw", self.lam[0] / s[0])  # W^-1 = sqrt(z / s)
            return
        ds = g.let(f"{name}_ds", _max(s[0] ** 2 - _dot(s[1:], s[1:]), T["DET_FLOOR"] * s[0] ** 2))
        dz = g.let(f"{name}_dz", _max(z[0] ** 2 - _dot(z[1:], z[1:]), T["DET_FLOOR"] * z[0] ** 2))
        ns, nz = g.let(f"{name}_ns", sympy.sqrt(ds)), g.let(f"{name}_nz", sympy.sqrt(dz))
        ins, inz = g.let(f"{name}_ins", 1 / ns), g.let(f"{name}_inz", 1 / nz)
        sb = [g.let(f"{name}_sb{j}", x * ins) for j, x in enumerate(s)]
        zb = [g.let(f"{name}_zb{j}", x * inz) for j, x in enumerate(z)]
        sz = g.let(f"{name}_sz", _dot(sb, zb))
        gam = g.let(f"{name}_gam", sympy.sqrt((1 + sz) / 2))  # sb.zb >= 0 for sb, zb inside: no clamp
        ig = g.let(f"{name}_ig", 1 / (2 * gam))
        self.w = [g.let(f"{name}_w{j}", (a + b) * ig) for j, (a, b) in enumerate(zip(sb, _J(zb)))]
        self.c = g.let(f"{name}_c", 1 / (1 + self.w[0]))
        self.ieta = g.let(f"{name}_ieta", sympy.sqrt(nz * ins))
        self.det = g.let(f"{name}_det", ns * nz)
        root = g.let(f"{name}_root", sympy.sqrt(self.det))
        lt = g.let(f"{name}_lt", root / (sb[0] + zb[0] + 2 * gam))
        self.lam = [g.let(f"{name}_lam0", root * gam)] + [
            g.let(f"{name}_lam{j + 1}", lt * ((gam + zb[0]) * a + (gam + sb[0]) * b)) for j, (a, b) in
            enumerate(zip(sb[1:], zb[1:]))]

    def apply_inverse(self, u: list) -> list:
        """W^-1 u = (J W-bar J u) / eta = (w_0 u_0 - w_1.u_1, u_1 + (c w_1.u_1 - u_0) w_1) / eta."""
        if self.size == 1:
            return [u[0] * self.iw]
        w = self.w
        wu = _dot(w[1:], u[1:])
        f = self.c * wu - u[0]
        return [self.ieta * (w[0] * u[0] - wu)] + [self.ieta * (b + f * a) for a, b in zip(w[1:], u[1:])]


def _jordan_product(u: list, v: list) -> list:
    if len(u) == 1:
        return [u[0] * v[0]]
    return [_dot(u, v)] + [u[0] * b + v[0] * a for a, b in zip(u[1:], v[1:])]


def _jordan_divide(g: Graph, lam: list, r: list, name: str, det=None) -> list:
    """x with lam o x = r (the arrow matrix of lam inverted; det = lam' J lam when known)."""
    if len(lam) == 1:
        return [r[0] / lam[0]]
    det = _max(lam[0] ** 2 - _dot(lam[1:], lam[1:]), SETTINGS["TINY"]) if det is None else det
    x0 = g.let(f"{name}_x0", (lam[0] * r[0] - _dot(lam[1:], r[1:])) / det)
    return [x0] + [(b - x0 * a) / lam[0] for a, b in zip(lam[1:], r[1:])]


def _step_ratio(lam: list, d: list, det=None):
    """1 / (largest step alpha with lam + alpha d in the cone), <= 0 when unbounded (callers take
    the max with a positive floor): for Q^p the smaller Jordan eigenvalue of lam^-1/2 d lam^-1/2
    is (B - sqrt(B^2 - A C)) / C with A = d'Jd, B = lam'Jd, C = lam'Jlam (B^2 >= A C for lam
    inside; det: C when known)."""
    if len(lam) == 1:
        return -d[0] / lam[0]
    A = d[0] ** 2 - _dot(d[1:], d[1:])
    B = lam[0] * d[0] - _dot(lam[1:], d[1:])
    C = _max(lam[0] ** 2 - _dot(lam[1:], lam[1:]), SETTINGS["TINY"]) if det is None else det
    root = sympy.sqrt(sympy.Abs(B ** 2 - A * C))  # (B^2 - A C >= 0 but for rounding)
    return sympy.Piecewise((-A / (root + B), B > 0), ((root - B) / C, True))


def _ldl_solve(g: Graph, H: list, name: str):
    """A solver for H x = b (H n x n symmetric positive definite): its factorization H = L D L'
    (L unit lower triangular, D diagonal; the Cholesky factorization without square roots),
    unrolled, pivots floored at DET_FLOOR H_jj + TINY.  E = L D is kept, so that each entry
    costs what a Cholesky's does and the pivots need one division each, no square root."""
    n = len(H)
    L = [[sympy.Integer(0)] * n for _ in range(n)]
    E = [[sympy.Integer(0)] * n for _ in range(n)]
    inv = []
    for j in range(n):
        piv = H[j][j] - sympy.Add(*[E[j][p] * L[j][p] for p in range(j)])
        piv = g.let(f"{name}_piv{j}", _max(piv, SETTINGS["DET_FLOOR"] * H[j][j] + SETTINGS["TINY"]))
        inv.append(g.let(f"{name}_inv{j}", 1 / piv))
        for i in range(j + 1, n):
            E[i][j] = g.let(f"{name}_e{i}_{j}", H[i][j] - sympy.Add(*[E[i][p] * L[j][p] for p in range(j)]))
            L[i][j] = g.let(f"{name}_{i}_{j}", E[i][j] * inv[j])

    def solve(b: list, tag: str) -> list:
        w = []
        for i in range(n):
            w.append(g.let(f"{name}_{tag}w{i}", b[i] - sympy.Add(*[L[i][p] * w[p] for p in range(i)])))
        x = [None] * n
        for i in reversed(range(n)):
            x[i] = g.let(f"{name}_{tag}x{i}", w[i] * inv[i] - sympy.Add(*[L[p][i] * x[p] for p in range(i + 1, n)]))
        return x

    return solve


def centred_duals(g: Graph, shape: Shape, p: list, phase: int, s: list, x: list, name: str, floor, fit=True) -> list:
    """z = mu0 s^-1 per cone (so s o z = mu0 e, perfectly centred), with mu0 the least-squares
    fit of the dual residual P x + q + G^T z, at least ``floor`` and MU0_FRACTION max s."""
    _, _, P, q = conic_problem(shape, p, phase, sympy.Integer(0))
    inv = []
    for o, size in shape.blocks(phase):
        sb = s[o:o + size]
        if size == 1:
            inv.append(g.let(f"{name}_si{o}", 1 / sb[0]))
        else:
            det = g.let(f"{name}_sd{o}", 1 / (sb[0] ** 2 - _dot(sb[1:], sb[1:])))  # s strictly inside here
            inv += [g.let(f"{name}_si{o + j}", e * det) for j, e in enumerate(_J(sb))]
    if fit:
        v = [g.let(f"{name}_v{j}", e) for j, e in enumerate(g_transpose(g, shape, p, phase, inv, f"{name}_g"))]
        gx = [P[j] * x[j] + q[j] for j in range(len(x))]
        ls = [-g.let(f"{name}_gv", _dot(gx, v)) / _dot(v, v)]
    else:
        ls = []
    mu0 = g.let(f"{name}_mu0", _max(*ls, floor, MU0_FRACTION * _max(*[s[o] for o, _ in shape.blocks(phase)])))
    return [g.let(f"{name}_z{r}", mu0 * e) for r, e in enumerate(inv)]


def converged(g: Graph, shape: Shape, p: list, phase: int, s: list, x: list, z: list, tag: str, tolerances=None,
              extra_done=None):
    """1 when the iterate (x, z) with slacks s meets the tolerances, else 0: mu < tol_mu scale and
    |r_x| < tol_r max(1, |z|), or mu < FLOOR scale (mu = s'z / nu, r_x = P x + q + G^T z the dual
    residual, scale = max(1, s_0 z_0 of every cone)); ``tolerances`` = (tol_mu, tol_r), by default
    (TOL_MU, TOL_R); ``extra_done(x)`` < 1 also ends the phase (phase I's t < -FREEZE)."""
    T = SETTINGS
    _, _, P, q = conic_problem(shape, p, phase, sympy.Integer(0))
    blocks = shape.blocks(phase)
    tol_mu, tol_r = tolerances if tolerances is not None else (T["TOL_MU"], T["TOL_R"])
    gz = g_transpose(g, shape, p, phase, z, f"{tag}g")
    rx = [g.let(f"{tag}rx{j}", P[j] * x[j] + q[j] + e) for j, e in enumerate(gz)]
    mu = g.let(f"{tag}mu", g.let(f"{tag}sz", _dot(s, z)) / len(blocks))
    scale = g.let(f"{tag}scale", _max(1, *[s[o] * z[o] for o, _ in blocks]))
    zmax = _max(1, *[z[o] for o, _ in blocks])  # max |z_r|: z is inside its cones (z_0 >= |z_r|)
    rmax = _max(*[sympy.Abs(e) for e in rx])
    test = _min(_max(mu / (tol_mu * scale), rmax / (tol_r * zmax)), mu / (T["FLOOR"] * scale))
    if extra_done is not None:
        test = _min(test, extra_done(x))
    return g.let(f"{tag}done", sympy.Piecewise((1, test < 1), (0, True)))


def ipm_iteration(g: Graph, shape: Shape, p: list, phase: int, x: list, z: list, done_in, sigma=None,
                  extra_done=None, tolerances=None):
    """One predictor-corrector iteration of ``phase``'s program from a strictly feasible (x, z):
    (x', z', flag, done').  done_in: 1 when (x, z) has ended the phase (x' = x, flag 1); else flag
    1 when the step's point meets the tolerances (``converged``; ``tolerances`` = (tol_mu, tol_r))
    (x' is that point), 0 when it does not, 2 when it is not strictly inside (x' = x); done' = 1
    for flag 1."""
    T = SETTINGS
    G, h, P, q = conic_problem(shape, p, phase, sigma)
    blocks = shape.blocks(phase)
    m, n = len(G), len(x)
    nu = len(blocks)
    tol_mu = tolerances[0] if tolerances is not None else T["TOL_MU"]

    with g.stage("slacks s = h - G x, dual residual r_x = P x + q + G^T z, duality measure mu = s'z / nu"):
        s = slacks(g, shape, p, phase, x, "s", sigma)
        gz = g_transpose(g, shape, p, phase, z, "g")
        rx = [g.let(f"rx{j}", P[j] * x[j] + q[j] + e) for j, e in enumerate(gz)]
        mu = g.let("mu", g.let("sz", _dot(s, z)) / nu)
        scale = g.let("scale", _max(1, *[s[o] * z[o] for o, _ in blocks]))
        done = g.let("done", sympy.Piecewise((1, done_in > sympy.Rational(1, 2)), (0, True)))
    with g.stage("Nesterov-Todd scaling of every cone, lambda = W z; G-hat = W^-1 G; H = P + G-hat' G-hat"):
        sc = [Scaling(g, s[o:o + size], z[o:o + size], f"c{o}") for o, size in blocks]
        lam = [e for w in sc for e in w.lam]
        dets = [getattr(w, "det", None) for w in sc]
        cols = []
        for j in range(n):
            col = [G[r][j] for r in range(m)]
            cols.append([g.let(f"Gh{r}_{j}", e) for r, e in
                         enumerate([e for w, (o, size) in zip(sc, blocks) for e in w.apply_inverse(col[o:o + size])])])
        H = [[g.let(f"H{min(a, b)}_{max(a, b)}", (P[a] if a == b else 0) + _dot(cols[a], cols[b])) for b in range(n)]
             for a in range(n)]
        solve = _ldl_solve(g, H, "L")

    def direction(bs: list, rhs_x: list, tag: str):
        rhs = [g.let(f"{tag}_r{j}", rhs_x[j] - _dot(cols[j], bs)) for j in range(n)]
        dx = solve(rhs, tag)
        Ghdx = [g.let(f"{tag}_gd{r}", _dot([cols[j][r] for j in range(n)], dx)) for r in range(m)]
        ds = [-e for e in Ghdx]
        dz = [g.let(f"{tag}_dz{r}", bs[r] + e) for r, e in enumerate(Ghdx)]
        return dx, ds, dz

    def ratio(ds, dz):
        return _max(*[_step_ratio(lam[o:o + size], d[o:o + size], det) for (o, size), det in zip(blocks, dets)
                      for d in (ds, dz)])

    with g.stage("predictor: the affine-scaling direction (W^-T ds + W dz = -lambda)"):
        _, ds_a, dz_a = direction([-e for e in lam], [-e for e in rx], "a")
        alpha_a = g.let("alpha_a", 1 / _max(1, ratio(ds_a, dz_a)))
        # (lambda + a ds)'(lambda + a dz) / nu with ds + dz = -lambda and lambda' lambda = s'z
        mu_a = (1 - alpha_a) * mu + alpha_a ** 2 * g.let("dsdz", _dot(ds_a, dz_a)) / nu
        centre = g.let("centre", _min(1, (mu_a / mu) ** 3))  # mu > 0: s, z strictly inside
    with g.stage("corrector: lambda o (W^-T ds + W dz) = sigma mu e - lambda o lambda - ds_a o dz_a"):
        bs = []
        smu = g.let("smu", centre * mu)
        for (o, size), det in zip(blocks, dets):
            cross = _jordan_product(ds_a[o:o + size], dz_a[o:o + size])
            target = [smu * (1 if j == 0 else 0) - c for j, c in enumerate(cross)]
            bs += [-l + e for l, e in zip(lam[o:o + size], _jordan_divide(g, lam[o:o + size], target, f"jd{o}", det))]
        bs = [g.let(f"bs{r}", e) for r, e in enumerate(bs)]
        dx, ds, dz = direction(bs, [-(1 - centre) * e for e in rx], "c")
        alpha = g.let("alpha", STEP_FRACTION / _max(STEP_FRACTION, ratio(ds, dz)))
    with g.stage("update x + alpha dx, z + alpha W^-1 dz, flag 1 when that point meets the tolerances; x kept when "
                 "it had converged (done) or when the new point is not strictly inside the cones (rounding; flag 2)"):
        dzu = [e for w, (o, size) in zip(sc, blocks) for e in w.apply_inverse(dz[o:o + size])]
        x_try = [g.let(f"xt{j}", a + alpha * d) for j, (a, d) in enumerate(zip(x, dx))]
        z_try = [g.let(f"zt{r}", a + alpha * d) for r, (a, d) in enumerate(zip(z, dzu))]
        s_try = slacks(g, shape, p, phase, x_try, "st", sigma)
        inside = []
        for o, size in blocks:
            for v in (s_try[o:o + size], z_try[o:o + size]):
                inside.append(v[0] > 0)
                if size > 1:
                    inside.append(v[0] ** 2 - _dot(v[1:], v[1:]) > -T["DET_FLOOR"] * v[0] ** 2)
        ok = g.let("inside", sympy.Piecewise((1, sympy.And(*inside)), (0, True)))
        # the new point's own test: a step that converges ends the phase with that step (flag 1)
        done_try = converged(g, shape, p, phase, s_try, x_try, z_try, "t", tolerances, extra_done)
        # a step rounding would take outside, once mu is within NEAR of the tolerance, ends the phase as converged
        near = mu < NEAR * tol_mu * scale
        half = sympy.Rational(1, 2)
        flag = g.let("flag", sympy.Piecewise((1, done > half), (done_try, ok > half), (1, near), (2, True)))
        take = sympy.And(done < half, ok > half)
        x_new = [sympy.Piecewise((b, take), (a, True)) for a, b in zip(x, x_try)]
        z_new = [sympy.Piecewise((b, take), (a, True)) for a, b in zip(z, z_try)]
        done_out = sympy.Piecewise((1, sympy.Abs(flag - 1) < half), (0, True))
    return x_new, z_new, flag, done_out


# -- the polish: Newton's method on the KKT conditions of the cones that the loose iterate shows active --
def active_cones(g: Graph, shape: Shape, p: list, x2: list, tag: str) -> list:
    """1 for each cone of phase II that the iterate x2 = (y, z, sigma, ...) shows active at the
    optimum, else 0: a linear cone when its dual exceeds its slack (z > s), a second-order cone
    when its dual's size z_0 exceeds the slack's distance from the boundary, s_0 - |s_1|.
    (Complementarity makes one of the two vanish along the central path; a cone where both do is
    weakly active, and either answer leads to the same optimum.)"""
    x = shape.phase2(x2)
    s, z = slacks(g, shape, p, 2, x["y"], f"{tag}s", x["sigma"]), x["z"]
    out = []
    for o, size in shape.blocks(2):
        dist = s[o] if size == 1 else s[o] - sympy.sqrt(_dot(s[o + 1:o + size], s[o + 1:o + size]))
        out.append(g.let(f"{tag}a{o}", sympy.Piecewise((1, z[o] > dist), (0, True))))
    return out


def cone_constraints(g: Graph, shape: Shape, p: list, sigma, y: list, tag: str, values_only: bool = False):
    """Each cone of phase II as a constraint c_j(y) >= 0 with its gradient and curvature: c = s for
    a linear cone, c = s_0 - |s_1| for a second-order one (s = h - G y).  Returns (c, A, Q): the
    values, the gradient rows, and per cone the matrix Q_j with Hessian(c_j) = -Q_j
    (Q = Bt' (I - u u') Bt / |s_1|, u = s_1 / |s_1|, positive semidefinite: c_j is concave;
    None for a linear cone); only c with ``values_only``."""
    k, dt, T = shape.k, shape.dt, SETTINGS
    s = slacks(g, shape, p, 2, y, f"{tag}s", sigma)
    cs = list(s[:shape.nc])
    A = [list(shape.contact(p, i)["beta"]) for i in range(shape.nc)]
    Q = [None] * shape.nc
    for i in range(shape.nc):
        c = shape.contact(p, i)
        o = shape.nc + i * (1 + dt)
        st = s[o + 1:o + 1 + dt]
        n = g.let(f"{tag}n{i}", sympy.sqrt(_max(_dot(st, st), T["TINY"])))
        cs.append(g.let(f"{tag}c{o}", s[o] - n))
        if values_only:
            continue
        inv = g.let(f"{tag}in{i}", 1 / n)
        u = [g.let(f"{tag}u{i}_{r}", e * inv) for r, e in enumerate(st)]
        A.append([g.let(f"{tag}A{o}_{j}", c["mu"] * c["beta"][j] - sympy.Add(*[c["Bt"][r][j] * u[r] for r in range(dt)]))
                  for j in range(k)])
        # Bt' (I - u u') Bt / n: for dt = 2, I - u u' = v v' with v = (-u_1, u_0); for dt = 1 it is 0
        if dt == 1:
            Q.append(None)
        else:
            v = [-u[1], u[0]]
            w = [g.let(f"{tag}w{i}_{j}", sympy.Add(*[c["Bt"][r][j] * v[r] for r in range(dt)])) for j in range(k)]
            Q.append([[w[a] * w[b] * inv for b in range(k)] for a in range(k)])
    return cs, A, Q


def _stationarity(y: list, lam: list, A: list) -> list:
    """The KKT stationarity residual of min |y|^2 with constraints c_j >= 0: 2 y - sum_j
    lambda_j grad c_j (A: the gradients' rows)."""
    return [2 * y[j] - sympy.Add(*[lj * Aj[j] for lj, Aj in zip(lam, A)]) for j in range(len(y))]


def polish_start(g: Graph, shape: Shape, p: list, x2: list) -> list:
    """The polish's first iterate xp = (y, lambda, active, done = 0) from phase II's loose iterate
    x2: its point, the active cones (``active_cones``) and their multipliers lambda_j = z_0 (the
    dual's size; 0 for the others)."""
    x = shape.phase2(x2)
    with g.stage("the active cones at phase II's loose iterate, its point and the active cones' duals"):
        act = active_cones(g, shape, p, x2, "pa")
        lam = [a * x["z"][o] for a, (o, _) in zip(act, shape.blocks(2))]
    return x["y"] + lam + act + [sympy.Integer(0)]


def polish_step(g: Graph, shape: Shape, p: list, x2: list, xp: list) -> list:
    """One Newton step on the KKT conditions of the least-norm problem with the active cones
    (xp's flags, from ``polish_start``) held as equalities and the others dropped:
        2 y - sum_j lambda_j grad c_j(y) = 0,   c_j(y) = 0 for every active j,   lambda_j = 0 else,
    from xp = (y, lambda, active, done), after correcting the active set as a primal-dual
    active-set method does: a cone whose multiplier the last step made negative is dropped, one
    whose constraint y violates is added (with lambda = 0).  The step solves
    [[H, -A'], [A_act, 0]] by its Schur complement on lambda: H = 2 I + sum_j lambda_j Q_j
    (L D L', unrolled), S = D A H^-1 A' D + (I - D) with D the active cones (L D L'), so its
    shape is the same whatever is active.  Returns (xp', flag): flag 1 (and done) when the step
    changed y and lambda by at most POLISH_STEP relative to their size with the active set
    unchanged (Newton's quadratic convergence: the new point is then that much closer squared),
    or when xp was done already (xp' = xp); else 0."""
    T = SETTINGS
    k, nb = shape.k, len(shape.blocks(2))
    half = sympy.Rational(1, 2)
    y, act_in, lam_in, done_in = xp[:k], xp[k + nb:k + 2 * nb], xp[k:k + nb], xp[k + 2 * nb]
    with g.stage("constraints c_j >= 0 (linear cones c = s, second-order cones c = s_0 - |s_1|), gradients; "
                 "the active set corrected (an active cone whose lambda went negative is dropped, an inactive "
                 "one that y violates is added); H = 2 I + sum lambda_j Q_j, the residual r = 2 y - A' lambda"):
        cs, A, Q = cone_constraints(g, shape, p, shape.phase2(x2)["sigma"], y, "pc")
        act = [g.let(f"pact{j}", sympy.Piecewise((1, (a > half) & (lj >= 0)), (1, (a < half) & (cj < 0)), (0, True)))
               for j, (a, lj, cj) in enumerate(zip(act_in, lam_in, cs))]
        lam = [g.let(f"plam{j}", a * _max(lj, 0)) for j, (a, lj) in enumerate(zip(act, lam_in))]
        H = [[g.let(f"pH{min(a, b)}_{max(a, b)}", (2 if a == b else 0)
                    + sympy.Add(*[lj * Qj[a][b] for lj, Qj in zip(lam, Q) if Qj is not None])) for b in range(k)]
             for a in range(k)]
        r = [g.let(f"pr{j}", e) for j, e in enumerate(_stationarity(y, lam, A))]
    with g.stage("Newton step: V = H^-1 A', S dlambda = D (A H^-1 r - c), dy = V dlambda - H^-1 r"):
        solve_h = _ldl_solve(g, H, "pL")
        V = [solve_h(Aj, f"v{j}") for j, Aj in enumerate(A)]
        hr = solve_h(r, "r")
        S = [[g.let(f"pS{min(a, b)}_{max(a, b)}",
                    act[a] * act[b] * _dot(A[a], V[b]) + (1 - act[a] if a == b else 0)) for b in range(nb)]
             for a in range(nb)]
        rhs = [g.let(f"pb{j}", act[j] * (_dot(A[j], hr) - cs[j])) for j in range(nb)]
        dlam = _ldl_solve(g, S, "pM")(rhs, "l")
        dy = [g.let(f"pdy{i}", sympy.Add(*[V[j][i] * dlam[j] for j in range(nb)]) - hr[i]) for i in range(k)]
    with g.stage("converged: a small step with the active set unchanged; a done iterate is returned unchanged"):
        size = _max(1, *[sympy.Abs(e) for e in list(y) + lam])
        moved = _max(*[sympy.Abs(e) for e in dy + dlam])
        same = sympy.And(*[sympy.Abs(a - b) < half for a, b in zip(act, act_in)])
        done = done_in > half
        flag = g.let("pflag", sympy.Piecewise((1, done), (1, same & (moved <= T["POLISH_STEP"] * size)), (0, True)))
        new = [y[i] + dy[i] for i in range(k)] + [lam[j] + dlam[j] for j in range(nb)] + act
    return [sympy.Piecewise((a, done), (b, True)) for a, b in zip(xp[:k + 2 * nb], new)] + [flag, flag]


def polish_end(g: Graph, shape: Shape, p: list, x2: list, xp: list) -> list:
    """x2 with the polished point when the polish converged (xp's done) to a point inside every
    cone (c_j >= -eps, eps = POLISH_KKT max(1, |y|, |lambda|)) with lambda >= -eps and |y| not
    above the interior iterate's (whose norm bounds the optimum's): stage 2, done = 1.  The
    polished point is kept apart from x2's interior one: x2' = (y, z, sigma, stage, y_polished,
    done), and ``finish`` returns y_polished at stage 2.  Refused at stage 0: stage 1, done = 0
    (phase II goes on from x2 with TOL_MU, TOL_R, then polishes again); refused at stage 1: x2's
    own done (whether phase II met the tight tolerances).  An x2 already polished (stage 2) is
    returned unchanged."""
    T = SETTINGS
    k, nb = shape.k, len(shape.blocks(2))
    x = shape.phase2(x2)
    sigma, stage, y0 = x["sigma"], x["stage"], x["y"]
    half = sympy.Rational(1, 2)
    with g.stage("the polished point: converged, inside every cone, multipliers >= 0, no longer than the interior one"):
        y, lam = xp[:k], xp[k:k + nb]
        cs, _, _ = cone_constraints(g, shape, p, sigma, y, "qc", values_only=True)
        size = g.let("q_size", _max(1, *[sympy.Abs(e) for e in list(y) + list(lam)]))
        eps = g.let("q_eps", T["POLISH_KKT"] * size)
        ok = [xp[k + 2 * nb] > half, _dot(y, y) <= _dot(y0, y0) + eps * size]
        ok += [cj >= -eps for cj in cs] + [lj >= -eps for lj in lam]
        polished = stage > 1 + half
        take = sympy.And(stage < 1 + half, *ok)
    return (y0 + x["z"] + [sigma, sympy.Piecewise((2, take | polished), (1, True))]
            + [sympy.Piecewise((a, take), (b, True)) for a, b in zip(y, x["y_polished"])]
            + [sympy.Piecewise((1, take), (0, stage < half), (x["done"], True))])


def warm_end(g: Graph, shape: Shape, p: list, xp: list) -> list:
    """The warm start's certificate: (y, ok) with ok = 1 when the polish iterate xp = (y, lambda,
    active, done), Newton-converged from a previous solve's point, meets the KKT conditions of the
    unshifted problem (sigma = 0) to eps = POLISH_KKT max(1, |y|) in the cones (forces) and
    eps' = POLISH_KKT max(1, |y|, |lambda|) where the multipliers enter:
        every cone holds, c_j >= -eps;   the active ones are on their boundary, |c_j| <= eps;
        lambda >= -eps' (0 on the inactive cones);   stationarity |2 y - sum_j lambda_j grad c_j| <= eps'.
    The objective is strictly convex and every c_j concave, so these make y the optimum, whatever
    the point they started from; ok = 0 (the caller solves from the start) otherwise, and for
    non-finite values, whose comparisons are false."""
    T = SETTINGS
    k, nb = shape.k, len(shape.blocks(2))
    y, lam, act = xp[:k], xp[k:k + nb], xp[k + nb:k + 2 * nb]
    half = sympy.Rational(1, 2)
    with g.stage("the KKT conditions of the unshifted cones at the warm-started polish's point"):
        cs, A, _ = cone_constraints(g, shape, p, sympy.Integer(0), y, "wc")
        eps = g.let("w_eps", T["POLISH_KKT"] * _max(1, *[sympy.Abs(e) for e in y]))  # the cones: forces
        eps_l = g.let("w_eps_l", T["POLISH_KKT"] * _max(1, *[sympy.Abs(e) for e in list(y) + list(lam)]))  # with lambda
        r = _stationarity(y, lam, A)
        ok = [xp[k + 2 * nb] > half] + [cj >= -eps for cj in cs] + [lj >= -eps_l for lj in lam]
        ok += [a * sympy.Abs(cj) <= eps for a, cj in zip(act, cs)] + [sympy.Abs(e) <= eps_l for e in r]
    return list(y) + [sympy.Piecewise((1, sympy.And(*ok)), (0, True))]


# -- the kernels --------------------------------------------------------------------------------
def start_point(shape: Shape, p: list):
    """Phase I's start: y = 0 and t0 = 1 + the least shift making every cone strictly feasible,
    t >= f_min - alpha_i and t >= |at_i| / mu_i' - alpha_i (the tangential part is unshifted)."""
    bounds = [sympy.Integer(0)]
    for i in range(shape.nc):
        c = shape.contact(p, i)
        bounds += [shape.f_min(p) - c["alpha"], sympy.sqrt(_dot(c["at"], c["at"])) / c["mu"] - c["alpha"]]
    return [sympy.Integer(0)] * shape.k + [1 + _max(*bounds)]


def _entry(g: Graph, u: list, w: list, name: str):
    """The least theta >= 0 with u + theta w in the cone (size 1: linear, else Q^size), given
    that u + theta w is strictly inside it for some theta > 0 and beyond (w inside the cone) or at
    theta = 1: 0 when u is inside, else the root of (u + theta w)' J (u + theta w) = A theta^2 +
    2 B theta + C where the path enters the cone, (sqrt(B^2 - A C) - B) / A, computed without
    cancellation as -C / (B + sqrt(B^2 - A C)) when B > 0."""
    if len(u) == 1:
        return sympy.Piecewise((0, u[0] > 0), (-u[0] / _max(w[0], SETTINGS["TINY"]), True))
    A = g.let(f"{name}_A", w[0] ** 2 - _dot(w[1:], w[1:]))
    B = g.let(f"{name}_B", u[0] * w[0] - _dot(u[1:], w[1:]))
    C = g.let(f"{name}_C", u[0] ** 2 - _dot(u[1:], u[1:]))
    root = g.let(f"{name}_root", sympy.sqrt(sympy.Abs(B ** 2 - A * C)))  # (>= 0 but for rounding)
    return sympy.Piecewise((0, sympy.And(u[0] > 0, C > 0)), (-C / (B + root), B > 0),
                           ((root - B) / _max(A, SETTINGS["TINY"]), True))


def ray_scale(g: Graph, blocks, u: list, w: list, name: str):
    """The least theta >= 0 with u + theta w in every cone (``_entry`` of each)."""
    return g.let(f"{name}_theta", _max(0, *[_entry(g, u[o:o + size], w[o:o + size], f"{name}{o}")
                                            for o, size in blocks]))


def ray_point(g: Graph, shape: Shape, p: list):
    """A strictly feasible point in closed form, when the squeeze direction d = sum_i beta_i (the
    heuristic internal force N N^T n in the whitened coordinates) presses every contact strictly
    into its cone: y = lambda d with the least lambda >= 0 that holds every normal force RAY_MARGIN
    inside its cone.  (ok, y): ok is false when some contact force along d is not inside its
    cone by RAY_CONE or the point is beyond BALL_RADIUS / 2 (phase I then runs from y = 0)."""
    k = shape.k
    d = [g.let(f"ray_d{j}", sympy.Add(*[shape.contact(p, i)["beta"][j] for i in range(shape.nc)])) for j in range(k)]
    _, h, _, _ = conic_problem(shape, p, 2, sympy.Float(-RAY_MARGIN))  # the cones shifted by the margin
    blocks = shape.blocks(2)
    w = slacks(g, shape, p, 2, d, "ray_w", h=False)  # each row along d
    ok = []
    for o, size in blocks:
        ok.append(w[o] > 0)
        if size > 1:
            ok.append(w[o] ** 2 - _dot(w[o + 1:o + size], w[o + 1:o + size]) > RAY_CONE * w[o] ** 2)
    lam = ray_scale(g, blocks, h, w, "ray")
    ok.append(lam ** 2 * _dot(d, d) < (BALL_RADIUS / 2) ** 2)
    return sympy.And(*ok), [lam * e for e in d]


@dataclass
class Kernel:
    """One emitted kernel: a Function over its own graph (inputs are symbol arrays)."""

    fn: object  # model.hand.Function
    graph: Graph


@lru_cache(maxsize=None)
def kernels(shape: Shape) -> dict[str, Kernel]:
    """The kernels of the solver for one problem shape (built once per shape)."""
    from .hand import Function  # the hand module imports this one

    def syms(name, n):  # element j of input array ``name`` (the C prints it as name[j])
        return [sympy.Symbol(f"{name}_{j}", real=True) for j in range(n)]

    n1, n2 = shape.state_size(1), shape.state_size(2)
    m1, k, v1 = shape.rows(1), shape.k, shape.variables(1)
    b2 = shape.blocks(2)
    p = syms("p", shape.data_size)
    x1, x2 = syms("x1", n1), syms("x2", n2)
    done1, done2 = sympy.Symbol("done1", real=True), sympy.Symbol("done2", real=True)
    out: dict[str, Kernel] = {}

    def graph():  # no intermediate may take an argument's name
        g = Graph()
        g.reserve("p", "x1", "x2", "xp", "out", "done1", "done2", *(v.name for v in p + x1 + x2 + syms("xp", shape.polish_size)))
        return g

    def make(name, doc, inputs, outputs, g):
        fn = Function(name, doc, [], [(a, s, "") for a, s in inputs],
                      [(a, sympy.Matrix(e) if e else sympy.zeros(0, 1), "") for a, e in outputs])
        out[name] = Kernel(fn, g)

    g = graph()
    with g.stage("phase I start: y on the squeeze ray with t0 = -RAY_MARGIN / 2 when that point is strictly feasible "
                 "(phase I is then done), else y = 0 and t0 strictly feasible; the duals centred at the latter"):
        ok, y_ray = ray_point(g, shape, p)
        ray = g.let("ray_ok", sympy.Piecewise((1, ok), (0, True)))
        use = ray > sympy.Rational(1, 2)
        x0 = [g.let(f"x_zero{j}", e) for j, e in enumerate(start_point(shape, p))]
        x = [g.let(f"x_start{j}", sympy.Piecewise((a, use), (b, True)))
             for j, (a, b) in enumerate(zip(y_ray + [sympy.Float(-RAY_MARGIN / 2)], x0))]
        # (any strictly inside duals make a strictly feasible iterate with the ray's point, which
        # step1 returns at once: phase I is done there)
        z = centred_duals(g, shape, p, 1, slacks(g, shape, p, 1, x0, "s"), x0, "z", 1, fit=False)
    make("start", "phase I's first iterate (y, t, z, done: 1 when it already ends phase I)", [("p", p)],
         [("x1", x + z + [ray])], g)

    g = graph()
    x, z, flag, done = ipm_iteration(g, shape, p, 1, x1[:v1], x1[v1:v1 + m1], x1[n1 - 1],
                                     extra_done=lambda x: 1 + x[k] + FREEZE)
    make("step1", "one phase I iteration (min t)", [("p", p), ("x1", x1)], [("x1n", x + z + [done, flag])], g)

    g = graph()
    with g.stage("phase II start: sigma = 0 if t < 0 else t + margin (1 + t); y from phase I; centred duals"):
        t = x1[k]
        sigma = g.let("sigma", sympy.Piecewise((0, t < 0), (t + SETTINGS["SHIFT_MARGIN"] * (1 + t), True)))
        _, h, _, _ = conic_problem(shape, p, 2, sigma)
        y = x1[:k]
        # feasible: phase I's y drawn back towards 0, to RESTART_BACK of the way from the least
        # theta y in the cones to y itself
        w = slacks(g, shape, p, 2, y, "w", h=False)  # -G y
        entry = ray_scale(g, b2, h, w, "back")
        theta = g.let("theta", sympy.Piecewise((_min(1, entry + RESTART_BACK * (1 - entry)), t < 0), (1, True)))
        y = [g.let(f"y{j}", theta * e) for j, e in enumerate(y)]
        z = centred_duals(g, shape, p, 2, slacks(g, shape, p, 2, y, "s", sigma), y, "z", MU0_FLOOR)
    make("restart", "phase II's first iterate (y, z, sigma, stage = 0, y_polished = 0, done = 0)",
         [("p", p), ("x1", x1)], [("x2", list(y) + z + [sigma] + [sympy.Integer(0)] * (k + 2))], g)

    g = graph()
    x2_parts = shape.phase2(x2)
    loose = x2_parts["stage"] < sympy.Rational(1, 2)
    tolerances = tuple(g.let(f"tol_{name}", sympy.Piecewise((SETTINGS[f"POLISH_{name}"], loose), (SETTINGS[f"TOL_{name}"], True)))
                       for name in ("MU", "R"))
    y, z, flag, done = ipm_iteration(g, shape, p, 2, x2_parts["y"], x2_parts["z"], x2_parts["done"], x2_parts["sigma"],
                                     tolerances=tolerances)
    make("step2", "one phase II iteration (min |y|^2), to POLISH_MU, POLISH_R before the polish and to TOL_MU, TOL_R "
         "after a refused one", [("p", p), ("x2", x2)],
         [("x2n", y + z + [x2_parts["sigma"], x2_parts["stage"]] + x2_parts["y_polished"] + [done, flag])], g)

    g = graph()
    make("polish_start", "the polish's first iterate: the loose point, the active cones, their duals",
         [("p", p), ("x2", x2)], [("xp", polish_start(g, shape, p, x2))], g)

    g = graph()
    xp = syms("xp", shape.polish_size)
    make("polish_step", "one Newton step on the KKT conditions of the active cones (xp', flag)",
         [("p", p), ("x2", x2), ("xp", xp)], [("xpn", polish_step(g, shape, p, x2, xp))], g)

    g = graph()
    make("polish_end", "phase II's iterate with the polished point when that meets the KKT conditions",
         [("p", p), ("x2", x2), ("xp", xp)], [("x2n", polish_end(g, shape, p, x2, xp))], g)

    g = graph()
    make("warm_end", "the warm start's certificate: (y, 1 when xp meets the unshifted problem's KKT conditions)",
         [("p", p), ("xp", xp)], [("yw", warm_end(g, shape, p, xp))], g)

    g = graph()
    with g.stage("result: y (the polished point at stage 2, else phase II's), infeasible (phase I's t >= 0), "
                 "inaccurate (phase II ended before its tolerance and unpolished, or phase I stopped short)"):
        # infeasible only when phase I converged there; a phase I that stopped early with t >= 0
        # proves nothing, and is reported as inaccurate
        found = sympy.Piecewise((1, x1[k] < 0), (0, True))
        converged1 = sympy.Piecewise((1, sympy.Abs(done1 - 1) < sympy.Rational(1, 2)), (0, True))
        infeasible = g.let("infeasible", (1 - found) * converged1)
        inaccurate = g.let("inaccurate", _max(sympy.Abs(1 - done2), (1 - found) * (1 - converged1)))
    make("finish", "the solution and its status", [("x1", x1), ("x2", x2), ("done1", done1), ("done2", done2)],
         [("y", [sympy.Piecewise((a, x2_parts["stage"] > sympy.Rational(3, 2)), (b, True))
                 for a, b in zip(x2_parts["y_polished"], x2_parts["y"])] + [infeasible, inaccurate])], g)
    return out


def run_solve(shape: Shape, call, p, stop=None):
    """One solve, the order every backend runs the kernels in: start, phase I iterations,
    restart, phase II iterations to the loose tolerance, the polish (polish_start, at most
    POLISH_STEPS Newton steps, polish_end); when it was refused, phase II iterations to the
    tight tolerances and the polish again; finish.  ``call(name, *args)`` evaluates kernel ``name`` and returns its output
    vector (sliceable); ``stop(flag)`` ends a phase at a nonzero flag, skips phase I when start's
    point ends it (done = 1) and phase II's second part when polish_end's point ends it -- the
    C's early stops; None runs every iteration, which gives the same result since an iterate that
    has ended its phase is returned unchanged.  Returns (finish's output [y, infeasible,
    inaccurate], iteration kernel calls per phase: step1, step2 (both parts), (x2, xp): phase
    II's last state and the last polish's iterate, from which ``warm_state`` is made)."""
    def phase(name, x, size, count):
        flag, calls = 0, 0
        for _ in range(count):
            nxt = call(name, p, x)
            x, flag = nxt[:size], nxt[size]
            calls += 1
            if stop is not None and stop(flag):
                break
        return x, flag, calls

    first = call("start", p)
    n1, n2 = shape.state_size(1), shape.state_size(2)
    if stop is not None and stop(first[n1 - 1]):  # start's point ends phase I (step1 returns it, flag 1)
        x1, flag1, calls1 = first[:n1], first[n1 - 1], 0
    else:
        x1, flag1, calls1 = phase("step1", first[:n1], n1, PHASE_ITERATIONS[1])
    x2, _, calls2 = phase("step2", call("restart", p, x1), n2, PHASE_ITERATIONS[2])

    def polish(x2):
        xp = _newton(shape, call, p, x2, call("polish_start", p, x2), stop)
        x2 = call("polish_end", p, x2, xp)
        return x2, x2[n2 - 1], xp

    x2, flag2, xp = polish(x2)
    calls3 = 0
    if stop is None or not stop(flag2):  # refused: on to the tight tolerances
        x2, flag2, calls3 = phase("step2", x2, n2, PHASE_ITERATIONS[3])
        x2, flag2, xp = polish(x2)
    return call("finish", x1, x2, flag1, flag2), {"step1": calls1, "step2": calls2 + calls3}, (x2, xp)


def _newton(shape: Shape, call, p, x2, xp, stop):
    """At most POLISH_STEPS ``polish_step`` calls from xp with x2's shift, ended at the first
    flag ``stop`` accepts (None: every step); the last iterate."""
    for _ in range(POLISH_STEPS):
        nxt = call("polish_step", p, x2, xp)
        xp = nxt[:shape.polish_size]
        if stop is not None and stop(nxt[shape.polish_size]):
            break
    return xp


def warm_state(shape: Shape, x2, xp) -> list:
    """What a solve from the start leaves for the next one to start from (the C's warm[NWARM]):
    the polish's (y, lambda, active) and 1 when that polish was accepted on the unshifted cones
    (stage 2, sigma = 0: a feasible problem), else 0 (an accepted warm start leaves 2).  Numeric
    values only."""
    x = shape.phase2(x2)
    valid = 1.0 if x["stage"] > 1.5 and not x["sigma"] > 0 else 0.0
    return [float(e) for e in xp[:shape.polish_size - 1]] + [valid]


def run_warm(shape: Shape, call, p, warm: list):
    """One solve started from a previous one's (y, lambda, active) -- ``warm``, ``warm_state``'s
    layout; the C's NAME_f_warm -- in the order the C runs it: when warm is valid, at most
    POLISH_STEPS Newton steps (``polish_step`` on the unshifted cones) from it and ``warm_end``'s
    certificate; accepted: y (feasible, accurate); else, or when warm is not valid, ``run_solve``
    from the start.  Numeric ``call`` only.  Returns (finish's output, the new warm state, whether
    the warm start was accepted)."""
    npol, k = shape.polish_size, shape.k
    if warm[npol - 1] > 0.5:
        x2 = [0.0] * shape.state_size(2)  # sigma = 0: the unshifted cones (polish_step reads only sigma)
        xp = _newton(shape, call, p, x2, list(warm[:npol - 1]) + [0.0], lambda flag: flag > 0.5)
        res = call("warm_end", p, xp)
        if res[k] > 0.5:
            return [float(e) for e in res[:k]] + [0.0, 0.0], [float(e) for e in xp[:npol - 1]] + [2.0], True
    out, _, (x2, xp) = run_solve(shape, call, p, stop=lambda flag: flag > 0.5)
    return out, warm_state(shape, x2, xp), False
