"""The MuJoCo plant (issue 13): the MJCF rollgen writes, checked against rollgen's own dynamics, and
the generated controller in closed loop with MuJoCo's contact physics.

* The MJCF's dynamics are the spec's: MuJoCo's joint-space mass matrix and bias forces of every
  finger (qfrc_bias - qfrc_passive: Coriolis, gravity, damping) equal rollgen's M_i and N_i
  (CHS 4.4) to 1e-9 relative at random joint positions and rates, for planar and spatial hands,
  with offset joints, fingertip bodies and an off-centre object mass.
* The heuristic closed loop of both memo hands on MuJoCo stays within 1e-3 hand sizes (position)
  and 1e-3 rad (orientation) of rollgen's ideal trajectory, with every contact held.
* With f_N = 0 a contact separates within milliseconds and the run stops, naming it (the memo's
  claim, on physics rollgen did not derive).
* MuJoCo's contact force is the force the controller commands once the contacts have settled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rollgen import pipeline
from rollgen.cli import main
from rollgen.emit import mjcf
from rollgen.layout import Layout
from rollgen.runtime import mujoco_plant, sampled
from rollgen.spec.load import load_spec, load_spec_text
from rollgen.spec.plant import load_plant_spec
from conftest import ROOT, SPATIAL_SPECS, SPECS

mujoco = pytest.importorskip("mujoco")

EXAMPLES = ROOT / "examples"
MODEL_SPECS = {**SPECS, **SPATIAL_SPECS, "two_finger_offset_joints": EXAMPLES / "two_finger_offset_joints.yaml",
               "egg_grasp": EXAMPLES / "egg_grasp.yaml", "three_finger_egg3d": EXAMPLES / "three_finger_egg3d.yaml"}


def compiled_model(path: Path):
    spec = load_spec(path)
    m = mujoco.MjModel.from_xml_string(mjcf.mjcf_for(spec))
    return spec, m


@pytest.mark.parametrize("name", list(MODEL_SPECS))
def test_mjcf_loads_and_steps_without_warnings(name):
    spec, m = compiled_model(MODEL_SPECS[name])
    d = mujoco.MjData(m)
    for _ in range(50):
        mujoco.mj_step(m, d)
    assert all(d.warning[i].number == 0 for i in range(len(d.warning))), name
    assert m.nu == spec.nq and m.npair == spec.nc
    # only the fingertip-object pairs can collide
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert np.allclose(m.pair_friction[:, 0], [spec.numeric(spec.finger_mu(f)) for f in spec.fingers])


@pytest.mark.parametrize("name", ["two_finger_ellipse", "three_finger_rail", "two_finger_offset_joints",
                                  "three_finger_ball"])
def test_mjcf_dynamics_equal_rollgens_M_and_N(name):
    """M_i(q) and N_i(q, qdot) of every finger: MuJoCo's against rollgen's, 1e-9 relative."""
    model = pipeline.model_for(str(MODEL_SPECS[name]))
    spec = model.spec
    m = mujoco.MjModel.from_xml_string(mjcf.mjcf_for(spec))
    d = mujoco.MjData(m)
    names = [f.name for f in spec.fingers]
    lay = Layout.of(spec.space, [len(f.joints) for f in spec.fingers])
    quantities = pipeline.python_for(model).quantities([f"M_{n}" for n in names] + [f"N_{n}" for n in names])
    params = np.array([p.default for p in spec.params])
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"q_{f.name}_{k + 1}")
           for f in spec.fingers for k in range(len(f.joints))]
    qadr, vadr = m.jnt_qposadr[ids], m.jnt_dofadr[ids]
    rng = np.random.default_rng(5)
    full = np.zeros((m.nv, m.nv))
    for _ in range(20):
        q, qd = rng.uniform(-1.5, 1.5, lay.nq), rng.uniform(-3, 3, lay.nq)
        x = np.zeros(lay.nstate)
        if lay.dim == 3:
            x[lay.state["orientation"]] = [1, 0, 0, 0]
        x[lay.state["q"]], x[lay.state["qdot"]] = q, qd
        d.qpos[:], d.qvel[:] = m.qpos0, 0
        d.qpos[qadr], d.qvel[vadr] = q, qd
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        out = quantities(x, params)
        k0 = 0
        for i, f in enumerate(spec.fingers):
            dof = vadr[k0:k0 + len(f.joints)]
            k0 += len(f.joints)
            M = np.asarray(out[i], float)
            N = np.asarray(out[len(names) + i], float).ravel()
            scale = np.abs(M).max()
            assert np.abs(full[np.ix_(dof, dof)] - M).max() <= 1e-9 * scale, (name, f.name, "M")
            bias = d.qfrc_bias[dof] - d.qfrc_passive[dof]
            n_scale = max(np.abs(N).max(), scale * (1 + np.abs(qd).max() ** 2))
            assert np.abs(bias - N).max() <= 1e-9 * n_scale, (name, f.name, "N")


def test_mjcf_object_and_floors():
    """The object's inertial is the spec's; a zero link inertia (the rail's carriage) is raised to
    the documented floor and said so in the file."""
    spec, m = compiled_model(SPECS["three_finger_rail"])
    obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    assert m.body_mass[obj] == pytest.approx(spec.numeric(spec.object_mass), rel=1e-15)
    assert m.body_inertia[obj][2] == pytest.approx(spec.numeric(spec.object_inertia), rel=1e-15)
    text = mjcf.mjcf_for(spec)
    assert text.startswith(mjcf.MARK)
    assert text.count("inertia 0 raised to") == 3
    assert text == mjcf.mjcf_for(spec), "deterministic"


def test_non_convex_fingertip_is_refused():
    """MuJoCo collides a mesh's convex hull: a concave curve cannot be the plant's fingertip."""
    text = SPECS["two_finger_ellipse"].read_text().replace(
        "tip:\n      shape: {ellipse: {a: 0.2, b: 0.1}}   # centred at the end of link 2, major axis along it",
        "tip:\n      shape: {curve: {x: '0.2*cos(w)', y: '0.1*sin(w)*(0.6 + 0.4*cos(2*w))', parameter: w}}", 1)  # a peanut
    spec = load_spec_text(text, "concave")
    with pytest.raises(mjcf.MjcfError, match="finger left's tip is not convex"):
        mjcf.mjcf_for(spec)


def test_plant_params_change_the_plant_only():
    text = SPECS["two_finger_ellipse"].read_text()
    spec, changed = load_plant_spec(text, "two", ["mu=-20%", "object.mass=+20%", "fingers.left.mu=0.3"])
    m = mujoco.MjModel.from_xml_string(mjcf.mjcf_for(spec))
    assert m.pair_friction[:, 0] == pytest.approx([0.3, 0.4], rel=1e-15)
    assert m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")] == pytest.approx(1.2, rel=1e-15)
    assert set(changed) == {"mu", "object.mass", "fingers.left.mu"}
    from rollgen.errors import SpecError

    for bad, why in (("mu", "NAME=VALUE"), ("fingers.thumb.mu=1", "no finger named"),
                     ("object.mass=-1", "must be > 0"), ("fingers.left.mu=+10%", "does not set it")):
        with pytest.raises(SpecError, match=why):
            load_plant_spec(text, "two", [bad])


# -- the closed loop --------------------------------------------------------------------------
_prepared: dict = {}


def prepared(name: str, mode: str):
    if (name, mode) not in _prepared:
        _prepared[(name, mode)] = pipeline.prepare(str(MODEL_SPECS[name]), internal_force=mode)
    return _prepared[(name, mode)]


@pytest.mark.parametrize("name", ["two_finger_ellipse", "three_finger_rail"])
def test_estimator_recovers_the_contact_coordinates(name):
    """From the pose, the joint angles and a warm start 0.05 rad off, the contact coordinates of
    a consistent state come back to 1e-9 with zero gap."""
    hand = prepared(name, "heuristic")
    lay = Layout.from_manifest(hand.man)
    rng = np.random.default_rng(2)
    for x in pipeline.random_states_for(hand.model, 5, seed=3):
        guess = x.copy()
        guess[lay.state["xi"]] += rng.uniform(-0.05, 0.05, lay.state["xi"].stop - lay.state["xi"].start)
        xi, gap = mujoco_plant.estimate_contacts(hand.c, hand.man, guess, hand.params)
        assert np.abs(xi - x[lay.state["xi"]]).max() < 1e-9
        assert np.abs(gap).max() < 1e-9 * 1.0


@pytest.mark.parametrize("name", ["two_finger_ellipse", "three_finger_rail"])
def test_heuristic_on_mujoco_follows_the_ideal_trajectory(name):
    hand = prepared(name, "heuristic")
    res = pipeline.run_on_mujoco(hand, hand.params, hand.x0, 1.0, sampled.LoopOptions())
    s = res.summary
    assert s["stop"] is None and s["first_slip"] is None
    size = s["hand_size_m"]
    assert s["max_deviation_from_ideal_m"] <= 1e-3 * size
    assert s["max_orientation_deviation_from_ideal_rad"] <= 1e-3
    assert min(s["fraction_in_contact"]) >= 0.99
    assert all(v is None for v in s["first_separation_s"])
    # MuJoCo's contact force is the commanded one once the soft contacts have settled (0.1 s)
    run = res.run
    late = run.t >= 0.1
    err = np.linalg.norm(run.fc[late] - run.fc_cmd[late], axis=1) / np.linalg.norm(run.fc_cmd[late], axis=1)
    assert err.max() < 0.02
    # every contact force pushes (f . n_in > 0) and lies inside MuJoCo's cone
    assert s["min_normal_force"] > 0 and max(s["worst_friction_ratio_mujoco"]) <= 1 + 1e-6


def test_without_internal_force_a_contact_separates_and_the_run_stops():
    hand = prepared("two_finger_ellipse", "none")
    res = pipeline.run_on_mujoco(hand, hand.params, hand.x0, 1.0, sampled.LoopOptions(), compare=False)
    s = res.summary
    assert s["stop"] is not None and s["stop"]["limit"] == "contact lost"
    assert s["stop"]["finger"] in s["contacts"] and s["stop"]["t"] < 0.1
    sep = [t for t in s["first_separation_s"] if t is not None]
    assert sep and min(sep) < 0.05


def test_cli_mjcf_and_simulate_mujoco(tmp_path, capsys):
    out = tmp_path / "hand.xml"
    assert main(["mjcf", str(SPECS["two_finger_ellipse"]), "-o", str(out)]) == 0
    mujoco.MjModel.from_xml_path(str(out))
    assert main(["mjcf", str(SPECS["two_finger_ellipse"]), "-o", str(out), "--plant-param", "mu=0.3"]) == 0
    user = tmp_path / "mine.xml"
    user.write_text("<mujoco/>")
    assert main(["mjcf", str(SPECS["two_finger_ellipse"]), "-o", str(user)]) != 0
    assert user.read_text() == "<mujoco/>"
    assert main(["simulate", str(SPECS["two_finger_ellipse"]), "--plant", "mujoco", "--backend", "casadi",
                 "--out", str(tmp_path / "no")]) == 2
    assert "runs the compiled C controller" in capsys.readouterr().err and not (tmp_path / "no").exists()
    sim = tmp_path / "run"
    code = main(["simulate", str(SPECS["two_finger_ellipse"]), "--plant", "mujoco", "--internal-force", "none",
                 "--duration", "0.5", "--out", str(sim)])
    text = capsys.readouterr().out
    assert code == 1 and "FAILED" in text and "contact lost" in text
    assert {"summary.json", "trajectory.csv", "plant.xml"} <= {p.name for p in sim.iterdir()}


def test_reproduce_on_mujoco_reports_every_case(tmp_path):
    """The report's runs, tables and finding for one memo hand (short runs: the f_N = 0 grasp fails
    within them, the others hold)."""
    from rollgen.reproduce_mujoco import ROBUSTNESS, reproduce_mujoco

    results = reproduce_mujoco(tmp_path, ROOT / "specs", progress=False, gif=False, duration=0.1,
                               hands=("two_finger_ellipse",), spatial_hands=(), cases=ROBUSTNESS[:1])
    assert len(results) == 3 + 2
    text = (tmp_path / "report.md").read_text()
    assert "two_finger_ellipse, f_N = 0: the grasp failed" in text
    assert "| two_finger_ellipse | heuristic grasp force | held" in text
    assert (tmp_path / "two_finger_ellipse" / "heuristic" / "nominal" / "slip.png").stat().st_size > 10_000
    assert (tmp_path / "two_finger_ellipse" / "optimal" / "mu-20" / "summary.json").exists()
    assert main(["reproduce", "--duration", "1", "--out", str(tmp_path / "r")]) == 2


@pytest.mark.parametrize("name, pose", [("three_finger_rail", None), ("two_finger_ellipse", 0.0)])
def test_closed_loop_on_the_estimated_state_with_14_bit_encoders(name, pose):
    """The controller sees NAME_estimate's state from 14-bit joint readings (two fingers: and the
    object's measured pose, which the joints cannot tell), not MuJoCo's: the object still follows
    the ideal trajectory to 1e-3 hand sizes and 1e-3 rad."""
    hand = prepared(name, "heuristic")
    res = pipeline.run_on_mujoco(hand, hand.params, hand.x0, 1.0,
                                 sampled.LoopOptions(estimate=True, encoder_bits=14, pose_noise=pose))
    s = res.summary
    assert s["stop"] is None and s["first_slip"] is None
    assert s["max_deviation_from_ideal_m"] <= 1e-3 * s["hand_size_m"]
    assert s["max_orientation_deviation_from_ideal_rad"] <= 1e-3
    assert s["estimate"]["max_position_error_m"] <= 1e-3 * s["hand_size_m"]
