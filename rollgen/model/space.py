"""SO(3) algebra for spatial hands: skew matrices, rotations, rigid frames, quaternion rates and
the geometric orientation error (CHS 2.1-2.3, ERRATA E8).

Conventions (fixed for spatial hands):

- A rotation R maps coordinates in a body frame to base-frame coordinates; a point with body
  coordinates c sits at p + R c in the base frame (CHS 2.1).
- Angular velocities omega are base-frame: R_dot = (omega x) R = hat(omega) R (CHS 2.3).
- Quaternions are Hamilton quaternions, scalar first, Q = (w, x, y, z); Q and -Q are the same
  rotation and every function here gives the same R for both.
- Angles in a hand description use URDF's roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll).

Everything is symbolic.  Functions that take a ``Graph`` stage their results as named
intermediates (``Graph.let``); the others return small expressions that the caller stages.
Joint rotations are built from the sine/cosine placeholders of ``Graph.sincos``, so each joint
angle's sine and cosine is computed once and no sin(q1 + q2) is formed; rotations of constant
angles (a joint origin's rpy) are exact SymPy constants.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import sympy

from .graph import Graph


def _vec(v) -> sympy.Matrix:
    m = v if isinstance(v, sympy.MatrixBase) else sympy.Matrix(list(v))
    return sympy.Matrix(m).reshape(len(m), 1)


def stage_matrix(g: Graph, name: str, m: sympy.Matrix) -> sympy.Matrix:
    """``Graph.let_matrix`` for entries that depend on a symbol; constant entries (a joint
    origin's rotation, exact zeros) stay inline as numbers instead of becoming definitions."""
    m = sympy.Matrix(m)

    def one(e, label):
        e = sympy.sympify(e)
        return g.let(label, e) if e.free_symbols else e

    if m.cols == 1:
        return sympy.Matrix([one(m[i], f"{name}_{i}") for i in range(m.rows)])
    return sympy.Matrix(m.rows, m.cols, lambda i, j: one(m[i, j], f"{name}_{i}_{j}"))


# -- so(3) ------------------------------------------------------------------------------------
def hat(w) -> sympy.Matrix:
    """The skew matrix (w x) of a 3-vector: hat(w) y = w x y (CHS 2.3).

    Input: w (3). Output: 3x3 skew-symmetric matrix.
    Example: hat((1, 2, 3)) = [[0, -3, 2], [3, 0, -1], [-2, 1, 0]]."""
    w = _vec(w)
    return sympy.Matrix([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def vee(S) -> sympy.Matrix:
    """The 3-vector of a skew matrix, the inverse of ``hat``: vee(hat(w)) = w.

    Input: S (3x3, skew-symmetric; only S[2,1], S[0,2], S[1,0] are read). Output: (3x1).
    Example: vee([[0, -3, 2], [3, 0, -1], [-2, 1, 0]]) = (1, 2, 3)."""
    S = sympy.Matrix(S)
    return sympy.Matrix([S[2, 1], S[0, 2], S[1, 0]])


def cross(a, b) -> sympy.Matrix:
    """a x b = hat(a) b (3x1).  Example: cross((1, 0, 0), (0, 1, 0)) = (0, 0, 1)."""
    return hat(a) * _vec(b)


# -- rotations --------------------------------------------------------------------------------
def quaternion_product(P, Q) -> sympy.Matrix:
    """Hamilton product P * Q of quaternions (scalar first):
    (p0, p) * (q0, q) = (p0 q0 - p . q, p0 q + q0 p + p x q).

    Inputs: P, Q (4). Output: (4x1).
    Example: (0, 1, 0, 0) * (0, 0, 1, 0) = (0, 0, 0, 1) (i j = k)."""
    P, Q = _vec(P), _vec(Q)
    p0, p, q0, q = P[0], P[1:4, 0], Q[0], Q[1:4, 0]
    return sympy.Matrix.vstack(sympy.Matrix([p0 * q0 - p.dot(q)]), q * p0 + p * q0 + cross(p, q))


_QUATERNION_PRODUCTS = ("ww", "xx", "yy", "zz", "xy", "xz", "yz", "wx", "wy", "wz")


def _quaternion_products(Q) -> dict[str, sympy.Expr]:
    w, x, y, z = _vec(Q)
    val = {"w": w, "x": x, "y": y, "z": z}
    return {k: val[k[0]] * val[k[1]] for k in _QUATERNION_PRODUCTS}


def _rotation_of_products(pr: dict) -> sympy.Matrix:
    return sympy.Matrix([
        [pr["ww"] + pr["xx"] - pr["yy"] - pr["zz"], 2 * (pr["xy"] - pr["wz"]), 2 * (pr["xz"] + pr["wy"])],
        [2 * (pr["xy"] + pr["wz"]), pr["ww"] - pr["xx"] + pr["yy"] - pr["zz"], 2 * (pr["yz"] - pr["wx"])],
        [2 * (pr["xz"] - pr["wy"]), 2 * (pr["yz"] + pr["wx"]), pr["ww"] - pr["xx"] - pr["yy"] + pr["zz"]]])


def quaternion_rotation_expr(Q) -> sympy.Matrix:
    """R(Q) for Q = (w, x, y, z) as the homogeneous quadratic form (no sin/cos):

        [[w2 + x2 - y2 - z2, 2(xy - wz),        2(xz + wy)],
         [2(xy + wz),        w2 - x2 + y2 - z2, 2(yz - wx)],
         [2(xz - wy),        2(yz + wx),        w2 - x2 - y2 + z2]]

    Exact for unit Q; even in Q (R(-Q) = R(Q) term by term); for any nonzero Q it is |Q|^2
    times the rotation of Q / |Q|.  Unstaged; ``rotation_from_quaternion`` stages it.
    Example: Q = (cos(phi/2), 0, 0, sin(phi/2)) gives Rz(phi)."""
    return _rotation_of_products(_quaternion_products(Q))


def rotation_from_quaternion(g: Graph, Q, name: str) -> sympy.Matrix:
    """R_o = R(Q): the rotation of a unit quaternion Q = (w, x, y, z) (scalar first), staged:
    the ten products w2, x2, ..., yz once, then the nine entries (``quaternion_rotation_expr``).

    Inputs: Q (4 symbols or expressions). Output: 3x3 matrix of Graph symbols, R(-Q) = R(Q).
    Example: Q = (1, 0, 0, 0) gives I; Q = (0, 1, 0, 0) gives diag(1, -1, -1)."""
    with g.stage(f"R_{name} from the unit quaternion (quadratic form, even in Q)"):
        pr = {k: g.let(f"Q{k}_{name}", e) for k, e in _quaternion_products(Q).items()}
        return stage_matrix(g, f"R_{name}", _rotation_of_products(pr))


def rpy_from_sincos(sr, cr, sp, cp, sy, cy) -> sympy.Matrix:
    """Rz(yaw) Ry(pitch) Rx(roll) written out from the sines and cosines of the three angles:

        [[cy cp, cy sp sr - sy cr, cy sp cr + sy sr],
         [sy cp, sy sp sr + cy cr, sy sp cr - cy sr],
         [-sp,   cp sr,            cp cr]]"""
    return sympy.Matrix([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr]])


def rotation_rpy(roll, pitch, yaw, g: Graph | None = None, name: str = "rpy") -> sympy.Matrix:
    """URDF roll-pitch-yaw rotation R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes x, then y, then z).

    Inputs: three angles.  Constants (the numbers of a hand description) give an exact SymPy
    constant matrix (exact trig of constants: cos(pi/6) = sqrt(3)/2); symbolic angles need ``g``
    and get their sine and cosine once through ``Graph.sincos``, the entries staged as
    ``R_<name>``.  Output: 3x3.
    Example: rotation_rpy(0, 0, pi/2) = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]."""
    angles = [sympy.sympify(a) for a in (roll, pitch, yaw)]
    if all(not a.free_symbols for a in angles):
        sc = [(sympy.sin(a), sympy.cos(a)) for a in angles]
        return rpy_from_sincos(*sc[0], *sc[1], *sc[2])
    if g is None:
        raise ValueError("rotation_rpy of symbolic angles needs a Graph (their sine/cosine placeholders)")
    with g.stage(f"R_{name} = Rz(yaw) Ry(pitch) Rx(roll)"):
        sc = []
        for label, a in zip(("roll", "pitch", "yaw"), angles):
            sc.append(g.sincos(f"{name}_{label}", a) if a.free_symbols else (sympy.sin(a), sympy.cos(a)))
        return stage_matrix(g, f"R_{name}", rpy_from_sincos(*sc[0], *sc[1], *sc[2]))


def unit_axis(axis) -> sympy.Matrix:
    """A constant axis as a unit 3-vector (exactly normalised when it is not already unit;
    (0, 1, 1) becomes (0, sqrt(2)/2, sqrt(2)/2)).  Example: unit_axis((0, 0, 2)) = (0, 0, 1)."""
    a = _vec(axis)
    if a.free_symbols:
        raise ValueError(f"a joint axis must be a constant vector (got {list(a)})")
    n2 = a.dot(a)
    if n2 == 0:
        raise ValueError("a joint axis must be nonzero")
    return a if n2 == 1 else a / sympy.sqrt(n2)


def rotation_about_axis(axis, s, c) -> sympy.Matrix:
    """Rotation by an angle q about a constant unit axis a, from the placeholders s = sin q and
    c = cos q (Rodrigues): R = I + s hat(a) + (1 - c) hat(a)^2.  Entries are linear in s and c
    with constant coefficients (unstaged: the caller stages them with the chain).

    Inputs: axis (3, constant, unit), s, c. Output: 3x3.
    Example: axis (0, 0, 1) gives [[c, -s, 0], [s, c, 0], [0, 0, 1]]; axis (0, 1, 0) gives
    [[c, 0, s], [0, 1, 0], [-s, 0, c]]."""
    a = unit_axis(axis)
    A = hat(a)
    R = sympy.eye(3) + s * A + (1 - c) * (A * A)
    return R.applyfunc(sympy.expand)


# -- rigid frames -----------------------------------------------------------------------------
@dataclass(frozen=True)
class RigidFrame:
    """A frame (R, p): rotation R (3x3, frame -> base coordinates) and origin p (3x1), base
    frame.  A point with frame coordinates c is at p + R c (CHS 2.1)."""

    R: sympy.Matrix
    p: sympy.Matrix

    def point(self, local) -> sympy.Matrix:
        """p + R local (unstaged)."""
        return self.p + self.R * _vec(local)

    def vector(self, local) -> sympy.Matrix:
        """R local (unstaged): a frame vector in base-frame orientation."""
        return self.R * _vec(local)


def identity_frame() -> RigidFrame:
    """The base frame itself: (I, 0)."""
    return RigidFrame(sympy.eye(3), sympy.zeros(3, 1))


def frame_from_xyz_rpy(xyz, rpy, g: Graph | None = None, name: str = "origin") -> RigidFrame:
    """The fixed transform of a URDF origin: translation xyz, rotation rpy = (roll, pitch, yaw)
    (``rotation_rpy``: exact constants for numbers; angles with symbols, e.g. a runtime
    parameter, need ``g``).  Example: xyz (0, 0, 0.06), rpy (0, 0, 0) is (I, (0, 0, 0.06))."""
    return RigidFrame(rotation_rpy(*list(rpy), g=g, name=name), _vec(xyz))


def compose(g: Graph, A: RigidFrame, B: RigidFrame, name: str) -> RigidFrame:
    """A B: the frame B given relative to A, in base coordinates: (R_A R_B, p_A + R_A p_B),
    staged as ``R_<name>``, ``p_<name>`` (constant and identity parts add no definitions).

    Example: A = (Rz(90 deg), 0), B = (I, (1, 0, 0)) gives (Rz(90 deg), (0, 1, 0))."""
    R = stage_matrix(g, f"R_{name}", A.R * B.R)
    p = stage_matrix(g, f"p_{name}", A.p + A.R * B.p)
    return RigidFrame(R, p)


def transform_point(g: Graph, F: RigidFrame, local, name: str) -> sympy.Matrix:
    """p + R local, staged (CHS 2.1).  Example: F = (I, (1, 2, 3)), local (1, 0, 0) -> (2, 2, 3)."""
    return stage_matrix(g, name, F.point(local))


def rotate_vector(g: Graph, R: sympy.Matrix, local, name: str) -> sympy.Matrix:
    """R local, staged: a body vector (a contact point R c from the body origin, a normal) in
    base-frame orientation.  Example: R = Rz(90 deg), local (1, 0, 0) -> (0, 1, 0)."""
    return stage_matrix(g, name, R * _vec(local))


# -- rates and errors -------------------------------------------------------------------------
def quaternion_rate(g: Graph, Q, omega, name: str) -> sympy.Matrix:
    """Q_dot = 1/2 (0, omega) * Q for the base-frame angular velocity omega, so that R(Q)_dot
    = hat(omega) R(Q) (CHS 2.3):

        w_dot = -(omega . (x, y, z)) / 2,   (x, y, z)_dot = (w omega + omega x (x, y, z)) / 2.

    Inputs: Q (4), omega (3). Output: 4x1 staged as ``Qdot_<name>``; Q_dot(-Q) = -Q_dot(Q).
    Example: Q = (1, 0, 0, 0), omega = (0, 0, 2) gives (0, 0, 0, 1)."""
    with g.stage(f"quaternion rate Qdot_{name} = (0, omega) * Q / 2 (CHS 2.3)"):
        prod = quaternion_product(sympy.Matrix([0, *_vec(omega)]), _vec(Q))
        return stage_matrix(g, f"Qdot_{name}", prod / 2)


def orientation_error(g: Graph, R_d: sympy.Matrix, R: sympy.Matrix, name: str) -> sympy.Matrix:
    """The geometric orientation error e_R = 1/2 (R_d R^T - R R_d^T)^vee (ERRATA E8), base
    frame: sin(phi) times the unit axis of the rotation R_d R^T by the angle phi (polynomial in
    the entries, no acos).  Only the six off-diagonal entries of E = R_d R^T are formed
    (R R_d^T = E^T), each once.

    Inputs: R_d, R (3x3). Output: 3x1 staged as ``eR_<name>``.
    Example: R = I, R_d = Rz(phi) gives e_R = (0, 0, sin phi)."""
    with g.stage(f"orientation error eR_{name} = (R_d R^T - R R_d^T)^vee / 2 (ERRATA E8)"):
        E = {}
        for i, j in ((2, 1), (1, 2), (0, 2), (2, 0), (1, 0), (0, 1)):
            E[i, j] = g.let(f"E_{name}_{i}_{j}", (R_d[i, :] * R[j, :].T)[0])
        e = sympy.Matrix([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / 2
        return stage_matrix(g, f"eR_{name}", e)


def orientation_error_of_quaternions(g: Graph, Q_d, Q, name: str) -> sympy.Matrix:
    """The same geometric orientation error e_R = 1/2 (R_d R^T - R R_d^T)^vee (ERRATA E8) from the
    unit quaternions directly: with the error quaternion Q_e = Q_d * conj(Q) = (w_e, v_e),

        w_e = w_d w + v_d . v,   v_e = w v_d - w_d v - v_d x v,   e_R = 2 w_e v_e

    (R(Q_e) = R_d R^T and R(Q_e) - R(Q_e)^T = 4 w_e hat(v_e)); even in Q and in Q_d, about half the
    operations of forming R_d and the six products of ``orientation_error``.
    Inputs: Q_d, Q (4 each, unit, scalar first). Output: 3x1 staged as ``eR_<name>``.
    Example: Q = (1, 0, 0, 0), Q_d = (cos phi/2, 0, 0, sin phi/2) gives (0, 0, sin phi)."""
    with g.stage(f"orientation error eR_{name} = 2 w_e v_e, Q_e = Q_d conj(Q) (= (R_d R^T - R R_d^T)^vee / 2, "
                 "ERRATA E8)"):
        wd, vd = Q_d[0], as_vector(Q_d[1:])
        w, v = Q[0], as_vector(Q[1:])
        w_e = g.let(f"we_{name}", wd * w + vd.dot(v))
        v_e = stage_matrix(g, f"ve_{name}", w * vd - wd * v - cross(vd, v))
        return stage_matrix(g, f"eR_{name}", 2 * w_e * v_e)


def as_vector(v: Sequence) -> sympy.Matrix:
    """A sequence of expressions as a column matrix (public form of the internal helper)."""
    return _vec(v)
