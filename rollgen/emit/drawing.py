"""The SymPy side of the pictures of a spatial hand: its surfaces and frames as numeric
callables for ``runtime.plot3d.Drawing3D`` (which itself imports no SymPy).

The object's and fingertips' surfaces c(u, v) are lambdified over (u, v, params) from the spec;
the fingers' stick points (``chain_<finger>``: the finger's base, its joint origins and the
fingertip frame origin) and fingertip frames (``tip_p_<finger>``, ``tip_R_<finger>``) are the
model's own staged quantities, evaluated with the Python backend (``emit.python``)."""

from __future__ import annotations

import numpy as np
import sympy

from ..model.hand import HandModel
from ..runtime.plot3d import Drawing3D
from .python import quantity_callable


def _surface_callable(model: HandModel, shape):
    """(u, v, params) -> the 3 coordinates of the surface ``shape`` (rollgen.spec.spatial.Surface)."""
    spec = model.spec
    by_name = {sympy.Symbol(p.name, real=True): p.symbol for p in spec.params}
    c = [sympy.sympify(e).subs(by_name) for e in shape.c]
    f = sympy.lambdify([shape.u, shape.v, list(model.params)], c, "numpy")

    def call(u, v, params):
        return f(u, v, [float(x) for x in np.ravel(params)])

    return call


def spatial_drawing(model: HandModel) -> Drawing3D:
    """A ``Drawing3D`` of a spatial hand model (``model.layout.dim == 3``)."""
    if model.layout.dim != 3:
        raise ValueError(f"{model.name} is not a spatial hand")
    names = [f.name for f in model.spec.fingers]
    keys = [f"{q}_{n}" for n in names for q in ("chain", "tip_p", "tip_R")]
    ev = quantity_callable(model, keys)

    def pose(state, params):
        vals = ev(np.asarray(state, float), np.asarray(params, float))
        chains = [np.asarray(vals[3 * i], float).T for i in range(len(names))]  # (k, 3)
        tips = [(np.asarray(vals[3 * i + 1], float).ravel(), np.asarray(vals[3 * i + 2], float))
                for i in range(len(names))]
        return chains, tips

    return Drawing3D(object_surface=_surface_callable(model, model.spec.object_shape),
                     tip_surfaces=[_surface_callable(model, f.tip) for f in model.spec.fingers],
                     pose=pose, names=names)
