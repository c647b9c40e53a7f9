"""Grasp analysis (issue 6): closed forms, Nguyen's criterion, frictionless contacts, the
generated grasp_quality against NumPy's SVD, and `rollgen analyze` on both memo hands."""

import json

import numpy as np
import pytest
from PIL import Image

from rollgen import cli, pipeline
from rollgen.runtime.analysis import analyze, epsilon_l1, null_basis
from rollgen.spec.load import load_spec_text
from conftest import SPECS
from test_independent import HANDS, Rail, grasp_map, hand_jacobian, rail_contacts_at_rest, two_finger_contacts_at_rest

R = 0.3

DISK = f"""
rollgen: 1
name: disk_pinch
mu: 0.5
object: {{shape: {{circle: {{r: {R}}}}}, mass: 1, inertia: 0.05}}
fingers:
  - name: left
    base: {{position: [-1, 0]}}
    joints:
      - {{type: prismatic, axis: [1, 0], link: {{mass: 0.2, inertia: 0}}}}
      - {{type: revolute, link: {{mass: 0.05, inertia: 0.001}}}}
    tip: {{shape: {{circle: {{r: 0.1}}}}}}
    start: {{xi_o: pi, xi_f: 0, q: [0.6, 0], hold: [q2]}}
  - name: right
    base: {{position: [1, 0]}}
    joints:
      - {{type: prismatic, axis: [-1, 0], link: {{mass: 0.2, inertia: 0}}}}
      - {{type: revolute, link: {{mass: 0.05, inertia: 0.001}}}}
    tip: {{shape: {{circle: {{r: 0.1}}}}}}
    start: {{xi_o: 0, xi_f: pi, q: [0.6, 0], hold: [q2]}}
trajectory: {{x: "0", y: "0", theta: "0", duration: 1}}
initial: {{pose: [0, 0, 0]}}
"""


def _G(points):
    """Independent grasp map from contact points (relative to the centre): U_i = [I | J p_i]."""
    cols = []
    for p in points:
        cols.append(np.array([[1, 0], [0, 1], [-p[1], p[0]]]))
    return np.hstack(cols)


@pytest.fixture(scope="module")
def disk():
    model = pipeline.model_for(load_spec_text(DISK))
    path, c, man = pipeline.compiled(model)
    x = pipeline.assembled_state(model)
    return c, man, x


def test_antipodal_disk_closed_forms(disk):
    c, man, x = disk
    params = np.array([p["default"] for p in man["params"]])
    G = c.grasp_map(x, params).reshape(3, 4)
    np.testing.assert_allclose(G @ G.T, np.diag([2, 2, 2 * R * R]), atol=1e-12)
    N = null_basis(G)
    assert N.shape == (4, 1)
    n = N[:, 0] / np.linalg.norm(N[:, 0])
    assert abs(abs(n @ np.array([1, 0, -1, 0])) / np.sqrt(2) - 1) < 1e-12  # squeezing along the x axis
    J = c.hand_jacobian(x, params).reshape(4, 4)
    fr = c.contact_frames(x, params).reshape(2, 4)
    for mu in (0.05, 0.5, 2.0):
        rep = analyze(G, J, fr[:, :2] - x[:2], fr[:, 2:], mu, x, ["left", "right"])
        assert rep.rank_G == 3 and rep.prehensile and rep.force_closure
        assert rep.epsilon_l1 == pytest.approx(mu / np.sqrt(mu * mu + 2), rel=1e-10)


@pytest.mark.parametrize("mu,closure", [(0.3, False), (0.9, False), (1.1, True), (2.0, True)])
def test_nguyen_two_contacts(mu, closure):
    """Contacts at 0 and 90 degrees on a disk: the connecting segment makes 45 degrees with each
    normal, so force closure holds exactly when atan(mu) > 45 degrees (mu > 1)."""
    points = np.array([[R, 0.0], [0.0, R]])
    normals = -points / R
    rep = analyze(_G(points), np.eye(4), points, normals, mu, np.zeros(3), ["a", "b"])
    assert rep.rank_G == 3
    assert rep.force_closure is closure and rep.prehensile is closure
    eps = epsilon_l1(points, normals, mu)  # the hull computation itself, not the report's shortcut
    if not closure:
        assert eps == 0 and rep.epsilon_l1 == 0
        assert any("binding cone is contact" in m for m in rep.messages)
    else:
        assert eps > 1e-2 and rep.epsilon_l1 == eps


def test_three_frictionless_contacts_are_not_force_closure():
    """Three radial contacts 120 degrees apart.  mu = 0 is refused (the early return for a cone
    without interior); any mu > 0 is prehensile, through the LP: f_i = n_i / 3 is internal and
    gives the optimal margin exactly mu / 3 (sum_i (mu n_i.f_i - |t_i.f_i|) <= mu sum n_i.f_i = mu
    bounds the smallest term), checked to 1e-9 for mu = 1e-3 and 0.4.  Closed form of epsilon_l1:
    the three primitive wrenches n_i + mu t_i all have moment -mu R / lambda = -mu, so they span
    the facet at distance mu, the nearest one for these mu (the force triangle is far wider)."""
    ang = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    points = R * np.column_stack([np.cos(ang), np.sin(ang)])
    normals = -points / R
    rep = analyze(_G(points), np.eye(6), points, normals, 0.0, np.zeros(3), ["a", "b", "c"])
    assert rep.rank_G == 3 and not rep.prehensile and not rep.force_closure and rep.epsilon_l1 == 0
    assert any("mu = 0" in m for m in rep.messages)
    for mu in (1e-3, 0.4):  # with friction, however little, the same grasp is force closure
        rep = analyze(_G(points), np.eye(6), points, normals, mu, np.zeros(3), ["a", "b", "c"])
        assert rep.prehensile and rep.force_closure, rep.messages
        assert abs(rep.prehensility_margin - mu / 3) <= 1e-9, rep.prehensility_margin
        assert abs(epsilon_l1(points, normals, mu) - mu) <= 1e-12


def test_generated_grasp_quality_matches_svd(hand):
    """grasp_quality (C and CasADi) against numpy's SVD of G J-bar^-T and cond(J-bar) built from
    the independent G and J-bar of test_independent (relative 1e-9)."""
    _, c, man = pipeline.compiled(hand.model)
    fns = pipeline.casadi_for(hand.model)
    H = HANDS[hand.name]
    for x in hand.states:
        G = grasp_map(H, x)
        J = hand_jacobian(H, x)
        sv = np.linalg.svd(G @ np.linalg.inv(J).T, compute_uv=False)
        assert sv.min() < 0.99 * sv.max()  # the two indices differ
        expect = [sv.min(), sv.max(), np.linalg.cond(J)]
        np.testing.assert_allclose(c.grasp_quality(x, hand.params), expect, rtol=1e-9)
        np.testing.assert_allclose(np.array(fns["grasp_quality"](x, hand.params)).ravel(), expect, rtol=1e-9)


def test_grasp_quality_isotropic_case_is_finite():
    """An isotropic G Jbar^-T (all singular values equal) is the closed form's edge case."""
    import sympy
    from rollgen.model.graph import Graph
    from rollgen.model.grasp import symmetric3_eigenvalues
    g = Graph()
    S = sympy.Matrix(3, 3, lambda i, j: 2 if i == j else 0)
    lmax, lmin = symmetric3_eigenvalues(g, S, "S")
    vals = {}
    for s, e in g.defs.items():
        vals[s] = float(e.subs(vals))
    assert vals[lmax] == pytest.approx(2.0, abs=1e-12) and vals[lmin] == pytest.approx(2.0, abs=1e-12)


@pytest.mark.parametrize("name", list(SPECS))
def test_analyze_command_on_memo_hands(name, tmp_path, capsys):
    """`rollgen analyze` (in-process): the state it analyses is the initial grasp solved
    independently (test_independent: brentq on the rails, fsolve for the 2-link fingers; 1e-9),
    and its indices are numpy's SVD of G J-bar^-T and cond(J-bar) of the independent G and
    J-bar at that state (relative 1e-9)."""
    js, pics = tmp_path / "a.json", tmp_path / "pics"
    code = cli.main(["analyze", str(SPECS[name]), "--json", str(js), "--along-trajectory", "--samples", "40",
                     "--plot", str(pics)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "force closure throughout" in out
    doc = json.loads(js.read_text())
    for key in ("state", "rank_G", "prehensile", "force_closure", "manipulability_index", "force_closure_index",
                "epsilon_l1", "cond_jbar"):
        assert key in doc
    assert doc["force_closure"] and doc["prehensile"] and doc["rank_G"] == 3
    assert 0 < doc["epsilon_l1"] < 1
    H = HANDS[name]
    x = rail_contacts_at_rest() if H is Rail else two_finger_contacts_at_rest()
    d = np.asarray(doc["state"]) - x
    d[6 + 2 * H.nq:] = (d[6 + 2 * H.nq:] + np.pi) % (2 * np.pi) - np.pi  # curve parameters mod 2 pi
    assert np.max(np.abs(d)) <= 1e-9, d
    G, J = grasp_map(H, x), hand_jacobian(H, x)
    assert np.linalg.matrix_rank(G) == 3
    sv = np.linalg.svd(G @ np.linalg.inv(J).T, compute_uv=False)
    assert doc["manipulability_index"] == pytest.approx(sv.min(), rel=1e-9)
    assert doc["force_closure_index"] == pytest.approx(sv.max(), rel=1e-9)
    assert doc["cond_jbar"] == pytest.approx(np.linalg.cond(J), rel=1e-9)
    tr = doc["trajectory"]
    assert len(tr["t"]) == 40 and all(tr["force_closure"])
    with Image.open(pics / "grasp.png") as im:
        im.verify()
