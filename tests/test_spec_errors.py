"""Bad input gets a clear error naming the field, and the CLI prints no traceback (issue 2)."""

import subprocess
import sys

import pytest

from rollgen.errors import RollgenError, SpecError
from rollgen.spec.expr import parse_expr
from rollgen.spec.load import load_spec_text
from conftest import spec_variant

LEFT_LINK = "      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip:\n      shape: {ellipse: {a: 0.2, b: 0.1}}   #"

CASES = [
    ("missing key", {"  mass: 1.0\n  inertia: 0.1\nfingers": "  inertia: 0.1\nfingers"}, "object: missing key 'mass'"),
    ("unknown key", {"mu: 0.5": "mu: 0.5\nfriction_cone: 3"}, "unknown key 'friction_cone'"),
    ("wrong type", {"  mass: 1.0\n  inertia: 0.1": "  mass: [1.0]\n  inertia: 0.1"},
     "object.mass: expected a number or an expression string, got list"),
    ("negative link mass", {"  - name: right\n    base: {position: [1.0, 0.0], angle: 0}\n    joints:\n      - {type: revolute, link: {length: L, mass: m_link,":
                            "  - name: right\n    base: {position: [1.0, 0.0], angle: 0}\n    joints:\n      - {type: revolute, link: {length: L, mass: -0.1,"},
     "fingers[1].joints[0].link.mass: must be >= 0 (got -0.1)"),
    ("non-finite", {"  inertia: 0.1\nfingers": "  inertia: .inf\nfingers"}, "object.inertia: must be finite"),
    ("zero object mass", {"  mass: 1.0\n  inertia: 0.1": "  mass: 0\n  inertia: 0.1"}, "object.mass: must be > 0"),
    ("unsafe expression", {"  x: 0.1*cos(t)": "  x: __import__('os').system('echo pwned')"},
     "trajectory.x: function '__import__('os').system' is not allowed"),
    ("attribute access", {"  x: 0.1*cos(t)": "  x: t.__class__"}, "trajectory.x: 't.__class__' is not allowed"),
    ("malformed expression", {"  x: 0.1*cos(t)": "  x: 0.1*cos(t"}, "trajectory.x: malformed expression"),
    ("unknown name", {"  x: 0.1*cos(t)": "  x: 0.1*cos(w)"}, "trajectory.x: unknown name 'w'"),
    ("unknown shape", {"  shape: {ellipse: {a: 0.6, b: 0.4}}": "  shape: {square: {a: 0.6}}"},
     "object.shape: unknown key 'square'"),
    ("two shapes", {"  shape: {ellipse: {a: 0.6, b: 0.4}}": "  shape: {ellipse: {a: 0.6, b: 0.4}, circle: {r: 1}}"},
     "object.shape: give exactly one shape"),
    ("three joints", {LEFT_LINK: LEFT_LINK.replace("    tip:", "      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip:")},
     "fingers[0].joints: finger 'left' has 3 joints; a planar finger needs exactly 2"),
    ("version", {"rollgen: 1": "rollgen: 2"}, "rollgen: unsupported spec version 2"),
    ("runtime not a parameter", {"mu: 0.5": "mu: 0.5\nruntime: [stiffness]"}, "runtime[0]: 'stiffness' is not a parameter"),
    ("kp not Hurwitz", {"kp: 25": "kp: -1"}, "control.kp: must be > 0"),
    ("parameter named like a C keyword", {"  L: 1.0 ": "  double: 2\n  L: 1.0 "},
     "parameters.double: 'double' is reserved: the generated code uses that name itself"),
    ("parameter named like a generated local", {"  L: 1.0 ": "  w3: 2\n  L: 1.0 "},
     "parameters.w3: 'w3' is reserved"),
    # the optional planar keys of issue 11 (joint origin, finger mu, fingertip body, object com)
    ("finger mu zero", {"    base: {position: [1.0, 0.0], angle: 0}\n": "    base: {position: [1.0, 0.0], angle: 0}\n    mu: 0\n"},
     "fingers[1].mu: must be > 0 (got 0)"),
    ("mu_margin not below a finger's mu", {"    base: {position: [1.0, 0.0], angle: 0}\n": "    base: {position: [1.0, 0.0], angle: 0}\n    mu: 0.05\n"},
     "control.mu_margin: must be < mu = 0.05 of finger 'right' (fingers[1].mu) (got 0.05)"),
    ("negative fingertip mass", {"      shape: {ellipse: {a: 0.2, b: 0.1}}   #": "      mass: -0.01\n      shape: {ellipse: {a: 0.2, b: 0.1}}   #"},
     "fingers[0].tip.mass: must be >= 0 (got -0.01)"),
    ("negative fingertip inertia", {"      shape: {ellipse: {a: 0.2, b: 0.1}}   #": "      mass: 0.01\n      inertia: -1e-5\n      shape: {ellipse: {a: 0.2, b: 0.1}}   #"},
     "fingers[0].tip.inertia: must be >= 0 (got -1e-05)"),
    ("fingertip com without a mass", {"      shape: {ellipse: {a: 0.2, b: 0.1}}   #": "      com: [0.01, 0]\n      shape: {ellipse: {a: 0.2, b: 0.1}}   #"},
     "fingers[0].tip.com: a fingertip centre of mass needs the fingertip's mass"),
    ("object com outside the object", {"  mass: 1.0\n  inertia: 0.1": "  com: [0.5, 0.35]\n  mass: 1.0\n  inertia: 0.1"},
     "object.com: (0.5, 0.35) lies outside the object"),
    ("joint origin wrong shape", {LEFT_LINK: LEFT_LINK.replace("revolute, link", "revolute, origin: {position: [0.1]}, link")},
     "fingers[0].joints[1].origin.position: needs 2 items, got 1"),
]


@pytest.mark.parametrize("what,replace,message", CASES, ids=[c[0] for c in CASES])
def test_bad_spec_has_clear_error(what, replace, message):
    with pytest.raises(SpecError) as exc:
        load_spec_text(spec_variant("two_finger_ellipse", replace))
    assert message in str(exc.value)


@pytest.mark.parametrize("what,replace,message", CASES, ids=[c[0] for c in CASES])
def test_bad_spec_cli_prints_message_not_traceback(what, replace, message, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(spec_variant("two_finger_ellipse", replace))
    out = tmp_path / "gen"
    r = _cli("generate", str(bad), "-o", str(out))
    assert r.returncode != 0
    assert message in r.stderr and r.stderr.startswith("rollgen: error:")
    assert "Traceback" not in r.stderr + r.stdout
    assert not out.exists()  # never a partial output folder


def test_empty_finger_list():
    text = spec_variant("two_finger_ellipse", {"fingers:\n  - name: left": "fingers: []\nunused:\n  - name: left"})
    text = text[: text.index("unused:")] + text[text.index("trajectory:"):]
    with pytest.raises(SpecError, match=r"fingers: must not be empty"):
        load_spec_text(text)


def test_yaml_aliases_and_huge_files_are_refused():
    bomb = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n" for i in range(9))
    with pytest.raises(SpecError, match="YAML aliases"):
        load_spec_text(bomb)
    with pytest.raises(SpecError, match="larger than"):
        load_spec_text("# " + "x" * (1 << 21))


def test_not_yaml():
    with pytest.raises(SpecError, match="not valid YAML at line"):
        load_spec_text("rollgen: 1\nname: [unclosed\n")


@pytest.mark.parametrize("text", ["__import__('os')", "(lambda: 1)()", "'a'*3", "[1][0]", "x if 1 else 2",
                                  "sin(x, y)", "sin(x=1)", "1/0", "9^9^9^9", "(" * 300 + "1" + ")" * 300,
                                  "x" + "+x" * 3000])
def test_expression_whitelist_rejects(text):
    import sympy
    with pytest.raises(SpecError):
        parse_expr(text, {"x": sympy.Symbol("x"), "y": sympy.Symbol("y")}, "f")


def test_expression_caret_is_power():
    import sympy
    x = sympy.Symbol("x")
    assert parse_expr("x^2 + 2*x**3", {"x": x}) == x**2 + 2 * x**3


def test_grasp_that_cannot_be_assembled_names_the_finger():
    from rollgen import pipeline
    text = spec_variant("two_finger_ellipse", {"start: {xi_o: 0, xi_f: 0.27, q: [0.71, 1.93], hold: [xi_o]}":
                                               "start: {xi_o: 0, xi_f: 0.27, q: [0.71, 1.93], hold: [xi_o, q1, q2]}"})
    model = pipeline.model_for(load_spec_text(text))
    with pytest.raises(RollgenError, match=r"fingers\[1\] \(right\): cannot assemble the initial grasp"):
        pipeline.assembled_state(model)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rollgen", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_reports_errors_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(spec_variant("two_finger_ellipse", {"  x: 0.1*cos(t)": "  x: __import__('os').system('touch pwned')"}))
    r = _cli("info", str(bad), cwd=tmp_path)
    assert r.returncode != 0
    assert "trajectory.x: function '__import__('os').system' is not allowed" in r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert not (tmp_path / "pwned").exists()
    r = _cli("info", str(tmp_path / "missing.yaml"))
    assert r.returncode != 0 and "no such spec file" in r.stderr and "Traceback" not in r.stderr
    unassemblable = tmp_path / "far.yaml"
    unassemblable.write_text(spec_variant("two_finger_ellipse", {"  pose: [0.1, 1.2, 0]": "  pose: [0.1, 5.2, 0]"}))
    r = _cli("info", str(unassemblable))
    assert r.returncode != 0 and "cannot assemble the initial grasp" in r.stderr and "Traceback" not in r.stderr


def test_schema_command_prints_json_schema():
    import json
    r = _cli("schema")
    assert r.returncode == 0
    schema = json.loads(r.stdout)
    assert schema["properties"]["rollgen"]["const"] == 1
