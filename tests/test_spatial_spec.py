"""The spatial spec format (issue 11, first step): `space: 3` hands load into a SpatialHandSpec
with the numbers of docs/interface.md §7.4, every kind of bad spatial input gives its message
naming the field, and `rollgen schema` covers planar and spatial specs alike.

The numbers of the two example hands are written out here from the interface (not read from
the specs), and the frames are checked against a forward kinematics written from the
interface's words (§7.1-7.2), independent of rollgen."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
import sympy
import yaml

from rollgen.errors import SpecError
from rollgen.spec.load import HandSpec, load_spec, load_spec_text
from rollgen.spec.spatial import (SpatialHandSpec, quaternion_from_rpy, quaternion_matrix, rpy_matrix)
from conftest import ROOT, SPECS

BALL = ROOT / "specs" / "three_finger_ball.yaml"
ELLIPSOID = ROOT / "specs" / "three_finger_ellipsoid.yaml"
EGG = ROOT / "examples" / "three_finger_egg3d.yaml"
SPATIAL = {"three_finger_ball": BALL, "three_finger_ellipsoid": ELLIPSOID, "three_finger_egg3d": EGG}

# docs/interface.md §7.4, written out
A = [math.pi / 2 + 2 * math.pi * i / 3 for i in range(3)]
R_ROD, L_PROX, L_DIST = 0.008, 0.06, 0.05
M_ABD, M_PROX, M_DIST = 0.01, 0.03, 0.02


def rod(m, l):
    """Uniform rod of radius R_ROD along z, about its centre: diag(ixx, iyy, izz)."""
    i = m * (3 * R_ROD**2 + l**2) / 12
    return np.diag([i, i, m * R_ROD**2 / 2])


LINKS = [(M_ABD, (0, 0, 0), np.diag([1e-6] * 3)),
         (M_PROX, (0, 0, L_PROX / 2), rod(M_PROX, L_PROX)),
         (M_DIST, (0, 0, L_DIST / 2), rod(M_DIST, L_DIST))]


def variant(path, replace: dict[str, str]) -> str:
    text = path.read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def num(expr, spec) -> float:
    return float(sympy.sympify(expr).subs(spec.defaults))


def vec(v, spec) -> np.ndarray:
    return np.array([num(e, spec) for e in v], dtype=float)


def mat(m, spec) -> np.ndarray:
    return np.array(m.subs(spec.defaults).evalf(), dtype=float)


# -- an independent reading of the documented frames (docs/interface.md §7.1-7.2) --------------

def Rx(a):
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def Ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def Rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def rpy(v):
    return Rz(v[2]) @ Ry(v[1]) @ Rx(v[0])


def rodrigues(k, q):
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(q) * K + (1 - math.cos(q)) * K @ K


def fingertip_frame(spec, finger, q):
    """Base frame, then per joint: its origin {xyz, rpy} in the previous frame, then a rotation
    by q about (revolute) or a translation by q along (prismatic) its axis; then the mount."""
    p, R = vec(finger.base.xyz, spec), rpy(vec(finger.base.rpy, spec))
    for joint, qk in zip(finger.joints, q):
        p, R = p + R @ vec(joint.origin.xyz, spec), R @ rpy(vec(joint.origin.rpy, spec))
        axis = vec(joint.axis, spec)
        if joint.kind == "revolute":
            R = R @ rodrigues(axis, qk)
        else:
            p = p + R @ axis * qk
    return p + R @ vec(finger.mount.xyz, spec), R @ rpy(vec(finger.mount.rpy, spec))


def interface_fingertip(i, q):
    """docs/interface.md §7.4 in words: base at 0.08 (cos a_i, sin a_i, 0) yawed by a_i + pi;
    abduction about z, then about y, then about y 0.06 up; the tip centre 0.05 up the distal link."""
    p = 0.08 * np.array([math.cos(A[i]), math.sin(A[i]), 0.0])
    R = Rz(A[i] + math.pi) @ Rz(q[0]) @ Ry(q[1])
    p = p + R @ [0, 0, L_PROX]
    R = R @ Ry(q[2])
    return p + R @ [0, 0, L_DIST], R


def surface_at(surface, spec, xi):
    sub = dict(spec.defaults)
    sub.update({surface.u: xi[0], surface.v: xi[1]})
    c = np.array([float(sympy.sympify(e).subs(sub)) for e in surface.c])
    n = np.array([float(e.subs(sub)) for e in surface.normal_direction()])
    return c, n / np.linalg.norm(n)


def sphere_like(a, b, c, u, v):
    return np.array([a * math.cos(u) * math.cos(v), b * math.sin(u) * math.cos(v), c * math.sin(v)])


# -- the example hands -------------------------------------------------------------------------

def check_hand(spec, object_start, tip_start, q_start):
    """What three_finger_ball and three_finger_ellipsoid share (docs/interface.md §7.4)."""
    assert isinstance(spec, SpatialHandSpec) and spec.space == 3
    assert (spec.nq, spec.nc) == (9, 3)
    assert [(p.name, p.default) for p in spec.params] == [("kp", 25), ("kv", 10), ("grasp_force", 2.0),
                                                          ("mu_margin", 0.05), ("f_min", 0.1)]
    assert num(spec.mu, spec) == 0.6
    assert np.allclose(vec(spec.gravity, spec), [0, 0, -9.81], rtol=0, atol=1e-15)
    assert spec.internal_force == "heuristic"
    assert [f.name for f in spec.fingers] == ["f0", "f1", "f2"]
    for i, f in enumerate(spec.fingers):
        assert np.allclose(vec(f.base.xyz, spec), 0.08 * np.array([math.cos(A[i]), math.sin(A[i]), 0]), atol=1e-15)
        assert np.allclose(rpy(vec(f.base.rpy, spec)), Rz(A[i] + math.pi), atol=1e-15)
        assert [j.kind for j in f.joints] == ["revolute"] * 3
        assert [tuple(vec(j.axis, spec)) for j in f.joints] == [(0, 0, 1), (0, 1, 0), (0, 1, 0)]
        assert [tuple(vec(j.origin.xyz, spec)) for j in f.joints] == [(0, 0, 0), (0, 0, 0), (0, 0, L_PROX)]
        assert all(tuple(vec(j.origin.rpy, spec)) == (0, 0, 0) for j in f.joints)
        for j, (m, com, inertia) in zip(f.joints, LINKS):
            assert num(j.link.mass, spec) == pytest.approx(m, rel=1e-15)
            assert np.allclose(vec(j.link.com, spec), com, rtol=0, atol=1e-15)
            assert np.allclose(mat(j.link.inertia.matrix(), spec), inertia, rtol=1e-14, atol=0)
            assert num(j.damping, spec) == 0
        # fingertip: a sphere r = 0.01 centred 0.05 up the distal link, poles along its z axis
        assert f.tip.kind == "sphere"
        for uv in ((0.3, 0.4), (2.0, -1.1)):
            assert np.allclose(surface_at(f.tip, spec, uv)[0], sphere_like(0.01, 0.01, 0.01, *uv), atol=1e-16)
        assert tuple(vec(f.mount.xyz, spec)) == (0, 0, L_DIST) and tuple(vec(f.mount.rpy, spec)) == (0, 0, 0)
        assert f.start["xi_o"] == pytest.approx(object_start[i], abs=1e-12)
        assert f.start["xi_f"] == pytest.approx(tip_start[i], abs=1e-12)
        assert f.start["q"] == pytest.approx(q_start[i], abs=1e-12)
        assert f.hold == ("u_o", "v_o")
        # the chain is the interface's, read with the documented frame rules
        for q in ([0, 0, 0], [0.3, -0.2, 0.9], [-0.5, 0.7, -1.3]):
            p, R = fingertip_frame(spec, f, q)
            p_ref, R_ref = interface_fingertip(i, q)
            assert np.allclose(p, p_ref, atol=1e-15) and np.allclose(R, R_ref, atol=1e-15)
    t = spec.t
    expected = [0.01 * sympy.sin(t), 0.01 * (1 - sympy.cos(t)), 0.09 + 0.005 * sympy.sin(2 * t),
                0.1 * sympy.sin(2 * t), 0.15 * sympy.sin(t), 0.25 * sympy.sin(t)]
    for got, want in zip(spec.trajectory, expected):
        assert sympy.simplify(got - sympy.nsimplify(want, rational=True)) == 0, (got, want)
    assert spec.duration == pytest.approx(2 * math.pi, rel=1e-15)
    assert spec.initial_position == pytest.approx((0, 0, 0.09), abs=1e-15)
    assert spec.initial_quaternion == (1, 0, 0, 0)
    assert spec.initial_velocity == (0, 0, 0) and spec.initial_angular_velocity == (0, 0, 0)


def test_three_finger_ball_has_the_interface_numbers():
    spec = load_spec(BALL)
    assert spec.name == "three_finger_ball"
    check_hand(spec, [(a, 0) for a in A], [(0, 0.92)] * 3, [(0, -0.08, 1.00)] * 3)
    r, m = 0.035, 0.1
    assert spec.object_shape.kind == "sphere"
    assert np.allclose(surface_at(spec.object_shape, spec, (1.0, 0.5))[0], sphere_like(r, r, r, 1.0, 0.5), atol=1e-16)
    assert num(spec.object_mass, spec) == m
    assert np.allclose(mat(spec.object_inertia.matrix(), spec), np.eye(3) * 2 / 5 * m * r**2, rtol=1e-14, atol=0)


def test_three_finger_ellipsoid_has_the_interface_numbers():
    spec = load_spec(ELLIPSOID)
    assert spec.name == "three_finger_ellipsoid"
    check_hand(spec, [(math.pi / 2, 0), (3.69870, 0), (5.72608, 0)],
               [(0, 0.92), (0.155, 0.91), (-0.155, 0.91)], [(0, -0.08, 1.00), (0, -0.14, 1.05), (0, -0.14, 1.05)])
    a, b, c, m = 0.04, 0.035, 0.03, 0.1
    assert spec.object_shape.kind == "ellipsoid"
    assert np.allclose(surface_at(spec.object_shape, spec, (1.0, 0.5))[0], sphere_like(a, b, c, 1.0, 0.5), atol=1e-16)
    assert num(spec.object_mass, spec) == m
    assert np.allclose(mat(spec.object_inertia.matrix(), spec),
                       np.diag([m * (b * b + c * c) / 5, m * (a * a + c * c) / 5, m * (a * a + b * b) / 5]),
                       rtol=1e-14, atol=0)


@pytest.mark.parametrize("name", list(SPATIAL))
def test_start_guesses_nearly_close_every_contact(name):
    """At the start guesses the fingertip touches the object (to a fraction of a millimetre) with
    opposite outward normals: the spec's frames, surfaces and start values fit together."""
    spec = load_spec(SPATIAL[name])
    R_o = np.array(quaternion_matrix(*spec.initial_quaternion), dtype=float)
    p_o = np.array(spec.initial_position)
    for f in spec.fingers:
        p, R = fingertip_frame(spec, f, f.start["q"])
        c_o, n_o = surface_at(spec.object_shape, spec, f.start["xi_o"])
        c_f, n_f = surface_at(f.tip, spec, f.start["xi_f"])
        assert np.linalg.norm(p_o + R_o @ c_o - (p + R @ c_f)) < 5e-4, f.name
        assert np.linalg.norm(R_o @ n_o + R @ n_f) < 1e-2, f.name
        assert c_o @ n_o > 0 and c_f @ n_f > 0  # outward


def test_egg_example_general_surface_and_runtime_mass():
    spec = load_spec(EGG)
    s = spec.object_shape
    assert s.kind == "surface" and (str(s.u), str(s.v)) == ("lon", "lat")
    assert [p.name for p in spec.params][5:] == ["m_obj"]
    # a closed-form solid of revolution: at the equator the radius is r (1 + 0) = 0.033
    c, n = surface_at(s, spec, (0.0, 0.0))
    assert c == pytest.approx([0.033, 0, -2 * 0.042 * 0.2 / 5.04], abs=1e-15)
    # the inertia scales with the runtime mass
    heavy = load_spec_text(EGG.read_text(), overrides={"m_obj": 0.2})
    assert np.allclose(mat(heavy.object_inertia.matrix(), heavy), 2 * mat(spec.object_inertia.matrix(), spec))
    with pytest.raises(SpecError, match=r"object\.mass: must be > 0"):
        load_spec_text(EGG.read_text(), overrides={"m_obj": -1})
    with pytest.raises(SpecError, match="not runtime parameters: r_egg"):
        load_spec_text(EGG.read_text(), overrides={"r_egg": 1})


def test_spatial_spec_attributes_for_the_commands():
    text = BALL.read_text()
    spec = load_spec_text(text, "ball.yaml")
    assert (spec.space, spec.name, spec.source) == (3, "three_finger_ball", "ball.yaml")
    assert spec.sha256 == __import__("hashlib").sha256(text.encode()).hexdigest()
    assert spec.description.startswith("Three 3-joint fingers")
    assert spec.numeric(spec.object_mass) == 0.1
    assert HandSpec.space == 2 and load_spec(SPECS["two_finger_ellipse"]).space == 2


def test_planar_spec_may_say_space_2():
    text = SPECS["two_finger_ellipse"].read_text()
    plain = load_spec_text(text)
    explicit = load_spec_text(text.replace("rollgen: 1\n", "rollgen: 1\nspace: 2\n"))
    assert isinstance(explicit, HandSpec)
    for key in ("params", "gravity", "object_shape", "fingers", "trajectory", "initial_pose"):
        assert getattr(plain, key) == getattr(explicit, key), key


# -- conventions: rotations, quaternions, normals ------------------------------------------------

def test_rotations_follow_urdf_and_hamilton():
    rng = np.random.default_rng(3)
    for r, p, y in rng.uniform(-3, 3, size=(5, 3)):
        R = np.array(rpy_matrix(r, p, y).evalf(), dtype=float)
        assert np.allclose(R, Rz(y) @ Ry(p) @ Rx(r), atol=1e-14)
        w, x, yq, z = quaternion_from_rpy(r, p, y)
        assert math.isclose(w * w + x * x + yq * yq + z * z, 1, rel_tol=1e-14)
        assert np.allclose(np.array(quaternion_matrix(w, x, yq, z), dtype=float), R, atol=1e-14)
    # about x by 90 degrees: (cos 45, sin 45, 0, 0), scalar first
    assert quaternion_from_rpy(math.pi / 2, 0, 0) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5), 0, 0))


def test_initial_orientation_as_rpy_or_quaternion():
    rpy_text = variant(BALL, {"quaternion: [1, 0, 0, 0]": "rpy: [0.1, -0.2, 0.3]"})
    q = load_spec_text(rpy_text).initial_quaternion
    assert q == pytest.approx(quaternion_from_rpy(0.1, -0.2, 0.3), abs=1e-15)
    quat_text = variant(BALL, {"quaternion: [1, 0, 0, 0]": f"quaternion: [{q[0]!r}, {q[1]!r}, {q[2]!r}, {q[3]!r}]"})
    assert load_spec_text(quat_text).initial_quaternion == pytest.approx(q, abs=1e-15)
    rounded = variant(BALL, {"quaternion: [1, 0, 0, 0]": "quaternion: [0.7071068, 0.7071068, 0, 0]"})
    w, x, y, z = load_spec_text(rounded).initial_quaternion  # within 1e-6 of unit: normalised
    assert math.isclose(w * w + x * x + y * y + z * z, 1, rel_tol=1e-15) and w == pytest.approx(math.sqrt(0.5))


def test_near_unit_axis_is_normalised_exactly():
    text = variant(BALL, {"axis: [0, 0, 1]": "axis: [0, 0.70710678, 0.70710678]"})
    axis = load_spec_text(text).fingers[0].joints[0].axis
    assert sum(float(a) ** 2 for a in axis) == pytest.approx(1, abs=1e-15)
    exact = variant(BALL, {"axis: [0, 0, 1]": "axis: [0, 1/sqrt(2), 1/sqrt(2)]"})
    assert load_spec_text(exact).fingers[0].joints[0].axis == (0, sympy.sqrt(2) / 2, sympy.sqrt(2) / 2)


def test_prismatic_joint_and_rotated_origin():
    """A prismatic joint keeps its kind and unit axis; an origin's rpy is read as URDF's."""
    text = variant(BALL, {"{type: revolute, axis: [0, 0, 1],": "{type: prismatic, axis: [0, 0, 1], damping: 0.5,",
                          "{type: revolute, axis: [0, 1, 0],": "{type: revolute, origin: {rpy: [0, 0, pi/2]}, "
                                                               "axis: [1, 0, 0],"})
    spec = load_spec_text(text)
    f = spec.fingers[0]
    assert [j.kind for j in f.joints] == ["prismatic", "revolute", "revolute"]
    assert num(f.joints[0].damping, spec) == 0.5
    # joint 2's frame turned by +90 degrees about z: its x axis is the unturned frame's y axis, so
    # turning about it is the interface's joint 2, followed by the fixed Rz(pi/2); the prismatic
    # joint 1 lifts everything along the base frame's z (the palm's z)
    for q1, q2 in ((0.01, 0.3), (-0.02, -0.4)):
        p, R = fingertip_frame(spec, f, [q1, q2, 0])
        p_ref, R_ref = interface_fingertip(0, [0, q2, 0])
        assert np.allclose(p, p_ref + [0, 0, q1], atol=1e-15)
        assert np.allclose(R, R_ref @ Rz(math.pi / 2), atol=1e-15)


def test_inertia_as_a_matrix_equals_the_mapping():
    text = variant(BALL, {"inertia: {ixx: I_obj, iyy: I_obj, izz: I_obj}":
                          "inertia: {ixx: I_obj, iyy: 2*I_obj, izz: 2*I_obj, ixy: I_obj/10, iyz: -I_obj/5}"})
    matrix = variant(BALL, {"inertia: {ixx: I_obj, iyy: I_obj, izz: I_obj}":
                            "inertia: [[I_obj, I_obj/10, 0], [I_obj/10, 2*I_obj, -I_obj/5], [0, -I_obj/5, 2*I_obj]]"})
    a, b = load_spec_text(text).object_inertia, load_spec_text(matrix).object_inertia
    assert a == b and a.matrix()[0, 1] == a.matrix()[1, 0] == sympy.Rational(49, 10**7)  # I_obj / 10


def test_surface_normals_are_outward():
    spec = load_spec(BALL)
    for uv in ((0.2, 0.3), (4.0, -1.2)):
        c, n = surface_at(spec.object_shape, spec, uv)
        assert np.allclose(n, c / np.linalg.norm(c), atol=1e-14)  # a sphere's outward normal is radial


# -- bad input ---------------------------------------------------------------------------------

J3 = ("      - {type: revolute, origin: {xyz: [0, 0, l_prox]}, axis: [0, 1, 0],\n"
      "         link: {mass: m_dist, com: [0, 0, l_dist/2], inertia: {ixx: I_dist, iyy: I_dist, izz: J_dist}}}\n")
OBJ_I = "inertia: {ixx: I_obj, iyy: I_obj, izz: I_obj}"
F0_START = "start: {xi_o: [a0, 0], xi_f: [0, 0.92], q: [0, -0.08, 1.0], hold: [u_o, v_o]}"
EGG_XYZ = ("x: r_egg*cos(lon)*cos(lat)*(1 + k_egg*sin(lat))\n      y: r_egg*sin(lon)*cos(lat)*(1 + k_egg*sin(lat))\n"
           "      z: h_egg*sin(lat) - zc")
TIP_SURFACE = "shape: {surface: {x: 'r_tip*cos(u)*cos(v)', y: 'r_tip*sin(u)*cos(v)', z: 'r_tip*sin(v)'}}"

CASES = [
    ("non-unit axis", BALL, {"axis: [0, 1, 0]": "axis: [0, 1, 1]"},
     "fingers[0].joints[1].axis: must be a unit vector (the joint axis): [0, 1, 1] has length 1.41421"),
    ("rounded axis", BALL, {"axis: [0, 0, 1]": "axis: [0, 0.7071, 0.7071]"},
     "fingers[0].joints[0].axis: must be a unit vector (the joint axis): [0, 0.7071, 0.7071] has length 0.99999"),
    ("zero axis", BALL, {"axis: [0, 0, 1]": "axis: [0, 0, 0]"},
     "fingers[0].joints[0].axis: must be a unit vector (the joint axis), got the zero vector"),
    ("axis missing", BALL, {"{type: revolute, axis: [0, 0, 1],": "{type: revolute,"},
     "fingers[0].joints[0]: missing key 'axis'"),
    ("axis of two", BALL, {"axis: [0, 0, 1]": "axis: [0, 1]"}, "fingers[0].joints[0].axis: needs 3 items, got 2"),
    ("two joints", BALL, {J3: ""},
     "fingers[0].joints: finger 'f0' has 2 joints; a spatial finger needs exactly 3 so that its hand Jacobian"),
    ("four joints", BALL, {J3: J3 + J3},
     "fingers[0].joints: finger 'f0' has 4 joints; a spatial finger needs exactly 3"),
    ("unknown joint type", BALL, {"{type: revolute, axis: [0, 0, 1]": "{type: spherical, axis: [0, 0, 1]"},
     "fingers[0].joints[0].type: must be one of revolute, prismatic, got 'spherical'"),
    ("non-positive-definite object inertia", BALL, {OBJ_I: "inertia: {ixx: I_obj, iyy: I_obj, izz: -I_obj}"},
     "object.inertia: must be positive definite (principal moments -4.9e-05, 4.9e-05, 4.9e-05 kg m^2)"),
    ("singular object inertia", BALL, {OBJ_I: "inertia: {ixx: I_obj, iyy: I_obj, izz: I_obj, ixy: I_obj}"},
     "object.inertia: must be positive definite (principal moments 0, 4.9e-05, 9.8e-05 kg m^2)"),
    ("non-symmetric inertia", BALL, {OBJ_I: "inertia: [[I_obj, 1e-6, 0], [0, I_obj, 0], [0, 0, I_obj]]"},
     "object.inertia: must be symmetric: [0][1] = 1/1000000 but [1][0] = 0"),
    ("unphysical inertia", BALL, {OBJ_I: "inertia: {ixx: I_obj, iyy: I_obj, izz: 3*I_obj}"},
     "object.inertia: is not the inertia of any body: its principal moments 4.9e-05, 4.9e-05, 0.000147 kg m^2 "
     "violate the triangle inequality"),
    ("inertia as a number", BALL, {OBJ_I: "inertia: 0.1"},
     "object.inertia: expected an inertia tensor {ixx, iyy, izz, ixy, ixz, iyz} or a 3 x 3 matrix, got float"),
    ("inertia entry missing", BALL, {OBJ_I: "inertia: {ixx: I_obj, iyy: I_obj}"}, "object.inertia: missing key 'izz'"),
    ("inertia unknown entry", BALL, {OBJ_I: "inertia: {ixx: I_obj, iyy: I_obj, izz: I_obj, iyx: 0}"},
     "object.inertia: unknown key 'iyx'"),
    ("inertia matrix row", BALL, {OBJ_I: "inertia: [[1, 0], [0, 1], [0, 0]]"},
     "object.inertia[0]: needs 3 items, got 2"),
    ("negative link inertia", BALL, {"inertia: {ixx: I_abd, iyy: I_abd, izz: I_abd}":
                                     "inertia: {ixx: -I_abd, iyy: I_abd, izz: I_abd}"},
     "fingers[0].joints[0].link.inertia: must be positive semi-definite (principal moments -1e-06, 1e-06, 1e-06"),
    ("negative link mass", BALL, {"link: {mass: m_prox,": "link: {mass: -0.03,"},
     "fingers[0].joints[1].link.mass: must be >= 0 (got -0.03)"),
    ("zero object mass", BALL, {"mass: m_obj": "mass: 0"}, "object.mass: must be > 0 (got 0)"),
    ("object at a pole", BALL, {"xi_o: [a0, 0]": "xi_o: [a0, pi/2]"},
     "fingers[0].start.xi_o: the object surface (object.shape) has no normal at (u, v) = (1.5708, 1.5708): "
     "c_u x c_v = 0"),
    ("fingertip at a pole", BALL, {F0_START: F0_START.replace("xi_f: [0, 0.92]", "xi_f: [0, -pi/2]")},
     "fingers[0].start.xi_f: the fingertip surface (fingers[0].tip.shape) has no normal at (u, v) = (0, -1.5708)"),
    ("surface independent of a parameter", EGG, {EGG_XYZ: "x: r_egg*cos(lon)\n      y: r_egg*sin(lon)\n      z: r_egg"},
     "object.shape.surface: x, y and z do not depend on the parameter 'lat'"),
    ("surface normal vanishes at the start", EGG, {"xi_o: [a0, 0.19]": "xi_o: [a0, pi/2]"},
     "fingers[0].start.xi_o: the object surface (object.shape.surface) has no normal at (lon, lat) = (1.5708, 1.5708)"),
    ("surface not finite at the start", EGG,
     {"      z: h_egg*sin(lat) - zc": "      z: h_egg*sin(lat) - zc + 1/(lat - 0.19)"},
     "fingers[0].start.xi_o: the object surface (object.shape.surface) is not finite at (lon, lat) = (1.5708, 0.19)"),
    ("inward object normal", EGG, {"      y: r_egg*sin(lon)": "      y: -r_egg*sin(lon)"},
     "object.shape.surface: the normal c_u x c_v at the start contact (lon, lat) = (1.5708, 0.19) does not point "
     "away from its centre of mass"),
    ("inward fingertip normal", BALL, {"shape: {sphere: {r: r_tip}}": TIP_SURFACE.replace("sin(u)", "-sin(u)")},
     "fingers[0].tip.shape.surface: the normal c_u x c_v at the start contact (u, v) = (0, 0.92) does not point "
     "away from the fingertip frame's origin"),
    ("surface with a kink", EGG, {"      z: h_egg*sin(lat) - zc": "      z: h_egg*sin(lat) - zc + abs(sin(lon))"},
     "object.shape.surface.z: not differentiable enough: its derivative of order 1 contains sign(sin(lon))"),
    ("surface parameters repeated", EGG, {"parameters: [lon, lat]": "parameters: [lon, lon]"},
     "object.shape.surface.parameters: items must be unique"),
    ("surface parameter clashes", EGG, {"parameters: [lon, lat]": "parameters: [lon, r_egg]"},
     "object.shape.surface.parameters[1]: 'r_egg' clashes with another name"),
    ("unsafe surface", EGG, {"      z: h_egg*sin(lat) - zc": "      z: __import__('os').system('touch pwned')"},
     "object.shape.surface.z: function '__import__('os').system' is not allowed"),
    ("two surfaces", BALL, {"{sphere: {r: r_obj}}": "{sphere: {r: r_obj}, ellipsoid: {a: 1, b: 1, c: 1}}"},
     "object.shape: give exactly one surface: sphere, ellipsoid or surface"),
    ("planar shape in space", BALL, {"{sphere: {r: r_obj}}": "{circle: {r: r_obj}}"},
     "object.shape: unknown key 'circle' (known keys: sphere, ellipsoid, surface)"),
    ("negative radius", BALL, {"{sphere: {r: r_obj}}": "{sphere: {r: -r_obj}}"},
     "object.shape.sphere.r: must be > 0 (got -0.035)"),
    ("planar hold name", BALL, {"hold: [u_o, v_o]}": "hold: [xi_o]}"},
     "fingers[0].start.hold[0]: 'xi_o' is not a variable of the finger: hold names u_o, v_o, u_f, v_f, q1, q2, q3"),
    ("hold a fourth joint", BALL, {"hold: [u_o, v_o]}": "hold: [q4]}"},
     "fingers[0].start.hold[0]: 'q4' is not a variable of the finger"),
    ("start q of two", BALL, {"q: [0, -0.08, 1.0], hold": "q: [0, -0.08], hold"},
     "fingers[0].start.q: needs 3 values (one per joint), got 2"),
    ("start xi of one", BALL, {"xi_o: [a0, 0]": "xi_o: [a0]"}, "fingers[0].start.xi_o: needs 2 items, got 1"),
    ("trajectory not smooth", BALL, {"  pitch: 0.15*sin(t)": "  pitch: sqrt(t)"},
     "trajectory.pitch: the desired velocity (first derivative) is not"),
    ("trajectory missing yaw", BALL, {"  yaw: 0.25*sin(t)\n": ""}, "trajectory: missing key 'yaw'"),
    ("planar trajectory key", BALL, {"  pitch: 0.15*sin(t)": "  theta: 0.15*sin(t)"},
     "trajectory: unknown key 'theta' (known keys: x, y, z, roll, pitch, yaw, duration)"),
    ("rpy and quaternion", BALL, {"quaternion: [1, 0, 0, 0]": "quaternion: [1, 0, 0, 0], rpy: [0, 0, 0]"},
     "initial.pose: give the orientation as rpy or as quaternion, not both"),
    ("non-unit quaternion", BALL, {"quaternion: [1, 0, 0, 0]": "quaternion: [1, 1, 0, 0]"},
     "initial.pose.quaternion: must be a unit quaternion (w, x, y, z): it has length 1.41421"),
    ("planar velocity", BALL, {"velocity: {v: [0, 0, 0], omega: [0, 0, 0]}": "velocity: [0, 0, 0]"},
     "initial.velocity: expected object, got list"),
    ("planar gravity", BALL, {"gravity: [0, 0, -9.81]": "gravity: [0, -9.81]"}, "gravity: needs 3 items, got 2"),
    ("planar mount", BALL, {"mount: {xyz: [0, 0, l_dist]}": "mount: {position: [0, 0]}"},
     "fingers[0].tip.mount: unknown key 'position' (known keys: xyz, rpy)"),
    ("bad space", BALL, {"rollgen: 1\nspace: 3": "rollgen: 1\nspace: 4"},
     "space: must be 2 (a planar hand) or 3 (a spatial hand), got 4"),
    ("space as text", BALL, {"rollgen: 1\nspace: 3": "rollgen: 1\nspace: '3'"},
     "space: must be 2 (a planar hand) or 3 (a spatial hand), got '3'"),
    ("reserved parameter", BALL, {"  r_tip: 0.01\n": "  r_tip: 0.01\n  z: 1\n"},
     "parameters.z: 'z' is reserved: the generated code uses that name itself"),
    ("surface parameter name as a parameter", BALL, {"  r_tip: 0.01\n": "  r_tip: 0.01\n  u: 1\n"},
     "parameters.u: 'u' is reserved"),
    ("duplicate finger", BALL, {"  - name: f1": "  - name: f0"}, "fingers[1].name: duplicate finger name 'f0'"),
    ("negative mu", BALL, {"mu: 0.6": "mu: -0.6"}, "mu: must be > 0 (got -0.6)"),
    ("kv not Hurwitz", BALL, {"kv: 10": "kv: 0"}, "control.kv: must be > 0"),
]


@pytest.mark.parametrize("what,path,replace,message", CASES, ids=[c[0] for c in CASES])
def test_bad_spatial_spec_has_clear_error(what, path, replace, message):
    with pytest.raises(SpecError) as exc:
        load_spec_text(variant(path, replace))
    assert message in str(exc.value)


def test_general_fingertip_surface_is_accepted_when_outward():
    spec = load_spec_text(variant(BALL, {"shape: {sphere: {r: r_tip}}": TIP_SURFACE}))
    tip = spec.fingers[0].tip
    assert tip.kind == "surface" and spec.fingers[1].tip.kind == "sphere"
    assert all(sympy.simplify(a - b) == 0 for a, b in zip(tip.c, spec.fingers[1].tip.c))


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rollgen", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("case", ["non-unit axis", "two joints", "non-symmetric inertia", "object at a pole",
                                  "unsafe surface"])
def test_bad_spatial_spec_cli_prints_message_not_traceback(case, tmp_path):
    what, path, replace, message = next(c for c in CASES if c[0] == case)
    bad = tmp_path / "bad.yaml"
    bad.write_text(variant(path, replace))
    r = _cli("info", str(bad), cwd=tmp_path)
    assert r.returncode != 0
    assert r.stderr.startswith("rollgen: error:") and message in r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert not (tmp_path / "pwned").exists()


def test_schema_command_covers_planar_and_spatial_specs():
    r = _cli("schema")
    assert r.returncode == 0
    schema = json.loads(r.stdout)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["properties"]["rollgen"]["const"] == 1 and schema["properties"]["space"]["enum"] == [2, 3]
    validator = jsonschema.Draft202012Validator(schema)
    docs = {p.name: yaml.safe_load(p.read_text()) for p in [*SPECS.values(), ROOT / "examples" / "egg_grasp.yaml",
                                                            *SPATIAL.values()]}
    for name, doc in docs.items():
        assert not list(validator.iter_errors(doc)), name
    planar, spatial = docs["two_finger_ellipse.yaml"], docs["three_finger_ball.yaml"]
    assert validator.is_valid({**planar, "space": 2})
    bad = [
        {**planar, "space": 3},                                     # planar keys under the spatial schema
        {k: v for k, v in spatial.items() if k != "space"},         # spatial keys under the planar schema
        {**spatial, "space": 4},
        {**spatial, "trajectory": {**spatial["trajectory"], "theta": 0}},
        {**spatial, "object": {**spatial["object"], "shape": {"circle": {"r": 1}}}},
        {**planar, "trajectory": {**planar["trajectory"], "z": 0}},
    ]
    for doc in bad:
        assert not validator.is_valid(doc)
