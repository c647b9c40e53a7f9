"""CasADi backend: the model's functions as serialized ``casadi.Function`` objects.

The same CSE'd programs the C backend prints (``program.py``) are translated node by node from
SymPy to CasADi SX; every intermediate maps to one SX node, so common subexpressions stay
shared and CasADi's algorithmic differentiation sees the same computation as the C.  Inputs and
outputs are those of the C functions (dense column vectors; G and J-bar as matrices).  Guards
have no CasADi counterpart: a singular configuration gives inf/nan outputs instead of a status.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import casadi as ca
import sympy

from ..model.hand import HandModel
from .program import Assign, Program

_FUNCS = {
    sympy.sin: ca.sin, sympy.cos: ca.cos, sympy.tan: ca.tan, sympy.exp: ca.exp, sympy.log: ca.log,
    sympy.Abs: ca.fabs,
}


class SXTranslator:
    """SymPy expression -> CasADi SX, with symbols bound to SX values."""

    def __init__(self, env: dict):
        self.env = env
        self._memo: dict = {}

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
    for st in prog.body:
        if isinstance(st, Assign):
            env[st.sym] = tr(st.expr)
    outs, out_names = [], []
    for (arg, exprs), (_, m, _) in zip(prog.outputs, prog.fn.outputs):
        flat = [tr(e) for e in exprs]
        mat = ca.vertcat(*flat) if flat else ca.SX(0, 1)
        if m.cols > 1:  # row-major flattened -> a rows x cols matrix
            mat = ca.reshape(mat, m.cols, m.rows).T
        outs.append(mat)
        out_names.append(arg)
    return ca.Function(f"{model.name}_{prog.fn.name}", in_sx, outs, in_names, out_names)


CASADI_FUNCTIONS = ["control", "forward_dynamics", "contact_rates", "grasp_map", "hand_jacobian", "reference",
                    "internal_force", "contact_frames", "constraint_residual"]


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
