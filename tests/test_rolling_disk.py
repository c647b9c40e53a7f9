"""A disk rolling on a fixed disk: theta_o = (1 + r_f / r_o) phi (the coin-rotation result)."""

import numpy as np
import pytest

from rollgen import pipeline
from rollgen.spec.load import load_spec_text

R_O, R_F = 0.3, 0.5

SPEC = f"""
rollgen: 1
name: disk_on_disk
object: {{shape: {{circle: {{r: {R_O}}}}}, mass: 1, inertia: 0.05}}
fingers:
  - name: fixed
    joints:
      - {{type: prismatic, axis: [1, 0], link: {{mass: 1, inertia: 1}}}}
      - {{type: prismatic, axis: [0, 1], link: {{mass: 1, inertia: 1}}}}
    tip: {{shape: {{circle: {{r: {R_F}}}}}}}
    start: {{xi_o: pi, xi_f: 0, q: [0, 0], hold: [q1, q2, xi_f]}}
trajectory: {{x: "0", y: "0", theta: "0", duration: 1}}
initial: {{pose: [{R_O + R_F}, 0, 0]}}
"""


def test_disk_rolling_on_fixed_disk_turns_by_one_plus_ratio():
    model = pipeline.model_for(load_spec_text(SPEC))
    pm = pipeline.python_for(model)
    p = pm.params
    ev = pm.quantities(["U_o_fixed"])
    x = pipeline.assembled_state(model)
    # state: X(3) Xdot(3) q(2) qdot(2) xi_o xi_f ; the finger stays still (qdot = 0)
    phi_dot, phi, dt = 1.0, 0.0, 1e-3
    R = R_O + R_F

    def rates(x, phi):
        v = R * phi_dot * np.array([-np.sin(phi), np.cos(phi)])
        U = ev(x, p)[0]
        # no slip with a fixed finger: U_o [v; omega] = 0 -> omega by least squares
        omega = -np.dot(U[:, 2], U[:, :2] @ v) / np.dot(U[:, 2], U[:, 2])
        xs = x.copy()
        xs[3:6] = [v[0], v[1], omega]
        d = np.zeros_like(x)
        d[0:3] = xs[3:6]
        d[10:12] = pm.contact_rates(xs, p)
        return d

    for _ in range(1000):  # RK4 over phi in [0, 1]
        k1 = rates(x, phi)
        k2 = rates(x + dt / 2 * k1, phi + dt / 2)
        k3 = rates(x + dt / 2 * k2, phi + dt / 2)
        k4 = rates(x + dt * k3, phi + dt)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        phi += dt
    assert x[2] == pytest.approx((1 + R_F / R_O) * phi, rel=1e-10)
    assert np.max(np.abs(pm.constraint_residual(x, p))) < 1e-10
