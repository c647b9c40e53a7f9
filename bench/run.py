"""rollgen benchmarks (numbers for the README; not a test).

    python bench/run.py [--iters N] [--json FILE] [--hands a,b] [--modes heuristic,optimal]

For each shipped hand (and internal-force mode: the spec's by default), on the same seeded random
consistent states, in one run:
- derivation and emission time;
- ns per call of NAME_control: rollgen's C in a C loop (-O2), and the SymPy model through
  lambdify + NumPy (called per state); with the optimal internal force also along the
  closed-loop run at 1 ms in order, NAME_control against NAME_control_warm (one warm array);
- wall time of a 4 pi s closed-loop simulation at 1 ms (the C harness) and of the whole
  `rollgen simulate` command.
Ratios are of times measured in the same run (the machine is shared and noisy)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import sympy

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rollgen import pipeline  # noqa: E402
from rollgen.emit.python import conic_component  # noqa: E402
from rollgen.runtime.assemble import assemble  # noqa: E402
from rollgen.runtime.build import compile_c  # noqa: E402
from rollgen.runtime.simulate import simulate  # noqa: E402
from rollgen.spec.load import load_spec  # noqa: E402

HANDS = ["two_finger_ellipse", "three_finger_rail", "three_finger_ball", "three_finger_ellipsoid"]


def instructions_per_call(exe: Path, table: Path) -> float | None:
    """Executed instructions per call (valgrind's callgrind; noise-free), or None without valgrind."""
    import shutil

    if not shutil.which("valgrind"):
        return None
    counts = []
    for iters in (1000, 2000):
        out = tempfile.mktemp(suffix=".cg")
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe), str(table), str(iters)],
                       capture_output=True, check=True)
        text = Path(out).read_text()
        Path(out).unlink()
        total = next(int(line.split()[1]) for line in text.splitlines() if line.startswith("summary:"))
        counts.append(total)
    return (counts[1] - counts[0]) / (7 * 1000)


def rollgen_loop(model, tmp: Path, flags=("-O2",), warm: int = 0) -> Path:
    """The C timing loop over rollgen's generated NAME_control (warm: NAME_NWARM, over
    NAME_control_warm with one warm array)."""
    files = pipeline.c_files(model)
    srcs = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    srcs["control_loop.c"] = (ROOT / "bench" / "control_loop.c").read_text()
    exe = tmp / f"loop_{model.name}{'_warm' if warm else ''}"
    compile_c(srcs, exe, [*flags, f"-DHAND={model.name}", "-include", f"{model.name}.h",
                          *([f"-DWARM={warm}"] if warm else [])])
    return exe


def casadi_loop(model, tmp: Path, flags=("-O2",)) -> Path:
    """The same loop over CasADi's own generated C of the same control Function (same flags)."""
    fn = pipeline.casadi_for(model)["control"]
    cdir = tmp / f"casadi_{model.name}"
    cdir.mkdir(exist_ok=True)
    cg = ca.CodeGenerator(f"{model.name}_cas.c", {"with_header": True})
    cg.add(fn)
    cg.generate(str(cdir) + "/")
    srcs = {f"{model.name}_cas.c": (cdir / f"{model.name}_cas.c").read_text(),
            f"{model.name}_cas.h": (cdir / f"{model.name}_cas.h").read_text(),
            "control_loop.c": (ROOT / "bench" / "control_loop.c").read_text()}
    exe = tmp / f"casloop_{model.name}"
    compile_c(srcs, exe, [*flags, f"-DHAND={model.name}", "-DCASADI_API", "-include", f"{model.name}_cas.h"])
    return exe


def _state_table(path: Path, states, refs, params) -> None:
    with open(path, "w") as fh:
        fh.write(f"{len(states)} {len(states[0])} {len(params)} {len(refs[0])}\n")
        fh.write(" ".join(repr(float(v)) for v in params) + "\n")
        for x in states:
            fh.write(" ".join(repr(float(v)) for v in x) + "\n")
        for r in refs:
            fh.write(" ".join(repr(float(v)) for v in r) + "\n")


def time_loop(exe: Path, table: Path, iters: int) -> float:
    out = subprocess.run([str(exe), str(table), str(iters)], capture_output=True, text=True, check=True).stdout
    return float(out.split()[0])


def best_ns_per_call(fn, states, refs, params, reps=3) -> float:
    """Best of ``reps`` passes over the states of a Python-callable control law, ns per call."""
    best = 1e30
    for _ in range(reps):
        t0 = time.perf_counter()
        for x, r in zip(states, refs):
            fn(x, r, params)
        best = min(best, (time.perf_counter() - t0) / len(states) * 1e9)
    return best


def casadi_vm_ns_per_call(model, states, refs, params) -> float:
    return best_ns_per_call(pipeline.casadi_for(model)["control"], states, refs, params)


def lambdify_ns_per_call(model, states, refs, params) -> float:
    fn = model.functions["control"]
    g = model.graph
    outs = [list(m) for _, m, _ in fn.outputs]
    defs = [(s, g.defs[s]) for s in g.closure([e for o in outs for e in o])]
    f = sympy.lambdify([model.state, model.ref, model.params], outs, modules=[{"ConicSolve": conic_component}, "numpy"],
                       cse=lambda exprs: (defs, exprs))
    return best_ns_per_call(f, states, refs, params)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iters", type=int, default=200000)
    ap.add_argument("--json", default=None)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--hands", default=",".join(HANDS), help="comma-separated shipped hands (default: all)")
    ap.add_argument("--modes", default=None, help="comma-separated internal-force modes (default: the spec's)")
    args = ap.parse_args()
    rows = []
    runs = [(h, m) for h in args.hands.split(",") for m in (args.modes.split(",") if args.modes else [None])]
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        for name, mode in runs:
            spec = load_spec(ROOT / "specs" / f"{name}.yaml")
            t0 = time.perf_counter()
            model = pipeline.model_for(spec, internal_force=mode)
            label = f"{name} ({model.internal_force})"
            tmp = Path(tmpd) / model.internal_force
            tmp.mkdir(exist_ok=True)
            t1 = time.perf_counter()
            pipeline.c_files(model)
            t2 = time.perf_counter()
            pipeline.casadi_for(model)
            t2c = time.perf_counter()
            states = pipeline.random_states_for(model, 50, seed=11)
            pm = pipeline.python_for(model)
            params = pm.params
            refs = [pm.reference(t, params) for t in np.linspace(0, spec.duration, len(states))]
            # interleaved rounds of rollgen C and CasADi C (best of each), then the VMs
            table = tmp / f"states_{name}.txt"
            _state_table(table, states, refs, params)
            exe_rg, exe_cas = rollgen_loop(model, tmp), casadi_loop(model, tmp)
            c_ns = cas_ns = float("inf")
            for _ in range(args.rounds):
                c_ns = min(c_ns, time_loop(exe_rg, table, args.iters))
                cas_ns = min(cas_ns, time_loop(exe_cas, table, args.iters))
            c_ir, cas_ir = instructions_per_call(exe_rg, table), instructions_per_call(exe_cas, table)
            vm_ns = casadi_vm_ns_per_call(model, states, refs, params)
            lam_ns = lambdify_ns_per_call(model, states, refs, params)
            path, c, man = pipeline.compiled(model)
            x0 = assemble(man, c.constraint_residual, c.grasp_map, c.hand_jacobian, params)
            traj, summary = simulate(path, man, x0, params, 1e-3, spec.duration)
            motion = {}
            if man.get("warm_size"):
                # along the closed-loop run at 1 ms, in order: NAME_control and NAME_control_warm
                # with one warm array (what a control loop calls), interleaved rounds
                mtable = tmp / f"motion_{name}.txt"
                _state_table(mtable, traj.state, traj.ref, params)
                exe_warm = rollgen_loop(model, tmp, warm=man["warm_size"])
                cold_ns = warm_ns = float("inf")
                for _ in range(args.rounds):
                    cold_ns = min(cold_ns, time_loop(exe_rg, mtable, args.iters))
                    warm_ns = min(warm_ns, time_loop(exe_warm, mtable, args.iters))
                motion = {"motion_control_ns": cold_ns, "motion_warm_ns": warm_ns,
                          "motion_control_instructions": instructions_per_call(exe_rg, mtable),
                          "motion_warm_instructions": instructions_per_call(exe_warm, mtable)}
            t3 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "rollgen", "simulate", str(ROOT / "specs" / f"{name}.yaml"),
                                "--internal-force", model.internal_force, "--out", str(tmp / f"sim_{name}")],
                               capture_output=True, text=True, cwd=ROOT)
            cmd_wall = time.perf_counter() - t3
            assert r.returncode == 0, r.stderr
            rows.append({
                "hand": label, "derive_s": t1 - t0, "emit_s": t2 - t1, "emit_casadi_s": t2c - t2,
                "c_control_ns": c_ns, "casadi_c_control_ns": cas_ns, "ratio_vs_casadi_c": c_ns / cas_ns,
                "casadi_vm_control_ns": vm_ns, "c_control_instructions": c_ir, "casadi_c_control_instructions": cas_ir,
                "lambdify_control_ns": lam_ns, "speedup_vs_lambdify": lam_ns / c_ns,
                "sim_harness_wall_s": summary["wall_time_s"], "sim_command_wall_s": cmd_wall,
                "simulated_s": spec.duration, "steps": summary["steps"], "ops": pipeline.programs_for(model)["control"].ops,
                **motion,
            })
    print("| hand | rollgen C (ns/call) | CasADi generated C (ns/call) | time ratio | instructions/call rollgen : CasADi "
          "| CasADi VM from Python (ns/call) | lambdify+NumPy (ns/call) | C vs lambdify |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        ir = (f"{r['c_control_instructions']:.0f} : {r['casadi_c_control_instructions']:.0f} "
              f"({r['c_control_instructions'] / r['casadi_c_control_instructions']:.2f}x)") if r["c_control_instructions"] else "n/a"
        print(f"| {r['hand']} | {r['c_control_ns']:.0f} | {r['casadi_c_control_ns']:.0f} | {r['ratio_vs_casadi_c']:.2f}x | {ir} | "
              f"{r['casadi_vm_control_ns']:.0f} | {r['lambdify_control_ns']:.0f} | {r['speedup_vs_lambdify']:.0f}x |")
    print()
    print("| hand | control ops | derive (s) | emit C (s) | emit CasADi (s) | simulated (s) | sim at 1 ms, RK4 harness (s) | "
          "`rollgen simulate` total (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['hand']} | {r['ops']} | {r['derive_s']:.2f} | {r['emit_s']:.2f} | {r['emit_casadi_s']:.2f} | "
              f"{r['simulated_s']:.2f} | {r['sim_harness_wall_s']:.3f} | {r['sim_command_wall_s']:.2f} |")
    moving = [r for r in rows if "motion_warm_ns" in r]
    if moving:
        print()
        print("| hand | along the motion at 1 kHz: NAME_control (ns/call) | NAME_control_warm (ns/call) | ratio "
              "| instructions/call NAME_control : NAME_control_warm |")
        print("|---|---|---|---|---|")
        for r in moving:
            ir = (f"{r['motion_control_instructions']:.0f} : {r['motion_warm_instructions']:.0f}"
                  if r["motion_warm_instructions"] else "n/a")
            print(f"| {r['hand']} | {r['motion_control_ns']:.0f} | {r['motion_warm_ns']:.0f} | "
                  f"{r['motion_warm_ns'] / r['motion_control_ns']:.2f}x | {ir} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
