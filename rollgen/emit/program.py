"""One function of the model as a flat, common-subexpression-eliminated program.

The backends share this description: the C printer and templates format it, ``rollgen info``
counts its operations.  Order is demand-driven: each named stage of the model (a memo quantity)
is preceded by exactly the temporaries it needs, and each guard follows the stage it checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import sympy

from ..model.graph import Graph, Guard
from ..model.hand import Function, HandModel


@dataclass(frozen=True)
class Assign:
    sym: sympy.Symbol
    expr: sympy.Expr
    named: bool  # a model stage (memo quantity) rather than a CSE temporary


@dataclass(frozen=True)
class Check:
    guard: Guard


@dataclass
class Program:
    fn: Function
    body: list  # Assign | Check, in execution order
    outputs: list[tuple[str, list[sympy.Expr]]]  # (arg, flattened row-major expressions)
    used_inputs: set[sympy.Symbol]

    @cached_property
    def ops(self) -> int:
        """Operation count: arithmetic operations and function calls of the whole body (counted
        once: a program is not changed after it is built)."""
        exprs = [s.expr for s in self.body if isinstance(s, Assign)]
        exprs += [e for _, out in self.outputs for e in out]
        return int(sum(sympy.count_ops(e) for e in exprs))

    @property
    def guards(self) -> list[Guard]:
        return [s.guard for s in self.body if isinstance(s, Check)]

    @property
    def solves(self) -> int:
        """How many distinct internal-force problems the program solves (``ConicSolve`` data);
        the C gives a function that solves one a warm-started variant, NAME_f_warm."""
        from ..model.conic import ConicSolve

        return len({tuple(st.expr.args[4:]) for st in self.body
                    if isinstance(st, Assign) and isinstance(st.expr, ConicSolve)})


def build_program(model: HandModel, fn: Function) -> Program:
    """CSE over the stages one function needs, then a dependency-ordered body."""
    return build_graph_program(model.graph, fn)


def build_graph_program(g: Graph, fn: Function) -> Program:
    """``build_program`` over any graph (the hand's, or a solver kernel's)."""
    outputs = [(arg, list(m)) for arg, m, _ in fn.outputs]
    flat = [e for _, out in outputs for e in out]
    needed = g.closure(flat)
    exprs = [g.defs[s] for s in needed] + flat
    temps, reduced = sympy.cse(exprs, symbols=sympy.numbered_symbols("w", real=True), order="none")
    temp_defs = dict(temps)
    named_defs = dict(zip(needed, reduced[: len(needed)]))
    flat_red = list(reduced[len(needed):])
    # a stage that is just one temporary takes the temporary over (no "Jbar_0_0 = w3;" copies)
    alias: dict[sympy.Symbol, sympy.Symbol] = {}
    for sym, e in named_defs.items():
        if e in temp_defs and e not in alias:
            alias[e] = sym
    if alias:
        for sym, e in named_defs.items():
            named_defs[sym] = (temp_defs[e] if alias.get(e) == sym else e).xreplace(alias)
        temp_defs = {t: e.xreplace(alias) for t, e in temp_defs.items() if t not in alias}
        flat_red = [sympy.sympify(e).xreplace(alias) for e in flat_red]

    defined = temp_defs.keys() | named_defs.keys()
    body: list = []
    done: set[sympy.Symbol] = set()

    def emit(sym: sympy.Symbol) -> None:
        if sym in done:
            return
        expr = temp_defs[sym] if sym in temp_defs else named_defs[sym]
        for dep in sorted(expr.free_symbols & defined, key=sympy.default_sort_key):
            emit(dep)
        done.add(sym)
        body.append(Assign(sym, expr, named=sym in named_defs))
        if sym in g.guards:
            for dep in sorted(g.guards[sym].scale.free_symbols & defined, key=sympy.default_sort_key):
                emit(dep)
            body.append(Check(g.guards[sym]))

    for sym in needed:
        emit(sym)
    for e in flat_red:
        for dep in sorted(sympy.sympify(e).free_symbols & defined, key=sympy.default_sort_key):
            emit(dep)
    out, k = [], 0
    for arg, exprs_ in outputs:
        out.append((arg, flat_red[k : k + len(exprs_)]))
        k += len(exprs_)
    inputs = set()
    for _, syms, _ in fn.inputs:
        inputs.update(syms if isinstance(syms, list) else [syms])
    used = set()
    for st in body:
        if isinstance(st, Assign):
            used |= st.expr.free_symbols & inputs
        else:
            used |= st.guard.scale.free_symbols & inputs
    for _, exprs_ in out:
        for e in exprs_:
            used |= sympy.sympify(e).free_symbols & inputs
    return Program(fn, body, out, used)


def affine_after_solve(prog: Program) -> Program:
    """The program with what follows its solver call written as affine functions of the
    solution, their coefficients computed before the call.

    A computed-torque law uses the internal-force solution y linearly: tau = tau_0 + B y with
    tau_0 the torques at y = 0 and B = d tau / d y (ERRATA E8 with f_N = N L^-T F_s y).  Computing
    tau_0 and B before the solve leaves, after it, only B y and the solver's own soft checks, so
    that a backend can run the part before the call in a frame of its own and carry just these
    values across the call (the C does: its stack then holds the model's frame or the solver's,
    not both).  Statements after the call that do not depend on it move before it.  The program
    is returned unchanged when it calls no solver, calls it for more than one problem, or uses
    the solution other than affinely (or a check after the call reads more than its flags).

    Inputs: a Program.  Output: an equivalent Program (the same outputs up to rounding).
    Example: out = a + b * ConicSolve(0, ...) becomes aff_out0 = a, aff_out0_y0 = b before the
    solve and out = aff_out0 + aff_out0_y0 * y0 after it."""
    from ..model.conic import ConicSolve

    body = prog.body
    solves = [k for k, st in enumerate(body) if isinstance(st, Assign) and isinstance(st.expr, ConicSolve)]
    if prog.solves != 1:
        return prog
    first = solves[0]
    reads = {body[k].sym: int(body[k].expr.args[0]) for k in solves}
    y = [s for s, i in reads.items() if i >= 0]
    dependent = set(reads)
    pre, post_checks, post = list(body[:first]), [], []
    for st in body[first:]:
        if isinstance(st, Assign):
            if st.sym in reads or st.expr.free_symbols & dependent:
                dependent.add(st.sym)
                if st.sym not in reads:
                    post.append(st)
            else:
                pre.append(st)
        elif (st.guard.value.free_symbols | st.guard.scale.free_symbols) & dependent:
            if not (st.guard.value.free_symbols | st.guard.scale.free_symbols) <= set(reads):
                return prog
            post_checks.append(st)
        else:
            pre.append(st)
    env: dict = {}
    for st in post:
        env[st.sym] = st.expr.xreplace(env)
    zero = {s: sympy.Integer(0) for s in y}
    terms, outputs = [], []
    for arg, exprs in prog.outputs:
        out = []
        for j, e in enumerate(exprs):
            e = sympy.sympify(e).xreplace(env)
            if e.free_symbols & (set(reads) - set(y)):
                return prog
            coeffs = [e.diff(s) for s in y]
            if any(c.free_symbols & dependent for c in coeffs):
                return prog  # not affine in the solution
            base = sympy.Symbol(f"aff_{arg}{j}", real=True)
            terms.append((base, e.xreplace(zero)))
            value = base
            for s, c in zip(y, coeffs):
                if c != 0:
                    sym = sympy.Symbol(f"aff_{arg}{j}_{s.name}", real=True)
                    terms.append((sym, c))
                    value = value + sym * s
            out.append(value)
        outputs.append((arg, out))
    temps, reduced = sympy.cse([e for _, e in terms], symbols=sympy.numbered_symbols("aff_w", real=True), order="none")
    pre += [Assign(t, e, named=False) for t, e in temps]
    pre += [Assign(sym, e, named=False) for (sym, _), e in zip(terms, reduced)]
    solve_reads = [body[k] for k in solves]
    return Program(prog.fn, pre + solve_reads + post_checks, outputs, prog.used_inputs)


@lru_cache(maxsize=None)
def kernel_programs(shape) -> dict[str, Program]:
    """The program of each kernel of the internal-force solver (model/conic.py) for one problem
    shape, built once per shape and process: the C of both real types, the operation counts
    and the CasADi kernels print the same programs (callers must not change them)."""
    from ..model import conic

    return {name: build_graph_program(k.graph, k.fn) for name, k in conic.kernels(shape).items()}


def solver_costs(shape) -> dict:
    """Operations of each kernel of the internal-force solver (model/conic.py) after CSE, and
    the worst case of one solve: every kernel once and each iteration kernel as often as its
    phases allow (step2 in both parts of phase II, the polish twice); ``warm``: that of a
    warm-started solve (NAME_f_warm), the warm start's Newton steps and certificate before it;
    ``warm_accepted``: a warm start that is accepted."""
    from ..model import conic

    ops = {name: prog.ops for name, prog in kernel_programs(shape).items()}
    calls = {"step1": conic.PHASE_ITERATIONS[1], "step2": conic.PHASE_ITERATIONS[2] + conic.PHASE_ITERATIONS[3],
             "polish_start": 2, "polish_step": 2 * conic.POLISH_STEPS, "polish_end": 2, "warm_end": 0}
    worst = sum(ops[name] * calls.get(name, 1) for name in ops)
    accepted = conic.POLISH_STEPS * ops["polish_step"] + ops["warm_end"]
    return {"kernels": ops, "worst": worst, "warm": worst + accepted, "warm_accepted": accepted,
            "iterations": dict(conic.PHASE_ITERATIONS), "polish_steps": conic.POLISH_STEPS}
