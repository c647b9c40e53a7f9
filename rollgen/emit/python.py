"""Python backend: the staged SymPy model as plain Python callables (via ``sympy.lambdify``).

This is "the SymPy model evaluated numerically" that validation compares the C and CasADi code
with.  The staged definitions are handed to lambdify as its common subexpressions, so the
callable evaluates exactly the model's program, stage by stage, in double precision.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import sympy

from ..model.graph import Graph
from ..model.hand import Function, HandModel
from ..runtime.qp import qp_component


def lambdify_program(graph: Graph, args: list, outputs: list[sympy.Matrix]) -> Callable:
    """A Python function of ``args`` (symbols or lists of symbols) returning one numpy array
    per output matrix, computing the graph's intermediates in order."""
    flat = [list(m) for m in outputs]
    needed = graph.closure([e for f in flat for e in f])
    defs = [(s, graph.defs[s]) for s in needed]
    fn = sympy.lambdify(args, flat, modules=[{"MinNormQP": qp_component}, "math"],
                        cse=lambda exprs: (defs, exprs), docstring_limit=0)
    shapes = [m.shape for m in outputs]

    def call(*values):
        values = [np.asarray(v, dtype=float).tolist() if not np.isscalar(v) else float(v) for v in values]
        out = fn(*values)
        return [np.array(o, dtype=float).reshape(sh) for o, sh in zip(out, shapes)]

    return call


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
