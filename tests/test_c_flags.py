"""Generated C under floating-point flags and compile-time settings (issue 10, items 6 and 7).

- Flags that let the compiler assume there is no NaN or infinity (-ffast-math, -Ofast,
  -ffinite-math-only; clang's -ffp-model=fast) are refused by an #error that names the remedy,
  and the remedy (-fno-finite-math-only) compiles: gcc and clang, double and float.
- The rest of -ffast-math -- reassociation (which clang reveals by no macro), reciprocals, no
  signed zeros, contraction -- gives the normal build's results at random states, detects NaN and
  infinity and finds the same singular states.
- One condition-number limit for the J-bar blocks, the same in the double and the float build
  (NAME_SINGULAR_COND_JBAR), and the -D settings: SINGULAR_COND_JBAR, SINGULAR_TOL,
  MAX_COND_JBAR (status ILL_CONDITIONED_JBAR) and MAX_TORQUE (status TORQUE_LIMIT).
"""

import json
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.optimize import brentq

from rollgen import pipeline
from rollgen.runtime.build import STRICT_FLAGS, CFunctions, build_shared, compile_c
from conftest import Hand, _hands

COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]
REALS = ("double", "float")
MESSAGE = "needs IEEE NaN and infinity"
REFUSED = {"gcc": [["-ffast-math"], ["-Ofast"], ["-ffinite-math-only"]],
           "clang": [["-ffast-math"], ["-Ofast"], ["-ffinite-math-only"], ["-ffp-model=fast"],
                     ["-fno-honor-nans", "-fno-honor-infinities"]]}
# claimed safe (header of the generated C): everything of -ffast-math but finite-math-only, and the
# reassociation of -funsafe-math-optimizations, for which clang defines no macro
SAFE = [["-ffast-math", "-fno-finite-math-only"], ["-funsafe-math-optimizations"]]
HAND = "two_finger_ellipse"


def _hand(name: str) -> Hand:
    if name not in _hands:
        _hands[name] = Hand(name)
    return _hands[name]


def _sources(model, real):
    return {k: v for k, v in pipeline.c_files(model, real).items() if k.endswith((".c", ".h"))}


def _libs(model, jobs):
    """{key: CFunctions} for jobs {key: (real, flags, compiler)}, compiled in parallel (and cached
    by runtime.build across runs)."""
    def make(job):
        real, flags, cc = job
        files = pipeline.c_files(model, real)
        path = build_shared(_sources(model, real), ["-O2", *flags], compiler=cc)
        return CFunctions(path, json.loads(files["model.json"]), real)

    with ThreadPoolExecutor(max_workers=4) as ex:
        return dict(zip(jobs, ex.map(make, jobs.values())))


# -- item 6: floating-point flags ------------------------------------------------------------------

@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("cc", COMPILERS)
def test_flags_assuming_no_nan_are_refused_with_the_remedy(real, cc, tmp_path):
    src = pipeline.c_files(_hand(HAND).model, real)
    for fname in (f"{HAND}.c", f"{HAND}.h"):
        (tmp_path / fname).write_text(src[fname])

    def check(flags):
        return subprocess.run([cc, "-std=c99", "-O2", *flags, "-fsyntax-only", str(tmp_path / f"{HAND}.c")],
                              capture_output=True, text=True)

    assert check([]).returncode == 0
    for flags in REFUSED[cc]:
        r = check(flags)
        assert r.returncode != 0 and MESSAGE in r.stderr and "#error" in r.stderr, (flags, r.stderr[-500:])
        assert "-fno-finite-math-only" in r.stderr  # the message names the remedy ...
        fixed = check([*flags, "-fno-finite-math-only"])
        assert fixed.returncode == 0 and MESSAGE not in fixed.stderr, (flags, fixed.stderr[-500:])  # ... which works


def _near_singular_state(h, x, cond):
    """``x`` with the first finger's second joint moved so that J-bar's first block has the
    2-norm condition number ``cond`` (a finger approaching its singularity)."""
    y, _ = _toward_singularity(h, x)
    s = brentq(lambda u: np.log(_block_cond(h, y(u))) - np.log(cond), 1e-14, 1.0, xtol=1e-16, rtol=1e-15)
    return y(s)


def _block_cond(h, x, block=0):
    J = h.pm.hand_jacobian(x, h.params).reshape(2 * h.nc, h.nq)
    return np.linalg.cond(J[2 * block:2 * block + 2, 2 * block:2 * block + 2])


def _toward_singularity(h, x):
    """(y, root): y(u) moves state[7] from the nearest root of det(J-bar block 0) (u = 0) to a
    well-conditioned angle (u = 1)."""
    assert len(h.model.spec.fingers[0].joints) == 2

    def at(v):
        y = x.copy()
        y[7] = v
        return y

    def det(v):
        return np.linalg.det(h.pm.hand_jacobian(at(v), h.params).reshape(2 * h.nc, h.nq)[0:2, 0:2])

    grid = x[7] + np.linspace(-np.pi, np.pi, 145)
    dets = np.array([det(v) for v in grid])
    k = min((i for i in range(144) if dets[i] * dets[i + 1] < 0), key=lambda i: abs(grid[i] - x[7]))
    root = brentq(det, grid[k], grid[k + 1], xtol=1e-15)
    far = grid[int(np.argmax(np.abs(dets)))]
    assert _block_cond(h, at(far)) < 100
    return (lambda u: at(root + u * (far - root))), root


@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("cc", COMPILERS)
def test_safe_flags_give_the_normal_results(real, cc):
    """-ffast-math -fno-finite-math-only and -funsafe-math-optimizations against the normal build
    at random states: the same statuses and outputs to rounding (the emitted sincos included: with
    the former magic-constant rounding, J-bar was wrong and the torques 89 % off), NaN and inf
    detected in every input, the same singular states."""
    h = _hand(HAND)
    tol = 1e-12 if real == "double" else 2e-5
    libs = _libs(h.model, {"normal": (real, [], cc), **{" ".join(f): (real, f, cc) for f in SAFE}})
    base = libs.pop("normal")
    states = h.states[:10]
    rng = np.random.default_rng(3)
    times = np.concatenate([np.linspace(-60, 60, 241), np.pi / 4 * np.arange(-76, 77)])
    singular = _near_singular_state(h, h.x0, 1e7)
    for flags, lib in libs.items():
        for x in states:
            ref = base.reference(rng.uniform(0, 10), h.params)
            calls = [("control", (x, ref, h.params)), ("forward_dynamics", (x, rng.normal(size=h.nq), h.params)),
                     ("internal_force", (x, ref, h.params))]
            calls += [(fn, (x, h.params)) for fn in ("contact_rates", "grasp_map", "hand_jacobian", "contact_frames",
                                                    "constraint_residual", "grasp_quality")]
            for fn, args in calls:
                s0, o0 = base.call(fn, *args)
                s1, o1 = lib.call(fn, *args)
                assert s0 == s1 == 0, (flags, fn, s0, s1)
                for a, b in zip(o0, o1):
                    err = np.max(np.abs(a - b))
                    assert err <= tol * max(1.0, np.max(np.abs(a))), (flags, fn, err)
        for t in times:  # sin and cos of the reference trajectory: the emitted sincos over 150 quadrants
            np.testing.assert_allclose(lib.reference(t, h.params), base.reference(t, h.params), rtol=0,
                                       atol=1e-14 if real == "double" else 1e-6, err_msg=f"{flags} t={t}")
        x, ref = states[0], base.reference(0.5, h.params)
        for bad in (np.nan, np.inf, -np.inf):
            for k in range(len(x)):
                y = x.copy()
                y[k] = bad
                assert lib.call("control", y, ref, h.params)[0] == 1, (flags, k, bad)
                assert lib.call("hand_jacobian", y, h.params)[0] == 1, (flags, k, bad)
            for k in range(9):
                r = ref.copy()
                r[k] = bad
                assert lib.call("control", x, r, h.params)[0] == 1, (flags, k, bad)
            for k in range(len(h.params)):
                p = h.params.copy()
                p[k] = bad
                assert lib.call("control", x, ref, p)[0] == 1, (flags, k, bad)
            assert lib.call("reference", bad, h.params)[0] == 1
            assert lib.call("forward_dynamics", x, np.full(h.nq, bad), h.params)[0] == 1
        for fn, args in (("control", (singular, ref, h.params)),
                         ("forward_dynamics", (singular, np.zeros(h.nq), h.params))):
            assert lib.call(fn, *args)[0] == base.call(fn, *args)[0] == 3, (flags, fn)


# -- item 7: the singularity threshold and the opt-in limits ---------------------------------------

def _switch_cond(h, lib, y, real):
    """The J-bar block condition number at which ``lib``'s control switches from 0 to
    SINGULAR_JBAR along y(u) (bisection on u; cond at the state as ``lib`` sees it)."""
    ref = lib.reference(0.3, h.params)
    status = lambda u: lib.call("control", y(u), ref, h.params)[0]  # noqa: E731
    lo, hi = 0.0, 1.0
    assert status(lo) == 3 and status(hi) == 0
    for _ in range(55):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if status(mid) == 3 else (lo, mid)
    x = y(hi)
    return _block_cond(h, x.astype(np.float32).astype(float) if real == "float" else x)


def test_jbar_singularity_is_one_condition_number_in_both_builds(hand):
    """Approaching a finger singularity, double and float return SINGULAR_JBAR at the same
    cond(J-bar block): the documented NAME_SINGULAR_COND_JBAR (model.json), within 3 %; control,
    forward dynamics and grasp quality alike; and the double build's CasADi functions turn NaN at
    the same limit (CasADi has no status)."""
    libs = {real: pipeline.compiled(hand.model, real, harness=False)[1] for real in REALS}
    y, _ = _toward_singularity(hand, hand.x0)
    switch = {real: _switch_cond(hand, lib, y, real) for real, lib in libs.items()}
    assert 1 / 2 < switch["double"] / switch["float"] < 2, switch  # was 2e10 against 2e5
    limit = libs["double"].man["singular_cond_jbar"]
    assert limit == libs["float"].man["singular_cond_jbar"] == 1e5
    assert switch["double"] == pytest.approx(limit, rel=1e-6), switch
    assert switch["float"] == pytest.approx(limit, rel=3e-2), switch
    fns = pipeline.casadi_for(hand.model)
    zeros = np.zeros(hand.nq)
    for cond, expect in ((limit / 2, 0), (limit * 2, 3)):
        x = _near_singular_state(hand, hand.x0, cond)
        for real, c in libs.items():
            ref = c.reference(0.3, hand.params)
            assert c.call("control", x, ref, hand.params)[0] == expect, (real, cond)
            assert c.call("grasp_quality", x, hand.params)[0] == expect, (real, cond)
            assert c.call("hand_jacobian", x, hand.params)[0] == 0
            # the plant may refuse earlier, by its own (precision-based) SINGULAR_DYNAMICS test
            fd = c.call("forward_dynamics", x, zeros, hand.params)[0]
            assert fd == 3 if expect else fd in (0, 6), (real, cond, fd)
        c, ref = libs["double"], libs["double"].reference(0.3, hand.params)
        for fn, args in (("control", (x, ref, hand.params)), ("grasp_quality", (x, hand.params)),
                         ("forward_dynamics", (x, zeros, hand.params)), ("hand_jacobian", (x, hand.params))):
            outs = fns[fn](*args)
            outs = [np.array(o) for o in (outs if isinstance(outs, tuple) else (outs,))]
            status = c.call(fn, *args)[0]
            assert all(np.all(np.isnan(o)) if status else np.all(np.isfinite(o)) for o in outs), (fn, cond, status)


def _rolling_ratios(h, x):
    """|kappa_o + kappa_f| / (kappa_o^2 + kappa_f^2) per contact: the quantity NAME_SINGULAR_TOL bounds."""
    names = [f.name for f in h.model.spec.fingers]
    vals = h.pm.quantities([f"kappa_{s}_{n}" for n in names for s in ("o", "f")])(x, h.params)
    k = np.array([float(np.ravel(v)[0]) for v in vals]).reshape(-1, 2)
    return np.abs(k.sum(axis=1)) / (k ** 2).sum(axis=1)


def test_compile_time_settings_take_effect():
    """-DNAME_SINGULAR_COND_JBAR moves the J-bar limit in both builds; -DNAME_SINGULAR_TOL the
    precision-based guards (here the rolling curvature sum); -DNAME_MAX_COND_JBAR makes control
    (only) return ILL_CONDITIONED_JBAR; -DNAME_MAX_TORQUE makes it return TORQUE_LIMIT exactly
    where some |tau_i| exceeds the limit. On every error nothing is written. (One hand: the
    macros are the same code for every hand.)"""
    h = _hand(HAND)
    N, man = HAND.upper(), pipeline.compiled(h.model)[2]
    code = {k: v["code"] for k, v in man["status"].items()}
    assert (code["ILL_CONDITIONED_JBAR"], code["TORQUE_LIMIT"]) == (8, 9)
    x0, states = h.x0, h.states[:8]
    ref = pipeline.compiled(h.model)[1].reference(0.3, h.params)
    peak = np.array([np.max(np.abs(h.pm.control(x, ref, h.params))) for x in states])
    limit_tau = float(np.median(peak))
    assert sum(peak > limit_tau) >= 2 and sum(peak <= limit_tau) >= 2
    tol = 2 * float(np.max(_rolling_ratios(h, x0)))
    jobs = {}
    for real in REALS:
        jobs[(real, "default")] = (real, [], None)
        jobs[(real, "cond_tol")] = (real, [f"-D{N}_SINGULAR_COND_JBAR=1e3", f"-D{N}_SINGULAR_TOL={tol!r}"], None)
        jobs[(real, "max_cond")] = (real, [f"-D{N}_MAX_COND_JBAR=1e3"], None)
        jobs[(real, "max_torque")] = (real, [f"-D{N}_MAX_TORQUE={limit_tau!r}"], None)
    libs = _libs(h.model, jobs)
    at = {c: _near_singular_state(h, x0, c) for c in (500.0, 2e3, 2e5)}
    zeros = np.zeros(h.nq)
    for real in REALS:
        lib = {k: v for (r, k), v in libs.items() if r == real}
        ctl = lambda name, x: lib[name].call("control", x, ref, h.params)  # noqa: E731
        gq = lambda name, x: lib[name].call("grasp_quality", x, h.params)[0]  # noqa: E731 (only J-bar guards)
        # SINGULAR_COND_JBAR=1e3: SINGULAR_JBAR from cond 1e3 on, in every function that inverts J-bar
        assert gq("cond_tol", at[500.0]) == 0 and gq("cond_tol", at[2e3]) == code["SINGULAR_JBAR"], real
        assert gq("default", at[2e3]) == 0 and ctl("default", at[2e3])[0] == 0
        status, (tau,) = ctl("cond_tol", at[2e3])
        assert status == code["SINGULAR_JBAR"] and np.all(np.isnan(tau)), real
        assert lib["cond_tol"].call("forward_dynamics", at[2e3], zeros, h.params)[0] == code["SINGULAR_JBAR"]
        # SINGULAR_TOL above the rolling ratio: DEGENERATE_ROLLING
        assert lib["default"].call("contact_rates", x0, h.params)[0] == 0
        assert lib["cond_tol"].call("contact_rates", x0, h.params)[0] == code["DEGENERATE_ROLLING"], real
        # MAX_COND_JBAR=1e3: control refuses from 1e3 with its own status; the other functions do not
        assert ctl("max_cond", at[500.0])[0] == 0
        status, (tau,) = ctl("max_cond", at[2e3])
        assert status == code["ILL_CONDITIONED_JBAR"] and np.all(np.isnan(tau)), real
        assert gq("max_cond", at[2e3]) == 0
        assert lib["max_cond"].call("forward_dynamics", at[2e3], zeros, h.params)[0] in (0, code["SINGULAR_DYNAMICS"])
        assert ctl("max_cond", at[2e5])[0] == code["SINGULAR_JBAR"]  # the singularity test comes first
        # MAX_TORQUE: TORQUE_LIMIT exactly where some |tau_i| exceeds it; otherwise the same torques
        for x in states:
            status, (tau,) = ctl("max_torque", x)
            s0, (tau0,) = ctl("default", x)
            assert s0 == 0
            if np.max(np.abs(tau0)) > tau0.dtype.type(limit_tau):
                assert status == code["TORQUE_LIMIT"] and np.all(np.isnan(tau)), (real, tau0, limit_tau)
                # the _diag variant names the finger of the first joint over the limit
                first = int(np.argmax(np.abs(tau0) > tau0.dtype.type(limit_tau)))
                owner = [f["name"] for f in man["fingers"] for _ in f["joints"]][first]
                diag = lib["max_torque"].diagnose("control", x, ref, h.params)
                assert (diag[0], diag[2]) == (code["TORQUE_LIMIT"], owner), (real, diag)
            else:
                assert status == 0 and np.array_equal(tau, tau0), (real, tau0, limit_tau)


def test_opt_in_limits_compile_strictly_in_the_real_type(tmp_path):
    """With every setting defined (as double literals), the C stays warning-free under the strict
    flags plus -Wdouble-promotion -Wconversion, gcc and clang, double and float: the float build
    converts the settings to float."""
    h = _hand(HAND)
    N = HAND.upper()
    defs = [f"-D{N}_SINGULAR_COND_JBAR=1e6", f"-D{N}_SINGULAR_TOL=1e-4", f"-D{N}_MAX_COND_JBAR=1e4",
            f"-D{N}_MAX_TORQUE=5.0"]

    def build(job):
        cc, real = job
        compile_c(_sources(h.model, real), tmp_path / f"{cc}-{real}.o",
                  ["-O2", *STRICT_FLAGS, "-Wdouble-promotion", "-Wconversion", *defs], compiler=cc, link=False)

    with ThreadPoolExecutor(max_workers=4) as ex:
        list(ex.map(build, [(cc, real) for cc in COMPILERS for real in REALS]))
