"""The generated float controller on an emulated Cortex-M4F (issue 7): torques agree with the
host, no heap, small stack, and a measured instruction count."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from rollgen import pipeline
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
    for key in ("text_bytes", "data_bytes", "bss_bytes", "stack_bytes", "heap_bytes",
                "instructions_per_control_call", "samples", "max_rel_err_vs_host"):
        assert key in rep
    assert rep["samples"] >= 100
    assert rep["max_rel_err_vs_host"] <= 1e-3
    assert rep["heap_bytes"] == 0 and rep["stack_bytes"] <= 1024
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
