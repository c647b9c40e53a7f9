"""The optimal internal force of planar hands (issues 5, 12): the generated interior-point solve
against SciPy's solution of the same problem written independently (G and the contact normals
from test_independent's NumPy model of the hands), infeasible cases, the solver kernels against
Clarabel on random problems of 2 to 5 contacts in the plane and in space, and the closed-loop
runs of both memo hands with pictures.  The CLI runs are in-process (`rollgen.cli.main`),
reusing the session's derivations."""

import json

import numpy as np
import pytest
from PIL import Image
from scipy.optimize import linprog, minimize

from rollgen import cli, pipeline
from rollgen.emit.python import conic_solver
from rollgen.model import conic
from conftest import SPECS, check_warm_start_along_the_motion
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
    """With mu' = mu - mu_margin = 0.01 some states need more friction than any squeeze gives:
    status INFEASIBLE, torques still computed, and f_N's worst violation -- the least normal
    shift t putting every contact force in its cone -- equals HiGHS' LP min t (over G f_N = 0)
    to 2e-6 of the force scale; an empty cone (mu_margin > mu at run time) is its own error."""
    name, model, c, man, states = optimal
    code = {k: v["code"] for k, v in man["status"].items()}
    params = np.array([p["default"] for p in man["params"]])
    params[3] = man["mu"] - 0.01
    rng = np.random.default_rng(3)
    found = 0
    for x in states:
        ref = c.reference(rng.uniform(0, 12), params)
        ref[6:9] += rng.normal(size=3) * 5
        status, (fN,) = c.call("internal_force", x, ref, params)
        if status != code["INFEASIBLE_INTERNAL_FORCE"]:
            continue
        found += 1
        assert np.all(np.isfinite(fN))
        st_tau, (tau,) = c.call("control", x, ref, params)
        assert st_tau == status and np.all(np.isfinite(tau))  # the control law still gives torques
        G, A, b = _problem(c, man, x, ref, params)
        n = len(fN)
        # each contact's three rows (n, mu' n -+ t) shift by (1, mu', mu') under f_n -> f_n + t
        shift = np.tile([1.0, 0.01, 0.01], len(b) // 3)
        lp = linprog(np.r_[np.zeros(n), 1.0], A_ub=-np.c_[A, shift], b_ub=-b,
                     A_eq=np.c_[G, np.zeros(3)], b_eq=np.zeros(3), bounds=[(None, None)] * (n + 1), method="highs")
        assert lp.success
        worst = np.max((b - A @ fN) / shift)
        assert worst >= lp.x[-1] - 1e-9
        assert worst == pytest.approx(lp.x[-1], rel=1e-5, abs=1e-9), (worst, lp.x[-1])
    assert found >= 2
    params[3] = man["mu"] + 0.3  # mu - mu_margin < 0: no cone at all
    status, _ = c.call("internal_force", states[0], c.reference(0.3, params), params)
    assert status == code["EMPTY_FRICTION_CONE"]


def _random_problem(rng, nc, dim):
    """Contacts on a unit circle or sphere with inward normals tilted at random, f_A random:
    (shape, data p of model/conic.py, and the same problem in base-frame form for Clarabel)."""
    from rollgen.model.internal import squeeze_edges

    pts = rng.normal(size=(nc, dim))
    pts /= np.linalg.norm(pts, axis=1)[:, None]
    nrm = -pts + 0.3 * rng.normal(size=(nc, dim))
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    cols = []
    for i, j in squeeze_edges(nc, dim):
        col = np.zeros(dim * nc)
        col[dim * i:dim * i + dim] = pts[j] - pts[i]
        col[dim * j:dim * j + dim] = pts[i] - pts[j]
        cols.append(col)
    N = np.array(cols).T
    L = np.linalg.cholesky(N.T @ N)
    B = np.linalg.solve(L, N.T).T  # N L^-T: |f_N| = |y|
    fA = rng.normal(size=dim * nc) * 10 ** rng.uniform(-1, 1)
    mu = rng.uniform(0.05, 1.0, nc)
    f_min = rng.choice([0.0, rng.uniform(0, 2)])
    F_s = np.sqrt(fA @ fA / nc + f_min ** 2)
    p = []
    for i in range(nc):
        n, a, Bi = nrm[i], fA[dim * i:dim * i + dim] / F_s, B[dim * i:dim * i + dim]
        if dim == 2:
            T = np.array([[-n[1]], [n[0]]])
        else:  # any orthonormal tangents: |f_t| does not depend on them
            T = np.linalg.svd(np.eye(3) - np.outer(n, n))[0][:, :2]
        p += [n @ a, *(T.T @ a), *(Bi.T @ n), *(T.T @ Bi).ravel(), mu[i]]
    p.append(f_min / F_s)
    return conic.Shape(nc, dim - 1, N.shape[1]), p, (N, B, fA / F_s, nrm, mu, f_min / F_s)


def test_solver_kernels_match_clarabel_on_random_problems():
    """The kernels of model/conic.py (run by the Python backend) against Clarabel on random
    problems of 2-5 planar and 2-4 spatial contacts, in scaled units: the objective to 1e-6
    relative (floor 1e-12) and the cones held (violation <= 1e-9) when feasible; when infeasible
    the status and the least violation (the phase I program, solved by Clarabel) to 2e-6."""
    import clarabel
    import scipy.sparse as sp

    rng = np.random.default_rng(7)
    kinds = {0: 0, 1: 0}
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    for trial in range(60):
        dim = 2 if trial % 2 == 0 else 3
        nc = int(rng.integers(2, 6 if dim == 2 else 5))
        shape, p, (N, B, a, nrm, mu, f_min) = _random_problem(rng, nc, dim)
        y, infeasible, inaccurate = conic_solver(shape)(p)
        k = shape.k

        def cones_of(with_t, shift=0.0):
            """Clarabel rows s = h - A v, v = (y, [t]): n.f (+ t) >= f_min, (mu (n.f (+ t)), P f) in Q."""
            rows, h, cones = [], [], []
            tcol = np.array([[-1.0]]) if with_t else np.zeros((1, 0))
            for i in range(nc):
                n, Bi, ai = nrm[i], B[dim * i:dim * i + dim], a[dim * i:dim * i + dim]
                P = np.eye(dim) - np.outer(n, n)
                rows.append(np.hstack([-(n @ Bi)[None, :], tcol]))
                h.append([n @ ai + shift - f_min])
                cones.append(clarabel.NonnegativeConeT(1))
                rows.append(np.vstack([np.hstack([-mu[i] * (n @ Bi)[None, :], mu[i] * tcol]),
                                       np.hstack([-(P @ Bi), np.zeros((dim, tcol.shape[1]))])]))
                h.append(np.r_[mu[i] * (n @ ai + shift), P @ ai])
                cones.append(clarabel.SecondOrderConeT(1 + dim))
            return np.vstack(rows), np.concatenate(h), cones

        A, h, cones = cones_of(True)  # phase I over |y| <= BALL_RADIUS, as documented
        A = np.vstack([A, np.zeros((1, k + 1)), np.hstack([-np.eye(k), np.zeros((k, 1))])])
        h = np.r_[h, conic.BALL_RADIUS, np.zeros(k)]
        cones.append(clarabel.SecondOrderConeT(k + 1))
        s1 = clarabel.DefaultSolver(sp.csc_matrix((k + 1, k + 1)), np.r_[np.zeros(k), 1.0], sp.csc_matrix(A), h,
                                    cones, st).solve()
        assert str(s1.status) in ("Solved", "AlmostSolved"), s1.status
        t_star = s1.x[-1]
        kinds[int(t_star >= 0)] += 1
        assert infeasible == (t_star >= 0), (trial, t_star)
        f = (a + B @ y).reshape(nc, dim)
        fn = np.einsum("ij,ij->i", f, nrm)
        ft = np.linalg.norm(f - fn[:, None] * nrm, axis=1)
        worst = np.max(np.maximum(f_min - fn, ft / mu - fn))
        if t_star >= 0:
            assert worst == pytest.approx(t_star, rel=2e-6, abs=2e-6), (trial, worst, t_star)
        else:
            assert worst <= 1e-9, trial
        shift = 0.0 if t_star < 0 else t_star + conic.SHIFT_MARGIN * (1 + t_star)
        A, h, cones = cones_of(False, shift)
        s2 = clarabel.DefaultSolver(sp.csc_matrix(2 * np.eye(k)), np.zeros(k), sp.csc_matrix(A), h, cones, st).solve()
        ref = np.array(s2.x) @ np.array(s2.x)
        assert abs(y @ y - ref) <= 1e-6 * max(ref, 1e-12), (trial, nc, dim, y @ y, ref, inaccurate)
    assert kinds[0] >= 20 and kinds[1] >= 5, kinds


def kkt_certificate(y, B, a, nrm, mu, f_min, dim, active_tol=1e-9):
    """How far y is from the optimum of min |y|^2 over the cones, judged without rollgen's code:
    (the worst cone violation, the KKT stationarity residual).  Every contact force
    f_i = a_i + B_i y gives constraints g = n.f - f_min >= 0 and g = mu n.f - |f_t| >= 0; with the
    ones held to within active_tol as active, the residual is min over lambda >= 0 of
    |2 y - sum lambda_j grad g_j| (SciPy's NNLS), relative to max(1, |y|).  For this convex
    problem both near 0 certify that y is the optimum (the KKT conditions); every force must be
    off the cone's apex (f_min > 0 ensures it)."""
    from scipy.optimize import nnls

    nc = len(mu)
    g, grads = [], []
    for i in range(nc):
        n, Bi = nrm[i], B[dim * i:dim * i + dim]
        f = a[dim * i:dim * i + dim] + Bi @ y
        fn, ft = n @ f, f - (n @ f) * n
        assert np.linalg.norm(f) > active_tol, "a contact force at the cone's apex: the cone is not smooth there"
        g.append(fn - f_min)
        grads.append(Bi.T @ n)
        nt = np.linalg.norm(ft)
        g.append(mu[i] * fn - nt)
        grads.append(mu[i] * (Bi.T @ n) - (Bi.T @ ft / nt if nt > 0 else 0 * y))
    g = np.array(g)
    size = max(1.0, np.linalg.norm(y))
    act = [j for j in range(len(g)) if g[j] <= active_tol * size]
    if not act:
        return -min(g.min(), 0), np.linalg.norm(2 * y) / size
    _, res = nnls(np.array([grads[j] for j in act]).T, 2 * y)
    return -min(g.min(), 0), res / size


def test_polished_optimum_meets_the_kkt_conditions():
    """The polish (model/conic.py) puts the optimum where the KKT conditions hold to rounding, as
    an interior-point iterate cannot at a degenerate optimum: on 80 random feasible problems of
    2-5 planar and 2-4 spatial contacts (f_min > 0: no force at a cone's apex) the solution holds
    every cone to 1e-10 (POLISH_KKT) and its stationarity residual over the cones it touches (to
    1e-9) is below 1e-9 (``kkt_certificate``: NumPy and SciPy's NNLS); where the polish is refused (more touching cones than variables, or the
    multipliers cannot be told apart) the solver has gone on to its tight tolerance, so at most
    a few percent may miss the certificate, and those by no more than that tolerance allows."""
    rng = np.random.default_rng(11)
    worst, missed, feasible = 0.0, 0, 0
    for trial in range(800):
        if feasible == 80:
            break
        dim = 2 if trial % 2 == 0 else 3
        nc = int(rng.integers(2, 6 if dim == 2 else 5))
        shape, p, (N, B, a, nrm, mu, f_min) = _random_problem(rng, nc, dim)
        y, infeasible, inaccurate = conic_solver(shape)(p)
        if infeasible or f_min == 0:  # f_min > 0 keeps every force off the apex, where the cone has no gradient
            continue
        feasible += 1
        assert not inaccurate, trial
        violation, residual = kkt_certificate(y, B, a, nrm, mu, f_min, dim)
        assert violation <= 1e-10 * max(1.0, np.linalg.norm(y)), (trial, violation)  # POLISH_KKT
        if residual > 1e-9:  # an interior iterate: its active cones are held to about sqrt(TOL_MU)
            missed += 1
            worst = max(worst, kkt_certificate(y, B, a, nrm, mu, f_min, dim, active_tol=1e-5)[1])
    print(f"{feasible} feasible problems, {missed} without the certificate (worst residual {worst:.1e})")
    assert feasible == 80, feasible
    assert missed <= 0.05 * feasible and worst <= 1e-4, (missed, feasible, worst)


def test_solver_early_stops_change_nothing():
    """run_solve's early stops (the C's: phase I not run when start's point ends it, each phase
    ended at its first nonzero flag) give exactly what running every iteration gives (CasADi's
    unrolled calls): a converged iterate is returned unchanged; and the phase-I skip is taken
    only where it proves feasibility."""
    from rollgen.emit.python import lambdify_program

    rng = np.random.default_rng(3)
    subs = {sym: conic.TOLERANCES["double"][name] for name, sym in conic.SETTINGS.items()}
    by_shape, skipped = {}, 0
    for trial in range(40):
        dim = 2 if trial % 2 == 0 else 3
        shape, p, _ = _random_problem(rng, int(rng.integers(2, 4)), dim)
        if shape not in by_shape:
            by_shape[shape] = {name: lambdify_program(k.graph, [a for _, a, _ in k.fn.inputs],
                                                      [m for _, m, _ in k.fn.outputs], subs)
                               for name, k in conic.kernels(shape).items()}
        fns = by_shape[shape]
        call = lambda name, *args: fns[name](*args)[0].ravel()  # noqa: E731
        stopped, counts, _ = conic.run_solve(shape, call, np.asarray(p, float), stop=lambda flag: flag > 0.5)
        full, _, _ = conic.run_solve(shape, call, np.asarray(p, float))
        np.testing.assert_array_equal(stopped, full)
        if call("start", np.asarray(p, float))[shape.state_size(1) - 1] > 0.5:
            skipped += 1
            assert counts["step1"] == 0 and stopped[shape.k] == 0  # feasible: not reported infeasible
    assert skipped >= 3


def test_warm_start_along_the_motion(optimal):
    """NAME_control_warm, one warm array carried through the closed-loop run at 1 ms, gives
    NAME_control's torques, in double and in float (both are the optimum to POLISH_KKT: in
    double to 1e-9 of the run's largest torque, measured 2.6e-16 and 1.4e-16; in float to 1e-4,
    measured 9.2e-7 and 2.3e-6), and uses its warm start at nearly every step (measured 99.94 %
    and 99.85 %; a step that refuses it solves from the start)."""
    name, model, c, man, _ = optimal
    check_warm_start_along_the_motion(name, model)


def test_consistency_casadi_optimal_internal_force_matches_c(optimal):
    """Consistency check: the CasADi Functions and the C are printed from the same staged
    program, so this tests the printers, not the physics (which test_optimal_internal_force_
    equals_scipy does)."""
    name, model, c, man, states = optimal
    fns = pipeline.casadi_for(model)
    params = np.array([p["default"] for p in man["params"]])
    for x in states[:5]:
        ref = c.reference(0.7, params)
        # an iterative solver: the builds agree to its tolerance (validate.SOLVER_AGREEMENT)
        np.testing.assert_allclose(np.array(fns["internal_force"](x, ref, params)).ravel(),
                                   c.internal_force(x, ref, params), rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(np.array(fns["control"](x, ref, params)).ravel(),
                                   c.control(x, ref, params), rtol=1e-7, atol=1e-12)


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
    grasp force stays inside them with every contact pressed (min f_n > 0), and the optimal one
    keeps every contact inside its tightened cone (friction ratio <= (mu - mu_margin) / mu) and
    f_n >= f_min at every step with less internal force on average; the pictures exist."""
    s = {m: json.loads((reproduced / hand / m / "summary.json").read_text()) for m in ("none", "heuristic", "optimal")}
    opt = s["optimal"]
    assert opt["infeasible_internal_force_steps"] == 0 and opt["fraction_outside_cone"] == 0
    assert max(opt["worst_friction_ratio"]) <= (0.6 - 0.05) / 0.6 + 1e-9
    assert opt["min_normal_force"] >= 0.1 - 1e-9
    assert opt["mean_internal_force"] < s["heuristic"]["mean_internal_force"]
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
    """Consistency check (float C against double C of the same kernels): the float build's
    solver stops at its own tolerance (TOL_MU 1e-5 of the problem's scale, model/conic.py), so
    f_N agrees to 1e-3 of the force, and both report success."""
    name, model, c, man, states = optimal
    _, c32, _ = pipeline.compiled(model, "float", harness=False)
    params = np.array([p["default"] for p in man["params"]])
    for x in states:
        ref = c.reference(0.4, params)
        st64, (f64,) = c.call("internal_force", x, ref, params)
        st32, (f32,) = c32.call("internal_force", x, ref, params)
        assert st64 == st32 == 0
        assert np.max(np.abs(f32 - f64)) <= 1e-3 * max(1.0, np.max(np.abs(f64)))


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
