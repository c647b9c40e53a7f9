"""The firmware's static stack analysis (issue 10, item 8) on a small program whose worst call
chains are known by construction, and the heap guard: a firmware whose C allocates is refused.

The program (compiled with arm-none-eabi-gcc -O2 -fstack-usage) has volatile local arrays of
known sizes, a -> b -> c as its deepest chain and d (called from a too) as its largest single
frame; the expected chains are stated from the compiler's .su files alone. A few hand-written
Thumb functions exercise what the disassembly must follow in newlib: a push after an early
return, vpush, str [sp, #-N]!, a tail call after the epilogue, a jump table."""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from rollgen.runtime import firmware

if not shutil.which("arm-none-eabi-gcc") and not os.environ.get("CI"):
    pytest.skip("Arm toolchain not installed (arm-none-eabi-gcc); .ci/run installs it", allow_module_level=True)

PROGRAM = r"""
#define KEEP __attribute__((noinline, noclone))
int a1(int x); int b2(int x); int c3(int x); int d4(int x); int t5(int x); int r6(int n);
int i7(int x); int s8(int x); int far9(int x); int v10(int x); int y13(int n);
KEEP int c3(int x) { volatile int buf[60]; buf[x & 7] = x; return buf[(x + 1) & 7]; }
KEEP int b2(int x) { volatile int buf[60]; buf[x & 7] = x; return c3(buf[(x + 3) & 7]) + buf[1]; }
KEEP int d4(int x) { volatile int buf[70]; buf[x & 7] = x; return buf[2]; }
KEEP int a1(int x) { volatile int buf[10]; buf[x & 7] = x; return b2(buf[1]) + d4(buf[2]) + buf[3]; }
KEEP int t5(int x) { return c3(x * 3); } /* a tail call: b.w c3 */
KEEP int r6(int n) { volatile int k[4]; k[n & 3] = n; return n > 0 ? r6(n - 1) + r6(n - 2) + k[0] : 0; }
int (*volatile fp)(int) = c3;
KEEP int i7(int x) { return fp(x) + 1; } /* an indirect call */
KEEP int s8(int x) { if (x > 3) { volatile int big[20]; big[x & 7] = x; return big[1] + c3(x); } return x; }
/* 64 MiB away from its caller: the linker calls it through a veneer */
__attribute__((noinline, noclone, section(".far"))) int far9(int x) { volatile int b[16]; b[x & 7] = x; return b[3]; }
KEEP int v10(int x) { volatile int buf[8]; buf[x & 7] = x; return far9(buf[1]) + buf[2]; }
KEEP int y13(int n) { volatile int vla[n + 1]; vla[n] = n; return vla[0]; } /* a frame of run-time size */
"""

# Frames by hand: w11 pushes 16 + 16 (d8, d9) + 24 + 8 = 64 B, calls c3 at that depth and,
# after popping everything, tail-calls d4 at depth 0; x12 pushes 8, then on one jump-table arm
# 32 more (40) and calls c3, on another 8 more (16) and calls t5.
FRAMES_S = r"""
    .syntax unified
    .thumb
    .text
    .global w11
    .type w11, %function
    .thumb_func
w11:
    cmp     r0, #0
    it      eq
    bxeq    lr
    push    {r4, r5, r6, lr}
    vpush   {d8-d9}
    sub     sp, #24
    str     r0, [sp, #-8]!
    bl      c3
    add     sp, #8
    add     sp, #24
    vpop    {d8-d9}
    pop     {r4, r5, r6, lr}
    b.w     d4
    .size w11, .-w11

    .global x12
    .type x12, %function
    .thumb_func
x12:
    push    {r4, lr}
    cmp     r0, #2
    bhi     3f
    tbb     [pc, r0]
1:  .byte   (2f - 1b) / 2, (3f - 1b) / 2, (4f - 1b) / 2
    .align  1
2:  sub     sp, #32
    bl      c3
    add     sp, #32
3:  pop     {r4, pc}
4:  stmdb   sp!, {r5, r6}
    bl      t5
    ldmia   sp!, {r5, r6}
    pop     {r4, pc}
    .size x12, .-x12
"""

ENTRIES = ["a1", "t5", "r6", "i7", "s8", "v10", "w11", "x12", "y13"]


@pytest.fixture(scope="module")
def program(tmp_path_factory):
    d = tmp_path_factory.mktemp("chain")
    (d / "chain.c").write_text(PROGRAM)
    (d / "frames.s").write_text(FRAMES_S)
    cc = ["arm-none-eabi-gcc", *firmware.ARM_FLAGS]
    for cmd in ([*cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-fstack-usage", "-c", "chain.c", "-o", "chain.o"],
                [*cc, "-c", "frames.s", "-o", "frames.o"],
                [*cc, "-nostdlib", "-nostartfiles", "-Wl,-e,a1", "-Wl,--section-start=.far=0x4000000",
                 "chain.o", "frames.o", "-o", "chain.elf"]):
        r = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    # the compiler's frames, read here independently of firmware.stack_usage_files
    su = {}
    for line in (d / "chain.su").read_text().splitlines():
        loc, size, qual = line.split("\t")
        su[loc.rsplit(":", 1)[1]] = (int(size), qual)
    return d / "chain.elf", su


def names(entry):
    return [c["function"] for c in entry["chain"]]


def test_worst_chain_matches_the_su_files(program):
    elf, su = program
    frame = {f: b for f, (b, _) in su.items()}
    got = firmware.stack_analysis(elf, su, ENTRIES)["entries"]
    a = got["a1"]
    assert names(a) == ["a1", "b2", "c3"] and a["exact"] and a["notes"] == []
    assert a["bytes"] == frame["a1"] + frame["b2"] + frame["c3"] == 536
    # the chain is deeper than any single frame (d4 is the largest one, but a1 -> d4 is shorter)
    assert max(frame.values()) == frame["d4"] < a["bytes"] and frame["a1"] + frame["d4"] < a["bytes"]
    assert [c["frame_bytes"] for c in a["chain"]] == [frame["a1"], frame["b2"], frame["c3"]]
    assert {c["frame_from"] for c in a["chain"]} == {"su"}
    assert [c["reached_by"] for c in a["chain"]] == [None, "call", "call"]
    # a tail call is made after the caller's epilogue: t5's depth at the branch, not its frame
    t = got["t5"]
    assert names(t) == ["t5", "c3"] and t["chain"][1]["reached_by"] == "tail call" and t["exact"]
    assert t["bytes"] == frame["t5"] + frame["c3"]
    s = got["s8"]
    assert names(s) == ["s8", "c3"] and s["bytes"] == frame["s8"] + frame["c3"] and s["exact"]


def test_disassembled_frames_agree_with_gcc(program):
    """Without the .su files, every frame comes from the disassembly: the same as gcc's."""
    elf, su = program
    dis = firmware.stack_analysis(elf, {}, ENTRIES)
    for f, (b, qual) in su.items():
        if qual == "static":
            assert dis["objdump_frames"][f] == b, f
    with_su = firmware.stack_analysis(elf, su, ENTRIES)["entries"]
    for e in ("a1", "t5", "s8", "v10"):
        assert dis["entries"][e]["bytes"] == with_su[e]["bytes"] and names(dis["entries"][e]) == names(with_su[e])
        assert {c["frame_from"] for c in dis["entries"][e]["chain"]} == {"objdump"}


def test_hand_written_prologues(program):
    elf, su = program
    got = firmware.stack_analysis(elf, su, ENTRIES)
    c3, d4 = su["c3"][0], su["d4"][0]
    assert got["objdump_frames"]["w11"] == 64 and got["objdump_frames"]["x12"] == 40
    w = got["entries"]["w11"]
    # 64 + c3 (240) beats the tail call to d4 (280) made at depth 0; frame + d4 would be 344
    assert names(w) == ["w11", "c3"] and w["bytes"] == 64 + c3 and 64 + c3 < 64 + d4 and w["exact"]
    x = got["entries"]["x12"]
    assert names(x) == ["x12", "c3"] and x["bytes"] == 40 + c3 and x["exact"]
    assert any("jump table" in n for n in x["notes"])


def test_call_through_a_veneer(program):
    elf, su = program
    v = firmware.stack_analysis(elf, su, ENTRIES)["entries"]["v10"]
    assert names(v) == ["v10", "far9"] and v["chain"][1]["reached_by"] == "veneer"
    assert v["bytes"] == su["v10"][0] + su["far9"][0] and v["exact"]


def test_recursion_indirect_calls_and_dynamic_frames_are_reported(program):
    elf, su = program
    got = firmware.stack_analysis(elf, su, ENTRIES)["entries"]
    r, i, y = got["r6"], got["i7"], got["y13"]
    assert not r["exact"] and any("recursion: r6 -> r6" in n for n in r["notes"])
    assert not i["exact"] and any("indirect call" in n for n in i["notes"])
    assert not y["exact"] and any("dynamic" in n for n in y["notes"])
    assert su["y13"][1].startswith("dynamic")
    # ... and the chains that reach none of them stay exact
    assert got["a1"]["exact"] and got["a1"]["notes"] == []


# ------------------------------------------------------------------------------- heap guard

LEAKY_H = """#ifndef LEAKY_H
#define LEAKY_H
typedef float leaky_real;
int leaky_control(const leaky_real *state, const leaky_real *ref, const leaky_real *params, leaky_real *tau);
int leaky_other(leaky_real *out);
#endif
"""
CONTROL = """int leaky_control(const leaky_real *state, const leaky_real *ref, const leaky_real *params,
                  leaky_real *tau)
{
    (void)state; (void)ref; (void)params;
    tau[0] = %s;
    tau[1] = 0.0F;
    return 0;
}
"""
OTHER = """int leaky_other(leaky_real *out)
{
    %s
    return 0;
}
"""
MALLOC = "leaky_real *p = malloc(sizeof *p);\n    if (p) *p = 1.0F;\n    *out = p ? *p : 0.0F;"
CLEAN = "*out = 1.0F;"
HEAD = '#include <stdlib.h>\n#include "leaky.h"\n'

CASES = {
    # the control law itself allocates
    "control": {"leaky.c": HEAD + CONTROL % "(malloc(4) != NULL) ? 1.0F : 0.0F" + OTHER % CLEAN},
    # an entry point main.c never calls (--gc-sections drops it from the firmware ELF)
    "other entry point": {"leaky.c": HEAD + CONTROL % "0.0F" + OTHER % MALLOC},
    # an extra C file beside the generated one
    "extra file": {"leaky.c": HEAD + CONTROL % "0.0F" + OTHER % CLEAN,
                   "alloc.c": HEAD + "void *leaky_alloc(void);\nvoid *leaky_alloc(void) { return calloc(2, 4); }\n"},
    # no heap function in the C, but a C-library function that allocates (newlib's strtod)
    "through libc": {"leaky.c": HEAD + CONTROL % '(leaky_real)strtod("1.5", NULL)' + OTHER % CLEAN},
}
WHERE = {"control": r"leaky_control -> malloc", "other entry point": r"leaky_other -> malloc",
         "extra file": r"alloc\.c: leaky_alloc -> calloc", "through libc": r"_sbrk"}


@pytest.mark.parametrize("case", list(CASES))
def test_firmware_that_allocates_is_refused(case, tmp_path):
    files = {"leaky.h": LEAKY_H, **CASES[case]}
    with pytest.raises(firmware.HeapError, match="must not allocate") as err:
        firmware.build_and_run("leaky", files, np.zeros((1, 4)), np.zeros((1, 9)), np.zeros(1), 2, tmp_path / "fw")
    assert re.search(WHERE[case], str(err.value)), str(err.value)
    assert not (tmp_path / "fw" / "leaky.elf").exists()


def test_clean_leaky_builds(tmp_path):
    """The same fake hand without allocation passes the guard (it fails later only if QEMU is missing)."""
    files = {"leaky.h": LEAKY_H, "leaky.c": HEAD + CONTROL % "0.0F" + OTHER % CLEAN}
    try:
        raw = firmware.build_and_run("leaky", files, np.zeros((1, 4)), np.zeros((1, 9)), np.zeros(1), 2,
                                     tmp_path / "fw")
    except firmware.ToolchainError as e:
        assert "qemu-system-arm not found" in str(e)
        return
    assert raw["exit_status"] == 0 and raw["stack_analysis"]["entries"]["leaky_control"]["exact"]
    assert sorted(raw["stack_analysis"]["entries"]) == ["leaky_control", "leaky_other"]
