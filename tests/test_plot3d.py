"""Pictures of spatial hands (rollgen.runtime.plot3d, rollgen.emit.drawing): the five files of
``simulate --plot`` are written and are images, and the drawn geometry is the simulated one --
each fingertip surface touches the object at the contact point of the generated C's
``contact_frames``, the sticks end at the fingertip frame and have the spec's link lengths."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from rollgen import pipeline
from rollgen.layout import Layout
from rollgen.runtime.assemble import hand_size
from rollgen.runtime.plot import write_pictures
from rollgen.runtime.plot3d import Drawing3D, cone_rays
from rollgen.runtime.quaternion import rotation as rotation_from_quaternion
from rollgen.runtime.simulate import Limits

from conftest import SPATIAL_SPECS

# three_finger_ball.yaml: proximal and distal link lengths, finger bases at R_base (cos a_i, sin a_i, 0)
L_PROX, L_DIST, R_BASE = 0.06, 0.05, 0.08
A = [np.pi / 2 + 2 * np.pi * i / 3 for i in range(3)]


@pytest.fixture(scope="module")
def ball():
    hand = pipeline.prepare(str(SPATIAL_SPECS["three_finger_ball"]))
    traj, summary = pipeline.run_closed_loop(hand, hand.params, hand.x0, 0.5, 2e-3, Limits())
    assert summary["stop"] is None and len(traj.t) == 251
    return hand, traj, pipeline.drawing_for(hand.model)


def test_the_five_pictures_are_written(ball, tmp_path):
    hand, traj, drawing = ball
    assert isinstance(drawing, Drawing3D)
    names = write_pictures(tmp_path, drawing, traj, hand.man, hand.params, "three_finger_ball")
    assert sorted(names) == sorted(["frames.png", "animation.gif", "tracking.png", "friction.png", "forces.png"])
    for name in names:
        path = tmp_path / name
        assert path.stat().st_size > 10_000, name  # not an empty canvas
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            w, h = im.size
            assert 300 <= w <= 2500 and 200 <= h <= 2000, (name, im.size)
            if name == "animation.gif":
                assert im.n_frames >= 20
                assert path.stat().st_size < 3_000_000
            else:
                # something is drawn: a good share of the pixels is not background white
                rgb = np.asarray(im.convert("RGB"), float)
                assert np.mean(np.any(rgb < 200, axis=2)) > 0.01, name
    with Image.open(tmp_path / "frames.png") as im:  # the snapshots carry colour (fingers, forces)
        rgb = np.asarray(im.convert("RGB"), float)
        assert np.mean(np.ptp(rgb, axis=2) > 60) > 0.002


def test_drawn_fingertips_touch_the_object_at_the_contact_points(ball):
    """tip origin + R_tip c_f(xi_f) = p + R(Q) c_o(xi_o) = the C's contact point, to 1e-9 of the
    hand's size, at the assembled grasp and along the run; the sticks start at the finger base,
    end at the tip frame origin and have the spec's link lengths."""
    hand, traj, drawing = ball
    lay = Layout.from_manifest(hand.man)
    p = hand.params
    size = hand_size(hand.man, hand.c.grasp_map, hand.x0, p)  # object centre to the farthest contact (0.035 m)
    assert 0.03 < size < 0.04
    for x in [hand.x0, traj.state[len(traj.t) // 2], traj.state[-1]]:
        frames = hand.c.contact_frames(x, p).reshape(lay.nc, 6)
        chains, tips = drawing.pose(x, p)
        R_o = rotation_from_quaternion(x[lay.state["orientation"]])
        for i in range(lay.nc):
            origin, R_f = tips[i]
            xi_f, xi_o = x[lay.xi_of(i, "f")], x[lay.xi_of(i, "o")]
            c_f = np.asarray(drawing.tip_surfaces[i](xi_f[0], xi_f[1], p), float)
            c_o = np.asarray(drawing.object_surface(xi_o[0], xi_o[1], p), float)
            on_tip = origin + R_f @ c_f
            on_obj = x[lay.state["position"]] + R_o @ c_o
            assert np.linalg.norm(on_tip - frames[i, :3]) <= 1e-9 * size
            assert np.linalg.norm(on_obj - frames[i, :3]) <= 1e-9 * size
            assert np.allclose(R_f.T @ R_f, np.eye(3), atol=1e-12)
            chain = chains[i]
            assert chain.shape[1] == 3
            assert np.linalg.norm(chain[-1] - origin) <= 1e-12 * size
            base = R_BASE * np.array([np.cos(A[i]), np.sin(A[i]), 0.0])
            assert np.linalg.norm(chain[0] - base) <= 1e-12
            assert abs(np.linalg.norm(chain[-2] - chain[-3]) - L_PROX) <= 1e-12
            assert abs(np.linalg.norm(chain[-1] - chain[-2]) - L_DIST) <= 1e-12


def test_friction_cone_rays_make_the_angle_atan_mu_with_the_normal():
    n = np.array([0.3, -0.4, 0.5])
    n /= np.linalg.norm(n)
    pc = np.array([1.0, 2.0, 3.0])
    ends = cone_rays(pc, n, 0.6, 0.2, rays=8)
    d = (ends - pc) / 0.2
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.allclose(np.arccos(d @ n), np.arctan(0.6))
    assert np.allclose(d.mean(axis=0) / np.linalg.norm(d.mean(axis=0)), n)  # spread evenly about n


def test_rotation_from_quaternion():
    half = 0.3
    Q = [np.cos(half), 0.0, 0.0, np.sin(half)]  # 0.6 rad about z
    c, s = np.cos(0.6), np.sin(0.6)
    assert np.allclose(rotation_from_quaternion(Q), [[c, -s, 0], [s, c, 0], [0, 0, 1]])
