"""The sampled loop on rollgen's own plant (issue 14, ``runtime.sampled``, ``rollgen simulate
--control-rate/--delay/--torque-limit/--plant-param/--estimate``).

* Zero-order hold: the sampled loop converges to the continuous one at first order in the
  period -- its largest pose deviation from the continuous run halves (ratio 1.6 to 2.4) when the
  rate doubles from 250 to 500 Hz, and is below 5e-3 hand sizes at 1 kHz.
* Delay: with ``delay`` 1 the torques applied over period k are the controller's output at the
  sample k - 1 (recomputed here from the recorded state, 1e-12 relative), and at t = 0 the
  first command (the loop held the grasp before the motion started).
* Torque limit: every applied |tau| is within the limit; a limit too small to hold the object
  ends in a cone violation and ``rollgen simulate`` exits 1 naming the contact.
* A plant that differs from the controller (object mass +20 %): the plant's recorded contact
  forces move the object by Newton's law with the plant's mass, m' a = sum f_c (a by central
  differences of the recorded velocities, 1e-3 relative), not with the controller's mass.
* Estimation: from exact encoders the state the controller sees is within 1e-6 of the plant's;
  with 14-bit encoders the loop on the estimated state tracks within 1e-3 after 2 s (the
  issue's goal) for both memo hands.
* Bad combinations are refused by the CLI with a message and exit 2 or 1, never a traceback.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from rollgen import pipeline
from rollgen.layout import Layout
from rollgen.runtime import sampled
from rollgen.runtime.simulate import Limits
from conftest import SPECS

_cache: dict = {}


def prepared(name: str):
    if name not in _cache:
        _cache[name] = pipeline.prepare(str(SPECS[name]), internal_force="heuristic")
    return _cache[name]


def continuous(name: str, duration: float):
    key = ("continuous", name, duration)
    if key not in _cache:
        hand = prepared(name)
        _cache[key] = pipeline.run_closed_loop(hand, hand.params, hand.x0, duration, 1e-4, Limits(), reach=False)[0]
    return _cache[key]


def sampled_run(name: str, duration: float, dt: float = 1e-3, plant=None, **options):
    hand = prepared(name)
    return pipeline.run_sampled(hand, hand.params, hand.x0, duration, dt, sampled.LoopOptions(**options), plant,
                                reach=False)


def pose_deviation(traj, ref_traj, lay):
    """max over the sampled run's times of |pose - pose_continuous| (interpolated)."""
    pose = lay.state["pose"]
    ip = np.column_stack([np.interp(traj.t, ref_traj.t, ref_traj.state[:, j]) for j in range(pose.start, pose.stop)])
    return float(np.max(np.abs(traj.state[:, pose] - ip)))


@pytest.mark.parametrize("name", list(SPECS))
def test_zero_order_hold_converges_at_first_order(name):
    hand = prepared(name)
    lay = Layout.from_manifest(hand.man)
    ref = continuous(name, 1.0)
    devs = {}
    for rate in (250.0, 500.0, 1000.0):
        traj, summary = sampled_run(name, 1.0, dt=1.0 / rate, control_rate=rate)
        assert summary["status"] == 0 and summary["stop"] is None
        assert len(traj.t) == int(rate) + 1
        devs[rate] = pose_deviation(traj, ref, lay)
    size = summary["hand_size_m"]
    ratio = devs[250.0] / devs[500.0]
    assert 1.6 <= ratio <= 2.4, (devs, ratio)
    assert devs[1000.0] <= 5e-3 * size, devs


def test_delay_applies_the_previous_command():
    hand = prepared("two_finger_ellipse")
    traj, summary = sampled_run("two_finger_ellipse", 0.2, control_rate=1000.0, delay=1)
    assert summary["loop"]["delay_periods"] == 1
    p = hand.params
    own = [np.asarray(hand.c.call("control", traj.state[k], traj.ref[k], p)[1][0], float) for k in range(len(traj.t))]
    scale = max(float(np.max(np.abs(own))), 1e-300)
    assert np.max(np.abs(traj.tau[0] - own[0])) <= 1e-12 * scale
    for k in range(1, len(traj.t)):
        assert np.max(np.abs(traj.tau[k] - own[k - 1])) <= 1e-12 * scale, k


def test_torque_limit_is_respected_and_a_small_one_fails_the_run(tmp_path):
    limit = 0.5
    traj, summary = sampled_run("two_finger_ellipse", 1.0, control_rate=1000.0, torque_limit=limit)
    assert np.max(np.abs(traj.tau)) <= limit
    assert np.max(np.abs(traj.tau)) == pytest.approx(limit)  # the limit binds
    assert summary["first_cone_violation"] is not None
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "rollgen", "simulate", str(SPECS["two_finger_ellipse"]), "--duration", "1",
                        "--torque-limit", str(limit), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FAILED: contact 'left'" in r.stdout and "Traceback" not in r.stderr


def test_plant_with_a_heavier_object_obeys_its_own_mass():
    hand = prepared("two_finger_ellipse")
    lay = Layout.from_manifest(hand.man)
    traj, summary = sampled_run("two_finger_ellipse", 0.5, dt=1e-4, plant=["object.mass=+20%"],
                                control_rate=10000.0)
    assert summary["status"] == 0 and summary["loop"]["plant_params"] == {"object.mass": "(1.0)*1.2"}
    m_plant, m_ctrl = 1.2, 1.0  # specs/two_finger_ellipse.yaml: mass 1.0 (no gravity)
    v = traj.state[:, lay.state["twist"]][:, :2]
    h = traj.t[1] - traj.t[0]
    a = (v[2:] - v[:-2]) / (2 * h)  # central differences at samples 1..K-2
    force = traj.fc.reshape(len(traj.t), -1, 2).sum(axis=1)[1:-1]
    scale = float(np.max(np.abs(force)))
    err_plant = float(np.max(np.abs(m_plant * a - force))) / scale
    err_ctrl = float(np.max(np.abs(m_ctrl * a - force))) / scale
    assert err_plant <= 1e-3, err_plant
    assert err_ctrl > 30 * err_plant  # the controller's mass does not explain the motion


@pytest.mark.parametrize("name", list(SPECS))
def test_loop_on_estimated_state(name):
    traj, summary = sampled_run(name, 0.5, control_rate=1000.0, estimate=True)
    e = summary["estimate"]
    assert summary["status"] == 0
    assert max(e["max_position_error_m"], e["max_orientation_error_rad"], e["max_contact_coordinate_error"]) <= 1e-6, e
    traj, summary = sampled_run(name, 3.0, control_rate=1000.0, estimate=True, encoder_bits=14)
    assert summary["status"] == 0 and summary["stop"] is None
    lay = Layout.from_manifest(prepared(name).man)
    late = traj.t >= 2.0
    pose = lay.state["pose"]
    err = np.max(np.abs(traj.ref[late][:, :3] - traj.state[late][:, pose]))
    assert err <= 1e-3, err


@pytest.mark.parametrize("args, message", [
    (["--control-rate", "1000", "--backend", "casadi"], "runs the compiled C controller"),
    (["--encoder-bits", "14"], "--encoder-bits needs --estimate"),
    (["--control-rate", "0"], "--control-rate must be > 0"),
    (["--plant-param", "object.nonsense=3"], "--plant-param"),
])
def test_cli_refuses_bad_sampled_options(tmp_path, args, message):
    r = subprocess.run([sys.executable, "-m", "rollgen", "simulate", str(SPECS["two_finger_ellipse"]), "--duration", "0.1",
                        "--out", str(tmp_path / "o"), *args], capture_output=True, text=True)
    assert r.returncode != 0
    assert message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()
