"""The optional planar features of issue 11 (joint origins off the link axis, a friction
coefficient per finger, fingertip mass and inertia, an object centre of mass off the shape's
centre) on examples/two_finger_offset_joints.yaml, which uses all four under gravity, against
references written here without rollgen code:

- kinematics: the fingertip frame and contact point of a chain with joint origins, written as
  sums of rotated fixed vectors; J-bar against central differences of the fingertip's material
  contact point;
- dynamics: M and N (fingertip body and gravity included) by a planar Newton-Euler inverse
  dynamics with exact accelerations (no differences);
- object centre of mass: the contact points X + R(theta)(c(xi) - com), G's moment rows about the
  centre of mass, and the static balance of the weight (total contact wrench (0, m g, 0) about the
  centre of mass, not about the shape's centre);
- per-finger mu: model.json, the optimal internal force against SciPy's solution of the QP with
  each contact's cone mu_i - mu_margin (the slippery finger binds at its own cone), the grasp
  analysis (prehensility margin min_i mu_i / 2 at the antipodal start).

Plus: a finger's mu as a runtime parameter, `rollgen validate` and a short `rollgen simulate` on
the example, the features at their defaults emit the shipped C byte for byte, and bad values of
the new keys are refused naming the field (here on the example; from the loader and the CLI on the
memo hand in test_spec_errors.py).

Measured (12 seeded states): contact conditions 5e-13, J-bar and J_i against differences 4e-10,
M and N 4e-16, G 2e-16, the static wrench balance 2e-16, the QP 8e-15 against SciPy."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
import yaml
from scipy.optimize import linprog, minimize

from rollgen import cli, pipeline
from rollgen.errors import SpecError
from rollgen.spec.load import load_spec_text
from conftest import ROOT, spec_variant
from test_independent import U, ellipse, rot

EXAMPLE = ROOT / "examples" / "two_finger_offset_joints.yaml"
Jrot = np.array([[0.0, -1.0], [1.0, 0.0]])


class Offset:
    """examples/two_finger_offset_joints.yaml, by hand: 2-link revolute fingers (links L = 1,
    rods of mass 0.1, com L/2, inertia m L^2/12), bases (-1, 0) and (1, 0) at angle 0; joint 2's
    origin at (0, -+0.06) of link 1's end, turned by -+0.15; fingertip ellipse a = 0.2, b = 0.1 at
    link 2's end (no mount) with a body of mass 0.05 at (0.03, +-0.01), inertia 2e-4; object
    ellipse a = 0.6, b = 0.4 with its centre of mass at (0.05, -0.04) of the ellipse's
    coordinates, mass 0.2, inertia 0.03 about it; mu 0.35 (left), 0.8 (right), 0.5 for the hand; gravity (0, -9.81)."""

    nc, nq = 2, 4
    L, m, lc = 1.0, 0.1, 0.5
    I = 0.1 / 12
    bases = (np.array([-1.0, 0.0]), np.array([1.0, 0.0]))
    origins = ((np.array([0.0, -0.06]), -0.15), (np.array([0.0, 0.06]), 0.15))
    tip = (0.2, 0.1)
    m_tip, I_tip = 0.05, 2e-4
    tip_com = (np.array([0.03, 0.01]), np.array([0.03, -0.01]))
    obj = (0.6, 0.4)
    com = np.array([0.05, -0.04])
    m_o = 0.2
    j_o = 0.03
    mu = (0.35, 0.8)
    mu_hand = 0.5
    gravity = np.array([0.0, -9.81])

    @classmethod
    def points(cls, i: int) -> dict:
        """Each point of finger i as base + sum_k R(c_k + q_1 + ... + q_{n_k}) v_k: a list of
        terms (v_k, c_k, n_k).  Link 1 turns by q1; joint 2 sits at p2 in link 1's end frame and
        link 2 is turned by a2 + q2 from link 1."""
        L, lc = cls.L, cls.lc
        p2, a2 = cls.origins[i]
        ex = np.array([1.0, 0.0])
        e1 = [(L * ex, 0.0, 1)]
        o2 = e1 + [(p2, 0.0, 1)]
        e2 = o2 + [(L * ex, a2, 2)]
        return {"o1": [], "com1": [(lc * ex, 0.0, 1)], "o2": o2, "com2": o2 + [(lc * ex, a2, 2)],
                "tip": e2, "tip_com": e2 + [(cls.tip_com[i], a2, 2)]}

    @classmethod
    def tip_angle(cls, i: int, q) -> float:
        return cls.origins[i][1] + q[0] + q[1]

    @classmethod
    def kinematics(cls, i: int, name: str, q, qd=(0.0, 0.0), qdd=(0.0, 0.0)):
        """(position, velocity, acceleration) of a point of finger i, exactly: d/dt R(phi) v =
        phi' J R(phi) v and d2/dt2 = phi'' J R v - phi'^2 R v, with phi' the sum of the joint rates
        up to the point's link."""
        p, v, a = cls.bases[i].copy(), np.zeros(2), np.zeros(2)
        for vec, c, n in cls.points(i)[name]:
            Rv = rot(c + sum(q[:n])) @ vec
            w, al = sum(qd[:n]), sum(qdd[:n])
            p, v, a = p + Rv, v + w * (Jrot @ Rv), a + al * (Jrot @ Rv) - w * w * Rv
        return p, v, a

    @classmethod
    def inverse_dynamics(cls, i: int, q, qd, qdd, gravity) -> np.ndarray:
        """Planar Newton-Euler: the torque at revolute joint j balances the rate of angular
        momentum about the joint of every body beyond it, tau_j = sum_b (p_b - o_j) x m_b (a_b - g)
        + I_b alpha_b (bodies: link 1, link 2, the fingertip rigid on link 2)."""
        bodies = [("com1", 1, cls.m, cls.I), ("com2", 2, cls.m, cls.I), ("tip_com", 2, cls.m_tip, cls.I_tip)]
        tau = np.zeros(2)
        for j, joint in ((0, "o1"), (1, "o2")):
            o = cls.kinematics(i, joint, q)[0]
            for name, level, m, inertia in bodies:
                if level <= j:
                    continue
                p, _, a = cls.kinematics(i, name, q, qd, qdd)
                r, f = p - o, m * (a - gravity)
                tau[j] += r[0] * f[1] - r[1] * f[0] + inertia * sum(qdd[:level])
        return tau

    @classmethod
    def M_N(cls, x):
        """M = blockdiag of the inverse dynamics' qddot columns, N = inverse dynamics at qddot = 0."""
        s = split(x)
        M, N = np.zeros((4, 4)), np.zeros(4)
        for i in range(2):
            q, qd = s["q"][2 * i:2 * i + 2], s["qdot"][2 * i:2 * i + 2]
            for k in range(2):
                M[2 * i:2 * i + 2, 2 * i + k] = cls.inverse_dynamics(i, q, np.zeros(2), np.eye(2)[k], np.zeros(2))
            N[2 * i:2 * i + 2] = cls.inverse_dynamics(i, q, qd, np.zeros(2), cls.gravity)
        return M, N

    @classmethod
    def contact(cls, x, i: int) -> dict:
        """Contact i: the object point X + R(theta)(c_o(xi_o) - com), its inward normal and moment
        arm about the centre of mass; the fingertip's point p_f + R_f c_f(xi_f) and normal."""
        s = split(x)
        Ro = rot(s["X"][2])
        co, _, no, _ = ellipse(*cls.obj, s["xi_o"][i])
        q = s["q"][2 * i:2 * i + 2]
        Rf = rot(cls.tip_angle(i, q))
        cf, _, nf, _ = ellipse(*cls.tip, s["xi_f"][i])
        arm = Ro @ (co - cls.com)
        return dict(arm=arm, p_o=s["X"][:2] + arm, n_in=-Ro @ no,
                    p_f=cls.kinematics(i, "tip", q)[0] + Rf @ cf, n_f=Rf @ nf)


def split(x):
    return dict(X=x[0:3], Xdot=x[3:6], q=x[6:10], qdot=x[10:14], xi_o=x[14:16], xi_f=x[16:18])


def material_tip_point(i: int, q, xi_f: float) -> np.ndarray:
    """The fingertip's material point at parameter xi_f (held fixed) for joint values q."""
    return Offset.kinematics(i, "tip", q)[0] + rot(Offset.tip_angle(i, q)) @ ellipse(*Offset.tip, xi_f)[0]


@pytest.fixture(scope="module")
def ex():
    model = pipeline.model_for(str(EXAMPLE))
    _, c, man = pipeline.compiled(model)
    params = np.array([p["default"] for p in man["params"]])
    states = pipeline.random_states_for(model, 12, seed=3)
    return model, c, man, params, states, pipeline.assembled_state(model)


def test_reference_numbers_are_those_of_the_example():
    doc = yaml.safe_load(EXAMPLE.read_text())
    P = doc["parameters"]
    assert (P["L"], P["m_link"], P["m_tip"], P["I_tip"], P["m_obj"]) == (Offset.L, Offset.m, Offset.m_tip,
                                                                         Offset.I_tip, Offset.m_o)
    assert doc["object"]["com"] == list(Offset.com) and doc["object"]["shape"]["ellipse"] == {"a": 0.6, "b": 0.4}
    assert doc["object"]["inertia"] == Offset.j_o
    assert doc["gravity"] == list(Offset.gravity) and doc["mu"] == Offset.mu_hand
    for i, f in enumerate(doc["fingers"]):
        assert f["base"] == {"position": list(Offset.bases[i]), "angle": 0} and f["mu"] == Offset.mu[i]
        assert "origin" not in f["joints"][0]
        assert f["joints"][1]["origin"] == {"position": list(Offset.origins[i][0]), "angle": Offset.origins[i][1]}
        assert [j["link"]["com"] for j in f["joints"]] == ["L/2"] * 2
        tip = f["tip"]
        assert tip["shape"] == {"ellipse": {"a": 0.2, "b": 0.1}} and "mount" not in tip
        assert (tip["mass"], tip["com"], tip["inertia"]) == ("m_tip", list(Offset.tip_com[i]), "I_tip")


def test_states_lie_on_the_independent_grasp_manifold(ex):
    """rollgen's consistent states satisfy the independent contact conditions: the object point
    X + R(theta)(c_o - com) is the fingertip point of the chain with joint origins, the normals
    are opposite (CHS 2.6, 2.10); and the C's fingertip points (contact point minus residual) are
    the independent ones.  A moved finger is off by far more than the tolerance."""
    model, c, man, params, states, x0 = ex
    worst = 0.0
    for x in states + [x0]:
        fr = c.contact_frames(x, params).reshape(2, 4)
        res = c.constraint_residual(x, params).reshape(2, 4)
        for i in range(2):
            k = Offset.contact(x, i)
            worst = max(worst, np.max(np.abs(k["p_o"] - k["p_f"])), np.max(np.abs(k["n_in"] - k["n_f"])),
                        np.max(np.abs(fr[i, :2] - res[i, :2] - k["p_f"])), np.max(np.abs(fr[i, 2:] - k["n_in"])))
    assert worst <= 1e-10, worst
    y = x0.copy()
    y[7] += 1e-3  # q_left_2
    assert np.max(np.abs(Offset.contact(y, 0)["p_o"] - Offset.contact(y, 0)["p_f"])) > 1e-4


def test_hand_jacobian_against_differences_of_the_fingertip_contact_point(ex):
    """J-bar_i columns = d/dq_k of the fingertip's material point at the contact (xi_f held),
    central differences (h = 1e-6) of the independent kinematics; 1e-8.  The finger Jacobian's
    angle row is 1, 1 (both joints revolute; the origin angle is fixed)."""
    model, c, man, params, states, x0 = ex
    ev = pipeline.python_for(model).quantities(["J_left", "J_right"])
    h, worst = 1e-6, 0.0
    for x in states:
        s = split(x)
        Jb = c.hand_jacobian(x, params).reshape(4, 4)
        for i, Ji in enumerate(ev(x, params)):
            q = s["q"][2 * i:2 * i + 2]
            for k in range(2):
                e = np.eye(2)[k] * h
                fd = (material_tip_point(i, q + e, s["xi_f"][i]) - material_tip_point(i, q - e, s["xi_f"][i])) / (2 * h)
                worst = max(worst, np.max(np.abs(Jb[2 * i:2 * i + 2, 2 * i + k] - fd)))
                fd_f = (Offset.kinematics(i, "tip", q + e)[0] - Offset.kinematics(i, "tip", q - e)[0]) / (2 * h)
                worst = max(worst, np.max(np.abs(Ji[:2, k] - fd_f)))
            assert np.allclose(Ji[2], [1.0, 1.0], rtol=0, atol=1e-15)
        assert np.max(np.abs(Jb[0:2, 2:4])) == 0 and np.max(np.abs(Jb[2:4, 0:2])) == 0
    assert worst <= 1e-8, worst


def test_newton_euler_reference_is_a_lagrangian_system():
    """The Newton-Euler reference on its own (no rollgen code): M symmetric positive definite,
    the energy balance qdot . N(q, qdot) = qdot^T Mdot qdot / 2 without gravity (Mdot by central
    differences along qdot), and N(q, 0) the gradient of the potential V = -sum m g . p_com."""
    rng = np.random.default_rng(2)
    for _ in range(5):
        x = np.zeros(18)
        x[6:10], x[10:14] = rng.uniform(-2, 2, 4), rng.uniform(-1, 1, 4)
        M, _ = Offset.M_N(x)
        assert np.allclose(M, M.T, atol=1e-15) and np.min(np.linalg.eigvalsh(M)) > 0
        for i in range(2):
            q, qd = x[6 + 2 * i:8 + 2 * i], x[10 + 2 * i:12 + 2 * i]
            N0 = Offset.inverse_dynamics(i, q, qd, np.zeros(2), np.zeros(2))
            y = x.copy()
            y[6:10] += 1e-6 * x[10:14]
            z = x.copy()
            z[6:10] -= 1e-6 * x[10:14]
            blk = slice(2 * i, 2 * i + 2)
            Mdot = (Offset.M_N(y)[0] - Offset.M_N(z)[0])[blk, blk] / 2e-6
            assert qd @ N0 == pytest.approx(0.5 * qd @ Mdot @ qd, abs=1e-8)

            def V(qq):
                return -sum(m * Offset.gravity @ Offset.kinematics(i, b, qq)[0]
                            for b, m in (("com1", Offset.m), ("com2", Offset.m), ("tip_com", Offset.m_tip)))
            dV = [(V(q + 1e-6 * e) - V(q - 1e-6 * e)) / 2e-6 for e in np.eye(2)]
            assert np.allclose(Offset.inverse_dynamics(i, q, np.zeros(2), np.zeros(2), Offset.gravity), dV,
                               rtol=0, atol=1e-8)


def test_mass_matrix_and_N_against_newton_euler(ex):
    """M and N of the model (fingertip body, joint origins, gravity) against the independent
    Newton-Euler inverse dynamics; 1e-12.  Without the fingertip body the model's M would be off
    by more than 1e-3 (the check can fail)."""
    model, c, man, params, states, x0 = ex
    ev = pipeline.python_for(model).quantities(["M", "N"])
    worst = 0.0
    for x in states:
        M, N = ev(x, params)
        M_ref, N_ref = Offset.M_N(x)
        worst = max(worst, np.max(np.abs(M - M_ref)), np.max(np.abs(N.ravel() - N_ref)))
    assert worst <= 1e-12, worst
    saved = Offset.m_tip
    try:
        Offset.m_tip = 0.0
        assert np.max(np.abs(ev(states[0], params)[0] - Offset.M_N(states[0])[0])) > 1e-3
    finally:
        Offset.m_tip = saved


def test_grasp_map_moment_rows_are_about_the_centre_of_mass(ex):
    """G = [U_o1^T U_o2^T] with the arms R(theta)(c_o(xi) - com) from the centre of mass; 1e-12."""
    model, c, man, params, states, x0 = ex
    worst = 0.0
    for x in states:
        G = np.hstack([U(Offset.contact(x, i)["arm"]).T for i in range(2)])
        worst = max(worst, np.max(np.abs(c.grasp_map(x, params).reshape(3, 4) - G)))
    assert worst <= 1e-12, worst


def test_holding_the_object_at_rest_balances_its_weight_about_the_centre_of_mass(ex):
    """At the assembled grasp, at rest, with the reference at the current pose: the control law
    and the plant keep everything at rest (Xddot = 0, qddot = 0), and the contact forces carry the
    weight: sum f_i = (0, m g) and sum (p_i - X) x f_i = 0 with X the centre of mass -- about the
    shape's centre X - R com the moment is com_x m g instead (5 % of the weight times a metre)."""
    model, c, man, params, states, x0 = ex
    assert np.all(x0[3:6] == 0) and np.all(x0[10:14] == 0)
    ref = np.r_[x0[0:3], np.zeros(6)]
    tau = c.control(x0, ref, params)
    acc, fc = c.forward_dynamics(x0, tau, params)
    assert np.max(np.abs(acc)) <= 1e-12, acc
    f = fc.reshape(2, 2)
    p = np.array([Offset.contact(x0, i)["p_o"] for i in range(2)])
    weight = -Offset.m_o * Offset.gravity
    assert np.max(np.abs(f.sum(axis=0) - weight)) <= 1e-12
    moment = lambda o: sum((p[i] - o)[0] * f[i, 1] - (p[i] - o)[1] * f[i, 0] for i in range(2))  # noqa: E731
    assert abs(moment(x0[:2])) <= 1e-12
    centre = x0[:2] - rot(x0[2]) @ Offset.com
    assert moment(centre) == pytest.approx(Offset.com[0] * weight[1], rel=1e-10)


def test_each_finger_has_its_mu_in_model_json(ex):
    model, c, man, params, states, x0 = ex
    assert man["mu"] == Offset.mu_hand
    assert [f["mu"] for f in man["fingers"]] == list(Offset.mu)
    shipped = json.loads((ROOT / "generated" / "two_finger_ellipse" / "model.json").read_text())
    assert all("mu" not in f for f in shipped["fingers"])  # a finger without its own mu has the hand's


def _qp(x, ref, params):
    """The optimal internal force's QP written here: f_N of least norm with G f_N = 0 and, at
    each contact, f_n >= f_min and |f_t| <= (mu_i - mu_margin) f_n for f = f_A + f_N, f_A =
    pinv(G) (M_o a - F_g); SLSQP from a HiGHS feasible point."""
    G = np.hstack([U(Offset.contact(x, i)["arm"]).T for i in range(2)])
    kp, kv, margin, f_min = params[0], params[1], params[3], params[4]
    a = ref[6:9] + kv * (ref[3:6] - x[3:6]) + kp * (ref[0:3] - x[0:3])
    F_g = np.r_[Offset.m_o * Offset.gravity, 0.0]
    fA = np.linalg.pinv(G) @ (np.diag([Offset.m_o, Offset.m_o, Offset.j_o]) @ a - F_g)
    A, b = [], []
    for i in range(2):
        n = Offset.contact(x, i)["n_in"]
        t = Jrot @ n
        mu_eff = Offset.mu[i] - margin
        for row, lo in ((n, f_min), (mu_eff * n - t, 0.0), (mu_eff * n + t, 0.0)):
            r = np.zeros(4)
            r[2 * i:2 * i + 2] = row
            A.append(r)
            b.append(lo - row @ fA[2 * i:2 * i + 2])
    A, b = np.array(A), np.array(b)
    lp = linprog(np.zeros(4), A_ub=-A, b_ub=-b, A_eq=G, b_eq=np.zeros(3), bounds=[(None, None)] * 4, method="highs")
    if not lp.success:
        return None, fA
    res = minimize(lambda u: u @ u, lp.x, jac=lambda u: 2 * u, method="SLSQP",
                   constraints=[{"type": "eq", "fun": lambda u: G @ u, "jac": lambda u: G},
                                {"type": "ineq", "fun": lambda u: A @ u - b, "jac": lambda u: A}],
                   options={"ftol": 1e-14, "maxiter": 1000})
    assert res.success, res.message
    return res.x, fA


def _ratios(f, x):
    """|f_t| / f_n per contact (without mu)."""
    out = []
    for i in range(2):
        n = Offset.contact(x, i)["n_in"]
        fi = f[2 * i:2 * i + 2]
        out.append(abs((Jrot @ n) @ fi) / (n @ fi))
    return np.array(out)


def test_optimal_internal_force_uses_each_fingers_cone(ex):
    """The generated optimal f_N against SciPy's solution of the QP with per-contact cones
    (<= 1e-6); every commanded contact force inside its own tightened cone; and the slippery left
    finger binds: at the grasp held at rest its |f_t| / f_n is exactly mu_left - mu_margin = 0.30,
    while the right finger's ratio is beyond that (0.35 > 0.30) and inside its own 0.75: each
    contact is limited by its own cone."""
    model, c, man, params, states, x0 = ex
    rng = np.random.default_rng(7)
    margin, checked = params[3], 0
    for x in states:
        ref = c.reference(rng.uniform(0, 12), params)
        status, (fN,) = c.call("internal_force", x, ref, params)
        ref_fN, fA = _qp(x, ref, params)
        if status != 0:
            continue
        assert ref_fN is not None and np.max(np.abs(fN - ref_fN)) <= 1e-6, (fN, ref_fN)
        assert np.all(_ratios(fA + fN, x) <= np.array(Offset.mu) - margin + 1e-9)
        checked += 1
    assert checked >= 8
    ref = np.r_[x0[0:3], np.zeros(6)]
    fN = c.internal_force(x0, ref, params)
    ref_fN, fA = _qp(x0, ref, params)
    assert np.max(np.abs(fN - ref_fN)) <= 1e-6
    r = _ratios(fA + fN, x0)
    assert r[0] == pytest.approx(Offset.mu[0] - margin, abs=1e-9)
    assert Offset.mu[0] - margin + 0.03 < r[1] < Offset.mu[1] - margin, r  # beyond the left's cone


def test_a_fingers_mu_may_be_a_runtime_parameter(ex):
    """A finger's mu given by a runtime parameter: the generated QP reads it from params (the
    left contact binds at params[mu_left] - mu_margin), and --param values are checked against
    mu_margin like the spec's."""
    model, c, man, params, states, x0 = ex
    text = EXAMPLE.read_text().replace("  m_obj: 0.2\n", "  m_obj: 0.2\n  mu_left: 0.35\nruntime: [mu_left]\n")
    text = text.replace("    mu: 0.35 ", "    mu: mu_left ")
    rt = pipeline.model_for(load_spec_text(text))
    _, crt, mrt = pipeline.compiled(rt)
    assert [p["name"] for p in mrt["params"]][5:] == ["mu_left"] and mrt["fingers"][0]["mu"] == 0.35
    ref = np.r_[x0[0:3], np.zeros(6)]
    for mu_left in (0.35, 0.5):
        p = np.r_[params, mu_left]
        f = crt.forward_dynamics(x0, crt.control(x0, ref, p), p)[1]  # the plant's: f_A + f_N
        assert _ratios(f, x0)[0] == pytest.approx(mu_left - params[3], abs=1e-9)
    with pytest.raises(SpecError, match=r"control.mu_margin: must be < mu = 0.04 of finger 'left'"):
        load_spec_text(text, overrides={"mu_left": 0.04})


def test_analysis_uses_each_contacts_mu(ex):
    """rollgen's grasp analysis at the assembled start (contacts at the ellipse's ends, normals and
    the line between them along x): the only internal force is the squeeze along x, f_n = 1/2 at
    each contact after normalisation, so the prehensility margin is min_i mu_i / 2 = 0.175 (with
    the hand's mu for both it would be 0.25)."""
    from rollgen.runtime.analysis import analyze_state

    model, c, man, params, states, x0 = ex
    for i in range(2):
        assert np.allclose(Offset.contact(x0, i)["n_in"], [1.0 - 2 * i, 0.0], atol=1e-12)
    rep = analyze_state(c, man, x0, params)
    assert rep.force_closure
    assert rep.prehensility_margin == pytest.approx(min(Offset.mu) / 2, abs=1e-9)


def test_simulation_stays_in_each_fingers_cone(tmp_path):
    """A 2 s closed-loop run: every contact inside its own cone, the left finger at its tightened
    cone (friction ratio (0.35 - 0.05) / 0.35 with its own mu, not the hand's)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(["simulate", str(EXAMPLE), "--duration", "2", "--out", str(tmp_path / "run")])
    assert code == 0, err.getvalue()
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["fraction_outside_cone"] == 0 and s["max_constraint_residual"] <= 1e-8
    assert s["worst_friction_ratio"][0] == pytest.approx((0.35 - 0.05) / 0.35, abs=1e-6)
    assert s["worst_friction_ratio"][1] < 1


def test_validate_passes_on_the_example():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "rollgen", "validate", str(EXAMPLE), "--samples", "5"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "all checks passed" in r.stdout


def test_features_at_their_defaults_emit_the_shipped_code():
    """Every new key written out at its default (joint origins at 0, each finger's mu the hand's,
    a massless fingertip, the centre of mass at the shape's centre) gives the shipped C byte for
    byte; only model.json's fingers gain their mu."""
    tip = "      shape: {ellipse: {a: 0.2, b: 0.1}}   # centred at the end of link 2, major axis along it\n"
    link = "      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip:\n"
    text = spec_variant("two_finger_ellipse", {
        "  mass: 1.0\n  inertia: 0.1": "  mass: 1.0\n  inertia: 0.1\n  com: [0, 0]",
        tip: tip + "      mass: 0\n      com: [0, 0]\n      inertia: 0\n",
        "    base: {position: [-1.0, 0.0], angle: 0}\n": "    base: {position: [-1.0, 0.0], angle: 0}\n    mu: 0.5\n",
        link: link.replace("revolute, link", "revolute, origin: {position: [0, 0], angle: 0}, link"),
    })
    spec = load_spec_text(text)
    variant = pipeline.c_files(pipeline.model_for(spec))
    shipped = ROOT / "generated" / "two_finger_ellipse"
    shipped_sha = load_spec_text(spec_variant("two_finger_ellipse", {})).sha256
    from rollgen.emit.c import build_id

    ids = build_id(spec.sha256, "double", "heuristic"), build_id(shipped_sha, "double", "heuristic")
    for name in ("two_finger_ellipse.c", "two_finger_ellipse.h"):
        assert spec.sha256 in variant[name]  # the comment naming the spec's sha256 differs, and the build id
        same = variant[name].replace(spec.sha256, shipped_sha).replace(ids[0], ids[1])
        assert same == (shipped / name).read_text(), name
    man = json.loads(variant["model.json"])
    assert [f.get("mu") for f in man["fingers"]] == [0.5, None]


@pytest.mark.parametrize("replace,message", [
    ({"    mu: 0.35": "    mu: -0.35"}, "fingers[0].mu: must be > 0 (got -0.35)"),
    ({"      mass: m_tip\n      com: [0.03, 0.01]": "      mass: -m_tip\n      com: [0.03, 0.01]"},
     "fingers[0].tip.mass: must be >= 0 (got -0.05)"),
    ({"      com: [0.03, -0.01]\n      inertia: I_tip": "      com: [0.03, -0.01]\n      inertia: -I_tip"},
     "fingers[1].tip.inertia: must be >= 0 (got -0.0002)"),
    ({"mu_margin: 0.05": "mu_margin: 0.4"}, "control.mu_margin: must be < mu = 0.35 of finger 'left' (fingers[0].mu)"),
    ({"com: [0.05, -0.04]": "com: [0.5, 0.3]"}, "object.com: (0.5, 0.3) lies outside the object"),
    ({"origin: {position: [0, 0.06], angle: 0.15}": "origin: {xy: [0, 0.06], angle: 0.15}"},
     "fingers[1].joints[1].origin: unknown key 'xy' (known keys: position, angle)"),
    ({"origin: {position: [0, 0.06], angle: 0.15}": "origin: {position: [0, 0.06], angle: 1/0}"},
     "fingers[1].joints[1].origin.angle"),
])
def test_bad_values_of_the_new_keys_name_the_field(replace, message):
    text = EXAMPLE.read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    with pytest.raises(SpecError) as exc:
        load_spec_text(text)
    assert message in str(exc.value)
