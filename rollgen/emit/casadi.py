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
from functools import lru_cache
from pathlib import Path

import casadi as ca
import sympy

from ..model import conic
from ..model.hand import SINGULAR_COND_JBAR, SINGULAR_TOL, HandModel
from .program import Assign, Check, Program, kernel_programs

_FUNCS = {
    sympy.sin: ca.sin, sympy.cos: ca.cos, sympy.tan: ca.tan, sympy.exp: ca.exp, sympy.log: ca.log,
    sympy.Abs: ca.fabs, sympy.acos: ca.acos,
}


@lru_cache(maxsize=None)
def conic_kernels_sx(shape: conic.Shape) -> dict[str, ca.Function]:
    """The solver kernels of model/conic.py as CasADi Functions (double settings), kept as call
    nodes (never inlined) so each solve costs the kernels' size once, not once per iteration."""
    out = {}
    progs = kernel_programs(shape)
    for name, k in conic.kernels(shape).items():
        prog = progs[name]
        env = {sym: ca.SX(conic.TOLERANCES["double"][key]) for key, sym in conic.SETTINGS.items()}
        ins = []
        for arg, syms, _ in k.fn.inputs:
            v = ca.SX.sym(arg, len(syms)) if isinstance(syms, list) else ca.SX.sym(arg)
            for j, sym in enumerate(syms if isinstance(syms, list) else [syms]):
                env[sym] = v[j]
            ins.append(v)
        tr = SXTranslator(env)
        for st in prog.body:
            env[st.sym] = tr(st.expr)
        outs = [ca.vertcat(*[tr(e) for e in exprs]) for _, exprs in prog.outputs]
        out[name] = ca.Function(f"socp_{name}", ins, outs, {"never_inline": True})
    return out


def conic_solve_sx(shape: conic.Shape, data: list) -> list:
    """One solve as SX: the kernels called in ``conic.run_solve`` order, every iteration of each
    phase (a converged iterate stays unchanged, so this equals the C's early stop)."""
    K = conic_kernels_sx(shape)
    res, _, _ = conic.run_solve(shape, lambda name, *args: K[name](*args), ca.vertcat(*data))
    return [res[j] for j in range(shape.k + 2)]


class SXTranslator:
    """SymPy expression -> CasADi SX, with symbols bound to SX values."""

    def __init__(self, env: dict):
        self.env = env
        self._memo: dict = {}
        self._solves: dict = {}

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
        if isinstance(e, (sympy.And, sympy.Or)):
            op = ca.logic_and if isinstance(e, sympy.And) else ca.logic_or
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = op(out, a)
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
        if isinstance(e, conic.ConicSolve):
            index, nc, dt, k, *data = e.args
            key = tuple(data)
            if key not in self._solves:
                self._solves[key] = conic_solve_sx(conic.Shape(int(nc), int(dt), int(k)), [self(a) for a in data])
            out = self._solves[key]
            return out[int(index)] if int(index) >= 0 else out[int(k) - 1 - int(index)]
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
