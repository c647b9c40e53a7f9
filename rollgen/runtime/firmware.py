"""Cross-compile the generated float controller for a Cortex-M4F with CMake (the example
project examples/firmware add_subdirectory()s the hand's generated CMakeLists.txt; the toolchain
file arm-none-eabi.cmake), run it under QEMU's mps2-an386 board with ARM semihosting, and
measure it: agreement with the host's double results, text/data/bss, the worst stack of every
generated entry point (a static call-graph analysis: frames from -fstack-usage and, for
newlib/libgcc, from the disassembly), heap (none may be referenced or linked) and the exact
number of instructions per control call (a QEMU TCG plugin counting between markers) -- or, for
the 1 kHz control loop in SysTick's interrupt (loop_main.c), per loop iteration, with the
handler's worst stack chain."""

from __future__ import annotations

import bisect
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
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal", "-Werror"]
HEAP_SYMBOLS = ("malloc", "_malloc_r", "free", "_free_r", "_sbrk", "_sbrk_r", "calloc", "_calloc_r", "realloc",
                "_realloc_r", "memalign", "_memalign_r", "aligned_alloc")
INSTALL_HINT = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"


def firmware_dir() -> Path:
    """The example firmware sources (examples/firmware, installed as rollgen.firmware)."""
    from ..resources import resource_dir

    return resource_dir("firmware")


def _tool(name: str, hint: str | None = None) -> str:
    path = shutil.which(name)
    if not path:
        raise ToolchainError(f"{name} not found: the firmware target needs "
                             + (f"CMake ({hint})" if hint else f"the Arm toolchain and QEMU ({INSTALL_HINT})"))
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


def samples_header(name: str, states: np.ndarray, refs: np.ndarray, params: np.ndarray, nq: int,
                   prev: np.ndarray | None = None, dt: float = 0.0, measure: int = 0,
                   prev_refs: np.ndarray | None = None) -> str:
    """samples.h: the recorded states, references and parameters (and for ``measure`` 1, 2 the
    previous samples' states ``prev``, ``dt`` earlier, for NAME_estimate; for ``measure`` 3
    consecutive samples, ``dt`` apart, marked RG_LOOP: loop_main.c's control loop runs on them
    from ``prev``[0], and main.c evaluates them as ``measure`` 2; for ``measure`` 4 the previous
    samples' states and references ``prev``, ``prev_refs``, where main.c's NAME_control_warm
    leaves the warm array it measures from)."""
    rows = lambda a: ",\n".join("    {" + ", ".join(c_float_literal(v) for v in r) + "}" for r in a)  # noqa: E731
    NAME = name.upper()
    loop = "" if prev is None else (
        ("#define RG_LOOP 1 /* consecutive samples, RG_DT apart: loop_main.c's control loop */\n" if measure == 3
         else "")
        + f"#define RG_MEASURE {2 if measure == 3 else measure}\n#define RG_DT {c_float_literal(dt)}\n"
        f"#define RG_NSTATE {NAME}_NSTATE\n"
        f"#define RG_Q_OFFSET {NAME}_STATE_Q_OFFSET\n#define RG_QDOT_OFFSET {NAME}_STATE_QDOT_OFFSET\n"
        f"static const rg_real rg_prev[RG_NSAMPLES][{prev.shape[1]}] = {{\n{rows(prev)}\n}};\n")
    if measure == 4:
        loop += (f"#define RG_NWARM {NAME}_NWARM\n"
                 f"static const rg_real rg_prev_refs[RG_NSAMPLES][{prev_refs.shape[1]}] = {{\n{rows(prev_refs)}\n}};\n")
    return (f"/* Sample states for the firmware test, recorded from a host simulation by rollgen. */\n"
            f"#ifndef RG_SAMPLES_H\n#define RG_SAMPLES_H\n#include \"{name}.h\"\n"
            f"typedef {name}_real rg_real;\n#define RG_NSAMPLES {len(states)}\n#define RG_NQ {nq}\n"
            f"static const rg_real rg_states[RG_NSAMPLES][{states.shape[1]}] = {{\n{rows(states)}\n}};\n"
            f"static const rg_real rg_refs[RG_NSAMPLES][{refs.shape[1]}] = {{\n{rows(refs)}\n}};\n"
            f"static const rg_real rg_params[{len(params)}] = {{" + ", ".join(c_float_literal(v) for v in params)
            + "};\n" + loop + "#endif\n")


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


# ---------------------------------------------------------------------------------------------
# Static stack analysis: the worst call chain from each entry point.
#
# A stack painted at run time only sees the paths the samples take (the control law's samples
# never reach sinf's large-argument branch into __kernel_rem_pio2f), so the bound is static:
# frame(f) + the worst chain of any function f calls. The frames of the compiled objects come
# from their -fstack-usage files; newlib and libgcc have none, so their frames come from the
# linked ELF's disassembly, following each function's control flow and adding up what it pushes
# (push/stmdb sp!, vpush/vstmdb sp!, sub sp, #N, str rX, [sp, #-N]!) and subtracting what it
# pops. Call edges are bl/blx to a function and branches (b, b.w, conditional, cbz) out of the
# function (tail calls, made at the depth of the branch, normally after the epilogue). Indirect
# calls and jumps, recursion, register-sized stack adjustments and unknown targets are reported:
# the chain is then not a bound ("exact": false with the reasons).

_CONDS = {"eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al"}
_BASES = {"b", "bl", "blx", "bx", "cbz", "cbnz", "push", "pop", "vpush", "vpop", "stmdb", "stmfd", "ldm", "ldmia",
          "ldmfd", "vstmdb", "vldmia", "vldm", "add", "addw", "sub", "subw", "mov", "ldr", "str", "ldrd", "strd",
          "vstr", "vldr", "tbb", "tbh", "ldr", "udf"}
_NOT_SP_WRITES = {"cmp", "cmn", "tst", "teq"}
_REGNUM = {"sl": 10, "fp": 11, "ip": 12, "sp": 13, "lr": 14, "pc": 15}
HEAP_NOTE = ("0 by construction, not measured: the build is refused when a compiled object references any of "
             + ", ".join(HEAP_SYMBOLS) + ", when the link needs one (through a C-library function) or when one is "
             "in NAME.elf or build/NAME_entries.elf (which keeps every NAME_* entry point); the linker script "
             "reserves no heap")
STACK_METHOD = ("static worst call chain from each NAME_* entry point: frame(f) + the worst chain of its callees; "
                "frames of the compiled objects from -fstack-usage (.su), of newlib/libgcc from arm-none-eabi-objdump "
                "-d (push/vpush/sub sp followed through each function's branches); call edges from bl/blx and tail "
                "branches. Excludes the caller's frame and, when called from an interrupt, the exception frame "
                "(32 B, or 104 B with the FP context, + 4 B alignment)")


def stack_usage_files(files) -> dict[str, tuple[int, str]]:
    """function -> (bytes, qualifier) from -fstack-usage files (the largest if a name repeats)."""
    su: dict[str, tuple[int, str]] = {}
    for f in files:
        for line in Path(f).read_text().splitlines():
            m = re.match(r"^.*:(\S+)\s+(\d+)\s+(\S+)\s*$", line)
            if m and int(m.group(2)) >= su.get(m.group(1), (-1, ""))[0]:
                su[m.group(1)] = (int(m.group(2)), m.group(3))
    return su


def _reglist_bytes(ops: str) -> tuple[int, bool]:
    """Bytes of a register list "{r4, r5, lr}" / "{d8-d15}" and whether it holds pc."""
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return 0, False
    total, pc = 0, False
    for tok in (t.strip() for t in m.group(1).split(",") if t.strip()):
        lo, _, hi = tok.partition("-")
        size = 8 if lo[0] == "d" else 4
        num = (lambda r: _REGNUM[r] if r in _REGNUM else int(r[1:]))  # noqa: E731
        first, last = num(lo), num(hi) if hi else num(lo)
        pc |= lo == "pc" or hi == "pc"
        total += size * (last - first + 1)
    return total, pc


def _split_mnemonic(m: str) -> tuple[str, bool]:
    """(base mnemonic, has a condition suffix): "popeq" -> ("pop", True), "bls.n" -> ("b", True)."""
    m = m.lower().split(".")[0]
    if m in _BASES:
        return m, False
    if len(m) > 2 and m[-2:] in _CONDS and m[:-2] in _BASES:
        return m[:-2], True
    return m, False


def _imm(text: str) -> int | None:
    m = re.fullmatch(r"#(-?(?:0x[0-9a-f]+|\d+))", text.strip())
    return int(m.group(1), 0) if m else None


def _func_symbols(elf: Path) -> dict[int, tuple[str, int]]:
    """start address -> (name, size) of the ELF's FUNC symbols (Thumb bit cleared)."""
    out = _run([_tool("arm-none-eabi-readelf"), "-sW", str(elf)], "arm-none-eabi-readelf").stdout
    funcs: dict[int, tuple[str, int]] = {}
    rank: dict[int, tuple] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 8 and parts[3] == "FUNC" and parts[6] != "UND":
            addr, name = int(parts[1], 16) & ~1, parts[7]
            size = int(parts[2], 16) if parts[2].startswith("0x") else int(parts[2])
            # aliases share an address: keep the largest, then a global, then a weak one
            r = (size, parts[4] == "GLOBAL", parts[4] == "WEAK")
            if addr not in funcs or r > rank[addr]:
                funcs[addr], rank[addr] = (name, size), r
    return funcs


def _all_symbols(elf: Path) -> dict[int, list[str]]:
    out = _run([_tool("arm-none-eabi-nm"), str(elf)], "arm-none-eabi-nm").stdout
    at: dict[int, list[str]] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            at.setdefault(int(parts[0], 16) & ~1, []).append(parts[2])
    return at


def objdump_stack(elf: Path) -> dict[str, dict]:
    """Every function of the ELF from its disassembly: frame (max stack depth), call edges
    [(callee, "call"|"tail call"|"veneer", depth at the call)], and notes on what makes the frame
    or the call graph unknown (indirect calls, register-sized sp changes, ...)."""
    funcs = _func_symbols(elf)
    text = _run([_tool("arm-none-eabi-objdump"), "-d", "--no-show-raw-insn", str(elf)],
                "arm-none-eabi-objdump").stdout
    insns: dict[int, tuple[str, str]] = {}
    for line in text.splitlines():
        m = re.match(r"^\s*([0-9a-f]+):\t(\S+)(?:\t(.*))?$", line)
        if m and not m.group(2).startswith(".") and re.fullmatch(r"[a-z][a-z0-9.]*", m.group(2)):
            insns[int(m.group(1), 16)] = (m.group(2), (m.group(3) or "").split("@")[0].strip())
    starts = sorted(funcs)
    by_name = {n: a for a, (n, _) in funcs.items()}
    names_at = _all_symbols(elf)

    def owner(addr: int) -> tuple[str, int] | None:
        i = bisect.bisect_right(starts, addr) - 1
        if i >= 0 and addr < starts[i] + max(funcs[starts[i]][1], 2):
            return funcs[starts[i]][0], starts[i]
        return None

    result: dict[str, dict] = {}
    for start, (fname, size) in funcs.items():
        end = start + size
        addrs = sorted(a for a in insns if start <= a < end)
        nxt = {a: b for a, b in zip(addrs, addrs[1:])}
        calls: list[tuple[str, str, int]] = []
        notes: list[str] = []
        seen_notes: set[str] = set()

        def note(msg: str) -> None:
            if msg not in seen_notes:
                seen_notes.add(msg)
                notes.append(msg)

        # instructions inside an IT block are conditional
        cond_addr: set[int] = set()
        for a in addrs:
            mn = insns[a][0].lower()
            if re.fullmatch(r"it[te]{0,3}", mn):
                b = a
                for _ in range(len(mn) - 1):
                    b = nxt.get(b)
                    if b is None:
                        break
                    cond_addr.add(b)

        def edge(target: int, kind: str, depth: int, at: int) -> None:
            veneer = next((n for n in names_at.get(target, []) if re.fullmatch(r"__\w+_veneer", n)), None)
            if veneer and veneer[2:-7] in by_name:  # a linker veneer: no frame, jumps to its target
                calls.append((veneer[2:-7], "veneer", depth))
            elif target in funcs:
                calls.append((funcs[target][0], kind, depth))
            elif (o := owner(target)) is not None:
                note(f"branch into the middle of {o[0]} at {at:#x}")
                calls.append((o[0], kind, depth))
            else:
                note(f"call to an unknown address {target:#x} at {at:#x}")

        depth_at: dict[int, int] = {}
        table_depth: int | None = None
        work = [(start, 0)] if start in insns else []
        seeded: set[int] = set()
        while True:
            while work:
                a, d = work.pop()
                if a not in insns or not (start <= a < end):
                    continue
                if a in depth_at and depth_at[a] >= d:
                    continue
                if a in depth_at:
                    note(f"stack depth differs where paths join at {a:#x} (the larger is used)")
                if d > 1 << 20:
                    note(f"stack grows without bound in a loop at {a:#x}")
                    continue
                depth_at[a] = d
                mn, ops = insns[a]
                base, cond = _split_mnemonic(mn)
                cond = cond or a in cond_addr
                args = [x.strip() for x in re.split(r",(?![^{]*\})", ops)] if ops else []
                dest = args[0] if args else ""
                tgt = re.search(r"([0-9a-f]+) <[^>]*>\s*$", ops)
                target = int(tgt.group(1), 16) if tgt else None
                nd, falls, ret = d, True, False
                if base in ("push", "vpush") or (base in ("stmdb", "stmfd", "vstmdb") and dest == "sp!"):
                    nd = d + _reglist_bytes(ops)[0]
                elif base in ("pop", "vpop") or (base in ("ldm", "ldmia", "ldmfd", "vldmia", "vldm") and dest == "sp!"):
                    nbytes, pc = _reglist_bytes(ops)
                    nd, ret = d - nbytes, pc
                elif base in ("ldr", "str", "ldrd", "strd", "vstr", "vldr") and "[sp" in ops:
                    pre = re.search(r"\[sp, #(-?\d+)\]!", ops)
                    post = re.search(r"\[sp\], #(-?\d+)", ops)
                    if pre:
                        nd = d - int(pre.group(1))
                    elif post:
                        nd = d - int(post.group(1))
                    ret = base == "ldr" and dest == "pc"
                elif base == "ldr" and dest == "pc":
                    note(f"indirect jump (ldr pc) at {a:#x}")
                    ret = True
                elif dest == "sp" and base not in _NOT_SP_WRITES:
                    src = args[1:]
                    n = _imm(src[-1]) if src else None
                    if base in ("sub", "subw") and n is not None and (len(src) == 1 or src[0] == "sp"):
                        nd = d + n
                    elif base in ("add", "addw") and n is not None and (len(src) == 1 or src[0] == "sp"):
                        nd = d - n
                    elif base == "mov":
                        pass  # sp restored from a frame pointer (an epilogue): no growth
                    else:
                        note(f"register-sized stack adjustment '{mn} {ops}' at {a:#x}")
                elif base == "bx":
                    if dest != "lr":
                        note(f"indirect jump (bx {dest}) at {a:#x}")
                    ret = True
                elif base == "blx" and target is None:
                    note(f"indirect call (blx {dest}) at {a:#x}")
                elif base in ("bl", "blx") and target is not None:
                    if start <= target < end and target != start:
                        work.append((target, d))  # a long intra-function branch
                    else:
                        edge(target, "call", d, a)
                elif base in ("b", "cbz", "cbnz") and target is not None:
                    if start <= target < end:
                        work.append((target, d))
                    else:
                        edge(target, "tail call", d, a)
                    falls = cond or base != "b"
                elif base in ("tbb", "tbh") or (dest == "pc" and base in ("add", "mov")):
                    note(f"jump table at {a:#x}: its targets are analysed at the depth of the jump")
                    table_depth = d if table_depth is None else max(table_depth, d)
                    falls = False
                elif base == "udf":
                    falls = False
                if ret and not cond:
                    falls = False
                if nd < 0:
                    note(f"pops more than was pushed at {a:#x}")
                    nd = 0
                if falls and a in nxt:
                    work.append((nxt[a], nd if not cond else max(nd, d)))
                    if cond and nd != d:
                        work.append((nxt[a], min(nd, d)))
            # code not reached from the entry (jump-table targets, padding after a no-return call)
            rest = [a for a in addrs if a not in depth_at and a not in seeded]
            if not rest:
                break
            seeded.add(rest[0])
            work.append((rest[0], table_depth if table_depth is not None else max(depth_at.values(), default=0)))
        result[fname] = {"frame": max(depth_at.values(), default=0), "calls": calls, "notes": notes}
    return result


def stack_analysis(elf: Path, su: dict[str, tuple[int, str]], entries: list[str]) -> dict:
    """The worst call chain from each entry point of ``elf``; ``su`` the -fstack-usage frames
    (function -> (bytes, qualifier)) of the compiled objects, used where present."""
    dis = objdump_stack(elf)
    frames: dict[str, tuple[int, str, list[str]]] = {}
    for fn, info in dis.items():
        notes = list(info["notes"])
        if fn in su:
            b, qual = su[fn]
            if qual != "static":
                notes.append(f"-fstack-usage calls its frame '{qual}'" + ("" if "bounded" in qual else
                                                                        ": allocation of run-time size"))
            frames[fn] = (b, "su", notes)
        else:
            frames[fn] = (info["frame"], "objdump", notes)

    def successors(fn: str):
        return [c for c, _, _ in dis[fn]["calls"]] if fn in dis else []

    # recursion: every cycle of the call graph (DFS back edges)
    cyc: dict[str, list[str]] = {}
    state: dict[str, int] = {}

    def dfs(fn: str, path: list[str]) -> None:
        state[fn] = 1
        path.append(fn)
        for c in successors(fn):
            if state.get(c) == 1:
                loop = path[path.index(c):] + [c]
                for f in loop[:-1]:
                    cyc.setdefault(f, []).append("recursion: " + " -> ".join(loop))
            elif c not in state:
                dfs(c, path)
        path.pop()
        state[fn] = 2

    for e in entries:
        if e in dis and e not in state:
            dfs(e, [])

    memo: dict[str, tuple[int, list[tuple[str, str | None]]]] = {}
    onpath: set[str] = set()

    def worst(fn: str) -> tuple[int, list[tuple[str, str | None]]]:
        if fn in memo:
            return memo[fn]
        frame = frames[fn][0] if fn in frames else 0
        best: tuple[int, list[tuple[str, str | None]]] = (frame, [(fn, None)])
        onpath.add(fn)
        for callee, kind, depth in (dis[fn]["calls"] if fn in dis else []):
            if callee in onpath:
                continue  # recursion: reported, not followed
            w, chain = worst(callee)
            at = min(depth, frame) if kind == "tail call" else frame  # a tail call follows the epilogue
            if at + w > best[0]:
                best = (at + w, [(fn, None)] + [(chain[0][0], kind)] + chain[1:])
        onpath.discard(fn)
        memo[fn] = best
        return best

    def reachable(fn: str) -> list[str]:
        seen, todo = [], [fn]
        while todo:
            f = todo.pop()
            if f not in seen:
                seen.append(f)
                todo.extend(successors(f))
        return seen

    out: dict[str, dict] = {}
    used: dict[str, dict] = {}
    for e in entries:
        if e not in dis:
            out[e] = {"bytes": None, "chain": [], "exact": False, "notes": [f"{e} is not in {elf.name}"]}
            continue
        total, chain = worst(e)
        notes: list[str] = []
        for f in reachable(e):
            if f not in frames:
                notes.append(f"{f}: no frame known")
                continue
            used[f] = {"bytes": frames[f][0], "from": frames[f][1]}
            for n in frames[f][2] + cyc.get(f, []):
                msg = n if n.startswith("recursion") else f"{f}: {n}"
                if msg not in notes:
                    notes.append(msg)
        # notes that do not weaken the bound
        weak = [n for n in notes if "differs where paths join" not in n and "jump table" not in n
                and "bounded" not in n]
        out[e] = {"bytes": int(total),
                  "chain": [{"function": f, "frame_bytes": frames.get(f, (0,))[0],
                             "frame_from": frames.get(f, (0, "unknown"))[1], "reached_by": k} for f, k in chain],
                  "exact": not weak, "notes": notes}
    return {"entries": out, "frames": dict(sorted(used.items())),
            "objdump_frames": {f: i["frame"] for f, i in dis.items()},
            "calls": {f: sorted({c for c, _, _ in i["calls"]}) for f, i in dis.items()}}


def chain_text(entry: dict) -> str:
    """One entry point of stack_analysis as "f 368 -> g 24 -> ... = N B" (frames in bytes)."""
    return " -> ".join(f"{c['function']} {c['frame_bytes']}" for c in entry["chain"]) + f" = {entry['bytes']} B"


def _object_source(obj) -> str:
    """The C file an object was compiled from: x.o, or CMake's CMakeFiles/T.dir/x.c.obj -> x.c."""
    base = Path(obj).name
    for ext in (".obj", ".o"):
        if base.endswith(ext):
            base = base[: -len(ext)]
            break
    return base if base.endswith(".c") else base + ".c"


def _heap_references(objs: list[str]) -> list[str]:
    """"file: function -> malloc" for every reference of a compiled object to a heap function
    (its relocations; with -ffunction-sections each section names the function)."""
    found = []
    for obj in objs:
        out = _run([_tool("arm-none-eabi-objdump"), "-r", str(obj)], "arm-none-eabi-objdump -r").stdout
        section = ""
        for line in out.splitlines():
            m = re.match(r"RELOCATION RECORDS FOR \[(.*)\]:", line)
            if m:
                section = m.group(1)
                continue
            parts = line.split()
            if len(parts) == 3 and parts[2] in HEAP_SYMBOLS:
                where = re.sub(r"^\.text\.", "", section)
                found.append(f"{_object_source(obj)}: {where} -> {parts[2]}")
    return sorted(set(found))


def _entry_points(obj: Path, name: str) -> list[str]:
    """The generated code's public functions: global text symbols NAME_* of NAME.o."""
    out = _run([_tool("arm-none-eabi-nm"), "--defined-only", str(obj)], "arm-none-eabi-nm").stdout
    return sorted(p[2] for p in (ln.split() for ln in out.splitlines())
                  if len(p) == 3 and p[1] == "T" and p[2].startswith(f"{name}_"))


class HeapError(RollgenError):
    """The firmware would allocate: a compiled object or a link references a heap function."""


def _refuse_heap(what: str) -> None:
    raise HeapError(f"the firmware is refused: {what}. The generated code must not allocate "
                       f"(report.json's heap_bytes 0 rests on this check)")


def _refuse_heap_in_link(output: str) -> None:
    """A failed build whose link needed heap functions (through the C library): refused."""
    heap = [h for h in HEAP_SYMBOLS if re.search(rf"\b{h}\b", output)]
    if heap:
        lines = [ln.split(": ", 1)[-1] for ln in output.splitlines()
                 if any(re.search(rf"\b{h}\b", ln) for h in HEAP_SYMBOLS)]
        _refuse_heap(f"linking the firmware pulls in heap functions ({', '.join(heap)}) through the C library:\n  "
                     + "\n  ".join(lines[:6]))


def _refuse_linked_heap(elf: Path) -> None:
    syms = _symbols(elf)
    heap = [h for h in HEAP_SYMBOLS if h in syms]
    if heap:
        callers = [f for f, callees in stack_analysis(elf, {}, [])["calls"].items()
                   if f not in HEAP_SYMBOLS and set(callees) & set(HEAP_SYMBOLS)]
        _refuse_heap(f"{elf.name} links heap functions ({', '.join(heap)}), called from {', '.join(callers) or '?'}")


# ---------------------------------------------------------------------------------------------
# The build: CMake with the example's project (examples/firmware/CMakeLists.txt), which
# add_subdirectory()s the hand's generated folder (its CMakeLists.txt: the static library NAME),
# and the toolchain file arm-none-eabi.cmake.

CMAKE_HINT = "apt-get install cmake"
# the example project's files, copied into DIR/src with the hand (DIR/src/NAME) and samples.h
PROJECT_FILES = ("CMakeLists.txt", "arm-none-eabi.cmake", "mps2_an386.ld", "startup.c", "semihost.c", "semihost.h",
                 "main.c", "loop_main.c")
# every object of the firmware is compiled with these (checked in compile_commands.json)
REQUIRED_FLAGS = [*ARM_FLAGS, *STRICT, "-ffunction-sections", "-fdata-sections", "-fstack-usage"]
# The 1 kHz loop (measure 3): SysTick on the processor clock, which QEMU's mps2-an386 runs at
# 25 MHz (its external reference clock, CLKSOURCE 0, at 1 MHz; SYST_CALIB's TENMS reads 9999),
# reloaded every 25 000 ticks. QEMU runs it with -icount: virtual time is 2**shift ns per
# instruction, so the timer interrupts at the same instruction every run, and the idle time in
# WFI is skipped (sleep=off).
LOOP_CORE_CLOCK_HZ = 25_000_000
LOOP_HZ = 1000
LOOP_ICOUNT_SHIFT = 3
# the exception frame the Cortex-M4F pushes on the interrupted stack: r0-r3, r12, lr, pc, xPSR
# (32 B) and, with an active FP context, s0-s15, FPSCR and a reserved word (72 B)
EXCEPTION_FRAME_FP = 104
LOOP_STACK_NOTE = ("stack_bytes = the handler's worst call chain (static, as stack_chains) + the 104 B exception "
                   "frame with the FP context (26 words: r0-r3, r12, lr, pc, xPSR, s0-s15, FPSCR, reserved; the "
                   "FPU is on, so the bound assumes an active FP context; lazy stacking reserves the space). No "
                   "4 B alignment padding: the interrupt is taken only in wait_for_tick, a leaf called from main "
                   "(sp 8-byte aligned, AAPCS). firmware_stack_bytes adds the main thread's worst chain "
                   "(reset_handler -> main -> ...): the whole stack the firmware can use")


def standin_cmake(name: str, sources: list[str]) -> str:
    """A CMakeLists.txt for C files given without theirs (test hands): every .c in the library."""
    return (f"# Written by rollgen firmware: {name}'s C files came without a CMakeLists.txt\n"
            f"cmake_minimum_required(VERSION 3.13)\nproject({name} C)\n"
            f"add_library({name} STATIC {' '.join(sources)})\n"
            f"target_include_directories({name} PUBLIC ${{CMAKE_CURRENT_SOURCE_DIR}})\n"
            f"target_link_libraries({name} PUBLIC m)\n")


def _compilations(build: Path) -> list[dict]:
    """Every compilation of compile_commands.json: source, object, arguments, target (the
    CMakeFiles/TARGET.dir folder of the object)."""
    import shlex

    out = []
    for e in json.loads((build / "compile_commands.json").read_text()):
        args = e.get("arguments") or shlex.split(e["command"])
        obj = Path(e["directory"]) / (e.get("output") or args[args.index("-o") + 1])
        m = re.search(r"CMakeFiles/([^/]+)\.dir/", obj.as_posix())
        out.append({"source": Path(e["file"]).name, "object": obj, "args": args, "target": m.group(1) if m else ""})
    return out


def _check_flags(comps: list[dict]) -> None:
    """The CMake build compiles every object with the measured flags (toolchain file + project)."""
    for c in comps:
        missing = [f for f in REQUIRED_FLAGS if f not in c["args"]]
        opt = [a for a in c["args"] if re.fullmatch(r"-O\S*", a)]
        if missing or opt[-1:] != ["-O2"]:
            raise ToolchainError(f"the CMake build compiles {c['source']} without "
                                 f"{' '.join(missing) or '-O2 last'}: {' '.join(c['args'])}")


def cmake_build(src: Path, build: Path, name: str,
                targets: list[str]) -> tuple[list[dict], subprocess.CompletedProcess]:
    """Configure src (the example project) for the Arm toolchain and build ``targets``; the
    compilations and the build's process (the caller refuses heap use before failing on it)."""
    cmake = _tool("cmake", CMAKE_HINT)
    _tool("arm-none-eabi-gcc")
    # the host's flags from the environment are not for the target
    env = {k: v for k, v in os.environ.items() if k not in ("CFLAGS", "CPPFLAGS", "LDFLAGS", "CMAKE_BUILD_TYPE")}
    _run([cmake, "-S", str(src), "-B", str(build), f"-DCMAKE_TOOLCHAIN_FILE={src / 'arm-none-eabi.cmake'}",
          f"-DHAND={name}", "-DCMAKE_EXPORT_COMPILE_COMMANDS=ON", "-DCMAKE_BUILD_TYPE="],
         "configuring the firmware (cmake)", env=env)
    r = subprocess.run([cmake, "--build", str(build), "--target", *targets, "--parallel", "2"],
                       capture_output=True, text=True, env=env)
    return _compilations(build), r


def _qemu(elf: Path, begin: int, end: int, counts: Path, timeout: float, count_begin: bool = False,
          icount: int | None = None) -> subprocess.CompletedProcess:
    plugin = (f"{count_plugin()},begin={hex(begin)},end={hex(end)},out={counts}"
              + (",count_begin=1" if count_begin else ""))
    cmd = [_tool("qemu-system-arm"), "-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
           *(["-icount", f"shift={icount},sleep=off"] if icount is not None else []),
           "-kernel", str(elf), "-plugin", plugin]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise ToolchainError(f"QEMU did not finish within {timeout:.0f} s") from None


def build_and_run(name: str, c_files: dict[str, str], states: np.ndarray, refs: np.ndarray, params: np.ndarray,
                  nq: int, out: Path, timeout: float = 600, prev: np.ndarray | None = None, dt: float = 0.0,
                  measure: int = 0, prev_refs: np.ndarray | None = None) -> dict:
    """Build the firmware into ``out`` through CMake and run it; the raw results.

    ``out``/src is the CMake project: examples/firmware's files, samples.h and the hand's folder
    NAME/ (``c_files``: NAME.h, NAME.c and its generated CMakeLists.txt; without one, every .c
    goes into the library); ``out``/build is CMake's build folder. ``measure`` 0-2 and 4 run NAME.elf
    (main.c: the samples in a for loop, see RG_MEASURE; 4: NAME_control_warm from the previous
    samples ``prev``, ``prev_refs``), 3 NAME_loop.elf (loop_main.c: the 1 kHz
    SysTick control loop on consecutive samples; ``prev``[0] initialises its estimate), copied
    into ``out``. Refused (HeapError) when any object references a heap function or a link pulls
    one in. build/NAME_entries.elf keeps every NAME_* entry point for the stack analysis."""
    fw = firmware_dir()
    out = Path(out).resolve()
    src, build = out / "src", out / "build"
    hand = src / name
    hand.mkdir(parents=True, exist_ok=True)
    build.mkdir(parents=True, exist_ok=True)
    for fname in PROJECT_FILES:
        shutil.copy(fw / fname, src / fname)
    for fname, text in c_files.items():
        (hand / fname).write_text(text)
    if "CMakeLists.txt" not in c_files:
        sources = sorted((f for f in c_files if f.endswith(".c")), key=lambda f: (f != f"{name}.c", f))
        (hand / "CMakeLists.txt").write_text(standin_cmake(name, sources))
    (src / "samples.h").write_text(samples_header(name, states, refs, params, nq, prev, dt, measure, prev_refs))
    loop = measure == 3
    run_target = f"{name}_loop" if loop else f"{name}_firmware"
    comps, r = cmake_build(src, build, name, [run_target, f"{name}_entries"])
    objs = [c["object"] for c in comps if c["object"].exists()]
    refs_heap = _heap_references(objs)
    if refs_heap:
        _refuse_heap("the code calls heap functions (" + "; ".join(refs_heap) + ")")
    if r.returncode != 0:
        output = (r.stdout + "\n" + r.stderr).strip()
        _refuse_heap_in_link(output)
        raise ToolchainError(f"building the firmware (cmake --build {build}) failed:\n{output[-6000:]}")
    _check_flags([c for c in comps if c["object"].exists()])
    run_elf = build / (f"{name}_loop.elf" if loop else f"{name}.elf")
    stack_elf = build / f"{name}_entries.elf"
    for e in (run_elf, stack_elf):
        _refuse_linked_heap(e)

    def su_of(*targets: str) -> dict[str, tuple[int, str]]:  # the .su beside each object of the targets
        return stack_usage_files(su for c in comps if c["target"] in targets
                                 and (su := c["object"].with_suffix(".su")).exists())

    hand_obj = next(c["object"] for c in comps if c["target"] == name and c["source"] == f"{name}.c")
    entries = _entry_points(hand_obj, name)
    stack = stack_analysis(stack_elf, su_of(name, "rg_board", "rg_main"), entries)
    elf = out / run_elf.name
    shutil.copy(run_elf, elf)
    syms = _symbols(elf)
    counts = build / "count.txt"
    if loop:
        handler = stack_analysis(elf, su_of(name, "rg_board", f"{name}_loop"), ["SysTick_Handler", "reset_handler"])
        r = _qemu(elf, syms["SysTick_Handler"] & ~1, syms["rg_woken"] & ~1, counts, timeout, count_begin=True,
                  icount=LOOP_ICOUNT_SHIFT)
    else:
        r = _qemu(elf, syms["rg_mark_begin"] & ~1, syms["rg_mark_end"] & ~1, counts, timeout)
    text = r.stdout + "\n" + r.stderr  # semihosting console output may go to either
    lines = [ln for ln in text.splitlines() if re.match(r"^s\d{1,2}( [0-9a-f]{8})+$", ln)]
    if len(lines) != len(states):
        raise ToolchainError(f"the firmware printed {len(lines)} results for {len(states)} samples "
                             f"(exit status {r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    status = np.array([int(ln.split()[0][1:]) for ln in lines])
    tau = np.array([[struct.unpack("<f", struct.pack("<I", int(h, 16)))[0] for h in ln.split()[1:]] for ln in lines])
    regions, total, last, most = (int(v) for v in counts.read_text().split())
    raw = {"exit_status": r.returncode, "status": status, "tau": tau, "regions": regions, "instructions": total,
           "empty_region": last, "most_in_one_region": most, "sections": _sections(elf),
           "stack": {f: b for f, (b, _) in su_of(name).items()}, "stack_analysis": stack, "elf": elf,
           "build": build, "flags": next(c["args"] for c in comps if c["object"] == hand_obj)}
    if loop:
        m = re.search(r"^ticks (\d+) overruns (\d+)$", text, re.M)
        if not m:
            raise ToolchainError(f"the control loop did not report its ticks (exit status {r.returncode}):\n"
                                 f"{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
        raw["loop"] = {"ticks": int(m.group(1)), "overruns": int(m.group(2)), "stack_analysis": handler}
    return raw


def _flags_text(args: list[str]) -> str:
    """The flags of a compile command: without the compiler, -I, -o and -c and their files."""
    out, skip = [], False
    for a in args[1:]:
        if skip or a.startswith("-I"):
            skip = False
            continue
        if a in ("-o", "-c"):
            skip = True
            continue
        out.append(a)
    return " ".join(out)


def loop_report(raw: dict) -> dict:
    """report.json's "loop": the 1 kHz SysTick loop's instructions per iteration, its worst stack."""
    lp = raw["loop"]
    entries = lp["stack_analysis"]["entries"]
    h, thread = entries["SysTick_Handler"], entries["reset_handler"]
    period = LOOP_CORE_CLOCK_HZ // LOOP_HZ
    return {
        "timer": f"SysTick, processor clock (CLKSOURCE 1) at {LOOP_CORE_CLOCK_HZ / 1e6:g} MHz on QEMU mps2-an386, "
                 f"reload {period - 1}: {LOOP_HZ} Hz",
        "rate_hz": LOOP_HZ,
        "iteration": "SysTick_Handler: read q, qdot (the next recorded sample), NAME_estimate from the previous "
                     "estimate (dt = 1 ms), NAME_control on it, write the torques to the motor driver (volatile)",
        "ticks": lp["ticks"],
        "overruns": lp["overruns"],
        "instructions_per_iteration": raw["instructions"] / max(1, raw["regions"]),
        "max_instructions_per_iteration": raw["most_in_one_region"],
        "instructions_counted": "every instruction from SysTick_Handler's first to its exception return, callees "
                                "included (the count plugin from SysTick_Handler, counted, to rg_woken, the thread's "
                                "instruction the handler returns to, not counted); the exception entry and return are "
                                "done by the hardware, not instructions (on a Cortex-M4, about 12 cycles each way, "
                                "more when the FP context is stacked)",
        "emulated_time": f"QEMU -icount shift={LOOP_ICOUNT_SHIFT},sleep=off: {2 ** LOOP_ICOUNT_SHIFT} ns of virtual "
                         f"time per instruction ({1e6 / 2 ** LOOP_ICOUNT_SHIFT:.0f} instructions per 1 ms period), "
                         "idle WFI time skipped; overruns counts the iterations during which the next tick came",
        "stack_bytes": int(h["bytes"] + EXCEPTION_FRAME_FP) if h["bytes"] is not None else None,
        "handler_stack_bytes": h["bytes"],
        "exception_frame_bytes": EXCEPTION_FRAME_FP,
        "stack_chain": h["chain"],
        "stack_chain_text": chain_text(h) + f" (+ {EXCEPTION_FRAME_FP} B exception frame with the FP context)",
        "stack_bound_exact": h["exact"],
        "stack_notes": h["notes"],
        "thread_stack_bytes": thread["bytes"],
        "thread_stack_chain_text": chain_text(thread),
        "firmware_stack_bytes": (int(thread["bytes"] + EXCEPTION_FRAME_FP + h["bytes"])
                                 if None not in (thread["bytes"], h["bytes"]) else None),
        "stack_method": LOOP_STACK_NOTE,
    }


def report(name: str, raw: dict, host_tau: np.ndarray) -> dict:
    """report.json: sizes, stack (the worst call chain of every entry point), heap, instructions
    per call (or per iteration of the 1 kHz loop, with its "loop" block), agreement with the host."""
    n = len(host_tau)
    if "loop" in raw:  # the handler is counted from its first instruction: no marker overhead
        per_call, most = raw["instructions"] / max(1, raw["regions"]), raw["most_in_one_region"]
    else:
        per_call = (raw["instructions"] - raw["empty_region"]) / max(1, raw["regions"] - 1) - raw["empty_region"]
        most = raw["most_in_one_region"] - 2 * raw["empty_region"]
    scale = np.maximum(np.max(np.abs(host_tau), axis=1), 1e-6)
    rel = np.max(np.abs(raw["tau"] - host_tau), axis=1) / scale
    sec = raw["sections"]
    fn_stack = {k: v for k, v in raw["stack"].items() if k.startswith(name)}
    chains = {e: {**c, "text": chain_text(c)} for e, c in raw["stack_analysis"]["entries"].items()}
    worst = max(chains.values(), key=lambda c: c["bytes"] or 0)
    doc = {
        "hand": name,
        "target": "Cortex-M4F (QEMU mps2-an386), " + " ".join(ARM_FLAGS),
        "build": f"cmake -S src -B build -DCMAKE_TOOLCHAIN_FILE=src/arm-none-eabi.cmake -DHAND={name}; cmake --build "
                 f"build (src: examples/firmware, samples.h and the hand's generated folder src/{name}, which "
                 "src/CMakeLists.txt add_subdirectory()s: the static library target " + name + ")",
        "compile_flags": _flags_text(raw["flags"]),
        "text_bytes": int(sec.get(".text", 0) + sec.get(".ARM.exidx", 0)),
        "data_bytes": int(sec.get(".data", 0)),
        "bss_bytes": int(sec.get(".bss", 0)),
        "stack_bytes": worst["bytes"],
        "worst_stack_chain": worst["chain"],
        "worst_stack_chain_text": chain_text(worst),
        "stack_bound_exact": all(e["exact"] for e in chains.values()),
        "stack_bound_notes": sorted({n for e in chains.values() for n in e["notes"]}),
        "stack_chains": chains,
        "stack_method": STACK_METHOD,
        "stack_bytes_per_function": fn_stack,
        "stack_frame_bytes": {f: v["bytes"] for f, v in raw["stack_analysis"]["frames"].items()},
        "heap_bytes": 0,
        "heap_bytes_how": HEAP_NOTE,
        "instructions_per_control_call": float(per_call),
        "max_instructions_per_control_call": int(most),
        "samples": int(n),
        "max_rel_err_vs_host": float(np.max(rel)),
        "nonzero_status_samples": int(np.sum(raw["status"] != 0)),
        "status_counts": {str(int(v)): int(np.sum(raw["status"] == v)) for v in np.unique(raw["status"]) if v != 0},
        "exit_status": int(raw["exit_status"]),
        "elf": Path(raw["elf"]).name,
    }
    if "loop" in raw:
        doc["loop"] = loop_report(raw)
    return doc


def write_report(out: Path, doc: dict) -> None:
    (out / "report.json").write_text(json.dumps(doc, indent=2) + "\n")
