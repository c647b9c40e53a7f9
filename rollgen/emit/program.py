"""One function of the model as a flat, common-subexpression-eliminated program.

The backends share this description: the C printer and templates format it, ``rollgen info``
counts its operations.  Order is demand-driven: each named stage of the model (a memo quantity)
is preceded by exactly the temporaries it needs, and each guard follows the stage it checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from ..model.graph import Guard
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
    g = model.graph
    outputs = [(arg, list(m)) for arg, m, _ in fn.outputs]
    flat = [e for _, out in outputs for e in out]
    needed = g.closure(flat)
    exprs = [g.defs[s] for s in needed] + flat
    temps, reduced = sympy.cse(exprs, symbols=sympy.numbered_symbols("w", real=True), order="none")
    temp_defs = dict(temps)
    body: list = []
    done: set[sympy.Symbol] = set()

    def need(expr: sympy.Expr) -> None:
        # emit the temporaries expr depends on, depth-first in a fixed order
        for s in sorted(expr.free_symbols, key=sympy.default_sort_key):
            if s in temp_defs and s not in done:
                need(temp_defs[s])
                done.add(s)
                body.append(Assign(s, temp_defs[s], named=False))

    for sym, expr in zip(needed, reduced[: len(needed)]):
        need(expr)
        body.append(Assign(sym, expr, named=True))
        done.add(sym)
        if sym in g.guards:
            body.append(Check(g.guards[sym]))
    flat_red = reduced[len(needed):]
    for e in flat_red:
        need(e)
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
    for _, exprs_ in out:
        for e in exprs_:
            used |= sympy.sympify(e).free_symbols & inputs
    return Program(fn, body, out, used)
