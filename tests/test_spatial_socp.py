"""The optimal internal force of spatial hands (issue 12): the generated C's interior-point solve
against Clarabel's solution of the same second-order cone program written independently, at 200
random (state, reference, mu_margin, f_min) samples of each spatial example, feasible and
infeasible ones.

The reference is built here from the C's contact points and normals only: G = [I; (r_i x)] from
the points, f_A = G^+ W with W = M_o (a, alpha) + (0, omega x I omega) - (m g, 0) from the spec's
mass and inertia and the commanded acceleration, and the cones in base-frame components,
(mu' n.f, f - (n.f) n) in Q^4 and n.f >= f_min, over all f_N with G f_N = 0 (no squeeze basis,
no whitening, no tangent basis).  Tolerances: objective |f_N|^2 within 1e-6 relative (with a
floor of (1e-6 F_s)^2 for an optimum at f_N = 0), cone residual <= 1e-9 N; infeasible: the
least violation within 2e-6 relative of Clarabel's, and the force the least-norm one at its own
violation (F_s = rms |f_A,i| + f_min, the solver's documented force scale)."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from rollgen import pipeline
from rollgen.model import conic
from rollgen.runtime import quaternion
from rollgen.runtime.validate import commanded_acceleration
from rollgen.layout import Layout
from conftest import SPATIAL_SPECS, check_warm_start_along_the_motion

SAMPLES = 200


def cross(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]], float)


@pytest.fixture(scope="module", params=list(SPATIAL_SPECS))
def hand(request):
    model = pipeline.model_for(str(SPATIAL_SPECS[request.param]), internal_force="optimal")
    path, c, man = pipeline.compiled(model, harness=False)
    return request.param, model, c, man


def samples(model, c, man, n, seed):
    """n random consistent states, each with a random time on the reference, random extra
    object accelerations (up to 50 m/s^2, 1500 rad/s^2: some need more friction than any squeeze
    gives) and random mu_margin (half of them leaving mu' = mu - mu_margin between 0.01 and 0.3),
    f_min."""
    rng = np.random.default_rng(seed)
    xs = pipeline.random_states_for(model, n, seed=seed)
    base = np.array([p["default"] for p in man["params"]])
    names = [p["name"] for p in man["params"]]
    lay = Layout.from_manifest(man)
    mu = man["mu"]
    for x in xs:
        params = base.copy()
        params[names.index("mu_margin")] = rng.choice([0.05, mu - 10 ** rng.uniform(-2, -0.5)])  # mu' 0.01..0.3
        params[names.index("f_min")] = rng.choice([0.1, 0.0, rng.uniform(0, 3)])
        ref = c.reference(rng.uniform(0, 6.3), params)
        ref[lay.ref["accel_d"]] += rng.normal(size=6) * 10 ** rng.uniform(-1, 1.7) * np.r_[1, 1, 1, 30, 30, 30]
        yield x, ref, params


def reference_problem(model, man, c, x, ref, params):
    """(G, f_A, normals, mu', f_min, F_s) written independently of rollgen's staging."""
    lay = Layout.from_manifest(man)
    names = [p["name"] for p in man["params"]]
    fr = c.contact_frames(x, params).reshape(-1, 6)
    pts, nrm = fr[:, :3], fr[:, 3:]
    pos = x[lay.state["position"]]
    G = np.hstack([np.vstack([np.eye(3), cross(p - pos)]) for p in pts])
    spec = model.spec
    m = float(spec.object_mass)
    R = quaternion.rotation(x[lay.state["orientation"]])
    I_w = R @ np.array(spec.object_inertia.matrix(), float) @ R.T
    w = x[lay.state["angular_velocity"]]
    A = commanded_acceleration(lay, x, ref, params[names.index("kp")], params[names.index("kv")])
    W = np.r_[m * A[:3], I_w @ A[3:] + np.cross(w, I_w @ w)] - np.r_[m * np.array(spec.gravity, float), 0, 0, 0]
    fA = np.linalg.pinv(G) @ W
    mu_eff = man["mu"] - params[names.index("mu_margin")]
    f_min = params[names.index("f_min")]
    F_s = np.sqrt(fA @ fA / len(pts) + f_min ** 2)
    return G, fA, nrm, mu_eff, f_min, F_s


def clarabel_solve(P, q, A, b, cones, allow_infeasible=False):
    """Clarabel's solution (None when it proves the problem infeasible and that is allowed)."""
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    sol = clarabel.DefaultSolver(sp.csc_matrix(P), q, sp.csc_matrix(A), b, cones, st).solve()
    if allow_infeasible and "Infeasible" in str(sol.status):
        return None
    assert str(sol.status) in ("Solved", "AlmostSolved"), sol.status
    return np.array(sol.x)


def cone_rows(G, fA, nrm, mu_eff, f_min, nv, shift_col=None, shift=0.0):
    """Clarabel's A, b, cones (s = b - A v) for f = fA + f_N(v), v = (f_N, [t]): G f_N = 0,
    n.f + t >= f_min, (mu' (n.f + t), f - (n.f) n) in Q^4."""
    nc = len(nrm)
    rows, b, cones = [], [], [clarabel.ZeroConeT(6)]
    rows.append(np.hstack([G, np.zeros((6, nv - 3 * nc))]))
    b.append(np.zeros(6))
    lin_A, lin_b = [], []
    soc_A, soc_b = [], []
    for i, n in enumerate(nrm):
        sel = np.zeros((3, nv))
        sel[:, 3 * i:3 * i + 3] = np.eye(3)
        fa = fA[3 * i:3 * i + 3]
        tcol = np.zeros(nv)
        if shift_col is not None:
            tcol[shift_col] = 1.0
        lin_A.append(-(n @ sel) - tcol)
        lin_b.append(n @ fa + shift - f_min)
        P = np.eye(3) - np.outer(n, n)
        soc_A.append(np.vstack([-mu_eff * (n @ sel + tcol), -(P @ sel)]))
        soc_b.append(np.r_[mu_eff * (n @ fa + shift), P @ fa])
    rows.append(np.array(lin_A))
    b.append(np.array(lin_b))
    cones.append(clarabel.NonnegativeConeT(nc))
    for Ai, bi in zip(soc_A, soc_b):
        rows.append(Ai)
        b.append(bi)
        cones.append(clarabel.SecondOrderConeT(4))
    return np.vstack(rows), np.concatenate(b), cones


def violation(fN, fA, nrm, mu_eff, f_min):
    """The least normal shift t that puts every contact force in its cone (<= 0: inside)."""
    f = (fA + fN).reshape(-1, 3)
    fn = np.einsum("ij,ij->i", f, nrm)
    ft = np.linalg.norm(f - fn[:, None] * nrm, axis=1)
    return float(np.max(np.maximum(f_min - fn, ft / mu_eff - fn)))


def test_optimal_internal_force_equals_clarabel(hand):
    name, model, c, man, = hand
    code = {k: v["code"] for k, v in man["status"].items()}
    kinds = {"feasible": 0, "infeasible": 0}
    for x, ref, params in samples(model, c, man, SAMPLES, seed=11):
        status, (fN,) = c.call("internal_force", x, ref, params)
        G, fA, nrm, mu_eff, f_min, F_s = reference_problem(model, man, c, x, ref, params)
        nv = 3 * len(nrm)
        assert np.max(np.abs(G @ fN)) <= 1e-12 * max(1.0, F_s)
        # feasible: Clarabel's least-norm f_N; infeasible (Clarabel's certificate): the least
        # violation t* = min t over |f_N| <= BALL_RADIUS F_s (as documented), then the least norm
        A, b, cones = cone_rows(G, fA, nrm, mu_eff, f_min, nv)
        ref_fN = clarabel_solve(2 * np.eye(nv), np.zeros(nv), A, b, cones, allow_infeasible=True)
        feasible = ref_fN is not None
        t_star = -np.inf
        if not feasible:
            A, b, cones = cone_rows(G, fA, nrm, mu_eff, f_min, nv + 1, shift_col=nv)
            A = np.vstack([A, np.zeros((1, nv + 1)), np.hstack([-np.eye(nv), np.zeros((nv, 1))])])
            b = np.r_[b, conic.BALL_RADIUS * F_s, np.zeros(nv)]
            cones.append(clarabel.SecondOrderConeT(nv + 1))
            t_star = clarabel_solve(np.zeros((nv + 1, nv + 1)), np.r_[np.zeros(nv), 1.0], A, b, cones)[-1]
            # the least norm at the solver's own shift (its f_N's violation; at t* + margin up to
            # the precision of t*: the least-norm force at a given violation is ill-conditioned)
            A, b, cones = cone_rows(G, fA, nrm, mu_eff, f_min, nv, shift=violation(fN, fA, nrm, mu_eff, f_min))
            ref_fN = clarabel_solve(2 * np.eye(nv), np.zeros(nv), A, b, cones)
        obj, ref_obj = fN @ fN, ref_fN @ ref_fN
        where = f"{name}: x={x[:3]}, mu'={mu_eff:.3g}, f_min={f_min:.3g}, t*={t_star:.3g}, status {status}"
        if feasible and np.sqrt(ref_obj) > conic.BALL_RADIUS * F_s:
            # beyond the solver's documented domain (|f_N| <= BALL_RADIUS F_s): not claimed feasible
            assert status in (code["INFEASIBLE_INTERNAL_FORCE"], code["INACCURATE_INTERNAL_FORCE"]), where
            kinds["beyond"] = kinds.get("beyond", 0) + 1
            continue
        assert abs(obj - ref_obj) <= 1e-6 * max(ref_obj, (1e-6 * F_s) ** 2), where
        if feasible:
            kinds["feasible"] += 1
            assert status in (code["OK"], code["INACCURATE_INTERNAL_FORCE"]), where
            assert violation(fN, fA, nrm, mu_eff, f_min) <= 1e-9, where  # inside every cone
        else:
            kinds["infeasible"] += 1
            worst = violation(fN, fA, nrm, mu_eff, f_min)
            if status == code["INACCURATE_INTERNAL_FORCE"]:  # phase I stopped before deciding: no claim
                kinds["undecided"] = kinds.get("undecided", 0) + 1
                assert worst >= t_star - 2e-6 * (F_s + t_star), where
                continue
            assert status == code["INFEASIBLE_INTERNAL_FORCE"], where
            assert worst == pytest.approx(t_star, rel=2e-6, abs=2e-6 * F_s), where
    assert kinds["feasible"] >= 100 and kinds["infeasible"] >= 5 and kinds.get("beyond", 0) + kinds.get("undecided", 0) <= 10, kinds


def test_warm_started_internal_force_equals_clarabel(hand):
    """NAME_internal_force_warm against Clarabel at 100 of the random samples, warm-started three
    ways: from the solution of a neighbouring problem (the commanded acceleration 1 % larger, as
    at the next control step), from the previous, unrelated sample's (the array carried along)
    and from a corrupt array (NaN, marked valid).  Feasible: the same bounds as the solve from
    the start (objective within 1e-6 relative of Clarabel's, cone residual <= 1e-9 N), status OK
    when the warm start was used, else the solve from the start's.  Infeasible: the warm start is
    refused (no point holds every cone) and the result is the solve from the start's to the bit,
    as it is for the corrupt array everywhere.  The neighbour's warm start is used at >= 80 % of
    the feasible samples."""
    name, model, c, man = hand
    code = {k: v["code"] for k, v in man["status"].items()}
    accel = Layout.from_manifest(man).ref["accel_d"]
    nw = man["warm_size"]
    carried = np.zeros(nw)
    feasible = used = 0
    for x, ref, params in samples(model, c, man, 100, seed=13):
        st0, (f0,) = c.call("internal_force", x, ref, params)
        near, warm = ref.copy(), np.zeros(nw)
        near[accel] *= 1.01
        c.call_warm("internal_force", warm, x, near, params)
        runs = []
        for w in (warm, carried):
            st, (f,) = c.call_warm("internal_force", w, x, ref, params)
            runs.append((st, f, w[-1] == 2))
        bad = np.full(nw, np.nan)
        bad[-1] = 1.0
        st_bad, (f_bad,) = c.call_warm("internal_force", bad, x, ref, params)
        assert st_bad == st0 and np.array_equal(f_bad, f0), name
        G, fA, nrm, mu_eff, f_min, F_s = reference_problem(model, man, c, x, ref, params)
        nv = 3 * len(nrm)
        ref_fN = clarabel_solve(2 * np.eye(nv), np.zeros(nv), *cone_rows(G, fA, nrm, mu_eff, f_min, nv),
                                allow_infeasible=True)
        where = f"{name}: x={x[:3]}, mu'={mu_eff:.3g}, f_min={f_min:.3g}, status {st0}"
        if ref_fN is None:
            for st, f, was_used in runs:
                assert not was_used and st == st0 and np.array_equal(f, f0), where
            continue
        ref_obj = ref_fN @ ref_fN
        if np.sqrt(ref_obj) > conic.BALL_RADIUS * F_s:  # beyond the solver's documented domain
            continue
        feasible += 1
        used += runs[0][2]
        for st, f, was_used in runs:
            assert st == (code["OK"] if was_used else st0), where
            assert abs(f @ f - ref_obj) <= 1e-6 * max(ref_obj, (1e-6 * F_s) ** 2), where
            assert violation(f, fA, nrm, mu_eff, f_min) <= 1e-9, where
    print(f"{name}: neighbour's warm start used at {used} of {feasible} feasible samples")
    assert feasible >= 50 and used >= 0.8 * feasible, (feasible, used)


def test_warm_start_along_the_motion(hand):
    """NAME_control_warm, one warm array carried through the closed-loop run at 1 ms, gives
    NAME_control's torques, in double and in float (in double to 1e-9 of the run's largest
    torque, measured 8.8e-15 and 5.5e-12; in float to 1e-4, measured 1.4e-6 and 6.3e-6), and
    uses its warm start at nearly every step (measured 99.98 % for both)."""
    name, model, c, man = hand
    check_warm_start_along_the_motion(name, model)


def test_consistency_casadi_and_float_builds_of_the_spatial_solver(hand):
    """Consistency checks (the same kernels through other printers): CasADi's call nodes against
    the C to the solver's agreement tolerance, and the float C build against the double one: the
    same status, f_N to 2e-4 of its size when feasible (measured: 3.6e-5 at most; an interior
    iterate at float's tolerance was 1e-3 away at degenerate optima before the polish), the least
    violation to what a 1e-3 force
    error allows when not (the least-norm force at that violation is ill-conditioned: the
    admissible set is a sliver)."""
    name, model, c, man = hand
    fns = pipeline.casadi_for(model)
    _, c32, _ = pipeline.compiled(model, "float", harness=False)
    code = {k: v["code"] for k, v in man["status"].items()}
    for x, ref, params in list(samples(model, c, man, 20, seed=5)):
        st, (f64,) = c.call("internal_force", x, ref, params)
        scale = max(1.0, np.max(np.abs(f64)))
        np.testing.assert_allclose(np.array(fns["internal_force"](x, ref, params)).ravel(), f64, atol=1e-7 * scale)
        st32, (f32,) = c32.call("internal_force", x, ref, params)
        assert st32 == st, (st, st32)
        if st == code["OK"]:
            assert np.max(np.abs(f32 - f64)) <= 2e-4 * scale  # the polish ends the float solve at rounding
        else:
            # a force error of 1e-3 |f| moves the violation |f_t| / mu' - f_n by up to 1e-3 |f| / mu'
            G, fA, nrm, mu_eff, f_min, F_s = reference_problem(model, man, c, x, ref, params)
            tol = 1e-3 * (F_s + np.max(np.abs(fA + f64))) / mu_eff
            assert abs(violation(f32, fA, nrm, mu_eff, f_min) - violation(f64, fA, nrm, mu_eff, f_min)) <= tol
