"""Full closed-loop simulations of both memo hands through the CLI (issue 3): the memo's
Section 5 results, the output files, and clear errors."""

import contextlib
import csv
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from rollgen import cli
from conftest import ROOT, SPECS


def _run(*args, env=None, cwd=None):
    """The CLI in a fresh process (for what needs a fresh environment, e.g. no compiler)."""
    return subprocess.run([sys.executable, "-m", "rollgen", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, cwd=cwd)


def _cli(*args):
    """(exit code, stdout, stderr) of the CLI in this process: the session's derivations are reused."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in args])
    assert "Traceback" not in out.getvalue() + err.getvalue()
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    base = tmp_path_factory.mktemp("sim")
    for name, spec in SPECS.items():
        for label, extra in (("spec", []), ("zero", ["--grasp-force", "0"])):
            d = base / f"{name}-{label}"
            code, stdout, stderr = _cli("simulate", spec, "--out", d, *extra)
            # f_N = 0 needs forces outside the friction cones (memo Figures 5.1, 5.3): not a run a
            # real hand could make, so it exits 1 (--allow-slip accepts it as an idealisation)
            assert code == (1 if label == "zero" else 0), stderr
            out[(name, label)] = (d, json.loads((d / "summary.json").read_text()), stdout)
    return out


@pytest.mark.parametrize("name", list(SPECS))
def test_tracking_follows_linear_error_dynamics(runs, name):
    _, s, _ = runs[(name, "spec")]
    assert s["status"] == 0
    assert s["steps"] == int(round(4 * np.pi / 1e-3))  # the spec's duration at the default 1 ms
    assert s["max_deviation_from_linear_error_dynamics"] <= 1e-6
    assert s["max_tracking_error"] > 1e-3  # the motion is tracked from a real initial error, not trivially
    assert s["max_constraint_residual"] <= 1e-8


@pytest.mark.parametrize("name", list(SPECS))
def test_friction_cones_as_in_the_memo(runs, name):
    _, s0, out0 = runs[(name, "zero")]
    assert s0["fraction_outside_cone"] > 0.5  # Figures 5.1 / 5.3: forces stray outside the cones
    first = s0["first_cone_violation"]
    assert "FAILED: contact '" in out0 and first["t"] < 0.1 and first["contact"] in s0["contacts"]
    _, s, _ = runs[(name, "spec")]
    assert all(r < 1 for r in s["worst_friction_ratio"])  # Figures 5.2 / 5.4: inside
    assert s["fraction_outside_cone"] == 0 and s["min_normal_force"] > 0


@pytest.mark.parametrize("name", list(SPECS))
def test_output_files(runs, name):
    d, s, _ = runs[(name, "spec")]
    for key in ("max_tracking_error", "final_tracking_error", "max_constraint_residual", "worst_friction_ratio",
                "fraction_outside_cone", "min_normal_force", "max_cond_jbar", "max_internal_force", "steps",
                "wall_time_s"):
        assert key in s
    man = json.loads((ROOT / "generated" / name / "model.json").read_text())
    with open(d / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    nq, nc = man["nq"], man["nc"]
    assert header[0] == "t" and header[1:1 + man["nstate"]] == man["state"]
    assert len(header) == 1 + man["nstate"] + nq + 2 * nc + nc
    assert header[-nc:] == [f"friction_ratio_{f['name']}" for f in man["fingers"]]
    assert len(rows) == s["steps"] + 2
    data = np.array(rows[1:], dtype=float)
    assert np.max(data[:, -nc:]) == pytest.approx(max(s["worst_friction_ratio"]), rel=1e-8)
    # the friction ratios, recomputed from the CSV's contact forces and the ellipse's closed-form
    # inward normal -R(theta) (b cos xi, a sin xi) / |.| (docs/interface.md §1.5), mu = 0.5
    a_, b_ = (0.6, 0.4) if name == "two_finger_ellipse" else (0.5, 0.35)
    col = {h: k for k, h in enumerate(header)}
    th = data[:, col["theta"]]
    for f in man["fingers"]:
        xi = data[:, col[f"xi_o_{f['name']}"]]
        nb = np.column_stack([b_ * np.cos(xi), a_ * np.sin(xi)])
        nb /= np.linalg.norm(nb, axis=1, keepdims=True)
        n = -np.column_stack([np.cos(th) * nb[:, 0] - np.sin(th) * nb[:, 1], np.sin(th) * nb[:, 0] + np.cos(th) * nb[:, 1]])
        fc = data[:, [col[f"fc_{f['name']}_x"], col[f"fc_{f['name']}_y"]]]
        fn = np.sum(fc * n, axis=1)
        ft = fc[:, 0] * (-n[:, 1]) + fc[:, 1] * n[:, 0]
        assert np.all(fn > 0)
        np.testing.assert_allclose(data[:, col[f"friction_ratio_{f['name']}"]], np.abs(ft) / (0.5 * fn), rtol=1e-6, atol=1e-8)  # the CSV has 10 digits
    # the tracking error, recomputed from the CSV and the closed-form desired motion
    t = data[:, 0]
    if name == "two_finger_ellipse":
        Xd = np.column_stack([0.1 * np.cos(t), 1.2 + 0.1 * np.sin(t), 0.2 * np.sin(t)])
    else:
        Xd = np.column_stack([0.1 * np.sin(t), 0.05 * np.sin(2 * t), 0.2 * np.sin(t)])
    assert np.max(np.abs(Xd - data[:, 1:4])) == pytest.approx(s["max_tracking_error"], rel=1e-6)


def test_validate_command_passes_and_writes_json(tmp_path):
    for name, spec in SPECS.items():
        js = tmp_path / f"{name}.json"
        code, stdout, stderr = _cli("validate", spec, "--samples", "10", "--json", js)
        assert code == 0, stdout + stderr
        assert "all checks passed" in stdout
        doc = json.loads(js.read_text())
        assert doc["passed"] and doc["samples"] == 10 and len(doc["checks"]) >= 15
        checks = {c["name"]: c for c in doc["checks"]}
        order = checks["contact rates: order of the residual in h (|slope - 2|; O(h^2))"]
        assert order["note"] == "measured at 10 of 10 states" and order["worst"] < 0.05
        for c in doc["checks"]:  # the independent checks are real numbers, not zeros
            if "FD" in c["name"]:
                assert 0 < c["worst"] <= c["tol"], c


def test_missing_compiler_is_a_clear_error(tmp_path):
    r = _run("simulate", str(SPECS["two_finger_ellipse"]), "--out", str(tmp_path / "o"),
             env={"CC": "no-such-cc", "ROLLGEN_CACHE": str(tmp_path / "cache")})
    assert r.returncode != 0
    assert "no C compiler found" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_generate_is_atomic(tmp_path, monkeypatch):
    """An error while writing leaves no partial output folder (and keeps an existing one)."""
    from rollgen.emit import writer

    target = tmp_path / "hand"
    with pytest.raises(TypeError):
        writer.write_folder(target, {"a.h": "ok", "b.c": 3})
    assert not target.exists() and list(tmp_path.iterdir()) == []
    writer.write_folder(target, {"a.h": "old"})
    with pytest.raises(TypeError):
        writer.write_folder(target, {"a.h": "new", "b.c": 3})
    assert (target / "a.h").read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["hand"]


def test_bad_flags_are_clear_errors(tmp_path):
    code, _, err = _cli("simulate", SPECS["two_finger_ellipse"], "--dt", "-1", "--out", tmp_path / "o")
    assert code != 0 and "--dt and --duration must be > 0" in err
    code, _, err = _cli("simulate", SPECS["two_finger_ellipse"], "--grasp-force", "-2", "--out", tmp_path / "o")
    assert code != 0 and "--grasp-force must be >= 0" in err
    code, _, err = _cli("simulate", SPECS["two_finger_ellipse"], "--max-cond", "0", "--out", tmp_path / "o")
    assert code != 0 and "--max-cond must be > 0" in err and not (tmp_path / "o").exists()


def test_general_curve_example_validates_and_tracks(tmp_path):
    """A hand whose object is a general parametric curve (examples/egg_grasp.yaml)."""
    spec = ROOT / "examples" / "egg_grasp.yaml"
    code, out, err = _cli("validate", spec, "--samples", "8")
    assert code == 0 and "all checks passed" in out, out + err
    code, out, err = _cli("simulate", spec, "--out", tmp_path / "egg", "--duration", "3")
    assert code == 0, err
    s = json.loads((tmp_path / "egg" / "summary.json").read_text())
    assert s["max_deviation_from_linear_error_dynamics"] <= 1e-6 and s["max_constraint_residual"] <= 1e-8
