"""The generated C against an independent NumPy model of the two memo hands.

Everything in the reference below is written by hand from the numbers of the shipped specs
(specs/two_finger_ellipse.yaml, specs/three_finger_rail.yaml; docs/interface.md §5) and the
conventions of docs/interface.md §1 -- forward kinematics, the analytic finger Jacobians, the
contact points and normals, U = [I | J R c], G, J-bar, the rolling rates (§1.4), the heuristic
internal force (§1.6) and the closed-form finger dynamics M, N.  It uses no rollgen code; rollgen
only supplies the states (random consistent states, assembled by its own solver) and the
values under test.  The helpers are imported by test_closed_loop_point.py, test_model_fd.py and
test_analysis.py.

Tolerances: the C evaluates the same closed forms in a different order, so agreement is at
round-off; 1e-10 (absolute on quantities of order 1) leaves four orders of margin over the
measured ~1e-15.  The states are assembled to a residual of ~1e-12 by rollgen's solver, so the
independent contact conditions are checked to 1e-10 too."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.optimize import brentq, fsolve

from rollgen import pipeline
from conftest import SPECS

TOL = 1e-10
Jrot = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +90 degrees (docs/interface.md §1.1)


def rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def ellipse(a: float, b: float, xi: float):
    """(c, c', outward unit normal, curvature) of c(xi) = (a cos xi, b sin xi) (§1.2)."""
    c = np.array([a * np.cos(xi), b * np.sin(xi)])
    dc = np.array([-a * np.sin(xi), b * np.cos(xi)])
    speed = np.hypot(*dc)
    n = np.array([dc[1], -dc[0]]) / speed
    kappa = a * b / speed ** 3
    return c, dc, n, kappa


# -- the two hands, from the spec numbers ------------------------------------------------------

class TwoFinger:
    """specs/two_finger_ellipse.yaml: 2-link revolute fingers, links L = 1, uniform rods of mass
    0.1 (com L/2, inertia m L^2/12), bases (-1, 0) and (1, 0) at angle 0, fingertip ellipse
    a = 0.2, b = 0.1 at the end of link 2 (no mount), object ellipse a = 0.6, b = 0.4, m_o = 1,
    j_o = 0.1."""

    name = "two_finger_ellipse"
    nc, nq = 2, 4
    obj = (0.6, 0.4)
    tip = (0.2, 0.1)
    L, m, lc = 1.0, 0.1, 0.5
    I = 0.1 * 1.0 ** 2 / 12
    bases = (np.array([-1.0, 0.0]), np.array([1.0, 0.0]))
    m_o, j_o = 1.0, 0.1

    @classmethod
    def finger(cls, i: int, q: np.ndarray):
        """(fingertip frame origin p_f, its angle, J_i 3x2 analytic) of finger i."""
        L = cls.L
        q1, q2 = q
        s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
        p = cls.bases[i] + L * np.array([c1 + c12, s1 + s12])
        J = np.array([[-L * (s1 + s12), -L * s12], [L * (c1 + c12), L * c12], [1.0, 1.0]])
        return p, q1 + q2, J

    @classmethod
    def M(cls, q: np.ndarray) -> np.ndarray:
        """Closed-form mass matrix of the standard two-link arm, finger by finger."""
        m, L, lc, I = cls.m, cls.L, cls.lc, cls.I
        out = np.zeros((4, 4))
        for i in range(2):
            c2 = np.cos(q[2 * i + 1])
            M11 = 2 * I + m * lc ** 2 + m * (L ** 2 + lc ** 2 + 2 * L * lc * c2)
            M12 = I + m * (lc ** 2 + L * lc * c2)
            M22 = I + m * lc ** 2
            out[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[M11, M12], [M12, M22]]
        return out

    @classmethod
    def N(cls, q: np.ndarray, qd: np.ndarray, gravity=(0.0, 0.0), damping=(0.0, 0.0)) -> np.ndarray:
        """Coriolis/centrifugal terms (h = -m L lc sin q2), the gravity torque dV/dq of
        V = -sum m g . p_com, and viscous joint damping, finger by finger."""
        m, L, lc = cls.m, cls.L, cls.lc
        gx, gy = gravity
        out = np.zeros(4)
        for i in range(2):
            q1, q2 = q[2 * i:2 * i + 2]
            d1, d2 = qd[2 * i:2 * i + 2]
            h = -m * L * lc * np.sin(q2)
            cor = np.array([h * (2 * d1 * d2 + d2 ** 2), -h * d1 ** 2])
            # d p_com/dq: link 1 com lc (c1, s1); link 2 com L (c1, s1) + lc (c12, s12)
            s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
            dp1 = np.array([[-lc * s1, 0.0], [lc * c1, 0.0]])
            dp2 = np.array([[-L * s1 - lc * s12, -lc * s12], [L * c1 + lc * c12, lc * c12]])
            grav = -m * (np.array([gx, gy]) @ dp1) - m * (np.array([gx, gy]) @ dp2)
            out[2 * i:2 * i + 2] = cor + grav + np.asarray(damping) * np.array([d1, d2])
        return out


class Rail:
    """specs/three_finger_rail.yaml: finger i on a rail from the origin at alpha_i = pi/2 +
    2 pi i / 3; q_i1 = distance of the fingertip centre from the origin, q_i2 = the fingertip's
    absolute angle; fingertip circle r = 0.15; carriage 0.2 + tip 0.05 kg, tip inertia
    0.05 r^2 / 2; object ellipse a = 0.5, b = 0.35, m_o = 1, j_o = 0.1."""

    name = "three_finger_rail"
    nc, nq = 3, 6
    obj = (0.5, 0.35)
    r = 0.15
    tip = (0.15, 0.15)
    alphas = tuple(np.pi / 2 + 2 * np.pi * i / 3 for i in range(3))
    m_o, j_o = 1.0, 0.1

    @classmethod
    def finger(cls, i: int, q: np.ndarray):
        e = np.array([np.cos(cls.alphas[i]), np.sin(cls.alphas[i])])
        J = np.array([[e[0], 0.0], [e[1], 0.0], [0.0, 1.0]])
        return q[0] * e, q[1], J

    @classmethod
    def M(cls, q) -> np.ndarray:
        return np.diag([0.25, 5.625e-4] * 3)  # (0.2 + 0.05, 0.5 * 0.05 * 0.15^2) per finger

    @classmethod
    def N(cls, q, qd, gravity=(0.0, 0.0), damping=(0.0, 0.0)) -> np.ndarray:
        assert gravity == (0.0, 0.0) and damping == (0.0, 0.0)
        return np.zeros(6)  # M is constant: no Coriolis terms


HANDS = {TwoFinger.name: TwoFinger, Rail.name: Rail}


def split(H, x):
    nq, nc = H.nq, H.nc
    return dict(X=x[0:3], Xdot=x[3:6], q=x[6:6 + nq], qdot=x[6 + nq:6 + 2 * nq],
                xi_o=x[6 + 2 * nq:6 + 2 * nq + nc], xi_f=x[6 + 2 * nq + nc:])


def contacts(H, x):
    """Per contact: dict of the object point and inward normal, the fingertip point and outward
    normal, the moment arms R c of both bodies, |c'|, kappa and the finger's J_i."""
    s = split(H, x)
    X = s["X"]
    Ro = rot(X[2])
    out = []
    for i in range(H.nc):
        co, dco, no, ko = ellipse(*H.obj, s["xi_o"][i])
        pf, phi, Ji = H.finger(i, s["q"][2 * i:2 * i + 2])
        Rf = rot(phi)
        cf, dcf, nf, kf = ellipse(*H.tip, s["xi_f"][i])
        out.append(dict(p_o=X[:2] + Ro @ co, n_in=-Ro @ no, p_f=pf + Rf @ cf, n_f=Rf @ nf,
                        arm_o=Ro @ co, arm_f=Rf @ cf, speed_o=np.hypot(*dco), speed_f=np.hypot(*dcf),
                        kappa_o=ko, kappa_f=kf, J=Ji))
    return out


def U(arm: np.ndarray) -> np.ndarray:
    """U = [I | J R c] (CHS 2.13, base-frame orientation, docs/interface.md §1.3)."""
    return np.hstack([np.eye(2), (Jrot @ arm).reshape(2, 1)])


def grasp_map(H, x) -> np.ndarray:
    return np.hstack([U(c["arm_o"]).T for c in contacts(H, x)])


def hand_jacobian(H, x) -> np.ndarray:
    Jb = np.zeros((2 * H.nc, H.nq))
    for i, c in enumerate(contacts(H, x)):
        Jb[2 * i:2 * i + 2, 2 * i:2 * i + 2] = U(c["arm_f"]) @ c["J"]
    return Jb


def heuristic_internal_force(H, x, grasp_force: float) -> np.ndarray:
    """f_N = grasp_force (I - G^+ G) n_stack (docs/interface.md §1.6), with numpy's pinv."""
    G = grasp_map(H, x)
    n = np.concatenate([c["n_in"] for c in contacts(H, x)])
    return grasp_force * (np.eye(2 * H.nc) - np.linalg.pinv(G) @ G) @ n


def contact_rates(H, x) -> np.ndarray:
    """[xi_o dot, xi_f dot] from docs/interface.md §1.4: |c_o'| xi_o' = -|c_f'| xi_f' and
    (kappa_o + kappa_f) |c_o'| xi_o' = omega_f - omega_o."""
    s = split(H, x)
    xo, xf = [], []
    for i, c in enumerate(contacts(H, x)):
        omega_f = (c["J"] @ s["qdot"][2 * i:2 * i + 2])[2]
        d = (omega_f - s["Xdot"][2]) / ((c["kappa_o"] + c["kappa_f"]) * c["speed_o"])
        xo.append(d)
        xf.append(-c["speed_o"] * d / c["speed_f"])
    return np.array(xo + xf)


def rail_contacts_at_rest(X=(0.0, 0.0, 0.0), q2=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The rail hand's consistent state at object pose X (at rest), solved independently: on
    rail i the contact xi_o is the root of cross(e_i, p_o(xi) + r n_out(xi)) = 0 near alpha_i
    (scipy brentq); then q_i1 = |p_o + r n_out| and the fingertip point is at -n_out from its
    centre, so xi_f = atan2(-n_out) - q_i2."""
    H = Rail
    X = np.asarray(X, float)
    Ro = rot(X[2])
    xi_o, xi_f, q = [], [], []
    for i, a in enumerate(H.alphas):
        e = np.array([np.cos(a), np.sin(a)])

        def centre(xi):
            c, _, n, _ = ellipse(*H.obj, xi)
            return X[:2] + Ro @ (c + H.r * n)

        f = lambda xi: e[0] * centre(xi)[1] - e[1] * centre(xi)[0]  # noqa: E731
        xi = brentq(f, a - X[2] - 0.6, a - X[2] + 0.6, xtol=1e-15)
        ctr = centre(xi)
        assert ctr @ e > 0  # on the rail, not on its extension through the origin
        n_out = Ro @ ellipse(*H.obj, xi)[2]
        xi_o.append(xi)
        q += [float(np.hypot(*ctr)), q2[i]]
        xi_f.append(float(np.arctan2(-n_out[1], -n_out[0]) - q2[i]))
    return np.concatenate([X, np.zeros(3), q, np.zeros(6), xi_o, xi_f])


def two_finger_contacts_at_rest(X=(0.1, 1.2, 0.0), xi_o=(np.pi, 0.0), guess_q=((2.24, -1.87), (0.71, 1.93)),
                                guess_xi_f=(-0.2, 0.27)) -> np.ndarray:
    """The two-finger hand's consistent state at X with the object contacts xi_o held, solved
    independently (scipy fsolve on p_f = p_o and n_f = -n_o, two of the four normal equations
    being implied by unit length: q1, q2, xi_f per finger)."""
    H = TwoFinger
    X = np.asarray(X, float)
    Ro = rot(X[2])
    q, xf = [], []
    for i in range(2):
        co, _, no, _ = ellipse(*H.obj, xi_o[i])
        p_o, n_o = X[:2] + Ro @ co, Ro @ no

        def eqs(u):
            pf, phi, _ = H.finger(i, u[:2])
            cf, _, nf, _ = ellipse(*H.tip, u[2])
            nfb = rot(phi) @ nf
            return np.r_[pf + rot(phi) @ cf - p_o, nfb[0] * n_o[1] - nfb[1] * n_o[0]]

        u = fsolve(eqs, np.r_[guess_q[i], guess_xi_f[i]], xtol=1e-13)
        assert np.max(np.abs(eqs(u))) <= 1e-13, eqs(u)
        pf, phi, _ = H.finger(i, u[:2])
        assert (rot(phi) @ ellipse(*H.tip, u[2])[2]) @ n_o < 0  # opposite, not parallel
        q += list(u[:2])
        xf.append(u[2])
    return np.concatenate([X, np.zeros(3), q, np.zeros(4), xi_o, xf])


# -- fixtures -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def compiled(hand):
    _, c, man = pipeline.compiled(hand.model)
    return HANDS[hand.name], c, man


def test_reference_numbers_are_those_of_the_spec():
    """The hand-written numbers above are the shipped specs' (read as plain YAML)."""
    two = yaml.safe_load(SPECS["two_finger_ellipse"].read_text())
    assert two["parameters"]["L"] == TwoFinger.L and two["parameters"]["m_link"] == TwoFinger.m
    assert two["object"]["shape"]["ellipse"] == {"a": 0.6, "b": 0.4}
    assert (two["object"]["mass"], two["object"]["inertia"]) == (TwoFinger.m_o, TwoFinger.j_o)
    for f, b in zip(two["fingers"], TwoFinger.bases):
        assert f["base"]["position"] == list(b) and f["base"]["angle"] == 0
        assert f["tip"] == {"shape": {"ellipse": {"a": 0.2, "b": 0.1}}}
        assert [j["link"]["com"] for j in f["joints"]] == ["L/2"] * 2
    rail = yaml.safe_load(SPECS["three_finger_rail"].read_text())
    assert rail["parameters"]["r"] == Rail.r and rail["object"]["shape"]["ellipse"] == {"a": 0.5, "b": 0.35}
    assert (rail["parameters"]["m_carriage"], rail["parameters"]["m_tip"]) == (0.2, 0.05)
    assert [f["joints"][0]["axis"] for f in rail["fingers"]] == [[f"cos(a{i})", f"sin(a{i})"] for i in range(3)]
    assert all("base" not in f for f in rail["fingers"])  # rails from the origin


def test_states_lie_on_the_independent_grasp_manifold(hand):
    """At rollgen's random consistent states, the independent formulas give p_o = p_f and
    opposite unit normals at every contact, and J-bar qdot = G^T Xdot with the independent G and
    J-bar (CHS 2.6, 2.10, 4.8).  The states are not trivial: the object moves."""
    H = HANDS[hand.name]
    worst = 0.0
    for x in hand.states:
        for c in contacts(H, x):
            worst = max(worst, np.max(np.abs(c["p_o"] - c["p_f"])), np.max(np.abs(c["n_in"] - c["n_f"])))
        s = split(H, x)
        assert np.linalg.norm(s["Xdot"]) > 1e-3
        worst = max(worst, np.max(np.abs(hand_jacobian(H, x) @ s["qdot"] - grasp_map(H, x).T @ s["Xdot"])))
    assert worst <= TOL, worst


def test_contact_frames_against_independent_geometry(compiled, hand):
    """contact_frames = (p_o, inward normal) per contact, against X + R(theta) c_o(xi_o) and
    -R(theta) n_o(xi_o) computed here; 1e-10."""
    H, c, man = compiled
    worst = 0.0
    for x in hand.states:
        fr = c.contact_frames(x, hand.params).reshape(H.nc, 4)
        ref = np.array([np.r_[k["p_o"], k["n_in"]] for k in contacts(H, x)])
        worst = max(worst, np.max(np.abs(fr - ref)))
    assert worst <= TOL, worst


def test_grasp_map_against_independent_U(compiled, hand):
    """G = [U_o1^T ... U_oNC^T], U = [I | J R c] (docs/interface.md §1.3); 1e-10.  The moment
    row is nonzero (the contacts are off the centre)."""
    H, c, man = compiled
    worst = 0.0
    for x in hand.states:
        G = grasp_map(H, x)
        assert np.min(np.abs(G[2]).reshape(-1, 2).max(axis=1)) > 0.05
        worst = max(worst, np.max(np.abs(c.grasp_map(x, hand.params).reshape(3, -1) - G)))
    assert worst <= TOL, worst


def test_hand_jacobian_against_independent_forward_kinematics(compiled, hand):
    """J-bar_i = U_f,i J_i with J_i the analytic derivative of the forward kinematics written
    here (no finite differences of the code); 1e-10.  The Jacobian itself is checked against
    central differences of the independent kinematics (h = 1e-6, 1e-8)."""
    H, c, man = compiled
    worst, worst_fd = 0.0, 0.0
    for x in hand.states:
        worst = max(worst, np.max(np.abs(c.hand_jacobian(x, hand.params).reshape(2 * H.nc, H.nq)
                                         - hand_jacobian(H, x))))
        s = split(H, x)
        for i in range(H.nc):
            qi = s["q"][2 * i:2 * i + 2]
            _, _, Ji = H.finger(i, qi)
            for j in range(2):
                e = np.eye(2)[j] * 1e-6
                (pp, ap, _), (pm, am, _) = H.finger(i, qi + e), H.finger(i, qi - e)
                fd = np.r_[pp - pm, ap - am] / 2e-6
                worst_fd = max(worst_fd, np.max(np.abs(Ji[:, j] - fd)))
    assert worst <= TOL, worst
    assert worst_fd <= 1e-8, worst_fd


def test_contact_rates_against_the_rolling_equations(compiled, hand):
    """contact_rates against docs/interface.md §1.4 evaluated with the independent curvatures,
    speeds and omega_f = row 2 of J_i qdot_i; the rates are not all zero; 1e-10 relative."""
    H, c, man = compiled
    worst = 0.0
    for x in hand.states:
        ref = contact_rates(H, x)
        assert np.max(np.abs(ref)) > 1e-2
        worst = max(worst, np.max(np.abs(c.contact_rates(x, hand.params) - ref)) / (1 + np.max(np.abs(ref))))
    assert worst <= TOL, worst


def test_heuristic_internal_force_against_numpy_pinv(compiled, hand):
    """internal_force = grasp_force (I - G^+ G) n_stack with numpy's pinv of the independent G and
    the independent inward normals; nonzero (|f_N| > 0.5 at grasp_force 2); 1e-10."""
    H, c, man = compiled
    worst = 0.0
    rng = np.random.default_rng(5)
    for x in hand.states:
        ref = c.reference(rng.uniform(0, 4 * np.pi), hand.params)
        fN = heuristic_internal_force(H, x, hand.params[2])
        assert np.linalg.norm(fN) > 0.5
        worst = max(worst, np.max(np.abs(c.internal_force(x, ref, hand.params) - fN)))
    assert worst <= TOL, worst


def test_independent_assembly_of_the_initial_grasp(compiled, hand):
    """The spec's initial grasp solved here (brentq on the rails, fsolve for the 2-link fingers)
    against rollgen's assembled state, 1e-9 (the assembly solver's tolerance is ~1e-12)."""
    H, c, man = compiled
    if H is Rail:
        x = rail_contacts_at_rest()
    else:
        x = two_finger_contacts_at_rest()
    for k in contacts(H, x):  # the independent solution is a grasp
        assert np.max(np.abs(k["p_o"] - k["p_f"])) <= 1e-12 and np.max(np.abs(k["n_in"] - k["n_f"])) <= 1e-12
    wrap = lambda v: (v + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    d = hand.x0 - x
    d[6 + 2 * H.nq:] = wrap(d[6 + 2 * H.nq:])
    assert np.max(np.abs(d)) <= 1e-9, d
    assert np.max(np.abs(c.constraint_residual(x, hand.params))) <= 1e-12  # the code agrees it is a grasp
