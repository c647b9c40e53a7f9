"""The layout object (rollgen/layout.py) against the interface's vectors as the models name them
(docs/interface.md §2, §7.5): every segment's offset and length agrees with where the state and
ref names of the generated model.json put that quantity, for the four shipped hands; the header's
layout macros carry the same numbers; the harness compiles against them."""

from __future__ import annotations

import json
import re

import pytest

from conftest import ROOT
from rollgen.layout import Layout

HANDS = ["two_finger_ellipse", "three_finger_rail", "three_finger_ball", "three_finger_ellipsoid"]


def committed(name):
    d = ROOT / "generated" / name
    return json.loads((d / "model.json").read_text()), (d / f"{name}.h").read_text()


def expected_segments(man: dict) -> dict[str, list[str]]:
    """The state names of each segment by the naming rules of docs/interface.md (independent of
    the layout object): planar x, y, theta, ...; spatial p, Q, v, omega; then q_*, qdot_*,
    contact parameters."""
    names = man["state"]
    spatial = man["space"] == 3
    pos = ["x", "y", "z"] if spatial else ["x", "y"]
    ori = ["qw", "qx", "qy", "qz"] if spatial else ["theta"]
    vel = ["xdot", "ydot", "zdot"] if spatial else ["xdot", "ydot"]
    ang = ["wx", "wy", "wz"] if spatial else ["thetadot"]
    q = [n for n in names if n.startswith("q_")]
    qd = [n for n in names if n.startswith("qdot_")]
    if spatial:
        xo = [n for n in names if n.startswith(("u_o_", "v_o_"))]
        xf = [n for n in names if n.startswith(("u_f_", "v_f_"))]
    else:
        xo = [n for n in names if n.startswith("xi_o_")]
        xf = [n for n in names if n.startswith("xi_f_")]
    return {"position": pos, "orientation": ori, "velocity": vel, "angular_velocity": ang, "q": q, "qdot": qd,
            "xi_o": xo, "xi_f": xf}


@pytest.mark.parametrize("name", HANDS)
def test_layout_agrees_with_the_state_names_and_the_header(name):
    man, header = committed(name)
    lay = Layout.from_manifest(man)
    assert lay.nstate == man["nstate"] == len(man["state"]) and lay.nref == man["nref"] == len(man["ref"])
    for seg, names in expected_segments(man).items():
        s = lay.state[seg]
        assert man["state"][s] == names, seg
    assert len(man["state"][lay.state["q"]]) == man["nq"]
    assert lay.ref["pose_d"].stop - lay.ref["pose_d"].start == (3 if man["space"] == 2 else 7)
    assert man["ref"][lay.ref["accel_d"]][0] in ("xddot_d",)
    assert man["layout"] == lay.to_json()
    macros = dict(re.findall(rf"#define {name.upper()}_(\w+)\s+(\d+)\s+/\*", header))
    for suffix, value, _ in lay.macros():
        assert int(macros[suffix]) == value, suffix
    # output sizes against the functions' declared output sizes in model.json
    f = man["functions"]
    z = lay.sizes()
    assert f["forward_dynamics"]["outputs"][0]["size"] == z["acc"]
    assert f["forward_dynamics"]["outputs"][1]["size"] == z["fc"]
    assert f["contact_rates"]["outputs"][0]["size"] == z["xi_dot"]
    assert f["grasp_map"]["outputs"][0]["shape"] == [z["g_rows"], z["g_cols"]]
    assert f["hand_jacobian"]["outputs"][0]["shape"] == [z["jbar_rows"], man["nq"]]
    assert f["contact_frames"]["outputs"][0]["size"] == z["frames"]
    assert f["constraint_residual"]["outputs"][0]["size"] == z["residual"]


def test_finger_variables_name_the_hold_keys():
    lay = Layout.of(3, [3, 3])
    v = lay.finger_variables(1)
    assert list(v) == ["u_o", "v_o", "u_f", "v_f", "q1", "q2", "q3"]
    assert v["u_o"] == lay.state["xi_o"].start + 2 and v["q1"] == lay.state["q"].start + 3
    assert Layout.of(2, [2, 2]).finger_variables(0) == {"xi_o": 14, "xi_f": 16, "q1": 6, "q2": 7}
    with pytest.raises(ValueError):
        Layout.of(4, [3])
