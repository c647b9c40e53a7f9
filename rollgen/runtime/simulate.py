"""Closed-loop simulation on the compiled C: control -> forward dynamics -> contact rates, fixed
step RK4 in the C harness (templates/runtime/simulate.c.jinja), and the numbers a user checks:
tracking error against the linear error dynamics, constraint residual, friction cones."""

from __future__ import annotations

import ctypes
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RollgenError
from ..layout import Layout
from .assemble import block_conds, hand_size
from .build import status_meaning
from .quaternion import error_angle


@dataclass
class Trajectory:
    t: np.ndarray
    state: np.ndarray  # (K, NSTATE)
    tau: np.ndarray  # (K, NQ)
    fc: np.ndarray  # (K, DIM NC) plant contact forces
    ref: np.ndarray  # (K, NREF)
    fN: np.ndarray  # (K, DIM NC) internal force of the control law
    frames: np.ndarray  # (K, 2 DIM NC) contact point and inward normal per contact
    jbar: np.ndarray  # (K, DIM NC NQ)
    residual: np.ndarray  # (K, 2 DIM NC)
    flag: np.ndarray  # (K, 1) the control law's status: 0, 7 (infeasible) or 11 (inaccurate optimal internal force)
    status: int = 0
    stop: dict | None = None  # why the run ended early: see ``stop_report``


MAX_STEPS = 2_000_000  # recorded samples per run (about 1.2 GB of trajectory for the memo hands)

# Harness stop codes (templates/runtime/simulate.c.jinja): a watched limit was passed.
STOP_CODES = {-1: "contact-constraint residual", -2: "cond(J-bar) of a finger", -3: "joint speed"}
FIRMWARE_STOP = -4  # a sampled loop (runtime.sampled): the controller's side refused to go on


@dataclass(frozen=True)
class Limits:
    """What a physically meaningful run stays within; the first sample past one ends the run.

    residual: contact-constraint residual (CHS 2.6, 2.10), relative: the contact points may
        drift apart by ``residual`` times the hand's size (``hand_size``), the unit normals by
        ``residual``.  The rolling constraints are enforced exactly, so a healthy run stays near
        round-off; a grasp leaving its manifold (a fingertip larger than a concavity, a motion
        the fingers cannot follow) passes this at once.
    cond_jbar: 2-norm condition number of each finger's block of J-bar (a finger near a
        singularity commands unbounded torques).
    joint_speed: |qdot| in rad/s for revolute joints and in hand sizes per second for prismatic
        ones."""

    residual: float = 1e-6
    cond_jbar: float = 1e4
    joint_speed: float = 100.0

    def vector(self, man: dict, size: float) -> np.ndarray:
        """The harness's limits array for a hand of the given size (m)."""
        speeds = [self.joint_speed * (size if kind == "prismatic" else 1.0)
                  for f in man["fingers"] for kind in f["joints"]]
        return np.array([self.residual * size, self.residual, self.cond_jbar, *speeds], dtype=float)


def record_widths(lay: Layout) -> dict[str, int]:
    """Columns of each recorded quantity per sample (the Trajectory's fields, in order)."""
    z = lay.sizes()
    return dict(state=lay.nstate, tau=lay.nq, fc=z["fc"], ref=lay.nref, fN=z["fc"], frames=z["frames"],
                jbar=z["jbar_rows"] * lay.nq, residual=z["residual"], flag=1)


def run_harness(lib_path: Path, man: dict, x0: np.ndarray, params: np.ndarray, dt: float, duration: float,
                limits: np.ndarray, project: bool = True, progress: bool = False) -> Trajectory:
    """Integrate from x0 over [0, duration] with step dt in the C harness, in chunks (for a
    progress bar); stops early at the first nonzero status or the first sample past ``limits``
    (``Limits.vector``)."""
    lib = ctypes.CDLL(str(lib_path))
    fn = getattr(lib, f"{man['name']}_sim_run")
    dp = ctypes.POINTER(ctypes.c_double)
    fn.restype = ctypes.c_int
    fn.argtypes = [dp, dp, ctypes.c_double, ctypes.c_double, ctypes.c_long, ctypes.c_int] + [dp] * 11 + \
                  [ctypes.POINTER(ctypes.c_long)]
    nsteps = int(round(duration / dt))
    widths = record_widths(Layout.from_manifest(man))
    rec = {k: np.full((nsteps + 1, w), np.nan) for k, w in widths.items()}
    p = np.ascontiguousarray(params, dtype=float)
    x = np.ascontiguousarray(x0, dtype=float)
    chunks = max(1, min(50, nsteps // 200))
    bounds = np.linspace(0, nsteps, chunks + 1).astype(int)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=nsteps, unit="step", desc=f"simulate {man['name']}", file=sys.stderr, leave=False)
    lim = np.ascontiguousarray(limits, dtype=float)
    stop = np.zeros(3)
    status, filled = 0, 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        n = int(b - a)
        bufs = {k: np.empty((n + 1, w)) for k, w in widths.items()}
        done = ctypes.c_long(0)
        status = fn(x.ctypes.data_as(dp), p.ctypes.data_as(dp), a * dt, dt, n, int(project),
                    *[bufs[k].ctypes.data_as(dp) for k in widths], lim.ctypes.data_as(dp), stop.ctypes.data_as(dp),
                    ctypes.byref(done))
        m = int(done.value)
        for k in widths:
            rec[k][a : a + m] = bufs[k][:m]
        filled = a + m
        if bar:
            bar.update(n)
        if status != 0:
            break
        x = np.ascontiguousarray(bufs["state"][n])
    if bar:
        bar.close()
    K = filled
    t = np.arange(K) * dt
    traj = Trajectory(t, *(rec[k][:K] for k in widths), status=status)
    if status != 0:
        traj.stop = stop_report(traj, man, status, stop, lim, dt)
    return traj


def first_violation(traj: Trajectory, man: dict, limits: np.ndarray) -> tuple[int, int, np.ndarray] | None:
    """(sample, stop code, stop) of the first recorded sample past ``limits``, by the harness's
    rule (residual, then cond(J-bar_i), then joint speed); None if the run stays within them.
    The CasADi path, which has no harness, is watched with this."""
    lay = Layout.from_manifest(man)
    nq, nc, d = lay.nq, lay.nc, lay.dim
    res = np.abs(traj.residual.reshape(len(traj.t), nc, 2 * d))
    dp, dn = res[:, :, :d].max(axis=2), res[:, :, d:].max(axis=2)
    conds = np.array([block_conds(man, j) for j in traj.jbar]).reshape(len(traj.t), nc)
    qd_all = traj.state[:, lay.state["qdot"]]
    qd = np.abs(qd_all)
    with np.errstate(invalid="ignore"):
        bad_res = ~(dp <= limits[0]) | ~(dn <= limits[1])
        bad_cond = ~(conds <= limits[2])
        bad_speed = ~(qd <= limits[3:3 + nq])
    for k in range(len(traj.t)):
        if bad_res[k].any():
            i = int(np.argmax(bad_res[k]))
            pos = not dp[k, i] <= limits[0]
            return k, -1, np.array([i, dp[k, i] if pos else dn[k, i], 0.0 if pos else 1.0])
        if bad_cond[k].any():
            i = int(np.argmax(bad_cond[k]))
            return k, -2, np.array([i, conds[k, i], 0.0])
        if bad_speed[k].any():
            j = int(np.argmax(bad_speed[k]))
            return k, -3, np.array([j, qd_all[k, j], 0.0])
    return None


def stop_report(traj: Trajectory, man: dict, status: int, stop: np.ndarray, limits: np.ndarray, dt: float) -> dict:
    """Why and where a run ended early: time, which finger (and joint), which limit, the value."""
    fingers = [f["name"] for f in man["fingers"]]
    joints = [(f["name"], k + 1) for f in man["fingers"] for k in range(len(f["joints"]))]
    k = len(traj.t) - 1
    if status in STOP_CODES:
        i = int(stop[0])
        doc = {"t": float(traj.t[k]), "step": k, "limit": STOP_CODES[status], "value": float(stop[1])}
        if status == -1:
            normal = bool(stop[2])
            doc.update(finger=fingers[i], threshold=float(limits[1] if normal else limits[0]),
                       what="unit normals not opposite (CHS 2.10)" if normal else "contact points apart (CHS 2.6), m")
        elif status == -2:
            doc.update(finger=fingers[i], threshold=float(limits[2]))
        else:
            doc.update(finger=joints[i][0], joint=joints[i][1], threshold=float(limits[3 + i]),
                       what="rad/s" if man["fingers"][fingers.index(joints[i][0])]["joints"][joints[i][1] - 1]
                       == "revolute" else "m/s")
        return doc
    # a generated function refused a state inside step k -> k+1: name the likeliest finger
    doc = {"t": float(traj.t[k] + dt) if k >= 0 else 0.0, "step": k + 1, "limit": status_meaning(man, status)}
    if k >= 0 and status == man["status"]["SINGULAR_JBAR"]["code"]:
        conds = block_conds(man, traj.jbar[k])
        doc.update(finger=fingers[int(np.argmax(conds))], value=float(max(conds)))
    return doc


def describe_stop(stop: dict) -> str:
    """One line for the console: when, which finger, which limit."""
    where = f"finger '{stop['finger']}'" if "finger" in stop else "the hand"
    if "joint" in stop:
        where += f", joint {stop['joint']}"
    text = f"stopped at t = {stop['t']:.4g} s (step {stop['step']}): {where}: {stop['limit']}"
    if "threshold" in stop:
        text += f" {abs(stop['value']):.3g} past the limit {stop['threshold']:.3g}"
        if stop.get("what"):
            text += f" ({stop['what']})"
    elif "value" in stop:
        text += f" ({stop.get('what', 'cond(J-bar) just before')} {stop['value']:.3g})"
    return text


def contact_mu(man: dict) -> np.ndarray:
    """Each contact's friction coefficient: the finger's ``mu`` if it has one, else the hand's."""
    return np.array([float(f.get("mu", man["mu"])) for f in man["fingers"]])


def friction_ratios(traj: Trajectory, man: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per step and contact: the normal force f_n = f . n (n the inward object normal) and the
    friction ratio |f_t| / (mu f_n), infinite when f_n <= 0 (docs/interface.md §1.5, §7)."""
    return cone_ratios(traj.fc, traj.frames, contact_mu(man), man.get("space", 2))


def cone_ratios(fc: np.ndarray, frames: np.ndarray, mu, dim: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(f_n, friction ratio) from contact forces (K, DIM NC) and contact frames (K, 2 DIM NC)
    (point, inward unit normal n per contact): f_n = f . n, f_t = f - f_n n, ratio
    |f_t| / (mu f_n) with mu one value or one per contact (CHS 3.3)."""
    fc, frames = np.atleast_2d(fc), np.atleast_2d(frames)
    K, nc = fc.shape[0], fc.shape[1] // dim
    f = fc.reshape(K, nc, dim)
    n = frames.reshape(K, nc, 2 * dim)[:, :, dim:]
    fn = np.sum(f * n, axis=2)
    ft = np.linalg.norm(f - fn[:, :, None] * n, axis=2)
    mu = np.broadcast_to(np.asarray(mu, float), (nc,))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(fn > 0, ft / (mu[None, :] * fn), np.inf)
    return fn, ratio


def linear_error_prediction(E0: np.ndarray, Ed0: np.ndarray, kp: float, kv: float, t: np.ndarray) -> np.ndarray:
    """E(t) of Eddot + kv Edot + kp E = 0 from E(0), Edot(0) (CHS 4.15), per coordinate, in
    closed form: with a = -kv/2 and w^2 = kp - kv^2/4,

        E(t) = e^(a t) (E0 C(t) + (Ed0 - a E0) S(t)),

    C = cos(w t), S = sin(w t)/w (underdamped); cosh, sinh/|w| (overdamped); 1, t (critical,
    the memo's kp = 25, kv = 10).  Example: kp = 25, kv = 10, E0 = 1, Ed0 = 0 gives
    (1 + 5 t) e^(-5 t)."""
    t = np.asarray(t, float)[:, None]
    a = -0.5 * kv
    w2 = kp - 0.25 * kv * kv
    if abs(w2) <= 1e-12 * kp:
        C, S = np.ones_like(t), t
    elif w2 > 0:
        w = np.sqrt(w2)
        C, S = np.cos(w * t), np.sin(w * t) / w
    else:
        w = np.sqrt(-w2)
        C, S = np.cosh(w * t), np.sinh(w * t) / w
    return np.exp(a * t) * (np.asarray(E0)[None, :] * C + (np.asarray(Ed0) - a * np.asarray(E0))[None, :] * S)


def tracking_errors(traj: Trajectory, lay: Layout) -> dict[str, np.ndarray]:
    """Per sample: position error p_d - p (m) and orientation error (planar theta_d - theta;
    spatial the angle of R_d R^T, rad), and their rates where the error dynamics are linear
    (CHS 4.15: the planar pose, the spatial position)."""
    pos, ori = lay.state["position"], lay.state["orientation"]
    pd = slice(0, lay.dim)
    od = slice(lay.dim, lay.npose)
    tw = lay.ref["twist_d"]
    e_p = traj.ref[:, pd] - traj.state[:, pos]
    ed_p = traj.ref[:, tw][:, :lay.dim] - traj.state[:, lay.state["velocity"]]
    if lay.dim == 2:
        e_o = traj.ref[:, od] - traj.state[:, ori]
        ed_o = traj.ref[:, tw][:, 2:] - traj.state[:, lay.state["angular_velocity"]]
        return {"position": e_p, "orientation": e_o[:, 0], "linear": np.hstack([e_p, e_o]),
                "linear_rate": np.hstack([ed_p, ed_o])}
    return {"position": e_p, "orientation": error_angle(traj.ref[:, od], traj.state[:, ori]),
            "linear": e_p, "linear_rate": ed_p}


def summarize(traj: Trajectory, man: dict, params: np.ndarray, wall: float) -> dict:
    lay = Layout.from_manifest(man)
    nq, nc, d = lay.nq, lay.nc, lay.dim
    kp, kv = float(params[0]), float(params[1])
    err = tracking_errors(traj, lay)
    E = err["linear"]
    pred = linear_error_prediction(E[0], err["linear_rate"][0], kp, kv, traj.t)
    fn, ratio = friction_ratios(traj, man)
    outside = np.any(ratio > 1, axis=1)
    conds = [np.linalg.cond(j.reshape(d * nc, nq)) for j in traj.jbar]
    fN_norm = np.linalg.norm(traj.fN, axis=1)
    names = [f["name"] for f in man["fingers"]]
    res = np.abs(traj.residual.reshape(len(traj.t), nc, 2 * d))
    e_pos = np.linalg.norm(err["position"], axis=1)
    e_ori = np.abs(err["orientation"])
    return {
        "hand": man["name"],
        "space": d,
        "duration": float(traj.t[-1]) if len(traj.t) else 0.0,
        "dt": float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else None,
        "grasp_force": float(params[2]),
        "status": int(traj.status),
        "status_meaning": (STOP_CODES[traj.status] + " past its limit") if traj.status in STOP_CODES
        else traj.stop["limit"] if traj.status == FIRMWARE_STOP else status_meaning(man, traj.status),
        "stop": traj.stop,
        "max_tracking_error": float(max(np.max(np.abs(err["position"])), np.max(e_ori))),
        "final_tracking_error": float(max(np.max(np.abs(err["position"][-1])), e_ori[-1])),
        "max_position_error_m": float(np.max(e_pos)),
        "final_position_error_m": float(e_pos[-1]),
        "max_orientation_error_rad": float(np.max(e_ori)),
        "final_orientation_error_rad": float(e_ori[-1]),
        "max_deviation_from_linear_error_dynamics": float(np.max(np.abs(E - pred))),
        "linear_error_dynamics_of": "pose (x, y, theta)" if d == 2 else "position p (E8: orientation is not linear)",
        "max_constraint_residual": float(np.max(np.abs(traj.residual))),
        "max_contact_drift_m": float(np.max(res[:, :, :d])),
        "max_normal_drift": float(np.max(res[:, :, d:])),
        "worst_friction_ratio": [float(np.max(ratio[:, i])) for i in range(nc)],
        "fraction_outside_cone": float(np.mean(outside)),
        "min_normal_force": float(np.min(fn)),
        "max_cond_jbar": float(np.max(conds)),
        "max_internal_force": float(np.max(fN_norm)),
        "mean_internal_force": float(np.mean(fN_norm)),
        "loss_of_contact_steps": [int(np.sum(fn[:, i] <= 0)) for i in range(nc)],
        "infeasible_internal_force_steps": int(np.sum(traj.flag == man["status"]["INFEASIBLE_INTERNAL_FORCE"]["code"])),
        "inaccurate_internal_force_steps": int(np.sum(traj.flag == man["status"]["INACCURATE_INTERNAL_FORCE"]["code"])),
        "slip_steps": [int(np.sum((ratio[:, i] > 1) & (fn[:, i] > 0))) for i in range(nc)],
        "first_cone_violation": _first_cone_violation(traj.t, fn, ratio, names),
        "contacts": names,
        "steps": int(len(traj.t) - 1),
        "wall_time_s": float(wall),
    }


def _first_cone_violation(t: np.ndarray, fn: np.ndarray, ratio: np.ndarray, names: list[str]) -> dict | None:
    """When and where a contact force first leaves its friction cone: the contact would separate
    (f_n <= 0) or slip (|f_t| > mu f_n).  The simulation enforces rolling, so such a run is an
    idealisation a real hand could not follow."""
    bad = ratio > 1
    if not bad.any():
        return None
    k = int(np.argmax(bad.any(axis=1)))
    i = int(np.argmax(bad[k]))
    kind = "separates (f_n <= 0)" if fn[k, i] <= 0 else "slips (|f_t| > mu f_n)"
    return {"t": float(t[k]), "contact": names[i], "kind": kind, "f_n": float(fn[k, i]),
            "friction_ratio": float(ratio[k, i]) if np.isfinite(ratio[k, i]) else None}


def write_outputs(out: Path, traj: Trajectory, man: dict, summary: dict) -> None:
    """DIR/trajectory.csv and DIR/summary.json."""
    names = [f["name"] for f in man["fingers"]]
    lay = Layout.from_manifest(man)
    _, ratio = friction_ratios(traj, man)
    tau_names = [n.replace("q_", "tau_", 1) for n in man["state"][lay.state["q"]]]
    fc_names = [f"fc_{n}_{c}" for n in names for c in "xyz"[:lay.dim]]
    cols = ["t", *man["state"], *tau_names, *fc_names, *[f"friction_ratio_{n}" for n in names]]
    data = np.column_stack([traj.t, traj.state, traj.tau, traj.fc, ratio])
    np.savetxt(out / "trajectory.csv", data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def check_steps(duration: float, dt: float) -> None:
    """--dt and --duration make a run that fits in memory."""
    if not dt > 0 or not duration > 0:
        raise RollgenError("--dt and --duration must be > 0")
    if duration / dt > MAX_STEPS:
        raise RollgenError(f"--duration {duration:g} at --dt {dt:g} is {duration / dt:.3g} steps; a run records "
                           f"every step and takes at most {MAX_STEPS:.0e} -- shorten it or take larger steps")


def simulate(lib_path: Path, man: dict, x0, params, dt: float, duration: float, progress: bool = False,
             project: bool = True, limits: Limits = Limits(), size: float | None = None) -> tuple[Trajectory, dict]:
    """The closed loop from x0, watched against ``limits`` (scaled by the hand ``size``, m;
    default: computed from x0 by ``hand_size``)."""
    check_steps(duration, dt)
    if size is None:
        from .build import CFunctions

        size = hand_size(man, CFunctions(lib_path, man).grasp_map, np.asarray(x0, float), np.asarray(params, float))
    t0 = time.perf_counter()
    traj = run_harness(lib_path, man, x0, params, dt, duration, limits.vector(man, size), project=project,
                       progress=progress)
    wall = time.perf_counter() - t0
    if len(traj.t) < 2:
        why = describe_stop(traj.stop) if traj.stop else ""
        if traj.status in STOP_CODES:
            raise RollgenError(f"the initial state is already past a limit: {why}")
        raise RollgenError(f"the simulation could not take a step from the initial state: status "
                           f"{traj.status}, {status_meaning(man, traj.status)}" + (f"; {why}" if why else ""))
    summary = summarize(traj, man, np.asarray(params, float), wall)
    summary["hand_size_m"] = size
    summary["limits"] = {"residual": limits.residual, "cond_jbar": limits.cond_jbar, "joint_speed": limits.joint_speed}
    return traj, summary
