"""The generated controller in closed loop with MuJoCo: a physics plant rollgen did not derive.

rollgen's own simulator integrates the controller's model with rolling enforced exactly, so
contacts there can neither slip nor separate.  Here the plant is MuJoCo's soft-contact dynamics
of the hand as ``rollgen mjcf`` writes it: the contacts may slip, separate and penetrate, and
the plant's parameters may differ from the controller's.

Every control period (zero-order hold; MuJoCo integrates at its own ``timestep`` in between):

1. read MuJoCo's state: the object pose and twist, the joint positions and rates;
2. estimate the contact coordinates xi_o, xi_f -- the pair of points, one on each curve or
   surface, whose normals are opposite and whose difference lies along the normal (the closest
   points, or the deepest ones under penetration) -- by Gauss-Newton on the generated
   ``constraint_residual`` with the normal component of the point difference left out, warm
   started from the previous period (``estimate_contacts``);
3. call the generated C controller on that state and apply its torques (clipped to
   ``torque_limit`` if given) for the period.

What is recorded, per period and contact: MuJoCo's contact (present or not), the gap along the
normal (> 0 separated), the slip velocity (the tangential velocity of the fingertip's material
point relative to the object's at the contact), MuJoCo's contact force and friction ratio, and
the force the controller commanded (the ideal plant's contact force for the applied torques,
``forward_dynamics``).

A contact whose slip path (the integral of the slip speed) exceeds ``SLIP_LIMIT`` hand sizes has
slipped: the grasp is no longer the one the controller planned, and the run is a failure (it goes
on, so the pictures show what followed).  A run stops, and says where and when, at the first of: a contact separated by more than
``LOSS_GAP`` hand sizes (the grasp is lost: past this the controller commands huge torques at a
state it no longer describes), a non-finite value, a controller status other than the soft ones
(7, 11), or MuJoCo's own warnings (instability)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import RollgenError
from ..layout import Layout
from . import quaternion
from .sampled import Firmware, LoopOptions, estimate_summary

LOSS_GAP = 1e-3  # a contact is lost once its gap exceeds this many hand sizes
SLIP_LIMIT = 1e-2  # a contact has slipped once its slip path exceeds this many hand sizes
ESTIMATE_ITERATIONS = 4  # chord steps per Jacobian (the iteration stops at ESTIMATE_TOL) ...
ESTIMATE_JACOBIANS = 3  # ... and Jacobians per period
ESTIMATE_TOL = 1e-11  # step size, in units of the contact parameters, that ends the iteration
FD_STEP = 1e-7  # finite-difference step of the estimator's Jacobian (contact parameters)


class PlantError(RollgenError):
    """The MuJoCo plant cannot run (MuJoCo missing, or the model does not load)."""


def import_mujoco():
    try:
        import mujoco
    except ImportError:
        raise PlantError("the MuJoCo plant needs the 'mujoco' package: pip install 'rollgen[mujoco]' "
                         "(or pip install mujoco)") from None
    return mujoco


@dataclass
class PlantRun:
    """What a MuJoCo run recorded, one row per control period (t = k / control_rate)."""

    t: np.ndarray
    state: np.ndarray  # (K, NSTATE): MuJoCo's pose, twist, q, qdot and the estimated xi
    ref: np.ndarray  # (K, NREF)
    tau: np.ndarray  # (K, NQ) applied (after clipping)
    in_contact: np.ndarray  # (K, NC) MuJoCo has a contact for the pair
    gap: np.ndarray  # (K, NC) m, > 0 separated (from the estimated contact points)
    slip: np.ndarray  # (K, NC, DIM) m/s, tangential velocity of the tip's point relative to the object's
    fc: np.ndarray  # (K, DIM NC) MuJoCo's contact force, finger on object, base frame
    fc_cmd: np.ndarray  # (K, DIM NC) the commanded one (the ideal plant's for the applied torques)
    fN: np.ndarray  # (K, DIM NC) the control law's internal force
    frames: np.ndarray  # (K, 2 DIM NC) estimated contact point and inward normal
    seen: np.ndarray  # (K, NSTATE) the state the controller saw (MuJoCo's, or NAME_estimate's)
    offset: np.ndarray  # (K, NC) m, MuJoCo's contact point from the estimated one (NaN: no contact)
    flag: np.ndarray  # (K,) the controller's status
    stop: dict | None = None
    wall: float = 0.0
    mujoco_seconds: float = 0.0  # wall time inside mj_step


class MujocoPlant:
    """A compiled MJCF hand in MuJoCo, read and written in rollgen's state layout."""

    def __init__(self, xml: str, man: dict):
        mj = import_mujoco()
        self.mj = mj
        try:
            self.m = mj.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise PlantError(f"MuJoCo refused the model: {exc}") from None
        self.d = mj.MjData(self.m)
        self.man, self.lay = man, Layout.from_manifest(man)
        jid = lambda n: mj.mj_name2id(self.m, mj.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
        bid = lambda n: mj.mj_name2id(self.m, mj.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        gid = lambda n: mj.mj_name2id(self.m, mj.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        names = [f"q_{f['name']}_{k + 1}" for f in man["fingers"] for k in range(len(f["joints"]))]
        ids = [jid(n) for n in names]
        if min(ids) < 0:
            raise PlantError("the MJCF model does not have the spec's joints; regenerate it with rollgen mjcf")
        self.qadr, self.vadr = self.m.jnt_qposadr[ids], self.m.jnt_dofadr[ids]
        if [int(self.m.actuator_trnid[a, 0]) for a in range(self.m.nu)] != ids:
            raise PlantError("the MJCF model's motors do not drive the finger joints in the state's order; "
                             "regenerate it with rollgen mjcf")
        if self.lay.dim == 2:
            o = [jid(n) for n in ("object_x", "object_y", "object_theta")]
            self.oq, self.ov = self.m.jnt_qposadr[o], self.m.jnt_dofadr[o]
        else:
            o = jid("object")
            self.oq = np.arange(self.m.jnt_qposadr[o], self.m.jnt_qposadr[o] + 7)
            self.ov = np.arange(self.m.jnt_dofadr[o], self.m.jnt_dofadr[o] + 6)
        self.object_body = bid("object")
        self.tip_bodies = [bid(f"{f['name']}_tip") for f in man["fingers"]]
        self.tip_geoms = [gid(f"{f['name']}_tip_geom") for f in man["fingers"]]
        self.object_geom = gid("object_geom")
        self.mu = np.array([self.m.pair_friction[i, 0] for i in range(self.m.npair)])

    # -- state ------------------------------------------------------------------------------
    def set_state(self, x: np.ndarray) -> None:
        lay, d = self.lay, self.d
        d.qpos[:] = self.m.qpos0
        d.qvel[:] = 0
        d.qpos[self.qadr] = x[lay.state["q"]]
        d.qvel[self.vadr] = x[lay.state["qdot"]]
        if lay.dim == 2:
            d.qpos[self.oq] = x[lay.state["pose"]]
            d.qvel[self.ov] = x[lay.state["twist"]]
        else:
            Q = x[lay.state["orientation"]]
            d.qpos[self.oq] = np.r_[x[lay.state["position"]], Q]
            # MuJoCo's free joint takes omega in the body frame
            w_body = quaternion.rotation(Q).T @ x[lay.state["angular_velocity"]]
            d.qvel[self.ov] = np.r_[x[lay.state["velocity"]], w_body]
        self.mj.mj_forward(self.m, d)

    def read(self, xi: np.ndarray) -> np.ndarray:
        """rollgen's state from MuJoCo's (poses after mj_forward), with contact coordinates xi."""
        lay, d = self.lay, self.d
        x = np.zeros(lay.nstate)
        x[lay.state["q"]] = d.qpos[self.qadr]
        x[lay.state["qdot"]] = d.qvel[self.vadr]
        if lay.dim == 2:
            x[lay.state["pose"]] = d.qpos[self.oq]
            x[lay.state["twist"]] = d.qvel[self.ov]
        else:
            q = d.qpos[self.oq]
            Q = q[3:] / np.linalg.norm(q[3:])
            x[lay.state["position"]], x[lay.state["orientation"]] = q[:3], Q
            v = d.qvel[self.ov]
            x[lay.state["velocity"]] = v[:3]
            x[lay.state["angular_velocity"]] = quaternion.rotation(Q) @ v[3:]
        x[lay.state["xi"]] = xi
        return x

    # -- contacts ---------------------------------------------------------------------------
    def contacts(self) -> tuple[np.ndarray, np.ndarray, list]:
        """Per pair: MuJoCo has a contact (bool), its force on the object (base frame, summed
        over the pair's contacts) and the contact points."""
        mj, m, d, dim = self.mj, self.m, self.d, self.lay.dim
        nc = len(self.tip_geoms)
        present = np.zeros(nc, bool)
        force = np.zeros((nc, 3))
        points: list = [None] * nc
        f6 = np.zeros(6)
        for k in range(d.ncon):
            con = d.contact[k]
            pair = {int(con.geom1), int(con.geom2)}
            if self.object_geom not in pair:
                continue
            (tip,) = pair - {self.object_geom}
            if tip not in self.tip_geoms:
                continue
            i = self.tip_geoms.index(tip)
            mj.mj_contactForce(m, d, k, f6)
            frame = con.frame.reshape(3, 3)  # rows: the normal (from geom1 to geom2), the tangents
            # the force on geom2 along the frame; MuJoCo may order a pair's geoms either way
            sign = 1.0 if int(con.geom2) == self.object_geom else -1.0
            force[i] += sign * (frame.T @ f6[:3])
            present[i] = True
            points[i] = np.array(con.pos)
        return present, force[:, :dim], points

    def point_velocity(self, body: int, point: np.ndarray) -> np.ndarray:
        jacp = np.zeros((3, self.m.nv))
        self.mj.mj_jac(self.m, self.d, jacp, None, point, body)
        return jacp @ self.d.qvel


def estimate_contacts(c, man: dict, x: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """xi (xi_o then xi_f) from the pose, joint angles and the warm start x[xi], by Gauss-Newton
    on the contact constraints (CHS 2.6, 2.10) with the normal part of p_o - p_f left out: the
    two points whose normals are opposite and whose difference lies along the normal.  The
    Jacobian is taken by finite differences at the warm start and kept for a few steps (the chord
    method: from the previous period's coordinates one or two steps converge), then renewed; each contact's residual depends
    only on its own coordinates, so one perturbation of every contact's j-th coordinate gives
    all Jacobian columns j at once.  Returns (xi, gap) with gap
    = (p_o - p_f) . n_in per contact (> 0 separated, < 0 penetrating)."""
    lay = Layout.from_manifest(man)
    nc, dim, nxi = lay.nc, lay.dim, lay.nxi
    sl = lay.state["xi"]
    x = x.copy()

    def residual(xv):
        r = np.asarray(c.constraint_residual(xv, params), float).reshape(nc, 2, dim)
        fr = np.asarray(c.contact_frames(xv, params), float).reshape(nc, 2, dim)
        n = fr[:, 1, :]
        dp = r[:, 0, :]
        gap = np.sum(dp * n, axis=1)
        return np.concatenate([dp - gap[:, None] * n, r[:, 1, :]], axis=1), gap  # (nc, 2 dim)

    # the coordinates of contact i: xi_o,i (nxi) then xi_f,i (nxi)
    cols = [[sl.start + i * nxi + j for j in range(nxi)] + [sl.start + nc * nxi + i * nxi + j for j in range(nxi)]
            for i in range(nc)]
    cols = np.array(cols)  # (nc, 2 nxi)
    r0, gap = residual(x)
    for _ in range(ESTIMATE_JACOBIANS):
        J = np.zeros((nc, 2 * dim, 2 * nxi))
        for j in range(2 * nxi):  # a finite-difference Jacobian, kept for the chord steps
            xp = x.copy()
            xp[cols[:, j]] += FD_STEP
            J[:, :, j] = (residual(xp)[0] - r0) / FD_STEP
        pinv = [np.linalg.pinv(J[i]) for i in range(nc)]
        for _ in range(ESTIMATE_ITERATIONS):
            worst = 0.0
            for i in range(nc):
                step = -pinv[i] @ r0[i]
                x[cols[i]] += step
                worst = max(worst, float(np.max(np.abs(step))))
            r0, gap = residual(x)
            if worst < ESTIMATE_TOL:
                return x[sl], gap
    return x[sl], gap


def run(plant: MujocoPlant, c, man: dict, x0: np.ndarray, params: np.ndarray, duration: float,
        options: LoopOptions, size: float, progress: bool = False) -> PlantRun:
    """The closed loop on MuJoCo from rollgen's assembled state x0 (see the module's docstring)."""
    mj, m, d = plant.mj, plant.m, plant.d
    lay = plant.lay
    nc, dim = lay.nc, lay.dim
    period = 1.0 / options.control_rate
    sub = max(1, int(round(period / m.opt.timestep)))
    if abs(sub * m.opt.timestep - period) > 1e-9 * period:
        raise RollgenError(f"--control-rate {options.control_rate:g} Hz: the period must be a whole number of "
                           f"MuJoCo steps of {m.opt.timestep:g} s")
    steps = int(math.floor(duration / period + 1e-9))
    firmware = Firmware(c, man, params, options, size, x0)
    plant.set_state(x0)
    xi = np.asarray(x0[lay.state["xi"]], float)
    rec = {k: [] for k in ("t", "state", "ref", "tau", "in_contact", "gap", "slip", "fc", "fc_cmd", "fN", "frames",
                           "offset", "flag", "seen")}
    stop = None
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=steps, unit="period", desc=f"mujoco {man['name']}", file=sys.stderr, leave=False)
    t_wall = time.perf_counter()
    t_mj = 0.0
    names = [f["name"] for f in man["fingers"]]
    for k in range(steps + 1):
        t = k * period
        x = plant.read(xi)
        xi, gap = estimate_contacts(c, man, x, params)
        x[lay.state["xi"]] = xi
        present, force, points = plant.contacts()
        frames = np.asarray(c.contact_frames(x, params), float)
        fr = frames.reshape(nc, 2, dim)
        slip = np.zeros((nc, dim))
        offset = np.full(nc, np.nan)
        for i in range(nc):
            if points[i] is not None:
                offset[i] = np.linalg.norm(points[i][:dim] - fr[i, 0])
            p = points[i] if points[i] is not None else np.r_[fr[i, 0], np.zeros(3 - dim)]
            v = plant.point_velocity(plant.tip_bodies[i], p) - plant.point_velocity(plant.object_body, p)
            n = np.r_[fr[i, 1], np.zeros(3 - dim)]
            slip[i] = (v - np.dot(v, n) * n)[:dim]
        cmd = firmware.command(k, x)
        _, fouts = c.call("forward_dynamics", x, cmd.applied, params)
        for key, val in (("t", t), ("state", x), ("ref", cmd.ref), ("tau", cmd.applied), ("in_contact", present), ("gap", gap),
                         ("slip", slip), ("fc", force.ravel()), ("fc_cmd", np.asarray(fouts[1], float)),
                         ("fN", cmd.fN), ("frames", frames), ("offset", offset), ("flag", cmd.status),
                         ("seen", cmd.seen)):
            rec[key].append(val)
        lost = np.flatnonzero(gap > LOSS_GAP * size)
        if not np.all(np.isfinite(x)):
            stop = {"t": t, "step": k, "limit": "non-finite MuJoCo state"}
        elif lost.size:
            i = int(lost[0])
            stop = {"t": t, "step": k, "limit": "contact lost", "finger": names[i], "value": float(gap[i]),
                    "threshold": LOSS_GAP * size, "what": "gap between the fingertip and the object, m"}
        elif (why := firmware.refusal(cmd)) is not None:
            stop = {"t": t, "step": k, "limit": why}
        if stop or k == steps:
            break
        d.ctrl[:] = cmd.applied
        t1 = time.perf_counter()
        for _ in range(sub):
            mj.mj_step(m, d)
        t_mj += time.perf_counter() - t1
        mj.mj_forward(m, d)  # body poses of the new state (mj_step leaves them one step behind)
        if any(d.warning[i].number > 0 for i in (mj.mjtWarning.mjWARN_BADQACC, mj.mjtWarning.mjWARN_BADQPOS,
                                                  mj.mjtWarning.mjWARN_BADQVEL)):
            stop = {"t": t + period, "step": k + 1, "limit": "MuJoCo reported an unstable simulation"}
            break
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    arrays = {k: np.array(v) for k, v in rec.items()}
    return PlantRun(arrays["t"], arrays["state"], arrays["ref"], arrays["tau"], arrays["in_contact"].astype(bool),
                    arrays["gap"], arrays["slip"], arrays["fc"], arrays["fc_cmd"], arrays["fN"], arrays["frames"], arrays["seen"], arrays["offset"],
                    arrays["flag"].astype(int), stop, time.perf_counter() - t_wall, t_mj)


@dataclass
class Comparison:
    """The MuJoCo run against rollgen's ideal one at the same times."""

    max_position_deviation_m: float
    max_orientation_deviation_rad: float


def deviation_from_ideal(run_: PlantRun, ideal_t: np.ndarray, ideal_state: np.ndarray, lay: Layout) -> Comparison:
    """max over the MuJoCo run's times of |p - p_ideal| and the orientation difference, with the
    ideal trajectory interpolated linearly (its step is much finer than the pose changes)."""
    K = len(run_.t)
    keep = run_.t <= ideal_t[-1] + 1e-12
    pos = lay.state["position"]
    ip = np.column_stack([np.interp(run_.t[keep], ideal_t, ideal_state[:, j])
                          for j in range(pos.start, pos.stop)])
    dp = np.linalg.norm(run_.state[keep][:, pos] - ip, axis=1)
    ori = lay.state["orientation"]
    io = np.column_stack([np.interp(run_.t[keep], ideal_t, ideal_state[:, j]) for j in range(ori.start, ori.stop)])
    if lay.dim == 2:
        do = np.abs(run_.state[keep][:, ori][:, 0] - io[:, 0])
    else:
        do = quaternion.error_angle(io / np.linalg.norm(io, axis=1, keepdims=True), run_.state[keep][:, ori])
    return Comparison(float(dp.max()) if K else math.nan, float(do.max()) if K else math.nan)


def _first_slip(t: np.ndarray, steps: np.ndarray, limit: float, names: list[str]) -> dict | None:
    """When and where a contact's slip path first passes ``limit`` (m), or None."""
    path = np.cumsum(steps, axis=0)
    over = path > limit
    if not over.any():
        return None
    k = int(np.argmax(over.any(axis=1)))
    i = int(np.argmax(over[k]))
    return {"t": float(t[k]), "contact": names[i], "slip_path_m": float(path[k, i]), "limit_m": limit}


def trajectory_of(run_: PlantRun):
    """The run as a ``simulate.Trajectory`` (for the pictures): MuJoCo's contact forces as fc."""
    from .simulate import Trajectory

    K = len(run_.t)
    return Trajectory(run_.t, run_.state, run_.tau, run_.fc, run_.ref, run_.fN, run_.frames,
                      np.full((K, 1), np.nan), np.full((K, 1), np.nan), run_.flag.reshape(K, 1).astype(float))


def summarize(run_: PlantRun, man: dict, mu_plant: np.ndarray, size: float, ideal: Comparison | None,
              options: LoopOptions) -> dict:
    """The numbers of a MuJoCo run (see docs/interface.md §8 for each key)."""
    from .simulate import cone_ratios, tracking_errors

    lay = Layout.from_manifest(man)
    nc, dim = lay.nc, lay.dim
    names = [f["name"] for f in man["fingers"]]
    K = len(run_.t)
    period = 1.0 / options.control_rate
    err = tracking_errors(run_, lay)
    e_pos = np.linalg.norm(err["position"], axis=1)
    e_ori = np.abs(err["orientation"])
    fn, ratio = cone_ratios(run_.fc, run_.frames, mu_plant, dim)
    settled = np.arange(K) >= 1  # at t = 0 MuJoCo's soft contacts carry no force yet
    touching = run_.in_contact & settled[:, None]
    slip_speed = np.linalg.norm(run_.slip, axis=2)  # (K, nc)
    net = np.linalg.norm(run_.slip.sum(axis=0) * period, axis=1)
    path = slip_speed.sum(axis=0) * period
    first_sep = []
    for i in range(nc):
        gone = np.flatnonzero(~run_.in_contact[1:, i])
        first_sep.append(float(run_.t[1 + gone[0]]) if gone.size else None)
    cmd = run_.fc_cmd.reshape(K, nc, dim)
    got = run_.fc.reshape(K, nc, dim)
    scale = max(float(np.max(np.linalg.norm(cmd, axis=2))), 1e-300)
    return {
        "hand": man["name"],
        "plant": "mujoco",
        "control_rate_hz": options.control_rate,
        "torque_limit": options.torque_limit,
        "delay_periods": options.delay,
        "duration": float(run_.t[-1]) if K else 0.0,
        "periods": K - 1,
        "stop": run_.stop,
        "max_tracking_error": float(max(np.max(np.abs(err["position"])), np.max(e_ori))),
        "final_tracking_error": float(max(np.max(np.abs(err["position"][-1])), e_ori[-1])),
        "max_position_error_m": float(np.max(e_pos)),
        "max_orientation_error_rad": float(np.max(e_ori)),
        "max_deviation_from_ideal_m": ideal.max_position_deviation_m if ideal else None,
        "max_orientation_deviation_from_ideal_rad": ideal.max_orientation_deviation_rad if ideal else None,
        "contacts": names,
        "fraction_in_contact": [float(np.mean(run_.in_contact[1:, i])) if K > 1 else 1.0 for i in range(nc)],
        "first_separation_s": first_sep,
        "max_contact_point_offset_m": [float(np.nanmax(run_.offset[:, i], initial=0.0)) for i in range(nc)],
        "max_gap_m": [float(np.max(run_.gap[:, i])) for i in range(nc)],
        "max_penetration_m": [float(max(0.0, -np.min(run_.gap[:, i]))) for i in range(nc)],
        "max_slip_velocity_m_s": [float(np.max(slip_speed[:, i])) for i in range(nc)],
        "net_slip_m": [float(v) for v in net],
        "slip_path_m": [float(v) for v in path],
        "slip_limit_m": SLIP_LIMIT * size,
        "first_slip": _first_slip(run_.t, slip_speed * period, SLIP_LIMIT * size, names),
        "worst_friction_ratio_mujoco": [float(np.max(ratio[touching[:, i], i], initial=0.0)) for i in range(nc)],
        "max_contact_force_error_relative": float(np.max(np.linalg.norm(got - cmd, axis=2)[settled], initial=0.0) / scale),
        "mean_contact_force_error_relative": float(np.mean(np.linalg.norm(got - cmd, axis=2)[settled]) / scale)
        if K > 1 else 0.0,
        "min_normal_force": float(np.min(fn[settled], initial=np.inf)),
        "estimate": estimate_summary(run_.seen, run_.state, lay, options),
        "controller_status_counts": {str(s): int(np.sum(run_.flag == s)) for s in sorted(set(run_.flag.tolist()))},
        "hand_size_m": size,
        "loss_gap_m": LOSS_GAP * size,
        "wall_time_s": run_.wall,
        "wall_time_per_simulated_second": run_.wall / max(float(run_.t[-1]) if K else 0.0, 1e-300),
        "mujoco_time_per_simulated_second": run_.mujoco_seconds / max(float(run_.t[-1]) if K else 0.0, 1e-300),
    }


def write_outputs(out, run_: PlantRun, man: dict, summary: dict, xml: str) -> None:
    """DIR/trajectory.csv (per control period: t, the state, the torques, MuJoCo's and the
    commanded contact forces, per contact the gap, in contact 0/1 and the slip speed),
    DIR/summary.json and DIR/plant.xml (the MJCF the run used)."""
    import json
    from pathlib import Path

    out = Path(out)
    lay = Layout.from_manifest(man)
    names = [f["name"] for f in man["fingers"]]
    comps = "xyz"[:lay.dim]
    tau_names = [n.replace("q_", "tau_", 1) for n in man["state"][lay.state["q"]]]
    cols = ["t", *man["state"], *tau_names, *[f"fc_{n}_{c}" for n in names for c in comps],
            *[f"fc_cmd_{n}_{c}" for n in names for c in comps], *[f"gap_{n}" for n in names],
            *[f"in_contact_{n}" for n in names], *[f"slip_speed_{n}" for n in names]]
    data = np.column_stack([run_.t, run_.state, run_.tau, run_.fc, run_.fc_cmd, run_.gap,
                            run_.in_contact.astype(float), np.linalg.norm(run_.slip, axis=2)])
    np.savetxt(out / "trajectory.csv", data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "plant.xml").write_text(xml, encoding="utf-8")


def write_pictures(out, drawing, run_: PlantRun, man: dict, params, summary: dict, title: str,
                   gif: bool = True) -> list[str]:
    """The pictures of ``simulate --plot`` for a MuJoCo run (friction ratios against the plant's
    mu), plus slip.png: slip speed and gap per contact, the periods without contact shaded."""
    from pathlib import Path

    from .plot import plot_slip
    from .plot import write_pictures as pictures

    mu = summary["mjcf"]["mu"]
    plant_man = {**man, "fingers": [{**f, "mu": m} for f, m in zip(man["fingers"], mu)]}
    names = pictures(out, drawing, trajectory_of(run_), plant_man, params, title, gif=gif)
    plot_slip(run_.t, np.linalg.norm(run_.slip, axis=2), run_.gap, run_.in_contact, summary["contacts"],
              summary["loss_gap_m"], Path(out) / "slip.png", title)
    return names + ["slip.png"]
