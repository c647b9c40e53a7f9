"""A hand's length scale from its spec alone (no derivation): what emitted code scales its
tolerances, weights and contact settings by, so a 5 cm and a 1 m hand are treated alike."""

from __future__ import annotations

import math

import numpy as np
import sympy


def sample_points(spec, exprs, symbols, grids) -> np.ndarray:
    """Points of a curve or surface at the spec's defaults: ``exprs`` (its coordinates) in
    ``symbols`` evaluated on the grid of ``grids`` (one array per parameter); one row per point."""
    f = sympy.lambdify(symbols, [sympy.sympify(e).subs(spec.defaults) for e in exprs], "numpy")
    mesh = np.meshgrid(*grids, indexing="ij")
    return np.stack([np.broadcast_to(np.asarray(v, float), mesh[0].shape).ravel() for v in f(*mesh)], axis=1)


def object_size(spec) -> float:
    """The largest distance of the object's boundary from its centre of mass (m), from 64 (planar)
    or 64 x 64 (spatial) samples of its curve or surface at the spec's defaults.  Example: the
    memo's ellipse a = 0.6, b = 0.4 gives 0.6."""
    g = np.linspace(0, 2 * math.pi, 64)
    s = spec.object_shape
    if spec.space == 3:
        exprs, symbols, grids = s.c, [s.u, s.v], [g, g]
    else:
        exprs, symbols, grids = [s.x, s.y], [s.s], [g]
    return float(np.max(np.linalg.norm(sample_points(spec, exprs, symbols, grids), axis=1)))
