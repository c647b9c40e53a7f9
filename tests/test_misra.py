"""MISRA C 2012 (issue 14, item 5): cppcheck's misra addon (Debian's cppcheck) on the generated C
of the two-finger hand, double and float builds.  Every rule is at zero except the four the
generated code breaks by design, each argued in README.md ("MISRA C 2012"):

* 2.4 / 2.5 (advisory) unused tag / macro: the header's status enum, index and size macros are
  the interface, for the caller, not used inside NAME.c;
* 8.7 (advisory) external functions referenced in one translation unit: the public API;
* 15.5 (advisory) a single point of exit: every guard returns its status at once, with nothing
  written (docs/interface.md §3.3).

In particular one declaration per statement (12.3), explicit precedence (12.1), no int/real
mixing (10.1-10.8), braces on every block (15.6), NULL for null pointers (11.9) and no dead code
(2.2) are at zero.  The optimal-mode build (the cone program's kernels) is measured by
bench/misra.py (cppcheck takes minutes on it) and in README.md.  (A spatial hand's 8000-line
source takes cppcheck over 15 minutes.)"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections import Counter

import pytest

from rollgen import pipeline
from conftest import SPECS

pytestmark = pytest.mark.skipif(shutil.which("cppcheck") is None, reason="cppcheck not installed (.ci/run installs it)")
ARGUED = {"2.4", "2.5", "8.7", "15.5"}


@pytest.mark.parametrize("real", ["double", "float"])
def test_generated_c_breaks_only_the_argued_misra_rules(real, tmp_path):
    model = pipeline.model_for(str(SPECS["two_finger_ellipse"]))
    for name, text in pipeline.c_files(model, real).items():
        (tmp_path / name).write_text(text)
    r = subprocess.run(["cppcheck", "--addon=misra", "--std=c99", "--enable=style", "-q", "two_finger_ellipse.c"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    found = Counter(re.findall(r"misra-c2012-(\d+\.\d+)", r.stderr))
    assert found, r.stderr[-2000:]  # the addon ran (the argued rules always occur)
    others = {k: v for k, v in found.items() if k not in ARGUED}
    assert not others, (others, [ln for ln in r.stderr.splitlines() if any(f"-{k}]" in ln for k in others)][:10])
