"""The corrected control law (ERRATA E1) driving the plant's forward dynamics, at one point.

_check_point is a consistency check: the control law inverts the same M, N, G the plant uses,
so Xddot = a holds even with a wrong M.  The independent references are in
_check_equations_of_motion: the finger equation M qdd + N = tau - Jbar^T f_c with the closed-form
M, N of test_independent.TwoFinger / Rail, the object equation M_o Xddot = G f_c + F_g and the
rolling constraint at acceleration level with the independent G and J-bar, and the internal
force against the closed form grasp_force (I - G^+ G) n_stack."""

import numpy as np

from rollgen import pipeline
from rollgen.spec.load import load_spec_text
from conftest import spec_variant
from test_independent import HANDS, TwoFinger, contact_rates, grasp_map, hand_jacobian, heuristic_internal_force, split


def _check_point(pm, x, t, params, gravity=(0.0, 0.0), m_o=1.0, j_o=0.1):
    ref = pm.reference(t, params)
    kp, kv = params[0], params[1]
    tau = pm.control(x, ref, params)
    acc, fc = pm.forward_dynamics(x, tau, params)
    a = ref[6:9] + kv * (ref[3:6] - x[3:6]) + kp * (ref[0:3] - x[0:3])
    np.testing.assert_allclose(acc[:3], a, rtol=0, atol=1e-9)  # Eddot + Kv Edot + Kp E = 0
    G = pm.grasp_map(x, params).reshape(3, -1)
    Mo = np.diag([m_o, m_o, j_o])
    Fg = np.array([m_o * gravity[0], m_o * gravity[1], 0.0])
    np.testing.assert_allclose(G @ fc + Fg, Mo @ acc[:3], atol=1e-9)  # CHS 4.1-4.2
    fN = pm.internal_force(x, ref, params)
    np.testing.assert_allclose(G @ fN, 0, atol=1e-12)
    P = np.eye(len(fc)) - np.linalg.pinv(G) @ G  # independent projector onto N(G)
    np.testing.assert_allclose(P @ fc, fN, atol=1e-9)  # the internal force applied is f_N
    return tau


def _check_equations_of_motion(H, fd, x, tau, params, gravity=(0.0, 0.0), damping=(0.0, 0.0)):
    """(qdd, f_c) of the forward dynamics ``fd`` against the independent equations of motion:
    M qdd + N = tau - Jbar^T f_c (closed-form M, N; 1e-9 relative to |tau| + |N|), M_o Xddot =
    G f_c + F_g (M_o = diag(1, 1, 0.1); 1e-9) and d/dt (Jbar qdot - G^T Xdot) = 0, i.e.
    Jbar qdd + Jbardot qdot = G^T Xddot + Gdot^T Xdot, with Jbardot, Gdot central differences
    (h = 1e-5) of the independent G, J-bar along the motion with the independent rolling rates
    (error ~h^2 ~ 1e-10; tolerance 1e-7).  Returns f_c."""
    acc, fc = fd(x, tau, params)
    acc, fc = np.asarray(acc, float), np.asarray(fc, float)
    s = split(H, x)
    q, qd, qdd, Xdd = s["q"], s["qdot"], acc[3:], acc[:3]
    Jb, G = hand_jacobian(H, x), grasp_map(H, x)
    N = H.N(q, qd, gravity, damping)
    finger = H.M(q) @ qdd + N - (tau - Jb.T @ fc)
    assert np.max(np.abs(finger)) <= 1e-9 * (1 + np.max(np.abs(tau)) + np.max(np.abs(N))), finger
    Mo = np.diag([H.m_o, H.m_o, H.j_o])
    Fg = H.m_o * np.array([gravity[0], gravity[1], 0.0])
    assert np.max(np.abs(Mo @ Xdd - G @ fc - Fg)) <= 1e-9 * (1 + np.max(np.abs(fc)))
    v = np.zeros_like(x)
    v[0:3], v[6:6 + H.nq], v[6 + 2 * H.nq:] = s["Xdot"], qd, contact_rates(H, x)
    h = 1e-5
    Jbd = (hand_jacobian(H, x + h * v) - hand_jacobian(H, x - h * v)) / (2 * h)
    Gd = (grasp_map(H, x + h * v) - grasp_map(H, x - h * v)) / (2 * h)
    rolling = Jb @ qdd + Jbd @ qd - G.T @ Xdd - Gd.T @ s["Xdot"]
    assert np.max(np.abs(rolling)) <= 1e-7 * (1 + np.max(np.abs(qdd))), rolling
    return fc


def test_equations_of_motion_against_closed_forms(hand):
    """The plant (Python model and generated C) under the control law's torque and under random
    torques satisfies the independent finger and object equations; the finger dynamics are not
    trivial (f_c and qdd nonzero)."""
    H = HANDS[hand.name]
    _, c, _ = pipeline.compiled(hand.model)
    rng = np.random.default_rng(11)
    for x in hand.states:
        ref = hand.pm.reference(rng.uniform(0, 4 * np.pi), hand.params)
        for tau in (c.control(x, ref, hand.params), rng.uniform(-1, 1, hand.nq)):
            for fd in (hand.pm.forward_dynamics, c.forward_dynamics):
                fc = _check_equations_of_motion(H, fd, x, tau, hand.params)
                assert np.max(np.abs(fc)) > 1e-2


def test_closed_loop_identity_at_random_states(hand):
    """Consistency check of the control law with the plant (Xddot = a, f_N internal), plus the
    commanded internal force against the closed form of test_independent (1e-10, nonzero)."""
    H = HANDS[hand.name]
    rng = np.random.default_rng(3)
    for x in hand.states:
        t = rng.uniform(0, 4 * np.pi)
        _check_point(hand.pm, x, t, hand.params)
        fN = hand.pm.internal_force(x, hand.pm.reference(t, hand.params), hand.params)
        ref_fN = heuristic_internal_force(H, x, hand.params[2])
        assert np.linalg.norm(ref_fN) > 0.5 and np.max(np.abs(fN - ref_fN)) <= 1e-10


def test_closed_loop_identity_with_gravity_and_joint_damping():
    """The consistency check with gravity [0.5, -9.81] and damping 0.05 on each second joint,
    and the equations of motion against the closed forms with the gravity torque and B qdot."""
    text = spec_variant("two_finger_ellipse", {
        "gravity: [0, 0]": "gravity: [0.5, -9.81]",
        "      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip":
        "      - {type: revolute, damping: 0.05, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip"})
    model = pipeline.model_for(load_spec_text(text))
    pm = pipeline.python_for(model)
    for x in pipeline.random_states_for(model, 5, seed=2):
        tau = _check_point(pm, x, 0.7, pm.params, gravity=(0.5, -9.81))
        _check_equations_of_motion(TwoFinger, pm.forward_dynamics, x, tau, pm.params, gravity=(0.5, -9.81),
                                   damping=(0.0, 0.05))


def test_grasp_force_scales_internal_force(hand):
    """f_N at grasp_force 1 and 3 against the closed form grasp_force (I - G^+ G) n_stack of
    test_independent (nonzero: |f_N| > 0.25 per unit grasp force; 1e-10), at 0 exactly 0."""
    H = HANDS[hand.name]
    x = hand.states[0]
    ref = hand.pm.reference(1.0, hand.params)
    for gf in (0.0, 1.0, 3.0):
        p = hand.params.copy()
        p[2] = gf
        expect = heuristic_internal_force(H, x, gf)
        assert gf == 0 or np.linalg.norm(expect) > 0.25 * gf
        assert np.max(np.abs(hand.pm.internal_force(x, ref, p) - expect)) <= 1e-10
