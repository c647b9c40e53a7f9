"""Python backend: the staged SymPy model as plain Python callables (via ``sympy.lambdify``).

This is "the SymPy model evaluated numerically" that validation compares the C and CasADi code
with.  The staged definitions are handed to lambdify as its common subexpressions, so the
callable evaluates exactly the model's program, stage by stage, in double precision.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
import sympy

from ..model import conic
from ..model.graph import Graph
from ..model.hand import Function, HandModel


def lambdify_program(graph: Graph, args: list, outputs: list[sympy.Matrix], subs: dict | None = None) -> Callable:
    """A Python function of ``args`` (symbols or lists of symbols) returning one numpy array
    per output matrix, computing the graph's intermediates in order (``subs`` replaces
    constants, e.g. the solver settings, by their values)."""
    flat = [list(m) for m in outputs]
    needed = graph.closure([e for f in flat for e in f])
    # constants first, as definitions (xreplace would rebuild every Max and Min, evaluating them)
    defs = [(s, sympy.Float(v)) for s, v in (subs or {}).items()] + [(s, graph.defs[s]) for s in needed]
    fn = sympy.lambdify(args, flat, modules=[{"ConicSolve": conic_component}, "math"],
                        cse=lambda exprs: (defs, exprs), docstring_limit=0)
    shapes = [m.shape for m in outputs]

    def call(*values):
        values = [np.asarray(v, dtype=float).tolist() if not np.isscalar(v) else float(v) for v in values]
        out = fn(*values)
        return [np.array(o, dtype=float).reshape(sh) for o, sh in zip(out, shapes)]

    return call


@lru_cache(maxsize=None)
def conic_solver(shape: conic.Shape) -> Callable:
    """The internal-force solver of ``shape`` in Python: the kernels of model/conic.py, run in
    ``conic.run_solve`` order with the double settings (stopping once a phase has converged,
    as the C does).  ``solve(p) -> (y, infeasible, inaccurate)``; ``solve.iterations`` then holds
    the iterations each phase took.  ``solve.warm(p, warm) -> (y, infeasible, inaccurate, warm',
    accepted)``: the warm-started solve (``conic.run_warm``, the C's NAME_f_warm)."""
    subs = {sym: conic.TOLERANCES["double"][name] for name, sym in conic.SETTINGS.items()}
    fns = {name: lambdify_program(k.graph, [a for _, a, _ in k.fn.inputs], [m for _, m, _ in k.fn.outputs], subs)
           for name, k in conic.kernels(shape).items()}

    def call(name, *args):
        return fns[name](*args)[0].ravel()

    def solve(p):
        y, solve.iterations, _ = conic.run_solve(shape, call, np.asarray(p, float), stop=lambda flag: flag > 0.5)
        return y[:shape.k], y[shape.k], y[shape.k + 1]

    def warm(p, state):
        y, new, accepted = conic.run_warm(shape, call, np.asarray(p, float), list(state))
        return np.asarray(y[:shape.k]), y[shape.k], y[shape.k + 1], new, accepted

    solve.iterations = {}
    solve.warm = warm
    return solve


@lru_cache(maxsize=256)
def _conic_cached(nc: int, dt: int, k: int, data: tuple) -> tuple:
    y, infeasible, inaccurate = conic_solver(conic.Shape(nc, dt, k))(data)
    return tuple(y) + (infeasible, inaccurate)


def conic_component(i, nc, dt, k, *data) -> float:
    """Component i of ``ConicSolve`` (i = -1: infeasible, -2: inaccurate) for the lambdified model."""
    out = _conic_cached(int(nc), int(dt), int(k), tuple(float(a) for a in data))
    return float(out[int(i)] if int(i) >= 0 else out[int(k) - 1 - int(i)])


def function_callable(model: HandModel, fn: Function) -> Callable:
    """The model's function ``fn`` with the C argument order; returns the output arrays."""
    args = [a for _, a, _ in fn.inputs]
    return lambdify_program(model.graph, args, [m for _, m, _ in fn.outputs])


def quantity_callable(model: HandModel, names: list[str]) -> Callable:
    """Evaluate named model quantities (``model.quantities``) at (state, params)."""
    return lambdify_program(model.graph, [model.state, model.params],
                            [model.quantities[n] for n in names])


class PythonModel:
    """All functions of a model as numpy callables: ``pm.control(state, ref, params)``."""

    def __init__(self, model: HandModel):
        self.model = model
        self._fns = {name: function_callable(model, fn) for name, fn in model.functions.items()}
        self.params = np.array([p.default for p in model.spec.params])

    def __getattr__(self, name):
        fns = self.__dict__.get("_fns", {})
        if name not in fns:
            raise AttributeError(name)
        f = fns[name]

        def call(*args):
            out = [o.ravel() for o in f(*args)]
            return out[0] if len(out) == 1 else out

        return call

    def quantities(self, names: list[str]) -> Callable:
        return quantity_callable(self.model, names)
