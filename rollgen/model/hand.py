"""Assemble the whole symbolic hand model from a spec: every memo quantity as a staged Graph,
and the functions of docs/interface.md §3 as (inputs, outputs) over it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import sympy

from ..layout import Layout
from ..spec.load import HandSpec
from ..errors import SpecError
from . import contact, control, dynamics, grasp, internal, kinematics
from . import estimate
from .graph import Graph
from .kinematics import Frame
from .linalg import block_diag, inverse_2x2

# Status codes of every generated function (docs/interface.md §3.3); 0 is success.  Codes 8 and 9 are
# policy limits of NAME_control that exist only when the C is compiled with their macro defined.
STATUS_CODES = {
    "OK": (0, "success"),
    "NONFINITE_INPUT": (1, "an input is NaN or infinite"),
    "NONFINITE_OUTPUT": (2, "an output came out NaN or infinite"),
    "SINGULAR_JBAR": (3, "a <BLOCK> block of the hand Jacobian J-bar is singular: its <COND> condition number exceeds "
                         "<NAME>_SINGULAR_COND_JBAR (finger singularity)"),
    "SINGULAR_GRASP": (4, "G G^T is singular (the grasp map is not onto)"),
    "DEGENERATE_ROLLING": (5, "kappa_o + kappa_f <= 0 at a contact (spatial hands: the relative curvature "
                              "matrix of ERRATA E7 is not positive definite): rolling is undetermined, or the "
                              "fingertip is flatter than the object's concavity and the bodies overlap"),
    "SINGULAR_DYNAMICS": (6, "M_o + G Mc G^T is singular"),
    "INFEASIBLE_INTERNAL_FORCE": (7, "optimal internal force: no f_N keeps every contact in its cone; the "
                                  "outputs use the f_N that minimises the worst violation"),
    "ILL_CONDITIONED_JBAR": (8, "control only, when compiled with -D<NAME>_MAX_COND_JBAR=L: a <BLOCK> block of J-bar "
                                "has <COND> condition number above L (near a finger singularity)"),
    "TORQUE_LIMIT": (9, "control only, when compiled with -D<NAME>_MAX_TORQUE=T: some commanded |tau_i| "
                        "exceeds T"),
    "DEGENERATE_CHART": (10, "a surface chart degenerates at a contact (c_u x c_v = 0, as at a sphere's poles, "
                             "or T_o^T T_f singular): spatial hands only"),
    "INACCURATE_INTERNAL_FORCE": (11, "optimal internal force: the interior-point solver stopped before its "
                                  "tolerance (its iteration limit, or a step rounding would take outside the cones); "
                                  "the outputs use its last iterate: inside the cones when its first phase found a "
                                  "point there, else undecided whether the cones can be met"),
    "EMPTY_FRICTION_CONE": (12, "optimal internal force: mu - mu_margin <= 0 at a contact (a runtime mu_margin "
                            "at or above mu): no cone to keep the force in"),
    "ESTIMATE_NOT_CONVERGED": (13, "estimate only: the contact constraints were not solved to <NAME>_ESTIMATE_TOL "
                               "within <NAME>_ESTIMATE_ITERATIONS steps (the state written is the last iterate)"),
}

# Guard thresholds, emitted as overridable C macros (the CasADi functions apply the double ones).
# SINGULAR_TOL is precision-based (G G^T, M_o + G Mc G^T, the rolling curvature sum; the J-bar
# blocks in neither); SINGULAR_COND_JBAR is one condition-number limit for the 2x2 J-bar blocks that
# both builds apply: beyond it the float build's inverse has lost most of its digits (cond * eps_f
# = 6e-3 at 1e5) and the commanded torques grow like cond (see linalg.inverse_2x2).
SINGULAR_TOL = {"double": 1e-10, "float": 1e-5}
SINGULAR_COND_JBAR = 1e5
INTERNAL_FORCE_MODES = ("none", "heuristic", "optimal")


@dataclass
class Function:
    """One emitted function: named inputs (vectors of symbols, or a scalar symbol) and named
    outputs (matrices of expressions, row-major when flattened)."""

    name: str
    doc: str
    equations: list[str]
    inputs: list[tuple[str, list[sympy.Symbol] | sympy.Symbol, str]]  # (arg, symbols, doc)
    outputs: list[tuple[str, sympy.Matrix, str]]  # (arg, matrix, doc)


def status_codes(dim: int) -> dict[str, tuple[int, str]]:
    """STATUS_CODES with their meanings for a hand of dimension ``dim`` (J-bar's blocks are
    DIM x DIM, tested by the 2-norm condition number in the plane and the Frobenius one in space);
    ``<NAME>`` is left for the emitter."""
    words = {"<BLOCK>": f"{dim}x{dim}", "<COND>": "2-norm" if dim == 2 else "Frobenius"}
    out = {}
    for k, (c, m) in STATUS_CODES.items():
        for key, word in words.items():
            m = m.replace(key, word)
        out[k] = (c, m)
    return out


@dataclass
class HandModel:
    spec: HandSpec
    graph: Graph
    state: list[sympy.Symbol]
    ref: list[sympy.Symbol]
    params: list[sympy.Symbol]
    tau: list[sympy.Symbol]
    t: sympy.Symbol
    functions: dict[str, Function]
    quantities: dict[str, sympy.Matrix]  # named memo quantities for inspection and validation
    kernels: dict[str, Function] = field(default_factory=dict)  # static helpers of the C (not public)
    derive_seconds: float = 0.0
    internal_force: str = "heuristic"
    cache: dict = field(default_factory=dict, repr=False, compare=False)  # emitted artefacts (pipeline)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def nq(self) -> int:
        return self.spec.nq

    @property
    def nc(self) -> int:
        return self.spec.nc

    @property
    def layout(self) -> Layout:
        """Offsets and sizes of every vector of the generated interface (rollgen.layout)."""
        return Layout.of(getattr(self.spec, "space", 2), [len(f.joints) for f in self.spec.fingers])


FN_DOC = {
    "none": "f_N = 0                                             (internal force: none)",
    "heuristic": "f_N = grasp_force (I - G^+ G) f_normal              (Section 5, heuristic)",
    "optimal": "f_N = argmin |f_N| s.t. G f_N = 0, f_n >= f_min, |f_t| <= (mu - mu_margin) f_n (optimal)",
}


def state_names(spec: HandSpec) -> list[str]:
    """State layout (docs/interface.md §2.1): X, Xdot, q, qdot, xi_o, xi_f; fingers in spec order."""
    q = [f"q_{f.name}_{k + 1}" for f in spec.fingers for k in range(len(f.joints))]
    return (["x", "y", "theta", "xdot", "ydot", "thetadot"] + q + [n.replace("q_", "qdot_", 1) for n in q]
            + [f"xi_o_{f.name}" for f in spec.fingers] + [f"xi_f_{f.name}" for f in spec.fingers])


REF_NAMES = ["x_d", "y_d", "theta_d", "xdot_d", "ydot_d", "thetadot_d", "xddot_d", "yddot_d", "thetaddot_d"]


def reference_trajectory(spec: HandSpec) -> sympy.Matrix:
    """ref(t) = [X_d, Xdot_d, Xddot_d] from the spec's desired motion (CHS 4.12)."""
    Xd = sympy.Matrix(spec.trajectory)
    return sympy.Matrix.vstack(Xd, Xd.diff(spec.t), Xd.diff(spec.t, 2))


def constraint_jacobian(g: Graph, residual: sympy.Matrix, unknowns: list) -> sympy.Matrix:
    """d residual / d unknowns through the staged program (forward mode, ``Graph.d``): the
    Jacobian of the contact constraints (CHS 2.6, 2.10) that ``NAME_estimate``'s Gauss-Newton
    steps solve with.  Example: for a disk of radius r at (x, y) touched at polar angle xi_o,
    d(p_o)/d(xi_o) = r (-sin xi_o, cos xi_o)."""
    with g.stage("Jacobian of the contact constraints with respect to (X, xi_o, xi_f) (CHS 2.6, 2.10)"):
        return g.let_matrix("Jc", sympy.Matrix([[g.d(r, u) for u in unknowns] for r in residual]))


def build_model(spec: HandSpec, progress=None, internal_force: str | None = None) -> HandModel:
    """Derive every quantity of the method for ``spec``.  ``progress(msg)`` reports stages;
    ``internal_force`` (none | heuristic | optimal) overrides the spec's mode."""
    t0 = time.perf_counter()
    if getattr(spec, "space", 2) == 3:
        from .spatial_hand import build_spatial_model

        return build_spatial_model(spec, progress, internal_force)
    mode = internal_force or spec.internal_force
    if mode not in INTERNAL_FORCE_MODES:
        raise SpecError("internal_force", f"unknown mode {mode!r} (choose from {', '.join(INTERNAL_FORCE_MODES)})")
    say = progress or (lambda msg: None)
    g = Graph()
    snames = state_names(spec)
    state = [sympy.Symbol(n, real=True) for n in snames]
    ref = [sympy.Symbol(n, real=True) for n in REF_NAMES]
    params = [p.symbol for p in spec.params]
    pmap = {p.name: p.symbol for p in spec.params}
    nq, nc = spec.nq, spec.nc
    tau = [sympy.Symbol(n.replace("q_", "tau_", 1), real=True) for n in snames[6 : 6 + nq]]
    g.reserve(*snames, *REF_NAMES, *(p.name for p in spec.params), *(s.name for s in tau), "t",
              "state", "ref", "params")

    X = sympy.Matrix(state[0:3])
    Xdot = sympy.Matrix(state[3:6])
    q_all, qd_all = state[6 : 6 + nq], state[6 + nq : 6 + 2 * nq]
    xi_o, xi_f = state[6 + 2 * nq : 6 + 2 * nq + nc], state[6 + 2 * nq + nc :]

    say("object frame and curves")
    with g.stage("object orientation R_o"):
        s_th, c_th = g.sincos("theta", X[2])
    obj_frame = Frame(X[0:2, 0], c_th, s_th, X[2])
    gravity = sympy.Matrix(spec.gravity)

    U_o, Jbar_blocks, Jbar_inv_blocks, M_blocks, N_blocks = [], [], [], [], []
    inward, residual, frames_out, rates_o, rates_f, contact_points = [], [], [], [], [], []
    quantities: dict[str, sympy.Matrix] = {}
    k0 = 0
    for i, finger in g.each_finger(spec.fingers):
        fname = finger.name
        say(f"finger {fname}: kinematics, contact, dynamics")
        n = len(finger.joints)
        q, qd = q_all[k0 : k0 + n], qd_all[k0 : k0 + n]
        k0 += n
        kin = kinematics.finger_forward_kinematics(g, finger, q)
        J_i = kinematics.finger_jacobian(g, kin.tip, q, fname)
        co = contact.curve_at(g, spec.object_shape, xi_o[i], f"o_{fname}")
        cf = contact.curve_at(g, finger.tip, xi_f[i], f"f_{fname}")
        r_o = contact.rotated(g, obj_frame, co.point, f"ro_{fname}")
        r_f = contact.rotated(g, kin.tip, cf.point, f"rf_{fname}")
        Uo, Uf = contact.U_matrix(r_o), contact.U_matrix(r_f)
        Jb = contact.hand_jacobian_block(g, Uf, J_i, fname)
        Jb_inv = inverse_2x2(g, Jb, f"Jbar_{fname}", "SINGULAR_JBAR", f"det(J-bar_{fname})")
        with g.stage(f"fingertip angular velocity omega_f = J_{fname}[2,:] qdot"):
            omega_f = g.let(f"omega_f_{fname}", (J_i[2, :] * sympy.Matrix(qd))[0])
        xo, xf = contact.rolling_rates(g, co, cf, Xdot[2], omega_f, fname)
        with g.stage("contact point x_o + R_o c_o (CHS 2.1) and inward normal -R_o n_o"):
            nin = g.let_matrix(f"nin_{fname}", -(obj_frame.R * co.normal))
            p_o = g.let_matrix(f"pc_{fname}", X[0:2, 0] + r_o)
        p_f = kin.tip.p + r_f
        n_f = kin.tip.R * cf.normal
        residual.append(contact.contact_residual(p_o, -nin, p_f, n_f))
        body_frames, bodies = kin.bodies(finger)
        M_i = dynamics.finger_mass_matrix(g, body_frames, bodies, q, fname)
        V_i = dynamics.finger_potential(body_frames, bodies, gravity)
        N_i = dynamics.finger_bias(g, M_i, V_i, [j.damping for j in finger.joints], q, qd, fname)
        U_o.append(Uo)
        Jbar_blocks.append(Jb)
        Jbar_inv_blocks.append(Jb_inv)
        M_blocks.append(M_i)
        N_blocks.append(N_i)
        inward.append(nin)
        contact_points.append(p_o)
        rates_o.append(xo)
        rates_f.append(xf)
        frames_out.append(sympy.Matrix.vstack(p_o, nin))
        quantities.update({
            f"J_{fname}": J_i, f"U_o_{fname}": Uo, f"U_f_{fname}": Uf, f"Jbar_{fname}": Jb,
            f"p_f_{fname}": sympy.Matrix([*kin.tip.p, kin.tip.angle]), f"M_{fname}": M_i, f"N_{fname}": N_i,
            f"kappa_o_{fname}": sympy.Matrix([co.curvature]), f"kappa_f_{fname}": sympy.Matrix([cf.curvature]),
            f"speed_o_{fname}": sympy.Matrix([co.speed]), f"speed_f_{fname}": sympy.Matrix([cf.speed]),
            f"contact_point_o_{fname}": p_o, f"contact_point_f_{fname}": p_f,
            f"link_coms_{fname}": sympy.Matrix([[*c.p, c.angle] for c in kin.link_coms]),
            f"chain_{fname}": sympy.Matrix([[p[0], p[1]] for p in kin.chain]),
            f"tip_frame_{fname}": sympy.Matrix([[kin.tip.p[0], kin.tip.p[1], kin.tip.c, kin.tip.s]]),
        })

    say("grasp map, its derivative and pseudo-inverse")
    G = grasp.grasp_map(U_o)
    Jbar = block_diag(Jbar_blocks)
    Jbar_inv = block_diag(Jbar_inv_blocks)
    xidot = sympy.Matrix(rates_o + rates_f)
    with g.stage("Gdot: chain rule through theta and the contact rates"):
        Gdot = g.let_matrix("Gdot", g.rate(G, {X[2]: Xdot[2], **dict(zip(xi_o, rates_o))}))
    with g.stage("Jbardot: chain rule through q and the contact rates"):
        Jbardot = g.let_matrix(
            "Jbardot", g.rate(Jbar, {**dict(zip(q_all, qd_all)), **dict(zip(xi_f, rates_f))}))
    qdot = sympy.Matrix(qd_all)
    with g.stage("b = Gdot^T Xdot - Jbardot qdot (CHS 4.9)"):
        b = g.let_matrix("b", Gdot.T * Xdot - Jbardot * qdot)
    Gp = grasp.grasp_pinv(g, G)
    M_o = dynamics.object_mass_matrix(spec.object_mass, spec.object_inertia)
    F_g = dynamics.object_gravity_wrench(spec.object_mass, gravity)
    h = control.HandTerms(G=G, Gp=Gp, Jbar=Jbar, Jbar_inv=Jbar_inv, M=block_diag(M_blocks),
                          N=sympy.Matrix.vstack(*N_blocks), M_o=M_o, F_g=F_g, b=b, Xdot=Xdot, qdot=qdot)

    say("control law and internal force")
    a = control.error_acceleration(g, X, Xdot, ref, pmap["kp"], pmap["kv"])
    f_A = control.manipulation_force(g, h, a)
    if mode == "heuristic":
        f_N = grasp.heuristic_internal_force(g, G, Gp, inward, pmap["grasp_force"])
    elif mode == "optimal":
        f_N = internal.optimal_internal_force(g, f_A, inward, contact_points,
                                              [spec.finger_mu(f) - pmap["mu_margin"] for f in spec.fingers],
                                              pmap["f_min"])
    else:
        f_N = sympy.zeros(2 * nc, 1)
    f_c = control.contact_force_command(g, f_A, f_N)
    tau_cmd = control.control_law(g, h, a, f_c)

    quality = grasp.grasp_quality(g, G, Jbar_blocks, Jbar_inv)

    say("forward dynamics")
    Xdd, qdd, fc_plant = control.forward_dynamics(g, h, sympy.Matrix(tau))

    say("reference trajectory")
    ref_t = reference_trajectory(spec).subs({sympy.Symbol(p.name, real=True): p.symbol for p in spec.params})
    with g.stage("reference X_d(t) and its derivatives"):
        ref_t = sympy.Matrix([g.let(f"ref_{k}", e) for k, e in enumerate(ref_t)])

    quantities.update({
        "G": G, "Gdot": Gdot, "Gp": Gp, "Jbar": Jbar, "Jbardot": Jbardot, "Jbar_inv": Jbar_inv,
        "M": h.M, "N": h.N, "M_o": M_o, "xi_dot": xidot, "f_N": f_N, "f_c_cmd": f_c, "a": a, "b": b,
        "residual": sympy.Matrix.vstack(*residual),
    })

    jac = constraint_jacobian(g, quantities["residual"], [*X, *xi_o, *xi_f])
    S, R, P, T = ("state", state, "state vector (layout in the header)"), ("ref", ref, "reference [X_d, Xdot_d, Xddot_d]"), \
        ("params", params, "runtime parameters"), ("tau", tau, "joint torques (NQ)")
    functions = {
        "control": Function(
            "control", "Computed-torque control law with internal force: joint torques that make the "
            "object error obey Eddot + Kv Edot + Kp E = 0.",
            ["tau = M qdd_d + N + Jbar^T f_c                       (ERRATA E1, CHS 4.12)",
             "qdd_d = Jbar^-1 (G^T a + Gdot^T Xdot - Jbardot qdot) (CHS 4.10)",
             "f_c = G^+ (M_o a - F_g) + f_N,  G^+ = G^T (G G^T)^-1  (CHS 4.3)",
             "a = Xd_ddot + Kv (Xd_dot - Xdot) + Kp (Xd - X)      (CHS 4.12)",
             FN_DOC[mode]],
            [S, R, P], [("tau", tau_cmd, "joint torques (NQ)")]),
        "forward_dynamics": Function(
            "forward_dynamics", "Plant dynamics under the rolling constraints: accelerations and "
            "contact forces for given joint torques.",
            ["M_o Xddot = G f_c + F_g                 (CHS 4.1, 4.2)",
             "M qddot + N = tau - Jbar^T f_c          (CHS 4.5)",
             "Jbar qddot + Jbardot qdot = G^T Xddot + Gdot^T Xdot   (CHS 4.9)",
             "solved as (M_o + G Mc G^T) Xddot = G Jbar^-T (tau - N - M Jbar^-1 b) + F_g, Mc = Jbar^-T M Jbar^-1"],
            [S, T, P], [("acc", sympy.Matrix.vstack(Xdd, qdd), "[Xddot(3), qddot(NQ)]"),
                        ("fc", fc_plant, "contact forces (2 NC), finger on object, base frame")]),
        "contact_rates": Function(
            "contact_rates", "Rates of the contact parameters under rolling.",
            ["|c_o'| xi_o_dot = -|c_f'| xi_f_dot                 (ERRATA E2, CHS 2.15)",
             "(kappa_o + kappa_f) |c_o'| xi_o_dot = omega_f - omega_o   (ERRATA E2, CHS 2.17)"],
            [S, P], [("xi_dot", xidot, "[xi_o_dot(NC), xi_f_dot(NC)]")]),
        "grasp_map": Function(
            "grasp_map", "The grasp map G (3 x 2NC, row-major).",
            ["G = [U_o1^T ... U_oNC^T],  U_oi = [I | J R_o c_o(xi_oi)]   (CHS 3.1, 2.13)"],
            [S, P], [("G", G, "grasp map, 3 x 2NC row-major")]),
        "hand_jacobian": Function(
            "hand_jacobian", "The hand Jacobian J-bar (2NC x NQ, row-major, block diagonal).",
            ["Jbar_i = U_fi J_i,  U_fi = [I | J R_fi c_fi(xi_fi)]   (CHS 3.8, 2.13)"],
            [S, P], [("Jbar", Jbar, "hand Jacobian, 2NC x NQ row-major")]),
        "reference": Function(
            "reference", "The desired object motion and its first two derivatives at time t.",
            ["ref = [X_d(t), Xdot_d(t), Xddot_d(t)]"],
            [("t", spec.t, "time (s)"), P], [("ref", ref_t, "[X_d, Xdot_d, Xddot_d] (9)")]),
        "internal_force": Function(
            "internal_force", "The internal force f_N the control law applies (G f_N = 0).",
            [FN_DOC[mode]],
            [S, R, P], [("fN", f_N, "internal force (2 NC)")]),
        "contact_frames": Function(
            "contact_frames", "Per contact: the contact point and the unit inward object normal "
            "-R_o n_o, base frame (for friction cones and pictures).",
            ["p_ci = x_o + R_o c_o(xi_oi)   (CHS 2.1)", "n_i = -R_o n_o(xi_oi)"],
            [S, P], [("frames", sympy.Matrix.vstack(*frames_out), "[p_x, p_y, n_x, n_y] per contact (4 NC)")]),
        "grasp_quality": Function(
            "grasp_quality", "Grasp quality for watching singularities at run time (Section 3).",
            ["out[0] = sigma_min(G Jbar^-T)   manipulability index   (CHS 3.12-3.13)",
             "out[1] = sigma_max(G Jbar^-T)   force closure index",
             "out[2] = cond_2(Jbar)            (closed form, no iteration)"],
            [S, P], [("out", quality, "[sigma_min, sigma_max of G Jbar^-T, cond(Jbar)]")]),
        "constraint_residual": Function(
            "constraint_residual", "Residual of the contact constraints, zero on the grasp manifold.",
            ["p_o - p_f = 0   (CHS 2.6)", "R_o n_o + R_f n_f = 0   (CHS 2.10)"],
            [S, P], [("res", quantities["residual"], "[p_o - p_f (2), R_o n_o + R_f n_f (2)] per contact (4 NC)")]),
        "constraint_jacobian": Function(
            "constraint_jacobian", "Jacobian of the contact-constraint residual with respect to the "
            "unknowns of the state estimate, z = (x, y, theta, xi_o, xi_f), at fixed joint angles.",
            ["J = d[p_o - p_f; R_o n_o + R_f n_f] / d(x, y, theta, xi_o (NC), xi_f (NC))   (CHS 2.6, 2.10)"],
            [S, P], [("jac", jac, "4 NC x (3 + 2 NC), row-major")]),
    }
    say("state estimate: the Gauss-Newton step")
    kernels = estimate.kernels(estimate.EstimateModel(g, state, nq, nc, quantities, jac), params)
    model = HandModel(spec=spec, graph=g, state=state, ref=ref, params=params, tau=tau, t=spec.t,
                      functions=functions, quantities=quantities, internal_force=mode, kernels=kernels)
    model.derive_seconds = time.perf_counter() - t0
    return model
