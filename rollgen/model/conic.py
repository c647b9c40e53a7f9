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
  (shifted) cones whatever the iteration count.

Each iteration is one kernel call: a fixed, straight-line program (the Cholesky factorization of
the small reduced KKT matrix unrolled), so a solve costs at most ``PHASE_ITERATIONS`` calls.  Each
call tests the point it steps to (duality measure and dual residual below the tolerances,
relative to the problem's own scale) and says so, so a phase ends with the step that converges;
the state carries that as ``done``, and an iterate that has converged is returned unchanged.

Kernels (each a ``Function`` over its own ``Graph``; states x1 = (y, t, z, done) and
x2 = (y, z, sigma, done), ``Shape.state_size``):
    start(p) -> x1                    phase I's first iterate (done = 1: phase I skipped)
    step1(p, x1) -> (x1', flag)       one phase I iteration
    restart(p, x1) -> x2              phase II's first iterate (sigma carried in x2, done = 0)
    step2(p, x2) -> (x2', flag)       one phase II iteration
    finish(x1, x2, flag1, flag2) -> (y, infeasible, inaccurate)
flag: 0 stepped, 1 converged (x' the step's point, which meets the tolerances, or x unchanged
when x had converged already: done), 2 the step would leave the cones by rounding (x unchanged;
the phase stops there, inaccurate).  Callers stop a phase at the first nonzero flag, and need
not call step1 at all when start's done is 1 (step1 would return x1 with flag 1).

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
PHASE_ITERATIONS = {1: 20, 2: 25}  # at most this many iterations per phase
TOLERANCES = {  # converged: mu < TOL_MU * scale and |r_x| < TOL_R * max(1, |z|), or mu < FLOOR * scale;
    # infeasible: phase II's shift sigma = t* + SHIFT_MARGIN (1 + t*) (wide enough for the precision)
    "double": {"TOL_MU": 1e-11, "TOL_R": 1e-9, "FLOOR": 1e-14, "TINY": 1e-30, "DET_FLOOR": 1e-15,
               "SHIFT_MARGIN": 1e-6},
    "float": {"TOL_MU": 1e-5, "TOL_R": 1e-4, "FLOOR": 1e-7, "TINY": 1e-30, "DET_FLOOR": 1e-7,
              "SHIFT_MARGIN": 1e-3},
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

    def state_size(self, phase: int) -> int:  # phase I: (y, t, z, done); phase II: (y, z, sigma, done)
        return self.variables(phase) + self.rows(phase) + (2 if phase == 2 else 1)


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


def _cholesky_solve(g: Graph, H: list, name: str):
    """A solver for H x = b (H n x n symmetric positive definite, unrolled, pivots floored)."""
    n = len(H)
    L = [[sympy.Integer(0)] * n for _ in range(n)]
    inv = []
    for j in range(n):
        piv = H[j][j] - sympy.Add(*[L[j][p] ** 2 for p in range(j)])
        piv = g.let(f"{name}_piv{j}", _max(piv, SETTINGS["DET_FLOOR"] * H[j][j] + SETTINGS["TINY"]))
        inv.append(g.let(f"{name}_inv{j}", 1 / sympy.sqrt(piv)))
        for i in range(j + 1, n):
            L[i][j] = g.let(f"{name}_{i}_{j}", (H[i][j] - sympy.Add(*[L[i][p] * L[j][p] for p in range(j)])) * inv[j])

    def solve(b: list, tag: str) -> list:
        w = []
        for i in range(n):
            w.append(g.let(f"{name}_{tag}w{i}", (b[i] - sympy.Add(*[L[i][p] * w[p] for p in range(i)])) * inv[i]))
        x = [None] * n
        for i in reversed(range(n)):
            x[i] = g.let(f"{name}_{tag}x{i}", (w[i] - sympy.Add(*[L[p][i] * x[p] for p in range(i + 1, n)])) * inv[i])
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


def ipm_iteration(g: Graph, shape: Shape, p: list, phase: int, x: list, z: list, done_in, sigma=None,
                  extra_done=None):
    """One predictor-corrector iteration of ``phase``'s program from a strictly feasible (x, z):
    (x', z', flag, done').  done_in: 1 when (x, z) has ended the phase (x' = x, flag 1); else flag
    1 when the step's point meets the tolerances (x' is that point), 0 when it does not, 2 when it
    is not strictly inside (x' = x); done' = 1 for flag 1."""
    T = SETTINGS
    G, h, P, q = conic_problem(shape, p, phase, sigma)
    blocks = shape.blocks(phase)
    m, n = len(G), len(x)
    nu = len(blocks)

    def converged(s, x, z, tag):
        """1 when (x, z) with slacks s meets the tolerances (mu < TOL_MU scale and |r_x| < TOL_R
        max(1, |z|), or mu < FLOOR scale, scale = max(1, s_0 z_0 of every cone)), else 0."""
        gz = g_transpose(g, shape, p, phase, z, f"{tag}g")
        rx = [g.let(f"{tag}rx{j}", P[j] * x[j] + q[j] + e) for j, e in enumerate(gz)]
        mu = g.let(f"{tag}mu", g.let(f"{tag}sz", _dot(s, z)) / nu)
        scale = g.let(f"{tag}scale", _max(1, *[s[o] * z[o] for o, _ in blocks]))
        zmax = _max(1, *[z[o] for o, _ in blocks])  # max |z_r|: z is inside its cones (z_0 >= |z_r|)
        rmax = _max(*[sympy.Abs(e) for e in rx])
        test = _min(_max(mu / (T["TOL_MU"] * scale), rmax / (T["TOL_R"] * zmax)), mu / (T["FLOOR"] * scale))
        if extra_done is not None:
            test = _min(test, extra_done(x))
        return g.let(f"{tag}done", sympy.Piecewise((1, test < 1), (0, True)))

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
        solve = _cholesky_solve(g, H, "L")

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
        done_try = converged(s_try, x_try, z_try, "t")
        # a step rounding would take outside, once mu is within NEAR of the tolerance, ends the phase as converged
        near = mu < NEAR * T["TOL_MU"] * scale
        half = sympy.Rational(1, 2)
        flag = g.let("flag", sympy.Piecewise((1, done > half), (done_try, ok > half), (1, near), (2, True)))
        take = sympy.And(done < half, ok > half)
        x_new = [sympy.Piecewise((b, take), (a, True)) for a, b in zip(x, x_try)]
        z_new = [sympy.Piecewise((b, take), (a, True)) for a, b in zip(z, z_try)]
        done_out = sympy.Piecewise((1, sympy.Abs(flag - 1) < half), (0, True))
    return x_new, z_new, flag, done_out


# -- the five kernels -------------------------------------------------------------------------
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
    """The five kernels of the solver for one problem shape (built once per shape)."""
    from .hand import Function  # the hand module imports this one

    def syms(name, n):  # element j of input array ``name`` (the C prints it as name[j])
        return [sympy.Symbol(f"{name}_{j}", real=True) for j in range(n)]

    n1, n2 = shape.state_size(1), shape.state_size(2)
    m1, m2 = shape.rows(1), shape.rows(2)
    k, v1 = shape.k, shape.variables(1)
    b1, b2 = shape.blocks(1), shape.blocks(2)
    p = syms("p", shape.data_size)
    x1, x2 = syms("x1", n1), syms("x2", n2)
    done1, done2 = sympy.Symbol("done1", real=True), sympy.Symbol("done2", real=True)
    out: dict[str, Kernel] = {}

    def graph():  # no intermediate may take an argument's name
        g = Graph()
        g.reserve("p", "x1", "x2", "out", "done1", "done2", *(v.name for v in p + x1 + x2))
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
    make("restart", "phase II's first iterate (y, z, sigma, done = 0)", [("p", p), ("x1", x1)],
         [("x2", list(y) + z + [sigma, sympy.Integer(0)])], g)

    g = graph()
    sigma = x2[k + m2]
    y, z, flag, done = ipm_iteration(g, shape, p, 2, x2[:k], x2[k:k + m2], x2[n2 - 1], sigma)
    make("step2", "one phase II iteration (min |y|^2)", [("p", p), ("x2", x2)], [("x2n", y + z + [sigma, done, flag])],
         g)

    g = graph()
    with g.stage("result: y, infeasible (phase I's t >= 0), inaccurate (a phase stopped before its tolerance: "
                 "flag 0 at the iteration limit, 2 at a rejected step)"):
        # infeasible only when phase I converged there; a phase I that stopped early with t >= 0
        # proves nothing, and is reported as inaccurate
        found = sympy.Piecewise((1, x1[k] < 0), (0, True))
        converged1 = sympy.Piecewise((1, sympy.Abs(done1 - 1) < sympy.Rational(1, 2)), (0, True))
        infeasible = g.let("infeasible", (1 - found) * converged1)
        inaccurate = g.let("inaccurate", _max(sympy.Abs(1 - done2), (1 - found) * (1 - converged1)))
    make("finish", "the solution and its status", [("x1", x1), ("x2", x2), ("done1", done1), ("done2", done2)],
         [("y", list(x2[:k]) + [infeasible, inaccurate])], g)
    return out


def run_solve(shape: Shape, call, p, stop=None):
    """One solve, the order every backend runs the kernels in: start, phase I iterations,
    restart, phase II iterations, finish.  ``call(name, *args)`` evaluates kernel ``name`` and
    returns its output vector (sliceable); ``stop(flag)`` ends a phase at a nonzero flag and skips
    phase I when start's point ends it (done = 1) -- the C's early stops; None runs every
    iteration, which gives the same result since an iterate that has ended its phase is returned
    unchanged.  Returns (finish's output [y, infeasible, inaccurate], iteration kernel calls per
    phase)."""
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
    n1 = shape.state_size(1)
    if stop is not None and stop(first[n1 - 1]):  # start's point ends phase I (step1 returns it, flag 1)
        x1, flag1, calls1 = first[:n1], first[n1 - 1], 0
    else:
        x1, flag1, calls1 = phase("step1", first[:n1], n1, PHASE_ITERATIONS[1])
    x2, flag2, calls2 = phase("step2", call("restart", p, x1), shape.state_size(2), PHASE_ITERATIONS[2])
    return call("finish", x1, x2, flag1, flag2), {"step1": calls1, "step2": calls2}
