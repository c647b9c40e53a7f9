"""NAME_estimate (issue 14): the state from measured joint angles and rates, in the generated C.

* ``NAME_constraint_jacobian`` against central differences of ``NAME_constraint_residual``
  (1e-6 relative) -- the derivative the Gauss-Newton steps use.
* From exact encoders along rollgen's ideal closed loop (2 s at 1 ms, each sample estimated from
  the previous estimate, not from the truth): pose, contact coordinates and twist within 1e-6
  (rad, m, per second) of the simulated state, for both memo hands (two fingers leave the object
  one freedom the prediction fixes; the rail's three normals nearly meet at the start).
* With 14-bit encoders (joint angles rounded to 2^-14 of a turn, prismatic positions to 2^-14 of
  the hand's size) the pose error stays within 50 quanta times the hand's size.
* The float build agrees with the double one; a non-finite input gives status 1 and fingers that
  are not on the object give ESTIMATE_NOT_CONVERGED.
"""

from __future__ import annotations

import numpy as np
import pytest

from rollgen import pipeline
from rollgen.layout import Layout
from rollgen.runtime.build import CFunctions, build_shared
from rollgen.runtime.sampled import quantize
from rollgen.runtime.simulate import Limits
from conftest import SPECS

_cache: dict = {}


def prepared(name: str):
    if name not in _cache:
        hand = pipeline.prepare(str(SPECS[name]), internal_force="heuristic")
        traj, _ = pipeline.run_closed_loop(hand, hand.params, hand.x0, 2.0, 1e-3, Limits(), reach=False)
        _cache[name] = (hand, traj)
    return _cache[name]


def run_estimates(c, hand, traj, bits=None, size=1.0, step=1):
    lay = Layout.from_manifest(hand.man)
    kinds = [k for f in hand.man["fingers"] for k in f["joints"]]
    est = traj.state[0].copy()
    errs, statuses = [], []
    dt = traj.t[1] - traj.t[0]
    for k in range(step, len(traj.t), step):
        x = traj.state[k]
        q = quantize(x[lay.state["q"]], kinds, bits, size)
        st, (out,) = c.call("estimate", q, x[lay.state["qdot"]], None, est, dt * step, hand.params)
        statuses.append(st)
        est = np.asarray(out, float)
        errs.append(np.abs(est - x))
    return np.array(errs), statuses, lay


@pytest.mark.parametrize("name", list(SPECS))
def test_constraint_jacobian_against_finite_differences(name):
    hand, _ = prepared(name)
    lay = Layout.from_manifest(hand.man)
    unknowns = [*range(lay.state["pose"].start, lay.state["pose"].stop),
                *range(lay.state["xi"].start, lay.state["xi"].stop)]
    for x in pipeline.random_states_for(hand.model, 5, seed=11):
        J = np.asarray(hand.c.constraint_jacobian(x, hand.params)).reshape(4 * lay.nc, len(unknowns))
        h = 1e-6
        for j, u in enumerate(unknowns):
            xp, xm = x.copy(), x.copy()
            xp[u] += h
            xm[u] -= h
            fd = (np.asarray(hand.c.constraint_residual(xp, hand.params)) -
                  np.asarray(hand.c.constraint_residual(xm, hand.params))) / (2 * h)
            assert np.abs(J[:, j] - fd).max() <= 1e-6 * max(1.0, np.abs(fd).max()), (name, j)


@pytest.mark.parametrize("name", list(SPECS))
def test_estimate_from_exact_encoders(name):
    hand, traj = prepared(name)
    errs, statuses, lay = run_estimates(hand.c, hand, traj)
    assert set(statuses) == {0}
    assert errs[:, lay.state["pose"]].max() <= 1e-6
    assert errs[:, lay.state["xi"]].max() <= 1e-6
    assert errs[:, lay.state["twist"]].max() <= 1e-6
    # q and qdot are passed through as measured
    assert errs[:, lay.state["q"]].max() == 0 and errs[:, lay.state["qdot"]].max() == 0


def test_estimate_with_14_bit_encoders():
    hand, traj = prepared("two_finger_ellipse")
    from rollgen.runtime.assemble import hand_size

    size = hand_size(hand.man, hand.c.grasp_map, hand.x0, hand.params)
    errs, statuses, lay = run_estimates(hand.c, hand, traj, bits=14, size=size)
    assert set(statuses) == {0}
    quantum = 2 * np.pi / 2 ** 14
    assert errs[:, lay.state["position"]].max() <= 50 * quantum * size
    assert errs[:, lay.state["orientation"]].max() <= 50 * quantum


def test_estimate_float_build_agrees_with_double():
    hand, traj = prepared("two_finger_ellipse")
    from rollgen.pipeline import c_files

    cf = CFunctions(build_shared(c_files(hand.model, "float")), hand.man, real="float")
    errs_d, _, lay = run_estimates(hand.c, hand, traj, step=10)
    errs_f, statuses, _ = run_estimates(cf, hand, traj, step=10)
    assert set(statuses) <= {0}
    assert errs_f[:, lay.state["pose"]].max() <= 1e-4


def test_estimate_statuses():
    hand, traj = prepared("two_finger_ellipse")
    man = hand.man
    lay = Layout.from_manifest(man)
    x = traj.state[10]
    q = x[lay.state["q"]].copy()
    bad = q.copy()
    bad[0] = np.nan
    st, _ = hand.c.call("estimate", bad, x[lay.state["qdot"]], None, traj.state[9], 1e-3, hand.params)
    assert st == man["status"]["NONFINITE_INPUT"]["code"]
    off = q.copy()
    off[0] += 0.3  # the left finger swings away from the object
    st, _ = hand.c.call("estimate", off, x[lay.state["qdot"]], None, traj.state[9], 1e-3, hand.params)
    assert st == man["status"]["ESTIMATE_NOT_CONVERGED"]["code"]
