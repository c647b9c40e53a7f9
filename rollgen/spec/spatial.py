"""Spatial hand specs (``space: 3``): a parsed YAML document -> a checked, symbolic
``SpatialHandSpec`` (docs/interface.md §7, specs/README.md "Spatial hands").

This is the spec stage only: the spatial model (CHS Sections 2-3 in R^3, ERRATA E7-E8) consumes
the dataclasses below.  The planar loader's machinery is reused, not copied: the parameters and
runtime parameters (``_read_parameters``), the scalar reader with its sign checks (``_Reader``),
the smoothness test of expressions (``_smooth``) and of the desired motion (``_check_motion``),
and the schema messages (``_validate_structure``).

Conventions (docs/interface.md §7.1):

- rotations from angles are URDF's roll-pitch-yaw, R = Rz(yaw) Ry(pitch) Rx(roll);
  quaternions are (w, x, y, z), Hamilton, scalar first;
- a ``Frame`` {xyz, rpy} is a fixed transform: a point p of the child frame is at
  xyz + R(rpy) p in the parent frame;
- a joint's frame is its ``origin`` in the previous link's frame (the first joint's: in the
  finger's base frame), moved by q about (revolute) or along (prismatic) its unit ``axis``,
  which is given in the joint frame; the joint's link (mass, centre of mass, inertia tensor
  about the centre of mass) is expressed in that frame; the fingertip frame is ``mount`` in the
  last link's frame;
- a surface is c(u, v) in its body frame with the outward unit normal
  n = (c_u x c_v) / |c_u x c_v|.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import sympy

from ..errors import SpecError
from .load import RESERVED, Param, SpecSizes, _check_motion, _read_parameters, _Reader, _smooth, _validate_structure
from .schema import SPATIAL_SCHEMA

SPACE = 3
JOINTS_PER_SPATIAL_FINGER = 3  # J-bar_i is 3 x n_i in space; the control law inverts it (ERRATA E8)
UNIT_TOL = 1e-6  # an axis or quaternion this close to unit length is normalised; farther is refused
TENSOR_TOL = 1e-12  # relative tolerance of the definiteness and triangle tests of an inertia tensor
NORMAL_TOL = 1e-9  # |c_u x c_v| <= NORMAL_TOL * size^2: the chart has no normal there
SURFACE_DERIVATIVES = 3  # c, its normal (1st), the rolling matrix (2nd, ERRATA E7) and its rate (3rd)
# Names a spatial spec's parameters may not take, besides the planar ones of load.py (x, y,
# theta, (q|qdot|tau)_*, C keywords, ...): u and v, the built-in surfaces' parameters, and the
# names of the spatial state and reference entries (z, roll, ... and their rates, the contact
# parameters u_o_<finger>, ...).  The spatial model may add the names its generated code uses.
SPATIAL_RESERVED = frozenset({"u", "v"})
SPATIAL_RESERVED_PATTERN = re.compile(r"^((z|roll|pitch|yaw)(dot|ddot)?(_d)?|[uv](dot)?_[of]_\w+)$")
TRAJECTORY_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


# -- rotations ---------------------------------------------------------------------------------

def rpy_matrix(roll, pitch, yaw) -> sympy.Matrix:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (URDF), symbolic or numeric entries."""
    cr, sr = sympy.cos(roll), sympy.sin(roll)
    cp, sp = sympy.cos(pitch), sympy.sin(pitch)
    cy, sy = sympy.cos(yaw), sympy.sin(yaw)
    rx = sympy.Matrix([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = sympy.Matrix([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = sympy.Matrix([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz * ry * rx


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll): q_z(yaw) q_y(pitch) q_x(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quaternion_matrix(w, x, y, z) -> sympy.Matrix:
    """The rotation matrix of a unit quaternion (w, x, y, z) (Hamilton, scalar first)."""
    return sympy.Matrix([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# -- the dataclasses the spatial model consumes ------------------------------------------------

Vec3 = tuple[sympy.Expr, sympy.Expr, sympy.Expr]


@dataclass(frozen=True)
class Surface:
    """A body boundary c(u, v) = (x, y, z) in its body frame; outward normal (c_u x c_v)/|...|."""

    kind: str  # sphere | ellipsoid | surface
    c: Vec3
    u: sympy.Symbol
    v: sympy.Symbol
    normal: Vec3 | None = None  # the outward unit normal in closed form, where the shape has one

    def point(self) -> sympy.Matrix:
        return sympy.Matrix(self.c)

    def tangents(self) -> tuple[sympy.Matrix, sympy.Matrix]:
        """(c_u, c_v)."""
        c = self.point()
        return c.diff(self.u), c.diff(self.v)

    def normal_direction(self) -> sympy.Matrix:
        """c_u x c_v: the outward normal times |c_u x c_v| (zero where the chart degenerates)."""
        cu, cv = self.tangents()
        return cu.cross(cv)


@dataclass(frozen=True)
class Frame:
    """A fixed transform {xyz, rpy}: a point p of the child frame is xyz + R p in the parent."""

    xyz: Vec3
    rpy: Vec3  # (roll, pitch, yaw); R = Rz(yaw) Ry(pitch) Rx(roll)

    def rotation(self) -> sympy.Matrix:
        return rpy_matrix(*self.rpy)

    def translation(self) -> sympy.Matrix:
        return sympy.Matrix(self.xyz)


@dataclass(frozen=True)
class Inertia:
    """An inertia tensor about a centre of mass; the entries of the symmetric matrix
    [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]] (URDF's convention: ixy = -sum m x y)."""

    ixx: sympy.Expr
    iyy: sympy.Expr
    izz: sympy.Expr
    ixy: sympy.Expr
    ixz: sympy.Expr
    iyz: sympy.Expr

    def matrix(self) -> sympy.Matrix:
        return sympy.Matrix([[self.ixx, self.ixy, self.ixz],
                             [self.ixy, self.iyy, self.iyz],
                             [self.ixz, self.iyz, self.izz]])


@dataclass(frozen=True)
class SpatialLink:
    mass: sympy.Expr
    com: Vec3  # centre of mass in the joint frame
    inertia: Inertia  # about the centre of mass, axes of the joint frame


@dataclass(frozen=True)
class SpatialJoint:
    kind: str  # revolute | prismatic
    origin: Frame  # joint frame in the previous link's frame (first joint: the finger's base frame) at q = 0
    axis: Vec3  # unit vector in the joint frame
    damping: sympy.Expr
    link: SpatialLink


@dataclass(frozen=True)
class SpatialFinger:
    name: str
    base: Frame  # the finger's base frame in the palm (base) frame
    joints: tuple[SpatialJoint, ...]  # exactly 3
    tip: Surface
    mount: Frame  # fingertip frame in the last link's frame
    start: dict  # {"xi_o": [u_o, v_o], "xi_f": [u_f, v_f], "q": [q1, q2, q3]} (floats)
    hold: tuple[str, ...]  # among u_o, v_o, u_f, v_f, q1, q2, q3


@dataclass
class SpatialHandSpec(SpecSizes):
    name: str
    description: str
    params: list[Param]  # runtime parameters, in params-vector order (load.ALWAYS_RUNTIME first)
    gravity: Vec3
    mu: sympy.Expr
    object_shape: Surface
    object_mass: sympy.Expr
    object_inertia: Inertia  # about the centre of mass, object frame
    fingers: list[SpatialFinger]
    trajectory: tuple[sympy.Expr, ...]  # (x, y, z, roll, pitch, yaw) in t
    duration: float
    t: sympy.Symbol
    initial_position: tuple[float, float, float]  # p of the centre of mass, base frame
    initial_quaternion: tuple[float, float, float, float]  # (w, x, y, z), unit
    initial_velocity: tuple[float, float, float]  # v, base frame
    initial_angular_velocity: tuple[float, float, float]  # omega, base frame
    sha256: str
    internal_force: str = "heuristic"
    source: str = ""
    defaults: dict = field(default_factory=dict)  # runtime symbol -> default value
    space: ClassVar[int] = SPACE

    def finger_mu(self, finger: SpatialFinger) -> sympy.Expr:
        """The friction coefficient of ``finger``'s contact (spatial fingers share the hand's)."""
        return self.mu


# -- reading -----------------------------------------------------------------------------------

def _frame(r: _Reader, doc: dict | None, path: str) -> Frame:
    doc = doc or {}
    return Frame(r.vec(doc.get("xyz"), f"{path}.xyz", (0, 0, 0)), r.vec(doc.get("rpy"), f"{path}.rpy", (0, 0, 0)))


def _unit(r: _Reader, vec: tuple, path: str, what: str) -> tuple:
    """``vec`` if it has unit length, divided by its length if that is within UNIT_TOL of 1
    (rounding of written decimals), refused otherwise."""
    values = [r.value(e, path) for e in vec]
    norm = math.sqrt(sum(x * x for x in values))
    if norm < 1e-12:
        raise SpecError(path, f"must be a unit {what}, got the zero vector")
    if abs(norm - 1) > UNIT_TOL:
        shown = ", ".join(f"{x:.6g}" for x in values)
        raise SpecError(path, f"must be a unit {what}: [{shown}] has length {norm:.6g} (rollgen does not "
                              f"rescale it; write exact values, e.g. [1/sqrt(2), 1/sqrt(2), 0])")
    if abs(norm - 1) > 1e-12:
        length = sympy.sqrt(sum(e * e for e in vec))
        vec = tuple(e / length for e in vec)
    return vec


def _inertia(r: _Reader, value, path: str, *, definite: bool) -> Inertia:
    """An inertia tensor: symmetric, positive definite (``definite``, the object) or
    semi-definite (a link, which may be massless), and physical (principal moments satisfy the
    triangle inequality I1 + I2 >= I3, as every mass distribution's do)."""
    if isinstance(value, dict):
        e = {k: r.checked(value.get(k, 0), f"{path}.{k}") for k in INERTIA_KEYS}
    else:
        m = [[r.checked(value[i][j], f"{path}[{i}][{j}]") for j in range(3)] for i in range(3)]
        for i, j in ((0, 1), (0, 2), (1, 2)):
            if sympy.simplify(m[i][j] - m[j][i]) != 0:
                raise SpecError(path, f"must be symmetric: [{i}][{j}] = {sympy.sstr(m[i][j])} but [{j}][{i}] = "
                                      f"{sympy.sstr(m[j][i])}")
        e = dict(ixx=m[0][0], iyy=m[1][1], izz=m[2][2], ixy=m[0][1], ixz=m[0][2], iyz=m[1][2])
    tensor = Inertia(**e)
    num = np.array([[r.value(x, path) for x in row] for row in tensor.matrix().tolist()], dtype=float)
    lam = np.linalg.eigvalsh(num)  # ascending
    scale = float(np.max(np.abs(lam)))
    shown = ", ".join(f"{x:.6g}" for x in lam)
    if definite and not lam[0] > TENSOR_TOL * scale:
        raise SpecError(path, f"must be positive definite (principal moments {shown} kg m^2)")
    if not definite and lam[0] < -TENSOR_TOL * scale:
        raise SpecError(path, f"must be positive semi-definite (principal moments {shown} kg m^2)")
    if lam[0] + lam[1] < lam[2] - TENSOR_TOL * scale:
        raise SpecError(path, f"is not the inertia of any body: its principal moments {shown} kg m^2 violate the "
                              f"triangle inequality ({lam[0]:.6g} + {lam[1]:.6g} < {lam[2]:.6g})")
    return tensor


def _surface(r: _Reader, doc: dict, path: str) -> Surface:
    (kind, body), = doc.items()
    if kind in ("sphere", "ellipsoid"):
        if kind == "sphere":
            a = b = c = r.checked(body["r"], f"{path}.sphere.r", positive=True)
        else:
            a, b, c = (r.checked(body[k], f"{path}.ellipsoid.{k}", positive=True) for k in ("a", "b", "c"))
        u, v = sympy.Symbol("u", real=True), sympy.Symbol("v", real=True)
        cu, su, cv, sv = sympy.cos(u), sympy.sin(u), sympy.cos(v), sympy.sin(v)
        normal = (cu * cv, su * cv, sv) if kind == "sphere" else None  # a sphere's n = c / r
        return Surface(kind, (a * cu * cv, b * su * cv, c * sv), u, v, normal)
    p = f"{path}.surface"
    names = body.get("parameters", ["u", "v"])
    for k, pname in enumerate(names):
        if pname in r.names or pname in RESERVED:
            raise SpecError(f"{p}.parameters[{k}]", f"'{pname}' clashes with another name")
    u, v = (sympy.Symbol(n, real=True) for n in names)
    extra = {names[0]: u, names[1]: v}
    c = tuple(r.expr(body[k], f"{p}.{k}", extra) for k in ("x", "y", "z"))
    for sym in (u, v):
        if not any(e.has(sym) for e in c):
            raise SpecError(p, f"x, y and z do not depend on the parameter '{sym}': the surface has no "
                               "normal anywhere (c_u x c_v = 0)")
    for k, e in zip(("x", "y", "z"), c):
        for sym in (u, v):
            _smooth(e, sym, SURFACE_DERIVATIVES, f"{p}.{k}",
                    "a surface needs three continuous derivatives (normal, rolling matrix and its rate)")
    return Surface("surface", c, u, v)


def _check_start_point(surface: Surface, xi, defaults: dict, *, body: str, shape_path: str, start_path: str):
    """At a contact's start parameters the surface must be finite, have a normal (c_u x c_v != 0:
    not a pole or fold of the chart) and, for a general surface, the normal must point away from
    the body frame's origin (c . n > 0), which is how a wrongly ordered parameter pair shows."""
    sub = dict(defaults)
    sub.update({surface.u: xi[0], surface.v: xi[1]})
    cu, cv = surface.tangents()
    exprs = list(surface.c) + list(cu) + list(cv)
    at = f"({surface.u}, {surface.v}) = ({xi[0]:.6g}, {xi[1]:.6g})"
    vals = []
    for e in exprs:
        try:
            z = complex(sympy.sympify(e).subs(sub).evalf())
        except (TypeError, ValueError):
            z = complex("nan")
        vals.append(z)
    if not all(math.isfinite(z.real) and abs(z.imag) <= 1e-12 * max(1.0, abs(z.real)) for z in vals):
        raise SpecError(start_path, f"the {body} surface ({shape_path}) is not finite at {at}")
    x = np.array([z.real for z in vals])
    c, c_u, c_v = x[0:3], x[3:6], x[6:9]
    n = np.cross(c_u, c_v)
    size = max(float(np.linalg.norm(c)), float(np.linalg.norm(c_u)), float(np.linalg.norm(c_v)))
    if not np.linalg.norm(n) > NORMAL_TOL * size * size:
        raise SpecError(start_path, f"the {body} surface ({shape_path}) has no normal at {at}: c_u x c_v = 0 (a pole "
                                    f"or fold of its parametrisation; a sphere's and an ellipsoid's are at "
                                    f"v = +-pi/2); start the contact elsewhere")
    if surface.kind == "surface":
        outward = float(c @ n) / float(np.linalg.norm(n))
        if not outward > NORMAL_TOL * size:
            where = ("its centre of mass (the object frame's origin)" if body == "object"
                     else "the fingertip frame's origin (which must lie inside the fingertip: place it with tip.mount)")
            raise SpecError(shape_path, f"the normal c_u x c_v at the start contact {at} does not point away from "
                                        f"{where}: c . n = {outward:.4g} <= 0, so it is not the outward normal -- "
                                        f"swap the parameters (parameters: [{surface.v}, {surface.u}], and the start "
                                        "values with them) or negate one of them")


def _finger(r: _Reader, doc: dict, path: str, obj: Surface) -> SpatialFinger:
    njoints = len(doc["joints"])
    if njoints != JOINTS_PER_SPATIAL_FINGER:
        raise SpecError(
            f"{path}.joints",
            f"finger '{doc['name']}' has {njoints} joint{'s' if njoints != 1 else ''}; a spatial finger "
            f"needs exactly {JOINTS_PER_SPATIAL_FINGER} so that its hand Jacobian J-bar_i is square (3 x 3) -- "
            "the control law inverts it",
        )
    joints = []
    for k, jd in enumerate(doc["joints"]):
        jp = f"{path}.joints[{k}]"
        ld, lp = jd["link"], f"{jp}.link"
        link = SpatialLink(
            mass=r.checked(ld["mass"], f"{lp}.mass", nonneg=True),
            com=r.vec(ld.get("com"), f"{lp}.com", (0, 0, 0)),
            inertia=_inertia(r, ld["inertia"], f"{lp}.inertia", definite=False),
        )
        axis = _unit(r, r.vec(jd["axis"], f"{jp}.axis", None), f"{jp}.axis", "vector (the joint axis)")
        joints.append(SpatialJoint(
            kind=jd["type"],
            origin=_frame(r, jd.get("origin"), f"{jp}.origin"),
            axis=axis,
            damping=r.checked(jd.get("damping"), f"{jp}.damping", nonneg=True, default=0),
            link=link,
        ))
    tip = doc["tip"]
    tip_path = f"{path}.tip.shape"
    tip_shape = _surface(r, tip["shape"], tip_path)
    st, sp = doc["start"], f"{path}.start"
    if len(st["q"]) != njoints:
        raise SpecError(f"{sp}.q", f"needs {njoints} values (one per joint), got {len(st['q'])}")

    def num(value, p):
        return r.value(r.expr(value, p), p)

    start = {
        "xi_o": [num(x, f"{sp}.xi_o[{k}]") for k, x in enumerate(st["xi_o"])],
        "xi_f": [num(x, f"{sp}.xi_f[{k}]") for k, x in enumerate(st["xi_f"])],
        "q": [num(x, f"{sp}.q[{k}]") for k, x in enumerate(st["q"])],
    }
    _check_start_point(obj, start["xi_o"], r.defaults, body="object", shape_path="object.shape" +
                       (".surface" if obj.kind == "surface" else ""), start_path=f"{sp}.xi_o")
    _check_start_point(tip_shape, start["xi_f"], r.defaults, body="fingertip", shape_path=tip_path +
                       (".surface" if tip_shape.kind == "surface" else ""), start_path=f"{sp}.xi_f")
    return SpatialFinger(
        name=doc["name"],
        base=_frame(r, doc.get("base"), f"{path}.base"),
        joints=tuple(joints),
        tip=tip_shape,
        mount=_frame(r, tip.get("mount"), f"{path}.tip.mount"),
        start=start,
        hold=tuple(st.get("hold", ())),
    )


def _initial(r: _Reader, doc: dict):
    pose, pp = doc["pose"], "initial.pose"

    def nums(values, p):
        return tuple(r.value(r.expr(x, f"{p}[{k}]"), f"{p}[{k}]") for k, x in enumerate(values))

    position = nums(pose["position"], f"{pp}.position")
    if "quaternion" in pose:
        qp = f"{pp}.quaternion"
        w = nums(pose["quaternion"], qp)
        norm = math.sqrt(sum(x * x for x in w))
        if norm < 1e-12:
            raise SpecError(qp, "must be a unit quaternion (w, x, y, z), got the zero vector")
        if abs(norm - 1) > UNIT_TOL:
            raise SpecError(qp, f"must be a unit quaternion (w, x, y, z): it has length {norm:.6g} (rollgen does not "
                                "rescale it)")
        quat = tuple(x / norm for x in w)
    else:
        quat = quaternion_from_rpy(*nums(pose.get("rpy", (0, 0, 0)), f"{pp}.rpy"))
    vel = doc.get("velocity", {})
    v = nums(vel.get("v", (0, 0, 0)), "initial.velocity.v")
    omega = nums(vel.get("omega", (0, 0, 0)), "initial.velocity.omega")
    return position, quat, v, omega


def load_spatial(doc: dict, text: str, source: str, overrides: dict | None) -> SpatialHandSpec:
    """Validate a parsed spatial spec document (``space: 3``). Raises SpecError naming the field."""
    overrides = dict(overrides or {})
    _validate_structure(doc, SPATIAL_SCHEMA)
    r, params, defaults = _read_parameters(doc, overrides, SPATIAL_RESERVED, SPATIAL_RESERVED_PATTERN)
    t = sympy.Symbol("t", real=True)

    od = doc["object"]
    obj = _surface(r, od["shape"], "object.shape")
    mass = r.checked(od["mass"], "object.mass", positive=True)
    inertia = _inertia(r, od["inertia"], "object.inertia", definite=True)
    fingers = [_finger(r, fd, f"fingers[{i}]", obj) for i, fd in enumerate(doc["fingers"])]
    seen = set()
    for i, f in enumerate(fingers):
        if f.name in seen:
            raise SpecError(f"fingers[{i}].name", f"duplicate finger name '{f.name}'")
        seen.add(f.name)

    tr = doc["trajectory"]
    traj = tuple(r.expr(tr[k], f"trajectory.{k}", {"t": t}) for k in TRAJECTORY_KEYS)
    duration = r.value(r.checked(tr["duration"], "trajectory.duration", positive=True), "trajectory.duration")
    for k, e in zip(TRAJECTORY_KEYS, traj):
        _check_motion(e, t, duration, defaults, f"trajectory.{k}")
    position, quat, v, omega = _initial(r, doc["initial"])
    return SpatialHandSpec(
        name=doc["name"],
        description=doc.get("description", ""),
        params=params,
        gravity=r.vec(doc.get("gravity"), "gravity", (0, 0, 0)),
        mu=r.checked(doc.get("mu"), "mu", positive=True, default=0.5),
        object_shape=obj,
        object_mass=mass,
        object_inertia=inertia,
        fingers=fingers,
        trajectory=traj,
        duration=duration,
        t=t,
        initial_position=position,
        initial_quaternion=quat,
        initial_velocity=v,
        initial_angular_velocity=omega,
        sha256=hashlib.sha256(text.encode()).hexdigest(),
        internal_force=doc.get("internal_force", "heuristic"),
        source=source,
        defaults=defaults,
    )
