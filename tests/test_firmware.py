"""The generated float controller on an emulated Cortex-M4F (issue 7): torques agree with the
host, no heap, small stack (the worst call chain of every entry point, through newlib's libm:
issue 10, item 8), and a measured instruction count. Built with CMake: the example's project
add_subdirectory()s the hand's generated CMakeLists.txt, for the Arm toolchain file; the 1 kHz
control loop in SysTick's interrupt on the same target (issue 14, item 4)."""

import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from rollgen import pipeline
from rollgen.emit.c import render_cmake
from rollgen.runtime import firmware
from conftest import SPATIAL_SPECS, SPECS

TOOLS = ("arm-none-eabi-gcc", "qemu-system-arm", "cmake")
missing = [t for t in TOOLS if not shutil.which(t)]
if missing and not os.environ.get("CI"):
    pytest.skip(f"firmware toolchain not installed ({', '.join(missing)}); .ci/run installs it",
                allow_module_level=True)


@pytest.mark.parametrize("name", list(SPECS))
def test_firmware_on_cortex_m4f(name, tmp_path):
    out = tmp_path / "fw"
    r = subprocess.run([sys.executable, "-m", "rollgen", "firmware", str(SPECS[name]), "--out", str(out)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((out / "report.json").read_text())
    for key in ("text_bytes", "data_bytes", "bss_bytes", "stack_bytes", "worst_stack_chain", "stack_chains",
                "stack_bound_exact", "stack_bytes_per_function", "heap_bytes", "heap_bytes_how",
                "instructions_per_control_call", "samples", "max_rel_err_vs_host"):
        assert key in rep
    assert rep["samples"] >= 100
    assert rep["max_rel_err_vs_host"] <= 1e-3
    assert rep["heap_bytes"] == 0 and rep["stack_bytes"] <= 4096  # the worst chain: NAME_estimate
    assert rep["stack_chains"][f"{name}_control"]["bytes"] <= 1024
    assert 0 < rep["text_bytes"] < 256 * 1024
    assert rep["instructions_per_control_call"] > 100 and rep["nonzero_status_samples"] == 0
    assert (out / f"{name}.elf").exists()
    nm = subprocess.run(["arm-none-eabi-nm", str(out / f"{name}.elf")], capture_output=True, text=True).stdout
    assert not any(f" {s}\n" in nm for s in ("malloc", "_sbrk", "free")), "heap functions linked"
    # the files a user copies are the generated ones, unchanged, built through their CMakeLists.txt
    model = pipeline.model_for(str(SPECS[name]))
    files = pipeline.c_files(model, "float")
    for fname in (f"{name}.c", f"{name}.h"):
        assert (out / "src" / name / fname).read_text() == files[fname]
    assert (out / "src" / name / "CMakeLists.txt").read_text() == render_cmake(model, "float")
    check_cmake_build(out, name, ["main.c", "startup.c", "semihost.c", f"{name}.c"])
    check_stack(name, out, rep, files[f"{name}.h"])


def ball_firmware(out, *extra) -> dict:
    """`rollgen firmware` of three_finger_ball with the optimal internal force: its report."""
    r = subprocess.run([sys.executable, "-m", "rollgen", "firmware", str(SPATIAL_SPECS["three_finger_ball"]),
                        "--internal-force", "optimal", "--out", str(out), *extra],
                       capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def ball_optimal(tmp_path_factory):
    return ball_firmware(tmp_path_factory.mktemp("fw") / "fw")


def test_firmware_spatial_hand_with_the_optimal_internal_force(ball_optimal):
    """Issue 12, item 4: the spatial example hand with the exact optimal internal force (the
    cone program's interior-point kernels) on the target: torques within 1e-3 of the host's
    double at >= 100 states, every call converged, no heap, and the worst stack chain of the
    control law -- the model out of line, then the solver's kernels -- within 2 KiB as a bound
    (every frame sized, no recursion)."""
    name, rep = "three_finger_ball", ball_optimal
    assert rep["samples"] >= 100 and rep["nonzero_status_samples"] == 0 and rep["heap_bytes"] == 0
    assert rep["max_rel_err_vs_host"] <= 1e-3
    control = rep["stack_chains"][f"{name}_control"]
    assert control["exact"] and control["bytes"] <= 2048, control["text"]
    assert f"{name}_control_model" in control["text"]  # the model's frame is not under the solver's
    assert rep["instructions_per_control_call"] > 5000  # counted: the solver's iterations


def test_firmware_warm_started_control(ball_optimal, tmp_path):
    """`--measure warm`: NAME_control_warm on the target, each call's warm array left by a call at
    the sample 1 ms before (as in a control loop): torques within 1e-3 of the host's double, no
    heap, its stack chain within 2 KiB, and fewer instructions than NAME_control from the start
    on the same samples (measured 10 318 against 18 622: the warm start is taken, two Newton steps
    instead of the interior-point solve; both counts exact)."""
    name = "three_finger_ball"
    rep = ball_firmware(tmp_path / "fw", "--measure", "warm")
    assert rep["samples"] >= 100 and rep["nonzero_status_samples"] == 0 and rep["heap_bytes"] == 0
    assert rep["max_rel_err_vs_host"] <= 1e-3
    warm = rep["stack_chains"][f"{name}_control_warm"]
    assert warm["exact"] and warm["bytes"] <= 2048, warm["text"]
    assert rep["instructions_per_control_call"] < 0.75 * ball_optimal["instructions_per_control_call"]


def test_measure_warm_without_the_optimal_internal_force_is_a_clear_error(tmp_path, capsys):
    """`--measure warm` on a build without the solver (the shipped spec's heuristic mode) names
    what is missing and exits 2, before any simulation or build, writing nothing."""
    from rollgen import cli

    out = tmp_path / "fw"
    assert cli.main(["firmware", str(SPATIAL_SPECS["three_finger_ball"]), "--measure", "warm", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--measure warm" in err and "--internal-force optimal" in err and "Traceback" not in err
    assert not out.exists()


def check_cmake_build(out, name, sources):
    """DIR/build is a CMake build of DIR/src (examples/firmware + the hand's folder) for the Arm
    toolchain file, compiling every object with the measured target and strict flags."""
    cache = (out / "build" / "CMakeCache.txt").read_text()
    assert "arm-none-eabi.cmake" in cache and f"HAND:STRING={name}" in cache
    comps = json.loads((out / "build" / "compile_commands.json").read_text())
    compiled = {os.path.basename(c["file"]): c["command"].split() for c in comps}
    assert set(sources) <= set(compiled), sorted(compiled)
    for src in sources:
        args = compiled[src]
        assert args[0].endswith("arm-none-eabi-gcc")
        for flag in (*firmware.ARM_FLAGS, *firmware.STRICT, "-fstack-usage"):
            assert flag in args, (src, flag)
    lib = comps[[os.path.basename(c["file"]) for c in comps].index(f"{name}.c")]
    assert "-fno-finite-math-only" in lib["command"]  # the generated library's own flags


def prologue_bytes(disassembly: str, fn: str) -> int:
    """The bytes a leaf function's prologue reserves, read off its first instructions (push,
    vpush, sub sp) independently of rollgen's stack analysis."""
    body = disassembly.split(f"<{fn}>:\n", 1)[1].split("\n\n", 1)[0].splitlines()
    total = 0
    for ln in body[:8]:
        if m := re.search(r"\tpush(?:\.w)?\t\{(.*)\}", ln):
            total += 4 * len(m.group(1).split(", "))
        elif m := re.search(r"\tvpush\t\{(.*)\}", ln):
            for item in m.group(1).split(", "):  # d8, or d8-d11
                lo, _, hi = item.partition("-")
                total += 8 * (int((hi or lo)[1:]) - int(lo[1:]) + 1)
        elif m := re.search(r"\tsub(?:\.w)?\tsp, (?:sp, )?#(\d+)", ln):
            total += int(m.group(1))
        elif re.search(r"\t(b|bl|bx|pop)(\.n|\.w)?\t", ln):
            break
    return total


def check_stack(name, out, rep, header):
    """stack_bytes is the worst call chain over the entry points, not the largest frame."""
    # the header's prototypes (int NAME_f(...), const char *NAME_status_name(...), ...)
    public = sorted(set(re.findall(rf"^[A-Za-z_][\w *]*?\b({name}_\w+)\(", header, re.M)))
    chains = rep["stack_chains"]
    assert sorted(chains) == public and len(public) >= 9
    assert rep["stack_bound_exact"] and rep["stack_bound_notes"] == []
    assert rep["stack_bytes"] == max(c["bytes"] for c in chains.values())
    assert rep["worst_stack_chain"] == max(chains.values(), key=lambda c: c["bytes"])["chain"]
    assert rep["heap_bytes"] == 0 and "malloc" in rep["heap_bytes_how"]
    largest_frame = max(rep["stack_bytes_per_function"].values())
    for entry, c in chains.items():
        assert c["exact"] and c["chain"][0]["function"] == entry
        assert c["bytes"] == sum(f["frame_bytes"] for f in c["chain"])  # no tail call on these chains
        assert c["chain"][0]["frame_bytes"] == rep["stack_bytes_per_function"][entry]
    control = chains[f"{name}_control"]
    # NAME_control calls its NAME_control_diag twin (the body), which calls sincos, whose
    # reduction of huge angles calls newlib's frexpf -- and no libm sine (none is linked)
    fns = [f["function"] for f in control["chain"] if f["function"] != f"{name}_control_diag"]
    assert fns == [f"{name}_control", f"{name}_sincos", "frexpf"], fns
    assert not {"sinf", "cosf", "__kernel_rem_pio2f"} & set(rep["stack_frame_bytes"])
    assert control["bytes"] > control["chain"][0]["frame_bytes"] and rep["stack_bytes"] > largest_frame
    assert {f["frame_from"] for f in control["chain"] if not f["function"].startswith(name)} == {"objdump"}
    # the disassembly, which sizes newlib's frames, gives gcc's -fstack-usage frames on the
    # generated functions, and the same chains when it sizes every frame itself
    elf = out / "build" / f"{name}_entries.elf"
    dis = firmware.stack_analysis(elf, {}, public)
    for fn, b in rep["stack_bytes_per_function"].items():
        assert dis["objdump_frames"][fn] == b, fn
    assert {e: c["bytes"] for e, c in dis["entries"].items()} == {e: c["bytes"] for e, c in chains.items()}
    # newlib's frames on the chains, read off their prologues independently of the analysis
    text = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)], capture_output=True,
                          text=True).stdout
    libm = {f["function"] for c in chains.values() for f in c["chain"] if f["frame_from"] == "objdump"}
    assert "frexpf" in libm
    for fn in libm | {f for f in rep["stack_frame_bytes"] if not f.startswith(name)}:
        assert rep["stack_frame_bytes"][fn] == prologue_bytes(text, fn), fn


def test_firmware_sampled_loop_iteration(tmp_path):
    """--measure loop: NAME_estimate from the joint readings, then NAME_control, on the target
    against the same loop on the host (double): torques within 1e-3, every status 0."""
    name = "two_finger_ellipse"
    out = tmp_path / "fw"
    r = subprocess.run([sys.executable, "-m", "rollgen", "firmware", str(SPECS[name]), "--measure", "loop",
                        "--samples", "30", "--out", str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["measured"].startswith("loop iteration") and rep["nonzero_status_samples"] == 0
    assert rep["max_rel_err_vs_host"] <= 1e-3 and rep["samples"] == 30
    assert rep["stack_chains"][f"{name}_estimate"]["bytes"] <= 4096
    assert rep["instructions_per_control_call"] > rep["stack_bytes"]  # counted: thousands of instructions


def vector(elf, index):
    """Word ``index`` of the ELF's vector table (at address 0)."""
    dump = subprocess.run(["arm-none-eabi-objdump", "-s", "--start-address=0", "--stop-address=64", str(elf)],
                          capture_output=True, text=True).stdout
    words = [w for ln in dump.splitlines() if re.match(r"^ [0-9a-f]{4} ", ln) for w in ln.split()[1:5]]
    w = words[index]
    return int.from_bytes(bytes.fromhex(w), "little")


def symbol(elf, name):
    nm = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True).stdout
    return next(int(p[0], 16) for p in (ln.split() for ln in nm.splitlines()) if len(p) == 3 and p[2] == name)


def test_firmware_control_loop_in_systick_interrupt(tmp_path):
    """--measure interrupt: the 1 kHz loop (SysTick_Handler: the encoders of the next sample,
    NAME_estimate from the previous estimate, NAME_control, the torque command) on 30 consecutive
    samples, against the same chained loop on the host (double): the handler ran once per tick,
    torques within 1e-3, zero heap, its instructions counted and its worst stack chain given;
    and examples/firmware builds the same loop with the commands of its README."""
    name = "two_finger_ellipse"
    out = tmp_path / "fw"
    r = subprocess.run([sys.executable, "-m", "rollgen", "firmware", str(SPECS[name]), "--measure", "interrupt",
                        "--samples", "30", "--out", str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((out / "report.json").read_text())
    elf = out / f"{name}_loop.elf"
    assert rep["elf"] == elf.name and elf.exists() and "SysTick" in rep["measured"]
    assert rep["samples"] == 30 and rep["nonzero_status_samples"] == 0 and rep["exit_status"] == 0
    assert rep["max_rel_err_vs_host"] <= 1e-3
    check_cmake_build(out, name, ["loop_main.c", "startup.c", "semihost.c", f"{name}.c"])
    # the handler ran from the timer: it is SysTick's vector, called by nothing, once per tick
    lp = rep["loop"]
    assert vector(elf, 15) == symbol(elf, "SysTick_Handler") | 1
    assert lp["ticks"] == rep["samples"] and lp["overruns"] == 0 and lp["rate_hz"] == 1000
    # instructions of the whole handler, per iteration: the estimate's and the control law's
    # (about 2 800 and 1 600: more than either alone)
    assert lp["instructions_per_iteration"] == rep["instructions_per_control_call"] > 4000
    assert lp["max_instructions_per_iteration"] >= lp["instructions_per_iteration"]
    # the worst stack of one iteration: the handler's frame + its worst callee's chain (the
    # entry point's, as the entries ELF gives it) + the exception frame with the FP context
    chain = lp["stack_chain"]
    assert chain[0]["function"] == "SysTick_Handler" and lp["stack_bound_exact"]
    callee = chain[1]["function"]
    assert callee in (f"{name}_estimate", f"{name}_control")
    assert lp["handler_stack_bytes"] == sum(c["frame_bytes"] for c in chain)
    assert lp["handler_stack_bytes"] == chain[0]["frame_bytes"] + rep["stack_chains"][callee]["bytes"]
    assert lp["exception_frame_bytes"] == 104 and lp["stack_bytes"] == lp["handler_stack_bytes"] + 104
    assert lp["firmware_stack_bytes"] == lp["stack_bytes"] + lp["thread_stack_bytes"] <= 16 * 1024
    assert rep["heap_bytes"] == 0
    nm = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True).stdout
    assert not any(f" {s}\n" in nm for s in firmware.HEAP_SYMBOLS), "heap functions linked"
    # the example folder itself, built as its README says, around the hand and samples rollgen wrote
    fw = firmware.firmware_dir()
    build = tmp_path / "user-build"
    cmake = ["cmake", "-S", str(fw), "-B", str(build), f"-DCMAKE_TOOLCHAIN_FILE={fw / 'arm-none-eabi.cmake'}",
             f"-DHAND={name}", f"-DHAND_DIR={out / 'src' / name}", f"-DSAMPLES_DIR={out / 'src'}"]
    for cmd in (cmake, ["cmake", "--build", str(build), "--target", f"{name}_loop"]):
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr
    assert firmware._sections(build / elf.name) == firmware._sections(elf)  # the same firmware


def test_missing_cmake_is_a_clear_error(tmp_path, monkeypatch):
    which = shutil.which
    monkeypatch.setattr(firmware.shutil, "which", lambda n: None if n == "cmake" else which(n))
    with pytest.raises(firmware.ToolchainError, match="cmake not found.*apt-get install cmake"):
        firmware.build_and_run("leaky", {"leaky.h": "", "leaky.c": ""}, np.zeros((1, 4)), np.zeros((1, 9)),
                               np.zeros(1), 2, tmp_path / "fw")
