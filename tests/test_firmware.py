"""The generated float controller on an emulated Cortex-M4F (issue 7): torques agree with the
host, no heap, small stack (the worst call chain of every entry point, through newlib's libm:
issue 10, item 8), and a measured instruction count."""

import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from rollgen import pipeline
from rollgen.runtime import firmware
from conftest import SPECS

TOOLS = ("arm-none-eabi-gcc", "qemu-system-arm")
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
    # the files a user copies are the generated ones, unchanged
    model = pipeline.model_for(str(SPECS[name]))
    files = pipeline.c_files(model, "float")
    for fname in (f"{name}.c", f"{name}.h"):
        assert (out / "build" / fname).read_text() == files[fname]
    check_stack(name, out, rep, files[f"{name}.h"])


# sinf's branch for large arguments (Payne-Hanek reduction): what the worst chain goes through
LIBM_BRANCH = ["sinf", "__ieee754_rem_pio2f", "__kernel_rem_pio2f"]


def check_stack(name, out, rep, header):
    """stack_bytes is the worst call chain over the entry points, not the largest frame."""
    public = sorted(set(re.findall(rf"\bint ({name}_\w+)\(", header)))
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
    fns = [f["function"] for f in control["chain"]]
    assert fns[:2] == [f"{name}_control", f"{name}_sincos"] and fns[2:5] == LIBM_BRANCH, fns
    assert control["bytes"] > control["chain"][0]["frame_bytes"] and rep["stack_bytes"] > largest_frame
    assert {f["frame_from"] for f in control["chain"][2:]} == {"objdump"}
    # the disassembly, which sizes newlib's frames, gives gcc's -fstack-usage frames on the
    # generated functions, and the same chains when it sizes every frame itself
    elf = out / "build" / f"{name}_entries.elf"
    dis = firmware.stack_analysis(elf, {}, public)
    for fn, b in rep["stack_bytes_per_function"].items():
        assert dis["objdump_frames"][fn] == b, fn
    assert {e: c["bytes"] for e, c in dis["entries"].items()} == {e: c["bytes"] for e, c in chains.items()}
    # __kernel_rem_pio2f's frame, read off its prologue independently of the analysis
    text = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)], capture_output=True,
                          text=True).stdout
    body = text.split("<__kernel_rem_pio2f>:\n", 1)[1].split("\n\n", 1)[0].splitlines()[:3]
    regs = re.search(r"\{(.*)\}", body[0]).group(1).split(", ")
    d = re.search(r"vpush\t\{d(\d+)-d(\d+)\}", body[1])
    sub = int(re.search(r"sub\tsp, #(\d+)", body[2]).group(1))
    expect = 4 * len(regs) + 8 * (int(d.group(2)) - int(d.group(1)) + 1) + sub
    assert rep["stack_frame_bytes"]["__kernel_rem_pio2f"] == expect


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
