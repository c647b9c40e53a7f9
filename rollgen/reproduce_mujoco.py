"""``rollgen reproduce --plant mujoco``: the memo's Section 5 on MuJoCo's contact physics.

Both memo hands run their desired motion with f_N = 0, the heuristic grasp force and the
optimal internal force, the generated C controller at 1 kHz on the MuJoCo model ``rollgen mjcf``
writes (``runtime/mujoco_plant.py``), and each grasping run is repeated on a plant that differs
from the controller: a friction coefficient 20 % below the controller's, an object 20 % heavier,
and a control rate of 250 Hz.  The spatial example hands run the nominal case.  The report
states for every run whether the grasp held (no contact lost, no contact slipping more than
1 % of the hand's size), and the finding in plain words."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from . import pipeline
from .errors import RollgenError
from .reproduce import FIGURES, HANDS, MODES, SPATIAL_HANDS
from .runtime import mujoco_plant, sampled


@dataclass(frozen=True)
class Case:
    key: str
    title: str
    plant: tuple[str, ...] = ()  # --plant-param items
    rate: float = 1000.0


NOMINAL = Case("nominal", "the spec's plant, 1 kHz")
ROBUSTNESS = [Case("mu-20", "plant μ −20 %", ("mu=-20%",)),
              Case("mass+20", "object mass +20 %", ("object.mass=+20%",)),
              Case("rate250", "control at 250 Hz", rate=250.0)]


def outcome(s: dict) -> tuple[bool, str]:
    """(held, one phrase) of a run's summary."""
    if s["stop"]:
        st = s["stop"]
        who = f" ({st['finger']})" if "finger" in st else ""
        return False, f"{st['limit']}{who} at t = {st['t']:.3g} s"
    if s["first_slip"]:
        f = s["first_slip"]
        return False, f"slipped ({f['contact']}) at t = {f['t']:.3g} s"
    return True, "held"


def run_case(hand: pipeline.Hand, case: Case, duration: float, out: Path, gif: bool, pictures: bool) -> dict:
    res = pipeline.run_on_mujoco(hand, hand.params, hand.x0, duration,
                                 sampled.LoopOptions(control_rate=case.rate), list(case.plant))
    out.mkdir(parents=True, exist_ok=True)
    mujoco_plant.write_outputs(out, res.run, hand.man, res.summary, res.xml)
    if pictures:
        mujoco_plant.write_pictures(out, pipeline.drawing_for(hand.model), res.run, hand.man, hand.params, res.summary,
                                    f"{hand.man['name']} on MuJoCo: {MODES[hand.model.internal_force]}, {case.title}",
                                    gif=gif)
    return res.summary


def reproduce_mujoco(out: Path, specs: Path, progress: bool = True, gif: bool = True,
                     duration: float | None = None, hands=tuple(HANDS), spatial_hands=tuple(SPATIAL_HANDS),
                     cases=tuple(ROBUSTNESS)) -> dict:
    """Every run of the report (``hands`` with the robustness ``cases``, ``spatial_hands``
    nominal), written to ``out``; returns {(hand, mode, case): summary}."""
    mujoco_plant.import_mujoco()
    results: dict = {}
    plan = [(h, m, NOMINAL) for h in hands for m in MODES]
    plan += [(h, m, c) for h in hands for m in ("heuristic", "optimal") for c in cases]
    plan += [(h, m, NOMINAL) for h in spatial_hands for m in MODES]
    prepared: dict = {}
    for name, mode, case in plan:
        spec = specs / f"{name}.yaml"
        if not spec.exists():
            raise RollgenError(f"{spec}: no such spec (reproduce needs the shipped example hands)")
        if (name, mode) not in prepared:
            prepared[(name, mode)] = pipeline.prepare(str(spec), internal_force=mode)
        hand = prepared[(name, mode)]
        if progress:
            print(f"  {name} on MuJoCo: {mode}, {case.title} ...", file=sys.stderr, flush=True)
        T = hand.man["duration"] if duration is None else duration
        results[(name, mode, case.key)] = run_case(hand, case, T, out / name / mode / case.key, gif,
                                                   pictures=case is NOMINAL)
    (out / "report.md").write_text("\n".join(report(results, hands, spatial_hands, cases)) + "\n")
    return results


def _e(v) -> str:
    return "—" if v is None else f"{v:.2e}"


def report(results: dict, hands, spatial_hands, cases=tuple(ROBUSTNESS)) -> list[str]:
    lines = ["# The memo's Section 5 on MuJoCo", "",
             "rollgen's own simulator enforces rolling exactly, so its contacts can neither slip nor separate.",
             "Here the generated C controller runs at 1 kHz (torques held over each period) on MuJoCo's",
             "soft-contact dynamics of the same hand (`rollgen mjcf`: elliptic cones, condim 3, the spec's",
             "masses and inertias), reading MuJoCo's state every period and estimating the contact",
             "coordinates from the contact constraints. A run has **held** the grasp when no contact",
             f"separated by more than {mujoco_plant.LOSS_GAP:g} hand sizes and none slipped more than "
             f"{mujoco_plant.SLIP_LIMIT:g} hand sizes.", ""]
    for name in hands:
        lines += _nominal_table(results, name)
    lines += ["## Robustness: a plant that differs from the controller", "",
              "| hand | internal force | " + " | ".join([NOMINAL.title] + [c.title for c in cases]) + " |",
              "|---|---|" + "---|" * (1 + len(cases))]
    for name in hands:
        for mode in ("heuristic", "optimal"):
            cells = []
            for case in [NOMINAL, *cases]:
                s = results[(name, mode, case.key)]
                held, text = outcome(s)
                dev = s["max_deviation_from_ideal_m"]
                cells.append(f"{text}, deviation {_e(dev)} m" if held else f"**{text}**")
            lines.append(f"| {name} | {MODES[mode]} | " + " | ".join(cells) + " |")
    lines += ["", "(deviation: the largest distance of the object's centre from rollgen's ideal trajectory; "
              "for a changed plant the ideal is still the controller's model)", ""]
    lines += ["## Finding", ""] + finding(results, hands, cases) + [""]
    if spatial_hands:
        lines += ["## The spatial example hands (nominal plant, 1 kHz)", ""]
    for name in spatial_hands:
        lines += _nominal_table(results, name, level="###")
    return lines


def _nominal_table(results: dict, name: str, level: str = "##") -> list[str]:
    first = results[(name, "none", "nominal")]
    names = first["contacts"]
    lines = [f"{level} {name}", "",
             "| internal force | grasp | deviation from ideal (m, rad) | max slip speed (m/s) | net slip (m) | "
             "in contact | first separation (s) | MuJoCo friction ratio | realised vs commanded force |",
             "|---|---|---|---|---|---|---|---|---|"]
    for mode in MODES:
        s = results[(name, mode, "nominal")]
        held, text = outcome(s)
        fig = FIGURES.get((name, mode))
        lines.append(
            f"| {MODES[mode]}{f' ({fig})' if fig else ''} | {'held' if held else '**' + text + '**'} | "
            f"{_e(s['max_deviation_from_ideal_m'])}, {_e(s['max_orientation_deviation_from_ideal_rad'])} | "
            + ", ".join(f"{v:.2g}" for v in s["max_slip_velocity_m_s"]) + " | "
            + ", ".join(f"{v:.2g}" for v in s["net_slip_m"]) + " | "
            + ", ".join(f"{100 * v:.0f} %" for v in s["fraction_in_contact"]) + " | "
            + ", ".join("—" if v is None else f"{v:.3g}" for v in s["first_separation_s"]) + " | "
            + ", ".join(f"{v:.2f}" for v in s["worst_friction_ratio_mujoco"]) + " | "
            f"{s['mean_contact_force_error_relative']:.1e} mean |")
    lines += ["", f"Contacts: {', '.join(names)}. Pictures: `{name}/MODE/nominal/` (frames.png, slip.png, "
              "friction.png, forces.png, tracking.png).", ""]
    return lines


def finding(results: dict, hands, cases=tuple(ROBUSTNESS)) -> list[str]:
    """The outcome in words, from the numbers (whatever they are)."""
    out = []
    for name in hands:
        none = results[(name, "none", "nominal")]
        held, text = outcome(none)
        seps = [t for t in none["first_separation_s"] if t is not None]
        if held:
            out.append(f"- {name}, f_N = 0: the grasp held on MuJoCo (the memo's claim that it fails is not "
                       "borne out here).")
        else:
            first = f" (first separation at {1000 * min(seps):.0f} ms)" if seps else ""
            out.append(f"- {name}, f_N = 0: the grasp failed — {text}{first} — as the memo's Figures predict from "
                       "the forces leaving the cones.")
        for mode in ("heuristic", "optimal"):
            failed = [c.title for c in [NOMINAL, *cases] if not outcome(results[(name, mode, c.key)])[0]]
            if not failed:
                out.append(f"- {name}, {MODES[mode]}: held on the nominal plant and under every perturbation.")
            else:
                out.append(f"- {name}, {MODES[mode]}: lost the grasp with " + ", ".join(failed) + ".")
    if not any(c.key == "mu-20" for c in cases):
        return out
    opt_mu = [n for n in hands if not outcome(results[(n, "optimal", "mu-20")])[0]]
    heu_mu = [n for n in hands if outcome(results[(n, "heuristic", "mu-20")])[0]]
    if opt_mu and heu_mu:
        out.append("- The optimal internal force puts a contact on the edge of the tightened cone "
                   "(μ − μ_margin); when the plant's μ is 20 % below the controller's that edge lies outside the "
                   "real cone and the contact slips, while the heuristic's larger squeeze keeps every contact "
                   "inside. The optimal force needs μ_margin to cover the uncertainty in μ.")
    return out
