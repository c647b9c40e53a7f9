"""The symbolic model against finite differences at 20 random consistent states of each memo
hand (issue 2).  Central differences with h = 1e-6 have error ~h^2 ~ 1e-12 times the third
derivative; tolerances are 1e-7 absolute-plus-relative."""

import numpy as np
import pytest

from test_independent import Rail, TwoFinger, split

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
    constraints to O(h^2); holding the contact parameters instead breaks them at O(h).

    The order is the log-log slope of the residual over h = 4, 2, 1 ms, measured only where the
    residual is far above round-off (>= 1e-9), so a residual that is merely tiny cannot pass."""
    hs = np.array([4e-3, 2e-3, 1e-3])
    for x in hand.states[:10]:
        v = hand.velocity(x)
        res = lambda y: np.max(np.abs(hand.pm.constraint_residual(y, hand.params)))  # noqa: E731
        r = np.array([res(x + h * v) for h in hs])
        assert r.min() >= 1e-9, r  # a measurable second-order term (the step is straight, the manifold curved)
        slope = np.polyfit(np.log(hs), np.log(r), 1)[0]
        assert 1.9 <= slope <= 2.1, (slope, r)
        held = v.copy()
        held[6 + 2 * hand.nq:] = 0
        assert np.max(np.abs(v[6 + 2 * hand.nq:])) > 1e-2  # the rolling rates matter at these states
        rh = np.array([res(x + h * held) for h in hs])
        slope_held = np.polyfit(np.log(hs), np.log(rh), 1)[0]
        assert 0.9 <= slope_held <= 1.1 and rh[-1] > 10 * r[-1], (slope_held, rh)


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


def test_consistency_mass_matrix_and_N_by_lagrange(hand):
    """Consistency check (the code's own link centres of mass; for three_finger_rail M is
    constant and N = 0, so the Lagrangian part compares 0 with 0 there): M against the
    link-Jacobian sum of the code's ``link_coms``; N against the Euler-Lagrange equations
    N = Mdot qdot - (1/2) d(qdot^T M qdot)/dq of L = qdot^T M qdot / 2, by differences of M.
    The independent references are the closed forms in test_mass_matrix_and_N_closed_forms."""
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
    of the code's link centres of mass: a consistency check), N(q, qdot) - N_no_damping(q, qdot)
    = B qdot, and N against the closed form of test_independent.TwoFinger (1e-12)."""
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
        # and the whole of N against the closed form (Coriolis + gravity torque + damping)
        st = split(TwoFinger, x)
        N_ref = TwoFinger.N(st["q"], st["qdot"], gravity=g, damping=(0.0, 0.05))
        assert np.max(np.abs(evN[1](x, params)[0].ravel() - N_ref)) <= 1e-12


def test_two_link_closed_forms_are_the_lagrangian():
    """The closed forms of test_independent.TwoFinger checked on their own (no rollgen code):
    M against sum m Jv^T Jv + I Jw^T Jw with the analytic link-centre Jacobians, N against the
    Euler-Lagrange terms Mdot qdot - (1/2) d(qdot^T M qdot)/dq (central differences of the
    closed-form M, h = 1e-5) plus dV/dq of V = -sum m g . p_com (differences of the centres);
    1e-8.  The Coriolis and gravity terms are of order 1e-2 and 1, not zero."""
    m, L, lc, I = TwoFinger.m, TwoFinger.L, TwoFinger.lc, TwoFinger.I
    g = np.array([0.3, -9.81])
    rng = np.random.default_rng(0)

    def coms(q):
        q1, q2 = q
        return [lc * np.array([np.cos(q1), np.sin(q1)]),
                L * np.array([np.cos(q1), np.sin(q1)]) + lc * np.array([np.cos(q1 + q2), np.sin(q1 + q2)])]

    for _ in range(10):
        q, qd = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        q1, q2 = q
        s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
        Jv1 = np.array([[-lc * s1, 0], [lc * c1, 0]])
        Jv2 = np.array([[-L * s1 - lc * s12, -lc * s12], [L * c1 + lc * c12, lc * c12]])
        Jw1, Jw2 = np.array([[1.0, 0.0]]), np.array([[1.0, 1.0]])
        M_sum = m * Jv1.T @ Jv1 + I * Jw1.T @ Jw1 + m * Jv2.T @ Jv2 + I * Jw2.T @ Jw2
        qq, qqd = np.r_[q, q], np.r_[qd, qd]
        assert np.max(np.abs(TwoFinger.M(qq)[:2, :2] - M_sum)) <= 1e-12
        h = 1e-5
        dM = [(TwoFinger.M(qq + h * unit(4, k))[:2, :2] - TwoFinger.M(qq - h * unit(4, k))[:2, :2]) / (2 * h)
              for k in range(2)]
        Mdot = dM[0] * qd[0] + dM[1] * qd[1]
        N_el = Mdot @ qd - 0.5 * np.array([qd @ dM[k] @ qd for k in range(2)])
        V = lambda u: -m * g @ (coms(u)[0] + coms(u)[1])  # noqa: E731
        dV = np.array([(V(q + h * unit(2, k)) - V(q - h * unit(2, k))) / (2 * h) for k in range(2)])
        N_closed = TwoFinger.N(qq, qqd, gravity=tuple(g))[:2]
        assert np.max(np.abs(N_closed - N_el - dV)) <= 1e-8
        assert np.max(np.abs(TwoFinger.N(qq, qqd)[:2] - N_el)) <= 1e-8
    assert np.max(np.abs(N_el)) > 1e-3 and np.max(np.abs(dV)) > 0.1


def test_mass_matrix_and_N_closed_forms(hand):
    """M and N of the model against closed forms written from the spec numbers (independent
    reference).  two_finger_ellipse: the two-link arm, L = 1, m = 0.1, lc = 0.5, I = m L^2/12,
    M11 = 2I + m lc^2 + m(L^2 + lc^2 + 2 L lc cos q2), M12 = I + m(lc^2 + L lc cos q2),
    M22 = I + m lc^2, N = [h(2 qd1 qd2 + qd2^2), -h qd1^2] with h = -m L lc sin q2 (no gravity,
    no damping; the sign convention M qdd + N = tau - Jbar^T f_c); tolerance 1e-12 on M and
    1e-9 relative to max |N| (N is nonzero at these states).  three_finger_rail: the closed
    form M = diag(0.25, 5.625e-4) per finger and N = 0, asserted exactly (bitwise)."""
    ev = hand.pm.quantities(["M", "N"])
    H = TwoFinger if hand.name == TwoFinger.name else Rail
    n_max, err_n = 0.0, 0.0
    for x in hand.states:
        M, N = ev(x, hand.params)
        s = split(H, x)
        if H is Rail:
            assert np.array_equal(M, np.diag([0.25, 5.625e-4] * 3)) and np.array_equal(N.ravel(), np.zeros(6))
            continue
        assert np.max(np.abs(M - H.M(s["q"]))) <= 1e-12
        N_ref = H.N(s["q"], s["qdot"])
        n_max = max(n_max, np.max(np.abs(N_ref)))
        err_n = max(err_n, np.max(np.abs(N.ravel() - N_ref)))
    if H is TwoFinger:
        assert n_max > 1e-4, n_max  # the Coriolis terms are not trivially zero here
        assert err_n <= 1e-9 * n_max, (err_n, n_max)


def test_N_with_gravity_against_the_two_link_gravity_torque():
    """Variant of two_finger_ellipse with gravity [0, -9.81]: at rest N is the closed-form
    gravity torque of the two-link arm, g1 = 9.81 ((m lc + m L) cos q1 + m lc cos(q1 + q2)),
    g2 = 9.81 m lc cos(q1 + q2) (m = 0.1, L = 1, lc = 0.5); with the joint rates, gravity plus
    the Coriolis closed form.  Tolerance 1e-12 absolute (N is of order 0.1, asserted > 0.01)."""
    from rollgen import pipeline
    from rollgen.spec.load import load_spec_text
    from conftest import spec_variant

    model = pipeline.model_for(load_spec_text(spec_variant("two_finger_ellipse", {"gravity: [0, 0]": "gravity: [0, -9.81]"})))
    pm = pipeline.python_for(model)
    evN = pm.quantities(["N"])
    for x in pipeline.random_states_for(model, 5, seed=8):
        s = split(TwoFinger, x)
        x0 = x.copy()
        x0[6 + 4:6 + 8] = 0.0
        q = s["q"]
        grav = []
        for i in range(2):
            c1, c12 = np.cos(q[2 * i]), np.cos(q[2 * i] + q[2 * i + 1])
            grav += [9.81 * ((0.1 * 0.5 + 0.1 * 1.0) * c1 + 0.1 * 0.5 * c12), 9.81 * 0.1 * 0.5 * c12]
        N0 = evN(x0, pm.params)[0].ravel()
        assert np.max(np.abs(N0)) > 1e-2
        assert np.max(np.abs(N0 - np.array(grav))) <= 1e-12, (N0, grav)
        N = evN(x, pm.params)[0].ravel()
        assert np.max(np.abs(N - TwoFinger.N(q, s["qdot"], gravity=(0.0, -9.81)))) <= 1e-12
