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
import scipy.linalg

from ..errors import RollgenError
from .build import status_meaning


@dataclass
class Trajectory:
    t: np.ndarray
    state: np.ndarray  # (K, NSTATE)
    tau: np.ndarray  # (K, NQ)
    fc: np.ndarray  # (K, 2NC) plant contact forces
    ref: np.ndarray  # (K, 9)
    fN: np.ndarray  # (K, 2NC) internal force of the control law
    frames: np.ndarray  # (K, 4NC) contact point and inward normal per contact
    jbar: np.ndarray  # (K, 2NC*NQ)
    residual: np.ndarray  # (K, 4NC)
    flag: np.ndarray  # (K, 1) the control law's status: 0, or 7 (infeasible optimal internal force)
    status: int = 0


def run_harness(lib_path: Path, man: dict, x0: np.ndarray, params: np.ndarray, dt: float, duration: float,
                project: bool = True, progress: bool = False) -> Trajectory:
    """Integrate from x0 over [0, duration] with step dt in the C harness, in chunks (for a
    progress bar); stops early at the first nonzero status."""
    lib = ctypes.CDLL(str(lib_path))
    fn = getattr(lib, f"{man['name']}_sim_run")
    dp = ctypes.POINTER(ctypes.c_double)
    fn.restype = ctypes.c_int
    fn.argtypes = [dp, dp, ctypes.c_double, ctypes.c_double, ctypes.c_long, ctypes.c_int] + [dp] * 9 + \
                  [ctypes.POINTER(ctypes.c_long)]
    nq, nc, ns = man["nq"], man["nc"], man["nstate"]
    nsteps = int(round(duration / dt))
    widths = dict(state=ns, tau=nq, fc=2 * nc, ref=9, fN=2 * nc, frames=4 * nc, jbar=2 * nc * nq, residual=4 * nc,
                  flag=1)
    rec = {k: np.full((nsteps + 1, w), np.nan) for k, w in widths.items()}
    p = np.ascontiguousarray(params, dtype=float)
    x = np.ascontiguousarray(x0, dtype=float)
    chunks = max(1, min(50, nsteps // 200))
    bounds = np.linspace(0, nsteps, chunks + 1).astype(int)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=nsteps, unit="step", desc=f"simulate {man['name']}", file=sys.stderr, leave=False)
    status, filled = 0, 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        n = int(b - a)
        bufs = {k: np.empty((n + 1, w)) for k, w in widths.items()}
        done = ctypes.c_long(0)
        status = fn(x.ctypes.data_as(dp), p.ctypes.data_as(dp), a * dt, dt, n, int(project),
                    *[bufs[k].ctypes.data_as(dp) for k in widths], ctypes.byref(done))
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
    return Trajectory(t, *(rec[k][:K] for k in widths), status=status)


def friction_ratios(traj: Trajectory, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Per step and contact: the normal force f_n = f . n (n the inward object normal) and the
    friction ratio |f_t| / (mu f_n), infinite when f_n <= 0 (CONVENTIONS 1)."""
    return cone_ratios(traj.fc, traj.frames, mu)


def cone_ratios(fc: np.ndarray, frames: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """(f_n, friction ratio) from contact forces (K, 2NC) and contact frames (K, 4NC)."""
    fc, frames = np.atleast_2d(fc), np.atleast_2d(frames)
    K, nc = fc.shape[0], fc.shape[1] // 2
    f = fc.reshape(K, nc, 2)
    n = frames.reshape(K, nc, 4)[:, :, 2:4]
    fn = np.sum(f * n, axis=2)
    ft = f[:, :, 0] * (-n[:, :, 1]) + f[:, :, 1] * n[:, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(fn > 0, np.abs(ft) / (mu * fn), np.inf)
    return fn, ratio


def linear_error_prediction(E0: np.ndarray, Ed0: np.ndarray, kp: float, kv: float, t: np.ndarray) -> np.ndarray:
    """E(t) of Eddot + kv Edot + kp E = 0 from E(0), Edot(0) (CHS 4.15), per coordinate."""
    A = np.array([[0.0, 1.0], [-kp, -kv]])
    out = np.empty((len(t), len(E0)))
    for k, tk in enumerate(t):
        Phi = scipy.linalg.expm(A * tk)
        out[k] = Phi[0, 0] * E0 + Phi[0, 1] * Ed0
    return out


def summarize(traj: Trajectory, man: dict, params: np.ndarray, wall: float) -> dict:
    nq, nc = man["nq"], man["nc"]
    kp, kv = float(params[0]), float(params[1])
    E = traj.ref[:, 0:3] - traj.state[:, 0:3]
    Ed = traj.ref[:, 3:6] - traj.state[:, 3:6]
    pred = linear_error_prediction(E[0], Ed[0], kp, kv, traj.t)
    fn, ratio = friction_ratios(traj, man["mu"])
    outside = np.any(ratio > 1, axis=1)
    conds = [np.linalg.cond(j.reshape(2 * nc, nq)) for j in traj.jbar]
    fN_norm = np.linalg.norm(traj.fN, axis=1)
    names = [f["name"] for f in man["fingers"]]
    return {
        "hand": man["name"],
        "duration": float(traj.t[-1]) if len(traj.t) else 0.0,
        "dt": float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else None,
        "grasp_force": float(params[2]),
        "status": int(traj.status),
        "status_meaning": status_meaning(man, traj.status),
        "max_tracking_error": float(np.max(np.abs(E))),
        "final_tracking_error": float(np.max(np.abs(E[-1]))),
        "max_deviation_from_linear_error_dynamics": float(np.max(np.abs(E - pred))),
        "max_constraint_residual": float(np.max(np.abs(traj.residual))),
        "worst_friction_ratio": [float(np.max(ratio[:, i])) for i in range(nc)],
        "fraction_outside_cone": float(np.mean(outside)),
        "min_normal_force": float(np.min(fn)),
        "max_cond_jbar": float(np.max(conds)),
        "max_internal_force": float(np.max(fN_norm)),
        "mean_internal_force": float(np.mean(fN_norm)),
        "loss_of_contact_steps": [int(np.sum(fn[:, i] <= 0)) for i in range(nc)],
        "infeasible_internal_force_steps": int(np.sum(traj.flag == man["status"]["INFEASIBLE_INTERNAL_FORCE"]["code"])),
        "slip_steps": [int(np.sum((ratio[:, i] > 1) & (fn[:, i] > 0))) for i in range(nc)],
        "contacts": names,
        "steps": int(len(traj.t) - 1),
        "wall_time_s": float(wall),
    }


def write_outputs(out: Path, traj: Trajectory, man: dict, summary: dict) -> None:
    """DIR/trajectory.csv and DIR/summary.json."""
    names = [f["name"] for f in man["fingers"]]
    _, ratio = friction_ratios(traj, man["mu"])
    tau_names = [n.replace("q_", "tau_", 1) for n in man["state"][6 : 6 + man["nq"]]]
    fc_names = [f"fc_{n}_{c}" for n in names for c in ("x", "y")]
    cols = ["t", *man["state"], *tau_names, *fc_names, *[f"friction_ratio_{n}" for n in names]]
    data = np.column_stack([traj.t, traj.state, traj.tau, traj.fc, ratio])
    np.savetxt(out / "trajectory.csv", data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def simulate(lib_path: Path, man: dict, x0, params, dt: float, duration: float, progress: bool = False,
             project: bool = True) -> tuple[Trajectory, dict]:
    if not dt > 0 or not duration > 0:
        raise RollgenError("--dt and --duration must be > 0")
    t0 = time.perf_counter()
    traj = run_harness(lib_path, man, x0, params, dt, duration, project=project, progress=progress)
    wall = time.perf_counter() - t0
    if len(traj.t) < 2:
        raise RollgenError(f"the simulation could not take a step from the initial state: status "
                           f"{traj.status}, {status_meaning(man, traj.status)}")
    return traj, summarize(traj, man, np.asarray(params, float), wall)
