"""One function of the model as a flat, common-subexpression-eliminated program.

The backends share this description: the C printer and templates format it, ``rollgen info``
counts its operations.  Order is demand-driven: each named stage of the model (a memo quantity)
is preceded by exactly the temporaries it needs, and each guard follows the stage it checks.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    @property
    def ops(self) -> int:
        """Operation count: arithmetic operations and function calls of the whole body."""
        exprs = [s.expr for s in self.body if isinstance(s, Assign)]
        exprs += [e for _, out in self.outputs for e in out]
        return int(sum(sympy.count_ops(e) for e in exprs))

    @property
    def guards(self) -> list[Guard]:
        return [s.guard for s in self.body if isinstance(s, Check)]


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


def solver_costs(shape) -> dict:
    """Operations of each kernel of the internal-force solver (model/conic.py) after CSE, and
    the worst case of one solve: every kernel once and each iteration kernel as often as its
    phase allows."""
    from ..model import conic

    ops = {name: build_graph_program(k.graph, k.fn).ops for name, k in conic.kernels(shape).items()}
    worst = sum(ops.values()) + sum((count - 1) * ops[f"step{phase}"]
                                    for phase, count in conic.PHASE_ITERATIONS.items())
    return {"kernels": ops, "worst": worst, "iterations": dict(conic.PHASE_ITERATIONS)}
