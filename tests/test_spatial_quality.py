"""NAME_grasp_quality of spatial hands: the unrolled Jacobi eigenvalues (model/linalg.py) against
numpy's eigvalsh on random symmetric matrices (repeated, clustered and widely spread eigenvalues,
already diagonal ones), and the generated C's [sigma_min, sigma_max of G Jbar^-T, cond(Jbar)]
against numpy's SVD of the C's own G and Jbar at random consistent grasps of both spatial
example hands (relative 1e-9), the float build to 1e-4, CasADi to 1e-10 (consistency)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy

from conftest import SPATIAL_SPECS
from rollgen import pipeline
from rollgen.emit.python import lambdify_program
from rollgen.layout import Layout
from rollgen.model.graph import Graph
from rollgen.model.linalg import symmetric_eigenvalues_jacobi
from rollgen.runtime.assemble import random_states


def test_jacobi_eigenvalues_against_numpy():
    g = Graph()
    S = sympy.Matrix(6, 6, lambda i, j: sympy.Symbol(f"s{min(i, j)}{max(i, j)}", real=True))
    syms = sorted(S.free_symbols, key=lambda s: s.name)
    ev = lambdify_program(g, [syms], [sympy.Matrix(symmetric_eigenvalues_jacobi(g, S, "S"))])
    rng = np.random.default_rng(4)
    worst = 0.0
    for k in range(200):
        Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        lam = [np.exp(rng.uniform(-9, 2, 6)), np.ones(6), np.array([2, 2, 2, 1e-3, 1e-3, 0.5]),
               np.array([1, 1 + 1e-9, 1, 3, 3, 3])][k % 4]
        M = np.diag(lam) if k % 10 == 0 else Q @ np.diag(lam) @ Q.T
        vals = np.sort(np.ravel(ev([M[int(s.name[1]), int(s.name[2])] for s in syms])[0]))
        ref = np.linalg.eigvalsh(M)
        err = float(np.max(np.abs(vals - ref) / np.maximum(ref, 1e-300)))
        worst = max(worst, err)
    assert worst <= 1e-9, worst
    print(f"Jacobi eigenvalues vs eigvalsh: worst relative error {worst:.2g}")


@pytest.fixture(scope="module", params=list(SPATIAL_SPECS))
def hand(request):
    return pipeline.prepare(str(SPATIAL_SPECS[request.param]))


def test_grasp_quality_against_numpy_svd(hand):
    """At 60 random consistent grasps (object turned, moved; contacts rolled): sigma_min and
    sigma_max of G Jbar^-T and cond(Jbar) from the generated C against numpy's SVD of the C's own
    G and Jbar."""
    man, c, p = hand.man, hand.c, hand.params
    z = Layout.from_manifest(man).sizes()
    xs = random_states(man, c.constraint_residual, c.grasp_map, c.hand_jacobian, p, 60, seed=9)
    worst = 0.0
    for x in xs:
        G = c.grasp_map(x, p).reshape(z["g_rows"], z["g_cols"])
        J = c.hand_jacobian(x, p).reshape(z["jbar_rows"], man["nq"])
        sv = np.linalg.svd(G @ np.linalg.inv(J).T, compute_uv=False)
        ref = np.array([sv.min(), sv.max(), np.linalg.cond(J)])
        out = c.grasp_quality(x, p)
        worst = max(worst, float(np.max(np.abs(out - ref) / ref)))
    assert worst <= 1e-9, worst
    print(f"{man['name']}: grasp_quality vs numpy SVD, worst relative error {worst:.2g}")


def test_grasp_quality_float_and_casadi(hand):
    man, c, p = hand.man, hand.c, hand.params
    _, cf, _ = pipeline.compiled(hand.model, "float", harness=False)
    fq = pipeline.casadi_for(hand.model)["grasp_quality"]
    xs = random_states(man, c.constraint_residual, c.grasp_map, c.hand_jacobian, p, 5, seed=2)
    for x in xs:
        d = c.grasp_quality(x, p)
        f = cf.grasp_quality(x.astype(np.float32), p.astype(np.float32))
        assert np.max(np.abs(f - d) / d) <= 1e-4
        assert np.max(np.abs(np.ravel(np.array(fq(x, p))) - d) / d) <= 1e-10
