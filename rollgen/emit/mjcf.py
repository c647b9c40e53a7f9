"""The hand as a MuJoCo model (MJCF): an independent physics plant for the generated controller.

The Python side builds a plain description of the model -- bodies, joints, inertials, contact
geoms, contact pairs and motors, every number evaluated at the spec's defaults -- and
``templates/mjcf/hand.xml.jinja`` only formats it.  What the description holds:

* **Bodies and joints.**  A planar hand lives in the x-y plane: the object on two slide joints
  and a hinge about z (its coordinates are the state's X = (x, y, theta)), each finger a chain of
  bodies on hinges about z and slides in the plane, body k placed at the previous link's end plus
  joint k's origin (docs/interface.md §1.3).  A spatial hand's object is a free body, each finger
  a chain of bodies on its joints' origins (xyz, then rpy as a quaternion) and axes (§7).
* **Inertia as the spec gives it** (``inertiafromgeom="false"``): each link's mass, centre of
  mass and inertia about it, never computed from geoms.  A planar body's inertia about x and y
  never enters (it turns only about z) and is set equal to its z inertia.  MuJoCo refuses a
  moving body with a zero mass or inertia; such a value is raised to ``FLOOR`` times the hand's
  mass (times its size squared) and listed in ``floors`` (and the file's comments).
* **Contact geoms**: an ellipse or circle becomes an ellipsoid or sphere (a planar curve's
  z extent is its smaller semi-axis; contacts stay in z = 0 by symmetry), a sphere or ellipsoid
  itself, any other curve or surface a convex mesh of ``CURVE_POINTS`` points around the curve
  (extruded over z = +-half its size) or ``SURFACE_POINTS`` x ``SURFACE_POINTS`` points of the
  surface's chart.  MuJoCo collides the convex hull of a mesh, so a shape that is not convex is
  refused (``MjcfError``).
* **Contacts**: only the fingertip-object pairs collide (explicit ``<pair>``s; every geom has
  contype = conaffinity = 0), with condim 3 (Coulomb friction, no torsion), the spec's mu per
  contact, elliptic cones, and the soft-contact settings of ``contact_settings`` (scaled with
  the hand's size).
* **Motors** on every finger joint (gear 1: ctrl is the joint torque or force, unlimited).

Numbers are printed with 17 significant digits, so the file is deterministic."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import RollgenError
from ..spec.spatial import quaternion_from_rpy
from .scale import object_size, sample_points
from .templates import environment

TIMESTEP = 1e-4  # s: MuJoCo's integration step (implicitfast)
CONTACT_TIME = 0.005  # s: solref's time constant for a hand of REFERENCE_SIZE ...
REFERENCE_SIZE = 0.5  # m; ... scaled by sqrt(size / REFERENCE_SIZE) (dynamic similarity)
CONTACT_WIDTH = 2e-3  # solimp's width, in hand sizes (1 mm on a 0.5 m hand)
CONTACT_DAMPING = 1.0  # solref's damping ratio
IMPEDANCE = (0.9, 0.95)  # solimp's impedance at zero and full width
IMPRATIO = 100.0  # frictional-to-normal impedance ratio (elliptic cones: little creep)


def contact_settings(size: float) -> dict:
    """The soft-contact parameters of every fingertip-object pair for a hand of ``size`` (m):
    the time constant scaled as sqrt(size) (so a 5 cm and a 1 m hand penetrate by about the same
    fraction of their size under forces that scale with their weight), at least 10 MuJoCo steps."""
    tc = max(CONTACT_TIME * math.sqrt(size / REFERENCE_SIZE), 10 * TIMESTEP)
    return {"solref": (tc, CONTACT_DAMPING), "solimp": (*IMPEDANCE, CONTACT_WIDTH * size), "impratio": IMPRATIO}


FLOOR = 1e-12  # a zero mass (inertia) is raised to FLOOR x hand mass (x size^2)
CURVE_POINTS = 1024  # mesh points around a general planar curve
SURFACE_POINTS = 96  # mesh points per parameter of a general surface chart
CONVEX_TOL = 1e-6  # a shape is convex when every sample is within CONVEX_TOL x size of its hull


class MjcfError(RollgenError):
    """The hand cannot be written as an MJCF model (e.g. a fingertip that is not convex)."""


@dataclass
class Body:
    name: str
    pos: tuple
    quat: tuple
    joints: list = field(default_factory=list)  # dicts: name, type, axis, damping
    inertial: dict | None = None  # mass, pos, diaginertia | fullinertia
    geoms: list = field(default_factory=list)
    children: list = field(default_factory=list)


def _num(spec, expr) -> float:
    v = spec.numeric(expr)
    if not math.isfinite(v):
        raise MjcfError(f"a value of the spec is not finite at its defaults: {expr}")
    return v


def _fmt(values) -> str:
    return " ".join(format(float(v) + 0.0, ".17g") for v in values)


def _z_quat(angle: float) -> tuple:
    return quaternion_from_rpy(0.0, 0.0, angle)


# -- shapes ------------------------------------------------------------------------------------
def _check_convex(points: np.ndarray, what: str) -> None:
    from scipy.spatial import ConvexHull, QhullError

    size = float(np.ptp(points, axis=0).max())
    try:
        hull = ConvexHull(points)
    except QhullError as exc:
        raise MjcfError(f"{what}: no convex hull of its samples ({str(exc).splitlines()[0]})") from None
    # distance of each sample inside the hull: max over facets of (n . p + d) is <= 0 inside
    depth = (points @ hull.equations[:, :-1].T + hull.equations[:, -1]).max(axis=1)
    worst = float(depth.min())
    if worst < -CONVEX_TOL * size:
        i = int(depth.argmin())
        raise MjcfError(f"{what} is not convex (the sample {np.round(points[i], 6).tolist()} lies "
                        f"{-worst:.3g} m inside the hull of the others): MuJoCo collides the convex hull "
                        "of a mesh, so its contacts would not be the spec's; use a convex shape")


def _ellipse_axes(spec, shape) -> tuple[float, float, tuple]:
    """(a, b, centre) of an ellipse or circle shape, read from its curve (which may carry a
    centre-of-mass offset) and checked against it."""
    s = shape.s
    pts = sample_points(spec, [shape.x, shape.y], [s], [np.array([0, math.pi / 2, math.pi, 3 * math.pi / 2])])
    cx, cy = (pts[0, 0] + pts[2, 0]) / 2, (pts[1, 1] + pts[3, 1]) / 2
    a, b = (pts[0, 0] - pts[2, 0]) / 2, (pts[1, 1] - pts[3, 1]) / 2
    t = np.linspace(0, 2 * math.pi, 9)
    got = sample_points(spec, [shape.x, shape.y], [s], [t])
    if not np.allclose(got, np.c_[cx + a * np.cos(t), cy + b * np.sin(t)], atol=1e-12 * max(a, b)):
        raise MjcfError(f"a {shape.kind} shape is not the ellipse its kind says")  # (cannot happen)
    return a, b, (cx, cy)


def planar_geom(spec, shape, name: str, what: str, assets: list) -> dict:
    """The contact geom of a planar body's boundary curve."""
    if shape.kind in ("circle", "ellipse"):
        a, b, (cx, cy) = _ellipse_axes(spec, shape)
        if abs(a - b) <= 1e-12 * max(a, b):
            return {"name": name, "type": "sphere", "size": (a,), "pos": (cx, cy, 0.0)}
        return {"name": name, "type": "ellipsoid", "size": (a, b, min(a, b)), "pos": (cx, cy, 0.0)}
    t = np.linspace(0, 2 * math.pi, CURVE_POINTS, endpoint=False)
    pts = sample_points(spec, [shape.x, shape.y], [shape.s], [t])
    _check_convex(pts, what)
    half = float(np.ptp(pts, axis=0).max()) / 2
    verts = np.vstack([np.c_[pts, np.full(len(pts), -half)], np.c_[pts, np.full(len(pts), half)]])
    assets.append({"name": f"{name}_mesh", "vertex": verts})
    return {"name": name, "type": "mesh", "mesh": f"{name}_mesh", "pos": (0.0, 0.0, 0.0)}


def spatial_geom(spec, surface, name: str, what: str, assets: list) -> dict:
    """The contact geom of a spatial body's boundary surface."""
    if surface.kind in ("sphere", "ellipsoid"):
        pts = sample_points(spec, surface.c, [surface.u, surface.v], [np.array([0.0]), np.array([0.0, math.pi / 2])])
        a, c = pts[0, 0], pts[1, 2]
        b = sample_points(spec, surface.c, [surface.u, surface.v], [np.array([math.pi / 2]), np.array([0.0])])[0, 1]
        if surface.kind == "sphere":
            return {"name": name, "type": "sphere", "size": (a,), "pos": (0.0, 0.0, 0.0)}
        return {"name": name, "type": "ellipsoid", "size": (a, b, c), "pos": (0.0, 0.0, 0.0)}
    g = np.linspace(0, 2 * math.pi, SURFACE_POINTS)
    pts = sample_points(spec, surface.c, [surface.u, surface.v], [g, g])
    _check_convex(pts, what)
    assets.append({"name": f"{name}_mesh", "vertex": pts})
    return {"name": name, "type": "mesh", "mesh": f"{name}_mesh", "pos": (0.0, 0.0, 0.0)}


# -- bodies ------------------------------------------------------------------------------------
class _Floors:
    """Raises zero masses and inertias to what MuJoCo accepts, remembering each."""

    def __init__(self, mass_scale: float, size: float):
        self.mass, self.inertia = FLOOR * mass_scale, FLOOR * mass_scale * size ** 2
        self.raised: list[str] = []

    def __call__(self, value: float, kind: str, where: str) -> float:
        floor = self.mass if kind == "mass" else self.inertia
        if value >= floor:
            return value
        self.raised.append(f"{where}: {kind} {value:g} raised to {floor:.3g}")
        return floor


def _planar_finger(spec, finger, floors: _Floors, assets: list) -> Body:
    num = lambda e: _num(spec, e)  # noqa: E731
    base = Body(f"{finger.name}_base", (num(finger.base_position[0]), num(finger.base_position[1]), 0.0),
                _z_quat(num(finger.base_angle)))
    parent, offset = base, (0.0, 0.0)
    for k, joint in enumerate(finger.joints, start=1):
        ox, oy = (num(v) for v in joint.origin_position)
        body = Body(f"{finger.name}_link{k}", (offset[0] + ox, offset[1] + oy, 0.0), _z_quat(num(joint.origin_angle)))
        axis = (0.0, 0.0, 1.0) if joint.kind == "revolute" else (num(joint.axis[0]), num(joint.axis[1]), 0.0)
        body.joints.append({"name": f"q_{finger.name}_{k}", "type": "hinge" if joint.kind == "revolute" else "slide",
                            "axis": axis, "damping": num(joint.damping)})
        link = joint.link
        where = f"finger {finger.name} link {k}"
        inertia = floors(num(link.inertia), "inertia", where)
        body.inertial = {"mass": floors(num(link.mass), "mass", where), "pos": (num(link.com[0]), num(link.com[1]), 0.0),
                         "diaginertia": (inertia,) * 3}
        parent.children.append(body)
        parent, offset = body, (num(link.length), 0.0)
    mx, my = (num(v) for v in finger.mount_position)
    tip = Body(f"{finger.name}_tip", (offset[0] + mx, offset[1] + my, 0.0), _z_quat(num(finger.mount_angle)))
    if finger.tip_body is not None:
        tb = finger.tip_body
        tip.inertial = {"mass": num(tb.mass), "pos": (num(tb.com[0]), num(tb.com[1]), 0.0),
                        "diaginertia": (num(tb.inertia),) * 3}
    tip.geoms.append(planar_geom(spec, finger.tip, f"{finger.name}_tip_geom", f"finger {finger.name}'s tip", assets))
    parent.children.append(tip)
    return base


def _full_inertia(spec, inertia) -> tuple:
    return tuple(_num(spec, getattr(inertia, k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))


def _spatial_finger(spec, finger, floors: _Floors, assets: list) -> Body:
    num = lambda e: _num(spec, e)  # noqa: E731

    def frame(f):
        return tuple(num(v) for v in f.xyz), quaternion_from_rpy(*(num(v) for v in f.rpy))

    pos, quat = frame(finger.base)
    base = Body(f"{finger.name}_base", pos, quat)
    parent = base
    for k, joint in enumerate(finger.joints, start=1):
        pos, quat = frame(joint.origin)
        body = Body(f"{finger.name}_link{k}", pos, quat)
        body.joints.append({"name": f"q_{finger.name}_{k}", "type": "hinge" if joint.kind == "revolute" else "slide",
                            "axis": tuple(num(v) for v in joint.axis), "damping": num(joint.damping)})
        link, where = joint.link, f"finger {finger.name} link {k}"
        full = list(_full_inertia(spec, link.inertia))
        for j in range(3):
            full[j] = floors(full[j], "inertia", where)
        body.inertial = {"mass": floors(num(link.mass), "mass", where), "pos": tuple(num(v) for v in link.com),
                         "fullinertia": tuple(full)}
        parent.children.append(body)
        parent = body
    pos, quat = frame(finger.mount)
    tip = Body(f"{finger.name}_tip", pos, quat)
    tip.geoms.append(spatial_geom(spec, finger.tip, f"{finger.name}_tip_geom", f"finger {finger.name}'s tip", assets))
    parent.children.append(tip)
    return base


def _mass_scale(spec) -> float:
    masses = [_num(spec, spec.object_mass)] + [_num(spec, j.link.mass) for f in spec.fingers for j in f.joints]
    return max(sum(masses), 1e-300)


def describe(spec) -> dict:
    """The MJCF description of a hand spec (planar or spatial) at its defaults."""
    size = object_size(spec)  # the hand's length scale (scale.py)
    floors = _Floors(_mass_scale(spec), size)
    assets: list = []
    spatial = spec.space == 3
    if spatial:
        obj = Body("object", tuple(spec.initial_position), tuple(spec.initial_quaternion))
        obj.joints.append({"name": "object", "type": "free"})
        obj.inertial = {"mass": _num(spec, spec.object_mass), "pos": (0.0, 0.0, 0.0),
                        "fullinertia": _full_inertia(spec, spec.object_inertia)}
        obj.geoms.append(spatial_geom(spec, spec.object_shape, "object_geom", "the object", assets))
        fingers = [_spatial_finger(spec, f, floors, assets) for f in spec.fingers]
        gravity = tuple(_num(spec, g) for g in spec.gravity)
    else:
        obj = Body("object", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        obj.joints += [{"name": "object_x", "type": "slide", "axis": (1.0, 0.0, 0.0), "damping": 0.0},
                       {"name": "object_y", "type": "slide", "axis": (0.0, 1.0, 0.0), "damping": 0.0},
                       {"name": "object_theta", "type": "hinge", "axis": (0.0, 0.0, 1.0), "damping": 0.0}]
        i_o = _num(spec, spec.object_inertia)
        obj.inertial = {"mass": _num(spec, spec.object_mass), "pos": (0.0, 0.0, 0.0), "diaginertia": (i_o,) * 3}
        obj.geoms.append(planar_geom(spec, spec.object_shape, "object_geom", "the object", assets))
        fingers = [_planar_finger(spec, f, floors, assets) for f in spec.fingers]
        gravity = (_num(spec, spec.gravity[0]), _num(spec, spec.gravity[1]), 0.0)
    pairs = [{"tip": f"{f.name}_tip_geom", "mu": _num(spec, spec.finger_mu(f)), "name": f"contact_{f.name}"}
             for f in spec.fingers]
    motors = [{"name": f"motor_{j['name'][2:]}", "joint": j["name"]} for b in fingers for j in _joints(b)]
    return {"name": spec.name, "description": spec.description, "space": spec.space, "timestep": TIMESTEP,
            "gravity": gravity, "contact": contact_settings(size), "object": obj, "fingers": fingers, "pairs": pairs,
            "motors": motors, "assets": assets, "floors": floors.raised, "size": size,
            "settings": {"curve_points": CURVE_POINTS, "surface_points": SURFACE_POINTS}}


def _joints(body: Body) -> list:
    out = list(body.joints)
    for c in body.children:
        out += _joints(c)
    return out


MARK = "<!-- written by rollgen"  # the first line of every MJCF file rollgen writes


def render(description: dict, version: str, spec_sha256: str) -> str:
    """The MJCF text of a description."""
    return environment().get_template("mjcf/hand.xml.jinja").render(
        d=description, fmt=_fmt, version=version, sha=spec_sha256)


def mjcf_for(spec) -> str:
    """The MJCF text of a spec (``rollgen mjcf``)."""
    from .. import __version__

    return render(describe(spec), __version__, spec.sha256)
