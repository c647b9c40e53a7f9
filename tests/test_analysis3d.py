"""Grasp analysis of spatial hands (rollgen/runtime/analysis3d.py): the rank of G for two
antipodal contacts (ERRATA E3), force closure decided by the SOCP against closed forms, the
Ferrari-Canny epsilon against an independent ray-shooting LP and its convergence in the number of
cone edges, the indices on the assembled grasp of specs/three_finger_ball.yaml against NumPy, and
``rollgen analyze`` on a spatial spec."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from rollgen import cli, pipeline
from rollgen.runtime import analysis3d as a3
from conftest import SPATIAL_SPECS

BALL = SPATIAL_SPECS["three_finger_ball"]
NAMES = ["a", "b", "c"]


def cross_matrix(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]], float)


def G_from_points(points):
    """G = [U_1^T ... U_m^T] with U_i = [I | -(r_i x)] (contact velocity v + omega x r_i), written
    out independently of the module's grasp_matrix."""
    return np.hstack([np.block([np.eye(3), -cross_matrix(r)]).T for r in points])


def ring(phi, radius=1.0, n=3):
    """n contacts 360/n degrees apart at latitude phi on a sphere; inward unit normals."""
    th = 2 * np.pi * np.arange(n) / n
    P = radius * np.c_[np.cos(phi) * np.cos(th), np.cos(phi) * np.sin(th), np.full(n, np.sin(phi))]
    return P, -P / radius


def test_two_antipodal_contacts_on_a_sphere_give_rank_5():
    for R in (0.03, 1.0, 20.0):
        P = np.array([[R, 0, 0], [-R, 0, 0]])
        G = G_from_points(P)
        assert np.allclose(G, a3.grasp_matrix(P))
        assert a3.rank_G(G, a3.hand_scale(P)) == 5  # spin about the line through the contacts is free
        P3 = np.vstack([P, [0, R, 0]])
        assert a3.rank_G(G_from_points(P3), a3.hand_scale(P3)) == 6


def test_three_equatorial_contacts_force_closure_and_margin():
    P, N = ring(0.0, 0.05)
    G = G_from_points(P)
    # the squeeze f_i = n_i / 3 is optimal: sum_i (mu f_n - |f_t|) <= mu, so the margin is mu / 3
    for mu in (0.6, 1e-3):
        ok, s, binding, f = a3.prehensility(G, N, mu, a3.hand_scale(P))
        assert ok and binding is None and s == pytest.approx(mu / 3, rel=1e-6)
        assert np.allclose(G @ f, 0, atol=1e-9)
        rep = a3.analyze(G, np.eye(9), P, N, mu, np.zeros(3), NAMES)
        assert rep.rank_G == 6 and rep.force_closure and not rep.messages
    # frictionless: the cones are rays, no interior
    rep = a3.analyze(G, np.eye(9), P, N, 0.0, np.zeros(3), NAMES)
    assert not rep.force_closure and rep.epsilon_l1 == 0.0 and "mu = 0" in rep.messages[0]
    # one frictionless contact: it is the binding one
    rep = a3.analyze(G, np.eye(9), P, N, [0.6, 0.6, 0.0], np.zeros(3), NAMES)
    assert not rep.force_closure and rep.binding_contact == "c" and "contact 'c'" in rep.messages[0]


@pytest.mark.parametrize("phi", [0.3, 0.7])
def test_contacts_above_the_equator_need_mu_above_tan_latitude(phi):
    """Three contacts at latitude phi push the object down: the friction must turn each force
    horizontal, so the grasp is force closure exactly when mu > tan(phi)."""
    P, N = ring(phi, 0.04)
    G = G_from_points(P)
    crit = np.tan(phi)
    ok_hi = a3.analyze(G, np.eye(9), P, N, 1.03 * crit, np.zeros(3), NAMES)
    assert ok_hi.force_closure and ok_hi.prehensility_margin > 0
    # the k-edge cones are inscribed (inradius mu cos(pi / k)): 32 edges keep mu cos(pi/32) > tan(phi)
    assert a3.epsilon_l1(P, N, 1.03 * crit, 32) > 0
    lo = a3.analyze(G, np.eye(9), P, N, 0.97 * crit, np.zeros(3), NAMES)
    assert lo.rank_G == 6 and not lo.prehensile and not lo.force_closure and lo.prehensility_margin < 0
    assert lo.binding_contact in NAMES and f"contact '{lo.binding_contact}'" in lo.messages[0]
    assert lo.epsilon_l1 == 0.0
    # small mu, per contact: the one contact with too little friction is the binding one
    mus = [2 * crit, 2 * crit, 0.5 * crit]
    one = a3.analyze(G, np.eye(9), P, N, mus, np.zeros(3), NAMES)
    assert not one.force_closure and one.binding_contact == "c"


def ray_length(W, u):
    """max t with t u in conv(W): an LP over convex weights, independent of qhull."""
    m = len(W)
    res = linprog(np.r_[np.zeros(m), -1.0], A_eq=np.vstack([np.c_[W.T, -u], np.r_[np.ones(m), 0.0]]),
                  b_eq=np.r_[np.zeros(W.shape[1]), 1.0], bounds=[(0, None)] * m + [(None, None)], method="highs")
    assert res.success
    return -res.fun


def test_epsilon_against_ray_shooting_lp_and_convergence_in_edges():
    rng = np.random.default_rng(3)
    P, N = ring(0.2, 0.05)
    P = P + 0.01 * rng.standard_normal(P.shape)  # not symmetric any more; normals unchanged
    mu = 0.7
    lam = a3.hand_scale(P)
    eps = {}
    for k in a3.EDGE_SERIES:
        W = a3.primitive_wrenches(P, N, mu, k)
        e = a3.epsilon_l1(P, N, mu, k)
        eps[k] = e
        assert e > 0
        # the boundary point nearest to the origin lies along the nearest facet's normal ...
        eq = ConvexHull(W).equations
        u = eq[np.argmin(-eq[:, -1]), :-1]
        assert ray_length(W, u) == pytest.approx(e, rel=1e-7)
        # ... and no direction reaches the boundary sooner
        for v in rng.standard_normal((60, 6)):
            assert ray_length(W, v / np.linalg.norm(v)) >= e * (1 - 1e-9)
        # wrench rows: (f, (r x f) / lambda)
        assert np.allclose(W[:k, 3:], np.cross(P[0], W[:k, :3]) / lam)
    # nested edge sets: the hull only grows toward the smooth-cone limit
    ks = list(a3.EDGE_SERIES)
    assert all(eps[p] < eps[q] for p, q in zip(ks, ks[1:]))
    # the 32-gon with vertices at mu / cos(pi / 32) circumscribes every cone's circle of generators
    # (normal component 1), so its epsilon bounds the smooth-cone limit from above
    outer = a3.epsilon_l1(P, N, mu / np.cos(np.pi / 32), 32)
    assert eps[32] < outer < eps[32] + 0.01


@pytest.fixture(scope="module")
def ball():
    return pipeline.prepare(str(BALL))


def test_indices_on_three_finger_ball_against_numpy(ball):
    c, man, x0, params = ball.c, ball.man, ball.x0, ball.params
    G, J, P, N = a3.evaluate(c, man, x0, params)
    assert G.shape == (6, 9) and J.shape == (9, 9)
    assert np.allclose(G, G_from_points(P), atol=1e-12)  # the C's G and its contact frames agree
    assert np.allclose(np.linalg.norm(N, axis=1), 1)
    rep = a3.analyze_state(c, man, x0, params, edge_series=a3.EDGE_SERIES)
    # sigma^2 of G Jbar^-T are the eigenvalues of G (Jbar Jbar^T)^-1 G^T
    ev = np.linalg.eigvalsh(G @ np.linalg.solve(J @ J.T, G.T))
    assert rep.manipulability_index == pytest.approx(np.sqrt(ev.min()), rel=1e-9)
    assert rep.force_closure_index == pytest.approx(np.sqrt(ev.max()), rel=1e-9)
    sj = np.linalg.svd(J, compute_uv=False)
    assert rep.cond_jbar == pytest.approx(sj[0] / sj[-1], rel=1e-9)
    assert rep.rank_G == 6 and rep.force_closure and rep.prehensility_margin > 0.1
    e = [rep.epsilon_by_edges[str(k)] for k in a3.EDGE_SERIES]
    assert all(p < q for p, q in zip(e, e[1:])) and rep.epsilon_l1 == rep.epsilon_by_edges["8"]


def test_cli_analyze_spatial_spec(ball, tmp_path, capsys):
    out = tmp_path / "grasp.json"
    code = cli.main(["analyze", str(BALL), "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0 and "force_closure          True" in text and "k=32" in text
    doc = json.loads(out.read_text())
    assert doc["force_closure"] is True and doc["rank_G"] == 6 and doc["binding_contact"] is None
    assert set(doc["epsilon_by_edges"]) == {"4", "8", "16", "32"}
    for key in ("prehensile", "prehensility_margin", "manipulability_index", "force_closure_index",
                "epsilon_l1", "cond_jbar", "state", "messages"):
        assert key in doc
