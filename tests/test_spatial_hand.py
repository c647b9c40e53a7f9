"""The assembled spatial HandModel (issue 11, step 4: ``model/spatial_hand.py``) of
specs/three_finger_ball.yaml: the functions' sizes (docs/interface.md §7), evaluated with the
Python backend at consistent grasps solved here by least squares on constraint_residual, and
compared with independent NumPy geometry (matrix-exponential finger kinematics, the sphere's
closed form), finite differences, the E8 closed loop, and the generated C."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from rollgen.emit.c import render_c
from rollgen.emit.manifest import manifest
from rollgen.emit.program import build_program
from rollgen.emit.python import PythonModel
from rollgen.errors import SpecError
from rollgen.model.spatial_hand import build_spatial_model
from rollgen.runtime.build import CFunctions, build_shared
from rollgen.spec.load import load_spec

ROOT = Path(__file__).resolve().parents[1]
BALL = ROOT / "specs" / "three_finger_ball.yaml"
NC, NQ = 3, 9
NSTATE = 13 + 2 * NQ + 4 * NC
I_P, I_Q, I_V, I_W = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13)
I_Q9, I_QD, I_XO, I_XF = slice(13, 22), slice(22, 31), slice(31, 37), slice(37, 43)
R_OBJ, R_TIP = 0.035, 0.01


@pytest.fixture(scope="module")
def model():
    return build_spatial_model(load_spec(BALL))


@pytest.fixture(scope="module")
def pm(model):
    return PythonModel(model)


# -- independent NumPy helpers ------------------------------------------------------------------
def hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def rot_of(Q):
    w, x, y, z = Q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def quat_of(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def sphere_point(r, u, v):
    return r * np.array([np.cos(u) * np.cos(v), np.sin(u) * np.cos(v), np.sin(v)])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def tip_frame(i, q):
    """Fingertip frame (R, p) of finger i by matrix exponentials (docs/interface.md §7.4)."""
    a = np.pi / 2 + 2 * np.pi * i / 3
    R = Rz(a + np.pi)
    p = 0.08 * np.array([np.cos(a), np.sin(a), 0.0])
    ez, ey = np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
    R2 = R @ expm(hat(ez) * q[0]) @ expm(hat(ey) * q[1])
    p3 = p + R2 @ np.array([0, 0, 0.06])
    R3 = R2 @ expm(hat(ey) * q[2])
    return R3, p3 + R3 @ np.array([0, 0, 0.05])


def quat_rate(Q, w):
    """Q_dot = (0, omega) * Q / 2."""
    q0, qv = Q[0], Q[1:]
    return 0.5 * np.r_[-w @ qv, q0 * w + np.cross(w, qv)]


def err(a, b, scale=1.0):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.max(np.abs(a - b) / (scale + np.abs(b))))


def assemble(pm, rng, spread=1.0):
    """A consistent state of three_finger_ball: the object near its start, turned a little,
    contacts near the equator; each finger's (q, xi_f) by Levenberg-Marquardt on its six
    constraint_residual entries; random (v, omega) and qdot_i = Jbar_i^-1 U_oi (v, omega)."""
    x = np.zeros(NSTATE)
    x[I_P] = np.array([0, 0, 0.09]) + spread * rng.uniform(-0.003, 0.003, 3)
    x[I_Q] = quat_of(Rotation.from_rotvec(spread * rng.uniform(-0.1, 0.1, 3)).as_matrix())
    for i in range(NC):
        a = np.pi / 2 + 2 * np.pi * i / 3
        x[13 + 3 * i:16 + 3 * i] = (0.0, -0.08, 1.0)
        x[31 + 2 * i:33 + 2 * i] = np.array([a, 0.0]) + spread * rng.uniform(-0.05, 0.05, 2)
        x[37 + 2 * i:39 + 2 * i] = (0.0, 0.92)
    for i in range(NC):
        idx = np.r_[13 + 3 * i:16 + 3 * i, 37 + 2 * i:39 + 2 * i]

        def res(z, idx=idx, i=i):
            y = x.copy()
            y[idx] = z
            return pm.constraint_residual(y, pm.params)[6 * i:6 * i + 6]

        x[idx] = least_squares(res, x[idx], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    assert np.max(np.abs(pm.constraint_residual(x, pm.params))) <= 1e-13
    X = np.r_[rng.uniform(-0.02, 0.02, 3), rng.uniform(-2, 2, 3)]
    x[7:13] = X
    G = pm.grasp_map(x, pm.params).reshape(6, 3 * NC)
    Jbar = pm.hand_jacobian(x, pm.params).reshape(3 * NC, NQ)
    x[I_QD] = np.linalg.solve(Jbar, G.T @ X)
    return x


@pytest.fixture(scope="module")
def states(pm):
    rng = np.random.default_rng(11)
    return [assemble(pm, rng) for _ in range(3)]


# == sizes ========================================================================================
SIZES = {  # function: ([input sizes], [output shapes]) (docs/interface.md §7)
    "control": ([NSTATE, 19, 5], [(NQ, 1)]),
    "forward_dynamics": ([NSTATE, NQ, 5], [(6 + NQ, 1), (3 * NC, 1)]),
    "contact_rates": ([NSTATE, 5], [(4 * NC, 1)]),
    "grasp_map": ([NSTATE, 5], [(6, 3 * NC)]),
    "hand_jacobian": ([NSTATE, 5], [(3 * NC, NQ)]),
    "reference": ([1, 5], [(19, 1)]),
    "internal_force": ([NSTATE, 19, 5], [(3 * NC, 1)]),
    "contact_frames": ([NSTATE, 5], [(6 * NC, 1)]),
    "constraint_residual": ([NSTATE, 5], [(6 * NC, 1)]),
    "grasp_quality": ([NSTATE, 5], [(3, 1)]),
}


def test_functions_and_sizes(model):
    assert set(model.functions) == set(SIZES)
    for name, (ins, outs) in SIZES.items():
        fn = model.functions[name]
        assert [len(s) if isinstance(s, list) else 1 for _, s, _ in fn.inputs] == ins, name
        assert [m.shape for _, m, _ in fn.outputs] == outs, name
    names = [s.name for s in model.state]
    assert names[:13] == ["x", "y", "z", "qw", "qx", "qy", "qz", "xdot", "ydot", "zdot", "wx", "wy", "wz"]
    assert names[13] == "q_f0_1" and names[22] == "qdot_f0_1"
    assert names[31:33] == ["u_o_f0", "v_o_f0"] and names[37:39] == ["u_f_f0", "v_f_f0"]
    assert len(model.ref) == 19 and len(set(names)) == NSTATE
    # no staged intermediate took an input's name
    inputs = {s.name for s in [*model.state, *model.ref, *model.params, *model.tau]}
    assert not inputs & {s.name for s in model.graph.defs}


def test_unknown_internal_force_is_refused_and_none_is_zero():
    spec = load_spec(BALL)
    with pytest.raises(SpecError, match="unknown mode 'optimum'"):
        build_spatial_model(spec, internal_force="optimum")
    m = build_spatial_model(spec, internal_force="none")
    assert m.internal_force == "none" and all(e == 0 for e in m.functions["internal_force"].outputs[0][1])


# == geometry ======================================================================================
def test_grasp_map_and_hand_jacobian_match_independent_numpy(pm, states):
    h = 1e-6
    for x in states:
        G = pm.grasp_map(x, pm.params).reshape(6, 3 * NC)
        Jbar = pm.hand_jacobian(x, pm.params).reshape(3 * NC, NQ)
        R = rot_of(x[I_Q])
        Gref = np.zeros((6, 3 * NC))
        Jref = np.zeros((3 * NC, NQ))
        for i in range(NC):
            r = R @ sphere_point(R_OBJ, *x[31 + 2 * i:33 + 2 * i])
            Gref[:3, 3 * i:3 * i + 3] = np.eye(3)
            Gref[3:, 3 * i:3 * i + 3] = hat(r)
            q, cf = x[13 + 3 * i:16 + 3 * i], sphere_point(R_TIP, *x[37 + 2 * i:39 + 2 * i])
            for k in range(3):  # velocity of the fingertip's material point at the contact
                dq = np.zeros(3)
                dq[k] = h
                Rp, pp = tip_frame(i, q + dq)
                Rm, pm_ = tip_frame(i, q - dq)
                Jref[3 * i:3 * i + 3, 3 * i + k] = ((pp + Rp @ cf) - (pm_ + Rm @ cf)) / (2 * h)
        assert err(G, Gref) <= 1e-14
        assert err(Jbar, Jref) <= 1e-8
        # contact frames: the contact point and the inward normal of the sphere
        fr = pm.contact_frames(x, pm.params).reshape(NC, 6)
        for i in range(NC):
            c = R @ sphere_point(R_OBJ, *x[31 + 2 * i:33 + 2 * i])
            assert err(fr[i, :3], x[I_P] + c) <= 1e-14 and err(fr[i, 3:], -c / R_OBJ) <= 1e-14


def test_contact_rates_keep_the_residual_second_order(pm, states):
    """One explicit Euler step of every position (p, Q, q, xi) with the contact_rates: the
    contact residual grows like h^2 (slope 2 in log-log); wrong rates give slope 1."""
    for x in states:
        xi_dot = pm.contact_rates(x, pm.params)
        d = np.zeros(NSTATE)
        d[I_P], d[I_Q], d[I_Q9] = x[I_V], quat_rate(x[I_Q], x[I_W]), x[I_QD]
        d[31:43] = xi_dot
        hs = np.array([4e-3, 2e-3, 1e-3, 5e-4])
        rs = []
        for h in hs:
            y = x + h * d
            y[I_Q] /= np.linalg.norm(y[I_Q])
            rs.append(np.max(np.abs(pm.constraint_residual(y, pm.params))))
        slope = np.polyfit(np.log(hs), np.log(rs), 1)[0]
        assert 1.8 < slope < 2.2, (slope, rs)
        assert rs[-1] > 1e-13  # above round-off: the slope is measured, not noise


# == control and plant =============================================================================
def test_control_then_forward_dynamics_gives_the_commanded_acceleration(pm, states):
    kp, kv = pm.params[0], pm.params[1]
    assert [p.name for p in pm.model.spec.params][:3] == ["kp", "kv", "grasp_force"]
    for k, x in enumerate(states):
        ref = pm.reference(0.7 + k, pm.params)
        tau = pm.control(x, ref, pm.params)
        acc, fc = pm.forward_dynamics(x, tau, pm.params)
        R, Rd = rot_of(x[I_Q]), rot_of(ref[3:7])
        e_R = vee(Rd @ R.T - R @ Rd.T) / 2
        a = ref[13:16] + kv * (ref[7:10] - x[I_V]) + kp * (ref[0:3] - x[I_P])
        alpha = ref[16:19] + kv * (ref[10:13] - x[I_W]) + kp * e_R
        assert err(acc[:6], np.r_[a, alpha]) <= 1e-9
        fN = pm.internal_force(x, ref, pm.params)
        G = pm.grasp_map(x, pm.params).reshape(6, 3 * NC)
        assert np.max(np.abs(G @ fN)) <= 1e-12 and np.linalg.norm(fN) > 1.0
        # the plant's contact forces produce the object's motion (Newton-Euler)
        m, I_w = 0.1, 0.4 * 0.1 * R_OBJ**2 * np.eye(3)
        w = x[I_W]
        W = np.r_[m * a - m * np.array([0, 0, -9.81]), I_w @ alpha + np.cross(w, I_w @ w)]
        assert err(G @ fc, W) <= 1e-9
        # Q and -Q describe the same state
        y = x.copy()
        y[I_Q] *= -1
        assert err(pm.control(y, ref, pm.params), tau) <= 1e-12


def test_reference_is_consistent(pm):
    spec = pm.model.spec
    h = 1e-5
    for t in (0.3, 1.7, 4.0):
        r, rp, rm = (pm.reference(s, pm.params) for s in (t, t + h, t - h))
        roll, pitch, yaw = 0.1 * np.sin(2 * t), 0.15 * np.sin(t), 0.25 * np.sin(t)
        assert err(r[0:3], [0.01 * np.sin(t), 0.01 * (1 - np.cos(t)), 0.09 + 0.005 * np.sin(2 * t)]) <= 1e-15
        Rd = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()  # extrinsic: Rz Ry Rx
        assert err(rot_of(r[3:7]), Rd) <= 1e-14 and abs(np.linalg.norm(r[3:7]) - 1) <= 1e-15
        assert err(r[7:10], (rp[0:3] - rm[0:3]) / (2 * h)) <= 1e-9
        Rdot = (rot_of(rp[3:7]) - rot_of(rm[3:7])) / (2 * h)
        assert err(r[10:13], vee(Rdot @ Rd.T)) <= 1e-9
        assert err(r[13:16], (rp[7:10] - rm[7:10]) / (2 * h)) <= 1e-9
        assert err(r[16:19], (rp[10:13] - rm[10:13]) / (2 * h)) <= 1e-9
    assert spec.duration == pytest.approx(2 * np.pi)


# == the generated C ===============================================================================
def test_c_and_casadi_agree_with_python(model, pm, states):
    """The C compiles with -std=c99 -Wall -Wextra -Wpedantic -Werror (build_shared's flags) and
    every function, in C and in CasADi, agrees with the Python backend to 1e-10."""
    from rollgen.emit.casadi import casadi_functions_of

    programs = {n: build_program(model, f) for n, f in model.functions.items()}
    sources = render_c(model, programs)
    path = build_shared(sources)
    man = manifest(model, programs)
    assert man["space"] == 3 and man["nref"] == 19 and man["nstate"] == NSTATE
    c = CFunctions(path, man)
    cas = casadi_functions_of(model, programs)
    assert set(cas) == set(model.functions)
    for k, x in enumerate(states):
        ref = pm.reference(0.5 + k, pm.params)
        tau = pm.control(x, ref, pm.params)
        calls = {
            "control": (x, ref, pm.params), "forward_dynamics": (x, tau, pm.params),
            "contact_rates": (x, pm.params), "grasp_map": (x, pm.params), "hand_jacobian": (x, pm.params),
            "reference": (0.5 + k, pm.params), "internal_force": (x, ref, pm.params),
            "contact_frames": (x, pm.params), "constraint_residual": (x, pm.params),
            "grasp_quality": (x, pm.params),
        }
        assert set(calls) == set(model.functions)
        for name, args in calls.items():
            status, outs = c.call(name, *args)
            assert status == 0, (name, status)
            py = getattr(pm, name)(*args)
            py = py if isinstance(py, list) else [py]
            cs = cas[name](*args)
            cs = [cs] if not isinstance(cs, (list, tuple)) else cs
            for o, p, q in zip(outs, py, cs):
                assert err(o, p) <= 1e-10, name
                assert err(np.asarray(q).ravel(), p) <= 1e-10, name  # CasADi matrices: row-major here
