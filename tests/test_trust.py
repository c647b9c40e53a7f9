"""Every "OK" is physically meaningful and no user file is ever lost (issue 10).

Output folders: rollgen writes only into folders it owns (marked by .rollgen-output.json) and
refuses anything else before doing any work.  Physics: clockwise or open curves are refused by
the loader; a run that leaves the grasp manifold, reaches a singular finger or spins a joint
stops at the first such sample with a nonzero exit naming when, which finger and which limit; a
desired motion the fingers cannot follow is refused before simulating; runtime parameters are
checked like the spec and re-assemble the grasp."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from rollgen import cli, pipeline
from rollgen.errors import SpecError
from rollgen.spec.load import load_spec_text
from conftest import ROOT, SPECS, spec_variant

TWO = str(SPECS["two_finger_ellipse"])


def run(capsys, *argv, cwd=None):
    """(exit code, stdout, stderr) of the CLI, in-process (derivations cached in the session)."""
    old = Path.cwd()
    if cwd:
        os.chdir(cwd)
    try:
        code = cli.main([str(a) for a in argv])
    finally:
        os.chdir(old)
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


# -- data: never delete or overwrite what rollgen did not write -------------------------------

def test_out_folder_with_user_files_is_refused_and_kept(tmp_path, capsys):
    user = tmp_path / "mine"
    (user / "data").mkdir(parents=True)
    (user / "notes.txt").write_text("my notes")
    (user / "data" / "x.csv").write_text("1,2")
    for argv in (["simulate", TWO, "--out", user], ["firmware", TWO, "--out", user],
                 ["reproduce", "--out", user], ["analyze", TWO, "--plot", user],
                 ["generate", TWO, "-o", tmp_path, "--backend", "c"]):
        if argv[0] == "generate":
            (tmp_path / "two_finger_ellipse").mkdir()
            (tmp_path / "two_finger_ellipse" / "notes.txt").write_text("keep")
        code, out, err = run(capsys, *argv)
        assert code != 0 and "not written by rollgen" in err, (argv, err)
    assert (user / "notes.txt").read_text() == "my notes" and (user / "data" / "x.csv").read_text() == "1,2"
    assert (tmp_path / "two_finger_ellipse" / "notes.txt").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine", "two_finger_ellipse"]


def test_out_pwd_never_deletes_the_spec(tmp_path, capsys):
    spec = tmp_path / "my.yaml"
    spec.write_text(Path(TWO).read_text())
    code, _, err = run(capsys, "simulate", spec, "--out", tmp_path, "--duration", "0.1")
    assert code != 0 and "my.yaml" in err
    code, _, err = run(capsys, "simulate", "my.yaml", "--out", ".", "--duration", "0.1", cwd=tmp_path)
    assert code != 0 and "not written by rollgen" in err
    assert spec.read_text() == Path(TWO).read_text() and [p.name for p in tmp_path.iterdir()] == ["my.yaml"]


def test_out_dot_in_an_empty_folder_and_again(tmp_path, capsys):
    """--out . works in an empty folder and replaces only rollgen's own files the second time."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for _ in range(2):
        code, out, err = run(capsys, "simulate", TWO, "--out", ".", "--duration", "0.2", cwd=run_dir)
        assert code == 0, err
        assert sorted(p.name for p in run_dir.iterdir()) == [".rollgen-output.json", "summary.json", "trajectory.csv"]
    marker = json.loads((run_dir / ".rollgen-output.json").read_text())
    assert marker["written_by"] == "rollgen" and sorted(marker["files"]) == ["summary.json", "trajectory.csv"]
    (run_dir / "notes.txt").write_text("added later")
    code, _, err = run(capsys, "simulate", TWO, "--out", ".", "--duration", "0.2", cwd=run_dir)
    assert code != 0 and "notes.txt" in err and (run_dir / "notes.txt").exists()


def test_owned_folder_is_replaced_atomically(tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = run(capsys, "simulate", TWO, "--out", out, "--duration", "0.2")
    assert code == 0, err
    first = (out / "summary.json").read_text()
    code, _, err = run(capsys, "simulate", TWO, "--out", out, "--duration", "0.3")
    assert code == 0, err
    assert (out / "summary.json").read_text() != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no temporary or old folder left


def test_generate_float_does_not_replace_the_double_build(tmp_path, capsys):
    code, out, err = run(capsys, "generate", TWO, "-o", tmp_path, "--backend", "c")
    assert code == 0, err and "double build" in out
    h = (tmp_path / "two_finger_ellipse" / "two_finger_ellipse.h").read_text()
    code, _, err = run(capsys, "generate", TWO, "-o", tmp_path, "--backend", "c", "--real", "float")
    assert code != 0 and "holds another build" in err and "--replace" in err
    assert (tmp_path / "two_finger_ellipse" / "two_finger_ellipse.h").read_text() == h
    code, out, err = run(capsys, "generate", TWO, "-o", tmp_path, "--backend", "c", "--real", "float", "--replace")
    assert code == 0 and "float build" in out
    assert "typedef float" in (tmp_path / "two_finger_ellipse" / "two_finger_ellipse.h").read_text()


def test_committed_generated_folders_are_owned_by_rollgen():
    """generate into the repository's generated/ replaces only what rollgen wrote there."""
    from rollgen.emit.writer import check_target

    for name in SPECS:
        check_target(ROOT / "generated" / name, "-o", "generate", {"real": "double", "internal_force": "heuristic",
                                                         "backends": "c,casadi"})


def test_json_reports_never_overwrite_user_files(tmp_path, capsys):
    mine = tmp_path / "results.json"
    mine.write_text('{"my": "data"}')
    code, _, err = run(capsys, "validate", TWO, "--samples", "1", "--no-casadi", "--json", mine)
    assert code != 0 and "not written by rollgen" in err and json.loads(mine.read_text()) == {"my": "data"}
    ours = tmp_path / "ours.json"
    for _ in range(2):  # rollgen's own report may be rewritten
        code, _, err = run(capsys, "analyze", TWO, "--json", ours)
        assert code == 0, err
    assert json.loads(ours.read_text())["written_by"] == "rollgen"


# -- physics that cannot be ---------------------------------------------------------------------

OBJECT = "  shape: {ellipse: {a: 0.6, b: 0.4}}"
TIP = "shape: {ellipse: {a: 0.2, b: 0.1}}"


@pytest.mark.parametrize("where,old,new,field", [
    ("object", OBJECT, '  shape: {curve: {x: "0.6*cos(u)", y: "-0.4*sin(u)", parameter: u}}', "object.shape.curve"),
    ("fingertip", TIP, 'shape: {curve: {x: "0.2*cos(u)", y: "-0.1*sin(u)", parameter: u}}', "fingers[0].tip.shape.curve"),
])
def test_clockwise_curves_are_refused(where, old, new, field):
    text = Path(TWO).read_text().replace(old, new, 1)
    with pytest.raises(SpecError, match="runs clockwise") as exc:
        load_spec_text(text)
    assert exc.value.path == field


def test_open_and_irregular_curves_are_refused():
    with pytest.raises(SpecError, match="not closed"):
        load_spec_text(spec_variant("two_finger_ellipse", {OBJECT: '  shape: {curve: {x: "0.6*cos(u/2)", y: "0.4*sin(u/2)", parameter: u}}'}))
    with pytest.raises(SpecError, match="not regular"):
        load_spec_text(spec_variant("two_finger_ellipse", {OBJECT: '  shape: {curve: {x: "0.6*cos(u)^3", y: "0.4*sin(u)^3", parameter: u}}'}))


# the fingertip (a disk r = 0.8, curvature 1.25) rests in a dent of curvature -1.7: kappa_o + kappa_f < 0
DENT = {OBJECT: '  shape: {curve: {x: "0.6*(1 - 0.3*cos(2*u))*cos(u)", y: "0.6*(1 - 0.3*cos(2*u))*sin(u)", parameter: u}}',
        TIP: "shape: {circle: {r: 0.8}}"}


def _variant(tmp_path, name, replace):
    text = Path(TWO).read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / f"{name}.yaml"
    p.write_text(text)
    return p


def test_a_fingertip_flatter_than_the_concavity_is_refused(tmp_path, capsys):
    spec = _variant(tmp_path, "dent", DENT)
    code, out, err = run(capsys, "simulate", spec, "--out", tmp_path / "o")
    assert code != 0 and "fingers[0] (left): at the initial grasp kappa_o + kappa_f = -0.45" in err
    assert not (tmp_path / "o").exists()


# a dent at u = -0.2 (curvature down to -33) that the right contact rolls into as the object turns;
# the disk fingertips (curvature 3.3) are flatter than it
ROLL_INTO_DENT = {OBJECT: '  shape: {curve: {x: "0.5*(1 - 0.25*exp(40*(cos(u + 0.2) - 1)))*cos(u)", '
                          'y: "0.5*(1 - 0.25*exp(40*(cos(u + 0.2) - 1)))*sin(u)", parameter: u}}',
                  "theta: 0.2*sin(t)": "theta: 1.0*sin(t)", TIP: "shape: {circle: {r: 0.3}}"}


def test_leaving_the_grasp_manifold_stops_the_run(tmp_path, capsys):
    spec = _variant(tmp_path, "roll", ROLL_INTO_DENT)
    code, out, err = run(capsys, "simulate", spec, "--out", tmp_path / "o", "--no-reach-check")
    assert code != 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    stop = s["stop"]
    assert s["status"] != 0 and stop["finger"] == "right" and 0.1 < stop["t"] < 1.0, stop
    assert "FAILED: stopped at t =" in out and "finger 'right'" in out
    # it stopped at the first sample past the limit: the recorded samples before it are within it
    data = np.genfromtxt(tmp_path / "o" / "trajectory.csv", delimiter=",", names=True)
    assert len(data) == stop["step"] + 1
    from rollgen.runtime.simulate import Limits

    h = pipeline.prepare(str(spec))
    traj, summ = pipeline.run_closed_loop(h, h.params, h.x0, stop["t"] - 0.01, 1e-3, Limits(), reach=False)
    assert summ["status"] == 0 and summ["max_constraint_residual"] <= 1e-6 * summ["hand_size_m"]


def test_ten_times_the_motion_is_not_reachable(tmp_path, capsys):
    big = _variant(tmp_path, "big", {"x: 0.1*cos(t)": "x: 0.1 + 1.0*(cos(t) - 1)", "y: 1.2 + 0.1*sin(t)": "y: 1.2 + 1.0*sin(t)"})
    code, out, err = run(capsys, "simulate", big, "--out", tmp_path / "o")
    assert code != 0 and "not reachable: at t =" in err and "finger '" in err
    assert not (tmp_path / "o").exists()
    code, out, err = run(capsys, "simulate", big, "--out", tmp_path / "o", "--no-reach-check")
    assert code != 0 and "FAILED: stopped at t =" in out


def test_limits_are_tunable_and_scale_with_the_hand(tmp_path, capsys):
    code, out, err = run(capsys, "simulate", TWO, "--out", tmp_path / "o", "--max-joint-speed", "0.05")
    assert code != 0
    stop = json.loads((tmp_path / "o" / "summary.json").read_text())["stop"]
    assert stop["limit"] == "joint speed" and abs(stop["value"]) > 0.05 and "joint" in stop
    code, out, err = run(capsys, "simulate", TWO, "--out", tmp_path / "o2", "--max-cond", "2")
    assert code != 0 and "not reachable" in err and "singularity" in err


def _scaled(factor: float) -> str:
    """The memo's two-finger hand with every length times ``factor`` (masses unchanged, inertias
    times factor^2, the grasp force times factor: the same motion in units of the hand)."""
    import re

    text = Path(TWO).read_text()
    f = lambda v: f"{float(v) * factor:.12g}"  # noqa: E731
    text = text.replace("L: 1.0", f"L: {f(1.0)}")
    text = re.sub(r"\{a: ([0-9.]+), b: ([0-9.]+)\}", lambda m: f"{{a: {f(m[1])}, b: {f(m[2])}}}", text)
    text = text.replace("[-1.0, 0.0]", f"[{f(-1.0)}, 0.0]").replace("[1.0, 0.0]", f"[{f(1.0)}, 0.0]")
    text = text.replace("0.1*cos(t)", f"{f(0.1)}*cos(t)").replace("1.2 + 0.1*sin(t)", f"{f(1.2)} + {f(0.1)}*sin(t)")
    text = text.replace("  inertia: 0.1\n", f"  inertia: {0.1 * factor * factor:.12g}\n")  # m L^2 scales with L^2
    text = text.replace("grasp_force: 2.0", f"grasp_force: {f(2.0)}")  # forces m a scale with L
    return text.replace("[0.1, 1.2, 0]", f"[{f(0.1)}, {f(1.2)}, 0]")


@pytest.mark.parametrize("factor", [0.05, 20.0])
def test_a_small_and_a_large_hand_validate_and_run_alike(factor, tmp_path, capsys):
    """The memo hand scaled to 5 cm links and to 20 m links validates and runs like the 1 m one:
    tolerances, limits and random states scale with the hand."""
    p = tmp_path / "scaled.yaml"
    p.write_text(_scaled(factor))
    code, out, err = run(capsys, "validate", p, "--samples", "4", "--no-casadi")
    assert code == 0 and "all checks passed" in out, out + err
    code, out, err = run(capsys, "simulate", p, "--out", tmp_path / "o", "--duration", "2")
    assert code == 0, out + err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["hand_size_m"] == pytest.approx(0.6 * factor, rel=1e-6)
    assert s["max_constraint_residual"] < 1e-10 * max(1.0, 0.6 * factor)
    assert s["max_deviation_from_linear_error_dynamics"] < 1e-9 * max(1.0, factor)


def test_linear_error_prediction_matches_the_matrix_exponential():
    """The closed-form E(t) (critical, under- and overdamped) against scipy's expm of the
    companion matrix."""
    import scipy.linalg

    from rollgen.runtime.simulate import linear_error_prediction

    t = np.linspace(0.0, 5.0, 101)
    E0, Ed0 = np.array([0.3, -0.2, 1.0]), np.array([1.0, 0.5, -2.0])
    for kp, kv in [(25, 10), (25, 3), (25, 20), (4, 4 + 1e-7)]:
        A = np.array([[0.0, 1.0], [-kp, -kv]])
        ref = np.array([scipy.linalg.expm(A * tk)[0, 0] * E0 + scipy.linalg.expm(A * tk)[0, 1] * Ed0 for tk in t])
        np.testing.assert_allclose(linear_error_prediction(E0, Ed0, kp, kv, t), ref, atol=1e-12)


RUNTIME_R = {"  L: 1.0 ": "  L: 1.0 \n  r_obj: 0.3\n  m_obj: 1.0", "mu: 0.5": "mu: 0.5\nruntime: [r_obj, m_obj]",
             "{a: 0.6, b: 0.4}": "{a: 2*r_obj, b: r_obj + 0.1}", "  mass: 1.0": "  mass: m_obj"}


def test_runtime_geometry_parameter_reassembles(tmp_path, capsys):
    spec = _variant(tmp_path, "rt", RUNTIME_R)
    code, out, err = run(capsys, "simulate", spec, "--out", tmp_path / "o", "--param", "r_obj=0.32", "--duration", "1")
    assert code == 0, out + err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["params"]["r_obj"] == 0.32 and s["max_constraint_residual"] <= 1e-10
    code, out, err = run(capsys, "simulate", spec, "--out", tmp_path / "o", "--param", "m_obj=-1")
    assert code != 0 and "--param m_obj=-1" in err and "object.mass: must be > 0" in err


# -- errors instead of tracebacks -----------------------------------------------------------

@pytest.mark.parametrize("replace,message", [
    ({"x: 0.1*cos(t)": "x: 0.05*abs(sin(t))"}, "trajectory.x: not differentiable enough"),
    ({"x: 0.1*cos(t)": "x: 0.1*sqrt(t)"}, "trajectory.x: the desired velocity (first derivative) is not"),
    ({"x: 0.1*cos(t)": "x: 0.01*tan(t)"}, "trajectory.x: the desired value is not continuous at t = 1.571 s"),
    ({"x: 0.1*cos(t)": "x: 0.01/(t - 3)"}, "trajectory.x: the desired value is not continuous at t = 3 s"),
    ({"  L: 1.0 ": "  NAN: 2\n  L: 1.0 "}, "parameters.NAN: 'NAN' is reserved"),
    ({"  L: 1.0 ": "  INFINITY: 2\n  L: 1.0 "}, "parameters.INFINITY: 'INFINITY' is reserved"),
    ({"  L: 1.0 ": "  HUGE_VAL: 2\n  L: 1.0 "}, "parameters.HUGE_VAL: 'HUGE_VAL' is reserved"),
    ({"  L: 1.0 ": "  TWO_FINGER_ELLIPSE_NQ: 2\n  L: 1.0 "}, "parameters.TWO_FINGER_ELLIPSE_NQ: 'TWO_FINGER_ELLIPSE_NQ' is reserved"),
    ({"hold: [xi_o]}": "hold: [xio]}"}, "'xio' is not a variable of the finger: hold names xi_o, xi_f, q1, q2"),
], ids=["abs-kink", "sqrt-at-0", "tan-pole", "pole-at-3", "NAN", "INFINITY", "HUGE_VAL", "NAME_NQ", "hold-xio"])
def test_bad_input_names_the_field_and_reason(replace, message, tmp_path, capsys):
    text = Path(TWO).read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new, 1)
    with pytest.raises(SpecError) as exc:
        load_spec_text(text)
    assert message in str(exc.value)
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    code, out, err = run(capsys, "simulate", p, "--out", tmp_path / "o")
    assert code != 0 and message in err and not (tmp_path / "o").exists()


# -- what a new user found (issue 10 review) -------------------------------------------------

def test_one_command_never_replaces_another_commands_or_edited_output(tmp_path, capsys):
    code, _, err = run(capsys, "generate", TWO, "-o", tmp_path, "--backend", "c")
    assert code == 0, err
    gen = tmp_path / "two_finger_ellipse"
    before = {p.name: p.read_bytes() for p in gen.iterdir()}
    code, _, err = run(capsys, "simulate", TWO, "--out", gen, "--duration", "0.1")
    assert code != 0 and "holds the output of 'rollgen generate'" in err
    (gen / "two_finger_ellipse.c").write_text("/* my edits */\n")
    code, _, err = run(capsys, "generate", TWO, "-o", tmp_path, "--backend", "c")
    assert code != 0 and "have been changed since (two_finger_ellipse.c)" in err
    assert (gen / "two_finger_ellipse.c").read_text() == "/* my edits */\n"
    assert {p.name for p in gen.iterdir()} == set(before)


def test_an_existing_empty_folder_keeps_its_identity(tmp_path, capsys):
    d = tmp_path / "empty"
    d.mkdir(mode=0o750)
    ino = d.stat().st_ino
    code, _, err = run(capsys, "simulate", TWO, "--out", d, "--duration", "0.1")
    assert code == 0, err
    assert d.stat().st_ino == ino and (d.stat().st_mode & 0o777) == 0o750 and (d / "summary.json").exists()


@pytest.mark.parametrize("amp", [0.3, 0.5])
def test_larger_but_feasible_motions_are_not_refused(amp, tmp_path, capsys):
    """The reachability check rolls the contacts along the desired motion (no false alarm)."""
    p = _variant(tmp_path, "amp", {"x: 0.1*cos(t)": f"x: 0.1 + {amp}*(cos(t) - 1)",
                                   "y: 1.2 + 0.1*sin(t)": f"y: 1.2 + {amp}*sin(t)"})
    code, out, err = run(capsys, "simulate", p, "--out", tmp_path / "o", "--allow-slip")  # grasp force 2 slips
    assert code == 0 and "not reachable" not in err, out + err
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["max_constraint_residual"] < 1e-10


def test_leaving_the_friction_cones_fails_unless_allowed(tmp_path, capsys):
    code, out, _ = run(capsys, "simulate", TWO, "--out", tmp_path / "a", "--grasp-force", "0", "--duration", "0.5")
    assert code == 1 and "FAILED: contact '" in out and "--allow-slip" in out
    code, out, _ = run(capsys, "simulate", TWO, "--out", tmp_path / "b", "--grasp-force", "0", "--duration", "0.5",
                       "--allow-slip")
    assert code == 0 and "note: contact '" in out


def test_param_moves_the_initial_pose_too(tmp_path, capsys):
    spec = _variant(tmp_path, "amp", {"  L: 1.0 ": "  L: 1.0 \n  amp: 0.1", "mu: 0.5": "mu: 0.5\nruntime: [amp]",
                                      "x: 0.1*cos(t)": "x: amp*cos(t)", "pose: [0.1, 1.2, 0]": "pose: [amp, 1.2, 0]"})
    code, out, err = run(capsys, "simulate", spec, "--out", tmp_path / "o", "--param", "amp=0.15", "--duration", "1")
    assert code == 0, out + err
    data = np.genfromtxt(tmp_path / "o" / "trajectory.csv", delimiter=",", names=True)
    assert data["x"][0] == pytest.approx(0.15, abs=1e-12)


def test_huge_durations_are_refused_clearly(tmp_path, capsys):
    code, _, err = run(capsys, "simulate", TWO, "--out", tmp_path / "o", "--duration", "1e9")
    assert code != 0 and "at most" in err and not (tmp_path / "o").exists()


def test_casadi_backend_reports_its_stop(tmp_path, capsys):
    big = _variant(tmp_path, "big", {"x: 0.1*cos(t)": "x: 0.1 + 1.0*(cos(t) - 1)", "y: 1.2 + 0.1*sin(t)": "y: 1.2 + 1.0*sin(t)"})
    code, out, err = run(capsys, "simulate", big, "--out", tmp_path / "o", "--backend", "casadi", "--no-reach-check",
                         "--duration", "2")
    assert code != 0 and "FAILED: stopped at t =" in out
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["stop"]["finger"] == "right"


@pytest.mark.parametrize("x,y,turns", [
    ("0.6*cos(2*u)", "0.4*sin(2*u)", 2),  # runs around twice
    ("(0.2 + 0.4*cos(u))*cos(u)", "(0.2 + 0.4*cos(u))*sin(u)", 2),  # a limacon with an inner loop
    ("0.6*sin(u)", "0.4*sin(u)*cos(u)", 0),  # a figure eight
])
def test_curves_that_are_not_simple_boundaries_are_refused(x, y, turns):
    with pytest.raises(SpecError, match=f"tangent turns {turns} times around"):
        load_spec_text(Path(TWO).read_text().replace(OBJECT, f'  shape: {{curve: {{x: "{x}", y: "{y}", parameter: u}}}}'))


def test_yaml_keys_that_are_not_names_and_the_curve_parameter_name():
    with pytest.raises(SpecError, match=r"parameters: key None \(NoneType\) is not a name"):
        load_spec_text(Path(TWO).read_text().replace("  L: 1.0 ", "  null: 2\n  L: 1.0 "))
    with pytest.raises(SpecError, match=r"parameters: key True \(bool\) is not a name"):
        load_spec_text(Path(TWO).read_text().replace("  L: 1.0 ", "  on: 2\n  L: 1.0 "))
    with pytest.raises(SpecError, match="parameters.s: 's' is a reserved name"):
        load_spec_text(Path(TWO).read_text().replace("  L: 1.0 ", "  s: 2\n  L: 1.0 "))


def test_holding_every_variable_is_a_clear_error(capsys, tmp_path):
    spec = _variant(tmp_path, "held", {"hold: [xi_o]}": "hold: [xi_o, xi_f, q1, q2]}"})
    code, out, err = run(capsys, "simulate", spec, "--out", tmp_path / "o")
    assert code != 0 and "cannot assemble the initial grasp" in err


def test_spatial_specs_info_and_analysis_work(capsys, tmp_path):
    code, out, err = run(capsys, "info", ROOT / "specs" / "three_finger_ball.yaml")
    assert code == 0 and "NREF = 19" in out and "three_finger_ball_control" in out
    code, out, err = run(capsys, "analyze", ROOT / "specs" / "three_finger_ball.yaml", "--json", tmp_path / "g.json")
    assert code == 0, err
    assert "rank_G                 6" in out and "force_closure          True" in out
    assert json.loads((tmp_path / "g.json").read_text())["force_closure"] is True


def test_param_of_a_compiled_in_parameter_says_so(tmp_path, capsys):
    code, _, err = run(capsys, "simulate", TWO, "--param", "L=2", "--out", tmp_path / "o")
    assert code != 0 and "'L' is compiled into the generated code" in err and "runtime:" in err


def test_a_runtime_mu_given_by_param_sets_the_cones_of_the_friction_ratios(tmp_path, capsys):
    """mu as a runtime parameter: --param mu0=1.0 doubles mu, the forces are the same (the heuristic
    force does not use mu), so every friction ratio in summary.json halves."""
    spec = _variant(tmp_path, "mu_rt", {"mu: 0.5": "mu: mu0\nruntime: [mu0]", "parameters:\n": "parameters:\n  mu0: 0.5\n"})
    ratios = []
    for k, extra in enumerate(([], ["--param", "mu0=1.0"])):
        code, out, err = run(capsys, "simulate", spec, "--duration", "1", *extra, "--out", tmp_path / f"o{k}")
        assert code == 0, err
        ratios.append(json.loads((tmp_path / f"o{k}" / "summary.json").read_text())["worst_friction_ratio"])
    assert np.allclose(np.array(ratios[1]) * 2, ratios[0], rtol=1e-9)
