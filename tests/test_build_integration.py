"""The generated C as a firmware engineer builds it (issue 14): the CMakeLists.txt that
``rollgen generate`` writes builds a static library a consumer links (with the header's
NAME_PARAMS_DEFAULT and NAME_estimate, the result checked against the Python-side call), and
NAME.c refuses a header of another build (NAME_BUILD_ID)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from rollgen import pipeline
from conftest import SPECS

cmake = shutil.which("cmake")
pytestmark = pytest.mark.skipif(cmake is None, reason="cmake not installed (.ci/run installs it)")

CONSUMER = r"""
#include <stdio.h>
#include "two_finger_ellipse.h"
int main(int argc, char **argv)
{
    two_finger_ellipse_real params[TWO_FINGER_ELLIPSE_NPARAM] = TWO_FINGER_ELLIPSE_PARAMS_DEFAULT;
    two_finger_ellipse_real x[TWO_FINGER_ELLIPSE_NSTATE], est[TWO_FINGER_ELLIPSE_NSTATE], ref[TWO_FINGER_ELLIPSE_NREF];
    two_finger_ellipse_real tau[TWO_FINGER_ELLIPSE_NQ];
    int i, st;
    for (i = 0; i < TWO_FINGER_ELLIPSE_NSTATE; ++i) {
        if (scanf("%lf", &x[i]) != 1) return 3;
    }
    st = two_finger_ellipse_estimate(x + TWO_FINGER_ELLIPSE_STATE_Q_OFFSET, x + TWO_FINGER_ELLIPSE_STATE_QDOT_OFFSET,
                                     NULL, x, 0.0, params, est);
    if (st != TWO_FINGER_ELLIPSE_OK) return 10 + st;
    two_finger_ellipse_reference(0.0, params, ref);
    st = two_finger_ellipse_control(est, ref, params, tau);
    for (i = 0; i < TWO_FINGER_ELLIPSE_NQ; ++i) printf("%.17g\n", tau[i]);
    (void)argc; (void)argv;
    return st;
}
"""

PROJECT = """cmake_minimum_required(VERSION 3.13)
project(consumer C)
add_subdirectory(hand)
add_executable(consumer main.c)
target_link_libraries(consumer PRIVATE two_finger_ellipse)
"""


def test_cmake_library_links_into_a_consumer(tmp_path):
    model = pipeline.model_for(str(SPECS["two_finger_ellipse"]))
    files = pipeline.generated_files(model, backends=("c",))
    hand = tmp_path / "hand"
    hand.mkdir()
    for name, text in files.items():
        (hand / name).write_text(text)
    (tmp_path / "main.c").write_text(CONSUMER)
    (tmp_path / "CMakeLists.txt").write_text(PROJECT)
    build = tmp_path / "build"
    r = subprocess.run([cmake, "-S", str(tmp_path), "-B", str(build), "-DCMAKE_C_FLAGS=-Wall -Wextra -Werror"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run([cmake, "--build", str(build)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    x0 = pipeline.assembled_state(model)
    r = subprocess.run([str(build / "consumer")], input=" ".join(repr(float(v)) for v in x0), capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    tau = np.array([float(v) for v in r.stdout.split()])
    pm = pipeline.python_for(model)
    expect = pm.control(x0, pm.reference(0.0, pm.params), pm.params)
    np.testing.assert_allclose(tau, expect, rtol=1e-9, atol=1e-12)


def test_source_refuses_another_builds_header(tmp_path):
    model = pipeline.model_for(str(SPECS["two_finger_ellipse"]))
    double, single = pipeline.c_files(model, "double"), pipeline.c_files(model, "float")
    (tmp_path / "two_finger_ellipse.c").write_text(double["two_finger_ellipse.c"])
    (tmp_path / "two_finger_ellipse.h").write_text(single["two_finger_ellipse.h"])
    r = subprocess.run(["gcc", "-std=c99", "-c", str(tmp_path / "two_finger_ellipse.c"), "-o", str(tmp_path / "x.o")],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "is not the header of this two_finger_ellipse.c" in r.stderr


BOTH = r"""
#include <stdio.h>
#include "two_finger_ellipse.h"
#include "hand_f.h"
int main(void)
{
    two_finger_ellipse_real p[TWO_FINGER_ELLIPSE_NPARAM] = TWO_FINGER_ELLIPSE_PARAMS_DEFAULT;
    hand_f_real pf[HAND_F_NPARAM] = HAND_F_PARAMS_DEFAULT;
    two_finger_ellipse_real ref[TWO_FINGER_ELLIPSE_NREF];
    hand_f_real reff[HAND_F_NREF];
    int st = two_finger_ellipse_reference(0.5, p, ref) + hand_f_reference(0.5F, pf, reff);
    printf("%.9g %.9g\n", ref[0], (double)reff[0]);
    return st;
}
"""


def test_prefix_links_a_double_and_a_float_build_into_one_program(tmp_path):
    """generate --prefix renames files, symbols and macros: the double build and a float build
    of the same hand compile and link together and agree."""
    from rollgen.cli import main

    assert main(["generate", str(SPECS["two_finger_ellipse"]), "-o", str(tmp_path), "--backend", "c"]) == 0
    assert main(["generate", str(SPECS["two_finger_ellipse"]), "-o", str(tmp_path), "--backend", "c",
                 "--real", "float", "--prefix", "hand_f"]) == 0
    assert main(["generate", str(SPECS["two_finger_ellipse"]), "-o", str(tmp_path), "--prefix", "1bad"]) == 2
    (tmp_path / "main.c").write_text(BOTH)
    exe = tmp_path / "both"
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", str(tmp_path / "main.c"),
                        str(tmp_path / "two_finger_ellipse" / "two_finger_ellipse.c"),
                        str(tmp_path / "hand_f" / "hand_f.c"), "-I", str(tmp_path / "two_finger_ellipse"),
                        "-I", str(tmp_path / "hand_f"), "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True)
    assert out.returncode == 0
    a, b = (float(v) for v in out.stdout.split())
    assert abs(a - 0.1 * np.cos(0.5)) < 1e-9 and abs(b - a) < 1e-6  # printed to 9 digits


MACROS = r"""
#include <stdio.h>
#include "two_finger_ellipse.h"
#define N(x) TWO_FINGER_ELLIPSE_##x
int main(void)
{
    two_finger_ellipse_real p[N(NPARAM)] = N(PARAMS_DEFAULT);
    two_finger_ellipse_real x[N(NSTATE)], ref[N(NREF)], tau[N(NQ)], acc[N(NACC)], fc[N(NFC)];
    two_finger_ellipse_real frames[N(NFRAMES)], G[N(G_ROWS) * N(G_COLS)];
    two_finger_ellipse_diagnosis diag;
    int i;
    for (i = 0; i < N(NSTATE); ++i) {
        if (scanf("%lf", &x[i]) != 1) return 3;
    }
    if (two_finger_ellipse_reference(0.0, p, ref) != N(OK)) return 4;
    if (two_finger_ellipse_control_diag(x, ref, p, tau, &diag) != N(OK) || diag.check != NULL) return 5;
    if (two_finger_ellipse_forward_dynamics(x, tau, p, acc, fc) != N(OK)) return 6;
    if (two_finger_ellipse_contact_frames(x, p, frames) != N(OK)) return 7;
    if (two_finger_ellipse_grasp_map(x, p, G) != N(OK)) return 8;
    printf("%.17g %.17g %.17g\n", acc[N(ACC_XDDOT)], acc[N(ACC_YDDOT)], acc[N(ACC_THETADDOT)]);
    printf("%.17g %.17g\n", fc[N(FC_LEFT_X)] + fc[N(FC_RIGHT_X)], fc[N(FC_LEFT_Y)] + fc[N(FC_RIGHT_Y)]);
    printf("%.17g %.17g %.17g %.17g\n", frames[N(FRAMES_RIGHT_P_X)], frames[N(FRAMES_RIGHT_P_Y)],
           frames[N(FRAMES_RIGHT_N_X)], frames[N(FRAMES_LEFT_N_X)]);
    printf("%.17g %.17g\n", G[N(G_AT)(2, 2 * N(FINGER_RIGHT) + 1)], ref[N(REF_THETADOT_D)]);
    x[N(STATE_Q_LEFT_2)] = 0.0 / 0.0;
    i = two_finger_ellipse_control_diag(x, ref, p, tau, &diag);
    printf("%d %d %s %s\n", i, diag.finger, diag.check, two_finger_ellipse_status_name(diag.status));
    return 0;
}
"""


def test_index_macros_and_diagnosis_mean_what_they_say(tmp_path):
    """A consumer that addresses every array through the header's index macros gets the memo's
    closed forms (docs/interface.md §5.1, two fingers at rest at X = (0.1, 1.2, 0), contacts at the
    ends of the ellipse's major axis): the computed torques give the object the commanded
    acceleration a = accel_d + kv (twist_d - twist) + kp (pose_d - pose) = (-0.1, 1.0, 2.0)
    (CHS 4.15 with kv = 10), the contact forces sum to m a (m = 1, no gravity), the right
    contact point is (0.1 + 0.6, 1.2) with inward normal (-1, 0) (left: (1, 0)), G's torque row
    at the right finger's y force is its lever arm 0.6, and the _diag variant names what failed."""
    model = pipeline.model_for(str(SPECS["two_finger_ellipse"]))
    files = pipeline.generated_files(model, backends=("c",))
    for name in ("two_finger_ellipse.c", "two_finger_ellipse.h"):
        (tmp_path / name).write_text(files[name])
    (tmp_path / "main.c").write_text(MACROS)
    exe = tmp_path / "macros"
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-div-by-zero", str(tmp_path / "main.c"),
                        str(tmp_path / "two_finger_ellipse.c"), "-I", str(tmp_path), "-lm", "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    x0 = pipeline.assembled_state(model)
    assert np.allclose(x0[:6], [0.1, 1.2, 0, 0, 0, 0]) and np.allclose(x0[14:16], [np.pi, 0.0])
    out = subprocess.run([str(exe)], input=" ".join(repr(float(v)) for v in x0), capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.splitlines()
    acc = [float(v) for v in lines[0].split()]
    np.testing.assert_allclose(acc, [-0.1, 1.0, 2.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose([float(v) for v in lines[1].split()], [-0.1, 1.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose([float(v) for v in lines[2].split()], [0.7, 1.2, -1.0, 1.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose([float(v) for v in lines[3].split()], [0.6, 0.2], rtol=0, atol=1e-9)
    status, finger, *check = lines[4].split()
    assert (int(status), int(finger)) == (1, -1) and " ".join(check) == "an input is NaN or infinite NONFINITE_INPUT"
