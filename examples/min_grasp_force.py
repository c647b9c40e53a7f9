"""Smallest constant grasp force that keeps every contact inside its friction cone.

A user's optimisation on rollgen's CasADi Functions (casadi.nlpsol with IPOPT):

    minimise   grasp_force
    subject to mu f_n,i(t_k) - |f_t,i(t_k)| >= 0   for every contact i and sample t_k,

where f_c(t_k) is what the plant's forward dynamics gives under the control law with that grasp
force.  The internal force does not change the motion (the closed loop is exactly
Eddot + Kv Edot + Kp E = 0 and the fingers follow by the rolling constraints), so the motion is
simulated once and the contact forces are affine in the grasp force -- but the optimisation
below does not rely on that: it evaluates the full control law and dynamics symbolically.

    python examples/min_grasp_force.py [HAND]      # HAND: two_finger_ellipse | three_finger_rail
"""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca
import numpy as np

import rollgen

ROOT = Path(__file__).resolve().parent.parent


def motion_samples(hand: str, samples: int = 400):
    """States and references along the spec's motion (simulated once on the compiled C)."""
    h = rollgen.derive(rollgen.load(ROOT / "specs" / f"{hand}.yaml"))
    traj, _ = rollgen.simulate(h)
    idx = np.linspace(0, len(traj.t) - 1, samples).astype(int)
    return h.man, h.params, traj.state[idx], traj.ref[idx]


def min_grasp_force(hand: str = "two_finger_ellipse", samples: int = 400, margin: float = 0.0) -> dict:
    man, params, X, R = motion_samples(hand, samples)
    fns = rollgen.casadi_functions(ROOT / "generated" / hand)
    nc, mu = man["nc"], man["mu"]
    gf_index = [p["name"] for p in man["params"]].index("grasp_force")

    x = ca.MX.sym("x", man["nstate"])
    ref = ca.MX.sym("ref", 9)
    gf = ca.MX.sym("gf")
    p = ca.vertcat(*[gf if k == gf_index else params[k] for k in range(len(params))])
    tau = fns["control"](x, ref, p)
    _, fc = fns["forward_dynamics"](x, tau, p)
    frames = ca.reshape(fns["contact_frames"](x, p), 4, nc)
    cons = []
    for i in range(nc):
        f = fc[2 * i:2 * i + 2]
        n = frames[2:4, i]
        fn = ca.dot(f, n)
        ft = f[0] * (-n[1]) + f[1] * n[0]
        cons += [(mu - margin) * fn - ft, (mu - margin) * fn + ft]
    cone = ca.Function("cone", [x, ref, gf], [ca.vertcat(*cons)])
    g = cone.map(samples)(X.T, R.T, ca.repmat(gf, 1, samples))
    solver = ca.nlpsol("min_gf", "ipopt", {"x": gf, "f": gf, "g": ca.vec(g)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10})
    sol = solver(x0=2.0, lbx=0.0, lbg=0.0)
    return {"hand": hand, "grasp_force": float(sol["x"]), "status": solver.stats()["return_status"],
            "samples": samples, "spec_grasp_force": float(params[gf_index])}


if __name__ == "__main__":
    hands = sys.argv[1:] or ["two_finger_ellipse", "three_finger_rail"]
    for h in hands:
        r = min_grasp_force(h)
        print(f"{h}: smallest grasp force keeping every contact in its cone: {r['grasp_force']:.6f} "
              f"({r['status']}; the spec uses {r['spec_grasp_force']:g})")
