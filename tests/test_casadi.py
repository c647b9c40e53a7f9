"""CasADi emission (issue 4): serialized Functions with the C interface, cross-checked against the
C (consistency checks: both are printed from the same staged program) and by algorithmic
differentiation against finite differences (a real derivative check); the CasADi closed loop;
the nlpsol example.  The CLI runs are in-process (`rollgen.cli.main`)."""

import json
import sys

import casadi as ca
import numpy as np
import pytest

import rollgen
from rollgen import cli, pipeline
from rollgen.runtime.validate import validate_casadi
from conftest import ROOT, SPECS

NAMES = ["control", "forward_dynamics", "contact_rates", "grasp_map", "hand_jacobian", "reference"]


def test_generated_casadi_files_load_with_the_c_signatures(hand):
    man = json.loads((ROOT / "generated" / hand.name / "model.json").read_text())
    for name in NAMES + ["internal_force"]:
        f = ca.Function.load(str(ROOT / "generated" / hand.name / f"{hand.name}_{name}.casadi"))
        spec = man["functions"][name]
        assert f.name() == f"{hand.name}_{name}"
        assert [f.name_in(i) for i in range(f.n_in())] == [i["name"] for i in spec["inputs"]]
        assert [f.name_out(i) for i in range(f.n_out())] == [o["name"] for o in spec["outputs"]]
        for i, inp in enumerate(spec["inputs"]):
            assert f.size1_in(i) * f.size2_in(i) == inp["size"] and f.size2_in(i) == 1
        for i, out in enumerate(spec["outputs"]):
            assert [f.size1_out(i), f.size2_out(i)] == (out["shape"] if out["shape"][1] > 1 else [out["size"], 1])
    G = ca.Function.load(str(ROOT / "generated" / hand.name / f"{hand.name}_grasp_map.casadi"))
    assert G.size_out(0) == (3, 2 * hand.nc)


def test_consistency_casadi_functions_helper_from_folder_and_from_spec(hand):
    """Consistency check: the shipped .casadi files and the Functions built from the spec agree."""
    from_dir = rollgen.casadi_functions(ROOT / "generated" / hand.name)
    from_spec = rollgen.casadi_functions(SPECS[hand.name])
    assert set(NAMES) <= set(from_dir) and set(NAMES) <= set(from_spec)
    x = hand.states[0]
    for name in ("grasp_map", "hand_jacobian", "contact_rates"):
        np.testing.assert_allclose(np.array(from_dir[name](x, hand.params)), np.array(from_spec[name](x, hand.params)),
                                   rtol=1e-14, atol=1e-15)


def test_consistency_casadi_agrees_with_c_and_ad_with_symbolic_rates(hand):
    """Consistency check: CasADi vs C on every function, and CasADi's AD of G, J-bar along the
    motion vs the model's symbolic Gdot, Jbardot (all from the same staged program; the
    independent derivative checks are test_model_fd's differences and the AD test below)."""
    _, c, man = pipeline.compiled(hand.model)
    fns = rollgen.casadi_functions(ROOT / "generated" / hand.name)
    times = np.linspace(0.1, 12.0, len(hand.states))
    checks = validate_casadi(man, c, fns, hand.pm.quantities(["Gdot", "Jbardot"]), hand.states, hand.params, times)
    assert len(checks) == 3
    for ch in checks:
        assert ch.ok, (ch.name, ch.worst)


def test_casadi_ad_of_control_matches_finite_differences(hand):
    """CasADi's Jacobian of the control law (an MPC user's gradient) vs central differences."""
    fns = rollgen.casadi_functions(ROOT / "generated" / hand.name)
    x = ca.SX.sym("x", len(hand.x0))
    ref = fns["reference"](0.5, hand.params)
    J = ca.Function("J", [x], [ca.jacobian(fns["control"](x, ref, hand.params), x)])
    for xs in hand.states[:3]:
        Jad = np.array(J(xs))
        h = 1e-6
        fd = np.column_stack([(np.array(fns["control"](xs + h * e, ref, hand.params)) -
                               np.array(fns["control"](xs - h * e, ref, hand.params))).ravel() / (2 * h)
                              for e in np.eye(len(xs))])
        assert np.max(np.abs(Jad - fd)) / max(1, np.max(np.abs(fd))) < 1e-6


def test_consistency_simulate_backend_casadi_agrees_with_c(hand, tmp_path, capsys):
    """Consistency check: `rollgen simulate --backend casadi` and the C harness give the same
    trajectory (0.5 s, 500 RK4 steps; same program, different printers)."""
    outs = {}
    for backend in ("c", "casadi"):
        d = tmp_path / backend
        code = cli.main(["simulate", str(SPECS[hand.name]), "--backend", backend, "--duration", "0.5", "--out", str(d)])
        assert code == 0, capsys.readouterr().err
        outs[backend] = (json.loads((d / "summary.json").read_text()),
                         np.loadtxt(d / "trajectory.csv", delimiter=",", skiprows=1))
    (sc, tc), (sx, tx) = outs["c"], outs["casadi"]
    assert sx["backend"] == "casadi" and sc["backend"] == "c" and sc["steps"] == sx["steps"] == 500
    assert np.ptp(tc[:, 1]) > 1e-3  # the object moves
    assert np.max(np.abs(tc - tx)) < 1e-8
    for k in ("max_tracking_error", "max_internal_force", "min_normal_force"):
        assert sx[k] == pytest.approx(sc[k], rel=1e-9)
    np.testing.assert_allclose(sx["worst_friction_ratio"], sc["worst_friction_ratio"], rtol=1e-9)


def test_example_min_grasp_force(tmp_path, capsys):
    """The example's optimum, checked by full simulations on the C just above and below it (one
    hand: the example's code is the same for both)."""
    name = "three_finger_rail"
    sys.path.insert(0, str(ROOT / "examples"))
    import min_grasp_force

    r = min_grasp_force.min_grasp_force(name, samples=300)
    assert r["status"] == "Solve_Succeeded"
    gf = r["grasp_force"]
    assert 0 < gf < r["spec_grasp_force"]  # the memo's heuristic force 2.0 is more than needed
    worst = {}
    for label, value in (("above", gf * 1.02), ("below", gf * 0.95)):
        d = tmp_path / label
        code = cli.main(["simulate", str(SPECS[name]), "--grasp-force", repr(value), "--out", str(d)])
        assert code == (0 if label == "above" else 1), capsys.readouterr().err  # below: the contacts slip
        worst[label] = max(json.loads((d / "summary.json").read_text())["worst_friction_ratio"])
    assert worst["above"] < 1 < worst["below"]
