"""``rollgen reproduce``: the memo's Section 5 experiments (Figures 5.1-5.4) -- both example
hands with f_N = 0, with the heuristic grasping force and with the optimal internal force --
and the same experiment on the spatial example hands, with pictures and a report."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from . import pipeline
from .errors import RollgenError
from .runtime.plot import write_pictures
from .runtime.simulate import Limits, describe_stop, write_outputs

HANDS = ["two_finger_ellipse", "three_finger_rail"]
SPATIAL_HANDS = ["three_finger_ball", "three_finger_ellipsoid"]
MODES = {"none": "f_N = 0", "heuristic": "heuristic grasp force", "optimal": "optimal internal force"}
# the memo's figure of each run (ERRATA E5: its second run of example 2 is Figure 5.4)
FIGURES = {("two_finger_ellipse", "none"): "memo Figure 5.1", ("two_finger_ellipse", "heuristic"): "memo Figure 5.2",
           ("three_finger_rail", "none"): "memo Figure 5.3", ("three_finger_rail", "heuristic"): "memo Figure 5.4"}


def label(hand: str, mode: str) -> str:
    return f"{MODES[mode]} ({FIGURES.get((hand, mode), 'beyond the memo')})"


def run_one(spec_path: Path, mode: str, out: Path, gif: bool = True) -> dict:
    hand = pipeline.prepare(str(spec_path), internal_force=mode)
    man, params = hand.man, hand.params
    traj, summary = pipeline.run_closed_loop(hand, params, hand.x0, man["duration"], 1e-3, Limits())
    if summary["stop"]:
        raise RollgenError(f"{man['name']} ({mode}): the simulation {describe_stop(summary['stop'])}")
    summary["internal_force"] = mode
    out.mkdir(parents=True, exist_ok=True)
    write_outputs(out, traj, man, summary)
    write_pictures(out, pipeline.drawing_for(hand.model), traj, man, params, f"{man['name']}: {label(man['name'], mode)}",
                   gif=gif)
    return summary


def _fmt(v: float) -> str:
    return "∞" if not np.isfinite(v) else f"{v:.3f}"


def reproduce(out: Path, specs: Path, progress: bool = True, gif: bool = True) -> dict:
    results: dict = {}
    runs = [(h, m) for h in HANDS for m in MODES] + [(h, m) for h in SPATIAL_HANDS for m in MODES]
    for hand, mode in runs:
        spec = specs / f"{hand}.yaml"
        if not spec.exists():
            raise RollgenError(f"{spec}: no such spec (reproduce needs the shipped example hands)")
        if progress:
            print(f"  {hand}: {mode} ...", file=sys.stderr, flush=True)
        results[(hand, mode)] = run_one(spec, mode, out / hand / mode, gif=gif)
    lines = ["# The memo's Section 5, reproduced", "",
             "Cole, Hauser & Sastry simulate two hands with the control law (4.12) and all rolling constraints",
             "enforced, once with f_N = 0 (the contact forces stray outside the friction cones, Figures 5.1 and",
             "5.3) and once with the heuristic grasping force (they stay inside, Figures 5.2 and 5.4). rollgen",
             "runs both on its generated C (RK4, 1 ms, 4π s) and adds the optimal internal force: the least",
             "|f_N| in N(G) with f_n ≥ f_min and |f_t| ≤ (μ − μ_margin) f_n at every contact.", ""]
    for hand in HANDS:
        lines += _hand_section(results, hand, list(MODES), gif, spatial=False)
    lines += ["# The same experiment in space", "",
              "The spatial example hands (docs/interface.md §7.4) follow their 2π s motion under gravity with",
              "f_N = 0, with the heuristic grasp force and with the optimal internal force (there a second-order",
              "cone program: |f_t| ≤ (μ − μ_margin) f_n is a circular cone). Without a grasp force the fingers",
              "would have to carry the weight by friction alone: every contact leaves its cone.", ""]
    for hand in SPATIAL_HANDS:
        lines += _hand_section(results, hand, list(MODES), gif, spatial=True)
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return results


def _hand_section(results: dict, hand: str, modes: list[str], gif: bool, spatial: bool) -> list[str]:
    names = results[(hand, modes[0])]["contacts"]
    err = ("max position error (m) | max orientation error (rad)" if spatial else "max tracking error")
    lines = [f"## {hand}", "",
             "| internal force | worst friction ratio (" + ", ".join(names) + ") | outside the cone | "
             f"peak \\|f_N\\| | mean \\|f_N\\| | min f_n | {err} |",
             "|---|---|---|---|---|---|" + ("---|---|" if spatial else "---|")]
    for mode in modes:
        s = results[(hand, mode)]
        errs = (f"{s['max_position_error_m']:.3e} | {s['max_orientation_error_rad']:.3e}" if spatial
                else f"{s['max_tracking_error']:.3e}")
        lines.append(f"| {label(hand, mode)} | " + ", ".join(_fmt(r) for r in s["worst_friction_ratio"]) +
                     f" | {100 * s['fraction_outside_cone']:.1f} % | {s['max_internal_force']:.3f} | "
                     f"{s['mean_internal_force']:.3f} | {s['min_normal_force']:.3f} | {errs} |")
    lines.append("")
    for mode in modes:
        lines += [f"### {label(hand, mode)}", "", f"![frames]({hand}/{mode}/frames.png)", "",
                  f"![friction ratios]({hand}/{mode}/friction.png)", ""]
        if gif:
            lines += [f"Animation: [{hand}/{mode}/animation.gif]({hand}/{mode}/animation.gif)", ""]
    lines += [f"Tracking (identical in every mode: the internal force does not move the object): "
              f"![tracking]({hand}/none/tracking.png)", ""]
    return lines
