"""Spatial dynamics and control law (issue 11, ``model/spatial_dynamics.py``) and the spatial
linear algebra (``model/linalg.py``: ``inverse_3x3``, ``spd6_*``), evaluated by lambdifying the
staged Graph and compared with NumPy, with an independent model of the Salisbury-type finger
(forward kinematics by matrix exponentials, link Jacobians by finite differences), with energy
balances integrated by RK4, with the Euler-Lagrange equations by finite differences of the
Lagrangian, and with the closed loop at consistent grasps assembled here by least squares.

Central differences with h = 1e-6 have truncation error ~h^2 and round-off ~eps/h relative to
the quantity; their tolerances are 1e-7 relative (``err``: max |a - b| / (scale + |b|)).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import sympy
from scipy.linalg import expm
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from rollgen.emit.program import build_program
from rollgen.emit.python import lambdify_program
from rollgen.errors import SingularError
from rollgen.model import linalg, space, spatial, surface
from rollgen.model import spatial_dynamics as sd
from rollgen.model.graph import Graph
from rollgen.model.hand import SINGULAR_COND_JBAR, SINGULAR_TOL, Function

RNG_SEED = 11
H = 1e-6
TOL = SINGULAR_TOL["double"]
TOL_JBAR = 2.0 / (SINGULAR_COND_JBAR + 1.0 / SINGULAR_COND_JBAR)  # the C build's J-bar tolerance
GRAVITY = (0.0, 0.0, -9.81)
PI = sympy.pi
Rat = sympy.Rational


# -- independent NumPy helpers ------------------------------------------------------------------
def np_hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def np_vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def quat_wxyz(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def rot_of(Q):
    w, x, y, z = Q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def err(a, b, scale=1.0):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.max(np.abs(a - b) / (scale + np.abs(b))))


def close(a, b, tol, scale=1.0):
    e = err(a, b, scale)
    assert e <= tol, f"max error {e:.3g} > {tol}"
    return e


def syms(names):
    return list(sympy.symbols(names, real=True))


# -- the Salisbury-type finger and the example hands (docs/interface.md §7.4) ---------------------
ROD_R = 0.008
LINKS = [  # (mass, length or None, com z) of the abduction, proximal and distal links
    (0.01, None, 0.0), (0.03, 0.06, 0.03), (0.02, 0.05, 0.025)]


def rod_inertia(m, l, r=ROD_R):
    ixx = m * (3 * r * r + l * l) / 12
    return np.diag([ixx, ixx, m * r * r / 2])


LINK_INERTIA = [np.eye(3) * 1e-6, rod_inertia(0.03, 0.06), rod_inertia(0.02, 0.05)]


def sym_rod(m, l, r=Rat(8, 1000)):
    ixx = m * (3 * r**2 + l**2) / 12
    return sympy.diag(ixx, ixx, m * r**2 / 2)


def salisbury_joints(i: int):
    a = PI / 2 + 2 * PI * i / 3
    r = Rat(8, 100)
    return [("revolute", (r * sympy.cos(a), r * sympy.sin(a), 0), (0, 0, a + PI), (0, 0, 1)),
            ("revolute", (0, 0, 0), (0, 0, 0), (0, 1, 0)),
            ("revolute", (0, 0, Rat(6, 100)), (0, 0, 0), (0, 1, 0))]


def salisbury_finger(i: int, damping=(0, 0, 0)) -> sd.FingerData:
    return sd.FingerData(
        f"f{i}", salisbury_joints(i), [(0, 0, 0), (0, 0, Rat(3, 100)), (0, 0, Rat(25, 1000))],
        [Rat(1, 100), Rat(3, 100), Rat(2, 100)],
        [sympy.eye(3) * Rat(1, 10**6), sym_rod(Rat(3, 100), Rat(6, 100)), sym_rod(Rat(2, 100), Rat(5, 100))],
        list(damping), ((0, 0, Rat(5, 100)), (0, 0, 0)), surface.sphere(Rat(1, 100)))


def numpy_finger_frames(i, q):
    """Independent forward kinematics of finger i: link rotations and centres of mass, with
    matrix exponentials of the joint twists (no rollgen code)."""
    a = np.pi / 2 + 2 * np.pi * i / 3
    R = Rz(a + np.pi)
    p = 0.08 * np.array([np.cos(a), np.sin(a), 0.0])
    ez, ey = np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
    R1 = R @ expm(np_hat(ez) * q[0])
    R2 = R1 @ expm(np_hat(ey) * q[1])
    p3 = p + R2 @ np.array([0, 0, 0.06])
    R3 = R2 @ expm(np_hat(ey) * q[2])
    coms = [p, p + R2 @ np.array([0, 0, 0.03]), p3 + R3 @ np.array([0, 0, 0.025])]
    return [R1, R2, R3], coms


def numpy_mass_matrix(i, q, h=1e-6):
    """M = sum m Jv^T Jv + Jw^T R I R^T Jw with the link Jacobians by central differences of the
    independent forward kinematics (Jw from dR/dq R^T)."""
    Rs, coms = numpy_finger_frames(i, q)
    M = np.zeros((3, 3))
    for k in range(3):
        Jv, Jw = np.zeros((3, 3)), np.zeros((3, 3))
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = h
            Rp, cp = numpy_finger_frames(i, q + dq)
            Rm, cm = numpy_finger_frames(i, q - dq)
            Jv[:, j] = (cp[k] - cm[k]) / (2 * h)
            Jw[:, j] = np_vee((Rp[k] - Rm[k]) / (2 * h) @ Rs[k].T)
        Iw = Rs[k] @ LINK_INERTIA[k] @ Rs[k].T
        M += LINKS[k][0] * Jv.T @ Jv + Jw.T @ Iw @ Jw
    return M


def numpy_potential(i, q):
    _, coms = numpy_finger_frames(i, q)
    return -sum(LINKS[k][0] * np.dot(GRAVITY, coms[k]) for k in range(3))


class FingerModel:
    """One Salisbury-type finger's M, N, T, V, gravity torque, lambdified over (q, qdot)."""

    def __init__(self, damping=(0, 0, 0), gravity=GRAVITY, reduce=True, i=0):
        g = Graph()
        q, qd = syms("q1 q2 q3"), syms("qd1 qd2 qd3")
        g.reserve(*(s.name for s in q + qd))
        f = salisbury_finger(i, damping)
        kin = spatial.finger_forward_kinematics(g, f.joints, q, f.coms, *f.mount, "f")
        Jc = sd.link_jacobians(g, kin, "f")
        M = sd.finger_mass_matrix(g, kin, Jc, f.masses, f.inertias, "f", reduce=reduce)
        gq = sd.finger_gravity_torque(g, Jc, f.masses, gravity, "f")
        N = sd.finger_bias(g, M, q, qd, gq, f.damping, "f")
        T = sd.kinetic_energy(g, M, qd, "f")
        V = sd.finger_potential(g, kin, f.masses, gravity, "f")
        self.g, self.M = g, M
        self.ev = lambdify_program(g, [q, qd], [M, N, sympy.Matrix([T, V]), gq])
        self.D = np.diag(np.array(damping, float))

    def __call__(self, q, qd):
        M, N, TV, gq = self.ev(q, qd)
        return M, N.ravel(), TV[0, 0], TV[1, 0], gq.ravel()

    def qdd(self, q, qd, tau=np.zeros(3)):
        M, N, *_ = self(q, qd)
        return np.linalg.solve(M, tau - N)


# == linalg: the general 3x3 inverse ============================================================
def _inverse3_program():
    g = Graph()
    a = syms(" ".join(f"a{i}" for i in range(9)))
    A = sympy.Matrix(3, 3, a)
    inv = linalg.inverse_3x3(g, A, "A", "SINGULAR_JBAR", "det(A)")
    guards = list(g.guards.values())
    checks = sympy.Matrix([[gd.value, gd.scale] for gd in guards])
    ev = lambdify_program(g, [a], [inv, checks])
    ev.guards = lambdify_program(g, [a], [checks])  # no division: usable at singular matrices
    return g, ev, guards


def _with_singular_values(rng, s):
    U = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
    V = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
    return U @ np.diag(s) @ V.T


def test_inverse_3x3_against_numpy_and_its_frobenius_condition_guard():
    """adj(A) / det A against numpy.linalg.inv at random matrices (error within cond * eps); the
    guard ratio 2 |det| / (|A|_F |adj A|_F) equals 2 / cond_F(A) (numpy's Frobenius condition
    number); the guards are scale-free (A -> 1e6 A changes nothing): first on |adj A|_F, then on
    det A; one reciprocal."""
    g, ev, guards = _inverse3_program()
    assert [gd.code for gd in guards] == ["SINGULAR_JBAR"] * 2 and not any(gd.positive for gd in guards)
    assert guards[1].value == sympy.Symbol("det_A", real=True)
    assert sum(1 for e in g.defs.values() if isinstance(e, sympy.Pow) and e.exp == -1) == 1
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for k in range(200):
        A = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-3, 3)
        inv, gv = ev(A.ravel())
        (adj, adj_scale), (val, scale) = gv
        assert adj > TOL_JBAR * adj_scale
        ref = np.linalg.inv(A)
        e = np.max(np.abs(inv - ref)) / np.max(np.abs(ref))
        worst = max(worst, e / np.linalg.cond(A))
        assert e <= 1e-14 * np.linalg.cond(A), (k, e)
        assert abs(val) / scale == pytest.approx(2 / np.linalg.cond(A, "fro"), rel=1e-10)
        (a2, as2), (v2, s2) = ev(1e6 * A.ravel())[1]
        assert abs(v2) / s2 == pytest.approx(abs(val) / scale, rel=1e-10)
        assert a2 / as2 == pytest.approx(adj / adj_scale, rel=1e-10)
    print(f"inverse_3x3: max error / cond = {worst:.2g} (eps = 2.2e-16)")
    # the docstring's example, exactly
    g2 = Graph()
    inv = linalg.inverse_3x3(g2, sympy.Matrix([[2, 0, 0], [0, 1, 1], [0, 0, 1]]), "E", "SINGULAR_JBAR", "x")
    assert inv == sympy.Matrix([[Rat(1, 2), 0, 0], [0, 1, -1], [0, 0, 1]])


def test_inverse_3x3_guard_trips_at_singular_and_ill_conditioned_matrices():
    """With the planar J-bar tolerance 2 / (L + 1/L), L = SINGULAR_COND_JBAR: rank-2 and rank-1
    matrices are refused, every matrix with cond_2 >= L is refused whatever its middle singular
    value, every matrix with cond_2 <= L / sqrt(2) passes (the documented band
    cond_2 + 1 + 1/cond_2 <= cond_F <= sqrt(2 cond_2^2 + 5 + 2 / cond_2^2), both ends attained);
    an identically singular A raises SingularError."""
    _, ev, _ = _inverse3_program()
    L = SINGULAR_COND_JBAR
    rng = np.random.default_rng(RNG_SEED)

    def passes(A):
        return all(abs(val) > TOL_JBAR * scale for val, scale in ev.guards(A.ravel())[0])

    for s in ([1, 1, 0], [1, 0, 0], [2, 1e-20, 1e-20], [1, 1e-9, 0]):
        assert not passes(_with_singular_values(rng, np.array(s, float)))
    # rank 1 in floating point: the cofactors are noise and the det test alone can pass
    A1 = _with_singular_values(rng, np.array([1.0, 0, 0]))
    noisy = [abs(v) / s for v, s in ev.guards(A1.ravel())[0]]
    assert noisy[0] < 1e-12, noisy
    for _ in range(20):
        for mid in (1.0, L ** -0.5, 1 / L, rng.uniform(1 / L, 1)):  # s2 anywhere in [s3, s1]
            assert not passes(_with_singular_values(rng, np.array([1.0, mid, 1 / L])))
            assert not passes(_with_singular_values(rng, np.array([1.0, mid, 0.8 / L])))
        s3 = np.sqrt(2) / (0.999 * L)  # cond_2 = 0.999 L / sqrt(2)
        for mid in (1.0, s3, rng.uniform(s3, 1)):
            assert passes(_with_singular_values(rng, np.array([1.0, mid, s3])))
    # the two ends of the band are attained: s2 = s1 (worst for passing) and s2 = sqrt(s1 s3)
    k = 0.9 * L
    assert not passes(_with_singular_values(rng, np.array([1.0, 1.0, 1 / k])))  # cond_F = sqrt(2) k
    assert passes(_with_singular_values(rng, np.array([1.0, k ** -0.5, 1 / k])))  # cond_F = k + 1 + 1/k
    a = syms(" ".join(f"b{i}" for i in range(3)))
    with pytest.raises(SingularError):
        linalg.inverse_3x3(Graph(), sympy.Matrix([a, a, [1, 2, 3]]), "S", "SINGULAR_JBAR", "x")


# == linalg: the 6x6 SPD solve ==================================================================
def _spd6_program(constant_force_block=False):
    g = Graph()
    s = {(i, j): sympy.Symbol(f"s{i}{j}", real=True) for i in range(6) for j in range(i, 6)}
    if constant_force_block:
        for i in range(3):
            for j in range(i, 3):
                s[i, j] = sympy.Integer(3 if i == j else 0)
    S = sympy.Matrix(6, 6, lambda i, j: s[min(i, j), max(i, j)])
    r = syms("r0 r1 r2 r3 r4 r5")
    F = linalg.spd6_factor(g, S, "S", "SINGULAR_DYNAMICS", "det(S)")
    y = linalg.spd6_solve(g, F, sympy.Matrix(r), "y")
    inv = linalg.spd6_inverse(g, F, "S")
    guards = list(g.guards.values())
    free = [e for e in S if isinstance(e, sympy.Symbol)]
    free = list(dict.fromkeys(free))
    ev = lambdify_program(g, [free, r], [y, inv, sympy.Matrix([[gd.value, gd.scale] for gd in guards])])

    def call(Sn, rn):
        vals = [Sn[int(e.name[1]), int(e.name[2])] for e in free]
        return ev(vals, rn)

    return g, call, guards


def _random_spd(rng, n=6, cond=1e3):
    Qm = np.linalg.qr(rng.normal(size=(n, n)))[0]
    return Qm @ np.diag(np.geomspace(1, 1 / cond, n)) @ Qm.T


def test_spd6_solve_and_inverse_against_numpy():
    """Schur-complement solve and inverse against numpy at random SPD matrices, including badly
    scaled ones D S D (force rows in N, moment rows in N m at the millimetre scale); the binding
    guard's ratio equals det S / prod S_ii (numpy) and is invariant under D S D, it passes exactly
    when that Hadamard ratio exceeds tol and then the two 3x3 block guards pass too (with one weak
    direction the ratio is about 1 / cond of the equilibrated matrix; several weak directions
    multiply: eigenvalues spread evenly over 1e6 give 1e-14 and are refused)."""
    g, ev, guards = _spd6_program()
    assert [gd.code for gd in guards] == ["SINGULAR_DYNAMICS"] * 3
    rng = np.random.default_rng(RNG_SEED)
    worst, counts = 0.0, {True: 0, False: 0}
    for k in range(100):
        S = _random_spd(rng, cond=10.0 ** rng.uniform(0, 6))
        D = np.diag(np.r_[np.ones(3), np.full(3, 10.0 ** rng.uniform(-3, 1))]) * 10.0 ** rng.uniform(-2, 2)
        S = D @ S @ D
        r = rng.normal(size=6)
        y, inv, gv = ev(S, r)
        c = np.linalg.cond(S)
        e = max(np.max(np.abs(y.ravel() - np.linalg.solve(S, r))) / np.max(np.abs(np.linalg.solve(S, r))),
                np.max(np.abs(inv - np.linalg.inv(S))) / np.max(np.abs(np.linalg.inv(S))))
        worst = max(worst, e / c)
        assert e <= 1e-13 * c, (k, e, c)
        val, scale = gv[-1]
        hadamard = np.linalg.det(S) / np.prod(np.diag(S))
        assert val / scale == pytest.approx(hadamard, rel=1e-6)
        passed = [abs(v) > TOL * s for v, s in gv]
        if passed[2]:
            assert passed[0] and passed[1]  # the block guards are implied (Fischer)
        if not 0.5 < hadamard / TOL < 2:
            assert passed[2] == (hadamard > TOL), (hadamard, gv)
        counts[passed[2]] += 1
    assert min(counts.values()) >= 10, counts  # both outcomes exercised
    print(f"spd6: max error / cond = {worst:.2g}")


def test_spd6_guards_trip_at_singular_matrices():
    """Rank-deficient PSD matrices trip the guard; so does S = [[I, b I], [b I, I]] with b -> 1,
    whose Schur complement (1 - b^2) I is perfectly conditioned -- the case a per-block guard
    would miss and the guard on det S / prod S_ii catches.  A constant force block (G G^T's
    n_c I_3) needs no guard of its own and gives constant entries of A^-1."""
    _, ev, _ = _spd6_program()
    rng = np.random.default_rng(RNG_SEED)
    for rank in (5, 3):
        V = rng.normal(size=(6, rank))
        gv = ev(V @ V.T, np.ones(6))[2]
        assert not all(abs(v) > TOL * s for v, s in gv), rank
    for b, ok in ((0.9, True), (0.999, True), (1 - 1e-5, False), (1 - 1e-12, False)):  # det S = (1 - b^2)^3
        S = np.block([[np.eye(3), b * np.eye(3)], [b * np.eye(3), np.eye(3)]])
        gv = ev(S, np.ones(6))[2]
        results = [abs(v) > TOL * s for v, s in gv]
        assert all(results) == ok, (b, gv)
        assert results[0] and results[1]  # the block guards alone would pass
    g, ev_c, guards = _spd6_program(constant_force_block=True)
    assert len(guards) == 2  # the Schur complement's and det S's
    S = _random_spd(rng)
    S[:3, :3] = 3 * np.eye(3)
    S[:3, 3:] *= 0.1
    S[3:, :3] *= 0.1
    S[3:, 3:] += np.eye(3)
    y = ev_c(S, np.arange(6.0))[0].ravel()
    close(y, np.linalg.solve(S, np.arange(6.0)), 1e-13)


def _assert_guards_emitted(graph, inputs, outputs):
    fn = Function("f", "", [], [("x", list(inputs), "")], [("y", sympy.Matrix(list(outputs)), "")])
    prog = build_program(type("Model", (), {"graph": graph})(), fn)
    defined = set()
    for st in prog.body:
        if hasattr(st, "sym"):
            defined.add(st.sym)
        else:
            assert st.guard.value in defined
            assert st.guard.scale.free_symbols <= defined | set(inputs), st.guard.what
    return prog


def test_spatial_guards_are_emitted_with_their_scales():
    """``build_program`` keeps every guard of the new linear algebra -- also the one on det S,
    which no output uses (``Graph.companions``) -- and computes every intermediate its scale
    needs before it (the Frobenius norms of ``inverse_3x3`` are used by nothing else)."""
    g = Graph()
    s = syms(" ".join(f"s{i}{j}" for i in range(6) for j in range(i, 6)))
    up = {(i, j): s.pop(0) for i in range(6) for j in range(i, 6)}
    ins = list(up.values())
    S = sympy.Matrix(6, 6, lambda i, j: up[min(i, j), max(i, j)])
    r = syms("r0 r1 r2 r3 r4 r5")
    y = linalg.spd6_solve(g, linalg.spd6_factor(g, S, "S", "SINGULAR_DYNAMICS", "det(S)"), sympy.Matrix(r), "y")
    assert len(_assert_guards_emitted(g, ins + r, y).guards) == 3
    g2 = Graph()
    a = syms(" ".join(f"a{i}" for i in range(9)))
    inv = linalg.inverse_3x3(g2, sympy.Matrix(3, 3, a), "A", "SINGULAR_JBAR", "det(A)")
    assert len(_assert_guards_emitted(g2, a, inv).guards) == 2


# == finger dynamics ==============================================================================
@pytest.fixture(scope="module")
def finger():
    return FingerModel(damping=(0.002, 0.003, 0.001))


def test_finger_mass_matrix_against_independent_numpy(finger):
    """M_i symmetric positive definite and equal to sum m Jv^T Jv + Jw^T R I R^T Jw computed from
    an independent forward kinematics (expm) with link Jacobians by central differences, at
    random q; the trigonometric reduction changes no value; fingers 1 and 2 (other base yaws)
    have the same M (it is invariant under the base pose)."""
    plain = FingerModel(damping=(0.002, 0.003, 0.001), reduce=False)
    other = FingerModel(damping=(0.002, 0.003, 0.001), i=2)
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(-1.5, 1.5, 3)
        M = finger(q, np.zeros(3))[0]
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        ref = numpy_mass_matrix(0, q)
        worst = max(worst, close(M, ref, 1e-8, scale=np.abs(ref).max()))
        close(plain(q, np.zeros(3))[0], M, 1e-14, scale=np.abs(M).max())
        close(other(q, np.zeros(3))[0], M, 1e-13, scale=np.abs(M).max())
        close(numpy_mass_matrix(2, q), ref, 1e-8, scale=np.abs(ref).max())
    print(f"M against the independent model: {worst:.2g} (relative to max |M|)")


def test_finger_potential_and_gravity_torque(finger):
    """V against the independent forward kinematics; the gravity torque -sum m Jv^T g equals
    dV/dq by central differences of V."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, 3)
        _, _, _, V, gq = finger(q, np.zeros(3))
        assert V == pytest.approx(numpy_potential(0, q), rel=1e-13)
        fd = [(finger(q + H * e, np.zeros(3))[3] - finger(q - H * e, np.zeros(3))[3]) / (2 * H) for e in np.eye(3)]
        close(gq, np.array(fd), 1e-7, scale=np.abs(gq).max())


def test_finger_bias_satisfies_euler_lagrange_by_differences_of_the_lagrangian(finger):
    """N = d/dt dL/dqdot - dL/dq + B qdot along q(t) = q + t qdot (qdd = 0), L = T - V, with
    dL/dqdot by central differences in qdot (exact for the quadratic L, any step), d/dt of it
    and dL/dq by central differences in t and q -- the whole N (Coriolis, centrifugal, gravity,
    damping) at random states."""
    rng = np.random.default_rng(RNG_SEED)

    def L(q, qd):
        _, _, T, V, _ = finger(q, qd)
        return T - V

    def dL_dqd(q, qd):
        return np.array([(L(q, qd + e) - L(q, qd - e)) / 2 for e in np.eye(3)])

    worst = 0.0
    for _ in range(10):
        q, qd = rng.uniform(-1.2, 1.2, 3), rng.uniform(-3, 3, 3)
        N = finger(q, qd)[1]
        ht = 1e-5
        ddt = (dL_dqd(q + ht * qd, qd) - dL_dqd(q - ht * qd, qd)) / (2 * ht)
        dq = np.array([(L(q + H * e, qd) - L(q - H * e, qd)) / (2 * H) for e in np.eye(3)])
        ref = ddt - dq + finger.D @ qd
        worst = max(worst, close(N, ref, 1e-6, scale=np.abs(ref).max()))
    print(f"N against Euler-Lagrange by differences: {worst:.2g} (relative to max |N|)")


def _rk4(f, y, dt, n):
    ys = [y]
    for _ in range(n):
        k1 = f(y)
        k2 = f(y + dt / 2 * k1)
        k3 = f(y + dt / 2 * k2)
        k4 = f(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ys.append(y)
    return np.array(ys)


@pytest.mark.parametrize("damped", [False, True])
def test_finger_energy_balance_under_gravity(damped):
    """M qdd + N = 0 (no torque) integrated by RK4 (dt = 1e-4 s, 0.25 s: the finger falls and
    swings under gravity, every joint moving): without damping T + V is conserved; with damping
    T + V + W is, W = integral of qdot^T B qdot dt (integrated alongside), i.e.
    d(T + V)/dt = -qdot^T B qdot.  Measured relative to the largest kinetic energy reached."""
    B = (2e-6, 2e-4, 1e-4) if damped else (0, 0, 0)
    m = FingerModel(damping=B)

    def f(y):
        q, qd = y[:3], y[3:6]
        return np.r_[qd, m.qdd(q, qd), qd @ m.D @ qd]

    y0 = np.r_[0.3, -0.4, 0.8, 2.0, -1.0, 3.0, 0.0]
    ys = _rk4(f, y0, 1e-4, 2500)
    E = np.array([m(y[:3], y[3:6])[2] + m(y[:3], y[3:6])[3] + y[6] for y in ys[::25]])
    T = np.array([m(y[:3], y[3:6])[2] for y in ys[::25]])
    drift = np.max(np.abs(E - E[0])) / T.max()
    assert np.ptp(ys[:, 1]) > 0.5 and np.ptp(ys[:, 2]) > 0.5 and np.ptp(ys[:, 0]) > 0.05  # a real motion
    if damped:
        assert ys[-1, 6] > 1e-3 * T.max()  # a real dissipation
    assert drift <= 1e-9, drift
    print(f"energy balance ({'damped' if damped else 'conservative'}): drift {drift:.2g} of max T; "
          f"dissipated {ys[-1, 6] / T.max():.3g} of max T")


# == object dynamics ==============================================================================
def _object_program(I_body):
    g = Graph()
    Q, w = syms("qw qx qy qz"), syms("wx wy wz")
    R = space.rotation_from_quaternion(g, Q, "o")
    I_w = sd.rotated_inertia(g, R, I_body, "Iw_o")
    M_o = sd.object_mass_matrix(Rat(1, 10), I_w)
    h_o = sd.object_bias(sd.gyroscopic_torque(g, w, I_w, "o"))
    F_g = sd.object_gravity_wrench(Rat(1, 10), GRAVITY)
    return h_o, lambdify_program(g, [Q, w], [M_o, h_o, F_g])


def test_object_mass_matrix_gyroscopic_term_and_gravity():
    """M_o = blockdiag(m I, R I R^T) with R from the quaternion (scipy); omega x I omega exactly
    zero for a sphere (no definitions at all), equal to numpy's cross product and nonzero for an
    ellipsoid's inertia; F_g = (m g, 0)."""
    m, (a, b, c) = 0.1, (0.04, 0.035, 0.03)
    I_ell = np.diag([m / 5 * (b * b + c * c), m / 5 * (a * a + c * c), m / 5 * (a * a + b * b)])
    h_sphere, ev_s = _object_program(sympy.eye(3) * Rat(2, 5) * Rat(1, 10) * Rat(35, 1000) ** 2)
    assert h_sphere == sympy.zeros(6, 1)
    _, ev_e = _object_program(sympy.Matrix(I_ell.tolist()))
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(10):
        R = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        Q, w = quat_wxyz(R) * rng.choice([-1, 1]), rng.uniform(-3, 3, 3)
        M_o, h_o, F_g = ev_e(Q, w)
        Iw = R @ I_ell @ R.T
        close(M_o, np.block([[m * np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), Iw]]), 1e-15)
        close(h_o.ravel(), np.r_[np.zeros(3), np.cross(w, Iw @ w)], 1e-15)
        assert np.linalg.norm(h_o) > 1e-3 * np.linalg.norm(Iw @ w) * np.linalg.norm(w)
        close(F_g.ravel(), np.r_[m * np.array(GRAVITY), np.zeros(3)], 1e-15)
        M_s, h_s, _ = ev_s(Q, w)
        assert np.array_equal(h_s, np.zeros((6, 1)))
        close(M_s[3:, 3:], 0.4 * m * 0.035**2 * np.eye(3), 1e-15)


# == the hand: consistent grasps, the closed loop ===================================================
BALL = dict(obj=surface.sphere(Rat(35, 1000)), abc=(0.035, 0.035, 0.035),
            inertia=sympy.eye(3) * Rat(2, 5) * Rat(1, 10) * Rat(35, 1000) ** 2,
            xi_o=[(np.pi / 2 + 2 * np.pi * i / 3, 0.0) for i in range(3)],
            q=[(0, -0.08, 1.0)] * 3, xi_f=[(0, 0.92)] * 3)
_A, _B, _C = Rat(4, 100), Rat(35, 1000), Rat(3, 100)
ELLIPSOID = dict(obj=surface.ellipsoid(_A, _B, _C), abc=(0.04, 0.035, 0.03),
                 inertia=sympy.diag(_B**2 + _C**2, _A**2 + _C**2, _A**2 + _B**2) / 50,
                 xi_o=[(np.pi / 2, 0.0), (3.69870, 0.0), (5.72608, 0.0)],
                 q=[(0, -0.08, 1.0), (0, -0.14, 1.05), (0, -0.14, 1.05)],
                 xi_f=[(0, 0.92), (0.155, 0.91), (-0.155, 0.91)])
NQ, NC = 9, 3
# the spatial state layout: p, Q, v, omega, q (9), qdot (9), xi_o (6), xi_f (6)  (sd.state_symbols)
I_P, I_Q, I_V, I_Q9, I_QD = slice(0, 3), slice(3, 7), slice(7, 10), slice(13, 22), slice(22, 31)


class HandModel:
    """The three-finger Salisbury-type hand holding an object: the control law and the plant in one
    Graph, lambdified; ``assemble`` builds consistent grasps."""

    def __init__(self, desc):
        t0 = time.perf_counter()
        g = Graph()
        st = sd.state_symbols(["f0", "f1", "f2"])
        ref = sd.reference_symbols()
        kp, kv, gf = syms("kp kv grasp_force")
        tau = syms(" ".join(f"tau_{k}" for k in range(NQ)))
        g.reserve(*(s.name for s in ref.vector() + [kp, kv, gf] + tau))
        h = sd.hand_terms(g, [salisbury_finger(i) for i in range(3)], desc["obj"], Rat(1, 10), desc["inertia"],
                          GRAVITY, st)
        f_N = sd.heuristic_internal_force(g, h.G, h.gram, h.inward, gf)
        law = sd.control_law(g, h, st, ref, kp, kv, f_N)
        plant = sd.forward_dynamics(g, h, tau)
        self.derive_seconds = time.perf_counter() - t0
        self.Gp = sd.grasp_pinv(g, h.G, h.gram)
        self.g, self.st, self.ref, self.h, self.law, self.plant = g, st, ref, h, law, plant
        self.params = [kp, kv, gf]
        S, P = st.vector(), self.params
        assert len(S) == 43
        self.geom = lambdify_program(g, [S], [h.residual, h.Jbar, h.G])
        self.rates = lambdify_program(g, [S], [h.xi_dot, h.Q_dot, h.Gdot, h.Jbardot, h.b])
        self.ctrl = lambdify_program(g, [S, ref.vector(), P], [law.tau, law.A, law.f_c, law.f_N, law.W, law.qdd_d,
                                                               h.M_o, h.h_o, h.F_g])
        self.fd = lambdify_program(g, [S, tau], [plant.Xdot, plant.qdd, plant.f_c])
        self.pinv = lambdify_program(g, [S], [self.Gp])
        self.desc = desc

    def assemble(self, rng, spread=1.0):
        """A consistent state: the object near p = (0, 0, 0.09) turned a little, contacts near the
        nominal xi_o; each finger's (q, xi_f) by Levenberg-Marquardt on its contact residual
        (spatial.contact_residual) to 1e-15; random (v, omega) and qdot_i = Jbar_i^-1 U_oi (v, omega)."""
        x = np.zeros(43)
        x[I_P] = np.array([0, 0, 0.09]) + spread * rng.uniform(-0.003, 0.003, 3)
        x[I_Q] = quat_wxyz(Rotation.from_rotvec(spread * rng.uniform(-0.1, 0.1, 3)).as_matrix())
        for i in range(NC):
            x[13 + 3 * i:16 + 3 * i] = self.desc["q"][i]
            x[31 + 2 * i:33 + 2 * i] = np.array(self.desc["xi_o"][i]) + spread * rng.uniform(-0.05, 0.05, 2)
            x[37 + 2 * i:39 + 2 * i] = self.desc["xi_f"][i]
        for i in range(NC):
            idx = np.r_[13 + 3 * i:16 + 3 * i, 37 + 2 * i:39 + 2 * i]

            def res(z, idx=idx, i=i):
                y = x.copy()
                y[idx] = z
                return self.geom(y)[0].ravel()[6 * i:6 * i + 6]

            sol = least_squares(res, x[idx], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
            x[idx] = sol.x
        res_all, Jbar, G = self.geom(x)
        assert np.max(np.abs(res_all)) <= 1e-13, res_all
        assert np.all(np.abs(x[I_Q9]) < 2.5)
        X = np.r_[rng.uniform(-0.02, 0.02, 3), rng.uniform(-2, 2, 3)]
        x[7:13] = X
        x[I_QD] = np.linalg.solve(Jbar, G.T @ X)
        return x

    def kinematic_rate(self, x, acc=None):
        """d(state)/dt of the positions (p, Q, q, xi) for the state's velocities; with acc =
        (Xdot, qdd) also of the velocities."""
        xi_dot, Q_dot, *_ = self.rates(x)
        d = np.zeros(43)
        d[I_P], d[I_Q], d[I_Q9], d[31:43] = x[I_V], Q_dot.ravel(), x[I_QD], xi_dot.ravel()
        if acc is not None:
            d[7:13], d[I_QD] = acc[0], acc[1]
        return d


def numpy_inward_normals(desc, x):
    """-R_o n_o at each contact, n_o parallel to (x/a^2, y/b^2, z/c^2) of the ellipsoid point."""
    abc, R = np.array(desc["abc"]), rot_of(x[I_Q])
    out = []
    for i in range(NC):
        u, v = x[31 + 2 * i:33 + 2 * i]
        c = abc * np.array([np.cos(u) * np.cos(v), np.sin(u) * np.cos(v), np.sin(v)])
        n = c / abc**2
        out.append(-R @ (n / np.linalg.norm(n)))
    return np.concatenate(out)


def numpy_commanded_acceleration(x, r, kp, kv):
    """(a, alpha) of ERRATA E8 from numpy: e_R = (R_d R^T - R R_d^T)^vee / 2."""
    R, Rd = rot_of(x[I_Q]), rot_of(r[3:7])
    e_R = np_vee(Rd @ R.T - R @ Rd.T) / 2
    a = r[13:16] + kv * (r[7:10] - x[7:10]) + kp * (r[0:3] - x[0:3])
    alpha = r[16:19] + kv * (r[10:13] - x[10:13]) + kp * e_R
    return np.r_[a, alpha]


def random_reference(rng, x):
    R = rot_of(x[I_Q]) @ Rotation.from_rotvec(rng.uniform(-0.2, 0.2, 3)).as_matrix()
    return np.r_[x[I_P] + rng.uniform(-0.005, 0.005, 3), quat_wxyz(R) * rng.choice([-1, 1]),
                 rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.1, 0.1, 3),
                 rng.uniform(-2, 2, 3)]


@pytest.fixture(scope="module", params=["ball", "ellipsoid"])
def hand(request):
    return HandModel(BALL if request.param == "ball" else ELLIPSOID)


def test_closed_loop_realises_the_commanded_object_acceleration(hand):
    """ERRATA E8 at consistent grasps: tau from the control law fed to the plant's forward
    dynamics gives v_dot = a and omega_dot = alpha and qdd = qdd_d; the plant's contact forces
    are the commanded ones and G f_c = M_o (a, alpha) + (0, omega x I omega) - (m g, 0); their
    internal part (I - G^+ G) f_c (numpy pinv) is f_N, and G f_N = 0; the explicit G^+ is numpy's
    pinv.  Random states, references
    (Q_d of either sign) and gains; the ellipsoid's gyroscopic term is exercised.  The commanded
    (a, alpha) and f_N themselves against numpy (geometric e_R; grasp_force (I - G^+ G) times the
    stacked inward normals of the ellipsoid formula), since v_dot = a holds for any a."""
    rng = np.random.default_rng(RNG_SEED)
    worst = {"acc": 0.0, "fc": 0.0, "wrench": 0.0, "fN": 0.0}
    for k in range(6):
        x = hand.assemble(rng)
        r = random_reference(rng, x)
        params = [rng.uniform(10, 40), rng.uniform(5, 15), rng.uniform(0.5, 3)]
        tau, A, f_c, f_N, W, qdd_d, M_o, h_o, F_g = hand.ctrl(x, r, params)
        Xdot, qdd, f_p = hand.fd(x, tau.ravel())
        G = hand.geom(x)[2]
        worst["acc"] = max(worst["acc"], close(Xdot, A, 1e-9), close(qdd, qdd_d, 1e-9, scale=np.abs(qdd_d).max()))
        worst["fc"] = max(worst["fc"], close(f_p, f_c, 1e-9))
        worst["wrench"] = max(worst["wrench"], close(G @ f_c.ravel(), (M_o @ A + h_o - F_g).ravel(), 1e-12),
                              close(W, M_o @ A + h_o - F_g, 1e-15))
        P = np.eye(9) - np.linalg.pinv(G) @ G
        close(hand.pinv(x)[0], np.linalg.pinv(G), 1e-12)  # the explicit G^+ (spd6_inverse)
        close(A.ravel(), numpy_commanded_acceleration(x, r, params[0], params[1]), 1e-12)
        close(f_N.ravel(), params[2] * P @ numpy_inward_normals(hand.desc, x), 1e-12)
        worst["fN"] = max(worst["fN"], close(P @ f_c.ravel(), f_N.ravel(), 1e-12),
                          close(G @ f_N.ravel(), np.zeros(6), 1e-13))
        assert np.linalg.norm(f_N) > 0.1 * params[2]
        if hand.desc is ELLIPSOID:  # without the gyroscopic term omega_dot would be off by I^-1 h_o
            assert np.linalg.norm(np.linalg.solve(M_o[3:, 3:], h_o[3:])) > 1e-3
        assert np.linalg.norm(A[3:]) > 0.1  # a real angular acceleration
    print("closed loop:", {k: f"{v:.2g}" for k, v in worst.items()})


def test_law_is_even_in_the_quaternions(hand):
    """Q and -Q (and Q_d and -Q_d) are the same rotation: the torques agree to rounding."""
    rng = np.random.default_rng(RNG_SEED + 1)
    x = hand.assemble(rng)
    r = random_reference(rng, x)
    x2, r2 = x.copy(), r.copy()
    x2[I_Q] *= -1
    r2[3:7] *= -1
    t1, t2 = hand.ctrl(x, r, [25, 10, 2])[0], hand.ctrl(x2, r2, [25, 10, 2])[0]
    close(t2, t1, 1e-12, scale=np.abs(t1).max())


def test_Gdot_and_Jbardot_along_the_rolling_motion(hand):
    """Gdot and J-bardot (Graph.rate through Q, q and the E7 contact rates) against central
    differences of G and J-bar along state + h (v, Q_dot, qdot, xi_dot); b = Gdot^T X - Jbardot qdot."""
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(4):
        x = hand.assemble(rng)
        _, _, Gdot, Jbardot, b = hand.rates(x)
        d = hand.kinematic_rate(x)
        _, Jp, Gp = hand.geom(x + H * d)
        _, Jm, Gm = hand.geom(x - H * d)
        worst = max(worst, close(Gdot, (Gp - Gm) / (2 * H), 1e-7, scale=np.abs(Gdot).max()),
                    close(Jbardot, (Jp - Jm) / (2 * H), 1e-7, scale=np.abs(Jbardot).max()))
        close(b.ravel(), Gdot.T @ x[7:13] - Jbardot @ x[I_QD], 1e-14)
    print(f"Gdot, Jbardot against differences along the motion: {worst:.2g}")


def test_plant_keeps_the_differentiated_rolling_constraint(hand):
    """Under arbitrary torques the plant's accelerations satisfy Jbar qdd + Jbardot qdot =
    G^T Xdot + Gdot^T X: along state + t (rates, accelerations) the velocity constraint
    Jbar qdot - G^T X stays zero to first order (central difference of it ~ 0), and the
    identity holds with the model's Gdot, Jbardot."""
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(4):
        x = hand.assemble(rng)
        tau = rng.uniform(-0.05, 0.05, NQ)
        Xdot, qdd, _ = hand.fd(x, tau)
        _, Jbar, G = hand.geom(x)
        _, _, Gdot, Jbardot, _ = hand.rates(x)
        scale = np.abs(G.T @ Xdot.ravel()).max()
        close(Jbar @ qdd.ravel() + Jbardot @ x[I_QD], G.T @ Xdot.ravel() + Gdot.T @ x[7:13], 1e-11, scale=scale)
        d = hand.kinematic_rate(x, (Xdot.ravel(), qdd.ravel()))

        def c(y):
            _, Jb, Gy = hand.geom(y)
            return Jb @ y[I_QD] - Gy.T @ y[7:13]

        fd = (c(x + H * d) - c(x - H * d)) / (2 * H)
        worst = max(worst, float(np.max(np.abs(fd)) / scale))
        assert np.max(np.abs(fd)) <= 1e-7 * scale, fd
    print(f"acceleration constraint by differences: {worst:.2g} (relative to |G^T Xdot|)")


def test_hand_guards_pass_at_the_grasp_and_are_emitted(hand):
    """Every guard of the hand (charts, rolling, J-bar, G G^T, dynamics) passes at consistent
    grasps; the control law's program (CSE'd by build_program) keeps all SINGULAR_JBAR and
    SINGULAR_GRASP guards; the J-bar blocks are well inside the condition limit."""
    guards = list(hand.g.guards.values())
    ev = lambdify_program(hand.g, [hand.st.vector()], [sympy.Matrix([[gd.value, gd.scale] for gd in guards])])
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(3):
        x = hand.assemble(rng)
        for gd, (val, scale) in zip(guards, ev(x)[0]):
            tol = TOL_JBAR if gd.code == "SINGULAR_JBAR" else TOL
            assert (val if gd.positive else abs(val)) > tol * scale, gd.what
        Jbar = hand.geom(x)[1]
        assert max(np.linalg.cond(Jbar[3 * i:3 * i + 3, 3 * i:3 * i + 3]) for i in range(3)) < 1e3
    fn = Function("control", "", [], [("state", hand.st.vector(), ""), ("ref", hand.ref.vector(), ""),
                                      ("params", hand.params, "")], [("tau", hand.law.tau, "")])
    prog = build_program(type("M", (), {"graph": hand.g})(), fn)
    codes = [gd.code for gd in prog.guards]
    assert codes.count("SINGULAR_JBAR") == 6 and codes.count("SINGULAR_GRASP") == 2, codes
    print(f"control law: {prog.ops} operations after CSE, {len(prog.guards)} guards; "
          f"derivation {hand.derive_seconds:.2f} s")
