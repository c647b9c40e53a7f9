"""The public Python API (issue 14): ``import rollgen`` offers load, derive, generate, simulate,
analyze, casadi_functions and RollgenError, and they do what the commands do."""

from __future__ import annotations

import json

import numpy as np
import pytest

import rollgen
from conftest import SPECS


def test_public_api_end_to_end(tmp_path):
    assert set(rollgen.__all__) >= {"load", "derive", "generate", "simulate", "analyze", "casadi_functions",
                                    "RollgenError"}
    spec = rollgen.load(SPECS["two_finger_ellipse"])
    assert rollgen.load(SPECS["two_finger_ellipse"], grasp_force=1.5).params[2].default == 1.5
    hand = rollgen.derive(spec)
    traj, summary = rollgen.simulate(hand, duration=0.5)
    # the closed loop obeys the linear error dynamics (CHS 4.15): the API runs the real thing
    assert summary["status"] == 0 and summary["max_deviation_from_linear_error_dynamics"] < 1e-9
    assert abs(traj.t[-1] - 0.5) < 1e-12
    report = rollgen.analyze(hand).as_dict()
    assert report["rank_G"] == 3 and report["force_closure"]
    folder = rollgen.generate(spec, tmp_path, backends=("c",))
    names = {p.name for p in folder.iterdir()}
    assert {"two_finger_ellipse.c", "two_finger_ellipse.h", "CMakeLists.txt", "model.json"} <= names
    assert json.loads((folder / "model.json").read_text())["name"] == "two_finger_ellipse"
    tau = hand.c.control(hand.x0, hand.c.reference(0.0, hand.params), hand.params)
    assert tau.shape == (4,) and np.all(np.isfinite(tau))


def test_public_api_errors(tmp_path):
    with pytest.raises(rollgen.SpecError):
        rollgen.load(tmp_path / "missing.yaml")
    hand = rollgen.derive(rollgen.load(SPECS["two_finger_ellipse"]))
    with pytest.raises(rollgen.RollgenError, match="plant"):
        rollgen.simulate(hand, duration=0.1, plant="bullet")
    with pytest.raises(rollgen.RollgenError, match="unexpected keyword argument 'rate'"):
        rollgen.simulate(hand, duration=0.1, rate=500.0)


def test_public_api_sampled_loop():
    hand = rollgen.derive(rollgen.load(SPECS["two_finger_ellipse"]))
    traj, summary = rollgen.simulate(hand, duration=0.2, control_rate=500.0)
    # one sample per 2 ms period, torques held: the loop is the sampled one, not the continuous
    assert summary["loop"]["control_rate_hz"] == 500.0 and len(traj.t) == 101
    assert summary["status"] == 0 and summary["max_deviation_from_linear_error_dynamics"] > 1e-7
