"""The ``rollgen`` command line: schema, info, generate, simulate, validate."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from . import __version__
from .errors import RollgenError


def _progress(enabled: bool):
    if not enabled:
        return None
    start = time.perf_counter()

    def say(msg: str) -> None:
        print(f"  [{time.perf_counter() - start:5.2f}s] {msg}", file=sys.stderr, flush=True)

    return say


def cmd_schema(args) -> int:
    from .spec.schema import SCHEMA

    print(json.dumps(SCHEMA, indent=2))
    return 0


def cmd_info(args) -> int:
    from .emit.program import solver_costs
    from .pipeline import assembled_state, model_for, programs_for, solver_shape
    from .spec.load import load_spec

    spec = load_spec(args.spec)
    t0 = time.perf_counter()
    model = model_for(spec, _progress(sys.stderr.isatty()), args.internal_force)
    derive = time.perf_counter() - t0
    t1 = time.perf_counter()
    programs = programs_for(model)
    cse = time.perf_counter() - t1
    x0 = assembled_state(model)
    print(f"hand {spec.name}: {spec.description}")
    print(f"  spec       {spec.source} (sha256 {spec.sha256[:16]}...)")
    print(f"  sizes      NQ = {spec.nq} joints, NC = {spec.nc} contacts, NSTATE = {len(model.state)}, "
          f"NREF = {len(model.ref)}, NPARAM = {len(model.params)}")
    print(f"  control    internal force {model.internal_force}; mu = {spec.numeric(spec.mu):g}; "
          f"gravity ({', '.join(f'{spec.numeric(e):g}' for e in spec.gravity)})")
    print(f"  derivation {derive:.2f} s symbolic model ({len(model.graph.defs)} staged definitions), "
          f"{cse:.2f} s common-subexpression elimination")
    print("  state      " + ", ".join(f"[{k}] {s.name}" for k, s in enumerate(model.state)))
    print("  params     " + ", ".join(f"[{k}] {p.name} = {p.default:g}" for k, p in enumerate(spec.params)))
    print("  initial    " + ", ".join(f"{s.name} = {v:.6g}" for s, v in zip(model.state, x0)))
    print("  functions  (operations after CSE)")
    for name, prog in programs.items():
        ins = ", ".join(f"{a}[{len(s) if isinstance(s, list) else 1}]" for a, s, _ in prog.fn.inputs)
        outs = ", ".join(f"{a}[{m.rows * m.cols}]" for a, m, _ in prog.fn.outputs)
        print(f"    {spec.name}_{name:<20} ({ins}) -> ({outs}): {prog.ops} ops, "
              f"{len(prog.guards)} guard{'s' if len(prog.guards) != 1 else ''}")
    shape = solver_shape(model)
    if shape:
        cost = solver_costs(shape)
        print(f"  solver     the optimal internal force's cone program ({shape.nc} contacts, {shape.k} variables), "
              f"called by control and internal_force: at most {cost['iterations'][1]} + {cost['iterations'][2]} "
              f"+ {cost['iterations'][3]} iterations and two polishes of {cost['polish_steps']} Newton steps, "
              f"{cost['worst']} ops at most per solve; kernels "
              + ", ".join(f"{n} {v}" for n, v in cost["kernels"].items()))
    return 0


def cmd_generate(args) -> int:
    from .api import generate
    from .spec.load import load_spec

    backends = tuple(b.strip() for b in args.backend.split(",") if b.strip())
    spec = load_spec(args.spec)
    target, files = generate(spec, args.out, args.real, backends, args.internal_force, args.replace, args.prefix,
                             progress=_progress(sys.stderr.isatty()), listing=True)
    mode = args.internal_force or spec.internal_force
    print(f"wrote {target}/ ({args.real} build, internal force {mode}): " + ", ".join(sorted(files)))
    return 0


def _param_overrides(man: dict, args) -> dict[str, float]:
    """{name: value} from --param NAME=VALUE (and --grasp-force); whether NAME is a runtime
    parameter the spec loader decides (it knows the compiled-in ones)."""
    names = [q["name"] for q in man["params"]]
    out: dict[str, float] = {}
    for item in getattr(args, "param", None) or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise RollgenError(f"--param {item!r}: expected NAME=VALUE with NAME one of {', '.join(names)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise RollgenError(f"--param {item!r}: {value!r} is not a number") from None
        if not math.isfinite(out[key]):
            raise RollgenError(f"--param {item!r}: must be finite")
    if getattr(args, "grasp_force", None) is not None:
        if not args.grasp_force >= 0:
            raise RollgenError("--grasp-force must be >= 0")
        out["grasp_force"] = args.grasp_force
    return out


def _runtime_params(hand, args):
    """The prepared hand with the command line's --param overrides: the runtime parameters checked
    as the spec would check them, the initial grasp assembled for them (a parameter may change the
    geometry) and model.json's friction coefficients re-evaluated (a runtime mu changes the cones
    the friction ratios are measured against)."""
    import numpy as np

    import dataclasses

    from .emit.manifest import finger_entry, initial_state_of
    from .errors import SpecError
    from .pipeline import check_rolling
    from .runtime.assemble import assemble
    from .spec.load import load_spec

    over = _param_overrides(hand.man, args)
    if not over:
        return hand
    try:
        spec = load_spec(hand.spec.source, over)
    except SpecError as exc:
        given = ", ".join(f"{k}={v:g}" for k, v in over.items())
        raise RollgenError(f"--param {given}: the spec does not allow it: {exc}") from None
    p = np.array([q.default for q in spec.params], dtype=float)
    c = hand.c
    # the starting pose, guesses and friction coefficients may depend on the parameters too: take
    # model.json's spec-derived entries from the spec as re-read with the new values
    man = {**hand.man, "mu": spec.numeric(spec.mu), "initial": initial_state_of(spec),
           "fingers": [finger_entry(spec, f) for f in spec.fingers]}
    x0 = assemble(man, c.constraint_residual, c.grasp_map, c.hand_jacobian, p)
    check_rolling(hand.model, c, man, x0, p, "at the initial grasp")
    return dataclasses.replace(hand, man=man, params=p, x0=x0)


def _limits(args):
    from .runtime.simulate import Limits

    lim = Limits(args.max_residual, args.max_cond, args.max_joint_speed)
    for name, v in (("--max-residual", lim.residual), ("--max-cond", lim.cond_jbar),
                    ("--max-joint-speed", lim.joint_speed)):
        if not v > 0:
            raise RollgenError(f"{name} must be > 0")
    return lim


def cmd_mjcf(args) -> int:
    from .emit.mjcf import MARK, mjcf_for
    from .emit.writer import write_text_file
    from .spec.load import load_spec
    from .spec.plant import load_plant_spec

    spec = load_spec(args.spec)
    if args.plant_param:
        spec, _ = load_plant_spec(Path(args.spec).read_text(encoding="utf-8"), args.spec, args.plant_param)
    text = mjcf_for(spec)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    write_text_file(Path(args.out), text, "-o", MARK)
    print(f"wrote {args.out} ({spec.name}: {spec.nc} fingers, {spec.nq} joints; load it with "
          "mujoco.MjModel.from_xml_path)")
    return 0


def _plant_options(args, duration: float):
    from .runtime.sampled import LoopOptions

    rate = 1000.0 if args.control_rate is None else args.control_rate
    if not (rate > 0 and math.isfinite(rate)):
        raise RollgenError("--control-rate must be > 0 Hz")
    if args.torque_limit is not None and not (args.torque_limit > 0 and math.isfinite(args.torque_limit)):
        raise RollgenError("--torque-limit must be > 0")
    if rate * duration < 1:
        raise RollgenError(f"--duration {duration:g} s is shorter than one control period at {rate:g} Hz")
    if args.object_pose is not None and not (args.estimate and args.object_pose >= 0):
        raise RollgenError("--object-pose needs --estimate and a noise >= 0")
    if args.encoder_bits is not None and not args.estimate:
        raise RollgenError("--encoder-bits needs --estimate (the controller must build its state from the readings)")
    if args.encoder_bits is not None and not 1 <= args.encoder_bits <= 48:
        raise RollgenError("--encoder-bits must be between 1 and 48")
    if args.delay is not None and not 0 <= args.delay <= 1000:
        raise RollgenError("--delay must be between 0 and 1000 control periods")
    return LoopOptions(control_rate=rate, torque_limit=args.torque_limit, delay=args.delay or 0,
                        estimate=args.estimate, encoder_bits=args.encoder_bits, pose_noise=args.object_pose)


def _print_estimate(name: str, e: dict | None) -> None:
    """The console line of a sampled loop on NAME_estimate's state (summary's ``estimate``)."""
    if not e:
        return
    bits = f"{e['encoder_bits']}-bit encoders" if e["encoder_bits"] else "exact encoders"
    if e["object_pose_noise"] is not None:
        bits += f", object pose measured (noise {e['object_pose_noise']:g})"
    print(f"  state from {name}_estimate ({bits}): pose error max {e['max_position_error_m']:.2e} m, "
          f"{e['max_orientation_error_rad']:.2e} rad; contact coordinates {e['max_contact_coordinate_error']:.2e}")


def _simulate_mujoco(args, hand, duration: float, out: Path, limits) -> int:
    from .emit.writer import atomic_folder
    from .pipeline import run_on_mujoco
    from .runtime import mujoco_plant
    from .runtime.simulate import describe_stop

    if args.backend != "c":
        raise RollgenError("--plant mujoco runs the compiled C controller; --backend casadi is not supported there")
    options = _plant_options(args, duration)
    if options.estimate and "estimate" not in hand.man["functions"]:
        raise RollgenError(f"--estimate: {hand.spec.name} has no NAME_estimate (it exists for planar hands so far)")
    mujoco_plant.import_mujoco()
    res = run_on_mujoco(hand, hand.params, hand.x0, duration, options, args.plant_param, limits,
                        progress=sys.stderr.isatty())
    s, run = res.summary, res.run
    with atomic_folder(out, "--out", "simulate") as tmp:
        mujoco_plant.write_outputs(tmp, run, hand.man, s, res.xml)
        if args.plot:
            from .pipeline import drawing_for

            mujoco_plant.write_pictures(tmp, drawing_for(hand.model), run, hand.man, hand.params, s,
                                        f"{hand.spec.name} on MuJoCo, internal force {hand.model.internal_force}")
    changed = ", ".join(f"{k}={v}" for k, v in res.plant_params.items())
    print(f"{hand.spec.name} on MuJoCo (internal force {hand.model.internal_force}, control at "
          f"{options.control_rate:g} Hz{', plant ' + changed if changed else ''}): {s['periods']} periods, "
          f"{s['duration']:.4g} s in {s['wall_time_s']:.2f} s wall ({s['mujoco_time_per_simulated_second']:.2f} s "
          "of it in MuJoCo per simulated second)")
    print(f"  tracking error: max {s['max_tracking_error']:.3e}, final {s['final_tracking_error']:.3e}; deviation "
          f"from rollgen's ideal trajectory: {s['max_deviation_from_ideal_m']:.3e} m, "
          f"{s['max_orientation_deviation_from_ideal_rad']:.3e} rad")
    for i, name in enumerate(s["contacts"]):
        sep = s["first_separation_s"][i]
        print(f"  contact {name}: in contact {100 * s['fraction_in_contact'][i]:.1f}% of the time"
              f"{f', first separation at t = {sep:.4g} s' if sep is not None else ''}; slip speed max "
              f"{s['max_slip_velocity_m_s'][i]:.3g} m/s, net slip {s['net_slip_m'][i]:.3g} m; MuJoCo friction "
              f"ratio max {s['worst_friction_ratio_mujoco'][i]:.3g}; penetration max {s['max_penetration_m'][i]:.3g} m")
    _print_estimate(hand.spec.name, s.get("estimate"))
    print(f"  contact force realised vs commanded: mean {s['mean_contact_force_error_relative']:.2e}, max "
          f"{s['max_contact_force_error_relative']:.2e} (relative to the largest commanded)")
    failed = False
    if s["stop"]:
        print(f"  FAILED: {describe_stop(s['stop'])}")
        failed = True
    if s["first_slip"]:
        f = s["first_slip"]
        print(f"  FAILED: contact '{f['contact']}' slipped {f['slip_path_m']:.3g} m by t = {f['t']:.4g} s "
              f"(limit {f['limit_m']:.3g} m, {mujoco_plant.SLIP_LIMIT:g} hand sizes)")
        failed = True
    extra = ", frames.png, tracking.png, friction.png, forces.png, slip.png" if args.plot else ""
    print(f"wrote {out}/: trajectory.csv, summary.json, plant.xml{extra}")
    return 1 if failed else 0


def cmd_simulate(args) -> int:
    from .emit.writer import atomic_folder, check_target
    from .pipeline import prepare, run_closed_loop
    from .runtime.simulate import check_steps, describe_stop, write_outputs
    from .spec.load import load_spec

    tty = sys.stderr.isatty()
    spec = load_spec(args.spec)
    out = Path(args.out or Path("out") / spec.name)
    check_target(out, "--out", "simulate")
    if not args.dt > 0 or not (args.duration is None or args.duration > 0):
        raise RollgenError("--dt and --duration must be > 0")
    limits = _limits(args)
    sampled = any(v is not None for v in (args.control_rate, args.torque_limit, args.plant_param, args.delay,
                                          args.encoder_bits, args.object_pose)) or args.estimate
    if sampled and args.backend != "c":
        raise RollgenError("the sampled loop (--control-rate, --delay, --torque-limit, --plant-param, --estimate) "
                           "runs the compiled C controller; --backend casadi is not supported there")
    hand = _runtime_params(prepare(args.spec, args.internal_force, _progress(tty)), args)
    spec, model, man, params, x0 = hand.spec, hand.model, hand.man, hand.params, hand.x0
    duration = spec.duration if args.duration is None else args.duration
    check_steps(duration, args.dt)
    if args.plant == "mujoco":
        return _simulate_mujoco(args, hand, duration, out, limits)
    options = None
    if sampled:
        from .pipeline import run_sampled

        options = _plant_options(args, duration)
        if options.estimate and "estimate" not in man["functions"]:
            raise RollgenError(f"--estimate: {spec.name} has no NAME_estimate (it exists for planar hands so far)")
        traj, summary = run_sampled(hand, params, x0, duration, args.dt, options, args.plant_param, limits,
                                    not args.no_reach_check, tty)
    elif args.backend == "casadi":
        from .pipeline import casadi_for, check_motion
        from .runtime.casadi_sim import simulate_casadi
        from .runtime.assemble import hand_size

        if not args.no_reach_check:
            check_motion(hand, params, x0, duration, limits)
        traj, summary = simulate_casadi(casadi_for(model), man, x0, params, args.dt, duration, limits,
                                        hand_size(man, hand.c.grasp_map, x0, params))
    else:
        traj, summary = run_closed_loop(hand, params, x0, duration, args.dt, limits, not args.no_reach_check, tty)
    summary["backend"] = args.backend
    summary["internal_force"] = model.internal_force
    summary["params"] = {q["name"]: float(v) for q, v in zip(man["params"], params)}
    with atomic_folder(out, "--out", "simulate") as tmp:
        write_outputs(tmp, traj, man, summary)
        if args.plot:
            from .pipeline import drawing_for
            from .runtime.plot import write_pictures

            write_pictures(tmp, drawing_for(model), traj, man, params, f"{spec.name}, internal force {model.internal_force}")
    s = summary
    if options is None:
        print(f"{spec.name} ({args.backend}, internal force {model.internal_force}): {s['steps']} steps of {args.dt:g} s "
              f"in {s['wall_time_s']:.3f} s wall (status {s['status']}: {s['status_meaning']})")
    else:
        changed = ", ".join(f"{k}={v}" for k, v in s["loop"]["plant_params"].items())
        print(f"{spec.name} sampled loop ({options.describe()}; internal force {model.internal_force}; plant "
              f"{'rollgen model with ' + changed if changed else 'rollgen model'}): {s['steps']} periods, RK4 at "
              f"{s['integration_step_s']:g} s, in {s['wall_time_s']:.3f} s wall (status {s['status']}: "
              f"{s['status_meaning']})")
        _print_estimate(spec.name, s.get("estimate"))
    if s.get("stop"):
        print(f"  FAILED: {describe_stop(s['stop'])}")
    print(f"  tracking error: max {s['max_tracking_error']:.3e}, final {s['final_tracking_error']:.3e}; "
          f"deviation from the linear error dynamics {s['max_deviation_from_linear_error_dynamics']:.2e}")
    print(f"  constraint residual max {s['max_constraint_residual']:.2e}; cond(Jbar) max {s['max_cond_jbar']:.3g}")
    ratios = ", ".join(f"{n} {r:.3g}" for n, r in zip(s["contacts"], s["worst_friction_ratio"]))
    force = f"grasp force {s['grasp_force']:g}" if model.internal_force == "heuristic" else f"internal force {model.internal_force}"
    print(f"  {force}: worst friction ratio {ratios}; outside the cone "
          f"{100 * s['fraction_outside_cone']:.1f}% of the time; min normal force {s['min_normal_force']:.3g}; "
          f"max |f_N| {s['max_internal_force']:.3g}")
    if s["infeasible_internal_force_steps"]:
        print(f"  warning: no internal force kept every contact in its tightened cone at "
              f"{s['infeasible_internal_force_steps']} steps (the least-violating one was applied)")
    if s.get("inaccurate_internal_force_steps"):
        print(f"  warning: the internal-force solver stopped before its tolerance at "
              f"{s['inaccurate_internal_force_steps']} steps (its last iterate was applied)")
    lost = sum(s["loss_of_contact_steps"])
    slip = sum(s["slip_steps"])
    cone = s["first_cone_violation"]
    if cone:
        tell = "  note" if args.allow_slip else "  FAILED"
        print(f"{tell}: contact '{cone['contact']}' {cone['kind']} from t = {cone['t']:.4g} s; contact would be "
              f"lost at {lost} and slip at {slip} contact-steps. The simulation enforces rolling, a real hand "
              "would not" + ("" if args.allow_slip else
                             " (raise the grasp force, or pass --allow-slip to accept an idealised run)"))
    extra = ", frames.png, animation.gif, tracking.png, friction.png, forces.png" if args.plot else ""
    print(f"wrote {out}/: trajectory.csv, summary.json{extra}")
    return 0 if s["status"] == 0 and (args.allow_slip or not cone) else 1


def cmd_analyze(args) -> int:
    import numpy as np

    from .emit.writer import check_file, check_target
    from .pipeline import prepare, run_closed_loop

    if args.plot:
        check_target(Path(args.plot), "--plot", "analyze")
    if args.json:
        check_file(Path(args.json), "--json")
    if args.samples < 1:
        raise RollgenError("--samples must be >= 1")
    from .api import analyze

    hand = prepare(args.spec, progress=_progress(sys.stderr.isatty()))
    spec, params, x0 = hand.spec, hand.params, hand.x0
    rep = analyze(hand)  # spatial: 6 x 3m G, 3-D friction cones (SOCP), cones by k edges
    doc = rep.as_dict()
    print(f"{spec.name}: grasp at the assembled initial state")
    for key in ("rank_G", "prehensile", "force_closure", "manipulability_index", "force_closure_index",
                "epsilon_l1", "cond_jbar", "prehensility_margin"):
        v = doc[key]
        print(f"  {key:<22} {v:.6g}" if isinstance(v, float) else f"  {key:<22} {v}")
    if doc.get("epsilon_by_edges"):
        print("  epsilon_l1 by cone edges (k): "
              + ", ".join(f"k={k}: {v:.6g}" for k, v in doc["epsilon_by_edges"].items()))
    for m in rep.messages:
        print(f"  {m}")
    if args.along_trajectory or args.plot:
        from .runtime.simulate import Limits, describe_stop

        traj, summ = run_closed_loop(hand, params, x0, spec.duration, 1e-3, Limits(), progress=sys.stderr.isatty())
        if summ["stop"]:
            raise RollgenError(f"the motion cannot be analysed: the simulation {describe_stop(summ['stop'])}")
        idx = np.linspace(0, len(traj.t) - 1, args.samples).astype(int)
        series = [analyze(hand, traj.state[k], params, edges=False).as_dict() for k in idx]
        keys = ("rank_G", "prehensile", "force_closure", "manipulability_index", "force_closure_index",
                "epsilon_l1", "cond_jbar", "prehensility_margin")
        doc["trajectory"] = {"t": [float(traj.t[k]) for k in idx], **{k: [s[k] for s in series] for k in keys}}
        lost = [t for t, fc in zip(doc["trajectory"]["t"], doc["trajectory"]["force_closure"]) if not fc]
        print(f"  along the motion ({args.samples} samples): force closure "
              f"{'throughout' if not lost else f'lost at {len(lost)} samples, first t = {lost[0]:.2f} s'}; "
              f"manipulability index {min(doc['trajectory']['manipulability_index']):.4g}.."
              f"{max(doc['trajectory']['manipulability_index']):.4g}; epsilon_l1 "
              f"{min(doc['trajectory']['epsilon_l1']):.4g}..{max(doc['trajectory']['epsilon_l1']):.4g}")
        if args.plot:
            from .emit.writer import atomic_folder
            from .runtime.plot import plot_grasp

            with atomic_folder(Path(args.plot), "--plot", "analyze") as tmp:
                plot_grasp(doc["trajectory"], tmp / "grasp.png", spec.name)
            print(f"wrote {args.plot}/grasp.png")
    if args.json:
        from .emit.writer import write_json

        write_json(Path(args.json), doc, "--json")
        print(f"wrote {args.json}")
    return 0


def cmd_firmware(args) -> int:
    import numpy as np

    from .emit.c import render_cmake
    from .emit.writer import atomic_folder, check_target
    from .pipeline import c_files, prepare, run_closed_loop
    from .runtime.firmware import build_and_run, report, write_report
    from .runtime.simulate import Limits, describe_stop
    from .spec.load import load_spec

    if args.samples < 1:
        raise RollgenError("--samples must be >= 1")
    out = Path(args.out or Path("out") / "firmware" / load_spec(args.spec).name)
    check_target(out, "--out", "firmware")
    hand = prepare(args.spec, internal_force=args.internal_force, progress=_progress(sys.stderr.isatty()))
    spec, model, c, man, params, x0 = hand.spec, hand.model, hand.c, hand.man, hand.params, hand.x0
    measure = {"control": 0, "estimate": 1, "loop": 2, "interrupt": 3, "warm": 4}[args.measure]
    if measure == 4 and not man.get("warm_size"):
        raise RollgenError(f"--measure warm: {spec.name}_control has no warm-started variant in the "
                           f"{model.internal_force} internal-force mode (it comes with --internal-force optimal)")
    if measure in (1, 2, 3) and "estimate" not in man["functions"]:
        raise RollgenError(f"--measure {args.measure}: {spec.name} has no NAME_estimate (planar hands so far)")
    traj, summ = run_closed_loop(hand, params, x0, spec.duration, 1e-3, Limits())
    if summ["stop"]:
        raise RollgenError(f"no host trajectory to sample: the simulation {describe_stop(summ['stop'])}")
    dt = float(traj.t[1] - traj.t[0])
    if measure == 3:  # the 1 kHz loop runs on consecutive samples: a window in the middle of the run
        if abs(dt - 1e-3) > 1e-9:
            raise RollgenError(f"--measure interrupt: the host run is sampled every {dt:g} s, not 1 ms")
        if args.samples > len(traj.t) - 1:
            raise RollgenError(f"--measure interrupt: --samples {args.samples} is more than the run's "
                               f"{len(traj.t) - 1} periods of 1 ms")
        start = max(1, (len(traj.t) - args.samples) // 2)
        idx = np.arange(start, start + args.samples)
    else:
        idx = np.linspace(1, len(traj.t) - 1, args.samples).astype(int)
    # the firmware sees float inputs; the host reference is the double C at the same inputs
    f32 = lambda a: np.asarray(a).astype(np.float32).astype(float)  # noqa: E731
    states, refs, p32 = f32(traj.state[idx]), f32(traj.ref[idx]), f32(params)
    prev = f32(traj.state[idx - 1]) if measure else None
    prev_refs = f32(traj.ref[idx - 1]) if measure == 4 else None
    if measure == 4:  # the host in double, the same way: the warm array left by the previous sample's call
        host = []
        for x, r, xp, rp in zip(states, refs, prev, prev_refs):
            warm = np.zeros(man["warm_size"])
            c.call_warm("control", warm, xp, rp, p32)
            host.append(c.call_warm("control", warm, x, r, p32)[1][0])
        host = np.array(host)
    elif measure:  # the host runs the same loop in double: the estimate from the joints, then control
        from .layout import Layout

        lay = Layout.from_manifest(man).state
        qs, qds = lay["q"], lay["qdot"]
        if measure == 3:  # each estimate from the previous one, from the recorded state before the first
            est, host = prev[0], []
            for x, r in zip(states, refs):
                st, outs = c.call("estimate", x[qs], x[qds], None, est, np.float32(dt), p32)
                if st == 0:
                    est = outs[0]
                    st, outs = c.call("control", est, r, p32)
                host.append(outs[0] if st == 0 else np.zeros(man["nq"]))  # the firmware commands zero then
            host = np.array(host)
        else:
            seen = [c.call("estimate", x[qs], x[qds], None, xp, np.float32(dt), p32)[1][0]
                    for x, xp in zip(states, prev)]
            host = np.array([c.control(e, r, p32) for e, r in zip(seen, refs)])
    else:
        host = np.array([c.control(x, r, p32) for x, r in zip(states, refs)])
    float_c = {k: v for k, v in c_files(model, "float").items() if k.endswith((".c", ".h"))}
    float_c["CMakeLists.txt"] = render_cmake(model, "float")  # the library target the firmware links
    what = {"control": f"{spec.name}_control call", "estimate": f"{spec.name}_estimate call",
            "warm": f"{spec.name}_control_warm call (warm array from the previous 1 ms sample)",
            "loop": "loop iteration (estimate, then control)",
            "interrupt": "1 kHz loop iteration (SysTick_Handler: estimate, control, torque command)"}[args.measure]
    with atomic_folder(out, "--out", "firmware") as tmp:
        raw = build_and_run(spec.name, float_c, states, refs, p32, man["nq"], tmp, prev=prev, dt=dt, measure=measure,
                            prev_refs=prev_refs)
        doc = report(spec.name, raw, host)
        doc["measured"] = what
        write_report(tmp, doc)
    print(f"{spec.name} on a Cortex-M4F (QEMU mps2-an386, built with CMake): {doc['samples']} samples, "
          f"max relative error vs the host's double {doc['max_rel_err_vs_host']:.2e}")
    print(f"  text {doc['text_bytes']} B, data {doc['data_bytes']} B, bss {doc['bss_bytes']} B, "
          f"heap {doc['heap_bytes']} B (allocation refused at build time)")
    print(f"  stack {doc['stack_bytes']} B, worst call chain"
          f"{'' if doc['stack_bound_exact'] else ' (NOT a bound: ' + '; '.join(doc['stack_bound_notes']) + ')'}: "
          f"{doc['worst_stack_chain_text']}")
    print(f"  {doc['instructions_per_control_call']:.0f} instructions per {what} on average, "
          f"{doc['max_instructions_per_control_call']} at most "
          f"(= {doc['instructions_per_control_call'] / 168:.1f} us at 168 MHz if one instruction per cycle; "
          f"internal force {model.internal_force})")
    ok_loop = True
    if "loop" in doc:
        lp = doc["loop"]
        print(f"  the loop: {lp['ticks']} SysTick interrupts at {lp['rate_hz']} Hz, {lp['overruns']} overruns; "
              f"stack of one iteration {lp['stack_bytes']} B"
              f"{'' if lp['stack_bound_exact'] else ' (NOT a bound: ' + '; '.join(lp['stack_notes']) + ')'}: "
              f"{lp['stack_chain_text']}; with the main thread's {lp['thread_stack_bytes']} B, "
              f"{lp['firmware_stack_bytes']} B in all")
        ok_loop = lp["ticks"] == doc["samples"] and lp["overruns"] == 0
        if not ok_loop:
            print(f"FAILED: the loop ran {lp['ticks']} iterations for {doc['samples']} samples, "
                  f"{lp['overruns']} overran their period", file=sys.stderr)
    print(f"wrote {out}/report.json, {out}/{doc['elf']} (CMake project {out}/src, build {out}/build)")
    if doc["nonzero_status_samples"]:
        codes = {v["code"]: k for k, v in man["status"].items()}
        seen = ", ".join(f"{codes.get(int(st), st)} ({int(st)}) at {n}" for st, n in doc["status_counts"].items())
        print(f"FAILED: {doc['nonzero_status_samples']} of {doc['samples']} samples returned a nonzero status on the "
              f"target: {seen}", file=sys.stderr)
    return 0 if doc["exit_status"] == 0 and doc["nonzero_status_samples"] == 0 and ok_loop else 1


def shipped_specs() -> Path:
    """The memo hands' specs: specs/ of a checkout, or the copy installed as rollgen.specs."""
    from .resources import resource_dir

    return resource_dir("specs")


def cmd_reproduce(args) -> int:
    from .emit.writer import atomic_folder
    from .reproduce import reproduce

    from .emit.writer import check_target

    out = Path(args.out)
    check_target(out, "--out", "reproduce")
    specs = Path(args.specs) if args.specs else shipped_specs()
    if args.plant == "mujoco":
        from .reproduce_mujoco import reproduce_mujoco
        from .runtime.mujoco_plant import import_mujoco

        import_mujoco()
        if args.duration is not None and not args.duration > 0:
            raise RollgenError("--duration must be > 0")
        with atomic_folder(out, "--out", "reproduce") as tmp:
            reproduce_mujoco(tmp, specs, progress=True, gif=not args.no_gif, duration=args.duration)
        print(f"wrote {out}/report.md")
        return 0
    if args.duration is not None:
        raise RollgenError("--duration needs --plant mujoco (the ideal runs take the memo's durations)")
    with atomic_folder(out, "--out", "reproduce") as tmp:
        reproduce(tmp, specs, progress=True, gif=not args.no_gif)
    print(f"wrote {out}/report.md")
    return 0


def cmd_validate(args) -> int:
    import numpy as np

    from .pipeline import prepare, python_for
    from .runtime.assemble import random_states
    from .runtime.validate import as_json, table, validate

    from .emit.writer import check_file, write_json

    if args.samples < 1:
        raise RollgenError("--samples must be >= 1")
    if args.json:
        check_file(Path(args.json), "--json")
    hand = prepare(args.spec, args.internal_force, progress=_progress(sys.stderr.isatty()))
    spec, model, c, man, params = hand.spec, hand.model, hand.c, hand.man, hand.params
    pm = python_for(model)
    states = random_states(man, c.constraint_residual, c.grasp_map, c.hand_jacobian, params, args.samples,
                           seed=args.seed)
    times = np.random.default_rng(args.seed).uniform(0, spec.duration, args.samples)
    quantities = pm.quantities(["Gdot", "Jbardot"])
    checks = validate(man, c, pm, quantities, states, params, times)
    if not args.no_casadi:
        from .pipeline import casadi_for
        from .runtime.validate import validate_casadi

        checks += validate_casadi(man, c, casadi_for(model), quantities, states, params, times)
    print(f"{spec.name} (internal force {model.internal_force}): {args.samples} random consistent states "
          f"(seed {args.seed})")
    print(table(checks))
    ok = all(ch.ok for ch in checks)
    if args.json:
        write_json(Path(args.json), as_json(checks, args.samples), "--json")
    print("all checks passed" if ok else "VALIDATION FAILED")
    return 0 if ok else 1


def add_limit_flags(s) -> None:
    from .runtime.simulate import Limits

    d = Limits()
    s.add_argument("--max-residual", type=float, default=d.residual,
                   help=f"stop when the contact-constraint residual exceeds this times the hand's size "
                        f"(positions) or this (normals) (default {d.residual:g})")
    s.add_argument("--max-cond", type=float, default=d.cond_jbar,
                   help=f"stop when cond(J-bar) of a finger exceeds this (default {d.cond_jbar:g})")
    s.add_argument("--max-joint-speed", type=float, default=d.joint_speed,
                   help=f"stop when a joint is faster than this, rad/s (prismatic: hand sizes/s) "
                        f"(default {d.joint_speed:g})")
    s.add_argument("--no-reach-check", action="store_true",
                   help="skip the check that the desired motion is reachable before simulating")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rollgen",
        description="Symbolic models and generated controllers for multifingered hands with "
        "rolling contact (Cole, Hauser & Sastry 1987).")
    p.add_argument("--version", action="version", version=f"rollgen {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("schema", help="print the JSON Schema of the spec format")
    s.set_defaults(func=cmd_schema)

    s = sub.add_parser("info", help="sizes, layout, derivation time and operation counts of a spec")
    s.add_argument("spec", help="hand spec (YAML)")
    s.add_argument("--internal-force", choices=["none", "heuristic", "optimal"], default=None,
                   help="how the control law picks f_N (default: the spec's, else heuristic)")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("generate", help="write the generated C (NAME.h, NAME.c, CMakeLists.txt, model.json) and CasADi Functions")
    s.add_argument("spec", help="hand spec (YAML)")
    s.add_argument("-o", "--out", default="generated",
                   help="writes DIR/NAME/ (default: generated/, i.e. generated/NAME/)")
    s.add_argument("--replace", action="store_true",
                   help="replace DIR/NAME/ even if it holds another build (other --real, mode or backends)")
    s.add_argument("--real", choices=["double", "float"], default="double", help="real type of the C")
    s.add_argument("--prefix", default=None, metavar="NAME",
                   help="name of the files, symbols and macros instead of the spec's name (a C identifier), so "
                        "that two builds of one hand link into one program, e.g. --real float --prefix hand_f")
    s.add_argument("--backend", default="c,casadi", help="emitters, comma-separated: c, casadi (default both)")
    s.add_argument("--internal-force", choices=["none", "heuristic", "optimal"], default=None,
                   help="how the control law picks f_N (default: the spec's, else heuristic)")
    s.set_defaults(func=cmd_generate)

    s = sub.add_parser("simulate", help="closed-loop simulation on the compiled C")
    s.add_argument("spec", help="hand spec (YAML)")
    s.add_argument("--duration", type=float, default=None, help="seconds (default: the spec's)")
    s.add_argument("--dt", type=float, default=1e-3, help="RK4 step in seconds (default 0.001)")
    s.add_argument("--grasp-force", type=float, default=None, help="override the spec's grasp_force")
    s.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a runtime parameter (repeatable), e.g. --param mu_margin=0.1")
    s.add_argument("--out", default=None, help="output folder (default: out/NAME)")
    s.add_argument("--backend", choices=["c", "casadi"], default="c",
                   help="run the loop on the compiled C (default) or on the CasADi Functions")
    s.add_argument("--internal-force", choices=["none", "heuristic", "optimal"], default=None,
                   help="how the control law picks f_N (default: the spec's, else heuristic)")
    s.add_argument("--plot", action="store_true",
                   help="also write frames.png, animation.gif, tracking.png, friction.png, forces.png")
    s.add_argument("--allow-slip", action="store_true",
                   help="exit 0 even when contact forces leave the friction cones (an idealised run: the "
                        "simulation enforces rolling, e.g. the memo's f_N = 0 experiments)")
    s.add_argument("--plant", choices=["ideal", "mujoco"], default="ideal",
                   help="ideal: rollgen's own model with rolling enforced (default); mujoco: MuJoCo's contact "
                        "dynamics of the hand as rollgen mjcf writes it (contacts may slip and separate)")
    s.add_argument("--control-rate", type=float, default=None, metavar="HZ",
                   help="sample the control law at HZ and hold its torques in between (default: continuous on the ideal "
                        "plant; 1000 with any of the options below or on --plant mujoco)")
    s.add_argument("--delay", type=int, default=None, metavar="N",
                   help="sampled loop: whole control periods between a reading and its torques (default 0)")
    s.add_argument("--torque-limit", type=float, default=None, metavar="TAU",
                   help="sampled loop: clip every joint torque (N m) or force (N) to +-TAU")
    s.add_argument("--plant-param", action="append", metavar="NAME=VALUE",
                   help="sampled loop: a plant that differs from the controller (repeatable; the ideal plant is the "
                        "changed spec's own model), e.g. mu=-20%%, "
                        "object.mass=+20%%, m_link=0.2, fingers.left.mu=0.3")
    s.add_argument("--estimate", action="store_true",
                   help="sampled loop: the controller sees NAME_estimate's state from the joint readings, not the "
                        "plant's (planar hands)")
    s.add_argument("--encoder-bits", type=int, default=None, metavar="N",
                   help="with --estimate: joint angles read to 2^-N of a turn (prismatic: of the hand's size)")
    s.add_argument("--object-pose", type=float, nargs="?", const=0.0, default=None, metavar="NOISE",
                   help="with --estimate: the object pose is measured too (a camera), with Gaussian noise of this "
                        "standard deviation (m, rad; default exact)")
    add_limit_flags(s)
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("mjcf", help="write the hand as a MuJoCo model (MJCF)")
    s.add_argument("spec", help="hand spec (YAML)")
    s.add_argument("-o", "--out", default=None, metavar="FILE", help="the .xml file to write (default: stdout)")
    s.add_argument("--plant-param", action="append", metavar="NAME=VALUE",
                   help="change a value of the spec for the model (repeatable), e.g. mu=-20%%")
    s.set_defaults(func=cmd_mjcf)

    s = sub.add_parser("analyze", help="grasp analysis (Section 3): force closure, prehensility, quality")
    s.add_argument("spec", help="hand spec (YAML)")
    s.add_argument("--json", default=None, help="write the results as JSON")
    s.add_argument("--along-trajectory", action="store_true", help="also at samples of the simulated motion")
    s.add_argument("--samples", type=int, default=200, help="samples along the motion (default 200)")
    s.add_argument("--plot", default=None, metavar="DIR", help="write DIR/grasp.png (implies --along-trajectory)")
    s.set_defaults(func=cmd_analyze)

    s = sub.add_parser("firmware", help="build the float controller with CMake for a Cortex-M4F (examples/firmware), "
                                        "run it on QEMU and measure it")
    s.add_argument("spec", help="hand spec (YAML)")
    s.add_argument("--out", default=None, help="output folder (default: out/firmware/NAME)")
    s.add_argument("--samples", type=int, default=120,
                   help="states from the host simulation (default 120; consecutive ones with --measure interrupt)")
    s.add_argument("--measure", choices=["control", "estimate", "loop", "interrupt", "warm"], default="control",
                   help="what runs and what the instruction count covers: NAME_control (default), NAME_estimate "
                        "from the joint readings, or one loop iteration (estimate, then control), each on the "
                        "samples in a for loop (main.c); 'warm': NAME_control_warm (optimal internal force), its "
                        "warm array left by a call at the sample 1 ms before; or 'interrupt': the 1 kHz control loop in SysTick's "
                        "interrupt (loop_main.c) on --samples consecutive 1 ms samples, each estimate from the "
                        "previous one, counting the whole handler and giving its worst stack chain")
    s.add_argument("--internal-force", choices=["none", "heuristic", "optimal"], default=None,
                   help="the internal-force mode of the controller (default: the spec's)")
    s.set_defaults(func=cmd_firmware)

    s = sub.add_parser("reproduce", help="the memo's Section 5: both hands with f_N = 0, heuristic and optimal")
    s.add_argument("--out", default="out/reproduce", help="output folder (default: out/reproduce)")
    s.add_argument("--specs", default=None,
                   help="folder with two_finger_ellipse.yaml and three_finger_rail.yaml (default: the shipped specs)")
    s.add_argument("--no-gif", action="store_true", help="skip the animations (faster)")
    s.add_argument("--plant", choices=["ideal", "mujoco"], default="ideal",
                   help="mujoco: the memo's hands on MuJoCo's contact physics with a robustness table")
    s.add_argument("--duration", type=float, default=None,
                   help="mujoco plant: seconds per run (default: each spec's duration)")
    s.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("validate", help="check the generated C against finite differences and SymPy")
    s.add_argument("spec", help="hand spec (YAML)")
    s.add_argument("--samples", type=int, default=20, help="random consistent states (default 20)")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--json", default=None, help="also write the results as JSON")
    s.add_argument("--no-casadi", action="store_true", help="skip the CasADi cross-checks")
    s.add_argument("--internal-force", choices=["none", "heuristic", "optimal"], default=None,
                   help="validate the code of this internal-force mode (default: the spec's)")
    s.set_defaults(func=cmd_validate)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RollgenError as exc:
        print(f"rollgen: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("rollgen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
