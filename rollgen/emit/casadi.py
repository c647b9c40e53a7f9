"""CasADi backend: the model's functions as serialized ``casadi.Function`` objects.

The same CSE'd programs the C backend prints (``program.py``) are translated node by node from
SymPy to CasADi SX; every intermediate maps to one SX node, so common subexpressions stay
shared and CasADi's algorithmic differentiation sees the same computation as the C.  Inputs and
outputs are those of the C functions (dense column vectors; G and J-bar as matrices).  CasADi has
no status codes: where a guard of the C fails (a J-bar block with condition number above
SINGULAR_COND_JBAR, a singular G G^T or dynamics matrix, degenerate rolling, with the double
build's thresholds) every output of the function is NaN, so a CasADi user sees exactly the
states the C refuses.  Soft flags (the infeasible optimal internal force) keep their outputs, as
in the C; the optional compile-time limits of the C controller (MAX_COND_JBAR, MAX_TORQUE) have
no counterpart.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import casadi as ca
import sympy

from ..model.hand import SINGULAR_COND_JBAR, SINGULAR_TOL, HandModel
from ..model.internal import MinNormQP
from .program import Assign, Check, Program

_FUNCS = {
    sympy.sin: ca.sin, sympy.cos: ca.cos, sympy.tan: ca.tan, sympy.exp: ca.exp, sympy.log: ca.log,
    sympy.Abs: ca.fabs, sympy.acos: ca.acos,
}


def min_norm_qp_sx(k: int, m: int, C: list, d: list, tol: float = 1e-9):
    """The QP of runtime/qp.py as an SX expression: the same enumeration of active sets, each
    candidate's feasibility as a 0/1 expression, the least-norm feasible one selected with
    if_else (then the least-violation vertex when none is feasible)."""
    from itertools import combinations

    Cm = ca.reshape(ca.vertcat(*C), k, m).T  # row-major m x k
    dv = ca.vertcat(*d)
    slack = dv - tol * (1 + ca.fabs(dv))
    best_y, best_n, found = ca.SX.zeros(k), ca.SX(ca.inf), ca.SX(0)
    for s in range(k + 1):
        for S in combinations(range(m), s):
            if s == 0:
                y = ca.SX.zeros(k)
                valid = ca.SX(1)
            else:
                Cs = Cm[list(S), :]
                A = ca.mtimes(Cs, Cs.T)
                det = ca.det(A)
                valid = ca.fabs(det) > 1e-14 * ca.fmax(1, ca.mmax(ca.fabs(A))) ** s
                y = ca.mtimes(Cs.T, ca.solve(A, dv[list(S)]))
            feas = valid * ca.mmin(ca.mtimes(Cm, y) - slack >= 0)
            n = ca.sumsqr(y)
            better = feas * (n < best_n)
            best_y = ca.if_else(better, y, best_y)
            best_n = ca.if_else(better, n, best_n)
            found = ca.fmax(found, feas)
    lp_y, lp_t = ca.SX.zeros(k), ca.SX(ca.inf)
    Ct = ca.horzcat(Cm, ca.SX.ones(m))
    for S in combinations(range(m), k + 1):
        A = Ct[list(S), :]
        valid = ca.fabs(ca.det(A)) > 1e-14
        sol = ca.solve(A, dv[list(S)])
        y, t = sol[:k], sol[k]
        feas = valid * ca.mmin(ca.mtimes(Cm, y) + t - slack >= 0)
        better = feas * (t < lp_t)
        lp_y = ca.if_else(better, y, lp_y)
        lp_t = ca.if_else(better, t, lp_t)
    y = ca.if_else(found, best_y, lp_y)
    return [y[i] for i in range(k)], 1 - found


class SXTranslator:
    """SymPy expression -> CasADi SX, with symbols bound to SX values."""

    def __init__(self, env: dict):
        self.env = env
        self._memo: dict = {}
        self._qp: dict = {}

    def __call__(self, expr):
        expr = sympy.sympify(expr)
        if expr in self._memo:
            return self._memo[expr]
        out = self._translate(expr)
        self._memo[expr] = out
        return out

    def _translate(self, e):
        if e.is_Symbol:
            return self.env[e]
        if e.is_Number or e.is_NumberSymbol:
            return ca.SX(float(e))
        if e.is_Add:
            terms = [self(a) for a in e.args]
            out = terms[0]
            for t in terms[1:]:
                out = out + t
            return out
        if e.is_Mul:
            coeff, rest = e.as_coeff_Mul()
            factors = [self(a) for a in sympy.Mul.make_args(rest)]
            out = factors[0]
            for f in factors[1:]:
                out = out * f
            if coeff == -1:
                return -out
            return out if coeff == 1 else float(coeff) * out
        if e.is_Pow:
            b, p = self(e.base), e.exp
            if p.is_Integer:
                n = int(p)
                if n == -1:
                    return 1 / b
                if n == 2:
                    return b * b
                return b ** n if n > 0 else 1 / (b ** (-n))
            if p == sympy.Rational(1, 2):
                return ca.sqrt(b)
            if p == sympy.Rational(-1, 2):
                return 1 / ca.sqrt(b)
            return b ** self(p)
        if isinstance(e, sympy.Piecewise):  # (value, condition) pairs, the last condition True
            out = self(e.args[-1][0])
            for val, cond in reversed(e.args[:-1]):
                out = ca.if_else(self(cond), self(val), out)
            return out
        if isinstance(e, sympy.core.relational.Relational):
            lhs, rhs = self(e.lhs), self(e.rhs)
            ops = {">=": lambda a, b: a >= b, ">": lambda a, b: a > b, "<=": lambda a, b: a <= b, "<": lambda a, b: a < b}
            return ops[e.rel_op](lhs, rhs)
        if isinstance(e, (sympy.Max, sympy.Min)):
            op = ca.fmax if isinstance(e, sympy.Max) else ca.fmin
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = op(out, a)
            return out
        if isinstance(e, MinNormQP):
            index, k, m, *rest = e.args
            key = tuple(rest)
            if key not in self._qp:
                vals = [self(a) for a in rest]
                self._qp[key] = min_norm_qp_sx(int(k), int(m), vals[: int(k) * int(m)], vals[int(k) * int(m):])
            y, status = self._qp[key]
            return y[int(index)] if int(index) >= 0 else status
        for sf, cf in _FUNCS.items():
            if isinstance(e, sf):
                return cf(self(e.args[0]))
        raise TypeError(f"no CasADi translation for {type(e).__name__}: {e}")


def casadi_function(model: HandModel, prog: Program) -> ca.Function:
    """The program of one function as a casadi.Function named NAME_fn."""
    env, in_sx, in_names = {}, [], []
    for arg, syms, _ in prog.fn.inputs:
        if isinstance(syms, list):
            v = ca.SX.sym(arg, len(syms))
            for k, s in enumerate(syms):
                env[s] = v[k]
        else:
            v = ca.SX.sym(arg)
            env[syms] = v
        in_sx.append(v)
        in_names.append(arg)
    tr = SXTranslator(env)
    valid = None  # 1 where every guard of the C passes
    for st in prog.body:
        if isinstance(st, Assign):
            env[st.sym] = tr(st.expr)
        elif isinstance(st, Check) and not st.guard.soft:
            gd = st.guard
            value = tr(gd.value)
            ok = (value if gd.positive else ca.fabs(value)) > guard_tolerance(gd.code) * tr(gd.scale)
            valid = ok if valid is None else ca.logic_and(valid, ok)
    outs, out_names = [], []
    for (arg, exprs), (_, m, _) in zip(prog.outputs, prog.fn.outputs):
        flat = [tr(e) for e in exprs]
        mat = ca.vertcat(*flat) if flat else ca.SX(0, 1)
        if m.cols > 1:  # row-major flattened -> a rows x cols matrix
            mat = ca.reshape(mat, m.cols, m.rows).T
        if valid is not None and mat.numel():
            mat = ca.if_else(valid, mat, ca.SX.nan(*mat.shape))
        outs.append(mat)
        out_names.append(arg)
    return ca.Function(f"{model.name}_{prog.fn.name}", in_sx, outs, in_names, out_names)


def guard_tolerance(code: str) -> float:
    """The double C build's default tolerance for a guard of status ``code`` (source.c.jinja)."""
    if code == "SINGULAR_JBAR":  # |det A| > 2 / (L + 1/L) * |A|_F^2 / 2  <=>  cond_2(A) < L
        return 2.0 / (SINGULAR_COND_JBAR + 1.0 / SINGULAR_COND_JBAR)
    return SINGULAR_TOL["double"]


CASADI_FUNCTIONS = ["control", "forward_dynamics", "contact_rates", "grasp_map", "hand_jacobian", "reference",
                    "internal_force", "grasp_quality", "contact_frames", "constraint_residual"]


def casadi_functions_of(model: HandModel, programs: dict[str, Program]) -> dict[str, ca.Function]:
    return {n: casadi_function(model, programs[n]) for n in CASADI_FUNCTIONS if n in programs}


def render_casadi(model: HandModel, programs: dict[str, Program]) -> dict[str, bytes]:
    """{NAME_fn.casadi: serialized bytes} for every function."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="rollgen-casadi-") as tmp:
        for name, f in casadi_functions_of(model, programs).items():
            path = os.path.join(tmp, f"{model.name}_{name}.casadi")
            f.save(path)
            out[f"{model.name}_{name}.casadi"] = Path(path).read_bytes()
    return out
