"""Closed-loop simulation on the CasADi Functions: the C harness's RK4 step and velocity
projection, written once with the casadi.Functions and run with ``mapaccum`` over all steps (one
call into CasADi's virtual machine). A cross-check of the C path."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..layout import Layout
from . import quaternion
from .simulate import Limits, Trajectory, first_violation, record_widths, stop_report, summarize


def pose_rate_sx(x, lay: Layout):
    """d/dt of the pose as CasADi expressions: planar (xdot, ydot, thetadot); spatial
    (v, 1/2 (0, omega) * Q) by ``quaternion.rate``."""
    vel, w = x[lay.state["velocity"]], x[lay.state["angular_velocity"]]
    if lay.dim == 2:
        return ca.vertcat(vel, w)
    return ca.vertcat(vel, *quaternion.rate(x[lay.state["orientation"]], w))


def _step_functions(fns: dict, man: dict):
    lay = Layout.from_manifest(man)
    S, d, ntw = lay.state, lay.dim, lay.ntwist
    x = ca.SX.sym("x", lay.nstate)
    t = ca.SX.sym("t")
    dt = ca.SX.sym("dt")
    p = ca.SX.sym("p", len(man["params"]))

    def rhs(xx, tt):
        ref = fns["reference"](tt, p)
        tau = fns["control"](xx, ref, p)
        acc, fc = fns["forward_dynamics"](xx, tau, p)
        xid = fns["contact_rates"](xx, p)
        return ca.vertcat(pose_rate_sx(xx, lay), acc[0:ntw], xx[S["qdot"]], acc[ntw:], xid), tau, fc, ref

    k1, tau, fc, ref = rhs(x, t)
    k2 = rhs(x + dt / 2 * k1, t + dt / 2)[0]
    k3 = rhs(x + dt / 2 * k2, t + dt / 2)[0]
    k4 = rhs(x + dt * k3, t + dt)[0]
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if d == 3:  # the quaternion back onto the unit sphere, as the C harness does
        Q = xn[S["orientation"]]
        xn = ca.vertcat(xn[0:S["orientation"].start], Q / ca.norm_2(Q), xn[S["orientation"].stop:])
    # project the finger velocities onto Jbar qdot = G^T Xdot (CHS 4.8), block by block
    G = fns["grasp_map"](xn, p)
    J = fns["hand_jacobian"](xn, p)
    v = ca.mtimes(G.T, xn[S["twist"]])
    qd = [ca.solve(J[lay.rows_of(i), lay.joints_of(i)], v[lay.rows_of(i)]) for i in range(lay.nc)]
    xn = ca.vertcat(xn[0:S["qdot"].start], *qd, xn[S["qdot"].stop:])
    rec = ca.vertcat(x, tau, fc, ref, fns["internal_force"](x, ref, p), fns["contact_frames"](x, p),
                     ca.reshape(fns["hand_jacobian"](x, p).T, -1, 1), fns["constraint_residual"](x, p))
    step = ca.Function("step", [x, t, dt, p], [xn, rec])
    record = ca.Function("record", [x, t, p], [ca.substitute(rec, dt, 0)])
    widths = record_widths(lay)
    return step, record, [w for k, w in widths.items() if k != "flag"]


def simulate_casadi(fns: dict, man: dict, x0, params, dt: float, duration: float, limits: Limits = Limits(),
                    size: float = 1.0):
    """(Trajectory, summary) of the closed loop on the CasADi Functions, cut at the first sample
    past ``limits`` (for a hand of ``size`` m) as the C harness would stop there."""
    t_start = time.perf_counter()
    step, record, widths = _step_functions(fns, man)
    n = int(round(duration / dt))
    sim = step.mapaccum("sim", n, [0], [0])
    times = dt * np.arange(n)
    X, R = sim(x0, times.reshape(1, -1), dt, ca.repmat(params, 1, n))
    R = np.hstack([np.array(R), np.array(record(X[:, -1], n * dt, params))]).T
    cols = np.cumsum([0] + widths)
    parts = [R[:, a:b] for a, b in zip(cols[:-1], cols[1:])]
    parts.append(np.zeros((len(R), 1)))  # CasADi Functions report no status
    traj = Trajectory(dt * np.arange(n + 1), *parts, status=0)
    bad = ~np.all(np.isfinite(R), axis=1)
    if bad.any():  # CasADi has no status codes: a singular step gives non-finite values
        k = int(np.argmax(bad))
        code = man["status"]["NONFINITE_OUTPUT"]["code"]
        traj = Trajectory(traj.t[:k], *(q[:k] for q in parts), status=code)
        traj.stop = stop_report(traj, man, code, np.zeros(3), limits.vector(man, size), dt)
    lim = limits.vector(man, size)
    hit = first_violation(traj, man, lim)
    if hit is not None:
        k, code, stop = hit
        traj = Trajectory(traj.t[:k + 1], *(q[:k + 1] for q in parts), status=code)
        traj.stop = stop_report(traj, man, code, stop, lim, dt)
    wall = time.perf_counter() - t_start
    return traj, summarize(traj, man, np.asarray(params, float), wall)
