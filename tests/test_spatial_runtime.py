"""The spatial runtime (issue 11, item 4): grasp assembly, the C harness's closed loop with the
quaternion renormalised and the velocities projected, the CasADi path, validation, the watched
limits and the command line, on the example hands of docs/interface.md §7.4.

Tolerances: the position error against the closed-form linear error ODE (CHS 4.15 with ERRATA
E8) to 1e-9 m; contact drift (the constraint residual, nonholonomic rolling, ERRATA E6) to 1e-8
m over the 2 pi s motion; C against CasADi trajectories to 1e-9 (the same RK4 on two builds of
the same graph: a consistency check).  The physics is checked against independent references in
test_spatial_model.py and test_spatial_dynamics.py; here the runtime that drives it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import ROOT, SPATIAL_SPECS
from rollgen import pipeline
from rollgen.cli import main
from rollgen.layout import Layout
from rollgen.runtime.assemble import block_conds, hand_size, random_states
from rollgen.runtime.quaternion import error_angle as quaternion_error_angle
from rollgen.runtime.quaternion import rotation
from rollgen.runtime.simulate import Limits, linear_error_prediction

EGG = ROOT / "examples" / "three_finger_egg3d.yaml"
_hands: dict = {}


def prepared(name: str):
    if name not in _hands:
        _hands[name] = pipeline.prepare(str(SPATIAL_SPECS.get(name, EGG)))
    return _hands[name]


_runs: dict = {}


def full_run(name: str):
    """The example motion over its 2 pi s at 1 ms, heuristic internal force (cached)."""
    if name not in _runs:
        h = prepared(name)
        _runs[name] = pipeline.run_closed_loop(h, h.params, h.x0, h.spec.duration, 1e-3, Limits())
    return _runs[name]


@pytest.fixture(scope="module", params=list(SPATIAL_SPECS))
def hand(request):
    return prepared(request.param)


def test_assembled_grasp_is_consistent(hand):
    """The assembled state: contact residual <= 1e-12, unit quaternion, held contact parameters
    at the spec's values, and the fingers roll with the object: Jbar qdot = G^T (v, omega)."""
    lay = Layout.from_manifest(hand.man)
    x, c, p = hand.x0, hand.c, hand.params
    assert np.max(np.abs(c.constraint_residual(x, p))) <= 1e-12
    assert abs(np.linalg.norm(x[lay.state["orientation"]]) - 1) <= 1e-15
    for i, f in enumerate(hand.man["fingers"]):
        assert np.allclose(x[lay.xi_of(i, "o")], f["start"]["xi_o"], atol=0, rtol=0)  # held: u_o, v_o
    z = lay.sizes()
    G = c.grasp_map(x, p).reshape(z["g_rows"], z["g_cols"])
    J = c.hand_jacobian(x, p).reshape(z["jbar_rows"], lay.nq)
    assert np.allclose(J @ x[lay.state["qdot"]], G.T @ x[lay.state["twist"]], atol=1e-15)
    # the example hands start in a well-conditioned grasp (docs/interface.md §7.4: sigma_min > 0.014)
    assert max(block_conds(hand.man, c.hand_jacobian(x, p))) < 20
    assert hand_size(hand.man, c.grasp_map, x, p) == pytest.approx(0.035 if "ball" in hand.man["name"] else 0.04,
                                                                   rel=0.15)


def test_random_states_are_consistent_and_varied(hand):
    c, p = hand.c, hand.params
    lay = Layout.from_manifest(hand.man)
    xs = random_states(hand.man, c.constraint_residual, c.grasp_map, c.hand_jacobian, p, 5, seed=3)
    for x in xs:
        assert np.max(np.abs(c.constraint_residual(x, p))) <= 1e-12
        assert abs(np.linalg.norm(x[lay.state["orientation"]]) - 1) <= 1e-12
    turns = [quaternion_error_angle(x[lay.state["orientation"]], hand.x0[lay.state["orientation"]])[0] for x in xs]
    assert max(turns) > 0.02  # the object really turned between them


@pytest.mark.parametrize("name", list(SPATIAL_SPECS))
def test_closed_loop_tracks_with_the_linear_position_error_and_decaying_orientation_error(name):
    """2 pi s at 1 ms on the C harness: status 0; p_d - p follows the linear error ODE (ERRATA E8:
    v_dot = a exactly) to 1e-9 m, recomputed here from the trajectory; the orientation error
    angle of R_d R^T (recomputed from the quaternions) decays; the contact drift stays below
    1e-8 m; Q stays unit."""
    traj, s = full_run(name)
    h = prepared(name)
    lay = Layout.from_manifest(h.man)
    assert s["status"] == 0 and s["stop"] is None and s["steps"] == 6283
    e = traj.ref[:, 0:3] - traj.state[:, lay.state["position"]]
    ed = traj.ref[:, 7:10] - traj.state[:, lay.state["velocity"]]
    kp, kv = h.params[0], h.params[1]
    pred = linear_error_prediction(e[0], ed[0], kp, kv, traj.t)
    assert np.max(np.abs(e - pred)) <= 1e-9
    assert np.max(np.abs(e)) > 1e-4  # started off the motion (at rest, the motion moves): a real test
    ang = quaternion_error_angle(traj.ref[:, 3:7], traj.state[:, lay.state["orientation"]])
    assert ang.max() > 1e-2 and ang[-1] < 1e-6 * ang.max()
    assert np.all(np.diff(ang[ang.argmax():][::500]) < 0)  # decays after its peak
    assert s["max_contact_drift_m"] <= 1e-8 and s["max_normal_drift"] <= 1e-8
    Q = traj.state[:, lay.state["orientation"]]
    assert np.max(np.abs(np.linalg.norm(Q, axis=1) - 1)) <= 1e-12
    assert s["max_position_error_m"] == pytest.approx(np.max(np.linalg.norm(e, axis=1)), rel=1e-12)
    assert s["max_orientation_error_rad"] == pytest.approx(ang.max(), rel=1e-9)


@pytest.mark.parametrize("name", list(SPATIAL_SPECS))
def test_heuristic_force_stays_inside_the_cones(name):
    """With the heuristic internal force every contact stays inside its 3-D friction cone over
    the whole motion; the friction ratios are recomputed here from the recorded forces and
    frames (|f - (f.n) n| / (mu f.n))."""
    traj, s = full_run(name)
    h = prepared(name)
    K, nc = len(traj.t), h.man["nc"]
    f = traj.fc.reshape(K, nc, 3)
    n = traj.frames.reshape(K, nc, 6)[:, :, 3:]
    fn = np.einsum("kij,kij->ki", f, n)
    ratio = np.linalg.norm(f - fn[:, :, None] * n, axis=2) / (h.man["mu"] * fn)
    assert np.all(fn > 0) and ratio.max() < 0.5
    assert np.allclose(ratio.max(axis=0), s["worst_friction_ratio"], rtol=1e-9)
    assert s["fraction_outside_cone"] == 0 and s["first_cone_violation"] is None


def test_without_grasp_force_gravity_pulls_the_contacts_out_of_their_cones(tmp_path, capsys):
    """grasp_force 0: the fingers carry the weight by friction alone -- every contact is outside its
    cone, and the command says so with exit 1 (unless --allow-slip)."""
    code = main(["simulate", str(SPATIAL_SPECS["three_finger_ball"]), "--param", "grasp_force=0",
                 "--duration", "0.5", "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert code == 1 and "FAILED: contact" in out
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["fraction_outside_cone"] == 1.0 and s["grasp_force"] == 0.0
    code = main(["simulate", str(SPATIAL_SPECS["three_finger_ball"]), "--param", "grasp_force=0",
                 "--duration", "0.5", "--allow-slip", "--out", str(tmp_path / "o2")])
    assert code == 0


def test_casadi_path_agrees_with_the_c_harness():
    """Consistency check: the CasADi Functions' RK4 with projection and renormalisation follows
    the C harness's trajectory (0.5 s at 2 ms) to 1e-9."""
    from rollgen.runtime.casadi_sim import simulate_casadi

    h = prepared("three_finger_ball")
    tc, _ = pipeline.run_closed_loop(h, h.params, h.x0, 0.5, 2e-3, Limits(), reach=False)
    tk, sk = simulate_casadi(pipeline.casadi_for(h.model), h.man, h.x0, h.params, 2e-3, 0.5, Limits(), 0.035)
    assert sk["status"] == 0
    assert np.max(np.abs(tc.state - tk.state)) <= 1e-9
    assert np.max(np.abs(tc.tau - tk.tau)) <= 1e-9 * max(1.0, np.max(np.abs(tc.tau)))


def test_cond_limit_stops_the_run_with_the_block_condition_number():
    """The harness's cond(J-bar_i) (Jacobi eigenvalues of the 3x3 block's J^T J) stops the run at
    the first sample past the limit and reports numpy's 2-norm condition number of that block."""
    from rollgen.runtime.simulate import run_harness

    h = prepared("three_finger_ball")
    conds = block_conds(h.man, h.c.hand_jacobian(h.x0, h.params))
    limit = 0.999 * max(conds)
    lim = Limits(cond_jbar=limit).vector(h.man, 0.035)
    traj = run_harness(h.lib, h.man, h.x0, h.params, 1e-3, 0.01, lim)
    assert traj.status == -2 and len(traj.t) == 1
    stop = traj.stop
    assert stop["t"] == 0.0 and stop["limit"] == "cond(J-bar) of a finger"
    i = [f["name"] for f in h.man["fingers"]].index(stop["finger"])
    assert stop["value"] == pytest.approx(conds[i], rel=1e-10) and conds[i] > limit
    assert i == next(k for k, c in enumerate(conds) if c > limit)  # the first finger past it


def test_a_run_stopped_at_its_first_sample_says_why(tmp_path, capsys):
    code = main(["simulate", str(SPATIAL_SPECS["three_finger_ball"]), "--max-cond", "1.5", "--no-reach-check",
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code != 0 and "cond(J-bar) of a finger" in err and "past the limit 1.5" in err
    assert "unknown status" not in err and not (tmp_path / "o").exists()


def test_validate_command_passes_on_the_egg(tmp_path, capsys):
    """``rollgen validate`` on the general parametric surface (examples/three_finger_egg3d.yaml):
    every check within its tolerance, the E8 closed loop and the O(h^2) residual order among them."""
    code = main(["validate", str(EGG), "--samples", "3", "--no-casadi", "--json", str(tmp_path / "v.json")])
    out = capsys.readouterr().out
    assert code == 0, out
    doc = json.loads((tmp_path / "v.json").read_text())
    names = {c["name"] for c in doc["checks"]}
    assert "closed loop: (v_dot, omega_dot) = (a, alpha) with e_R (E8)" in names
    assert any("order of the residual" in n for n in names) and doc["passed"]


def test_float_build_agrees_with_double_at_random_states():
    """The float build of the spatial controller (single-precision maths) against the double one
    at consistent random states: torques to 1e-4 relative to their size."""
    from rollgen.runtime.build import CFunctions

    h = prepared("three_finger_ball")
    path, cf, _ = pipeline.compiled(h.model, "float", harness=False)
    xs = random_states(h.man, h.c.constraint_residual, h.c.grasp_map, h.c.hand_jacobian, h.params, 6, seed=5)
    worst = 0.0
    for k, x in enumerate(xs):
        r = h.c.reference(0.3 * k, h.params)
        td = h.c.control(x, r, h.params)
        tf = cf.control(x.astype(np.float32), r.astype(np.float32), h.params.astype(np.float32))
        worst = max(worst, float(np.max(np.abs(tf - td)) / np.max(np.abs(td))))
    assert isinstance(cf, CFunctions) and worst <= 1e-4
    print(f"float vs double torques: {worst:.2g}")


def test_the_independent_e_R_matches_the_quaternion_angle():
    """The validation's numpy e_R and the summary's error angle agree: |e_R| = sin(angle)."""
    rng = np.random.default_rng(2)
    for _ in range(5):
        q1, q2 = rng.normal(size=4), rng.normal(size=4)
        q1, q2 = q1 / np.linalg.norm(q1), q2 / np.linalg.norm(q2)
        M = rotation(q1) @ rotation(q2).T
        S = M - M.T
        e = 0.5 * np.array([S[2, 1], S[0, 2], S[1, 0]])
        assert np.linalg.norm(e) == pytest.approx(np.sin(quaternion_error_angle(q1, q2)[0]), abs=1e-12)
