"""A plain (non-editable) install carries everything the commands read at run time."""

import subprocess
import sys
import zipfile

from conftest import ROOT


def test_wheel_contains_templates_firmware_and_specs(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                        "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("rollgen-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("rollgen/templates/c/header.h.jinja", "rollgen/templates/c/source.c.jinja",
              "rollgen/templates/runtime/simulate.c.jinja", "rollgen/firmware/main.c",
              "rollgen/firmware/startup.c", "rollgen/firmware/mps2_an386.ld", "rollgen/firmware/count_plugin.c",
              "rollgen/specs/two_finger_ellipse.yaml", "rollgen/specs/three_finger_rail.yaml", "rollgen/cli.py"):
        assert f in names, f
    meta = next(n for n in names if n.endswith("entry_points.txt"))
    assert "rollgen = rollgen.cli:main" in zipfile.ZipFile(wheel).read(meta).decode()
