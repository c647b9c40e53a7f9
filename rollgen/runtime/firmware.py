"""Cross-compile the generated float controller for a Cortex-M4F, run it under QEMU's
mps2-an386 board with ARM semihosting, and measure it: agreement with the host's double
results, text/data/bss, stack per function (-fstack-usage), heap (none may be linked), and the
exact number of instructions per control call (a QEMU TCG plugin counting between markers)."""

from __future__ import annotations

import json
import os
import re
import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import RollgenError, ToolchainError
from .build import cache_dir, find_compiler

ARM_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2", "-fno-math-errno",
             "-ffp-contract=off"]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
HEAP_SYMBOLS = ("malloc", "_malloc_r", "free", "_free_r", "_sbrk", "_sbrk_r", "calloc", "realloc")
INSTALL_HINT = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"


def firmware_dir() -> Path:
    """The example firmware sources (examples/firmware, installed as rollgen.firmware)."""
    from ..resources import resource_dir

    return resource_dir("firmware")


def _tool(name: str) -> str:
    path = shutil.which(name)
    if not path:
        raise ToolchainError(f"{name} not found: the firmware target needs the Arm toolchain and QEMU "
                             f"({INSTALL_HINT})")
    return path


def _run(cmd: list[str], what: str, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise ToolchainError(f"{what} failed:\n{(r.stderr or r.stdout).strip()}")
    return r


def c_float_literal(v: float) -> str:
    """An exact C99 hexadecimal float literal of the float32 nearest to v."""
    f = float(np.float32(v))
    return f"{f.hex()}F" if np.isfinite(f) else "0.0F"


def samples_header(name: str, states: np.ndarray, refs: np.ndarray, params: np.ndarray, nq: int) -> str:
    rows = lambda a: ",\n".join("    {" + ", ".join(c_float_literal(v) for v in r) + "}" for r in a)  # noqa: E731
    return (f"/* Sample states for the firmware test, recorded from a host simulation by rollgen. */\n"
            f"#ifndef RG_SAMPLES_H\n#define RG_SAMPLES_H\n#include \"{name}.h\"\n"
            f"typedef {name}_real rg_real;\n#define RG_NSAMPLES {len(states)}\n#define RG_NQ {nq}\n"
            f"static const rg_real rg_states[RG_NSAMPLES][{states.shape[1]}] = {{\n{rows(states)}\n}};\n"
            f"static const rg_real rg_refs[RG_NSAMPLES][9] = {{\n{rows(refs)}\n}};\n"
            f"static const rg_real rg_params[{len(params)}] = {{" + ", ".join(c_float_literal(v) for v in params)
            + "};\n#endif\n")


def count_plugin() -> Path:
    """The host-built instruction-counting QEMU plugin (cached by source hash)."""
    import hashlib

    src = (firmware_dir() / "count_plugin.c").read_text()
    key = hashlib.sha256(src.encode()).hexdigest()[:16]
    lib = cache_dir() / "qemu-plugin" / key / "libcount.so"
    if not lib.exists():
        lib.parent.mkdir(parents=True, exist_ok=True)
        tmp = lib.with_suffix(f".tmp{os.getpid()}")
        with tempfile.TemporaryDirectory() as d:
            Path(d, "count_plugin.c").write_text(src)
            _run([find_compiler(), "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-o", str(tmp),
                  str(Path(d, "count_plugin.c"))], "building the QEMU counting plugin")
        os.replace(tmp, lib)
    return lib


def _sections(elf: Path) -> dict[str, int]:
    out = _run([_tool("arm-none-eabi-size"), "-A", str(elf)], "arm-none-eabi-size").stdout
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


def _symbols(elf: Path) -> dict[str, int]:
    out = _run([_tool("arm-none-eabi-nm"), str(elf)], "arm-none-eabi-nm").stdout
    syms = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            syms[parts[2]] = int(parts[0], 16)
    return syms


def _stack_usage(build: Path, name: str) -> dict[str, int]:
    su = {}
    for f in build.glob("*.su"):
        if not f.name.startswith(name):
            continue
        for line in f.read_text().splitlines():
            m = re.match(r".*:(\w+)\s+(\d+)\s+(\w+)", line)
            if m:
                su[m.group(1)] = int(m.group(2))
    return su


def build_and_run(name: str, c_files: dict[str, str], states: np.ndarray, refs: np.ndarray, params: np.ndarray,
                  nq: int, out: Path, timeout: float = 600) -> dict:
    """Build the firmware into ``out`` (fw.elf and its build folder) and run it; the raw results."""
    gcc = _tool("arm-none-eabi-gcc")
    qemu = _tool("qemu-system-arm")
    fw = firmware_dir()
    out = Path(out).resolve()
    build = out / "build"
    build.mkdir(parents=True, exist_ok=True)
    for fname in ("startup.c", "semihost.c", "semihost.h", "main.c", "mps2_an386.ld"):
        shutil.copy(fw / fname, build / fname)
    for fname, text in c_files.items():
        (build / fname).write_text(text)
    (build / "samples.h").write_text(samples_header(name, states, refs, params, nq))
    objs = []
    for src in (f"{name}.c", "startup.c", "semihost.c", "main.c"):
        obj = build / (Path(src).stem + ".o")
        _run([gcc, *ARM_FLAGS, *STRICT, "-ffunction-sections", "-fdata-sections", "-fstack-usage",
              f"-DHAND={name}", "-I", str(build), "-c", str(build / src), "-o", str(obj)],
             f"arm-none-eabi-gcc {src}", cwd=build)
        objs.append(str(obj))
    elf = out / f"{name}.elf"
    _run([gcc, *ARM_FLAGS, "-nostartfiles", "--specs=nano.specs", "-T", str(build / "mps2_an386.ld"),
          "-Wl,--gc-sections", *objs, "-lm", "-lc", "-lgcc", "-o", str(elf)], "linking the firmware")
    syms = _symbols(elf)
    heap = [s for s in HEAP_SYMBOLS if s in syms]
    if heap:
        raise RollgenError(f"the firmware links heap functions ({', '.join(heap)}): the generated code must not allocate")
    begin, end = syms["rg_mark_begin"] & ~1, syms["rg_mark_end"] & ~1
    counts = out / "build" / "count.txt"
    cmd = [qemu, "-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
           "-kernel", str(elf), "-plugin", f"{count_plugin()},begin={hex(begin)},end={hex(end)},out={counts}"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise ToolchainError(f"QEMU did not finish within {timeout:.0f} s") from None
    text = r.stdout + "\n" + r.stderr  # semihosting console output may go to either
    lines = [ln for ln in text.splitlines() if re.match(r"^s\d( [0-9a-f]{8})+$", ln)]
    if len(lines) != len(states):
        raise ToolchainError(f"the firmware printed {len(lines)} results for {len(states)} samples "
                             f"(exit status {r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    status = np.array([int(ln.split()[0][1:]) for ln in lines])
    tau = np.array([[struct.unpack("<f", struct.pack("<I", int(h, 16)))[0] for h in ln.split()[1:]] for ln in lines])
    regions, total, last = (int(v) for v in counts.read_text().split())
    sec = _sections(elf)
    su = _stack_usage(build, name)
    return {"exit_status": r.returncode, "status": status, "tau": tau, "regions": regions, "instructions": total,
            "empty_region": last, "sections": sec, "stack": su, "elf": elf}


def report(name: str, raw: dict, host_tau: np.ndarray) -> dict:
    """report.json: sizes, stack, heap, instructions per call, agreement with the host."""
    n = len(host_tau)
    per_call = (raw["instructions"] - raw["empty_region"]) / max(1, raw["regions"] - 1) - raw["empty_region"]
    scale = np.maximum(np.max(np.abs(host_tau), axis=1), 1e-6)
    rel = np.max(np.abs(raw["tau"] - host_tau), axis=1) / scale
    sec = raw["sections"]
    fn_stack = {k: v for k, v in raw["stack"].items() if k.startswith(name)}
    return {
        "hand": name,
        "target": "Cortex-M4F (QEMU mps2-an386), " + " ".join(ARM_FLAGS),
        "text_bytes": int(sec.get(".text", 0) + sec.get(".ARM.exidx", 0)),
        "data_bytes": int(sec.get(".data", 0)),
        "bss_bytes": int(sec.get(".bss", 0)),
        "stack_bytes": int(max(fn_stack.values())) if fn_stack else 0,
        "stack_bytes_per_function": fn_stack,
        "heap_bytes": 0,
        "instructions_per_control_call": float(per_call),
        "samples": int(n),
        "max_rel_err_vs_host": float(np.max(rel)),
        "nonzero_status_samples": int(np.sum(raw["status"] != 0)),
        "exit_status": int(raw["exit_status"]),
        "elf": Path(raw["elf"]).name,
    }


def write_report(out: Path, doc: dict) -> None:
    (out / "report.json").write_text(json.dumps(doc, indent=2) + "\n")
