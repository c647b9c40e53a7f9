"""C backend: a small config, a printer, and jinja2 templates (templates/c/).

Python decides what to emit -- a plain description of each function (signature, input
unpacking, statements, guards, outputs, documentation) -- and the templates decide how it
looks.  The printer turns SymPy expressions into C99 with no pow() for small integer and
half-integer powers, literals of the configured real type, and float maths (sinf, sqrtf, ...)
in the float build."""

from __future__ import annotations

import re

from dataclasses import dataclass

import sympy
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter

from .. import __version__
from ..model.hand import SINGULAR_COND_JBAR, SINGULAR_TOL, STATUS_CODES, HandModel, status_codes
from ..model import conic
from ..model.estimate import SMALL_ANGLE, EstimateModel
from .program import Assign, Check, Program, affine_after_solve, build_graph_program, kernel_programs, solver_costs
from . import estimate
from .scale import object_size
from .templates import environment


@dataclass(frozen=True)
class CConfig:
    """What differs between the double and the float build."""

    real: str  # "double" | "float"
    singular_tol: float  # NAME_SINGULAR_TOL: precision-based, every guard but the J-bar blocks'
    singular_cond_jbar: float = SINGULAR_COND_JBAR  # NAME_SINGULAR_COND_JBAR: the same in both builds

    @property
    def sympy_type(self):
        return float64 if self.real == "double" else float32

    def literal(self, value: float) -> str:
        if self.real == "double":
            text = repr(float(value))
        else:
            text = f"{float(value):.9g}"
        if "e" not in text and "." not in text and "inf" not in text and "nan" not in text:
            text += ".0"
        return text + ("F" if self.real == "float" else "")


CONFIGS = {real: CConfig(real, tol) for real, tol in SINGULAR_TOL.items()}

# Guard tolerance per status code (macros of source.c.jinja, derived from the header's settings):
# the J-bar blocks by their condition-number limit, everything else by the precision-based TOL.
GUARD_TOL = {"SINGULAR_JBAR": "GUARD_TOL_JBAR"}
# The optional policy limits of NAME_control (status 8 and 9), each enabled by defining its macro.
POLICY_LIMITS = {"ILL_CONDITIONED_JBAR": "MAX_COND_JBAR", "TORQUE_LIMIT": "MAX_TORQUE"}

# sin and cos kernels on [-pi/4, pi/4]: sin r = r + r^3 S(r^2), cos r = 1 - r^2/2 + r^4 C(r^2),
# coefficients fitted by weighted least squares on Chebyshev nodes in 40-digit arithmetic (max
# relative error 2.2e-16 and 1.6e-16 in double, 1.2e-7 in float), after a Cody-Waite reduction by
# pi/2 whose three parts are exact for |x| <= limit; beyond it the emitted code calls libm.  The
# quadrant k = nearest integer of x 2/pi comes from an integer conversion, (long)(x 2/pi + offset +
# 1/2) - offset with offset > limit 2/pi (a power of two): no floating-point identity that
# reassociation could fold (the (y + 1.5 2^52) - 1.5 2^52 trick is y under -fassociative-math).
SINCOS = {
    "double": {"S": [-0.1666666666666663, 0.008333333333321907, -0.00019841269829452244, 2.755731358095979e-06,
                     -2.505074222357712e-08, 1.5895943103357368e-10],
               "C": [0.04166666666666659, -0.0013888888888872505, 2.480158728855358e-05, -2.755731410296429e-07,
                     2.0875691483269687e-09, -1.1358093609276402e-11],
               "pio2": [1.5707963276654482, -8.705515692000731e-10, -3.50343439808993e-19],
               "two_over_pi": 0.6366197723675814, "offset": 65536, "limit": 1e5},
    "float": {"S": [-0.16666654339337098, 0.008332148256325672, -0.00019513932562159234],
              "C": [0.04166666661763362, -0.001388888337097561, 2.4799431579181647e-05, -2.720371851826126e-07],
              "pio2": [1.5703125, 0.0004837512969970703, 7.549790126404332e-08],
              "two_over_pi": 0.6366197723675814, "offset": 8192, "limit": 1e4},
}


# sin d = d S(d^2), cos d = C(d^2) for the estimate's small rotations |d| <= 1/64 (model/estimate.py
# SMALL_ANGLE): Taylor coefficients up to the first term above rounding at 1/64 (the next one is
# 1/64^4 / 120 = 5e-10 of d in float, 1/64^6 / 5040 = 3e-15 of d in double: below half an ulp of
# the sums they enter, which are of order 1).
SMALL_SIN = {"float": [1.0, -1.0 / 6.0], "double": [1.0, -1.0 / 6.0, 1.0 / 120.0]}
SMALL_COS = {"float": [1.0, -0.5, 1.0 / 24.0], "double": [1.0, -0.5, 1.0 / 24.0, -1.0 / 720.0]}


def estrin(coeffs: list[float], var: str, lit) -> str:
    """sum c_i var^i by Estrin's scheme: pairs (c_2i + c_2i+1 var) combined with var^2, var^4, ...
    -- the same operations as Horner's rule with a dependency chain of log2(n) instead of n."""
    terms = [f"({t})" if t.startswith("-") else t for t in (lit(c) for c in coeffs)]
    power = var
    while len(terms) > 1:
        terms = [f"({terms[i]} + ({power} * {terms[i + 1]}))" if i + 1 < len(terms) else terms[i]
                 for i in range(0, len(terms), 2)]
        power = f"({power} * {power})"
    return terms[0]

class Printer(C99CodePrinter):
    """C99 printer for rollgen: no pow() for integer or half-integer powers up to 8, exact
    literals of the configured real type, named locals for symbols."""

    def __init__(self, config: CConfig, names: dict[sympy.Symbol, str], prefix: str = ""):
        super().__init__({"type_aliases": {real: config.sympy_type}})
        self.config = config
        self.names = names
        self.prefix = prefix  # Max and Min print as calls of the source's NAME_fmax, NAME_fmin
        self.helpers: set[str] = set()  # ... and those that were printed are listed here

    def doprint(self, expr, assign_to=None):
        # rationals print as one literal of the real type (0.6, not (3.0/5.0))
        expr = sympy.sympify(expr)
        rats = {r: sympy.Float(r, 17) for r in expr.atoms(sympy.Rational) if not r.is_Integer}
        return super().doprint(expr.xreplace(rats) if rats else expr, assign_to)

    def _print_Symbol(self, expr):
        return self.names.get(expr, expr.name)

    def _print_Rational(self, expr):
        return self.config.literal(float(expr))

    def _print_Integer(self, expr):  # a real literal: no int operand in real arithmetic (MISRA 10.4)
        return self.config.literal(float(expr))

    def _print_Add(self, expr, order=None):
        """Terms joined by + and -, every product, quotient or power in parentheses: the
        precedence is explicit (MISRA 12.1); the order of evaluation is SymPy's, as before."""
        out = ""
        for k, term in enumerate(self._as_ordered_terms(expr, order=order)):
            neg = term.could_extract_minus_sign()
            body = -term if neg else term
            text = self._print(body)
            if isinstance(body, (sympy.Mul, sympy.Pow, sympy.Add)) and not text.startswith("("):
                text = f"({text})"
            out += (("-" if neg else "") + text) if k == 0 else ((" - " if neg else " + ") + text)
        return out

    def _print_Float(self, expr):
        return self.config.literal(float(expr))

    def _print_NumberSymbol(self, expr):
        return self.config.literal(float(expr))

    _print_Pi = _print_NumberSymbol
    _print_Exp1 = _print_NumberSymbol

    def _print_Piecewise(self, expr):
        """Inline ((c1) ? (v1) : ... (vn)), the last condition True (no statement form)."""
        *pairs, (last, _) = expr.args
        out = f"({self._print(last)})"
        for val, cond in reversed(pairs):
            out = f"(({self._print(cond)}) ? ({self._print(val)}) : {out})"
        return out

    def _print_Relational(self, expr):
        """Both sides in parentheses unless atoms (MISRA 12.1)."""
        def side(e):
            text = self._print(e)
            return text if (e.is_Atom or text.startswith("(")) and not text.startswith("-") else f"({text})"

        op = {"==": "==", "!=": "!=", "<": "<", "<=": "<=", ">": ">", ">=": ">="}[expr.rel_op]
        return f"{side(expr.lhs)} {op} {side(expr.rhs)}"

    def _print_And(self, expr):
        """Every operand in parentheses (MISRA 12.1)."""
        return " && ".join(f"({self._print(a)})" for a in sorted(expr.args, key=sympy.default_sort_key))

    def _print_Or(self, expr):
        return " || ".join(f"({self._print(a)})" for a in sorted(expr.args, key=sympy.default_sort_key))

    def _print_Not(self, expr):
        return f"!({self._print(expr.args[0])})"

    def _print_sin_small(self, expr):
        """sin d, |d| <= SMALL_ANGLE (model/estimate.py): Taylor to d^3 (float), d^5 (double) --
        the first omitted term is below the rounding of the result there."""
        return f"({self._small_arg(expr)} * {estrin(SMALL_SIN[self.config.real], self._small_sq(expr), self.config.literal)})"

    def _print_cos_small(self, expr):
        """cos d, |d| <= SMALL_ANGLE: Taylor to d^4 (float), d^6 (double)."""
        return estrin(SMALL_COS[self.config.real], self._small_sq(expr), self.config.literal)

    def _small_arg(self, expr) -> str:
        text = self._print(expr.args[0])
        return text if expr.args[0].is_Atom and not text.startswith("-") else f"({text})"

    def _small_sq(self, expr) -> str:
        a = self._small_arg(expr)
        return f"({a} * {a})"

    def _print_Max(self, expr):
        return self._print_extremum(expr, "fmax")

    def _print_Min(self, expr):
        return self._print_extremum(expr, "fmin")

    def _print_extremum(self, expr, kind: str) -> str:
        """A balanced tree of NAME_fmax (NAME_fmin) calls: static inline functions of the source
        with fmax's NaN rule, not libm's fmaxf, which a Cortex-M4 calls out of line."""
        if not self.prefix:
            return super()._print_Max(expr) if kind == "fmax" else super()._print_Min(expr)
        self.helpers.add(kind)

        def tree(args):
            if len(args) == 1:
                return self._print(args[0])
            half = len(args) // 2
            return f"{self.prefix}_{kind}({tree(args[:half])}, {tree(args[half:])})"

        return tree(list(expr.args))

    def _fn(self, name: str) -> str:
        return name + ("f" if self.config.real == "float" else "")

    def _mulpow(self, base: str, n: int) -> str:
        return "(" + "*".join([base] * n) + ")" if n > 1 else base

    def _print_Pow(self, expr):
        b, e = expr.base, expr.exp
        if e.is_Float and float(2 * e).is_integer():  # 1/2 came through as 0.5
            e = sympy.Rational(int(2 * e), 2)
        base = self.parenthesize(b, sympy.printing.precedence.PRECEDENCE["Atom"], strict=True)
        one = self.config.literal(1.0)
        if e.is_Integer and 1 <= abs(int(e)) <= 8:
            m = self._mulpow(base, abs(int(e)))
            return m if e > 0 else f"({one}/{m})"
        if e.is_Rational and e.q == 2 and abs(e.p) <= 9:
            root = f"{self._fn('sqrt')}({self._print(b)})"
            k = (abs(int(e.p)) - 1) // 2
            m = "*".join([base] * k + [root])
            return m if e > 0 else f"({one}/({m}))"
        return f"{self._fn('pow')}({self._print(b)}, {self._print(e)})"


def nan_probe(values: list[str], zero: str = "0.0") -> str:
    """A C expression that is 0 when every value is finite and NaN otherwise: the balanced sum
    of (v * 0), branch-free with short dependency chains (v * 0 is NaN exactly for NaN and inf).
    Not (v - v): reassociation (-fassociative-math, which clang reveals by no macro) cancels
    v - v to 0, while v * 0 folds only where NaN is not honoured (-ffinite-math-only, refused by
    an #error).  Regrouped by reassociation to (a + b + ...) * 0, the probe can only raise a false
    alarm (a sum of huge finite values overflowing), never miss a NaN or an infinity."""
    terms = [f"({v} * {zero})" for v in values]
    while len(terms) > 1:
        terms = [f"({terms[i]} + {terms[i + 1]})" if i + 1 < len(terms) else terms[i]
                 for i in range(0, len(terms), 2)]
    return terms[0]


def _is_truth(expr) -> bool:
    """A comparison or logical combination (a temporary the CSE made of a condition): held in a
    bool, not a real, so that no real is ever tested for truth (-Wfloat-equal) and conditions are
    essentially Boolean (MISRA 10.x, 14.4)."""
    return isinstance(expr, (sympy.core.relational.Relational, sympy.logic.boolalg.BooleanFunction))


def describe_solver(name: str, shape: conic.Shape, config: CConfig) -> dict:
    """The template's view of the internal-force solver: each kernel of model/conic.py as a
    static function (its inputs are arrays, its symbols print as p[j], x1[j]), the loop counts,
    the sizes and the settings macros."""
    NAME = name.upper()
    names = {sym: f"{NAME}_IPM_{key}" for key, sym in conic.SETTINGS.items()}
    pr = Printer(config, names, prefix=name)
    progs = kernel_programs(shape)
    kernels = [describe_kernel(kname, k.graph, k.fn, pr, names, progs[kname])
               for kname, k in conic.kernels(shape).items()]
    costs = solver_costs(shape)
    return {
        "symbol": f"{name}_socp", "nc": shape.nc, "dt": shape.dt, "k": shape.k, "np": shape.data_size,
        "n1": shape.state_size(1), "n2": shape.state_size(2), "npolish": shape.polish_size,
        "sigma": shape.phase2_parts()["sigma"][0], "stage": shape.phase2_parts()["stage"][0],
        "iterations": conic.PHASE_ITERATIONS, "polish_steps": conic.POLISH_STEPS,
        "kernels": kernels, "worst_ops": costs["worst"], "warm_ops": costs["warm"],
        "warm_accepted_ops": costs["warm_accepted"],
        "ball": f"{conic.BALL_RADIUS:g}", "freeze": f"{conic.FREEZE:g}",
        "settings": [{"name": f"{NAME}_IPM_{key}", "value": config.literal(v)}
                     for key, v in conic.TOLERANCES[config.real].items()],
        "helpers": sorted(pr.helpers),
    }


class SharedTrig:
    """Every sin/cos pair of a program from one NAME_sincos call, emitted into ``body`` where
    the angle is first used; where the model names the pair (s_theta, c_theta = sin, cos of
    theta) the call writes those variables directly."""

    def __init__(self, prog: Program, pr: Printer, body: list):
        self.pr, self.body = pr, body
        self.named: dict = {}
        for st in prog.body:
            if isinstance(st, Assign) and isinstance(st.expr, (sympy.sin, sympy.cos)):
                self.named.setdefault(st.expr.args[0], {})["s" if isinstance(st.expr, sympy.sin) else "c"] = st.sym
        self.trig: dict = {}  # angle -> {"s": symbol, "c": symbol} holding its sine and cosine

    def replace(self, expr):
        """expr with sin(a), cos(a) replaced by the results of a NAME_sincos call."""
        found = sorted(expr.atoms(sympy.sin, sympy.cos), key=sympy.default_sort_key)
        if not found:
            return expr
        subs = {}
        for f in found:
            arg = f.args[0]
            if arg not in self.trig:
                k = len(self.trig)
                names = self.named.get(arg, {})
                out = {p: names.get(p, sympy.Symbol(f"sc{k}_{p}", real=True)) for p in ("s", "c")}
                self.trig[arg] = out
                self.body.append({"kind": "sincos", "arg": self.pr.doprint(arg), "s": self.pr.doprint(out["s"]),
                                  "c": self.pr.doprint(out["c"])})
            subs[f] = self.trig[arg]["s" if isinstance(f, sympy.sin) else "c"]
        return expr.xreplace(subs)

    def defines(self, st) -> bool:
        """A named sin or cos stage: defined (with its partner) by one call; nothing else to print."""
        if isinstance(st.expr, (sympy.sin, sympy.cos)) and st.sym in self.named[st.expr.args[0]].values():
            self.replace(st.expr)
            return True
        return False


def describe_kernel(kname: str, graph, fn, pr: Printer, names: dict, program: Program | None = None) -> dict:
    """A static kernel of the source: a straight-line program over ``graph`` whose array inputs
    are read in place (their symbols print as arg[j]) and whose outputs go to out[]; no guards
    (a kernel's callers check what it returns)."""
    for arg, syms, _ in fn.inputs:
        if isinstance(syms, list):
            names.update({sym: f"{arg}[{j}]" for j, sym in enumerate(syms)})
    prog = program or build_graph_program(graph, fn)
    body, last = [], None
    sc = SharedTrig(prog, pr, body)
    for st in prog.body:
        if isinstance(st, Check):
            raise ValueError(f"kernel {kname}: a guarded intermediate ({st.guard.what}) is not supported in a kernel")
        note = graph.notes.get(st.sym) if st.named else None
        if note and note != last:
            body.append({"kind": "comment", "text": note})
            last = note
        if sc.defines(st):
            continue
        body.append({"kind": "assign", "name": pr.doprint(st.sym), "expr": pr.doprint(sc.replace(st.expr)),
                     "truth": _is_truth(st.expr)})
    outputs = [{"name": arg, "exprs": [pr.doprint(sc.replace(sympy.sympify(e))) for e in exprs]}
               for arg, exprs in prog.outputs]
    unused = [arg for arg, syms, _ in fn.inputs if isinstance(syms, list) and not set(syms) & set(prog.used_inputs)]
    return {"name": kname, "doc": fn.doc, "body": body, "outputs": outputs, "ops": prog.ops,
            "args": [arg for arg, _, _ in fn.inputs], "unused": unused}


def describe_estimator(model: HandModel, programs: dict[str, Program], config: CConfig) -> dict | None:
    """The template's view of NAME_estimate (planar hands; None for spatial ones): sizes, the
    length scale that weights points against normals, the settings macros, the worst-case cost."""
    if model.layout.dim != 2 or "constraint_jacobian" not in programs:
        return None
    NAME = model.name.upper()
    nc = model.layout.nc
    names: dict = {}
    pr = Printer(config, names, prefix=model.name)
    progs = estimate.kernel_programs(model)
    kernels = {k: describe_kernel(k, model.graph, model.kernels[k], pr, names, progs[k]) for k in estimate.KERNELS}
    sizes = {arg: len(syms) for arg, syms, _ in model.kernels["estimate_step"].inputs}
    nz, nza, nqa = 3 + 2 * nc, sizes["tz"] // 2, sizes["tq"] // 2
    nq, nstate, nparam = model.layout.nq, len(model.state), len(model.params)
    zero = config.literal(0.0)
    probe = nan_probe([f"q[{k}]" for k in range(nq)] + [f"qdot[{k}]" for k in range(nq)]
                      + [f"prev[{k}]" for k in range(nstate)] + [f"params[{k}]" for k in range(nparam)] + ["dt"], zero)
    angles = [str(k) for k in _estimate_angles(model)]
    return {"symbol": f"{model.name}_estimate", "nz": nz, "nza": nza, "nqa": nqa, "angles": angles,
            "input_probe": probe, "pose_probe": nan_probe([f"pose[{k}]" for k in range(3)], zero),
            "small_angle": config.literal(SMALL_ANGLE),
            "predict": kernels["estimate_predict"], "predict_symbol": f"{model.name}_estimate_predict",
            "step": kernels["estimate_step"], "step_symbol": f"{model.name}_estimate_step",
            "helpers": sorted(pr.helpers),
            "length": config.literal(object_size(model.spec)),
            "settings": [{"name": f"{NAME}_ESTIMATE_{k}", "value": str(v[config.real]) if k == "ITERATIONS"
                          else config.literal(v[config.real])} for k, v in estimate.SETTINGS.items()],
            "ops": estimate.worst_ops(model, config.real)}


def _estimate_angles(model: HandModel) -> list[int]:
    """The index in z = (X, xi_o, xi_f) of each angle whose sine and cosine the estimate's
    kernels pass (their order in tz)."""
    est = EstimateModel(model.graph, model.state, model.nq, model.nc, model.quantities, sympy.zeros(0, 0))
    return est.z_angles


_IDENT = re.compile(r"\b[A-Za-z_][A-Za-z_0-9]*\b")


def split_at_solve(body: list, unpack: list, outputs: list, args: list) -> dict | None:
    """A function that calls the internal-force solver, cut at the call: the statements before
    it become a function of their own (NAME_f_model, out of line), which writes the solver's
    data and the values the rest reads (``keep``: with ``affine_after_solve``, the outputs at
    y = 0 and their derivatives in y) into the caller's arrays.  The solver's frame then stacks
    on the caller's small one, not on the model's.  None for a function without a solver call
    (or with more than one)."""
    at = [k for k, b in enumerate(body) if b["kind"] == "socp"]
    if len(at) != 1:
        return None
    pre, solve, post = body[:at[0]], body[at[0]], body[at[0] + 1:]
    defined = []
    for b in pre:
        defined += [b["name"]] if b["kind"] == "assign" else [b["s"], b["c"]] if b["kind"] == "sincos" else []
    texts = [b.get("expr", "") + " " + b.get("value", "") + " " + b.get("scale", "") for b in post]
    texts += [e for o in outputs for e in o["exprs"]]
    used_after = {w for t in texts for w in _IDENT.findall(t)}
    keep = [n for n in defined if n in used_after]
    truth = {b["name"] for b in pre if b["kind"] == "assign" and b["truth"]}
    if truth & set(keep):
        return None  # a truth value carried across the call: not supported (none today)
    used_before = {w for b in pre for t in (b.get("expr", ""), b.get("value", ""), b.get("scale", ""), b.get("arg", ""))
                   for w in _IDENT.findall(t)} | {w for e in solve["p"] for w in _IDENT.findall(e)}
    inputs = [a for a in args if not a["out"]]
    return {
        "pre": pre, "post": post, "socp": solve, "keep": keep,
        "unpack_pre": [u for u in unpack if u["name"] in used_before],
        "unpack_post": [u for u in unpack if u["name"] in used_after],
        "inputs": inputs,
        "unused": [a["name"] for a in inputs if a["array"] and not any(
            u["expr"].startswith(a["name"] + "[") for u in unpack if u["name"] in used_before)],
        "flags": any(b["kind"] == "flag" for b in pre),
    }


def describe_function(model: HandModel, prog: Program, config: CConfig) -> dict:
    """The template's view of one function: everything decided, nothing formatted."""
    name = model.name
    prog = affine_after_solve(prog)
    fn = prog.fn
    names: dict[sympy.Symbol, str] = {}
    unpack, args, probes = [], [], []
    for arg, syms, doc in fn.inputs:
        if isinstance(syms, list):
            args.append({"name": arg, "const": True, "array": True, "doc": doc, "size": len(syms), "out": False})
            probes += [f"{arg}[{k}]" for k in range(len(syms))]
            for k, s in enumerate(syms):
                if s in prog.used_inputs:
                    unpack.append({"name": s.name, "expr": f"{arg}[{k}]"})
        else:
            args.append({"name": arg, "const": False, "array": False, "doc": doc, "size": 1, "out": False})
            probes.append(arg)
    pr = Printer(config, names, prefix=name)
    NAME = name.upper()
    policy = fn.name == "control"  # the optional limits (status 8, 9) are the controller's
    body, last_note, solves = [], None, {}
    sc = SharedTrig(prog, pr, body)
    with_sincos = sc.replace

    for st in prog.body:
        if isinstance(st, Assign):
            note = model.graph.notes.get(st.sym) if st.named else None
            if note and note != last_note:
                body.append({"kind": "comment", "text": note})
                last_note = note
            if sc.defines(st):
                continue
            if isinstance(st.expr, conic.ConicSolve):
                # one solver call per distinct problem; its components are read from the result
                index, nc, dt, k, *data = st.expr.args
                key = tuple(data)
                if key not in solves:
                    solves[key] = f"socp{len(solves)}"
                    body.append({"kind": "socp", "id": solves[key], "k": int(k),
                                 "p": [pr.doprint(e) for e in data], "shape": (int(nc), int(dt), int(k))})
                slot = int(index) if int(index) >= 0 else int(k) - 1 - int(index)
                body.append({"kind": "assign", "name": pr.doprint(st.sym), "expr": f"{solves[key]}_out[{slot}]",
                             "truth": False})
                continue
            body.append({"kind": "assign", "name": pr.doprint(st.sym), "expr": pr.doprint(with_sincos(st.expr)),
                         "truth": _is_truth(st.expr)})
        elif isinstance(st, Check):
            gd = st.guard
            code = f"{name.upper()}_ERR_{gd.code}"
            body.append({"kind": "flag" if gd.soft else "guard", "value": pr.doprint(gd.value),
                         "scale": pr.doprint(gd.scale), "code": code, "what": c_string(gd.what),
                         "finger": -1 if gd.finger is None else gd.finger, "positive": gd.positive,
                         "tol": f"{NAME}_{GUARD_TOL.get(gd.code, 'GUARD_TOL')}",
                         "cond_limit": policy and gd.code == "SINGULAR_JBAR"})
    outputs = []
    for (arg, exprs), (_, m, doc) in zip(prog.outputs, fn.outputs):
        args.append({"name": arg, "const": False, "array": True, "doc": doc, "size": len(exprs), "out": True})
        outputs.append({"name": arg, "size": len(exprs), "shape": list(m.shape),
                        "exprs": [pr.doprint(with_sincos(sympy.sympify(e))) for e in exprs]})
    split = split_at_solve(body, unpack, outputs, args)
    codes = sorted({g.code for g in prog.guards}, key=lambda c: STATUS_CODES[c][0])
    optional = []
    if policy and "SINGULAR_JBAR" in codes:
        optional.append(("ILL_CONDITIONED_JBAR", POLICY_LIMITS["ILL_CONDITIONED_JBAR"]))
    torque = outputs[0]["name"] if policy else None
    if torque:
        optional.append(("TORQUE_LIMIT", POLICY_LIMITS["TORQUE_LIMIT"]))
    return {
        "name": fn.name,
        "symbol": f"{name}_{fn.name}",
        "doc": fn.doc,
        "equations": fn.equations,
        "args": args,
        "input_probe": nan_probe(probes, config.literal(0.0)),
        "output_probe": nan_probe([f"{o['name']}_v[{k}]" for o in outputs for k in range(o["size"])],
                                  config.literal(0.0)),
        "unpack": unpack,
        "body": body,
        "outputs": outputs,
        "ops": prog.ops,
        "solves": sum(1 for b in body if b["kind"] == "socp"),
        "split": split,
        "status": ["OK", "NONFINITE_INPUT", *codes, "NONFINITE_OUTPUT"],
        "optional_status": optional,  # (code, macro): returned only when the macro is defined
        "torque_limit": torque,  # the output NAME_MAX_TORQUE bounds
        "helpers": sorted(pr.helpers),
    }


def build_id(spec_sha256: str, real: str, internal_force: str) -> str:
    """The build's identity (NAME_BUILD_ID): 32 bits of the sha256 of the spec's sha256, rollgen's
    version, the real type and the internal-force mode -- what makes NAME.h and NAME.c a pair."""
    import hashlib

    key = f"{spec_sha256} {__version__} {real} {internal_force}".encode()
    return "0x" + hashlib.sha256(key).hexdigest()[:8].upper() + "UL"


def render_c(model: HandModel, programs: dict[str, Program], real_type: str = "double") -> dict[str, str]:
    """{filename: text} of the C emitter for one hand: NAME.h and NAME.c."""
    config = CONFIGS[real_type]
    spec = model.spec
    env = environment()
    functions = [describe_function(model, p, config) for p in programs.values()]
    shapes = {b["shape"] for f in functions for b in f["body"] if b["kind"] == "socp"}
    assert len(shapes) <= 1, shapes  # one internal-force problem per hand
    socp = describe_solver(spec.name, conic.Shape(*shapes.pop()), config) if shapes else None
    est = describe_estimator(model, programs, config)
    ctx = {
        "name": spec.name,
        "NAME": spec.name.upper(),
        "real": config.real,
        "real_t": f"{spec.name}_real",
        "description": spec.description,
        "version": __version__,
        "sha256": spec.sha256,
        "nq": spec.nq,
        "nref": len(model.ref),
        "dim": getattr(spec, "space", 2),
        "nc": spec.nc,
        "nstate": len(model.state),
        "nparam": len(model.params),
        "state": [s.name for s in model.state],
        "layout": [{"name": n, "value": v, "doc": d} for n, v, d in model.layout.macros()],
        "ref": [s.name for s in model.ref],
        "params": [{"name": p.name, "default": config.literal(p.default)} for p in spec.params],
        "status": [{"name": k, "code": c, "meaning": m} for k, (c, m) in status_codes(model.layout.dim).items()],
        "tol": config.literal(config.singular_tol),
        "cond_jbar": config.literal(config.singular_cond_jbar),
        "functions": functions,
        "joint_finger": [i for i, f in enumerate(spec.fingers) for _ in f.joints],
        "fingers": [f.name for f in spec.fingers],
        "indices": index_macros(model),
        "lit": config.literal,
        "fabs": "fabs" + ("f" if config.real == "float" else ""),
        "fn": (lambda n: n + ("f" if config.real == "float" else "")),
        "sincos": _sincos_context(config),
        "socp": socp,
        "estimate": est,
        "helpers": sorted({h for d in [*functions, socp or {}, est or {}] for h in d.get("helpers", [])}),
        "internal_force": model.internal_force,
        "build_id": build_id(spec.sha256, config.real, model.internal_force),
    }
    header = env.get_template("c/header.h.jinja").render(ctx)
    source = env.get_template("c/source.c.jinja").render(ctx)
    return {f"{spec.name}.h": header, f"{spec.name}.c": source}


# Units of the controller's built-in runtime parameters (the spec's own are the spec's).
PARAM_UNITS = {"kp": "1/s^2", "kv": "1/s", "grasp_force": "N", "mu_margin": "1 (friction coefficient)",
               "f_min": "N"}


def index_macros(model: HandModel) -> list[dict]:
    """The header's index macros, one group per array: {"title", "entries": [(SUFFIX, index,
    unit and meaning)]}, NAME_<SUFFIX> = index.  Every element of state, ref, params, acc, fc / fN,
    xi_dot, frames, residual and grasp_quality's out gets its own index; G and Jbar get
    row-major element macros (NAME_G_AT, NAME_JBAR_AT)."""
    spec, lay = model.spec, model.layout
    dim = lay.dim
    kinds = [j.kind for f in spec.fingers for j in f.joints]
    fingers = [f.name for f in spec.fingers]
    state = [s.name for s in model.state]
    ang = "rad" if dim == 2 else "quaternion component"
    q_unit = {"revolute": ("rad", "rad/s", "rad/s^2"), "prismatic": ("m", "m/s", "m/s^2")}
    xi = "contact parameter of the spec's curve" if dim == 2 else "contact parameter of the spec's surface"
    seg_unit = {"position": "m", "orientation": ang, "velocity": "m/s", "angular_velocity": "rad/s",
                "xi_o": xi + ", object", "xi_f": xi + ", fingertip"}
    st = []
    for seg in ("position", "orientation", "velocity", "angular_velocity", "q", "qdot", "xi_o", "xi_f"):
        for k in range(lay.state[seg].start, lay.state[seg].stop):
            j = k - lay.state[seg].start
            unit = (q_unit[kinds[j]][0 if seg == "q" else 1] + (" (joint angle)" if kinds[j] == "revolute" else
                                                               " (joint position)")) if seg in ("q", "qdot") \
                else seg_unit[seg]
            st.append((f"STATE_{state[k].upper()}", k, unit))
    ref_unit = {"pose_d": ["m"] * dim + [ang] * (lay.npose - dim),
                "twist_d": ["m/s"] * dim + ["rad/s"] * (lay.ntwist - dim),
                "accel_d": ["m/s^2"] * dim + ["rad/s^2"] * (lay.ntwist - dim)}
    ref = [s.name for s in model.ref]
    rf = [(f"REF_{ref[k].upper()}", k, unit) for seg in ("pose_d", "twist_d", "accel_d")
          for k, unit in zip(range(lay.ref[seg].start, lay.ref[seg].stop), ref_unit[seg])]
    pr = [(f"PARAM_{p.name.upper()}", k, PARAM_UNITS.get(p.name, "a runtime parameter of the spec"))
          for k, p in enumerate(spec.params)]
    twist_dot = [r[:-2] for r in ref[lay.ref["accel_d"].start:lay.ref["accel_d"].stop]]  # xddot_d -> xddot
    acc = [(f"ACC_{n.upper()}", k, u) for k, (n, u) in enumerate(zip(twist_dot, ref_unit["accel_d"]))]
    acc += [(f"ACC_QDDOT_{state[lay.state['q'].start + j][2:].upper()}", lay.ntwist + j, q_unit[kinds[j]][2])
            for j in range(lay.nq)]
    axes = "XYZ"[:dim]
    fc = [(f"FC_{f.upper()}_{a}", dim * i + k, "N, base frame, the force finger " + f + " exerts on the object")
          for i, f in enumerate(fingers) for k, a in enumerate(axes)]
    xid = [(f"XI_DOT_{state[k].upper()}", k - lay.state["xi"].start, "1/s (rate of the contact parameter)")
           for k in range(lay.state["xi"].start, lay.state["xi"].stop)]
    frames = [(f"FRAMES_{f.upper()}_{part}_{a}", 2 * dim * i + dim * h + k, unit)
              for i, f in enumerate(fingers) for h, (part, unit) in enumerate((("P", "m, contact point, base frame"),
                                                                              ("N", "1, inward unit normal, base frame")))
              for k, a in enumerate(axes)]
    res = [(f"RESIDUAL_{f.upper()}_{part}_{a}", 2 * dim * i + dim * h + k, unit)
           for i, f in enumerate(fingers)
           for h, (part, unit) in enumerate((("DP", "m, p_o - p_f (CHS 2.6)"), ("DN", "1, n_o + n_f (CHS 2.10)")))
           for k, a in enumerate(axes)]
    quality = [("QUALITY_SIGMA_MIN", 0, "smallest singular value of G Jbar^-T (CHS 3.12)"),
               ("QUALITY_SIGMA_MAX", 1, "largest singular value of G Jbar^-T (CHS 3.13)"),
               ("QUALITY_COND_JBAR", 2, "condition number of Jbar")]
    return [
        {"title": "state[] (NSTATE)", "entries": st},
        {"title": "ref[] (NREF)", "entries": rf},
        {"title": "params[] (NPARAM)", "entries": pr},
        {"title": "acc[] of forward_dynamics (NACC): the object's acceleration, then qddot", "entries": acc},
        {"title": "fc[] of forward_dynamics and fN[] of internal_force (NFC)", "entries": fc},
        {"title": "xi_dot[] of contact_rates (NXI_DOT)", "entries": xid},
        {"title": "frames[] of contact_frames (NFRAMES): per contact the point, then the normal", "entries": frames},
        {"title": "res[] of constraint_residual (NRESIDUAL)", "entries": res},
        {"title": "out[] of grasp_quality (3)", "entries": quality},
    ]


def c_string(text: str) -> str:
    """A C string literal of ``text`` (ASCII; quotes and backslashes escaped, '?' kept from
    forming trigraphs)."""
    body = text.encode("ascii", "replace").decode("ascii")
    body = body.replace("\\", "\\\\").replace('"', '\\"').replace("?", "\\?").replace("\n", " ")
    return f'"{body}"'


def render_cmake(model: HandModel, real_type: str = "double") -> str:
    """CMakeLists.txt: the generated C as a static library target with the flags it needs."""
    return environment().get_template("c/CMakeLists.txt.jinja").render(
        name=model.name, NAME=model.name.upper(), version=__version__, real=real_type)


def _payne_hanek(config: CConfig) -> dict:
    """The float sincos's large-argument reduction: 2/pi's bits as 32-bit words after PAD zero
    bits (enough words for the largest float, whose window starts at bit 103 and spans 96 + 32
    bits), and pi/2 2^-62 (the scale of the fraction)."""
    if config.real != "float":
        return {}
    pad = 32  # bit i of 2/pi sits at i + pad - 1: i0 = j - 1 >= -31 for |x| > the limit
    words = 10
    nbits = 32 * words - pad
    two_over_pi = int(sympy.floor(2 / sympy.pi * sympy.Integer(2) ** nbits))  # exact: b_1 ... b_nbits
    table = [f"0x{(two_over_pi >> (32 * (words - 1 - k))) & 0xFFFFFFFF:08X}UL" for k in range(words)]
    return {"pad": pad, "table": table, "pio2_2m62": config.literal(float(sympy.pi / 2 / 2 ** 62)),
            "max": config.literal(3.4028234663852886e38), "two_32": config.literal(2.0 ** 32)}


def _sincos_context(config: CConfig) -> dict:
    k = SINCOS[config.real]
    lit = config.literal
    assert k["limit"] * k["two_over_pi"] + 1 < k["offset"] < 2 ** 30  # truncation rounds; fits a long
    return {"S": estrin(k["S"], "z", lit), "C": estrin(k["C"], "z", lit), "P": [f"({lit(p)})" if lit(p).startswith("-") else lit(p) for p in k["pio2"]],
            "two_over_pi": lit(k["two_over_pi"]), "offset": k["offset"], "offset_half": lit(k["offset"] + 0.5),
            "limit": lit(k["limit"]), **_payne_hanek(config),
            "half": lit(0.5), "one": lit(1.0)}


