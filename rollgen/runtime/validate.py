"""Validation of generated code at seeded random consistent states.

Checks, each with its worst error over the states and a stated tolerance:
- every generated function against the SymPy model evaluated numerically (relative 1e-10) -- a
  consistency check: both evaluate the same staged graph, so it catches emitter and printer
  errors, not modelling errors; the physics is checked by the independent references below;
- G and J-bar against finite differences of the material contact-point velocities (CHS 2.5, 3.8);
- Gdot and J-bar-dot (the model's) against differences of the C's G and J-bar along the motion;
- the acceleration constraint (CHS 4.9) of the C plant, by differences along the motion;
- the contact rates, through the constraint residual staying O(h^2) (ERRATA E2): the measured
  order (log-log slope over h, 2h, 4h, where the residual is far above round-off);
- the closed-loop identity Xddot = Xd_ddot + Kv Edot + Kp E (ERRATA E1, CHS 4.15).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from ..layout import Layout
from . import quaternion

H = 1e-6
CLOSED_LOOP = {2: "closed loop: Xddot = Xd_ddot + Kv Edot + Kp E (E1)",
               3: "closed loop: (v_dot, omega_dot) = (a, alpha) with e_R (E8)"}
ORDER_FLOOR = 1e-10  # residuals below this are round-off, not a measurable O(h^2) term
# The optimal internal force comes from an iterative solver: two builds of it agree to its
# stopping tolerance (an iterate one step apart near the optimum), not to round-off.
SOLVER_AGREEMENT = 1e-7


@dataclass
class Check:
    name: str
    worst: float
    tol: float
    note: str = ""

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.worst) and self.worst <= self.tol)


def _rel(a, b) -> float:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def pose_rate(lay: Layout, x: np.ndarray) -> np.ndarray:
    """d/dt of the pose from the state's twist: planar (xdot, ydot, thetadot); spatial
    (v, Q_dot = 1/2 (0, omega) * Q)."""
    vel = x[lay.state["velocity"]]
    w = x[lay.state["angular_velocity"]]
    if lay.dim == 2:
        return np.concatenate([vel, w])
    return np.concatenate([vel, quaternion.rate(x[lay.state["orientation"]], w)])


def _motion(lay: Layout, c, x: np.ndarray, params, acc=None) -> np.ndarray:
    """d(state)/dt: pose rate, qdot, contact rates, and (if given) the accelerations."""
    S = lay.state
    v = np.zeros_like(x)
    v[S["pose"]] = pose_rate(lay, x)
    v[S["q"]] = x[S["qdot"]]
    v[S["xi"]] = c.contact_rates(x, params)
    if acc is not None:
        v[S["twist"]] = acc[:lay.ntwist]
        v[S["qdot"]] = acc[lay.ntwist:]
    return v


def commanded_acceleration(lay: Layout, x: np.ndarray, ref: np.ndarray, kp: float, kv: float) -> np.ndarray:
    """The object acceleration the control law commands, computed here from the state and the
    reference alone: planar Xd_ddot + kv Edot + kp E (CHS 4.15, ERRATA E1); spatial (ERRATA E8)
    a = a_d + kv (v_d - v) + kp (p_d - p), alpha = alpha_d + kv (omega_d - omega) + kp e_R,
    e_R = (R_d R^T - R R_d^T)^vee / 2 with R, R_d from the quaternions."""
    S, R = lay.state, lay.ref
    E_twist = ref[R["twist_d"]] - x[S["twist"]]
    if lay.dim == 2:
        return ref[R["accel_d"]] + kv * E_twist + kp * (ref[R["pose_d"]] - x[S["pose"]])
    pd = ref[R["pose_d"]]
    Rd, Ro = quaternion.rotation(pd[3:]), quaternion.rotation(x[S["orientation"]])
    M = Rd @ Ro.T - Ro @ Rd.T
    e_R = 0.5 * np.array([M[2, 1], M[0, 2], M[1, 0]])
    return ref[R["accel_d"]] + kv * E_twist + kp * np.concatenate([pd[:3] - x[S["position"]], e_R])


def validate(man: dict, c, model, quantities: Callable, states: list[np.ndarray], params: np.ndarray,
             times: np.ndarray) -> list[Check]:
    """Run every check; ``c`` is the compiled C (CFunctions), ``model`` the SymPy model's Python
    callables with the same methods, ``quantities(state, params)`` -> [Gdot, Jbardot]."""
    lay = Layout.from_manifest(man)
    nq, nc, d, z, S = lay.nq, lay.nc, lay.dim, lay.sizes(), lay.state
    worst: dict[str, float] = {}

    def record(name, err):
        worst[name] = max(worst.get(name, 0.0), float(err) if np.isfinite(err) else np.inf)

    measured_order = 0
    for x, t in zip(states, times):
        ref = c.reference(t, params)
        record("reference: C vs SymPy", _rel(ref, model.reference(t, params)))
        tau = c.control(x, ref, params)
        record("control: C vs SymPy", _rel(tau, model.control(x, ref, params)))
        acc, fc = c.forward_dynamics(x, tau, params)
        macc, mfc = model.forward_dynamics(x, tau, params)
        record("forward_dynamics: C vs SymPy", max(_rel(acc, macc), _rel(fc, mfc)))
        for fn in ("contact_rates", "grasp_map", "hand_jacobian", "contact_frames", "constraint_residual"):
            record(f"{fn}: C vs SymPy", _rel(getattr(c, fn)(x, params), getattr(model, fn)(x, params)))
        record("internal_force: C vs SymPy", _rel(c.internal_force(x, ref, params), model.internal_force(x, ref, params)))

        G = c.grasp_map(x, params).reshape(z["g_rows"], z["g_cols"])
        Jb = c.hand_jacobian(x, params).reshape(z["jbar_rows"], nq)

        def p_obj(y):
            return c.contact_frames(y, params).reshape(nc, 2 * d)[:, :d].ravel()

        def p_tip(y):
            return p_obj(y) - c.constraint_residual(y, params).reshape(nc, 2 * d)[:, :d].ravel()

        vo = np.zeros_like(x)
        vo[S["pose"]] = pose_rate(lay, x)
        fd = (p_obj(x + H * vo) - p_obj(x - H * vo)) / (2 * H)
        record("G^T Xdot vs FD of object contact points (CHS 3.1)", _rel(G.T @ x[S["twist"]], fd))
        vq = np.zeros_like(x)
        vq[S["q"]] = x[S["qdot"]]
        fd = (p_tip(x + H * vq) - p_tip(x - H * vq)) / (2 * H)
        record("Jbar qdot vs FD of fingertip contact points (CHS 3.8)", _rel(Jb @ x[S["qdot"]], fd))

        v = _motion(lay, c, x, params)
        Gd, Jbd = quantities(x, params)
        fdG = (c.grasp_map(x + H * v, params) - c.grasp_map(x - H * v, params)) / (2 * H)
        fdJ = (c.hand_jacobian(x + H * v, params) - c.hand_jacobian(x - H * v, params)) / (2 * H)
        record("Gdot vs FD of G along the motion", _rel(Gd, fdG.reshape(Gd.shape)))
        record("Jbardot vs FD of Jbar along the motion", _rel(Jbd, fdJ.reshape(Jbd.shape)))

        va = _motion(lay, c, x, params, acc)

        def vel_constraint(y):
            Gy = c.grasp_map(y, params).reshape(z["g_rows"], z["g_cols"])
            Jy = c.hand_jacobian(y, params).reshape(z["jbar_rows"], nq)
            return Jy @ y[S["qdot"]] - Gy.T @ y[S["twist"]]

        h2 = 1e-5
        dv = (vel_constraint(x + h2 * va) - vel_constraint(x - h2 * va)) / (2 * h2)
        record("acceleration constraint of the plant (CHS 4.9), FD", float(np.max(np.abs(dv))) / max(1.0, float(np.max(np.abs(acc)))))

        res = lambda y: float(np.max(np.abs(c.constraint_residual(y, params))))  # noqa: E731
        h0 = 1e-3
        while res(x + h0 * v) < ORDER_FLOOR and h0 < 0.1:  # a step long enough to see the h^2 term
            h0 *= 4
        hs = np.array([4 * h0, 2 * h0, h0])
        r = np.array([res(x + h * v) for h in hs])
        if np.all(r >= ORDER_FLOOR):
            measured_order += 1
            slope = float(np.polyfit(np.log(hs), np.log(r), 1)[0])
            record("contact rates: order of the residual in h (|slope - 2|; O(h^2))", abs(slope - 2.0))

        a = commanded_acceleration(lay, x, ref, params[0], params[1])
        record(CLOSED_LOOP[lay.dim], _rel(acc[:lay.ntwist], a))

    if not measured_order:  # never passes by default: the order must have been measured somewhere
        record("contact rates: order of the residual in h (|slope - 2|; O(h^2))", np.inf)
    tols = {
        "C vs SymPy": 1e-10,
        "FD of object": 1e-7,
        "FD of fingertip": 1e-7,
        "along the motion": 1e-6,
        "acceleration constraint": 1e-6,
        "order of the residual": 0.15,
        "closed loop": 1e-9,
    }
    iterative = man.get("internal_force") == "optimal"
    checks = []
    for name, err in worst.items():
        tol = next(v for k, v in tols.items() if k in name)
        note = "consistency: the same staged graph" if "C vs SymPy" in name else ""
        if iterative and name.split(":")[0] in ("control", "internal_force"):
            tol, note = SOLVER_AGREEMENT, note + "; iterative solver: agreement to its tolerance"
        if "order of the residual" in name:
            note = f"measured at {measured_order} of {len(states)} states"
        checks.append(Check(name, err, tol, note))
    return checks


def table(checks: list[Check]) -> str:
    w = max(len(c.name) for c in checks)
    lines = [f"{'check':<{w}}  {'worst error':>12}  {'tolerance':>10}  result", "-" * (w + 36)]
    for c in checks:
        lines.append(f"{c.name:<{w}}  {c.worst:>12.3e}  {c.tol:>10.1e}  {'ok' if c.ok else 'FAIL'}"
                     + (f"  ({c.note})" if c.note else ""))
    return "\n".join(lines)


def as_json(checks: list[Check], samples: int) -> dict:
    return {"samples": samples, "passed": all(c.ok for c in checks),
            "checks": [{**asdict(c), "ok": c.ok} for c in checks]}


def validate_casadi(man: dict, c, fns: dict, quantities: Callable, states: list[np.ndarray], params: np.ndarray,
                    times: np.ndarray) -> list[Check]:
    """CasADi Functions against the C (relative 1e-10), and CasADi's algorithmic derivatives of
    G and J-bar along the motion (through the contact rates) against the symbolic Gdot, Jbardot."""
    import casadi as ca

    from .casadi_sim import pose_rate_sx

    lay = Layout.from_manifest(man)
    x = ca.SX.sym("x", lay.nstate)
    p = ca.SX.sym("p", len(params))
    v = ca.vertcat(pose_rate_sx(x, lay), ca.SX.zeros(lay.ntwist), x[lay.state["qdot"]], ca.SX.zeros(lay.nq),
                   fns["contact_rates"](x, p))
    ad = ca.Function("ad", [x, p], [ca.jtimes(fns["grasp_map"](x, p), x, v),
                                    ca.jtimes(fns["hand_jacobian"](x, p), x, v)])
    worst = {"CasADi vs C (all functions)": 0.0, "CasADi AD: dG/dt along the motion vs symbolic Gdot": 0.0,
             "CasADi AD: dJbar/dt along the motion vs symbolic Jbardot": 0.0}
    for xs, t in zip(states, times):
        ref = c.reference(t, params)
        tau = c.control(xs, ref, params)
        pairs = [
            (fns["reference"](t, params), c.reference(t, params)),
            (fns["control"](xs, ref, params), tau),
            (ca.vertcat(*fns["forward_dynamics"](xs, tau, params)), np.concatenate(c.forward_dynamics(xs, tau, params))),
            (fns["internal_force"](xs, ref, params), c.internal_force(xs, ref, params)),
        ]
        for fn in ("contact_rates", "contact_frames", "constraint_residual"):
            pairs.append((fns[fn](xs, params), getattr(c, fn)(xs, params)))
        pairs.append((np.array(fns["grasp_map"](xs, params)).ravel(), c.grasp_map(xs, params)))
        pairs.append((np.array(fns["hand_jacobian"](xs, params)).ravel(), c.hand_jacobian(xs, params)))
        err = max(_rel(np.array(a, dtype=float).ravel(), b) for a, b in pairs)
        worst["CasADi vs C (all functions)"] = max(worst["CasADi vs C (all functions)"], err)
        Gd_ad, Jd_ad = ad(xs, params)
        Gd, Jbd = quantities(xs, params)
        worst["CasADi AD: dG/dt along the motion vs symbolic Gdot"] = max(
            worst["CasADi AD: dG/dt along the motion vs symbolic Gdot"], _rel(np.array(Gd_ad), Gd))
        worst["CasADi AD: dJbar/dt along the motion vs symbolic Jbardot"] = max(
            worst["CasADi AD: dJbar/dt along the motion vs symbolic Jbardot"], _rel(np.array(Jd_ad), Jbd))
    tol = SOLVER_AGREEMENT if man.get("internal_force") == "optimal" else 1e-10
    return [Check(k, v, tol if k.startswith("CasADi vs C") else 1e-10) for k, v in worst.items()]
