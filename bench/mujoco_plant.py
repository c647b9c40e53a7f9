"""The MuJoCo plant's numbers for the README (not a test; issue 13).

    python bench/mujoco_plant.py [--hands a,b] [--steps N] [--json FILE]

For each memo hand, in one run:
- wall time per simulated second of the closed loop at 1 kHz on MuJoCo (the whole loop: state
  read-out, contact estimation, the generated C controller, MuJoCo's steps), and of MuJoCo's
  stepping alone within it, next to rollgen's ideal simulation (C harness, RK4 at 1 ms) of the
  same motion;
- the smallest grasp force (heuristic) and the smallest mu_margin (optimal) that keep the grasp
  over the whole desired motion when the plant's mu is 20 % below the controller's: a scan up
  to the first value that holds, then ``--steps`` halvings below it."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rollgen import pipeline  # noqa: E402
from rollgen.reproduce_mujoco import outcome  # noqa: E402
from rollgen.runtime.mujoco_plant import LoopOptions  # noqa: E402
from rollgen.runtime.simulate import Limits  # noqa: E402

HANDS = ["two_finger_ellipse", "three_finger_rail"]
LESS_FRICTION = ["mu=-20%"]


def holds(hand, name: str, value: float, duration: float) -> tuple[bool, str]:
    params = hand.params.copy()
    params[[p["name"] for p in hand.man["params"]].index(name)] = value
    res = pipeline.run_on_mujoco(hand, params, hand.x0, duration, LoopOptions(), LESS_FRICTION, compare=False)
    return outcome(res.summary)


def smallest(hand, name: str, lo: float, hi: float, steps: int, duration: float, grid: int = 8) -> dict:
    """The smallest value of runtime parameter ``name`` in [lo, hi] that keeps the grasp: a scan
    of ``grid`` + 1 values from ``lo`` up to the first that holds (the grasp need not hold for
    every larger value: a large mu_margin leaves no feasible internal force), then ``steps``
    halvings between it and the value below it."""
    tried = []
    below, why = None, None
    for v in np.linspace(lo, hi, grid + 1):
        ok, text = holds(hand, name, float(v), duration)
        tried.append([float(v), text])
        if ok:
            break
        below, why = float(v), text
    else:
        return {"parameter": name, "found": False, "tried": tried}
    above = float(v)
    if below is None:
        return {"parameter": name, "found": True, "value": above, "bracket": [above, above], "tried": tried}
    for _ in range(steps):
        mid = 0.5 * (below + above)
        ok, text = holds(hand, name, mid, duration)
        if ok:
            above = mid
        else:
            below, why = mid, text
    return {"parameter": name, "found": True, "value": above, "bracket": [below, above], "just_below": why,
            "tried": tried}


def timing(hand, duration: float) -> dict:
    t0 = time.perf_counter()
    pipeline.run_closed_loop(hand, hand.params, hand.x0, duration, 1e-3, Limits(), reach=False)
    ideal = time.perf_counter() - t0
    res = pipeline.run_on_mujoco(hand, hand.params, hand.x0, duration, LoopOptions(), compare=False)
    s = res.summary
    return {"duration_s": duration, "mujoco_loop_s_per_s": s["wall_time_per_simulated_second"],
            "mujoco_steps_s_per_s": s["mujoco_time_per_simulated_second"], "ideal_s_per_s": ideal / duration,
            "grasp": outcome(s)[1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hands", default=",".join(HANDS))
    ap.add_argument("--steps", type=int, default=7, help="bisection halvings (default 7)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out = {}
    for name in args.hands.split(","):
        spec = str(ROOT / "specs" / f"{name}.yaml")
        heuristic = pipeline.prepare(spec, internal_force="heuristic")
        optimal = pipeline.prepare(spec, internal_force="optimal")
        T = heuristic.man["duration"]
        mu = heuristic.man["mu"]
        r = {"timing_1khz": timing(heuristic, T)}
        print(name, "timing", r["timing_1khz"], flush=True)
        g0 = float(heuristic.params[[p["name"] for p in heuristic.man["params"]].index("grasp_force")])
        r["heuristic_min_grasp_force_mu-20%"] = smallest(heuristic, "grasp_force", 0.0, g0, args.steps, T)
        print(name, r["heuristic_min_grasp_force_mu-20%"], flush=True)
        r["optimal_min_mu_margin_mu-20%"] = smallest(optimal, "mu_margin", 0.0, 0.8 * mu, args.steps, T)
        print(name, r["optimal_min_mu_margin_mu-20%"], flush=True)
        out[name] = r
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
