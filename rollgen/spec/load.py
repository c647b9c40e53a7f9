"""Load and validate a hand spec: YAML text -> a checked, symbolic ``HandSpec``.

Structure is checked against the JSON Schema (``schema.py``); each schema error is reported as
one line naming the field.  Then every scalar is parsed with the safe expression parser and the
physical checks a schema cannot state are made (masses > 0, 2 joints per planar finger, ...).
A spec with ``space: 3`` is a spatial hand: ``load_spec_text`` hands it to ``spatial.py``, which
reuses this module's machinery (parameters, ``_Reader``, ``_smooth``, ``_check_motion``) and
returns a ``SpatialHandSpec``.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import jsonschema
import sympy
import yaml

from ..errors import SpecError
from .expr import FUNCTIONS, parse_expr, scalar
from .schema import HOLD_PATTERN, PLANAR_SCHEMA, SPACES, SPATIAL_HOLD_PATTERN, SPEC_VERSION

if TYPE_CHECKING:
    from .spatial import SpatialHandSpec

ALWAYS_RUNTIME = {"kp": 25, "kv": 10, "grasp_force": 2, "mu_margin": 0.05, "f_min": 0.1}
# names the generated C uses for itself: C99 keywords, libm, the functions' arguments and locals
C_RESERVED = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum", "extern",
    "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return", "short", "signed",
    "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void", "volatile", "while", "real",
    "state", "ref", "params", "tau", "acc", "fc", "xi_dot", "G", "Jbar", "fN", "out", "frames", "res", "status",
    "input_probe", "output_probe", "isfinite", "fabs", "fabsf", "sqrt", "sqrtf", "sin", "sinf", "cos", "cosf",
    "acos", "acosf", "fmax", "fmaxf", "fmin", "fminf", "pow", "powf", "exp", "log", "tan",
    "x", "y", "theta", "xdot", "ydot", "thetadot", "x_d", "y_d", "theta_d", "xdot_d", "ydot_d", "thetadot_d",
    "xddot_d", "yddot_d", "thetaddot_d",
}
# object-like macros of <math.h> (C99, glibc, newlib) a local variable of that name would collide with
C_MACROS = {"NAN", "INFINITY", "HUGE_VAL", "HUGE_VALF", "HUGE_VALL", "MATH_ERRNO", "MATH_ERREXCEPT",
            "math_errhandling", "errno", "DOMAIN", "SING", "OVERFLOW", "UNDERFLOW", "TLOSS", "PLOSS",
            "MAXFLOAT", "X_TLOSS", "NULL", "EOF", "EDOM", "ERANGE"}
C_MACRO_PATTERN = re.compile(r"^(M_\w+|FP_\w+|FLT_\w+|DBL_\w+|LDBL_\w+|_\w*|__\w+|SIM_\w+)$")
C_RESERVED_PATTERN = re.compile(r"^(w\d+|sc\d+_[sc]|qp\d+_\w+|(q|qdot|tau)_\w+|xi_[of]_\w+)$")
RESERVED = {"t", "s", "pi", *FUNCTIONS, *ALWAYS_RUNTIME}  # s: the circle's and ellipse's curve parameter
JOINTS_PER_FINGER = 2  # J-bar_i is 2 x n_i in the plane; the control law inverts it (CHS 4.10)


@dataclass(frozen=True)
class Shape:
    """A boundary curve c(s) = (x(s), y(s)) in its body frame, counter-clockwise."""

    kind: str  # circle | ellipse | curve
    x: sympy.Expr
    y: sympy.Expr
    s: sympy.Symbol  # the curve parameter symbol used in x, y


@dataclass(frozen=True)
class Link:
    length: sympy.Expr
    mass: sympy.Expr
    com: tuple[sympy.Expr, sympy.Expr]
    inertia: sympy.Expr


@dataclass(frozen=True)
class Joint:
    kind: str  # revolute | prismatic
    axis: tuple[sympy.Expr, sympy.Expr]  # prismatic: unit direction in the joint frame (after origin)
    damping: sympy.Expr
    link: Link
    # the joint frame at q = 0 relative to the previous link's end (the first joint's: the base frame)
    origin_position: tuple[sympy.Expr, sympy.Expr] = (sympy.Integer(0), sympy.Integer(0))
    origin_angle: sympy.Expr = sympy.Integer(0)


@dataclass(frozen=True)
class Finger:
    name: str
    base_position: tuple[sympy.Expr, sympy.Expr]
    base_angle: sympy.Expr
    joints: tuple[Joint, ...]
    tip: Shape
    mount_position: tuple[sympy.Expr, sympy.Expr]
    mount_angle: sympy.Expr
    start: dict  # {"xi_o": float, "xi_f": float, "q": [float...]}
    hold: tuple[str, ...]
    mu: sympy.Expr | None = None  # this contact's friction coefficient; None: the hand's ``mu``
    tip_body: Link | None = None  # the fingertip's mass, com (fingertip frame) and inertia about it


@dataclass(frozen=True)
class Param:
    name: str
    symbol: sympy.Symbol
    default: float


class SpecSizes:
    """What planar and spatial specs share: sizes and numeric values at the defaults."""

    fingers: list
    defaults: dict

    @property
    def nc(self) -> int:
        return len(self.fingers)

    @property
    def nq(self) -> int:
        return sum(len(f.joints) for f in self.fingers)

    def numeric(self, expr) -> float:
        """The value of an expression with runtime parameters at their defaults."""
        return float(sympy.sympify(expr).subs(self.defaults))


@dataclass
class HandSpec(SpecSizes):
    name: str
    description: str
    params: list[Param]  # runtime parameters, in params-vector order
    gravity: tuple[sympy.Expr, sympy.Expr]
    mu: sympy.Expr
    object_shape: Shape
    object_mass: sympy.Expr
    object_inertia: sympy.Expr
    fingers: list[Finger]
    trajectory: tuple[sympy.Expr, sympy.Expr, sympy.Expr]  # in t
    duration: float
    t: sympy.Symbol
    initial_pose: tuple[float, float, float]
    initial_velocity: tuple[float, float, float]
    sha256: str
    internal_force: str = "heuristic"
    source: str = ""
    defaults: dict = field(default_factory=dict)  # runtime symbol -> default value
    # where the centre of mass sits in the coordinates the spec gives the shape in;
    # ``object_shape`` is already the boundary relative to it (``about_centre_of_mass``)
    object_com: tuple[sympy.Expr, sympy.Expr] = (sympy.Integer(0), sympy.Integer(0))
    space: ClassVar[int] = 2  # a planar hand (SpatialHandSpec.space is 3)

    def finger_mu(self, finger: Finger) -> sympy.Expr:
        """The friction coefficient of ``finger``'s contact: its own ``mu``, else the hand's."""
        return self.mu if finger.mu is None else finger.mu


def _fmt_path(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _schema_message(err: jsonschema.ValidationError) -> tuple[str, str]:
    path = _fmt_path(err.absolute_path)
    v, inst, sch = err.validator, err.instance, err.schema
    if v == "required":
        missing = [k for k in sch["required"] if k not in inst]
        return path, f"missing key '{missing[0]}'"
    if v == "additionalProperties":
        known = sch.get("properties", {})
        extra = sorted(k for k in inst if k not in known)
        hint = f" (known keys: {', '.join(known)})" if known else ""
        return path, f"unknown key '{extra[0]}'{hint}"
    if v in ("maxProperties", "minProperties") and "circle" in sch.get("properties", {}):
        return path, "give exactly one shape: circle, ellipse or curve"
    if v in ("maxProperties", "minProperties") and "sphere" in sch.get("properties", {}):
        return path, "give exactly one surface: sphere, ellipsoid or surface"
    if v == "not" and "quaternion" in sch.get("properties", {}):
        return path, "give the orientation as rpy or as quaternion, not both"
    if v == "const" and err.absolute_path and list(err.absolute_path) == ["rollgen"]:
        return path, f"unsupported spec version {inst!r} (this rollgen reads version {SPEC_VERSION})"
    if v == "oneOf" and sch.get("description", "").startswith("a number"):
        return path, f"expected a number or an expression string, got {type(inst).__name__}"
    if v == "oneOf":
        return path, f"expected a number, an expression string or an [x, y] pair, got {type(inst).__name__}"
    if v == "type" and sch["type"] == ["object", "array"] and "ixx" in sch.get("properties", {}):
        return path, (f"expected an inertia tensor {{ixx, iyy, izz, ixy, ixz, iyz}} or a 3 x 3 matrix, "
                      f"got {type(inst).__name__}")
    if v == "type":
        return path, f"expected {sch['type']}, got {type(inst).__name__}"
    if v == "enum":
        return path, f"must be one of {', '.join(map(str, sch['enum']))}, got {inst!r}"
    if v == "minItems":
        if sch["minItems"] == 1:
            return path, "must not be empty"
        return path, f"needs {sch['minItems']} items, got {len(inst)}"
    if v == "maxItems":
        return path, f"takes at most {sch['maxItems']} items, got {len(inst)}"
    if v == "pattern" and sch["pattern"] == HOLD_PATTERN:
        return path, f"{inst!r} is not a variable of the finger: hold names xi_o, xi_f, q1, q2, ..."
    if v == "pattern" and sch["pattern"] == SPATIAL_HOLD_PATTERN:
        return path, f"{inst!r} is not a variable of the finger: hold names u_o, v_o, u_f, v_f, q1, q2, q3"
    if v == "pattern":
        return path, f"{inst!r} is not a valid name (a letter, then letters, digits or _)"
    if v == "uniqueItems":
        return path, "items must be unique"
    return path, err.message


def _validate_structure(doc, schema: dict = PLANAR_SCHEMA) -> None:
    if not isinstance(doc, dict):
        raise SpecError("", "a spec must be a YAML mapping at the top level")
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(doc), key=lambda e: (len(list(e.absolute_path)), e.path))
    if errors:
        raise SpecError(*_schema_message(errors[0]))


class _Reader:
    """Parses scalars of one spec with its parameter names and checks their signs."""

    def __init__(self, names: dict, defaults: dict):
        self.names = names
        self.defaults = defaults

    def expr(self, value, path, extra=None):
        names = dict(self.names)
        if extra:
            names.update(extra)
        return scalar(value, names, path)

    def value(self, expr, path) -> float:
        try:
            v = complex(sympy.sympify(expr).subs(self.defaults).evalf())
        except (TypeError, ValueError):
            raise SpecError(path, "must evaluate to a number") from None
        if abs(v.imag) > 1e-12 or not math.isfinite(v.real):
            raise SpecError(path, "must evaluate to a finite real number")
        return v.real

    def checked(self, value, path, *, positive=False, nonneg=False, default=None):
        if value is None:
            value = default
        e = self.expr(value, path)
        v = self.value(e, path)
        if positive and not v > 0:
            raise SpecError(path, f"must be > 0 (got {v:g})")
        if nonneg and not v >= 0:
            raise SpecError(path, f"must be >= 0 (got {v:g})")
        return e

    def vec2(self, value, path, default=(0, 0)):
        return self.vec(value, path, default)

    def vec(self, value, path, default):
        """A vector of checked scalars (its length is the schema's business)."""
        value = default if value is None else value
        return tuple(self.checked(c, f"{path}[{k}]") for k, c in enumerate(value))


def _shape(r: _Reader, doc: dict, path: str) -> Shape:
    (kind, body), = doc.items()
    if kind == "circle":
        rad = r.checked(body["r"], f"{path}.circle.r", positive=True)
        s = sympy.Symbol("s", real=True)
        return Shape("circle", rad * sympy.cos(s), rad * sympy.sin(s), s)
    if kind == "ellipse":
        a = r.checked(body["a"], f"{path}.ellipse.a", positive=True)
        b = r.checked(body["b"], f"{path}.ellipse.b", positive=True)
        s = sympy.Symbol("s", real=True)
        return Shape("ellipse", a * sympy.cos(s), b * sympy.sin(s), s)
    pname = body.get("parameter", "s")
    if pname in r.names or pname in RESERVED:
        raise SpecError(f"{path}.curve.parameter", f"'{pname}' clashes with another name")
    s = sympy.Symbol(pname, real=True)
    x = r.expr(body["x"], f"{path}.curve.x", {pname: s})
    y = r.expr(body["y"], f"{path}.curve.y", {pname: s})
    if not (x.has(s) or y.has(s)):
        raise SpecError(f"{path}.curve", f"x and y do not depend on the parameter '{pname}'")
    for k, e in (("x", x), ("y", y)):
        _smooth(e, s, 3, f"{path}.curve.{k}", "a boundary curve needs three continuous derivatives "
                                              "(curvature and its rate)")
    shape = Shape("curve", x, y, s)
    check_boundary(shape, r.defaults, f"{path}.curve")
    return shape


CURVE_SAMPLES = 720


def check_boundary(shape: Shape, defaults: dict, path: str) -> None:
    """A body boundary must be a closed, regular, counter-clockwise curve over s in [0, 2 pi]:
    c(0) = c(2 pi), c'(s) != 0, and positive signed area (1/2) \u222e (x y' - y x') ds, so that
    n = (y', -x') / |c'| is the outward normal (docs/interface.md \u00a71).  Checked on 720
    samples with the parameters at their defaults."""
    import numpy as np

    sub = {k: v for k, v in defaults.items()}
    x, y = shape.x.subs(sub), shape.y.subs(sub)
    fx = sympy.lambdify(shape.s, [x, y, x.diff(shape.s), y.diff(shape.s)], "numpy")
    u = np.linspace(0.0, 2 * np.pi, CURVE_SAMPLES + 1)
    with np.errstate(all="ignore"):
        vals = [np.broadcast_to(np.asarray(v, dtype=float), u.shape) for v in fx(u)]
    X, Y, dX, dY = vals
    if not all(np.all(np.isfinite(v)) for v in vals):
        k = int(np.argmin(np.all([np.isfinite(v) for v in vals], axis=0)))
        raise SpecError(path, f"the curve is not finite at {shape.s} = {u[k]:.4g}")
    size = float(np.max(np.hypot(X, Y))) or 1.0
    if np.hypot(X[-1] - X[0], Y[-1] - Y[0]) > 1e-9 * size:
        raise SpecError(path, f"the curve is not closed: c(0) = ({X[0]:.4g}, {Y[0]:.4g}) but c(2 pi) = "
                              f"({X[-1]:.4g}, {Y[-1]:.4g}); a body boundary runs once around as "
                              f"{shape.s} goes from 0 to 2 pi")
    speed = np.hypot(dX, dY)
    if np.min(speed) <= 1e-9 * size:
        k = int(np.argmin(speed))
        raise SpecError(path, f"the curve is not regular at {shape.s} = {u[k]:.4g} (c' = 0): its normal "
                              "and curvature are undefined there")
    area = 0.5 * float(np.mean((X * dY - Y * dX)[:-1])) * 2 * np.pi
    turns = int(np.round((np.unwrap(np.arctan2(dY, dX))[-1] - np.arctan2(dY[0], dX[0])) / (2 * np.pi)))
    if turns not in (1, -1):
        raise SpecError(path, f"the curve's tangent turns {turns} times around as {shape.s} goes from 0 to 2 pi; "
                              "a body boundary is a simple closed curve run once around counter-clockwise "
                              "(turning number 1) -- a curve that runs around twice, loops inside itself or "
                              "crosses itself is not the boundary of a body")
    if not area > 0 or turns != 1:
        raise SpecError(path, f"the curve runs clockwise (signed area {area:.4g} < 0): a boundary must "
                              "run counter-clockwise so that (y', -x') is its outward normal -- reverse the "
                              f"parameter (replace {shape.s} by -{shape.s}) or swap the sign of y")


_NOT_SMOOTH = (sympy.DiracDelta, sympy.Heaviside, sympy.sign, sympy.Derivative, sympy.Subs)


def _smooth(expr, var, order: int, path: str, why: str) -> None:
    """Refuse an expression whose first ``order`` derivatives in ``var`` are not smooth
    expressions (abs of a function that crosses zero has a kink: its derivative is a sign, its
    second a DiracDelta, which no generated code can evaluate)."""
    d = expr
    for k in range(1, order + 1):
        d = d.diff(var)
        bad = d.atoms(*_NOT_SMOOTH)
        if bad:
            culprit = next(iter(expr.atoms(sympy.Abs)), None)
            hint = f" ({sympy.sstr(culprit)} has a kink where its argument is 0)" if culprit is not None else ""
            raise SpecError(path, f"not differentiable enough: its derivative of order {k} contains "
                                  f"{sympy.sstr(next(iter(bad)))}{hint}; {why}")


def about_centre_of_mass(shape: Shape, com) -> Shape:
    """The boundary in the object frame, whose origin is the centre of mass (docs/interface.md
    §1.1, CONVENTIONS §1): c(s) - com, with ``com`` where the centre of mass sits in the
    coordinates the shape is given in.  The state's X stays the centre of mass's pose, so G's
    moment rows (CHS 3.1) are moment arms about it; com = 0 returns the shape unchanged."""
    if all(sympy.sympify(v) == 0 for v in com):
        return shape
    return Shape(shape.kind, shape.x - com[0], shape.y - com[1], shape.s)


def check_centre_of_mass(shape: Shape, com, defaults: dict, path: str) -> None:
    """A rigid body's centre of mass lies in the convex hull of the body: inside the convex hull
    of its boundary (checked on 720 samples with the parameters at their defaults)."""
    import numpy as np
    from scipy.spatial import ConvexHull

    fx = sympy.lambdify(shape.s, [shape.x.subs(defaults), shape.y.subs(defaults)], "numpy")
    u = np.linspace(0.0, 2 * np.pi, CURVE_SAMPLES, endpoint=False)
    pts = np.column_stack([np.broadcast_to(np.asarray(v, dtype=float), u.shape) for v in fx(u)])
    c = np.array([float(sympy.sympify(v).subs(defaults)) for v in com])
    hull = ConvexHull(pts)
    size = float(np.max(np.hypot(*pts.T)))
    if np.max(hull.equations[:, :2] @ c + hull.equations[:, 2]) > 1e-12 * size:
        raise SpecError(path, f"({c[0]:.4g}, {c[1]:.4g}) lies outside the object (its convex hull): a rigid "
                              "body's centre of mass lies within it; com is given in the shape's coordinates")


def _finger(r: _Reader, doc: dict, path: str) -> Finger:
    joints = []
    njoints = len(doc["joints"])
    if njoints != JOINTS_PER_FINGER:
        raise SpecError(
            f"{path}.joints",
            f"finger '{doc['name']}' has {njoints} joint{'s' if njoints != 1 else ''}; a planar "
            f"finger needs exactly {JOINTS_PER_FINGER} so that its hand Jacobian J-bar_i is square "
            "(2 x 2) -- the memo's control law (CHS 4.10-4.12) inverts it",
        )
    for k, jd in enumerate(doc["joints"]):
        jp = f"{path}.joints[{k}]"
        ld = jd["link"]
        lp = f"{jp}.link"
        com = ld.get("com", 0)
        if isinstance(com, list):
            comv = r.vec2(com, f"{lp}.com")
        else:
            comv = (r.checked(com, f"{lp}.com"), sympy.Integer(0))
        link = Link(
            length=r.checked(ld.get("length"), f"{lp}.length", nonneg=True, default=0),
            mass=r.checked(ld["mass"], f"{lp}.mass", nonneg=True),
            com=comv,
            inertia=r.checked(ld["inertia"], f"{lp}.inertia", nonneg=True),
        )
        axis = (sympy.Integer(1), sympy.Integer(0))
        if jd["type"] == "prismatic":
            axis = r.vec2(jd.get("axis"), f"{jp}.axis", default=(1, 0))
            norm = math.hypot(r.value(axis[0], jp), r.value(axis[1], jp))
            if norm < 1e-12:
                raise SpecError(f"{jp}.axis", "must be a nonzero direction")
            if abs(norm - 1) > 1e-12:
                axis = (axis[0] / sympy.Float(norm, 17), axis[1] / sympy.Float(norm, 17))
        elif "axis" in jd:
            raise SpecError(f"{jp}.axis", "only a prismatic joint has an axis")
        damping = r.checked(jd.get("damping"), f"{jp}.damping", nonneg=True, default=0)
        origin_position, origin_angle = _pose(r, jd.get("origin", {}), f"{jp}.origin")
        joints.append(Joint(jd["type"], axis, damping, link, origin_position, origin_angle))
    base_position, base_angle = _pose(r, doc.get("base", {}), f"{path}.base")
    tip = doc["tip"]
    mount_position, mount_angle = _pose(r, tip.get("mount", {}), f"{path}.tip.mount")
    st = doc["start"]
    sp = f"{path}.start"
    if len(st["q"]) != njoints:
        raise SpecError(f"{sp}.q", f"needs {njoints} values (one per joint), got {len(st['q'])}")
    start = {
        "xi_o": r.value(r.expr(st["xi_o"], f"{sp}.xi_o"), f"{sp}.xi_o"),
        "xi_f": r.value(r.expr(st["xi_f"], f"{sp}.xi_f"), f"{sp}.xi_f"),
        "q": [r.value(r.expr(v, f"{sp}.q[{k}]"), f"{sp}.q[{k}]") for k, v in enumerate(st["q"])],
    }
    hold = tuple(st.get("hold", ()))
    for h in hold:
        if h.startswith("q") and not 1 <= int(h[1:]) <= njoints:
            raise SpecError(f"{sp}.hold", f"'{h}' names no joint (joints are q1..q{njoints})")
    return Finger(
        name=doc["name"],
        base_position=base_position,
        base_angle=base_angle,
        joints=tuple(joints),
        tip=_shape(r, tip["shape"], f"{path}.tip.shape"),
        mount_position=mount_position,
        mount_angle=mount_angle,
        start=start,
        hold=hold,
        mu=r.checked(doc["mu"], f"{path}.mu", positive=True) if "mu" in doc else None,
        tip_body=_tip_body(r, tip, f"{path}.tip"),
    )


def _pose(r: _Reader, doc: dict, path: str) -> tuple[tuple[sympy.Expr, sympy.Expr], sympy.Expr]:
    """A planar pose {position: [x, y], angle} (both default 0): a finger's base, a joint's
    origin, a fingertip's mount."""
    return r.vec2(doc.get("position"), f"{path}.position"), r.checked(doc.get("angle"), f"{path}.angle", default=0)


def _tip_body(r: _Reader, tip: dict, path: str) -> Link | None:
    """The fingertip as a rigid body on the last link: ``mass`` (>= 0), ``com`` ([x, y] in the
    fingertip frame) and ``inertia`` about that point (>= 0); None when the spec gives neither a
    mass nor an inertia (a massless fingertip, as before)."""
    if "mass" not in tip and "inertia" not in tip:
        if "com" in tip:
            raise SpecError(f"{path}.com", "a fingertip centre of mass needs the fingertip's mass (tip.mass)")
        return None
    return Link(length=sympy.Integer(0),
                mass=r.checked(tip.get("mass"), f"{path}.mass", nonneg=True, default=0),
                com=r.vec2(tip.get("com"), f"{path}.com"),
                inertia=r.checked(tip.get("inertia"), f"{path}.inertia", nonneg=True, default=0))


MOTION_SAMPLES = 64


@lru_cache(maxsize=256)
def _nsimplify(value: float) -> sympy.Expr:
    """``sympy.nsimplify`` of a numeric literal (a duration), memoised within the process: it is
    deterministic and costs tens of milliseconds (mpmath's ``identify``), and every spec load asks
    for the same few durations once per motion component and derivative."""
    return sympy.nsimplify(value)


def _discontinuity(expr, t, duration: float) -> float | None:
    """The first time in [0, duration] where ``expr`` is not continuous, if SymPy can tell."""
    from sympy.calculus.util import continuous_domain

    whole = sympy.Interval(0, _nsimplify(duration))
    try:
        gap = whole - continuous_domain(expr, t, whole)
    except Exception:  # noqa: BLE001 -- SymPy cannot decide: the sampled check below still runs
        return None
    if gap.is_empty:
        return None
    try:
        return float(gap.inf)
    except (TypeError, ValueError):
        return None


def _check_motion(expr, t, duration: float, defaults: dict, path: str) -> None:
    """The desired motion and its first two derivatives (the reference the controller tracks,
    CHS 4.12) must be smooth and finite on [0, duration]; the first time they are not is named."""
    import numpy as np

    _smooth(expr, t, 2, path, "the controller needs the desired velocity and acceleration")
    derivs = [expr, expr.diff(t), expr.diff(t, 2)]
    what = ["value", "velocity (first derivative)", "acceleration (second derivative)"]
    for name, d in zip(what, derivs):  # poles between samples (tan(t), 1/(t - 3)): SymPy's domain
        gap = _discontinuity(d.subs(defaults), t, duration)
        if gap is not None:
            raise SpecError(path, f"the desired {name} is not continuous at t = {gap:.4g} s ({sympy.sstr(d)}); "
                                  "the motion must be twice differentiable on [0, duration]")
    times = np.linspace(0.0, duration, MOTION_SAMPLES + 1)
    for name, d in zip(what, derivs):
        f = sympy.lambdify(t, d.subs(defaults), "numpy")
        with np.errstate(all="ignore"):
            try:
                v = np.broadcast_to(np.asarray(f(times), dtype=complex), times.shape)
            except (TypeError, ValueError, ZeroDivisionError, OverflowError):
                v = np.array([complex(sympy.N(d.subs(defaults).subs(t, tk))) for tk in times])
        bad = ~np.isfinite(v) | (np.abs(v.imag) > 1e-12 * np.maximum(1.0, np.abs(v.real)))
        if np.any(bad):
            k = int(np.argmax(bad))
            raise SpecError(path, f"the desired {name} is not a finite real number at t = {times[k]:.4g} s "
                                  f"({sympy.sstr(d)}); the motion must be twice differentiable on [0, duration]")


MAX_SPEC_BYTES = 1 << 20


def _yaml(text: str, source: str):
    """YAML with the safe loader, no aliases (a few nested aliases expand into billions of nodes
    for the validators) and at most 1 MiB."""
    if len(text) > MAX_SPEC_BYTES:
        raise SpecError("", f"{source}: larger than {MAX_SPEC_BYTES // 1024} KiB; not a hand spec")
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, yaml.AliasEvent):
            mark = event.start_mark
            raise SpecError("", f"{source}: YAML aliases (*name) are not allowed in a spec "
                                f"(line {mark.line + 1}); use parameters instead")
    doc = yaml.safe_load(text)
    _check_keys(doc, [])
    return doc


def _check_keys(node, path: list) -> None:
    """Every mapping key must be a name: YAML reads `on`, `yes`, `null`, `1` as booleans, null
    and numbers, which no field or parameter can be called."""
    if isinstance(node, dict):
        for k, v in node.items():
            if not isinstance(k, str):
                raise SpecError(_fmt_path(path), f"key {k!r} ({type(k).__name__}) is not a name: YAML reads "
                                                 "on/off/yes/no/null and numbers as values -- quote the key")
            _check_keys(v, path + [k])
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_keys(v, path + [i])


def check_margin(spec) -> None:
    """The tightened friction cones of the optimal internal force need mu_i - mu_margin > 0 at
    every contact, mu_i the finger's own ``mu`` or else the hand's; the smallest is named."""
    margin = next(p.default for p in spec.params if p.name == "mu_margin")
    contact_mus = []
    for i, f in enumerate(spec.fingers):
        own = getattr(f, "mu", None)  # a planar finger may have its own mu; a spatial one has not
        contact_mus.append((spec.numeric(spec.mu), "") if own is None else
                           (spec.numeric(own), f" of finger '{f.name}' (fingers[{i}].mu)"))
    mu, where = min(contact_mus, key=lambda m: m[0])
    if not margin < mu:
        raise SpecError("control.mu_margin", f"must be < mu = {mu:g}{where} (got {margin:g}): the optimal internal "
                                             "force keeps |f_t| <= (mu - mu_margin) f_n, an empty cone otherwise")


def _read_parameters(doc: dict, overrides: dict, reserved=frozenset(), reserved_pattern=None):
    """The always-runtime parameters (from ``control``) and the spec's ``parameters``, in
    declaration order, each value possibly using the earlier ones; ``overrides`` (consumed)
    replace defaults of runtime parameters.  ``reserved`` / ``reserved_pattern`` name further
    names the generated code of this kind of hand uses.  Returns the reader of the spec's
    scalars, the runtime parameters in params order and their defaults {symbol: value}."""
    # parameters, in declaration order; each may use the earlier ones
    runtime_names = list(doc.get("runtime", []))
    names: dict[str, sympy.Expr] = {}
    defaults: dict[sympy.Symbol, float] = {}
    params: list[Param] = []
    control = doc.get("control", {})
    for pname, dflt in ALWAYS_RUNTIME.items():
        sym = sympy.Symbol(pname, real=True)
        v = overrides.pop(pname, control.get(pname, dflt))
        r0 = _Reader({}, {})
        val = r0.value(r0.expr(v, f"control.{pname}"), f"control.{pname}")
        if pname in ("kp", "kv") and not val > 0:
            raise SpecError(f"control.{pname}", f"must be > 0 so that s^2 + kv s + kp is Hurwitz (got {val:g})")
        if pname in ("grasp_force", "mu_margin", "f_min") and not val >= 0:
            raise SpecError(f"control.{pname}", f"must be >= 0 (got {val:g})")
        params.append(Param(pname, sym, val))
        defaults[sym] = val
    for pname, value in doc.get("parameters", {}).items():
        ppath = f"parameters.{pname}"
        if pname in RESERVED:
            raise SpecError(ppath, f"'{pname}' is a reserved name")
        if pname in C_RESERVED or C_RESERVED_PATTERN.match(pname) or pname in C_MACROS or \
                C_MACRO_PATTERN.match(pname) or pname in reserved or \
                (reserved_pattern is not None and reserved_pattern.match(pname)):
            raise SpecError(ppath, f"'{pname}' is reserved: the generated code uses that name itself")
        if pname.lower().startswith(doc["name"].lower() + "_"):
            raise SpecError(ppath, f"'{pname}' is reserved: names beginning with the hand's name "
                                   f"'{doc['name']}_' belong to the generated symbols and macros")
        if pname in runtime_names and pname in overrides:
            value = overrides.pop(pname)
        e = parse_expr(value, names, ppath) if isinstance(value, str) else scalar(value, names, ppath)
        if pname in runtime_names:
            sym = sympy.Symbol(pname, real=True)
            val = _Reader(names, defaults).value(e, ppath)
            params.append(Param(pname, sym, val))
            defaults[sym] = val
            names[pname] = sym
        else:
            names[pname] = e
    for k, rn in enumerate(runtime_names):
        if rn not in doc.get("parameters", {}):
            raise SpecError(f"runtime[{k}]", f"'{rn}' is not a parameter (declare it under parameters)")
    if overrides:
        declared = set(doc.get("parameters", {}))
        compiled = sorted(k for k in overrides if k in declared)
        why = (f"'{compiled[0]}' is compiled into the generated code as a constant; list it under 'runtime:' "
               "in the spec to change it at run time" if compiled else "the spec has no such parameter")
        raise SpecError("", f"not runtime parameters: {', '.join(sorted(overrides))} -- {why} "
                            f"(runtime parameters: {', '.join(q.name for q in params)})")
    return _Reader(names, defaults), params, defaults


def is_spatial(doc) -> bool:
    """Whether a parsed spec document describes a spatial hand (top-level ``space: 3``; absent
    or 2 is planar, anything else is refused here, before the kind's schema)."""
    if not isinstance(doc, dict) or "space" not in doc:
        return False
    space = doc["space"]
    if isinstance(space, bool) or not isinstance(space, (int, float)) or space not in SPACES:
        raise SpecError("space", f"must be 2 (a planar hand) or 3 (a spatial hand), got {space!r}")
    return space == 3


def load_spec_text(text: str, source: str = "<spec>",
                   overrides: dict[str, float] | None = None) -> HandSpec | SpatialHandSpec:
    """Parse and validate spec text. Raises SpecError naming the offending field.

    A planar spec gives a ``HandSpec``; a spec with ``space: 3`` a ``SpatialHandSpec``
    (``spatial.py``).  ``overrides`` {runtime parameter: value} replaces defaults
    (``simulate --param``) before validation, so a value the spec could not hold (a negative
    mass) is refused the same way."""
    overrides = dict(overrides or {})
    try:
        doc = _yaml(text, source)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SpecError("", f"{source}: not valid YAML{where}: {problem}") from None
    if is_spatial(doc):
        from .spatial import load_spatial

        spec = load_spatial(doc, text, source, overrides)
        check_margin(spec)
        return spec
    _validate_structure(doc)

    r, params, defaults = _read_parameters(doc, overrides)
    t = sympy.Symbol("t", real=True)

    od = doc["object"]
    object_shape = _shape(r, od["shape"], "object.shape")
    object_com = r.vec2(od.get("com"), "object.com")
    if "com" in od:
        check_centre_of_mass(object_shape, object_com, defaults, "object.com")
    fingers = [_finger(r, fd, f"fingers[{i}]") for i, fd in enumerate(doc["fingers"])]
    seen = set()
    for i, f in enumerate(fingers):
        if f.name in seen:
            raise SpecError(f"fingers[{i}].name", f"duplicate finger name '{f.name}'")
        seen.add(f.name)

    tr = doc["trajectory"]
    traj = tuple(r.expr(tr[k], f"trajectory.{k}", {"t": t}) for k in ("x", "y", "theta"))
    duration = r.value(r.checked(tr["duration"], "trajectory.duration", positive=True), "trajectory.duration")
    for k, e in zip(("x", "y", "theta"), traj):
        _check_motion(e, t, duration, defaults, f"trajectory.{k}")
    ini = doc["initial"]
    pose = tuple(r.value(r.expr(v, f"initial.pose[{k}]"), f"initial.pose[{k}]") for k, v in enumerate(ini["pose"]))
    vel = tuple(
        r.value(r.expr(v, f"initial.velocity[{k}]"), f"initial.velocity[{k}]")
        for k, v in enumerate(ini.get("velocity", [0, 0, 0]))
    )
    spec = HandSpec(
        name=doc["name"],
        description=doc.get("description", ""),
        params=params,
        gravity=r.vec2(doc.get("gravity"), "gravity"),
        mu=r.checked(doc.get("mu"), "mu", positive=True, default=0.5),
        object_shape=about_centre_of_mass(object_shape, object_com),
        object_mass=r.checked(od["mass"], "object.mass", positive=True),
        object_inertia=r.checked(od["inertia"], "object.inertia", positive=True),
        fingers=fingers,
        trajectory=traj,
        duration=duration,
        t=t,
        initial_pose=pose,
        initial_velocity=vel,
        sha256=hashlib.sha256(text.encode()).hexdigest(),
        internal_force=doc.get("internal_force", "heuristic"),
        source=source,
        defaults=defaults,
        object_com=object_com,
    )
    check_margin(spec)
    return spec


def read_spec_text(path: str | Path) -> str:
    """The text of a spec file; SpecError for a missing or unreadable one."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("", f"{path}: no such spec file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError("", f"{path}: cannot read spec ({exc})") from None


def load_spec(path: str | Path, overrides: dict[str, float] | None = None) -> HandSpec | SpatialHandSpec:
    """Read and validate a spec file."""
    return load_spec_text(read_spec_text(path), str(Path(path)), overrides)
