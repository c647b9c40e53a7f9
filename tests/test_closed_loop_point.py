"""The corrected control law (ERRATA E1) driving the plant's forward dynamics, at one point."""

import numpy as np
import pytest

from rollgen import pipeline
from rollgen.spec.load import load_spec_text
from conftest import spec_variant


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


def test_closed_loop_identity_at_random_states(hand):
    rng = np.random.default_rng(3)
    for x in hand.states:
        _check_point(hand.pm, x, rng.uniform(0, 4 * np.pi), hand.params)


def test_closed_loop_identity_with_gravity_and_joint_damping():
    text = spec_variant("two_finger_ellipse", {
        "gravity: [0, 0]": "gravity: [0.5, -9.81]",
        "      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip":
        "      - {type: revolute, damping: 0.05, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip"})
    model = pipeline.model_for(load_spec_text(text))
    pm = pipeline.python_for(model)
    for x in pipeline.random_states_for(model, 5, seed=2):
        _check_point(pm, x, 0.7, pm.params, gravity=(0.5, -9.81))


def test_grasp_force_scales_internal_force(hand):
    x = hand.states[0]
    ref = hand.pm.reference(1.0, hand.params)
    p0, p1 = hand.params.copy(), hand.params.copy()
    p0[2], p1[2] = 1.0, 3.0
    np.testing.assert_allclose(hand.pm.internal_force(x, ref, p1), 3 * hand.pm.internal_force(x, ref, p0), rtol=1e-12)
