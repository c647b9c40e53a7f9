"""qocogen's generated SOCP solver on the optimal-internal-force problem, on a Cortex-M4F
(numbers for the README's comparison; not a test).

    python bench/qocogen_socp.py [--out DIR]

The problem is the one rollgen's "optimal internal force" solves for a three-finger spatial hand
(three contacts, k = 3 null-space coordinates y):

    minimise |y|^2  subject to, for each contact i = 0, 1, 2:
        f_i = a_i + B_i y,   n_i . f_i >= f_min,   (kappa_i n_i . f_i, f_i) in Q^4,
        kappa_i = sqrt(1 + mu_i'^2),  mu_i' = mu - mu_margin

i.e. |f_t| <= mu_i' f_n. The data are those of specs/three_finger_ball.yaml at its assembled
start state: contact points p_i and inward normals n_i from the model's contact_frames; the
squeeze basis N (9 x 3, one column per contact pair (i, j): +d on contact i's rows, -d on j's,
d = p_j - p_i), W = N^T N = L L^T, B = N L^-T; a = G^+ (0, 0, m g, 0, 0, 0) with G the model's
6 x 9 grasp map, so the fingers carry the object's weight.

In QOCO's form (min 1/2 x'Px + c'x s.t. Gx + s = h, s in R+^3 x Q^4 x Q^4 x Q^4):
n = 3, m = 15, p = 0, P = 2 I, c = 0, G 15 x 3 dense (the sparsity pattern of a general state:
every entry is stored, so the solver is valid for any state, not only this one, where the contacts
happen to lie in a horizontal plane and some entries of B are 0), l = 3, nsoc = 3, q = (4, 4, 4).

Steps:
 1. qocogen generates the solver (C, data baked into load_data); the host gcc builds it with a
    small main and its y is checked against Clarabel's (tight tolerances) to 1e-6.
 2. arm-none-eabi-gcc builds the solver's five objects with rollgen's firmware flags
    (rollgen.runtime.firmware.ARM_FLAGS) and -DDISABLE_PRINTING -ffunction-sections
    -fdata-sections; their text/data/bss (arm-none-eabi-size) is the solver's size. qocogen emits
    double only (no float option), which the M4F's single-precision FPU runs in libgcc's soft
    double routines: the linked firmware's growth over the same firmware without the solver
    (with --gc-sections) is reported too, as that includes them.
 3. The firmware (rollgen's example startup, semihosting and linker script, and a main that calls
    set_default_settings, load_data, then qoco_custom_solve once between the markers) runs under
    QEMU mps2-an386; rollgen's TCG plugin counts the instructions of the solve, and the y it
    reports is checked against Clarabel's as well.
 4. The same, for a float copy of the generated C made here by text substitution (double ->
    float, sqrt -> sqrtf, f-suffixed literals), with abstol = reltol = 1e-4 (qocogen's 1e-7
    stalls in float). Not qocogen output: a bound on what a float option could give; its y is
    checked to 1e-3 only.

Exit status: 0, 1 when a solver disagrees with Clarabel or a step fails, 2 when qocogen,
Clarabel or the Arm toolchain is missing (QEMU missing: the instructions are not measured).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rollgen.errors import RollgenError  # noqa: E402

SPEC = ROOT / "specs" / "three_finger_ball.yaml"
NAME = "qoco_custom"                      # the folder qocogen writes (its files are qoco_custom.* anyway)
SOLVER_SOURCES = ("qoco_custom.c", "cone.c", "utils.c", "ldl.c", "kkt.c")
TOL = 1e-6                                # required agreement with Clarabel (max |y - y_clarabel|)
ARM_TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm")


class Missing(Exception):
    """A tool or package this benchmark needs is not installed."""


# ---------------------------------------------------------------------------------------------
# The problem


def problem() -> dict:
    """The SOCP data at the assembled start state of specs/three_finger_ball.yaml."""
    from rollgen import pipeline

    model = pipeline.model_for(str(SPEC))
    x = pipeline.assembled_state(model)
    pm = pipeline.python_for(model)
    params = pm.params
    pmap = {p.name: float(v) for p, v in zip(model.spec.params, params)}
    frames = np.asarray(pm.contact_frames(x, params), float).reshape(-1, 6)
    nc = len(frames)
    p, nrm = frames[:, :3], frames[:, 3:]
    pairs = [(i, j) for i in range(nc) for j in range(i + 1, nc)]
    N = np.zeros((3 * nc, len(pairs)))
    for col, (i, j) in enumerate(pairs):
        d = p[j] - p[i]
        N[3 * i:3 * i + 3, col], N[3 * j:3 * j + 3, col] = d, -d
    L = np.linalg.cholesky(N.T @ N)
    B = np.linalg.solve(L, N.T).T                          # N L^-T
    Gmap = np.asarray(pm.grasp_map(x, params), float).reshape(6, 3 * nc)
    weight = -float(model.spec.object_mass) * np.array([float(g) for g in model.spec.gravity])
    a = np.linalg.pinv(Gmap) @ np.concatenate([weight, np.zeros(3)])
    mu_eff = float(model.spec.mu) - pmap["mu_margin"]
    kappa = np.sqrt(1 + mu_eff ** 2)
    f_min = pmap["f_min"]
    # Gx + s = h: s_lin = n.(a + B y) - f_min >= 0, s_soc = (kappa n.f, f) in Q^4
    lin_G, lin_h, soc_G, soc_h = [], [], [], []
    for i in range(nc):
        Bi, ai, ni = B[3 * i:3 * i + 3], a[3 * i:3 * i + 3], nrm[i]
        lin_G.append(-ni @ Bi)
        lin_h.append(ni @ ai - f_min)
        soc_G += [-kappa * ni @ Bi, *(-Bi)]
        soc_h += [kappa * ni @ ai, *ai]
    G = np.vstack([lin_G, soc_G])
    h = np.concatenate([lin_h, soc_h])
    return {"n": len(pairs), "G": G, "h": h, "l": nc, "q": [4] * nc, "P": 2 * np.eye(len(pairs)),
            "c": np.zeros(len(pairs)), "a": a, "B": B, "normals": nrm, "kappa": kappa, "f_min": f_min}


def clarabel_y(prob: dict) -> np.ndarray:
    try:
        import clarabel
    except ImportError:
        raise Missing("clarabel is not installed (pip install clarabel): it gives the reference y") from None
    from scipy import sparse

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-9
    cones = [clarabel.NonnegativeConeT(prob["l"])] + [clarabel.SecondOrderConeT(qi) for qi in prob["q"]]
    sol = clarabel.DefaultSolver(sparse.csc_matrix(prob["P"]), prob["c"], sparse.csc_matrix(prob["G"]), prob["h"],
                                 cones, settings).solve()
    if str(sol.status) != "Solved":
        raise RollgenError(f"Clarabel did not solve the reference problem: {sol.status}")
    return np.array(sol.x)


# ---------------------------------------------------------------------------------------------
# qocogen


def dense_csc(M: np.ndarray):
    """M as CSC with every entry stored (qocogen keeps stored zeros as structural nonzeros)."""
    from scipy import sparse

    rows, cols = M.shape
    return sparse.csc_matrix((M.T.ravel(), np.tile(np.arange(rows), cols), np.arange(0, rows * cols + 1, rows)),
                             shape=M.shape)


def generate(prob: dict, out: Path) -> Path:
    """qocogen's solver for the problem in out/qoco_custom (its console output swallowed)."""
    import qocogen
    from scipy import sparse

    n, m = prob["n"], len(prob["h"])
    with contextlib.redirect_stdout(io.StringIO()):
        qocogen.generate_solver(n, m, 0, sparse.csc_matrix(prob["P"]), prob["c"], None, None, dense_csc(prob["G"]),
                                prob["h"], prob["l"], len(prob["q"]), prob["q"], str(out), NAME)
    return out / NAME


HOST_MAIN = r"""
#include <stdio.h>
#include "qoco_custom.h"
int main(void)
{
    static Workspace work;
    int i;
    set_default_settings(&work);
#ifdef QOCO_TOL
    work.settings.abstol = work.settings.reltol = QOCO_TOL;
#endif
    load_data(&work);
    qoco_custom_solve(&work);
    printf("%d %d", (int)work.sol.status, work.sol.iters);
    for (i = 0; i < work.n; ++i) printf(" %.17g", (double)work.sol.x[i]);
    printf("\n");
    return 0;
}
"""

# The firmware's main: one solve between the markers of rollgen's counting plugin, its result as
# hexadecimal bit patterns over semihosting (no printf: nothing links malloc), then an empty
# marked region (the counting overhead). Without WITH_SOLVER: the same firmware minus the solver.
ARM_MAIN = r"""
#include <stdint.h>
#include "semihost.h"
#ifdef WITH_SOLVER
#include "qoco_custom.h"
static Workspace work;
#endif

__attribute__((noinline)) void rg_mark_begin(void) { __asm__ volatile(""); }
__attribute__((noinline)) void rg_mark_end(void) { __asm__ volatile(""); }

static char *put_hex(uint64_t v, int digits, char *out)
{
    static const char hex[] = "0123456789abcdef";
    int i;
    for (i = digits - 1; i >= 0; --i) {
        out[i] = hex[v & 0xF];
        v >>= 4;
    }
    return out + digits;
}

int main(void)
{
    char line[4 * 18 + 8], *p = line;
    int status = 1;
#ifdef WITH_SOLVER
    int i;
    set_default_settings(&work);
#ifdef QOCO_TOL
    work.settings.abstol = work.settings.reltol = QOCO_TOL;
#endif
    load_data(&work);
    rg_mark_begin();
    qoco_custom_solve(&work);
    rg_mark_end();
    status = work.sol.status;
    *p++ = 'q';
    p = put_hex((uint64_t)status, 2, p);
    *p++ = ' ';
    p = put_hex((uint64_t)work.sol.iters, 4, p);
    for (i = 0; i < 3; ++i) {
        union { double d; uint64_t u; } bits;
        bits.d = (double)work.sol.x[i];
        *p++ = ' ';
        p = put_hex(bits.u, 16, p);
    }
#endif
    *p++ = '\n';
    *p = 0;
    semihost_write(line);
    rg_mark_begin();
    rg_mark_end();
    return status == 1 ? 0 : 1;  /* QOCO_CUSTOM_SOLVED */
}
"""


# Generated code compiled as is, apart from this: with DISABLE_PRINTING (no printf, which would link
# malloc) qoco_custom.c still calls print_header/print_footer/log_iter, whose declarations utils.h
# then leaves out (their bodies are empty): an implicit declaration, an error from GCC 14 on.
SOLVER_CFLAGS = ["-DDISABLE_PRINTING", "-Wno-implicit-function-declaration"]


def float_port(solver: Path, dest: Path) -> Path:
    """A single-precision copy of the generated solver by text substitution (qocogen has no float
    option): double -> float, sqrt -> sqrtf, every floating literal gets an f suffix."""
    import re

    literal = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+|\.\d+(?:[eE][-+]?\d+)?)(?![\w.])")
    shutil.copytree(solver, dest, dirs_exist_ok=True)
    for f in [*dest.glob("*.c"), *dest.glob("*.h")]:
        text = re.sub(r"\bdouble\b", "float", f.read_text())
        text = re.sub(r"\bsqrt\(", "sqrtf(", text)
        f.write_text(literal.sub(lambda m: m.group(1) + "f", text))
    return dest


def host_solve(solver: Path, build: Path, defines=()) -> tuple[int, int, np.ndarray]:
    """(status, iterations, y) of the generated solver built for the host."""
    from rollgen.runtime.build import find_compiler
    from rollgen.runtime.firmware import _run

    build.mkdir(parents=True, exist_ok=True)
    (build / "host_main.c").write_text(HOST_MAIN)
    exe = build / "host_solve"
    _run([find_compiler(), "-O2", *SOLVER_CFLAGS, *defines, "-I", str(solver), str(build / "host_main.c"),
          *(str(solver / s) for s in SOLVER_SOURCES), "-lm", "-o", str(exe)], "building the solver for the host")
    fields = _run([str(exe)], "running the host solver").stdout.split()
    return int(fields[0]), int(fields[1]), np.array([float(v) for v in fields[2:]])


def tdb(sections: dict[str, int]) -> np.ndarray:
    """text (with .ARM.exidx, as rollgen's firmware report counts it), data, bss of an ELF."""
    return np.array([sections.get(".text", 0) + sections.get(".ARM.exidx", 0), sections.get(".data", 0),
                     sections.get(".bss", 0)])


def arm_build(solver: Path, build: Path, defines=()) -> dict:
    """The solver's objects, the firmware with and without the solver; sizes in bytes. Refused
    (like rollgen's firmware) when anything references or links a heap function."""
    from rollgen.runtime import firmware as fw

    gcc = fw._tool("arm-none-eabi-gcc")
    build.mkdir(parents=True, exist_ok=True)
    for fname in ("startup.c", "semihost.c", "semihost.h", "mps2_an386.ld"):
        shutil.copy(fw.firmware_dir() / fname, build / fname)
    (build / "main.c").write_text(ARM_MAIN)

    def cc(src: Path, obj: Path, *extra: str) -> str:
        fw._run([gcc, *fw.ARM_FLAGS, "-ffunction-sections", "-fdata-sections", *SOLVER_CFLAGS, *defines, *extra,
                 "-I", str(solver), "-I", str(build), "-c", str(src), "-o", str(obj)], f"arm-none-eabi-gcc {src.name}")
        return str(obj)

    solver_objs = [cc(solver / s, build / (Path(s).stem + ".o")) for s in SOLVER_SOURCES]
    base = [cc(build / "startup.c", build / "startup.o"), cc(build / "semihost.c", build / "semihost.o")]
    heap = fw._heap_references(solver_objs)
    if heap:
        raise RollgenError("the generated solver references heap functions: " + "; ".join(heap))
    elf, empty = build / "qoco_fw.elf", build / "empty_fw.elf"
    fw._link(gcc, build, [*solver_objs, *base, cc(build / "main.c", build / "main.o", "-DWITH_SOLVER")], elf)
    fw._link(gcc, build, [*base, cc(build / "main.c", build / "main_empty.o")], empty)

    lines = fw._run([fw._tool("arm-none-eabi-size"), *solver_objs], "arm-none-eabi-size").stdout.splitlines()[1:]
    objects = np.sum([[int(v) for v in line.split()[:3]] for line in lines], axis=0)
    nm = fw._run([fw._tool("arm-none-eabi-nm"), "-S", str(build / "main.o")], "arm-none-eabi-nm").stdout
    work = next(int(p[1], 16) for p in (ln.split() for ln in nm.splitlines()) if len(p) == 4 and p[3] == "work")
    whole = tdb(fw._sections(elf))
    return {"objects": objects, "elf": elf, "whole": whole, "growth": whole - tdb(fw._sections(empty)),
            "workspace": work}


def arm_run(elf: Path, build: Path, timeout: float = 600) -> dict:
    """Run the firmware under QEMU with rollgen's counting plugin: status, iterations, y, and the
    instructions of the solve (the marked region less the empty region's counting overhead, as
    rollgen.runtime.firmware.report counts them)."""
    from rollgen.runtime import firmware as fw

    syms = fw._symbols(elf)
    counts = build / "count.txt"
    begin, end = hex(syms["rg_mark_begin"] & ~1), hex(syms["rg_mark_end"] & ~1)
    cmd = [fw._tool("qemu-system-arm"), "-M", "mps2-an386", "-nographic", "-semihosting-config",
           "enable=on,target=native", "-kernel", str(elf),
           "-plugin", f"{fw.count_plugin()},begin={begin},end={end},out={counts}"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise RollgenError(f"QEMU did not finish within {timeout:.0f} s") from None
    line = next((ln.split() for ln in (r.stdout + "\n" + r.stderr).splitlines() if ln.startswith("q")), None)
    if line is None or len(line) != 5:
        raise RollgenError(f"the firmware printed no result (exit status {r.returncode}):\n{r.stdout[-2000:]}"
                           f"\n{r.stderr[-2000:]}")
    regions, total, empty = (int(v) for v in counts.read_text().split()[:3])
    if regions != 2:
        raise RollgenError(f"the counting plugin saw {regions} marked regions, expected 2")
    y = np.array([struct.unpack("<d", struct.pack("<Q", int(v, 16)))[0] for v in line[2:]])
    return {"status": int(line[0][1:], 16), "iters": int(line[1], 16), "y": y, "instructions": total - 2 * empty}


# ---------------------------------------------------------------------------------------------

STATUS = {0: "unsolved", 1: "solved", 2: "solved inaccurately", 3: "numerical error", 4: "max iterations"}
FLOAT_TOL = "1e-4f"  # the float port's abstol = reltol (qocogen's 1e-7 stalls in float: "numerical error")


def check_tools() -> None:
    import importlib

    for package in ("qocogen", "clarabel"):
        try:
            importlib.import_module(package)
        except ImportError as e:
            raise Missing(f"{package} is not installed or does not import (pip install {package}): {e}") from None
    missing = [t for t in ARM_TOOLS if not shutil.which(t)]
    if missing:
        from rollgen.runtime.firmware import INSTALL_HINT

        raise Missing(f"{', '.join(missing)} not found: the Cortex-M4F build needs the Arm toolchain "
                      f"({INSTALL_HINT})")


def measure(solver: Path, build: Path, y_ref: np.ndarray, defines=()) -> dict:
    status, iters, y = host_solve(solver, build / "host", defines)
    res = {"status": status, "iters": iters, "err_host": float(np.max(np.abs(y - y_ref))),
           **arm_build(solver, build / "arm", defines)}
    if shutil.which("qemu-system-arm"):
        res["m4"] = arm_run(res["elf"], build / "arm")
        res["err_m4"] = float(np.max(np.abs(res["m4"]["y"] - y_ref)))
    return res


def run(out: Path) -> int:
    from importlib.metadata import version

    from rollgen.runtime.firmware import ARM_FLAGS

    out.mkdir(parents=True, exist_ok=True)
    prob = problem()
    y_ref = clarabel_y(prob)
    solver = generate(prob, out)
    dbl = measure(solver, out / "build" / "double", y_ref)
    flt = measure(float_port(solver, out / "qoco_custom_float"), out / "build" / "float", y_ref,
                  [f"-DQOCO_TOL={FLOAT_TOL}"])

    size = lambda v: "/".join(str(int(x)) for x in v)  # noqa: E731
    rows = [("precision", "double (as generated)", f"float (text port, tol {FLOAT_TOL[:-1]})"),
            ("solver objects text/data/bss (B)", size(dbl["objects"]), size(flt["objects"])),
            ("Workspace struct, static (B)", dbl["workspace"], flt["workspace"]),
            ("firmware growth text/data/bss (B)", size(dbl["growth"]), size(flt["growth"])),
            ("whole firmware text/data/bss (B)", size(dbl["whole"]), size(flt["whole"])),
            ("iterations (host)", f"{dbl['iters']} ({STATUS.get(dbl['status'], dbl['status'])})",
             f"{flt['iters']} ({STATUS.get(flt['status'], flt['status'])})")]
    if "m4" in dbl:
        rows += [("iterations (M4F)", *(f"{r['m4']['iters']} ({STATUS.get(r['m4']['status'], '?')})" for r in (dbl, flt))),
                 ("instructions / solve (M4F)", dbl["m4"]["instructions"], flt["m4"]["instructions"])]
    else:
        rows.append(("instructions / solve (M4F)", "not measured: qemu-system-arm missing", ""))
    rows.append(("max |y - y_clarabel| (host)", f"{dbl['err_host']:.1e}", f"{flt['err_host']:.1e}"))
    if "m4" in dbl:
        rows.append(("max |y - y_clarabel| (M4F)", f"{dbl['err_m4']:.1e}", f"{flt['err_m4']:.1e}"))

    print(f"generator  qocogen {version('qocogen')} (QOCO {version('qoco')} interior point, generated C)")
    print(f"problem    n={prob['n']}, m={len(prob['h'])} (R+^{prob['l']} x Q^4 x Q^4 x Q^4), p=0, nnz(P)={prob['n']}, "
          f"nnz(G)={prob['G'].size}; {SPEC.name} at its assembled start")
    print(f"target     Cortex-M4F (QEMU mps2-an386), arm-none-eabi-gcc {' '.join(ARM_FLAGS)}")
    print(f"y*         {' '.join(f'{v:+.9f}' for v in y_ref)} (Clarabel {version('clarabel')})")
    print()
    w0, w1 = max(len(r[0]) for r in rows), max(len(str(r[1])) for r in rows)
    for k, a, b in rows:
        print(f"{k:<{w0}}  {str(a):<{w1}}  {b}")
    print("\nsolver objects: the five generated .c files; firmware growth: the linked ELF (--gc-sections) less the "
          "same firmware without the solver,\ni.e. the used solver code + libgcc soft double / libm sqrt + Workspace; "
          "instructions: one qoco_custom_solve (set_default_settings\nand load_data run before the marker). The "
          "float column is not qocogen output (it has no float option): checked to 1e-3 only.")
    ok = dbl["status"] == 1 and dbl["err_host"] <= TOL and ("m4" not in dbl or (dbl["m4"]["status"] == 1
                                                                                and dbl["err_m4"] <= TOL))
    if not ok:
        print(f"bench/qocogen_socp.py: the generated solver did not solve the problem to {TOL:g} of Clarabel's y",
              file=sys.stderr)
        return 1
    if flt["err_host"] > 1e-3:
        print("bench/qocogen_socp.py: the float port did not solve the problem to 1e-3", file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="keep the generated solver and the builds here (default: a temp dir)")
    args = ap.parse_args(argv)
    try:
        check_tools()
        with tempfile.TemporaryDirectory(prefix="qocogen-socp-") as tmp:
            return run((args.out or Path(tmp)).resolve())
    except Missing as e:
        print(f"bench/qocogen_socp.py: {e}", file=sys.stderr)
        return 2
    except RollgenError as e:
        print(f"bench/qocogen_socp.py: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
