"""The controller as firmware runs it, on rollgen's own plant and on MuJoCo: tracking at several
control rates, with a delay, with the plant's object 20 % heavier than the controller's, and on
NAME_estimate's state from 14-bit encoders (not a test; issue 14's README table).

    python bench/sampled_loop.py [--hands a,b] [--plants ideal,mujoco] [--duration T] [--json FILE]

Tracking error: the largest of |p_d - p| (m) and |theta_d - theta| (rad) after t = 2 s (the
memo's motions start with an error that the gains remove in about a second), and at the end."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rollgen import pipeline  # noqa: E402
from rollgen.layout import Layout  # noqa: E402
from rollgen.reproduce_mujoco import outcome  # noqa: E402
from rollgen.runtime.sampled import LoopOptions  # noqa: E402
from rollgen.runtime.simulate import tracking_errors  # noqa: E402

CASES = [("1 kHz", {}, ()), ("500 Hz", {"control_rate": 500.0}, ()), ("100 Hz", {"control_rate": 100.0}, ()),
         ("1 kHz, 1 period delay", {"delay": 1}, ()), ("1 kHz, object mass +20 %", {}, ("object.mass=+20%",)),
         ("1 kHz, estimate, 14-bit encoders", {"estimate": True, "encoder_bits": 14}, ()),
         ("1 kHz, estimate, 14-bit encoders, object pose (1 mm, 1 mrad)",
          {"estimate": True, "encoder_bits": 14, "pose_noise": 1e-3}, ())]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hands", default="two_finger_ellipse,three_finger_rail")
    ap.add_argument("--plants", default="ideal,mujoco")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the spec's)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out = {}
    for name in args.hands.split(","):
        hand = pipeline.prepare(str(ROOT / "specs" / f"{name}.yaml"), internal_force="heuristic")
        T = hand.man["duration"] if args.duration is None else args.duration
        lay = Layout.from_manifest(hand.man)
        rows = {}
        for plant in args.plants.split(","):
            for label, opts, changes in CASES:
                if plant == "mujoco":
                    res = pipeline.run_on_mujoco(hand, hand.params, hand.x0, T, LoopOptions(**opts), list(changes))
                    traj, summary, grasp = res.run, res.summary, outcome(res.summary)[1]
                else:
                    traj, summary = pipeline.run_sampled(hand, hand.params, hand.x0, T, 1e-3, LoopOptions(**opts),
                                                         list(changes), reach=False)
                    grasp = "held" if summary["stop"] is None and summary["first_cone_violation"] is None else "failed"
                err = tracking_errors(traj, lay)
                e = np.maximum(np.max(np.abs(err["position"]), axis=1), np.abs(err["orientation"]))
                late = traj.t >= 2.0
                row = {"grasp": grasp, "max_after_2s": float(np.max(e[late])) if late.any() else None,
                       "final": float(e[-1])}
                if plant == "mujoco":
                    row["deviation_from_ideal_m"] = summary["max_deviation_from_ideal_m"]
                rows[f"{plant}: {label}"] = row
                print(name, plant, label, row, flush=True)
        out[name] = rows
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
