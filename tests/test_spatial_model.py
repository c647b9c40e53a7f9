"""The spatial symbolic core (issue 11): SO(3) algebra (``model/space.py``), surface geometry
(``model/surface.py``) and finger kinematics, U, J-bar, G, rolling rates and the contact
residual (``model/spatial.py``), each evaluated numerically by lambdifying its Graph and
compared with an independent NumPy/SciPy computation, a closed form or finite differences.

Central differences with h = 1e-6 have truncation error ~h^2 (1e-12) and round-off ~eps/h
(1e-10) relative to the quantity; tolerances are 1e-8 unless stated.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from rollgen.emit.python import lambdify_program
from rollgen.model import space, spatial, surface
from rollgen.model.graph import Graph
from rollgen.model.hand import SINGULAR_TOL

TOL = 1e-8
H = 1e-6
RNG_SEED = 11
TOL_GUARD = SINGULAR_TOL["double"]


# -- independent NumPy helpers (no rollgen code) ----------------------------------------------
def np_hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def np_vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def qmul(p, q):
    """Hamilton product, scalar first (written independently of space.quaternion_product)."""
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quat_exp(phi):
    """Unit quaternion of the rotation vector phi (angle |phi| about phi / |phi|)."""
    a = np.linalg.norm(phi)
    if a == 0:
        return np.array([1.0, 0, 0, 0])
    return np.r_[np.cos(a / 2), np.sin(a / 2) * np.asarray(phi) / a]


def quat_of_matrix(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def align(a, b):
    """A rotation taking the unit vector a to the unit vector b (Rodrigues, generic a, b)."""
    k = np.cross(a, b)
    s, c = np.linalg.norm(k), a @ b
    K = np_hat(k)
    return np.eye(3) + K + K @ K * (1 - c) / (s * s)


def random_rotation(rng):
    return Rotation.from_rotvec(rng.uniform(-np.pi, np.pi, 3) / np.sqrt(3)).as_matrix()


def err(a, b):
    """max |a - b| / (1 + |b|), entrywise."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.max(np.abs(a - b) / (1 + np.abs(b))))


def close(a, b, tol=TOL):
    e = err(a, b)
    assert e <= tol, f"max error {e:.3g} > {tol}"
    return e


def slope(hs, r):
    return float(np.polyfit(np.log(hs), np.log(r), 1)[0])


def syms(names):
    return list(sympy.symbols(names, real=True))


def inline(g: Graph, expr):
    """An intermediate written out down to the inputs (for exact symbolic checks)."""
    expr = sympy.sympify(expr)
    for _ in range(200):
        inner = expr.free_symbols & g.defs.keys()
        if not inner:
            return expr
        expr = expr.xreplace({s: g.defs[s] for s in inner})
    raise AssertionError("graph too deep")


# -- hands used by the tests -------------------------------------------------------------------
PI = sympy.pi


def salisbury_joints(i: int):
    """Finger i of the Salisbury-type hand: base at 0.08 (cos a_i, sin a_i, 0) yawed by a_i + pi
    (the base pose as the first joint's origin), abduction about z, then two joints about y, the
    second 0.06 up the proximal link; links along z.  Exact constants."""
    a = PI / 2 + 2 * PI * i / 3
    r = sympy.Rational(8, 100)
    return [("revolute", (r * sympy.cos(a), r * sympy.sin(a), 0), (0, 0, a + PI), (0, 0, 1)),
            ("revolute", (0, 0, 0), (0, 0, 0), (0, 1, 0)),
            ("revolute", (0, 0, sympy.Rational(6, 100)), (0, 0, 0), (0, 1, 0))]


SALISBURY_COMS = [(0, 0, 0), (0, 0, sympy.Rational(3, 100)), (0, 0, sympy.Rational(25, 1000))]
SALISBURY_MOUNT = ((0, 0, sympy.Rational(5, 100)), (0, 0, 0))

# a general chain: tilted origins, a prismatic joint, a non-unit axis (normalised), a rotated mount
GENERAL_JOINTS = [("revolute", (0.01, -0.02, 0.03), (0.3, -0.2, 0.5), (0, 0, 1)),
                  ("prismatic", (0.0, 0.04, 0.01), (-0.4, 0.1, 0.2), (0.6, 0, 0.8)),
                  ("revolute", (0.02, 0.0, 0.05), (0.1, 0.7, -0.3), (1, 2, 2))]
GENERAL_COMS = [(0.005, 0, 0.01), (0, 0.01, 0.02), (0.01, -0.01, 0.02)]
GENERAL_MOUNT = ((0.01, 0.0, 0.03), (0.2, -0.1, 0.4))


def numpy_chain(joints, coms, mount, q):
    """Independent URDF forward kinematics with 4x4 transforms and scipy's expm."""
    def T(R, p):
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, p
        return M

    def rpy(r, p, y):
        return Rz(float(y)) @ Ry(float(p)) @ Rx(float(r))

    M = np.eye(4)
    com_frames = []
    for (kind, xyz, ang, axis), c, qk in zip(joints, coms, q):
        M = M @ T(rpy(*ang), np.array(xyz, float))
        a = unit(np.array(axis, float))
        M = M @ (T(expm(np_hat(a) * qk), np.zeros(3)) if kind == "revolute" else T(np.eye(3), a * qk))
        com_frames.append(M @ np.r_[np.array(c, float), 1.0])
    M = M @ T(rpy(*mount[1]), np.array(mount[0], float))
    return M[:3, :3], M[:3, 3], np.array([c[:3] for c in com_frames])


class Finger:
    """A finger's staged kinematics lambdified: q -> tip R, tip p, J, link centres of mass."""

    def __init__(self, joints, coms, mount, name="f"):
        g = Graph()
        self.q = syms("q1 q2 q3")
        kin = spatial.finger_forward_kinematics(g, joints, self.q, coms, mount[0], mount[1], name)
        J = spatial.finger_jacobian(g, kin, name)
        Jc = [spatial.link_jacobian(g, kin, k, name) for k in (1, 2, 3)]
        self.g, self.kin = g, kin
        self.ev = lambdify_program(g, [self.q], [kin.tip.R, kin.tip.p, J,
                                                 sympy.Matrix([[*c.p] for c in kin.coms]),
                                                 *(link.R for link in kin.links), *Jc])

    def __call__(self, q):
        R, p, J, coms, *rest = self.ev(q)
        return R, p.ravel(), J, coms, rest[3:], rest[:3]


class ContactModel:
    """One finger touching the object: every quantity of spatial.py in one Graph, lambdified
    with inputs (p_o, Q, omega_o, q, qdot, xi = (u_o, v_o, u_f, v_f))."""

    def __init__(self, obj: surface.Surface, tip: surface.Surface, joints=None, coms=None, mount=None,
                 rates_of_maps: bool = False):
        g = Graph()
        p_o, Q, w_o = syms("px py pz"), syms("qw qx qy qz"), syms("wx wy wz")
        q, qd, xi = syms("q1 q2 q3"), syms("qd1 qd2 qd3"), syms("u_o v_o u_f v_f")
        g.reserve(*(s.name for s in (*p_o, *Q, *w_o, *q, *qd, *xi)))
        R_o = space.rotation_from_quaternion(g, Q, "o")
        kin = spatial.finger_forward_kinematics(g, joints or salisbury_joints(0), q, coms or SALISBURY_COMS,
                                                *(mount or SALISBURY_MOUNT), "f")
        J = spatial.finger_jacobian(g, kin, "f")
        v_f, w_f = spatial.frame_twist(g, J, qd, "f")
        so = surface.surface_at(g, obj, xi[0], xi[1], "o")
        sf = surface.surface_at(g, tip, xi[2], xi[3], "f")
        r_o = spatial.contact_offset(g, R_o, so, "ro")
        r_f = spatial.contact_offset(g, kin.tip.R, sf, "rf")
        U_o, U_f = spatial.U_matrix(r_o), spatial.U_matrix(r_f)
        Jbar = spatial.hand_jacobian_block(g, U_f, J, "f")
        rr = spatial.rolling_rates(g, R_o, so, kin.tip.R, sf, sympy.Matrix(w_o), w_f, "f")
        res = spatial.contact_residual(g, space.RigidFrame(R_o, sympy.Matrix(p_o)), so, kin.tip, sf, "f")
        pc_o = space.transform_point(g, space.RigidFrame(R_o, sympy.Matrix(p_o)), so.point, "pc_o_f")
        pc_f = space.transform_point(g, kin.tip, sf.point, "pc_f_f")
        out = {"R_o": R_o, "R_f": kin.tip.R, "p_f": kin.tip.p, "J": J, "v_f": v_f, "w_f": w_f,
               "U_o": U_o, "U_f": U_f, "Jbar": Jbar, "xo": rr.xi_o_dot, "xf": rr.xi_f_dot, "A": rr.A,
               "K": rr.K, "T_o": rr.obj.T, "T_f": rr.tip.T, "n": rr.obj.n, "res": res,
               "pc_o": pc_o, "pc_f": pc_f, "c_o": so.point, "n_o": so.normal, "c_f": sf.point,
               "n_f": sf.normal}
        if rates_of_maps:  # readiness for G_dot / J-bar_dot: Graph.rate through everything above
            Qdot = space.quaternion_rate(g, Q, w_o, "o")
            G = spatial.grasp_map([U_o])
            out["G"] = G
            out["Gdot"] = g.rate(G, {**dict(zip(Q, Qdot)), xi[0]: rr.xi_o_dot[0], xi[1]: rr.xi_o_dot[1]})
            out["Jbardot"] = g.rate(Jbar, {**dict(zip(q, qd)), xi[2]: rr.xi_f_dot[0], xi[3]: rr.xi_f_dot[1]})
        self.g, self.names = g, list(out)
        self.ev = lambdify_program(g, [p_o, Q, w_o, q, qd, xi], list(out.values()))

    def __call__(self, p_o, Q, w_o, q, qd, xi) -> dict:
        vals = self.ev(p_o, Q, w_o, q, qd, xi)
        return {k: (v.ravel() if v.shape[1] == 1 else v) for k, v in zip(self.names, vals)}

    def consistent(self, rng, q, xi_o, xi_f, flip=False):
        """A state on the grasp manifold: the finger at q, the object turned so that its outward
        normal at xi_o opposes the fingertip's at xi_f (plus a random turn about that normal) and
        moved so the contact points coincide.  Returns (p_o, Q)."""
        z3, xi = np.zeros(3), np.r_[xi_o, xi_f]
        o = self(z3, [1.0, 0, 0, 0], z3, q, z3, xi)
        n_fb = o["R_f"] @ o["n_f"]
        p = o["p_f"] + o["R_f"] @ o["c_f"]
        R_o = expm(np_hat(-n_fb) * rng.uniform(-np.pi, np.pi)) @ align(o["n_o"], -n_fb)
        Q = quat_of_matrix(R_o) * (-1 if flip else 1)
        return p - R_o @ o["c_o"], Q


@pytest.fixture(scope="module")
def ellipsoids():
    return ContactModel(surface.ellipsoid(0.04, 0.035, 0.03), surface.ellipsoid(0.012, 0.01, 0.008),
                        rates_of_maps=True)


@pytest.fixture(scope="module")
def spheres():
    return ContactModel(surface.sphere(sympy.Rational(35, 1000)), surface.sphere(sympy.Rational(1, 100)))


def random_contact_state(model, rng, flip=False):
    q = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.4), rng.uniform(0.3, 1.4)])
    xi_o = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.1, 1.1)])
    xi_f = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.1, 1.1)])
    p_o, Q = model.consistent(rng, q, xi_o, xi_f, flip=flip)
    w_o, qd = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    return dict(p_o=p_o, Q=Q, w_o=w_o, q=q, qd=qd, xi=np.r_[xi_o, xi_f])


def evaluate(model, st):
    return model(st["p_o"], st["Q"], st["w_o"], st["q"], st["qd"], st["xi"])


# == space.py ==================================================================================
def test_hat_vee_cross():
    w, y = syms("w0 w1 w2"), syms("y0 y1 y2")
    W = space.hat(w)
    assert W + W.T == sympy.zeros(3, 3)
    assert space.vee(W) == sympy.Matrix(w)
    assert (W * sympy.Matrix(y) - sympy.Matrix(w).cross(sympy.Matrix(y))).expand() == sympy.zeros(3, 1)
    assert space.hat((1, 2, 3)) == sympy.Matrix([[0, -3, 2], [3, 0, -1], [-2, 1, 0]])


def test_quaternion_rotation_orthonormal_and_equals_axis_angle():
    """R(Q) for Q = (cos(phi/2), sin(phi/2) k): orthonormal, det 1, equal to expm(hat(k) phi)
    (scipy), and R(-Q) identical to R(Q) (bitwise)."""
    g = Graph()
    Q = syms("qw qx qy qz")
    ev = lambdify_program(g, [Q], [space.rotation_from_quaternion(g, Q, "o")])
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(50):
        k, phi = unit(rng.normal(size=3)), rng.uniform(-np.pi, np.pi)
        Qn = np.r_[np.cos(phi / 2), np.sin(phi / 2) * k]
        R = ev(Qn)[0]
        worst = max(worst, err(R @ R.T, np.eye(3)), err(R, expm(np_hat(k) * phi)))
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        assert np.array_equal(ev(-Qn)[0], R)
    assert worst <= 1e-14, worst
    assert space.rotation_from_quaternion(Graph(), (0, 1, 0, 0), "x") == sympy.diag(1, -1, -1)


def test_rpy_against_product_of_elementary_rotations():
    """Exact constants (pi/6, ...), floats and symbolic angles (through Graph.sincos) against
    NumPy's Rz(yaw) Ry(pitch) Rx(roll)."""
    R = space.rotation_rpy(PI / 6, -PI / 4, 2 * PI / 3)
    assert not R.free_symbols and all(not e.has(sympy.Float) for e in R)  # exact
    close(np.array(R.evalf(), float), Rz(2 * np.pi / 3) @ Ry(-np.pi / 4) @ Rx(np.pi / 6), 1e-15)
    assert space.rotation_rpy(0, 0, PI / 2) == sympy.Matrix([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    g = Graph()
    a = syms("r p y")
    ev = lambdify_program(g, [a], [space.rotation_rpy(*a, g=g, name="t")])
    assert sum(isinstance(e, (sympy.sin, sympy.cos)) for e in g.defs.values()) == 6  # one sin, one cos each
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        r, p, y = rng.uniform(-3, 3, 3)
        close(ev([r, p, y])[0], Rz(y) @ Ry(p) @ Rx(r), 1e-14)
        close(np.array(space.rotation_rpy(r, p, y), float), Rz(y) @ Ry(p) @ Rx(r), 1e-14)


def test_rodrigues_about_unit_axis():
    s, c = syms("s c")
    rng = np.random.default_rng(RNG_SEED)
    for axis in [(0, 0, 1), (0, 1, 0), (1, 2, 2), tuple(rng.normal(size=3))]:
        R = space.rotation_about_axis(axis, s, c)
        f = sympy.lambdify([s, c], R)
        for q in rng.uniform(-3, 3, 5):
            close(f(np.sin(q), np.cos(q)), expm(np_hat(unit(axis)) * q), 1e-14)
    assert space.rotation_about_axis((0, 0, 1), s, c) == sympy.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_quaternion_rate_gives_Rdot_equal_hat_omega_R():
    """(R(Q + h Qdot) - R(Q - h Qdot)) / 2h = hat(omega) R(Q) (base-frame omega); Qdot is
    orthogonal to Q and Qdot(-Q) = -Qdot(Q)."""
    g = Graph()
    Q, w = syms("qw qx qy qz"), syms("wx wy wz")
    R = space.rotation_from_quaternion(g, Q, "o")
    ev = lambdify_program(g, [Q, w], [R, space.quaternion_rate(g, Q, w, "o")])
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(20):
        Qn, wn = unit(rng.normal(size=4)), rng.uniform(-2, 2, 3)
        Rn, Qd = ev(Qn, wn)
        Qd = Qd.ravel()
        fd = (ev(Qn + H * Qd, wn)[0] - ev(Qn - H * Qd, wn)[0]) / (2 * H)
        worst = max(worst, close(fd, np_hat(wn) @ Rn))
        assert abs(Qd @ Qn) <= 1e-15
        close(ev(-Qn, wn)[1].ravel(), -Qd, 0)
        close(Qd, qmul(np.r_[0.0, wn], Qn) / 2, 1e-15)
    print(f"Qdot: FD of R against hat(omega) R: {worst:.2g}")


def test_orientation_error_is_sin_phi_times_axis():
    """e_R = (R_d R^T - R R_d^T)^vee / 2 = sin(phi) k for R_d = expm(hat(k) phi) R, phi in (-pi, pi)."""
    g = Graph()
    Rd_s = sympy.Matrix(3, 3, syms(" ".join(f"d{i}" for i in range(9))))
    R_s = sympy.Matrix(3, 3, syms(" ".join(f"r{i}" for i in range(9))))
    ev = lambdify_program(g, [list(Rd_s), list(R_s)], [space.orientation_error(g, Rd_s, R_s, "o")])
    rng = np.random.default_rng(RNG_SEED)
    for phi in np.r_[rng.uniform(-np.pi, np.pi, 20), 2.5, -3.0, 1e-3]:
        k, R = unit(rng.normal(size=3)), random_rotation(rng)
        Rd = expm(np_hat(k) * phi) @ R
        close(ev(Rd.ravel(), R.ravel())[0].ravel(), np.sin(phi) * k, 1e-14)
    assert np.allclose(ev(np.eye(3).ravel(), np.eye(3).ravel())[0], 0)


def test_orientation_error_of_quaternions_is_sin_phi_times_axis_and_even():
    """e_R = 2 w_e v_e of Q_e = Q_d conj(Q) equals sin(phi) k for R_d = expm(hat(k) phi) R (the
    quaternions from scipy), for either sign of Q and of Q_d."""
    g = Graph()
    Qd_s, Q_s = syms("a0 a1 a2 a3"), syms("b0 b1 b2 b3")
    ev = lambdify_program(g, [Qd_s, Q_s], [space.orientation_error_of_quaternions(g, Qd_s, Q_s, "o")])
    rng = np.random.default_rng(RNG_SEED)
    for phi in np.r_[rng.uniform(-np.pi, np.pi, 20), 2.5, -3.0, 1e-3]:
        k, R = unit(rng.normal(size=3)), random_rotation(rng)
        Rd = expm(np_hat(k) * phi) @ R
        q, qd = (np.roll(Rotation.from_matrix(M).as_quat(), 1) for M in (R, Rd))  # (w, x, y, z)
        for sq, sd in ((1, 1), (-1, 1), (1, -1)):
            close(ev(sd * qd, sq * q)[0].ravel(), np.sin(phi) * k, 1e-14)


# == surface.py ================================================================================
def _surface_eval(surf):
    g = Graph()
    u, v = syms("uu vv")
    s = surface.surface_at(g, surf, u, v, "s")
    return g, s, lambdify_program(g, [u, v], [s.point, s.c_u, s.c_v, s.normal, s.n_u, s.n_v,
                                              sympy.Matrix([s.area2])]), (u, v)


@pytest.mark.parametrize("shape", ["sphere", "ellipsoid"])
def test_surface_normals_outward_unit_closed_form_and_derivatives(shape):
    """n unit and outward (n . c > 0 for these star-shaped bodies about their centre); sphere
    n = c / r, n_u = c_u / r, n_v = c_v / r; ellipsoid n parallel to (x/a^2, y/b^2, z/c^2);
    n_u, n_v against central differences of n; c_u . n_v = c_v . n_u (the second fundamental
    form is symmetric); |c_u x c_v|^2 = E G - F^2."""
    abc = (0.035, 0.035, 0.035) if shape == "sphere" else (0.04, 0.035, 0.03)
    surf = surface.sphere(abc[0]) if shape == "sphere" else surface.ellipsoid(*abc)
    _, _, ev, _ = _surface_eval(surf)
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(30):
        u, v = rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4)
        c, cu, cv, n, nu, nv, a2 = (x.ravel() for x in ev(u, v))
        assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-15)
        assert n @ c > 0
        grad = unit(c / np.array(abc) ** 2)
        close(n, grad, 1e-15)
        if shape == "sphere":
            close(n, c / abc[0], 1e-15)
            close(nu, cu / abc[0], 1e-14)
            close(nv, cv / abc[0], 1e-14)
        fdu = (ev(u + H, v)[3] - ev(u - H, v)[3]).ravel() / (2 * H)
        fdv = (ev(u, v + H)[3] - ev(u, v - H)[3]).ravel() / (2 * H)
        worst = max(worst, close(nu, fdu), close(nv, fdv))
        assert cu @ nv == pytest.approx(cv @ nu, abs=1e-14 * np.linalg.norm(cu) * np.linalg.norm(nv))
        assert a2[0] == pytest.approx((cu @ cu) * (cv @ cv) - (cu @ cv) ** 2, rel=1e-12)
    print(f"{shape}: n_u, n_v against central differences: {worst:.2g}")


def test_sphere_pole_trips_the_chart_guard():
    """The chart's area element |c_u x c_v|^2 is guarded with DEGENERATE_CHART; at the pole
    v = pi/2 its value is exactly 0 (symbolically) and the guard's scale-free test fails, at a
    regular point it passes."""
    r = sympy.Rational(1, 100)
    g, s, _, (u, v) = _surface_eval(surface.sphere(r))
    guard = g.guards[s.area2]
    assert guard.code == surface.DEGENERATE_CHART and guard.positive
    value = inline(g, guard.value)
    assert sympy.simplify(value.subs(v, PI / 2)) == 0
    assert sympy.simplify(inline(g, guard.scale).subs(v, PI / 2)) > 0
    ev = lambdify_program(g, [u, v], [sympy.Matrix([guard.value, guard.scale])])
    for vv, ok in [(np.pi / 2, False), (-np.pi / 2, False), (0.3, True), (1.5, True)]:
        val, scale = ev(0.7, vv)[0].ravel()
        assert (val > TOL_GUARD * scale) == ok, (vv, val, scale)


# == spatial.py: kinematics ====================================================================
@pytest.mark.parametrize("which", ["salisbury_0", "salisbury_1", "salisbury_2", "general"])
def test_forward_kinematics_against_an_independent_urdf_chain(which):
    """Tip frame and link centres of mass against 4x4 transforms with scipy's expm."""
    if which == "general":
        joints, coms, mount = GENERAL_JOINTS, GENERAL_COMS, GENERAL_MOUNT
    else:
        joints, coms, mount = salisbury_joints(int(which[-1])), SALISBURY_COMS, SALISBURY_MOUNT
    f = Finger(joints, coms, mount)
    num = lambda j: (j[0], [float(x) for x in j[1]], [float(sympy.sympify(x)) for x in j[2]],  # noqa: E731
                     [float(x) for x in j[3]])
    njoints = [num(j) for j in joints]
    nmount = ([float(x) for x in mount[0]], [float(x) for x in mount[1]])
    ncoms = [[float(x) for x in c] for c in coms]
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, 3)
        R, p, _, com, _, _ = f(q)
        R_ref, p_ref, com_ref = numpy_chain(njoints, ncoms, nmount, q)
        close(R, R_ref, 1e-14)
        close(p, p_ref, 1e-14)
        close(com, com_ref, 1e-14)
    if which == "salisbury_0":  # one sin and one cos per joint angle
        assert sum(isinstance(e, (sympy.sin, sympy.cos)) for e in f.g.defs.values()) == 6


@pytest.mark.parametrize("which", ["salisbury_0", "salisbury_1", "salisbury_2", "general"])
def test_finger_jacobian_against_finite_differences(which):
    """J (6x3) from the joint axes and points against central differences of the tip position
    and omega = vee of the skew part of (R(q + h qdot) - R(q - h qdot)) R(q)^T / 2h; the same for
    each link's centre-of-mass Jacobian against the differences of its centre and of its link
    rotation (its columns beyond the link are zero)."""
    if which == "general":
        f = Finger(GENERAL_JOINTS, GENERAL_COMS, GENERAL_MOUNT)
    else:
        f = Finger(salisbury_joints(int(which[-1])), SALISBURY_COMS, SALISBURY_MOUNT)
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(10):
        q, qd = rng.uniform(-1.5, 1.5, 3), rng.uniform(-1, 1, 3)
        R, p, J, com, Jc, L = f(q)
        Rp, pp, _, comp, _, Lp = f(q + H * qd)
        Rm, pm, _, comm, _, Lm = f(q - H * qd)

        def omega(Rp, Rm, R):
            S = (Rp - Rm) / (2 * H) @ R.T
            return np_vee((S - S.T) / 2)

        v_fd = (pp - pm) / (2 * H)
        worst = max(worst, close(J @ qd, np.r_[v_fd, omega(Rp, Rm, R)]))
        for k in range(3):
            worst = max(worst, close(Jc[k] @ qd, np.r_[(comp[k] - comm[k]) / (2 * H), omega(Lp[k], Lm[k], L[k])]))
            assert np.all(Jc[k][:, k + 1:] == 0)
        close(Jc[2][3:], J[3:], 1e-15)  # the distal link turns with the fingertip
    print(f"J ({which}) against finite differences: {worst:.2g}")


@pytest.mark.parametrize("which", ["salisbury_1", "general"])
def test_fingertip_bias_acceleration_against_differences_of_J_qdot(which):
    """Jdot qdot by the joint recursion (``spatial.frame_bias_acceleration``, revolute and
    prismatic joints) against central differences of J(q) qdot along q + h qdot, qdot fixed."""
    joints, coms, mount = ((GENERAL_JOINTS, GENERAL_COMS, GENERAL_MOUNT) if which == "general"
                           else (salisbury_joints(1), SALISBURY_COMS, SALISBURY_MOUNT))
    g = Graph()
    q, qd = syms("q1 q2 q3"), syms("qd1 qd2 qd3")
    kin = spatial.finger_forward_kinematics(g, joints, q, coms, mount[0], mount[1], "f")
    J = spatial.finger_jacobian(g, kin, "f")
    v_f, _ = spatial.frame_twist(g, J, qd, "f")
    a_b, al_b = spatial.frame_bias_acceleration(g, kin, qd, v_f, "f")
    ev = lambdify_program(g, [q, qd], [J, sympy.Matrix.vstack(a_b, al_b)])
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(10):
        qv, qdv = rng.uniform(-1.5, 1.5, 3), rng.uniform(-2, 2, 3)
        _, bias = ev(qv, qdv)
        fd = (ev(qv + H * qdv, qdv)[0] @ qdv - ev(qv - H * qdv, qdv)[0] @ qdv) / (2 * H)
        close(bias.ravel(), fd, 1e-7)
        assert np.max(np.abs(fd)) > 1e-3  # a real velocity-product acceleration


def test_salisbury_jacobian_closed_form():
    """Finger 0 (base at (0, 0.08, 0) yawed by 3 pi / 2): with R1 = Rz(3 pi / 2 + q1) the angular
    rows of J are the base-frame axes z, R1 y, R1 y, and the tip is at
    base + R1 (0.06 s2 + 0.05 s23, 0, 0.06 c2 + 0.05 c23)."""
    f = Finger(salisbury_joints(0), SALISBURY_COMS, SALISBURY_MOUNT)
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 3)
        _, p, J, _, _, _ = f(q)
        yaw = 3 * np.pi / 2 + q[0]
        y_axis = Rz(yaw) @ np.array([0.0, 1, 0])
        close(J[3:], np.c_[[0, 0, 1.0], y_axis, y_axis], 1e-15)
        # tip in the finger's plane: r(q) = 0.06 sin q2 + 0.05 sin(q2 + q3) along the yawed x, height
        reach = 0.06 * np.sin(q[1]) + 0.05 * np.sin(q[1] + q[2])
        close(p, np.r_[0, 0.08, 0] + Rz(yaw) @ np.array([reach, 0, 0.06 * np.cos(q[1]) + 0.05 * np.cos(q[1] + q[2])]),
              1e-15)


# == spatial.py: U, J-bar, G ===================================================================
def test_U_and_Jbar_give_material_point_velocities(ellipsoids):
    """U_o (v, omega) = d/dt (p_o + R_o c_o) with xi_o held (object moving by p + t v,
    Q(t) = exp(omega t) Q); J-bar q_dot = d/dt of the fingertip's material point (xi_f held)."""
    m = ellipsoids
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(10):
        st = random_contact_state(m, rng)
        o = evaluate(m, st)
        v = rng.uniform(-1, 1, 3)
        w = st["w_o"]

        def pc_o(t):
            return m(st["p_o"] + t * v, qmul(quat_exp(w * t), st["Q"]), w, st["q"], st["qd"], st["xi"])["pc_o"]

        worst = max(worst, close(o["U_o"] @ np.r_[v, w], (pc_o(H) - pc_o(-H)) / (2 * H)))

        def pc_f(t):
            return m(st["p_o"], st["Q"], w, st["q"] + t * st["qd"], st["qd"], st["xi"])["pc_f"]

        worst = max(worst, close(o["Jbar"] @ st["qd"], (pc_f(H) - pc_f(-H)) / (2 * H)))
        close(o["Jbar"], o["U_f"] @ o["J"], 1e-15)
        close(o["U_o"][:, :3], np.eye(3), 0)
    print(f"U_o and J-bar against material-point velocities: {worst:.2g}")


def _equator_grasp(r, angles, yaw=0.0):
    g = Graph()
    Q = syms("qw qx qy qz")
    R_o = space.rotation_from_quaternion(g, Q, "o")
    xis = []
    U = []
    for i in range(len(angles)):
        u, v = syms(f"u{i} v{i}")
        xis += [u, v]
        s = surface.surface_at(g, surface.sphere(r), u, v, f"o{i}")
        U.append(spatial.U_matrix(spatial.contact_offset(g, R_o, s, f"ro{i}")))
    G = spatial.grasp_map(U)
    ev = lambdify_program(g, [Q, xis], [G])
    xi = np.ravel([[a - yaw, 0.0] for a in angles])
    return ev(quat_exp([0, 0, yaw]), xi)[0]


def test_grasp_map_three_contacts_on_the_equator_by_hand():
    """Three contacts on a sphere r = 0.035 at the angles pi/2 + 2 pi i / 3 of the equator: G
    written by hand, [I I I; hat(r_0) hat(r_1) hat(r_2)]; the same with the object yawed by 0.4
    and the contacts at angle - 0.4 in object coordinates; rank 6."""
    r = 0.035
    h = np.sqrt(3) / 2
    G_hand = np.array([
        [1, 0, 0, 1, 0, 0, 1, 0, 0],
        [0, 1, 0, 0, 1, 0, 0, 1, 0],
        [0, 0, 1, 0, 0, 1, 0, 0, 1],
        [0, 0, r, 0, 0, -r / 2, 0, 0, -r / 2],
        [0, 0, 0, 0, 0, r * h, 0, 0, -r * h],
        [-r, 0, 0, r / 2, -r * h, 0, r / 2, r * h, 0]])
    angles = [np.pi / 2 + 2 * np.pi * i / 3 for i in range(3)]
    close(_equator_grasp(sympy.Rational(35, 1000), angles), G_hand, 1e-15)
    close(_equator_grasp(sympy.Rational(35, 1000), angles, yaw=0.4), G_hand, 1e-15)
    assert np.linalg.matrix_rank(G_hand) == 6


def test_two_antipodal_contacts_give_rank_5():
    """ERRATA E3: two antipodal contacts on a sphere cannot resist a moment about the line
    joining them, rank G = 5 (the null wrench direction is that moment)."""
    G = _equator_grasp(sympy.Rational(35, 1000), [0.3, 0.3 + np.pi], yaw=1.1)
    sv = np.linalg.svd(G, compute_uv=False)
    assert sv[4] > 1e-3 * sv[0] and sv[5] < 1e-14 * sv[0], sv
    assert np.linalg.matrix_rank(G, tol=1e-12) == 5


# == spatial.py: rolling (ERRATA E7) ===========================================================
def test_sphere_on_sphere_rates_closed_form(spheres):
    """Spheres r_o, r_f: the contact point's velocity over each surface is
    T_o xi_o_dot = T_f xi_f_dot = r_o r_f / (r_o + r_f) (omega_f - omega_o) x n, so it moves over
    sphere o at the angular rate r_f / (r_o + r_f) |(omega_f - omega_o)_t| and over sphere f at
    r_o / (r_o + r_f) |(omega_f - omega_o)_t| (the planar disk's -omega_o r_f / (r_o + r_f) in
    space).  At random consistent states, with Q or -Q."""
    m, ro, rf = spheres, 0.035, 0.01
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for k in range(20):
        st = random_contact_state(m, rng, flip=bool(k % 2))
        o = evaluate(m, st)
        close(o["res"], np.zeros(6), 1e-15)
        wrel = o["w_f"] - st["w_o"]
        delta = ro * rf / (ro + rf) * np.cross(wrel, o["n"])
        worst = max(worst, close(o["T_o"] @ o["xo"], delta, 1e-13), close(o["T_f"] @ o["xf"], delta, 1e-13))
        wt = np.linalg.norm(wrel - (wrel @ o["n"]) * o["n"])
        assert np.linalg.norm(o["T_o"] @ o["xo"]) / ro == pytest.approx(rf / (ro + rf) * wt, rel=1e-10)
        assert np.linalg.norm(o["T_f"] @ o["xf"]) / rf == pytest.approx(ro / (ro + rf) * wt, rel=1e-10)
    print(f"sphere on sphere: rates against the closed form: {worst:.2g}")


def test_ellipsoids_rolling_keeps_the_residual_second_order(ellipsoids):
    """Object ellipsoid (0.04, 0.035, 0.03) turning with omega_o (exact rotation of Q) and moving
    so the contact does not slip; fingertip ellipsoid (0.012, 0.01, 0.008) on the Salisbury
    finger moving with q + dt qdot.  One Euler step of xi with the E7 rates keeps both parts of
    the contact residual O(dt^2) (log-log slope 2 over dt = 8, 4, 2, 1 ms); holding xi breaks
    the normals at O(dt) (the points stay second order: the material points move together);
    moving xi_o but holding xi_f breaks the points at O(dt).  Residuals far above round-off."""
    m = ellipsoids
    rng = np.random.default_rng(RNG_SEED)
    dts = np.array([8e-3, 4e-3, 2e-3, 1e-3])
    slopes = {"rates": [], "held": [], "xi_f held": []}
    for k in range(8):
        st = random_contact_state(m, rng, flip=bool(k % 2))
        o = evaluate(m, st)
        assert np.max(np.abs(o["res"])) <= 1e-15
        p = o["pc_f"]
        v_o = o["v_f"] + np.cross(o["w_f"], p - o["p_f"]) - np.cross(st["w_o"], p - st["p_o"])
        xidot = np.r_[o["xo"], o["xf"]]
        assert np.max(np.abs(xidot)) > 1e-2

        def residual(dt, rate):
            r = m(st["p_o"] + dt * v_o, qmul(quat_exp(st["w_o"] * dt), st["Q"]), st["w_o"],
                  st["q"] + dt * st["qd"], st["qd"], st["xi"] + dt * rate)["res"]
            return np.linalg.norm(r[:3]), np.linalg.norm(r[3:])

        full = np.array([residual(dt, xidot) for dt in dts])
        held = np.array([residual(dt, 0 * xidot) for dt in dts])
        half = np.array([residual(dt, np.r_[o["xo"], 0, 0]) for dt in dts])
        assert full[:, 0].min() > 1e-12 and full[:, 1].min() > 1e-9, full
        s_pt, s_n = slope(dts, full[:, 0]), slope(dts, full[:, 1])
        assert 1.85 <= s_pt <= 2.15 and 1.85 <= s_n <= 2.15, (s_pt, s_n, full)
        s_held = slope(dts, held[:, 1])
        assert 0.9 <= s_held <= 1.1 and held[-1, 1] > 10 * full[-1, 1], (s_held, held)
        s_half = slope(dts, half[:, 0])
        assert 0.9 <= s_half <= 1.1 and half[-1, 0] > 10 * full[-1, 0], (s_half, half)
        slopes["rates"].append((s_pt, s_n))
        slopes["held"].append(s_held)
        slopes["xi_f held"].append(s_half)
    print("ellipsoids: slopes", {k: np.round(np.array(v), 3).tolist() for k, v in slopes.items()})


def test_rates_of_G_and_Jbar_through_the_graph(ellipsoids):
    """Readiness for the dynamics: Graph.rate differentiates G and J-bar through the quaternion,
    the surface geometry and the contact rates; against central differences along the motion."""
    m = ellipsoids
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(5):
        st = random_contact_state(m, rng)
        o = evaluate(m, st)

        def at(t):
            return m(st["p_o"], qmul(quat_exp(st["w_o"] * t), st["Q"]), st["w_o"], st["q"] + t * st["qd"],
                     st["qd"], st["xi"] + t * np.r_[o["xo"], o["xf"]])

        a, b = at(H), at(-H)
        worst = max(worst, close(o["Gdot"], (a["G"] - b["G"]) / (2 * H)),
                    close(o["Jbardot"], (a["Jbar"] - b["Jbar"]) / (2 * H)))
    print(f"Gdot, Jbardot by Graph.rate against differences: {worst:.2g}")


def _cup_model(R_cup, r_tip):
    """A spherical cup (the inside of a sphere R_cup: parameters swapped so the normal points
    inward) with the object frame at the base, holding a sphere r_tip turned by R_f(Q)."""
    g = Graph()
    Q, xi, w = syms("qw qx qy qz"), syms("u_o v_o u_f v_f"), syms("wx wy wz")
    u, v = surface.U, surface.V
    cup = surface.surface(R_cup * sympy.cos(v) * sympy.cos(u), R_cup * sympy.sin(v) * sympy.cos(u),
                          R_cup * sympy.sin(u), kind="cup")
    so = surface.surface_at(g, cup, xi[0], xi[1], "o")
    sf = surface.surface_at(g, surface.sphere(r_tip), xi[2], xi[3], "f")
    R_f = space.rotation_from_quaternion(g, Q, "f")
    rr = spatial.rolling_rates(g, sympy.eye(3), so, R_f, sf, sympy.zeros(3, 1), sympy.Matrix(w), "c")
    guards = [gd for gd in g.guards.values() if gd.code == spatial.DEGENERATE_ROLLING]
    assert len(guards) == 2 and all(gd.positive for gd in guards)
    geometry = lambdify_program(g, [Q, xi, w], [so.normal, sf.normal, so.point,
                                                sympy.Matrix([[gd.value, gd.scale] for gd in guards])])
    rates = lambdify_program(g, [Q, xi, w], [rr.xi_o_dot, rr.obj.T, rr.obj.n])  # divides by det K
    return geometry, rates


@pytest.mark.parametrize("r_tip,ok", [(0.02, True), (0.05, False), (0.08, False)])
def test_rolling_guard_is_a_sign_test_of_the_relative_curvature(r_tip, ok):
    """A ball r_tip inside a spherical cup R = 0.05: rolling is determined only when the ball is
    more curved than the cup (r_tip < R; the rates then follow the sphere formula with the cup's
    signed radius -R: T_o xi_o_dot = R r_tip / (R - r_tip) (omega_f x n)); at r_tip = R the
    surfaces conform (det K = 0) and beyond it the ball would cut through the cup (K negative
    definite: det K > 0 but tr K < 0) -- both trip DEGENERATE_ROLLING."""
    Rc = 0.05
    geometry, rates = _cup_model(sympy.Rational(5, 100), sympy.nsimplify(r_tip))
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        xi_o = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi)])
        xi_f = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.2, 1.2)])
        n_o, n_f, c_o, _ = (z.ravel() for z in geometry([1.0, 0, 0, 0], np.r_[xi_o, xi_f], np.zeros(3)))
        assert n_o @ c_o < 0  # the cup's normal points inward (to the cup's centre)
        R_f = expm(np_hat(-n_o) * rng.uniform(-3, 3)) @ align(n_f, -n_o)
        w = rng.uniform(-1, 1, 3)
        Q = quat_of_matrix(R_f)
        gv = geometry(Q, np.r_[xi_o, xi_f], w)[3]
        passed = all(val > TOL_GUARD * scale for val, scale in gv)
        assert passed == ok, (r_tip, gv)
        if ok:
            xo, T_o, n = rates(Q, np.r_[xi_o, xi_f], w)
            close(T_o @ xo.ravel(), Rc * r_tip / (Rc - r_tip) * np.cross(w, n.ravel()), 1e-13)
        elif r_tip == Rc:
            assert abs(gv[0][0]) <= 1e-12 * gv[0][1]  # det K vanishes: conforming surfaces
        else:
            assert gv[0][0] > 0 and gv[1][0] < 0  # negative definite: caught by the trace


def test_guards_of_a_contact(ellipsoids):
    """Each contact carries: a DEGENERATE_CHART guard per surface chart and one on T_o^T T_f, and
    two DEGENERATE_ROLLING sign guards on the rolling matrix; all pass at a consistent state."""
    m = ellipsoids
    codes = sorted(gd.code for gd in m.g.guards.values())
    assert codes == ["DEGENERATE_CHART"] * 3 + ["DEGENERATE_ROLLING"] * 2, codes
    guards = list(m.g.guards.values())
    p_o, Q, w_o = syms("px py pz"), syms("qw qx qy qz"), syms("wx wy wz")
    q, qd, xi = syms("q1 q2 q3"), syms("qd1 qd2 qd3"), syms("u_o v_o u_f v_f")
    ev = lambdify_program(m.g, [p_o, Q, w_o, q, qd, xi], [sympy.Matrix([[gd.value, gd.scale] for gd in guards])])
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        st = random_contact_state(m, rng)
        for gd, (val, scale) in zip(guards, ev(st["p_o"], st["Q"], st["w_o"], st["q"], st["qd"], st["xi"])[0]):
            assert (val if gd.positive else abs(val)) > TOL_GUARD * scale, (gd.what, val, scale)


def test_every_guard_is_emitted_with_its_scale():
    """A program that needs the rolling rates of a contact computes each guard's value and every
    intermediate of its scale before the check (the chart guards' E, G and the rolling matrix's
    trace are used by no output; they must not be left out)."""
    import sympy

    from rollgen.model import space, spatial, surface
    from rollgen.model.graph import Graph

    g = Graph()
    u_o, v_o, u_f, v_f = sympy.symbols("u_o v_o u_f v_f", real=True)
    w = sympy.Matrix(sympy.symbols("w0:3", real=True))
    so = surface.surface_at(g, surface.ellipsoid(sympy.Rational(4, 100), sympy.Rational(35, 1000), sympy.Rational(3, 100)), u_o, v_o, "o")
    sf = surface.surface_at(g, surface.sphere(sympy.Rational(1, 100)), u_f, v_f, "f")
    rates = spatial.rolling_rates(g, sympy.eye(3), so, sympy.eye(3), sf, sympy.zeros(3, 1), w, "c")
    need = set(g.closure(list(rates.xi_o_dot) + list(rates.xi_f_dot)))
    guarded = [s for s in need if s in g.guards]
    codes = sorted(g.guards[s].code for s in guarded)
    # the ellipsoid's area element and T_o^T T_f (the sphere's closed-form normal needs no area:
    # a degenerate sphere chart, at a pole, makes T_o^T T_f singular and is caught there)
    assert codes.count("DEGENERATE_ROLLING") == 2 and codes.count("DEGENERATE_CHART") >= 2, codes
    for s in guarded:
        missing = {t for t in g.guards[s].scale.free_symbols if t in g.defs} - need
        assert not missing, (s, missing)
