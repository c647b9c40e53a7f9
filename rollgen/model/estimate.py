"""The state estimate's kernels (planar hands): prediction and damped Gauss-Newton steps.

``NAME_estimate`` (templates/c/source.c.jinja, docs/interface.md §3.2.1) finds the object pose
X and the contact coordinates xi_o, xi_f from measured joint angles q by damped Gauss-Newton
steps on the contact constraints (CHS 2.6, 2.10), from a prediction by the rolling rates.  Two
kernels, straight-line programs over the hand's graph emitted as static C functions (as the
internal-force solver's iterations are), do all of it (``kernels``):

* ``estimate_predict``, once per call: the Euler prediction z_e from prev, Xdot and the rolling
  rates at z_e with the measured q, qdot, and from them the trapezoidal prediction z_p -- O(dt^3)
  per sample, which is what makes the estimate exact where the constraints leave a freedom (two
  fingers' sliding) -- in one pass: the trapezoid's end-point rates at z_e, within O(dt^2) of the
  state, keep its order;
* ``estimate_step``, per step: one damped Gauss-Newton step (``gauss_newton_step``) from z
  towards z_p, then Xdot at the new iterate by least squares on Jbar qdot = G^T Xdot (CHS 3.1,
  3.8).

Each model quantity is taken at the kernel's point by ``at_point``, which defines anew only the
intermediates that depend on what the point replaces: the sines and cosines of q and of the
iterate are kernel inputs computed once per call, and those of an angle moved by a small
increment (xi from prev by dt xidot, the iterate by dz) are rotated from the known ones
(``EstimateModel.rotated``), not recomputed by sincos.

With z = (x, y, theta, xi_o (NC), xi_f (NC)), r(z; q) the residual of the contact constraints,
W and D the weights that measure point rows and positions in hand lengths (1/L, normals and
angles 1):

    minimise |W r(z)|^2 + lambda |D (z - z_p)|^2 + w_X |D_X (X - X_meas)|^2
    step:    (J^T W^2 J + lambda D^2 + w_X D_X^2) dz = -(J^T W^2 r + lambda D^2 (z - z_p)
                                                        + w_X D_X^2 (X - X_meas))

with J = dr/dz (``constraint_jacobian``).  The unknowns are ordered contact by contact, then X:
contact i's rows depend only on X and its own (xi_o,i, xi_f,i), so the matrix is an arrow whose
Cholesky factor has no fill-in.  lambda > 0 makes it positive definite whatever J."""

from __future__ import annotations

import sympy

from .graph import Graph
from .linalg import cholesky_solve

# the kernels' weights input: [1/L, lambda (NAME_ESTIMATE_DAMPING), w_X (NAME_ESTIMATE_POSE_WEIGHT, 0 without a
# pose), dt, the guards' tolerance (NAME_SINGULAR_TOL: rolling and G G^T as in the generated functions)]
WEIGHTS = ("inv_length", "damping", "pose_weight", "dt", "tol")


def gauss_newton_step(g: Graph, residual: sympy.Matrix, jac: sympy.Matrix, z: list, z_pred: list, pose_meas: list,
                      weights: list) -> tuple[sympy.Matrix, sympy.Expr, sympy.Expr, list]:
    """One damped Gauss-Newton step of the estimate (see the module's docstring).

    Inputs: the residual r (4 NC: per contact p_o - p_f, then n_o + n_f) and its Jacobian with
    respect to z (4 NC x (3 + 2 NC)), the unknowns z at which both are taken, the prediction z_p,
    the measured pose X_meas (3), and ``weights`` = [1/L, lambda, w_X].
    Outputs: z + dz (3 + 2 NC, z's order), max |D dz| (the step in hand lengths and radians),
    max |W r| (the residual at z, in hand lengths) and dz.
    Example: one contact-free unknown (a row of zeros in J) moves to its prediction in one step."""
    inv_l, lam, w_x = weights
    nz, nr = len(z), residual.rows
    nc = (nz - 3) // 2
    d = [inv_l, inv_l] + [sympy.Integer(1)] * (nz - 2)  # positions in hand lengths, angles and xi as they are
    w = [inv_l if (k % 4) < 2 else sympy.Integer(1) for k in range(nr)]  # point rows, then normal rows
    order = [v for i in range(nc) for v in (3 + i, 3 + nc + i)] + [0, 1, 2]  # contact by contact, then X
    with g.stage("estimate: one damped Gauss-Newton step on the contact constraints (CHS 2.6, 2.10): "
                 "(J^T W^2 J + lambda D^2 + w_X D_X^2) dz = -gradient"):
        wr = [g.let(f"est_wr{k}", w[k] * residual[k]) for k in range(nr)]
        wj = [[g.let(f"est_wj{k}_{c}", w[k] * jac[k, c]) if jac[k, c] != 0 else sympy.Integer(0) for c in range(nz)]
              for k in range(nr)]
        n = len(order)
        H = sympy.zeros(n, n)
        rhs = sympy.zeros(n, 1)
        for a, ca in enumerate(order):
            prior = lam * d[ca] ** 2
            grad = prior * (z[ca] - z_pred[ca])
            if ca < 3:
                prior += w_x * d[ca] ** 2
                grad += w_x * d[ca] ** 2 * (z[ca] - pose_meas[ca])
            rhs[a] = g.let(f"est_g{a}", -(sympy.Add(*[wj[k][ca] * wr[k] for k in range(nr)]) + grad))
            for b_, cb in enumerate(order[: a + 1]):
                e = sympy.Add(*[wj[k][ca] * wj[k][cb] for k in range(nr)]) + (prior if a == b_ else 0)
                H[a, b_] = H[b_, a] = g.let(f"est_H{b_}_{a}", e) if e != 0 else sympy.Integer(0)
        dz_ordered = cholesky_solve(g, H, rhs, "est_L")
        dz = [sympy.Integer(0)] * nz
        for a, ca in enumerate(order):
            dz[ca] = dz_ordered[a]
        z_new = sympy.Matrix([g.let(f"est_z{c}", z[c] + dz[c]) for c in range(nz)])
        step = sympy.Max(*[sympy.Abs(d[c] * dz[c]) for c in range(nz)], evaluate=False)
        rmax = sympy.Max(*[sympy.Abs(e) for e in wr], evaluate=False)
    return z_new, step, rmax, dz


# -- the kernels of NAME_estimate ---------------------------------------------------------------

class sin_small(sympy.Function):
    """sin d for a small angle |d| <= SMALL_ANGLE (a Taylor polynomial the C printer writes out
    for its precision, exact to rounding there); no evaluation, no derivative (the estimate only
    rotates known sines and cosines by it)."""
    nargs = 1


class cos_small(sympy.Function):
    """cos d for |d| <= SMALL_ANGLE (see ``sin_small``)."""
    nargs = 1


# the largest angle the sines and cosines of the estimate's kernels are rotated by (rad): the
# Taylor polynomials of sin_small and cos_small (emit/c.py) are exact to rounding below it; the C
# recomputes by sincos what moved further
SMALL_ANGLE = 1.0 / 64.0


def at_point(g: Graph, exprs, subs: dict, tag: str) -> list:
    """``exprs`` (over the hand's graph) with the inputs and placeholders of ``subs`` replaced:
    every intermediate that depends on one of them is defined anew (``name_tag``), every other
    one is shared as it is.  Placeholders may be replaced too (s_theta by a kernel's input):
    their definition (sin theta) is then not copied.  The copies carry no guards (a kernel has
    none: its caller tests what the kernel returns)."""
    exprs = [sympy.sympify(e) for e in exprs]
    m = dict(subs)
    for s in g.closure(exprs):
        if s in m:
            continue
        e = g.defs[s]
        if e.free_symbols & m.keys():
            m[s] = g.let(f"{s.name}_{tag}", e.xreplace(m))
    return [e.xreplace(m) for e in exprs]


def point(est: "EstimateModel", z, tz, q, tq, qdot=None, twist=None) -> dict:
    """The substitution that puts the model at one point of the estimate: z = (X, xi_o, xi_f),
    the sines and cosines of its angles and of the joint angles given (the graph's placeholders
    replaced: a kernel reads them instead of calling sincos), q, and qdot and the twist when
    given."""
    subs = dict(zip(est.z, z))
    for (s, c), (vs, vc) in zip(est.z_trig, zip(tz[0::2], tz[1::2])):
        subs[s], subs[c] = vs, vc
    subs.update(zip(est.q, q))
    for (s, c), (vs, vc) in zip(est.q_trig, zip(tq[0::2], tq[1::2])):
        subs[s], subs[c] = vs, vc
    if qdot is not None:
        subs.update(zip(est.qdot, qdot))
    if twist is not None:
        subs.update(zip(est.twist, twist))
    return subs


class EstimateModel:
    """What the estimate's kernels take from the hand's model: the state's parts, the angles
    whose sine and cosine the graph has as placeholders, and the quantities at a point."""

    def __init__(self, g: Graph, state: list, nq: int, nc: int, quantities: dict, jac: sympy.Matrix):
        self.g, self.nq, self.nc = g, nq, nc
        self.state = state
        self.pose, self.twist = state[0:3], state[3:6]
        self.q, self.qdot = state[6 : 6 + nq], state[6 + nq : 6 + 2 * nq]
        self.xi = state[6 + 2 * nq :]
        self.z = [*self.pose, *self.xi]
        pairs = g._trig_pairs()
        angle = {s: g.defs[s].args[0] for s in pairs}
        self.z_trig = [(s, c) for s, c in pairs.items() if angle[s] in self.z]  # (s, c) placeholders
        self.z_angles = [self.z.index(angle[s]) for s, _ in self.z_trig]  # their index in z
        self.q_trig = [(s, c) for s, c in pairs.items() if angle[s] in self.q]
        self.q_angles = [self.q.index(angle[s]) for s, _ in self.q_trig]
        self.residual, self.jac = quantities["residual"], jac
        self.rates, self.G, self.Jbar = quantities["xi_dot"], quantities["G"], quantities["Jbar"]
        rolling = [gd for gd in g.guards.values() if gd.code == "DEGENERATE_ROLLING"]
        self.rolling = [(gd.value, gd.scale) for gd in rolling]  # kappa_o + kappa_f > tol (kappa_o^2 + kappa_f^2)

    def rotated(self, s0, c0, d, name: str) -> tuple:
        """sin and cos of a + d from those of a and a small increment d (|d| <= SMALL_ANGLE): the
        angle-sum formulas with sin_small d, cos_small d (no sincos call)."""
        g = self.g
        sd, cd = g.let(f"sd_{name}", sin_small(d)), g.let(f"cd_{name}", cos_small(d))
        return g.let(f"s_{name}", s0 * cd + c0 * sd), g.let(f"c_{name}", c0 * cd - s0 * sd)

    def rates_at(self, subs: dict, tol, tag: str) -> tuple[list, sympy.Expr]:
        """The contact rates (rolling, ERRATA E2) at a point and whether every contact can roll
        there (kappa_o + kappa_f > tol (kappa_o^2 + kappa_f^2), the test of NAME_contact_rates)."""
        vals = at_point(self.g, [*self.rates, *(e for v in self.rolling for e in v)], subs, tag)
        n = len(self.rates)
        rates, checks = vals[:n], vals[n:]
        ok = sympy.And(*[checks[2 * i] > tol * checks[2 * i + 1] for i in range(len(self.rolling))])
        return rates, ok

    def twist_at(self, subs: dict, tol, tag: str) -> tuple[list, sympy.Expr]:
        """Xdot by least squares on Jbar qdot = G^T Xdot: (G G^T) Xdot = G (Jbar qdot) (CHS 3.1,
        3.8), the symmetric 3x3 solved by cofactors; and whether G G^T is regular there
        (det > tol S_00 S_11 S_22, the test of the generated functions)."""
        g = self.g
        vals = at_point(g, [*self.G, *self.Jbar], subs, tag)
        G = sympy.Matrix(3, self.G.cols, vals[: self.G.rows * self.G.cols])
        Jb = sympy.Matrix(self.Jbar.rows, self.Jbar.cols, vals[self.G.rows * self.G.cols :])
        qdot = sympy.Matrix([subs.get(v, v) for v in self.qdot])
        with g.stage("estimate: Xdot by least squares, (G G^T) Xdot = G Jbar qdot (CHS 3.1, 3.8)"):
            v = sympy.Matrix([g.let(f"est_v_{tag}{i}", e) for i, e in enumerate(Jb * qdot)])
            rhs = [g.let(f"est_Gv_{tag}{i}", e) for i, e in enumerate(G * v)]
            S = {(i, j): g.let(f"est_S_{tag}{i}_{j}", (G[i, :] * G[j, :].T)[0]) for i in range(3) for j in range(i, 3)}
            s = lambda i, j: S[(min(i, j), max(i, j))]  # noqa: E731
            cof = {(0, 0): s(1, 1) * s(2, 2) - s(1, 2) ** 2, (0, 1): s(0, 2) * s(1, 2) - s(0, 1) * s(2, 2),
                   (0, 2): s(0, 1) * s(1, 2) - s(0, 2) * s(1, 1), (1, 1): s(0, 0) * s(2, 2) - s(0, 2) ** 2,
                   (1, 2): s(0, 1) * s(0, 2) - s(0, 0) * s(1, 2), (2, 2): s(0, 0) * s(1, 1) - s(0, 1) ** 2}
            cof = {k: g.let(f"est_cof_{tag}{k[0]}_{k[1]}", e) for k, e in cof.items()}
            cf = lambda i, j: cof[(min(i, j), max(i, j))]  # noqa: E731
            det = g.let(f"est_det_{tag}", s(0, 0) * cf(0, 0) + s(0, 1) * cf(0, 1) + s(0, 2) * cf(0, 2))
            idet = g.let(f"est_idet_{tag}", 1 / det)
            xd = [g.let(f"est_Xdot_{tag}{i}", sympy.Add(*[cf(i, j) * rhs[j] for j in range(3)]) * idet)
                  for i in range(3)]
        return xd, det > tol * s(0, 0) * s(1, 1) * s(2, 2)


def _flag(cond) -> sympy.Expr:
    """1 where cond holds, else 0 (a kernel's outputs are reals)."""
    return sympy.Piecewise((sympy.Integer(1), cond), (sympy.Integer(0), True))


def kernels(est: EstimateModel, params) -> dict:
    """The two kernels of NAME_estimate (docs/interface.md §3.2.1):

    ``estimate_predict`` (once per call): the sines and cosines of the measured joint angles;
    the Euler prediction z_e = z_prev + dt zdot_prev (the rolling rates at prev); at z_e with the
    measured q and qdot, Xdot_e (least squares) and the rates zdot_e; the trapezoidal prediction
    z_p = z_prev + dt (zdot_prev + zdot_e) / 2 (z_e where a contact cannot roll or G G^T is
    singular, at prev or at z_e); the sines and cosines of z_e's angles -- those whose sine and
    cosine at prev the rates needed rotated from there by dt xidot (``rotated``), the others by a
    sincos call.  out = [z_e (NZ), z_p (NZ), s, c of the joint angles (2 NQA), s, c of z_e's
    angles (2 NZA), the largest rotation (rad; above SMALL_ANGLE the caller recomputes them)].

    ``estimate_step`` (per Gauss-Newton step): one damped step from z (its sines and cosines
    given) towards the constraints with the prediction z_p as prior (``gauss_newton_step``); the
    sines and cosines of z + dz rotated from z's by dz (valid when the step, which bounds every
    angle's |dz|, is at most SMALL_ANGLE); Xdot by least squares there.
    out = [z + dz (NZ), max |D dz|, max |W r|, s, c of z + dz's angles (2 NZA), Xdot (3),
    1 if G G^T is regular there else 0]."""
    from .hand import Function

    g = est.g
    nz, ns, nq = len(est.z), len(est.state), est.nq
    nza, nqa = len(est.z_trig), len(est.q_trig)
    sym = lambda base, n: [sympy.Symbol(f"{base}_{j}", real=True) for j in range(n)]  # noqa: E731
    prev, qm, qdm, wts = sym("prev", ns), sym("qm", nq), sym("qdm", nq), sym("wts", len(WEIGHTS))
    z, tz, tq, zp, pm = sym("ez", nz), sym("etz", 2 * nza), sym("etq", 2 * nqa), sym("zp", nz), sym("pm", 3)
    g.reserve("prev", "q", "qdot", "wts", "z", "tz", "tq", "zp", "pm", "out",
              *(v.name for v in prev + qm + qdm + wts + z + tz + tq + zp + pm))
    inv_l, lam, w_x, dt, tol = wts
    P = ("params", params, "runtime parameters")

    # -- prediction -------------------------------------------------------------------------
    with g.stage("estimate: the prediction by the rolling rates at prev (ERRATA E2)"):
        at_prev = {s_: p for s_, p in zip(est.state, prev)}
        trig_prev = {}  # z-angle index -> (s, c) at prev
        for (s_, c_), k in zip(est.z_trig, est.z_angles):
            v = at_prev[est.z[k]]
            trig_prev[k] = (g.let(f"{s_.name}_prev", sympy.sin(v)), g.let(f"c{s_.name[1:]}_prev", sympy.cos(v)))
            at_prev[s_], at_prev[c_] = trig_prev[k]
        rates0, ok0 = est.rates_at(at_prev, tol, "prev")
        used = set(g.closure(rates0)) | {a for r in rates0 for a in sympy.sympify(r).free_symbols}
        z_prev = [at_prev[v] for v in est.z]
        zd0 = [at_prev[v] for v in est.twist] + [sympy.Piecewise((r, ok0), (0, True)) for r in rates0]
        dze = [g.let(f"est_dze{k}", dt * zd0[k]) for k in range(nz)]
        ze = [g.let(f"est_ze{k}", z_prev[k] + dze[k]) for k in range(nz)]
    with g.stage("estimate: sines and cosines of the joint angles and of the prediction's angles"):
        trig_q = []
        for (s_, _), k in zip(est.q_trig, est.q_angles):
            trig_q += [g.let(f"{s_.name}_m", sympy.sin(qm[k])), g.let(f"c{s_.name[1:]}_m", sympy.cos(qm[k]))]
        trig_e, turns = [], []
        for (s_, _), k in zip(est.z_trig, est.z_angles):
            sp_, cp_ = trig_prev[k]
            if sp_ in used or cp_ in used:  # computed at prev for the rates: rotate it by dt xidot
                trig_e += est.rotated(sp_, cp_, dze[k], f"{s_.name[2:]}_e")
                turns.append(sympy.Abs(dze[k]))
            else:
                trig_e += [g.let(f"{s_.name}_e", sympy.sin(ze[k])), g.let(f"c{s_.name[1:]}_e", sympy.cos(ze[k]))]
        turn = sympy.Max(*turns, evaluate=False) if len(turns) > 1 else (turns[0] if turns else sympy.Integer(0))
    at_e = point(est, ze, trig_e, qm, trig_q, qdm)
    xd_e, ok_g = est.twist_at(at_e, tol, "e")
    rates_e, ok_e = est.rates_at({**at_e, **dict(zip(est.twist, xd_e))}, tol, "e")
    with g.stage("estimate: the trapezoidal prediction z_p = z_prev + dt (zdot_prev + zdot_e) / 2"):
        zd_e = [*xd_e, *rates_e]
        ok = sympy.And(ok0, ok_g, ok_e)
        zpred = [g.let(f"est_zp{k}", sympy.Piecewise((z_prev[k] + dt / 2 * (zd0[k] + zd_e[k]), ok), (ze[k], True)))
                 for k in range(nz)]
    predict = Function("estimate_predict", "the predictions of the state estimate, the joint angles' sines and cosines",
                       [], [("prev", prev, "previous estimate"), ("q", qm, "measured joint angles"),
                            ("qdot", qdm, "measured joint rates"), ("wts", wts, "[1/L, damping, pose weight, dt, tol]"), P],
                       [("out", sympy.Matrix([*ze, *zpred, *trig_q, *trig_e, turn]),
                         "[z_e, z_p, s, c of the joint angles, s, c of z_e's angles, largest rotation]")])

    # -- one Gauss-Newton step ----------------------------------------------------------------
    vals = at_point(g, [*est.residual, *est.jac], point(est, z, tz, qm, tq), "it")
    nr = est.residual.rows
    residual = sympy.Matrix(vals[:nr])
    jac = sympy.Matrix(nr, nz, vals[nr:])
    z_new, step, rmax, dz = gauss_newton_step(g, residual, jac, z, zp, pm, [inv_l, lam, w_x])
    with g.stage("estimate: sines and cosines at the new iterate, rotated by dz"):
        trig_new = []
        for j, ((s_, _), k) in enumerate(zip(est.z_trig, est.z_angles)):
            trig_new += est.rotated(tz[2 * j], tz[2 * j + 1], dz[k], f"{s_.name[2:]}_new")
    xd_new, ok_new = est.twist_at(point(est, list(z_new), trig_new, qm, tq, qdm), tol, "new")
    step_fn = Function("estimate_step", "one damped Gauss-Newton step of the state estimate, and Xdot at the new iterate",
                       [], [("z", z, "iterate"), ("tz", tz, "s, c of its angles"), ("q", qm, "measured joint angles"),
                            ("tq", tq, "s, c of the joint angles"), ("qdot", qdm, "measured joint rates"),
                            ("zp", zp, "prediction"), ("pm", pm, "measured pose"),
                            ("wts", wts, "[1/L, damping, pose weight, dt, tol]"), P],
                       [("out", sympy.Matrix([*z_new, step, rmax, *trig_new, *xd_new, _flag(ok_new)]),
                         "[z + dz, max |D dz|, max |W r|, s, c of its angles, Xdot, G G^T regular]")])
    return {"estimate_predict": predict, "estimate_step": step_fn}
