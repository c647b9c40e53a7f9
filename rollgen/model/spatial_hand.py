"""Assemble the spatial hand model (issue 11, step 4): a ``HandModel`` with the functions of
docs/interface.md §3 in the spatial sizes of §7 from a ``SpatialHandSpec``.

The spec's dataclasses are mapped onto the plain SymPy inputs of ``spatial`` and
``spatial_dynamics`` (``FingerData``: joints as (kind, xyz, rpy, axis) tuples, link centres of
mass, masses, inertia matrices, damping, the fingertip mount and surface, the finger's base
frame); the shared terms, the control law of ERRATA E8 and the plant are those modules'.

Layouts (docs/interface.md §7): state = [p(3), Q(4), v(3), omega(3), q(NQ), qdot(NQ),
u_o1, v_o1, ..., u_f1, v_f1, ...]; ref = [p_d(3), Q_d(4), v_d(3), omega_d(3), a_d(3),
alpha_d(3)] (19).  The reference is derived from the spec's x, y, z, roll, pitch, yaw of t:
Q_d = q_z(yaw) q_y(pitch) q_x(roll) (half angles), omega_d the base-frame angular velocity of
R_d = Rz(yaw) Ry(pitch) Rx(roll), alpha_d its time derivative (both symbolic in t).

``grasp_quality`` takes the singular values of the 6 x 3NC matrix G Jbar^-T from unrolled Jacobi
sweeps of its 6 x 6 Gram matrix.  The optimal internal force is ``internal.optimal_internal_force``,
as for planar hands."""

from __future__ import annotations

import time

import sympy

from ..errors import SpecError
from . import internal, space, surface
from . import spatial_dynamics as sd
from .graph import Graph
from .hand import INTERNAL_FORCE_MODES, Function, HandModel
from .linalg import JACOBI_SWEEPS


FN_DOC = {
    "none": "f_N = 0                                             (internal force: none)",
    "heuristic": "f_N = grasp_force (I - G^+ G) f_normal, f_normal = stacked -R_o n_o   (Section 5, heuristic)",
    "optimal": "f_N = argmin |f_N| s.t. G f_N = 0, f_n >= f_min, |f_t| <= (mu - mu_margin) f_n (optimal)",
}


def _surface(shape) -> surface.Surface:
    """The spec's surface (rollgen.spec.spatial.Surface) as the model's ``surface.Surface``."""
    x, y, z = shape.c
    return surface.surface(x, y, z, shape.u, shape.v, kind=shape.kind, normal=shape.normal)


def finger_data(finger, g: Graph) -> sd.FingerData:
    """One spec finger as ``spatial_dynamics.FingerData`` (plain tuples and matrices)."""
    joints = [(j.kind, tuple(j.origin.xyz), tuple(j.origin.rpy), tuple(j.axis)) for j in finger.joints]
    base = space.frame_from_xyz_rpy(tuple(finger.base.xyz), tuple(finger.base.rpy), g, f"base_{finger.name}")
    return sd.FingerData(
        finger.name, joints, [tuple(j.link.com) for j in finger.joints], [j.link.mass for j in finger.joints],
        [j.link.inertia.matrix() for j in finger.joints], [j.damping for j in finger.joints],
        (tuple(finger.mount.xyz), tuple(finger.mount.rpy)), _surface(finger.tip), base)


def reference_trajectory(spec) -> sympy.Matrix:
    """ref(t) = [p_d, Q_d, v_d, omega_d, a_d, alpha_d] (19) from (x, y, z, roll, pitch, yaw)(t).

    Q_d = q_z(yaw) q_y(pitch) q_x(roll) (unit, scalar first, the quaternion of
    R_d = Rz(yaw) Ry(pitch) Rx(roll)); omega_d = yaw' e_z + pitch' Rz(yaw) e_y
    + roll' Rz(yaw) Ry(pitch) e_x (base frame, hat(omega_d) = R_d' R_d^T); alpha_d = omega_d'."""
    t = spec.t
    x, y, z, roll, pitch, yaw = spec.trajectory
    p = sympy.Matrix([x, y, z])
    cr, sr = sympy.cos(roll / 2), sympy.sin(roll / 2)
    cp, sp = sympy.cos(pitch / 2), sympy.sin(pitch / 2)
    cy, sy = sympy.cos(yaw / 2), sympy.sin(yaw / 2)
    Q = sympy.Matrix([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
    Rz = sympy.Matrix([[sympy.cos(yaw), -sympy.sin(yaw), 0], [sympy.sin(yaw), sympy.cos(yaw), 0], [0, 0, 1]])
    Ry = sympy.Matrix([[sympy.cos(pitch), 0, sympy.sin(pitch)], [0, 1, 0], [-sympy.sin(pitch), 0, sympy.cos(pitch)]])
    omega = (yaw.diff(t) * sympy.Matrix([0, 0, 1]) + pitch.diff(t) * Rz[:, 1]
             + roll.diff(t) * (Rz * Ry)[:, 0])
    v = p.diff(t)
    return sympy.Matrix.vstack(p, Q, v, omega, v.diff(t), omega.diff(t))


def build_spatial_model(spec, progress=None, internal_force: str | None = None) -> HandModel:
    """Derive the spatial model of ``spec`` (a ``SpatialHandSpec``): every function of
    docs/interface.md §3, in the sizes of §7.  ``progress(msg)`` reports
    stages; ``internal_force`` (none | heuristic | optimal) overrides the spec's mode."""
    t0 = time.perf_counter()
    mode = internal_force or spec.internal_force
    if mode not in INTERNAL_FORCE_MODES:
        raise SpecError("internal_force", f"unknown mode {mode!r} (choose from {', '.join(INTERNAL_FORCE_MODES)})")
    say = progress or (lambda msg: None)
    g = Graph()
    names = [f.name for f in spec.fingers]
    st = sd.state_symbols(names, joints=3)
    refs = sd.reference_symbols()
    state, ref = st.vector(), refs.vector()
    params = [p.symbol for p in spec.params]
    pmap = {p.name: p.symbol for p in spec.params}
    tau = [sympy.Symbol(f"tau_{f}_{k}", real=True) for f in names for k in range(1, 4)]
    # every input name first: no intermediate may take one (a staged tau_0 once met an input tau_0)
    g.reserve(*(s.name for s in state), *(s.name for s in ref), *(p.name for p in spec.params),
              *(s.name for s in tau), "t", "state", "ref", "params", "tau")
    nq, nc = spec.nq, spec.nc

    say("fingers, contacts, rolling and dynamics")
    fingers = [finger_data(f, g) for f in spec.fingers]
    h = sd.hand_terms(g, fingers, _surface(spec.object_shape), spec.object_mass, spec.object_inertia.matrix(),
                      tuple(spec.gravity), st)

    say("internal force and control law")
    if mode == "heuristic":
        f_N = sd.heuristic_internal_force(g, h.G, h.gram, h.inward, pmap["grasp_force"])
    elif mode == "optimal":
        points = [h.extra[f]["r_o"] for f in names]  # R_o c_o: differences are those of the contact points

        def f_N(f_A):
            return internal.optimal_internal_force(g, f_A, list(h.inward), points,
                                                   [spec.finger_mu(f) - pmap["mu_margin"] for f in spec.fingers],
                                                   pmap["f_min"])
    else:
        f_N = sympy.zeros(3 * nc, 1)
    law = sd.control_law(g, h, st, refs, pmap["kp"], pmap["kv"], f_N)
    f_N = law.f_N

    say("forward dynamics")
    plant = sd.forward_dynamics(g, h, sympy.Matrix(tau))

    say("contact frames")
    obj_frame = space.RigidFrame(h.R_o, sympy.Matrix(st.p))
    frames = []
    for f in names:
        so = h.extra[f]["so"]
        with g.stage(f"contact {f}: point x + R_o c_o (CHS 2.6) and inward normal -R_o n_o"):
            p_o = space.transform_point(g, obj_frame, so.point, f"pc_o_{f}")
        frames.append(sympy.Matrix.vstack(p_o, h.inward[names.index(f)]))

    say("reference trajectory")
    ref_t = reference_trajectory(spec).subs({sympy.Symbol(p.name, real=True): p.symbol for p in spec.params})
    with g.stage("reference p_d, Q_d (from roll, pitch, yaw), v_d, omega_d, a_d, alpha_d (base frame)"):
        ref_t = sympy.Matrix([g.let(f"ref_{k}", e) for k, e in enumerate(ref_t)])

    quantities: dict[str, sympy.Matrix] = {
        "G": h.G, "Gdot": h.Gdot, "Jbar": h.Jbar, "Jbardot": h.Jbardot, "Jbar_inv": h.Jbar_inv, "M": h.M,
        "N": h.N, "M_o": h.M_o, "h_o": h.h_o, "F_g": h.F_g, "b": h.b, "R_o": h.R_o, "Q_dot": h.Q_dot,
        "xi_dot": h.xi_dot, "f_N": f_N, "f_c_cmd": law.f_c, "a": law.A, "W": law.W, "qdd_d": law.qdd_d,
        "e_R": law.errors.e_R, "residual": h.residual,
    }
    for i, f in enumerate(names):
        ex = h.extra[f]
        quantities.update({
            f"J_{f}": ex["J"], f"U_o_{f}": ex["U_o"], f"U_f_{f}": ex["U_f"], f"Jbar_{f}": h.Jbar_blocks[i],
            f"M_{f}": h.M_blocks[i], f"N_{f}": h.N_blocks[i], f"tip_p_{f}": ex["kin"].tip.p,
            f"tip_R_{f}": ex["kin"].tip.R, f"contact_point_o_{f}": frames[i][0:3, 0],
            f"Kroll_{f}": ex["rolling"].K,
            # for drawing: the finger's base, its joint origins and the fingertip frame origin (3 x k)
            f"chain_{f}": sympy.Matrix.hstack(*ex["kin"].chain),
        })

    S = ("state", state, "state vector [p, Q, v, omega, q, qdot, xi_o, xi_f] (layout in the header)")
    R = ("ref", ref, "reference [p_d, Q_d, v_d, omega_d, a_d, alpha_d] (19)")
    P = ("params", params, "runtime parameters")
    T = ("tau", tau, "joint torques (NQ)")
    functions = {
        "control": Function(
            "control", "Computed-torque control law with internal force (ERRATA E8): joint torques that "
            "give the object v_dot = a and omega_dot = alpha.",
            ["e_p = p_d - p, e_v = v_d - v, e_w = omega_d - omega, e_R = (R_d R^T - R R_d^T)^vee / 2",
             "a = a_d + kv e_v + kp e_p,  alpha = alpha_d + kv e_w + kp e_R      (ERRATA E8)",
             "qdd_d = Jbar^-1 (G^T (a, alpha) + Gdot^T X - Jbardot qdot)        (CHS 4.10)",
             "f_c = G^+ (M_o (a, alpha) + (0, omega x I omega) - (m g, 0)) + f_N  (CHS 4.3, ERRATA E8)",
             "tau = M qdd_d + N + Jbar^T f_c                                      (ERRATA E1, E8)",
             FN_DOC[mode]],
            [S, R, P], [("tau", law.tau, "joint torques (NQ)")]),
        "forward_dynamics": Function(
            "forward_dynamics", "Plant dynamics under the rolling constraints: accelerations and "
            "contact forces for given joint torques.",
            ["M_o Xdot + (0, omega x I omega) = G f_c + (m g, 0)    (ERRATA E8)",
             "M qddot + N = tau - Jbar^T f_c                        (CHS 4.5)",
             "Jbar qddot + Jbardot qdot = G^T Xdot + Gdot^T X       (CHS 4.9)",
             "solved as (M_o + G Mc G^T) Xdot = G Jbar^-T (tau - N - M Jbar^-1 b) + F_g - h_o, "
             "Mc = Jbar^-T M Jbar^-1"],
            [S, T, P], [("acc", sympy.Matrix.vstack(plant.Xdot, plant.qdd), "[v_dot(3), omega_dot(3), qddot(NQ)]"),
                        ("fc", plant.f_c, "contact forces (3 NC), finger on object, base frame")]),
        "contact_rates": Function(
            "contact_rates", "Rates of the contact parameters under rolling (ERRATA E7).",
            ["A = (T_o^T T_f)^-1 T_o^T T_o,  K = T_o^T (N_o + N_f A)          (ERRATA E7)",
             "xi_o_dot = K^-1 T_o^T ((omega_f - omega_o) x n),  xi_f_dot = A xi_o_dot"],
            [S, P], [("xi_dot", h.xi_dot, "[xi_o_dot(2 NC), xi_f_dot(2 NC)], (u, v) pairs per contact")]),
        "grasp_map": Function(
            "grasp_map", "The grasp map G (6 x 3NC, row-major: force rows, then moment rows about the centre).",
            ["G = [U_o1^T ... U_oNC^T],  U_oi = [I | -(R_o c_o(xi_oi)) x]   (CHS 3.1, 2.5)"],
            [S, P], [("G", h.G, "grasp map, 6 x 3NC row-major")]),
        "hand_jacobian": Function(
            "hand_jacobian", "The hand Jacobian J-bar (3NC x NQ, row-major, block diagonal).",
            ["Jbar_i = U_fi J_i,  U_fi = [I | -(R_fi c_fi(xi_fi)) x]   (CHS 3.8, 2.5)"],
            [S, P], [("Jbar", h.Jbar, "hand Jacobian, 3NC x NQ row-major")]),
        "reference": Function(
            "reference", "The desired object motion at time t: pose, velocities and accelerations.",
            ["ref = [p_d, Q_d, v_d, omega_d, a_d, alpha_d],  Q_d = q_z(yaw) q_y(pitch) q_x(roll)",
             "omega_d = yaw' e_z + pitch' Rz(yaw) e_y + roll' Rz(yaw) Ry(pitch) e_x (base frame)",
             "a_d = p_d'',  alpha_d = omega_d'"],
            [("t", spec.t, "time (s)"), P], [("ref", ref_t, "[p_d, Q_d, v_d, omega_d, a_d, alpha_d] (19)")]),
        "internal_force": Function(
            "internal_force", "The internal force f_N the control law applies (G f_N = 0).",
            [FN_DOC[mode]],
            [S, R, P], [("fN", f_N, "internal force (3 NC)")]),
        "contact_frames": Function(
            "contact_frames", "Per contact: the contact point and the unit inward object normal "
            "-R_o n_o, base frame (for friction cones and pictures).",
            ["p_ci = p + R_o c_o(xi_oi)   (CHS 2.6)", "n_i = -R_o n_o(xi_oi)"],
            [S, P], [("frames", sympy.Matrix.vstack(*frames), "[p_x, p_y, p_z, n_x, n_y, n_z] per contact (6 NC)")]),
        "grasp_quality": Function(
            "grasp_quality", "Grasp quality for watching singularities at run time (Section 3).",
            ["out[0] = sigma_min(G Jbar^-T)   manipulability index   (CHS 3.12-3.13)",
             "out[1] = sigma_max(G Jbar^-T)   force closure index",
             f"out[2] = cond_2(Jbar)            (singular values of G Jbar^-T by {JACOBI_SWEEPS} unrolled Jacobi "
             "sweeps of the 6x6 Gram matrix; Jbar's 3x3 blocks in closed form)"],
            [S, P], [("out", sd.grasp_quality(g, h), "[sigma_min, sigma_max of G Jbar^-T, cond(Jbar)]")]),
        "constraint_residual": Function(
            "constraint_residual", "Residual of the contact constraints, zero on the grasp manifold.",
            ["p_o - p_f = 0   (CHS 2.6)", "R_o n_o + R_f n_f = 0   (CHS 2.10)"],
            [S, P], [("res", h.residual, "[p_o - p_f (3), R_o n_o + R_f n_f (3)] per contact (6 NC)")]),
    }
    model = HandModel(spec=spec, graph=g, state=state, ref=ref, params=params, tau=tau, t=spec.t,
                      functions=functions, quantities=quantities, internal_force=mode)
    model.derive_seconds = time.perf_counter() - t0
    assert len(state) == 13 + 2 * nq + 4 * nc and len(ref) == 19
    return model
