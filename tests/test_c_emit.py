"""Generated C: strict compiles, float purity, consistency with the lambdified staged program,
status codes, sanitizers, determinism and freshness of generated/ (issue 3).

The C is compared here with the lambdified program of the same staged graph: a consistency check
of the emitter (printer, CSE order, sincos, literals), not an independent reference. The physics
is checked independently in tests/test_model_fd.py (finite differences and closed forms).
Floating-point flags and the compile-time settings are in tests/test_c_flags.py."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rollgen import pipeline
from rollgen.runtime.build import STRICT_FLAGS, compile_c, find_compiler
from conftest import ROOT, SPATIAL_SPECS, SPECS

DOUBLE_MATH = {"sin", "cos", "tan", "sqrt", "fabs", "pow", "exp", "log", "sincos", "atan2", "acos", "fmax", "fmin",
               "frexp"}
COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]


def _sources(hand, real):
    files = pipeline.c_files(hand.model, real)
    return {k: v for k, v in files.items() if k.endswith((".c", ".h"))}


@pytest.mark.parametrize("mode", ["heuristic", "optimal"])
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("cc", COMPILERS)
def test_strict_compile(hand, real, cc, mode, tmp_path):
    obj = tmp_path / "hand.o"
    model = hand.model if mode == "heuristic" else pipeline.model_for(str(SPECS[hand.name]), internal_force=mode)
    srcs = {k: v for k, v in pipeline.c_files(model, real).items() if k.endswith((".c", ".h"))}
    compile_c(srcs, obj, ["-O2", *STRICT_FLAGS], compiler=cc, link=False)
    undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout.split()
    # compilers may call memcpy/memset for the output copies; nothing else outside libm
    undefined = {u for u in undefined if u not in ("U", "w", "memcpy", "memset", "memmove")}
    if real == "float":
        assert not undefined & DOUBLE_MATH, f"double maths in the float build: {undefined & DOUBLE_MATH}"
        assert undefined <= {s + "f" for s in DOUBLE_MATH}, undefined
    else:
        assert undefined <= DOUBLE_MATH, undefined


def test_float_build_uses_float_literals_and_functions(hand):
    files = pipeline.c_files(hand.model, "float")
    src = files[f"{hand.name}.c"]
    assert "frexpf(" in src and "sqrtf(" in src and "fabsf(" in src and "sinf(" not in src  # sincos: no libm sinf
    import re
    # the code of the source and of the header (its settings' defaults are literals too)
    body = re.sub(r"/\*.*?\*/", "", files[f"{hand.name}.h"] + src, flags=re.S)
    body = re.sub(r'^#error ".*"$', "", body, flags=re.M)
    body = re.sub(r'"[^"\n]*"', '""', body)  # string literals (the version macro) hold no numbers
    body = re.sub(r"\b0[xX][0-9A-Fa-f]+[uUlL]*", "0", body)  # hexadecimal integers (the sincos table of 2/pi)
    double_calls = re.findall(r"(?<![\w.])(sin|cos|tan|sqrt|fabs|pow|exp|log|acos|atan2|fmax|fmin)\s*\(", body)
    assert not double_calls, double_calls
    lits = re.findall(r"(?<![\w.])(?:\d+\.\d*|\.\d+|\d+(?=[eE]))(?:[eE][-+]?\d+)?[fFlL]?", body)
    assert len(lits) > 100 and all(lit.endswith("F") for lit in lits), [x for x in lits if not x.endswith("F")][:5]


def test_double_build_has_no_pow_and_one_reciprocal_per_determinant(hand):
    src = pipeline.c_files(hand.model, "double")[f"{hand.name}.c"]
    assert "pow(" not in src
    ctrl = src[src.index(f"int {hand.name}_control("):src.index(f"int {hand.name}_forward_dynamics(")]
    # sin and cos of each independent angle once, from one sincos call: theta, the joints, every xi
    import re
    assert ctrl.count(f"{hand.name}_sincos(theta, ") == 1
    assert not re.search(r"(?<!\w)(sin|cos|sinf|cosf)\(", ctrl)  # no separate libm calls
    for name in hand.model.state[6:6 + 2 * hand.nq] + hand.model.state[6 + 2 * hand.nq:]:
        assert ctrl.count(f"_sincos({name}, ") <= 1
    code = re.sub(r"/\*.*?\*/", "", ctrl, flags=re.S)
    dets = code.count(f"const {hand.name}_real det_")
    # each determinant, |c'| and curvature sum has exactly one reciprocal, and nothing else divides
    recips = code.count("_real idet_") + code.count("_real isp_") + code.count("_real iksum_")
    assert dets == hand.nc + 1 and recips >= dets
    assert code.count("/") == code.count("1.0/") == recips


def test_c_consistent_with_lambdified_program(hand):
    """The C and the lambdified Python evaluate the same staged graph at random states: this
    finds emitter errors (printing, CSE order, the emitted sincos, literals), not modelling
    errors -- both would share those (the model is checked in test_model_fd.py)."""
    _, c, man = pipeline.compiled(hand.model)
    rng = np.random.default_rng(5)
    for x in hand.states:
        t = rng.uniform(0, 10)
        ref = c.reference(t, hand.params)
        np.testing.assert_allclose(ref, hand.pm.reference(t, hand.params), rtol=1e-12, atol=1e-14)
        tau = c.control(x, ref, hand.params)
        np.testing.assert_allclose(tau, hand.pm.control(x, ref, hand.params), rtol=1e-10, atol=1e-12)
        acc, fc = c.forward_dynamics(x, tau, hand.params)
        macc, mfc = hand.pm.forward_dynamics(x, tau, hand.params)
        np.testing.assert_allclose(acc, macc, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fc, mfc, rtol=1e-10, atol=1e-12)
        for fn in ("contact_rates", "grasp_map", "hand_jacobian", "contact_frames", "constraint_residual"):
            np.testing.assert_allclose(getattr(c, fn)(x, hand.params), getattr(hand.pm, fn)(x, hand.params),
                                       rtol=1e-10, atol=1e-12)


def _desired_pose(name: str, t: float) -> list[float]:
    """X_d(t) of the shipped specs, written out by hand (docs/interface.md §5)."""
    if name == "two_finger_ellipse":
        return [0.1 * np.cos(t), 1.2 + 0.1 * np.sin(t), 0.2 * np.sin(t)]
    return [0.1 * np.sin(t), 0.05 * np.sin(2 * t), 0.2 * np.sin(t)]


def test_emitted_sincos_matches_libm_everywhere(hand):
    """The reference trajectory's sin/cos go through the emitted sincos: compare with NumPy at
    many times, including near multiples of pi/2 and beyond the reduction limit (libm path)."""
    _, c, _ = pipeline.compiled(hand.model)
    ts = np.concatenate([np.linspace(-50, 50, 2001), np.pi / 4 * np.arange(-40, 41), [1e5 - 1, 1e5 + 1, 3e7]])
    for t in ts:
        ref = c.reference(t, hand.params)
        expect = _desired_pose(hand.name, t)
        np.testing.assert_allclose(ref[:3], expect, rtol=0, atol=1e-16 * max(1.0, abs(t)) + 1e-16)


def test_emitted_sincos_of_the_float_build(hand):
    """The float build's sincos (its own reduction constants and limit 1e4; beyond it, its
    Payne-Hanek reduction) against double NumPy at the float32 times: within a few float ulps of
    the results, near multiples of pi/4 included, and up to the largest float."""
    _, c, _ = pipeline.compiled(hand.model, "float", harness=False)
    quadrants = np.pi / 4 * np.arange(-76, 77)
    huge = np.random.default_rng(2).uniform(4, 38.2, 300)  # 2 t (the rail's) stays a float
    ts = np.concatenate([np.linspace(-60, 60, 2401), quadrants, quadrants + np.pi / 8,
                         [1e4 - 1, 1e4 + 1, -3e7, 1.7e38, -1.7e38], 10 ** huge, -10 ** huge,
                         np.pi / 4 * 10 ** np.arange(5, 12)]).astype(np.float32).astype(float)
    for t in ts:
        ref = c.reference(t, hand.params)
        expect = _desired_pose(hand.name, t)
        np.testing.assert_allclose(ref[:3], expect, rtol=0, atol=2e-7, err_msg=f"t={t}")


def test_float_build_close_to_double(hand):
    _, c32, _ = pipeline.compiled(hand.model, "float", harness=False)
    _, c64, _ = pipeline.compiled(hand.model)
    for x in hand.states[:5]:
        ref = c64.reference(1.0, hand.params)
        t64 = c64.control(x, ref, hand.params)
        t32 = c32.control(x, ref, hand.params)
        assert np.max(np.abs(t32 - t64)) / np.max(np.abs(t64)) < 1e-4


def test_nonfinite_inputs_and_singular_jbar_give_status(hand):
    _, c, man = pipeline.compiled(hand.model)
    x = hand.x0.copy()
    ref = c.reference(0.0, hand.params)
    codes = {k: v["code"] for k, v in man["status"].items()}
    for bad in (np.nan, np.inf, -np.inf):
        for k in (0, 7, len(x) - 1):
            y = x.copy()
            y[k] = bad
            for fn, args in (("control", (y, ref, hand.params)), ("contact_rates", (y, hand.params)),
                             ("grasp_map", (y, hand.params)), ("forward_dynamics", (y, np.zeros(hand.nq), hand.params))):
                status, outs = c.call(fn, *args)
                assert status == codes["NONFINITE_INPUT"], (fn, k, bad, status)
                assert all(np.all(np.isnan(o)) for o in outs)  # outputs untouched on error
        p = hand.params.copy()
        p[0] = bad
        assert c.call("control", x, ref, p)[0] == codes["NONFINITE_INPUT"]
        assert c.call("reference", bad, hand.params)[0] == codes["NONFINITE_INPUT"]
    y = x.copy()
    y[0] = np.nan
    assert c.diagnose("control", y, ref, hand.params)[2:] == (None, "an input is NaN or infinite")
    # a singular finger: move the first (then the last) finger's second joint to a root of
    # det(Jbar_i); the _diag variant names that finger and its check
    from scipy.optimize import brentq

    names = [f["name"] for f in man["fingers"]]
    for i in (0, hand.nc - 1):
        j = 6 + 2 * i + 1  # each memo finger has two joints

        def det_i(v):
            y = x.copy()
            y[j] = v
            return np.linalg.det(hand.pm.hand_jacobian(y, hand.params).reshape(2 * hand.nc, hand.nq)[2 * i:2 * i + 2,
                                                                                                      2 * i:2 * i + 2])

        grid = np.linspace(x[j] - np.pi, x[j] + np.pi, 73)
        k = next(m for m in range(72) if det_i(grid[m]) * det_i(grid[m + 1]) < 0)
        y = x.copy()
        y[j] = brentq(det_i, grid[k], grid[k + 1], xtol=1e-15)
        assert abs(det_i(y[j])) < 1e-12
        assert c.call("control", y, ref, hand.params)[0] == codes["SINGULAR_JBAR"]
        assert c.call("forward_dynamics", y, np.zeros(hand.nq), hand.params)[0] == codes["SINGULAR_JBAR"]
        assert c.call("hand_jacobian", y, hand.params)[0] == 0  # J-bar itself is fine to evaluate
        status, _, finger, check = c.diagnose("control", y, ref, hand.params)
        assert (status, finger, check) == (codes["SINGULAR_JBAR"], names[i], f"det(J-bar_{names[i]})")
    assert c.diagnose("control", x, ref, hand.params)[::2] == (0, None)


def test_never_status_zero_with_nonfinite_output(hand):
    _, c, man = pipeline.compiled(hand.model)
    rng = np.random.default_rng(9)
    ok = 0
    for _ in range(300):
        x = rng.normal(scale=rng.choice([1e-3, 1, 1e3, 1e150]), size=len(hand.x0))
        ref = rng.normal(size=9)
        for fn, args in (("control", (x, ref, hand.params)), ("forward_dynamics", (x, rng.normal(size=hand.nq), hand.params)),
                         ("contact_rates", (x, hand.params)), ("internal_force", (x, ref, hand.params))):
            status, outs = c.call(fn, *args)
            if status == 0:
                assert all(np.all(np.isfinite(o)) for o in outs), fn
                ok += 1
    assert ok >= 200  # the check ran (of 1200 calls; the 1e150 states fail on their own)


DRIVER = r"""
#include "{name}.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
typedef {name}_real real;
static unsigned long long s = 88172645463325252ULL;
static double u01(void) {{ s ^= s << 13; s ^= s >> 7; s ^= s << 17; return (double)(s >> 11) / 9007199254740992.0; }}
static real pick(void) {{
    double r = u01();
    if (r < 0.05) return (real)NAN;
    if (r < 0.10) return (real)INFINITY;
    if (r < 0.15) return (real)0.0;
    if (r < 0.20) return (real)(u01() * 1e300);
    if (r < 0.25) return (real)(-1e-300);
    return (real)(4.0 * u01() - 2.0);
}}
int main(void) {{
    real state[{NAME}_NSTATE], ref[{NAME}_NREF], params[{NAME}_NPARAM], tau[{NAME}_NQ], acc[{NAME}_NACC];
    real fc[{NAME}_NFC], xid[{NAME}_NXI_DOT], G[{NAME}_G_ROWS * {NAME}_G_COLS], J[{NAME}_JBAR_ROWS * {NAME}_NQ];
    real fN[{NAME}_NFC], fr[{NAME}_NFRAMES], res[{NAME}_NRESIDUAL], gq[3];
    long n, bad = 0, ok = 0;
    int i;
    for (n = 0; n < 20000; ++n) {{
        int garbage = (n % 2) == 0;
        for (i = 0; i < {NAME}_NSTATE; ++i) state[i] = garbage ? pick() : (real)(4.0 * u01() - 2.0);
        for (i = 0; i < {NAME}_NREF; ++i) ref[i] = garbage ? pick() : (real)(u01() - 0.5);
        for (i = 0; i < {NAME}_NPARAM; ++i) params[i] = garbage ? pick() : (real)(10.0 * u01());
        for (i = 0; i < {NAME}_NQ; ++i) tau[i] = garbage ? pick() : (real)(u01() - 0.5);
#define CHECK(call, out, len) do {{ int st_ = (call); if (st_ == 0 || st_ == 7) {{ ++ok; for (i = 0; i < (len); ++i) if (!isfinite(out[i])) ++bad; }} }} while (0)
        CHECK({name}_control(state, ref, params, tau), tau, {NAME}_NQ);
        CHECK({name}_forward_dynamics(state, tau, params, acc, fc), acc, {NAME}_NACC);
        CHECK({name}_contact_rates(state, params, xid), xid, {NAME}_NXI_DOT);
        CHECK({name}_grasp_map(state, params, G), G, {NAME}_G_ROWS * {NAME}_G_COLS);
        CHECK({name}_hand_jacobian(state, params, J), J, {NAME}_JBAR_ROWS * {NAME}_NQ);
        CHECK({name}_reference(state[0], params, ref), ref, {NAME}_NREF);
        CHECK({name}_internal_force(state, ref, params, fN), fN, {NAME}_NFC);
        CHECK({name}_contact_frames(state, params, fr), fr, {NAME}_NFRAMES);
        CHECK({name}_constraint_residual(state, params, res), res, {NAME}_NRESIDUAL);
        {quality}
    }}
    printf("nonfinite outputs with status 0: %ld\ncalls with status 0: %ld\n", bad, ok);
    return bad != 0 || ok < {min_ok};
}}
"""


@pytest.mark.skipif(not shutil.which("gcc"), reason="needs gcc")
@pytest.mark.parametrize("mode", ["heuristic", "optimal"])
def test_sanitizers_on_random_and_garbage_inputs(hand, mode, tmp_path):
    """Every function (and, in optimal mode, the QP solver) under ASan and UBSan; status 0 (or
    7, infeasible internal force, which still writes its outputs) never comes with a NaN."""
    model = hand.model if mode == "heuristic" else pipeline.model_for(str(SPECS[hand.name]), internal_force=mode)
    run_under_sanitizers(model, tmp_path, min_ok=50000)


@pytest.mark.skipif(not shutil.which("gcc"), reason="needs gcc")
def test_sanitizers_on_a_spatial_hand(tmp_path):
    """The same for the spatial ball hand (its sizes from the header's layout macros): random
    inputs reach status 0 with finite outputs, garbage is refused, no sanitizer report.  Random
    states are off the grasp manifold and quaternions not unit, so fewer calls succeed."""
    run_under_sanitizers(pipeline.model_for(str(SPATIAL_SPECS["three_finger_ball"])), tmp_path, min_ok=20000)


def run_under_sanitizers(model, tmp_path, min_ok: int) -> None:
    name = model.name
    srcs = {k: v for k, v in pipeline.c_files(model, "double").items() if k.endswith((".c", ".h"))}
    quality = (f"CHECK({name}_grasp_quality(state, params, gq), gq, 3);" if "grasp_quality" in model.functions
               else "(void)gq;")
    srcs["driver.c"] = DRIVER.format(name=name, NAME=name.upper(), quality=quality, min_ok=min_ok)
    exe = tmp_path / "driver"
    compile_c(srcs, exe, ["-O1", "-g", "-std=c99", "-Wall", "-Wextra", "-fsanitize=address,undefined",
                          "-fno-sanitize-recover=all"], compiler="gcc")
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "ASAN_OPTIONS": "detect_leaks=1", "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert r.returncode == 0, r.stdout + r.stderr
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr


def test_generated_folder_is_fresh(tmp_path):
    """Regenerate every shipped spec (planar and spatial) into a temporary folder: byte-identical
    to generated/."""
    for name, spec in {**SPECS, **SPATIAL_SPECS}.items():
        r = subprocess.run([sys.executable, "-m", "rollgen", "generate", str(spec), "-o", str(tmp_path)],
                           capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "7"})
        assert r.returncode == 0, r.stderr
        committed = json.loads((ROOT / "generated" / name / "model.json").read_text())
        import casadi
        for f in sorted((ROOT / "generated" / name).iterdir()):
            if f.suffix == ".casadi" and committed["casadi"]["version"] != casadi.__version__:
                continue  # serialized by another casadi version: compared by evaluation in test_casadi
            assert (tmp_path / name / f.name).read_bytes() == f.read_bytes(), f"generated/{name}/{f.name} is stale"
        assert sorted(p.name for p in (tmp_path / name).iterdir()) == sorted(
            p.name for p in (ROOT / "generated" / name).iterdir())


def test_model_json_describes_the_interface(hand):
    man = json.loads((ROOT / "generated" / hand.name / "model.json").read_text())
    assert man["name"] == hand.name and man["nq"] == hand.nq and man["nc"] == hand.nc
    assert man["state"] == [s.name for s in hand.model.state]
    assert [p["name"] for p in man["params"]][:3] == ["kp", "kv", "grasp_force"]
    import hashlib
    assert man["spec_sha256"] == hashlib.sha256(SPECS[hand.name].read_bytes()).hexdigest()
    f = man["functions"]
    assert {"control", "forward_dynamics", "contact_rates", "grasp_map", "hand_jacobian", "reference",
            "internal_force"} <= set(f)
    assert [o["size"] for o in f["forward_dynamics"]["outputs"]] == [3 + hand.nq, 2 * hand.nc]
    assert f["grasp_map"]["outputs"][0]["shape"] == [3, 2 * hand.nc]
    assert f["hand_jacobian"]["outputs"][0]["shape"] == [2 * hand.nc, hand.nq]
    assert all(v["ops"] > 0 for v in f.values())
    header = (ROOT / "generated" / hand.name / f"{hand.name}.h").read_text()
    assert man["spec_sha256"] in header
    for k, v in f.items():
        assert f"Operations after common-subexpression elimination: {v['ops']}." in header
        assert f"int {hand.name}_{k}(" in header
