"""Full closed-loop simulations of both memo hands through the CLI (issue 3): the memo's
Section 5 results, the output files, and clear errors."""

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SPECS


def _run(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "rollgen", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, cwd=cwd)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    base = tmp_path_factory.mktemp("sim")
    for name, spec in SPECS.items():
        for label, extra in (("spec", []), ("zero", ["--grasp-force", "0"])):
            d = base / f"{name}-{label}"
            r = _run("simulate", str(spec), "--out", str(d), *extra)
            assert r.returncode == 0, r.stderr
            out[(name, label)] = (d, json.loads((d / "summary.json").read_text()), r.stdout)
    return out


@pytest.mark.parametrize("name", list(SPECS))
def test_tracking_follows_linear_error_dynamics(runs, name):
    _, s, _ = runs[(name, "spec")]
    assert s["status"] == 0
    assert s["steps"] == int(round(4 * np.pi / 1e-3))  # the spec's duration at the default 1 ms
    assert s["max_deviation_from_linear_error_dynamics"] <= 1e-6
    assert s["final_tracking_error"] <= 1e-6
    assert s["max_constraint_residual"] <= 1e-8


@pytest.mark.parametrize("name", list(SPECS))
def test_friction_cones_as_in_the_memo(runs, name):
    _, s0, out0 = runs[(name, "zero")]
    assert s0["fraction_outside_cone"] > 0.5  # Figures 5.1 / 5.3: forces stray outside the cones
    assert "warning: contact would be lost" in out0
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
        r = _run("validate", str(spec), "--samples", "10", "--json", str(js))
        assert r.returncode == 0, r.stdout + r.stderr
        assert "all checks passed" in r.stdout
        doc = json.loads(js.read_text())
        assert doc["passed"] and doc["samples"] == 10 and len(doc["checks"]) >= 15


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
    r = _run("simulate", str(SPECS["two_finger_ellipse"]), "--dt", "-1", "--out", str(tmp_path / "o"))
    assert r.returncode != 0 and "--dt and --duration must be > 0" in r.stderr and "Traceback" not in r.stderr
    r = _run("simulate", str(SPECS["two_finger_ellipse"]), "--grasp-force", "-2", "--out", str(tmp_path / "o"))
    assert r.returncode != 0 and "--grasp-force must be >= 0" in r.stderr


def test_general_curve_example_validates_and_tracks(tmp_path):
    """A hand whose object is a general parametric curve (examples/egg_grasp.yaml)."""
    spec = ROOT / "examples" / "egg_grasp.yaml"
    r = _run("validate", str(spec), "--samples", "8")
    assert r.returncode == 0 and "all checks passed" in r.stdout, r.stdout + r.stderr
    r = _run("simulate", str(spec), "--out", str(tmp_path / "egg"), "--duration", "3")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "egg" / "summary.json").read_text())
    assert s["max_deviation_from_linear_error_dynamics"] <= 1e-6 and s["max_constraint_residual"] <= 1e-8
