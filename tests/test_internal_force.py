"""The optimal internal force (issue 5): the generated QP against SciPy's solution of the same
problem written independently (G and the contact normals from test_independent's NumPy model of
the hands), infeasible cases, and the closed-loop runs of both memo hands with pictures.  The CLI
runs are in-process (`rollgen.cli.main`), reusing the session's derivations."""

import json

import numpy as np
import pytest
from PIL import Image
from scipy.optimize import linprog, minimize

from rollgen import cli, pipeline
from rollgen.runtime.qp import min_norm_qp
from conftest import SPECS
from test_independent import HANDS, contacts, grasp_map


@pytest.fixture(scope="module", params=list(SPECS))
def optimal(request):
    model = pipeline.model_for(str(SPECS[request.param]), internal_force="optimal")
    path, c, man = pipeline.compiled(model)
    states = pipeline.random_states_for(model, 12, seed=4)
    return request.param, model, c, man, states


def _problem(c, man, x, ref, params):
    """The QP written independently of rollgen's staging: variables f_N (2NC); G and the inward
    normals from the independent NumPy model (test_independent), mu = 0.5 from the spec."""
    nc = man["nc"]
    H = HANDS[man["name"]]
    G = grasp_map(H, x)
    m_o, j_o = H.m_o, H.j_o  # no gravity in the memo hands
    kp, kv = params[0], params[1]
    a = ref[6:9] + kv * (ref[3:6] - x[3:6]) + kp * (ref[0:3] - x[0:3])
    fA = np.linalg.pinv(G) @ (np.diag([m_o, m_o, j_o]) @ a)
    normals = [k["n_in"] for k in contacts(H, x)]
    assert man["mu"] == 0.5
    mu_eff, f_min = 0.5 - params[3], params[4]
    A, b = [], []
    for i in range(nc):
        n = normals[i]
        t = np.array([-n[1], n[0]])
        for row, lo in ((n, f_min), (mu_eff * n - t, 0.0), (mu_eff * n + t, 0.0)):
            r = np.zeros(2 * nc)
            r[2 * i:2 * i + 2] = row
            A.append(r)
            b.append(lo - row @ fA[2 * i:2 * i + 2])
    return G, np.array(A), np.array(b)


def test_optimal_internal_force_equals_scipy(optimal):
    name, model, c, man, states = optimal
    params = np.array([p["default"] for p in man["params"]])
    rng = np.random.default_rng(0)
    checked = 0
    for x in states:
        ref = c.reference(rng.uniform(0, 12), params)
        status, (fN,) = c.call("internal_force", x, ref, params)
        G, A, b = _problem(c, man, x, ref, params)
        # SciPy: SLSQP on the scaled problem, started from a feasible point found by HiGHS
        sc = max(1.0, np.max(np.abs(b)))
        n = len(fN)
        lp = linprog(np.zeros(n), A_ub=-A, b_ub=-b / sc, A_eq=G, b_eq=np.zeros(3), bounds=[(None, None)] * n,
                     method="highs")
        res = minimize(lambda u: u @ u, lp.x if lp.success else np.zeros(n), jac=lambda u: 2 * u, method="SLSQP",
                       constraints=[{"type": "eq", "fun": lambda u: G @ u, "jac": lambda u: G},
                                    {"type": "ineq", "fun": lambda u: A @ u - b / sc, "jac": lambda u: A}],
                       options={"ftol": 1e-13, "maxiter": 1000})
        if status == 0:
            assert lp.success and res.success, res.message
            assert np.max(np.abs(fN - sc * res.x)) <= 1e-6, (fN, sc * res.x)
            assert np.min(A @ fN - b) >= -1e-9 and np.max(np.abs(G @ fN)) < 1e-12
            checked += 1
    assert checked >= 10


def test_infeasible_gives_status_and_least_violation(optimal):
    name, model, c, man, states = optimal
    params = np.array([p["default"] for p in man["params"]])
    params[3] = man["mu"] + 0.3  # mu - mu_margin < 0: no force is inside every tightened cone
    x = states[0]
    ref = c.reference(0.3, params)
    status, (fN,) = c.call("internal_force", x, ref, params)
    assert status == man["status"]["INFEASIBLE_INTERNAL_FORCE"]["code"]
    assert np.all(np.isfinite(fN))
    st_tau, (tau,) = c.call("control", x, ref, params)
    assert st_tau == status and np.all(np.isfinite(tau))  # the control law still gives torques
    G, A, b = _problem(c, man, x, ref, params)
    # LP: min t s.t. A f + t >= b, G f = 0 (scipy's HiGHS)
    n = len(fN)
    lp = linprog(np.r_[np.zeros(n), 1.0], A_ub=-np.c_[A, np.ones(len(b))], b_ub=-b,
                 A_eq=np.c_[G, np.zeros(3)], b_eq=np.zeros(3), bounds=[(None, None)] * (n + 1), method="highs")
    assert lp.success
    worst = np.max(b - A @ fN)
    assert worst == pytest.approx(lp.x[-1], abs=1e-7)


def test_numpy_qp_reference_matches_scipy_on_random_problems():
    """Feasible: the min-norm point against SLSQP (1e-6).  Infeasible: the least worst violation
    against HiGHS' LP min t s.t. C v + t >= d, which is then bounded (a recession direction with
    t -> -inf would give C v > 0, making the QP feasible), so its status must be 0 (optimal) and
    t > 0; 1e-8.  Both kinds occur among the 40 problems."""
    rng = np.random.default_rng(1)
    kinds = {0: 0, 1: 0}
    for _ in range(40):
        k, m = rng.integers(1, 4), rng.integers(3, 9)
        C, d = rng.normal(size=(m, k)), rng.normal(size=m)
        y, status = min_norm_qp(C, d)
        kinds[status] += 1
        if status == 0:
            res = minimize(lambda v: v @ v, np.zeros(k), jac=lambda v: 2 * v, method="SLSQP",
                           constraints=[{"type": "ineq", "fun": lambda v: C @ v - d, "jac": lambda v: C}],
                           options={"ftol": 1e-16, "maxiter": 500})
            assert np.max(np.abs(y - res.x)) < 1e-6
        else:
            lp = linprog(np.r_[np.zeros(k), 1.0], A_ub=-np.c_[C, np.ones(m)], b_ub=-d,
                         bounds=[(None, None)] * (k + 1), method="highs")
            assert lp.status == 0, lp.message
            assert lp.x[-1] > 1e-9  # a real violation
            assert np.max(d - C @ y) == pytest.approx(lp.x[-1], abs=1e-8)
    assert kinds[0] >= 5 and kinds[1] >= 5, kinds


def test_consistency_casadi_optimal_internal_force_matches_c(optimal):
    """Consistency check: the CasADi Functions and the C are printed from the same staged
    program, so this tests the printers, not the physics (which test_optimal_internal_force_
    equals_scipy does)."""
    name, model, c, man, states = optimal
    fns = pipeline.casadi_for(model)
    params = np.array([p["default"] for p in man["params"]])
    for x in states[:5]:
        ref = c.reference(0.7, params)
        np.testing.assert_allclose(np.array(fns["internal_force"](x, ref, params)).ravel(),
                                   c.internal_force(x, ref, params), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.array(fns["control"](x, ref, params)).ravel(),
                                   c.control(x, ref, params), rtol=1e-9, atol=1e-12)


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "run"
    assert cli.main(["reproduce", "--out", str(out), "--no-gif"]) == 0
    return out


@pytest.mark.parametrize("hand", list(SPECS))
def test_reproduce_memo_section_5(reproduced, hand):
    s = {m: json.loads((reproduced / hand / m / "summary.json").read_text()) for m in ("none", "heuristic", "optimal")}
    assert s["none"]["fraction_outside_cone"] > 0.5
    assert max(s["heuristic"]["worst_friction_ratio"]) < 1
    assert max(s["optimal"]["worst_friction_ratio"]) < 1 and s["optimal"]["fraction_outside_cone"] == 0
    assert s["optimal"]["min_normal_force"] >= 0.1 - 1e-9  # f_min
    assert s["optimal"]["max_internal_force"] < s["heuristic"]["max_internal_force"]
    assert s["optimal"]["status"] == 0
    for m in s:
        for pic in ("frames.png", "tracking.png", "friction.png", "forces.png"):
            with Image.open(reproduced / hand / m / pic) as im:
                im.verify()
            with Image.open(reproduced / hand / m / pic) as im:
                assert im.size[0] > 300 and im.size[1] > 200
    report = (reproduced / "report.md").read_text()
    assert f"## {hand}" in report and f"{hand}/optimal/frames.png" in report


@pytest.mark.parametrize("hand", ["three_finger_ball", "three_finger_ellipsoid"])
def test_reproduce_spatial_hands(reproduced, hand):
    """The spatial example hands under gravity: f_N = 0 leaves every cone all the time, the heuristic
    grasp force stays inside them with every contact pressed (min f_n > 0); the pictures exist."""
    s = {m: json.loads((reproduced / hand / m / "summary.json").read_text()) for m in ("none", "heuristic")}
    assert s["none"]["fraction_outside_cone"] == 1.0
    assert max(s["heuristic"]["worst_friction_ratio"]) < 0.5 and s["heuristic"]["fraction_outside_cone"] == 0
    assert s["heuristic"]["min_normal_force"] > 1.0
    assert s["heuristic"]["max_position_error_m"] == pytest.approx(s["none"]["max_position_error_m"], rel=1e-6)
    for m in s:
        with Image.open(reproduced / hand / m / "frames.png") as im:
            assert im.size[0] > 300 and im.size[1] > 200
    report = (reproduced / "report.md").read_text()
    assert f"## {hand}" in report and f"{hand}/heuristic/frames.png" in report and "max orientation error" in report


def test_simulate_plot_writes_an_animation(tmp_path, capsys):
    out = tmp_path / "o"
    code = cli.main(["simulate", str(SPECS["three_finger_rail"]), "--plot", "--internal-force", "optimal",
                     "--duration", "2", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    with Image.open(out / "animation.gif") as im:
        assert im.format == "GIF" and im.n_frames > 10
    for pic in ("frames.png", "tracking.png", "friction.png", "forces.png"):
        with Image.open(out / pic) as im:
            im.verify()


def test_consistency_float_build_of_the_optimal_internal_force(optimal):
    """Consistency check (float C against double C of the same program): the float build's QP
    (tolerance 1e-5) picks the same active set as the double build at well-conditioned states:
    f_N agrees to single precision."""
    name, model, c, man, states = optimal
    _, c32, _ = pipeline.compiled(model, "float", harness=False)
    params = np.array([p["default"] for p in man["params"]])
    for x in states:
        ref = c.reference(0.4, params)
        st64, (f64,) = c.call("internal_force", x, ref, params)
        st32, (f32,) = c32.call("internal_force", x, ref, params)
        assert st64 == st32 == 0
        assert np.max(np.abs(f32 - f64)) <= 1e-4 * max(1.0, np.max(np.abs(f64)))


def test_simulation_runs_through_an_infeasible_internal_force(tmp_path, capsys):
    """A cone tightened to mu - mu_margin = 0.01 leaves no admissible internal force once the
    contacts are no longer antipodal: the loop goes on with the least-violating one, and the
    summary counts the steps; mu_margin >= mu (an empty cone) is refused like a bad spec."""
    out = tmp_path / "inf"
    code = cli.main(["simulate", str(SPECS["two_finger_ellipse"]), "--internal-force", "optimal", "--param",
                     "mu_margin=0.49", "--duration", "1", "--out", str(out), "--allow-slip"])
    stdout, stderr = capsys.readouterr()
    assert code == 0, stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == 0 and s["steps"] == 1000
    assert 100 < s["infeasible_internal_force_steps"] <= 1001
    assert "no internal force kept every contact" in stdout
    assert s["max_deviation_from_linear_error_dynamics"] < 1e-6  # the motion itself is unaffected
    bad = cli.main(["simulate", str(SPECS["two_finger_ellipse"]), "--internal-force", "optimal", "--param",
                    "mu_margin=0.6", "--out", str(tmp_path / "x")])
    stdout, stderr = capsys.readouterr()
    assert bad != 0 and "control.mu_margin: must be < mu = 0.5 (got 0.6)" in stderr
    bad = cli.main(["simulate", str(SPECS["two_finger_ellipse"]), "--param", "mu_margin", "--out", str(tmp_path / "x")])
    stdout, stderr = capsys.readouterr()
    assert bad != 0 and "expected NAME=VALUE" in stderr and "Traceback" not in stdout + stderr
