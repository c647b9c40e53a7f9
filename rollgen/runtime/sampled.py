"""The control loop as firmware runs it, on any plant: sampled, held, late, clipped, and on a
state the controller estimates from its sensors.

Every control period T = 1 / ``LoopOptions.control_rate`` the firmware side (``Firmware``):

1. reads the sensors: the joint angles (rounded to the encoders' resolution when
   ``encoder_bits`` is set) and rates, and, with ``pose_noise``, the object pose (a camera);
2. builds its state: the plant's true one, or with ``estimate`` the generated ``NAME_estimate``'s
   from those readings and its own previous estimate;
3. calls the generated ``NAME_control`` on it and clips the torques to ``torque_limit``;
4. hands the torques to the motors ``delay`` periods later (before t = 0 the loop held the
   initial grasp at rest: the first periods apply the first command).

The plant holds them over the period (zero-order hold).  Two plants use this: MuJoCo
(``mujoco_plant``) and rollgen's own model (``run_ideal``, below), whose parameters -- the
plant's spec -- may differ from the controller's (``--plant-param``): the plant is then the
changed spec's own generated model, compiled beside the controller's.

``run_ideal`` integrates the plant over each period with the C harness's ``NAME_sim_hold`` (RK4
at the step dt that divides the period, the rolling constraints enforced as in the continuous
run) and records, per period, what the continuous run records (``simulate.Trajectory``), so
its summary, its checks (the constraint residual, cond(J-bar), joint speeds, the friction cones)
and its pictures are the same."""

from __future__ import annotations

import ctypes
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..errors import RollgenError
from ..layout import Layout

SOFT_STATUSES = ("INFEASIBLE_INTERNAL_FORCE", "INACCURATE_INTERNAL_FORCE")


@dataclass(frozen=True)
class LoopOptions:
    control_rate: float = 1000.0  # Hz: torques held over 1/control_rate
    torque_limit: float | None = None  # |tau| clipped to this (N m or N), None: unlimited
    delay: int = 0  # whole control periods between a reading and its torques reaching the motors
    estimate: bool = False  # the controller sees NAME_estimate's state from the joints, not the plant's
    encoder_bits: int | None = None  # with estimate: joint positions rounded to 2^-bits of a turn / hand size
    pose_noise: float | None = None  # with estimate: the object pose is measured too (a camera), with this
    # standard deviation (m for the position, rad for the orientation; 0: exact); None: not measured
    seed: int = 0  # of the measurement noise

    def describe(self) -> str:
        """One phrase for the console: the rate and what differs from the ideal loop."""
        words = [f"control at {self.control_rate:g} Hz"]
        if self.delay:
            words.append(f"torques {self.delay} period{'s' if self.delay > 1 else ''} late")
        if self.torque_limit is not None:
            words.append(f"|tau| <= {self.torque_limit:g}")
        if self.estimate:
            sensors = f"{self.encoder_bits}-bit encoders" if self.encoder_bits else "exact encoders"
            if self.pose_noise is not None:
                sensors += f" and a measured object pose (noise {self.pose_noise:g})"
            words.append(f"state estimated from {sensors}")
        return ", ".join(words)


def quantize(q: np.ndarray, kinds: list[str], bits: int | None, size: float) -> np.ndarray:
    """Encoder readings: revolute angles rounded to 2^-bits of a turn, prismatic positions to
    2^-bits of the hand's size (None: exact)."""
    if bits is None:
        return q
    quantum = np.array([2 * math.pi if k == "revolute" else size for k in kinds]) / 2.0 ** bits
    return np.round(q / quantum) * quantum


def ok_statuses(man: dict) -> set[int]:
    """The control law's statuses whose torques are applied: 0 and the soft ones (7, 11)."""
    return {man["status"][k]["code"] for k in SOFT_STATUSES if k in man["status"]} | {0}


@dataclass
class Command:
    """What the firmware side did in one period."""

    seen: np.ndarray  # the state the controller ran on
    ref: np.ndarray
    tau: np.ndarray  # the controller's torques, clipped
    applied: np.ndarray  # the torques the motors apply this period (``delay`` periods old)
    fN: np.ndarray  # the control law's internal force at ``seen``
    status: int  # NAME_control's
    estimate_status: int  # NAME_estimate's (0 without --estimate)


class Firmware:
    """The controller's side of a sampled loop (see the module's docstring): the generated C
    functions ``c`` (``build.CFunctions``) with the controller's parameters."""

    def __init__(self, c, man: dict, params: np.ndarray, options: LoopOptions, size: float, x0: np.ndarray):
        if options.estimate and "estimate" not in man["functions"]:
            raise RollgenError(f"--estimate: {man['name']} has no NAME_estimate (it exists for planar hands so far)")
        self.c, self.man, self.params, self.options, self.size = c, man, np.asarray(params, float), options, size
        self.lay = Layout.from_manifest(man)
        self.period = 1.0 / options.control_rate
        self.kinds = [kind for f in man["fingers"] for kind in f["joints"]]
        self.previous = np.asarray(x0, float).copy()  # NAME_estimate's previous estimate
        self.rng = np.random.default_rng(options.seed)
        self.pending: list[np.ndarray] = []

    def command(self, k: int, x: np.ndarray) -> Command:
        """Period k (t = k T) from the plant's true state x."""
        lay, o, c, p = self.lay, self.options, self.c, self.params
        t = k * self.period
        ref = np.asarray(c.reference(t, p), float)
        est_status = 0
        if o.estimate:
            q_meas = quantize(x[lay.state["q"]], self.kinds, o.encoder_bits, self.size)
            pose = None
            if o.pose_noise is not None:
                pose = x[lay.state["pose"]] + self.rng.normal(0.0, o.pose_noise, 3) * (o.pose_noise > 0)
            est_status, (est,) = c.call("estimate", q_meas, x[lay.state["qdot"]], pose, self.previous,
                                        self.period if k else 0.0, p)
            seen = np.asarray(est, float)
            self.previous = seen
        else:
            seen = np.asarray(x, float)
        status, outs = c.call("control", seen, ref, p)
        tau = np.asarray(outs[0], float)
        if o.torque_limit is not None:
            tau = np.clip(tau, -o.torque_limit, o.torque_limit)
        _, nouts = c.call("internal_force", seen, ref, p)
        if k == 0:  # the loop ran before t = 0, holding the initial grasp: its commands were this one
            self.pending = [tau] * o.delay
        self.pending.append(tau)  # the torques reach the motors ``delay`` periods later
        applied = self.pending.pop(0)
        return Command(seen.copy(), ref, tau, applied, np.asarray(nouts[0], float), int(status), int(est_status))

    def refusal(self, cmd: Command) -> str | None:
        """Why the loop cannot go on with this period's command (None: it can)."""
        from .build import status_meaning

        if cmd.estimate_status != 0:
            return f"the state estimate returned {status_meaning(self.man, cmd.estimate_status)}"
        if cmd.status not in ok_statuses(self.man) or not np.all(np.isfinite(cmd.tau)):
            return f"the controller returned {status_meaning(self.man, cmd.status)}"
        return None


def estimate_summary(seen: np.ndarray, state: np.ndarray, lay: Layout, options: LoopOptions) -> dict | None:
    """How far the state the controller saw (NAME_estimate's) was from the plant's."""
    if not options.estimate:
        return None
    d = seen - state
    return {"encoder_bits": options.encoder_bits, "object_pose_noise": options.pose_noise,
            "max_position_error_m": float(np.max(np.linalg.norm(d[:, lay.state["position"]], axis=1))),
            "max_orientation_error_rad": float(np.max(np.abs(d[:, lay.state["orientation"]]))),
            "max_contact_coordinate_error": float(np.max(np.abs(d[:, lay.state["xi"]]))),
            "max_twist_error": float(np.max(np.abs(d[:, lay.state["twist"]])))}


def loop_summary(options: LoopOptions, plant_params: dict) -> dict:
    return {"control_rate_hz": options.control_rate, "delay_periods": options.delay,
            "torque_limit": options.torque_limit, "estimate": options.estimate,
            "encoder_bits": options.encoder_bits, "object_pose_noise": options.pose_noise,
            "plant_params": plant_params}


class IdealPlant:
    """rollgen's own model of a hand (its compiled C with the harness) stepped period by period
    under held torques: ``NAME_sim_hold`` of templates/runtime/simulate.c.jinja."""

    def __init__(self, lib_path, man: dict, params: np.ndarray, dt: float, period: float, limits: np.ndarray):
        from .simulate import record_widths

        self.man, self.params = man, np.ascontiguousarray(params, dtype=float)
        self.sub = max(1, int(round(period / dt)))  # RK4 steps per period
        if abs(self.sub * dt - period) > 1e-6 * period and self.sub > 1:
            raise RollgenError(f"the control period {period:g} s is not a whole number of --dt {dt:g} s steps")
        self.h = period / self.sub
        self.lib = ctypes.CDLL(str(lib_path))
        self.fn = getattr(self.lib, f"{man['name']}_sim_hold")
        dp = ctypes.POINTER(ctypes.c_double)
        self.fn.restype = ctypes.c_int
        self.fn.argtypes = [dp, dp, dp, ctypes.c_double, ctypes.c_long, ctypes.c_int] + [dp] * 7
        self.widths = record_widths(Layout.from_manifest(man))
        self.limits = np.ascontiguousarray(limits, dtype=float)

    def step(self, x: np.ndarray, tau: np.ndarray):
        """(status, the sample at x: {fc, frames, jbar, residual}, stop, the state one period later)."""
        dp = ctypes.POINTER(ctypes.c_double)
        rec = {k: np.zeros(self.widths[k]) for k in ("fc", "frames", "jbar", "residual")}
        stop = np.zeros(3)
        xout = np.zeros_like(x)
        xa = np.ascontiguousarray(x, dtype=float)
        ta = np.ascontiguousarray(tau, dtype=float)
        st = self.fn(xa.ctypes.data_as(dp), ta.ctypes.data_as(dp), self.params.ctypes.data_as(dp), self.h,
                     self.sub, 1, *[rec[k].ctypes.data_as(dp) for k in ("fc", "frames", "jbar", "residual")],
                     self.limits.ctypes.data_as(dp), stop.ctypes.data_as(dp), xout.ctypes.data_as(dp))
        return int(st), rec, stop, xout


def run_ideal(firmware: Firmware, plant: IdealPlant, x0: np.ndarray, duration: float, progress: bool = False):
    """The sampled loop on rollgen's own plant from x0 over [0, duration]: a ``simulate.Trajectory``
    with one sample per control period (the state the plant is in, the torques applied over the
    period, the plant's contact forces under them, the controller's reference and internal
    force) plus the states the controller saw, and the wall time."""
    from .simulate import FIRMWARE_STOP, STOP_CODES, Trajectory, record_widths, stop_report

    man = firmware.man
    period = firmware.period
    steps = int(math.floor(duration / period + 1e-9))
    rows: dict[str, list] = {k: [] for k in ("state", "tau", "fc", "ref", "fN", "frames", "jbar", "residual", "flag",
                                             "seen")}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, unit="period", desc=f"sampled loop {man['name']}", file=sys.stderr, leave=False)
    t0 = time.perf_counter()
    x = np.asarray(x0, float).copy()
    status, stop_vec, stop_doc = 0, np.zeros(3), None
    for k in range(steps + 1):
        if not np.all(np.isfinite(x)):
            stop_doc = {"t": k * period, "step": k, "limit": "non-finite plant state"}
            break
        cmd = firmware.command(k, x)
        why = firmware.refusal(cmd)
        if why:
            stop_doc = {"t": k * period, "step": k, "limit": why}
            break
        st, rec, stop_vec, x_next = plant.step(x, cmd.applied)
        if st != 0 and st not in STOP_CODES:  # the plant's model refused the state: nothing recorded
            status = st
            break
        for key, val in (("state", x), ("tau", cmd.applied), ("ref", cmd.ref), ("fN", cmd.fN), ("flag", [cmd.status]),
                         ("seen", cmd.seen), *rec.items()):
            rows[key].append(np.asarray(val, float).copy())
        if st != 0:  # a watched limit at this sample
            status = st
            break
        if k == steps:
            break
        x = x_next
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    wall = time.perf_counter() - t0
    K = len(rows["state"])
    widths = record_widths(Layout.from_manifest(man))
    arr = {k: (np.array(v) if v else np.zeros((0, widths.get(k, firmware.lay.nstate)))) for k, v in rows.items()}
    traj = Trajectory(np.arange(K) * period, arr["state"], arr["tau"], arr["fc"], arr["ref"], arr["fN"], arr["frames"],
                      arr["jbar"], arr["residual"], arr["flag"].reshape(K, 1), status=status)
    if status != 0:
        traj.stop = stop_report(traj, man, status, stop_vec, plant.limits, period)
    elif stop_doc is not None:
        traj.stop = stop_doc
        traj.status = FIRMWARE_STOP
    return traj, arr["seen"], wall
