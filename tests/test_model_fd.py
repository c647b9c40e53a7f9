"""The symbolic model against finite differences at 20 random consistent states of each memo
hand (issue 2).  Central differences with h = 1e-6 have error ~h^2 ~ 1e-12 times the third
derivative; tolerances are 1e-7 absolute-plus-relative."""

import numpy as np
import pytest

H = 1e-6
TOL = 1e-7


def close(a, b, tol=TOL):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    err = np.max(np.abs(a - b) / (1 + np.abs(b)))
    assert err <= tol, f"max error {err:.3g} > {tol}"


def central(f, x, v, h=H):
    return (np.asarray(f(x + h * v)) - np.asarray(f(x - h * v))) / (2 * h)


def unit(n, k):
    e = np.zeros(n)
    e[k] = 1.0
    return e


def test_states_are_consistent(hand):
    for x in hand.states:
        assert np.max(np.abs(hand.pm.constraint_residual(x, hand.params))) <= 1e-12
        G = hand.pm.grasp_map(x, hand.params).reshape(3, -1)
        Jb = hand.pm.hand_jacobian(x, hand.params).reshape(2 * hand.nc, hand.nq)
        close(Jb @ hand.split(x)["qdot"], G.T @ x[3:6], 1e-12)  # CHS 4.8


def test_finger_jacobian_vs_forward_kinematics(hand):
    names = [f.name for f in hand.model.spec.fingers]
    ev = hand.pm.quantities([f"J_{n}" for n in names] + [f"p_f_{n}" for n in names])
    k0 = 0
    for x in hand.states:
        vals = ev(x, hand.params)
        k0 = 6
        for i, n in enumerate(names):
            J = vals[i]
            nj = J.shape[1]
            for j in range(nj):
                fd = central(lambda y: ev(y, hand.params)[len(names) + i].ravel(), x, unit(len(x), k0 + j))
                close(J[:, j], fd)
            k0 += nj


def test_U_o_and_Jbar_give_material_point_velocities(hand):
    """U_o Xdot is the velocity of the object's material point at the contact (xi_o held) and
    Jbar_i qdot_i that of the fingertip's (xi_f held) (CHS 2.5, 3.8)."""
    names = [f.name for f in hand.model.spec.fingers]
    nq, nc = hand.nq, hand.nc
    ev = hand.pm.quantities([f"contact_point_o_{n}" for n in names] + [f"contact_point_f_{n}" for n in names]
                            + [f"U_o_{n}" for n in names] + [f"Jbar_{n}" for n in names])
    for x in hand.states:
        vals = ev(x, hand.params)
        # object motion only, contact parameters held: x + h (Xdot, 0, ..)
        vo = np.zeros_like(x)
        vo[0:3] = x[3:6]
        vf = np.zeros_like(x)
        vf[6:6 + nq] = x[6 + nq:6 + 2 * nq]
        k0 = 0
        for i, n in enumerate(names):
            fd_o = central(lambda y: ev(y, hand.params)[i].ravel(), x, vo)
            close(vals[2 * nc + i] @ x[3:6], fd_o)
            fd_f = central(lambda y: ev(y, hand.params)[nc + i].ravel(), x, vf)
            nj = vals[3 * nc + i].shape[1]
            close(vals[3 * nc + i] @ x[6 + nq + k0:6 + nq + k0 + nj], fd_f)
            k0 += nj


def test_contact_residual_is_second_order_with_contact_rates(hand):
    """Stepping the state with Xdot, qdot and the derived contact rates keeps the contact
    constraints to O(h^2); holding the contact parameters instead breaks them at O(h)."""
    for x in hand.states[:10]:
        v = hand.velocity(x)
        res = lambda y: np.max(np.abs(hand.pm.constraint_residual(y, hand.params)))  # noqa: E731
        r1, r2 = res(x + 1e-3 * v), res(x + 5e-4 * v)
        assert r1 <= 1e-5 and r2 <= r1 / 3.0, (r1, r2)  # second order: halving h quarters it
        held = v.copy()
        held[6 + 2 * hand.nq:] = 0
        if np.max(np.abs(v[6 + 2 * hand.nq:])) > 1e-3:
            assert res(x + 1e-3 * held) > 10 * r1  # without the rolling rates: first order


def test_Gdot_and_Jbardot_vs_differences_along_the_motion(hand):
    ev = hand.pm.quantities(["G", "Jbar", "Gdot", "Jbardot"])
    for x in hand.states:
        G, Jb, Gd, Jbd = ev(x, hand.params)
        v = hand.velocity(x)
        close(Gd, central(lambda y: ev(y, hand.params)[0], x, v))
        close(Jbd, central(lambda y: ev(y, hand.params)[1], x, v))


def _mass_matrix_fd(hand, x):
    """Independent M(q) = sum m Jv^T Jv + I Jw^T Jw with the link Jacobians taken by finite
    differences of the link centre-of-mass positions; masses and inertias from the spec."""
    spec = hand.model.spec
    names = [f.name for f in spec.fingers]
    ev = hand.pm.quantities([f"link_coms_{n}" for n in names])
    nq = hand.nq
    M = np.zeros((nq, nq))
    k0 = 0
    for i, f in enumerate(spec.fingers):
        nj = len(f.joints)
        cols = [central(lambda y: ev(y, hand.params)[i], x, unit(len(x), 6 + k0 + j)) for j in range(nj)]
        for k, joint in enumerate(f.joints):
            m, inertia = spec.numeric(joint.link.mass), spec.numeric(joint.link.inertia)
            Jv = np.array([[c[k][0] for c in cols], [c[k][1] for c in cols]])
            Jw = np.array([[c[k][2] for c in cols]])
            M[k0:k0 + nj, k0:k0 + nj] += m * Jv.T @ Jv + inertia * Jw.T @ Jw
        k0 += nj
    return M


def test_mass_matrix_symmetric_positive_definite_and_N_from_lagrangian(hand):
    """M against the independent link-Jacobian sum; N against the Euler-Lagrange equations
    N = Mdot qdot - (1/2) d(qdot^T M qdot)/dq of L = qdot^T M qdot / 2, by differences of M."""
    ev = hand.pm.quantities(["M", "N"])
    nq = hand.nq
    h = 1e-4
    for x in hand.states[:8]:
        M, N = ev(x, hand.params)
        close(M, M.T, 1e-15)
        assert np.min(np.linalg.eigvalsh(M)) > 0
        close(M, _mass_matrix_fd(hand, x), 1e-8)
        qd = x[6 + nq:6 + 2 * nq]
        dM = [(_mass_matrix_fd(hand, x + h * unit(len(x), 6 + k)) - _mass_matrix_fd(hand, x - h * unit(len(x), 6 + k)))
              / (2 * h) for k in range(nq)]
        Mdot = sum(dM[k] * qd[k] for k in range(nq))
        N_fd = Mdot @ qd - 0.5 * np.array([qd @ dM[k] @ qd for k in range(nq)])
        close(N.ravel(), N_fd, 1e-5)
        # energy balance: with tau = f_c = 0 the kinetic energy is conserved
        assert qd @ N.ravel() == pytest.approx(0.5 * qd @ Mdot @ qd, abs=1e-6)


def test_N_gravity_and_damping_terms_independently():
    """With gravity and joint damping, N(q, 0) = dV/dq for V = -sum m g . p_com (by differences
    of the link centres of mass), and N(q, qdot) - N_no_damping(q, qdot) = B qdot."""
    from rollgen import pipeline
    from rollgen.spec.load import load_spec_text
    from conftest import spec_variant

    g = (0.3, -9.81)
    base = spec_variant("two_finger_ellipse", {"gravity: [0, 0]": f"gravity: [{g[0]}, {g[1]}]"})
    damped = base.replace("      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip",
                          "      - {type: revolute, damping: 0.05, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}\n    tip")
    assert damped != base
    models = [pipeline.model_for(load_spec_text(t)) for t in (base, damped)]
    pms = [pipeline.python_for(m) for m in models]
    evN = [pm.quantities(["N"]) for pm in pms]
    names = [f.name for f in models[0].spec.fingers]
    ev_coms = pms[0].quantities([f"link_coms_{n}" for n in names])
    params = pms[0].params
    nq = models[0].nq

    def V(x):
        total = 0.0
        for f, coms in zip(models[0].spec.fingers, ev_coms(x, params)):
            for joint, com in zip(f.joints, coms):
                total -= float(joint.link.mass) * (g[0] * com[0] + g[1] * com[1])
        return total

    for x in pipeline.random_states_for(models[0], 5, seed=8):
        x0 = x.copy()
        x0[6 + nq:6 + 2 * nq] = 0.0  # at rest: N is the gravity torque
        dV = np.array([(V(x0 + 1e-6 * unit(len(x), 6 + k)) - V(x0 - 1e-6 * unit(len(x), 6 + k))) / 2e-6
                       for k in range(nq)])
        close(evN[0](x0, params)[0].ravel(), dV, 1e-7)
        B = np.zeros(nq)
        B[[1, 3]] = 0.05  # the second joint of each finger
        close(evN[1](x, params)[0].ravel() - evN[0](x, params)[0].ravel(), B * x[6 + nq:6 + 2 * nq], 1e-12)
