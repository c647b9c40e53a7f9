"""The pipeline in one place: spec -> model -> programs -> assembled state.

Each step is cached by the spec's sha256 within a process (a test session derives each hand
once); nothing is cached across runs."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .errors import RollgenError
from .emit.manifest import manifest
from .emit.program import Program, build_program
from .emit.python import PythonModel
from .model.hand import HandModel, build_model
from .runtime.assemble import assemble
from .spec.load import HandSpec, load_spec_text


@lru_cache(maxsize=16)
def _model(text: str, source: str, internal_force: str | None) -> HandModel:
    return build_model(load_spec_text(text, source), internal_force=internal_force)


@lru_cache(maxsize=64)
def _checked(text: str, source: str) -> str:
    """Validate spec text as ``load_spec`` does (SpecError naming the field), once per process
    for the same text and source (a SpecError is not cached: a bad spec is refused every time);
    the spec's internal-force mode."""
    return load_spec_text(text, source).internal_force


def model_for(spec: HandSpec | str, progress=None, internal_force: str | None = None) -> HandModel:
    """The derived model of a spec object or spec file path (cached by content and mode);
    ``internal_force`` overrides the spec's mode."""
    if isinstance(spec, HandSpec) or getattr(spec, "space", 2) == 3:
        return build_model(spec, progress, internal_force)
    from pathlib import Path

    from .spec.load import read_spec_text

    text = read_spec_text(spec)
    mode = _checked(text, str(Path(spec)))  # clear errors for a missing or bad file before caching
    # keyed by the mode in effect: the spec's own mode asked for by name is the same model
    return _model(text, str(spec), internal_force or mode)


def _cached(model: HandModel, key, make):
    """Per-model memo: derived artefacts live on the model itself (never keyed by id(), which a
    later model may reuse)."""
    if key not in model.cache:
        model.cache[key] = make()
    return model.cache[key]


def programs_for(model: HandModel) -> dict[str, Program]:
    return _cached(model, "programs", lambda: {n: build_program(model, f) for n, f in model.functions.items()})


def python_for(model: HandModel) -> PythonModel:
    return _cached(model, "python", lambda: PythonModel(model))


def curvature_sums(model: HandModel):
    """(state, params) -> kappa_o + kappa_f at every contact, from the model (ERRATA E2)."""
    from .emit.python import quantity_callable

    def make():
        names = [f"kappa_{side}_{f.name}" for side in ("o", "f") for f in model.spec.fingers]
        f = quantity_callable(model, names)
        nc = model.nc

        def ksum(x, p):
            vals = [float(np.ravel(v)[0]) for v in f(x, p)]
            return np.array(vals[:nc]) + np.array(vals[nc:])

        return ksum

    return _cached(model, "kappa_sum", make)


def solver_shape(model: HandModel):
    """The shape of the optimal internal force's cone program (model/conic.py), None without one."""
    from .model import conic

    return conic.graph_shape(model.graph)


def is_spatial(model: HandModel) -> bool:
    return model.layout.dim == 3


def assembled_state(model: HandModel, params=None) -> np.ndarray:
    """The consistent initial state of the spec, assembled with the Python model."""
    pm = python_for(model)
    p = pm.params if params is None else np.asarray(params, float)
    man = manifest(model, programs_for(model))
    return assemble(man, pm.constraint_residual, pm.grasp_map, pm.hand_jacobian, p)


def random_states_for(model: HandModel, n: int, seed: int = 0, params=None) -> list[np.ndarray]:
    """Seeded random consistent states of a model (see runtime.assemble.random_states)."""
    from .runtime.assemble import random_states

    pm = python_for(model)
    p = pm.params if params is None else np.asarray(params, float)
    man = manifest(model, programs_for(model))
    return random_states(man, pm.constraint_residual, pm.grasp_map, pm.hand_jacobian, p, n, seed)


def c_files(model: HandModel, real: str = "double") -> dict[str, str]:
    """{NAME.h, NAME.c, model.json} of the C emitter (cached per model and real type)."""
    from .emit.c import CONFIGS, render_c
    from .emit.manifest import dumps

    def make():
        files = render_c(model, programs_for(model), real)
        files["model.json"] = dumps(manifest(model, programs_for(model), real, CONFIGS[real].singular_tol))
        return files

    return _cached(model, ("c", real), make)


BACKENDS = ("c", "casadi")


def generated_files(model: HandModel, real: str = "double", backends=BACKENDS) -> dict[str, str | bytes]:
    """Everything ``rollgen generate`` writes for one hand, by backend; model.json always."""
    from .emit.c import CONFIGS, render_c
    from .emit.manifest import dumps

    progs = programs_for(model)
    files: dict[str, str | bytes] = {}
    if "c" in backends:
        from .emit.c import render_cmake

        files.update(render_c(model, progs, real))
        files["CMakeLists.txt"] = render_cmake(model, real)
    cas = []
    if "casadi" in backends:
        from .emit.casadi import render_casadi

        cf = render_casadi(model, progs)
        files.update(cf)
        cas = list(cf)
    files["model.json"] = dumps(manifest(model, progs, real, CONFIGS[real].singular_tol, cas))
    return files


def casadi_for(model: HandModel) -> dict:
    """The model's casadi.Functions, built in memory (cached per model)."""
    from .emit.casadi import casadi_functions_of

    return _cached(model, "casadi", lambda: casadi_functions_of(model, programs_for(model)))


def harness_source(model: HandModel) -> str:
    from .emit.templates import environment

    return environment().get_template("runtime/simulate.c.jinja").render(
        name=model.name, NAME=model.name.upper(), dim=model.layout.dim)


def compiled(model: HandModel, real: str = "double", harness: bool = True):
    """(shared library path, CFunctions, manifest) of the model's generated C."""
    import json

    from .runtime.build import CFunctions, build_shared

    files = c_files(model, real)
    sources = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    if harness:
        sources[f"{model.name}_sim.c"] = harness_source(model)
    path = build_shared(sources)
    man = json.loads(files["model.json"])
    return path, CFunctions(path, man, real), man


def drawing_for(model: HandModel, samples: int = 160):
    """Numbers to draw a hand with (runtime.plot.Drawing): body-frame outlines of the object and
    fingertips, and a callable giving each finger's chain points and tip frame at a state.
    Spatial hands: a runtime.plot3d.Drawing3D (rollgen.emit.drawing), cached on the model."""
    if is_spatial(model):
        from .emit.drawing import spatial_drawing

        return _cached(model, "drawing3d", lambda: spatial_drawing(model))
    import sympy

    from .runtime.plot import Drawing

    spec = model.spec
    s = np.linspace(0.0, 2 * np.pi, samples)

    def outline(shape):
        fx = sympy.lambdify(shape.s, shape.x.subs(spec.defaults), "numpy")
        fy = sympy.lambdify(shape.s, shape.y.subs(spec.defaults), "numpy")
        return np.column_stack([np.broadcast_to(fx(s), s.shape), np.broadcast_to(fy(s), s.shape)])

    names = [f.name for f in spec.fingers]
    ev = python_for(model).quantities([f"chain_{n}" for n in names] + [f"tip_frame_{n}" for n in names])
    params = python_for(model).params

    def pose(state):
        vals = ev(state, params)
        return vals[: len(names)], [v.ravel() for v in vals[len(names):]]

    return Drawing(object_outline=outline(spec.object_shape), tip_outlines=[outline(f.tip) for f in spec.fingers],
                   pose=pose, names=names)


@dataclass
class Hand:
    """A spec taken through the pipeline up to running code: the model, its compiled C (with
    the simulation harness), model.json, the default runtime parameters and the assembled
    initial state."""

    spec: HandSpec
    model: HandModel
    lib: object  # path of the shared library
    c: object  # runtime.build.CFunctions
    man: dict
    params: np.ndarray
    x0: np.ndarray


def prepare(spec: HandSpec | str, internal_force: str | None = None, progress=None) -> Hand:
    """Load (if a path), derive, emit, compile and assemble -- what every runtime command needs."""
    from .runtime.assemble import assemble
    from .spec.load import load_spec

    spec_obj = load_spec(spec) if not isinstance(spec, HandSpec) else spec
    model = model_for(spec if isinstance(spec, str) else spec_obj, progress, internal_force)
    lib, c, man = compiled(model)
    params = np.array([p["default"] for p in man["params"]], dtype=float)
    x0 = assemble(man, c.constraint_residual, c.grasp_map, c.hand_jacobian, params)
    check_rolling(model, c, man, x0, params, "at the initial grasp")
    return Hand(spec_obj, model, lib, c, man, params, x0)


def check_rolling(model: HandModel, c, man: dict, x, params, where: str) -> None:
    """Can every contact roll at state x?  Planar: kappa_o + kappa_f > 0 (ERRATA E2), naming the
    finger; spatial: the rolling matrix of ERRATA E7 is invertible (the C's contact_rates)."""
    from .errors import AssemblyError, SingularError
    from .runtime.assemble import check_rolling_contact

    if not is_spatial(model):
        check_rolling_contact(man, curvature_sums(model), x, params, where)
        return
    try:
        c.contact_rates(x, params)
    except SingularError as exc:
        raise AssemblyError(f"{where} the contacts cannot roll: {exc}") from None


def check_motion(hand: Hand, params, x0, duration: float, limits) -> None:
    """Before simulating: is the desired motion reachable (runtime.assemble.check_reachable)?"""
    from .runtime.assemble import check_reachable

    c = hand.c
    check_reachable(hand.man, c.constraint_residual, c.grasp_map, c.hand_jacobian, c.contact_rates, c.reference,
                    params, x0, duration, limits.cond_jbar,
                    kappa_sum=None if is_spatial(hand.model) else curvature_sums(hand.model))


def run_closed_loop(hand: Hand, params, x0, duration: float, dt: float, limits, reach: bool = True, progress=False):
    """The watched closed loop of a prepared hand on its compiled C: the reachability check of
    the desired motion (``check_motion``), then the simulation (``runtime.simulate``) with the
    limits scaled to the hand's size."""
    from .runtime.assemble import hand_size
    from .runtime.simulate import simulate

    size = hand_size(hand.man, hand.c.grasp_map, x0, params)
    if reach:
        check_motion(hand, params, x0, duration, limits)
    traj, summary = simulate(hand.lib, hand.man, x0, params, dt, duration, progress=progress, limits=limits,
                             size=size)
    stop = summary["stop"]
    if (stop and traj.status == hand.man["status"]["DEGENERATE_ROLLING"]["code"] and len(traj.t)
            and not is_spatial(hand.model)):
        ks = curvature_sums(hand.model)(traj.state[-1], params)  # the contact about to stop rolling
        i = int(np.argmin(ks))
        stop.update(finger=hand.man["fingers"][i]["name"], value=float(ks[i]), what="kappa_o + kappa_f just before")
    return traj, summary


def plant_spec_of(hand: Hand, plant_items: list[str] | None):
    """The plant's spec: the hand's, or the hand's changed by ``--plant-param`` items
    (``spec.plant``).  Returns (spec, {changed key: value})."""
    if not plant_items:
        return hand.spec, {}
    from pathlib import Path

    from .spec.plant import load_plant_spec

    text = Path(hand.spec.source).read_text(encoding="utf-8")
    return load_plant_spec(text, hand.spec.source, plant_items)


def plant_of(hand: Hand, plant_items: list[str] | None):
    """The plant a sampled loop runs on: the hand itself, or the changed spec (``plant_spec_of``)
    taken through the pipeline (derived, compiled, assembled) -- the plant's own model.
    Returns (plant Hand, {changed key: value})."""
    if not plant_items:
        return hand, {}
    spec, changed = plant_spec_of(hand, plant_items)
    return prepare(spec, hand.model.internal_force), changed


def plant_params_for(hand: Hand, plant: Hand, params) -> np.ndarray:
    """The plant's runtime parameters: those the plant's spec changed (its default differs from
    the controller's spec's) at the plant's value, the others at the controller's ``params``."""
    ctrl = {q["name"]: float(v) for q, v in zip(hand.man["params"], params)}
    base = {q["name"]: float(q["default"]) for q in hand.man["params"]}
    out = []
    for q in plant.man["params"]:
        name, value = q["name"], float(q["default"])
        out.append(ctrl[name] if name in ctrl and base[name] == value else value)
    return np.array(out, dtype=float)


def run_sampled(hand: Hand, params, x0, duration: float, dt: float, options, plant_items: list[str] | None = None,
                limits=None, reach: bool = True, progress: bool = False):
    """The sampled loop on rollgen's own plant (``runtime.sampled``): the hand's generated C
    controller every 1 / ``options.control_rate`` s, the plant -- the spec, or the spec changed by
    ``plant_items`` -- integrated at ``dt`` under the held torques.  Returns (Trajectory, summary)
    as ``run_closed_loop``, one sample per control period, the summary with the loop's settings
    (``loop``) and the estimate's error (``estimate``)."""
    from .runtime import sampled
    from .runtime.assemble import hand_size
    from .runtime.simulate import Limits, summarize

    limits = limits or Limits()
    size = hand_size(hand.man, hand.c.grasp_map, x0, params)
    if reach:
        check_motion(hand, params, x0, duration, limits)
    plant, changed = plant_of(hand, plant_items)
    firmware = sampled.Firmware(hand.c, hand.man, params, options, size, x0)
    ideal = sampled.IdealPlant(plant.lib, plant.man, plant_params_for(hand, plant, params), dt, firmware.period,
                               limits.vector(plant.man, size))
    traj, seen, wall = sampled.run_ideal(firmware, ideal, plant.x0 if plant_items else x0, duration, progress)
    if len(traj.t) < 2:
        from .runtime.simulate import describe_stop

        raise RollgenError("the sampled loop could not take a period from the initial state"
                           + (f": {describe_stop(traj.stop)}" if traj.stop else f" (status {traj.status})"))
    summary = summarize(traj, plant.man, np.asarray(params, float), wall)
    summary.update(plant="ideal", hand_size_m=size, loop=sampled.loop_summary(options, changed),
                   estimate=sampled.estimate_summary(seen, traj.state, plant.model.layout, options),
                   limits={"residual": limits.residual, "cond_jbar": limits.cond_jbar, "joint_speed": limits.joint_speed},
                   integration_step_s=ideal.h)
    return traj, summary


@dataclass
class MujocoResult:
    """A closed loop on MuJoCo (``run_on_mujoco``): the run, its summary, the MJCF it ran on and
    the plant's spec changes."""

    run: object  # runtime.mujoco_plant.PlantRun
    summary: dict
    xml: str
    plant_params: dict


def run_on_mujoco(hand: Hand, params, x0, duration: float, options, plant_items: list[str] | None = None,
                  limits=None, compare: bool = True, progress: bool = False) -> MujocoResult:
    """The hand's generated C controller on MuJoCo (``runtime.mujoco_plant``): the plant is the
    spec, or the spec changed by ``plant_items`` (``--plant-param``, ``spec.plant``), written by
    ``emit.mjcf``.  With ``compare``, rollgen's ideal closed loop over the same time is run too
    and the summary gives the deviation from it."""
    from .emit.mjcf import mjcf_for
    from .runtime import mujoco_plant
    from .runtime.assemble import hand_size
    from .runtime.simulate import Limits
    plant_spec, changed = plant_spec_of(hand, plant_items)
    xml = mjcf_for(plant_spec)
    plant = mujoco_plant.MujocoPlant(xml, hand.man)
    size = hand_size(hand.man, hand.c.grasp_map, x0, params)
    ideal = None
    if compare:  # the controller's own closed loop: the same for every plant it is compared with
        key = ("ideal", float(duration), np.asarray(params, float).tobytes(), np.asarray(x0, float).tobytes())

        def make():
            traj, _ = run_closed_loop(hand, params, x0, duration, 1e-3, limits or Limits(), reach=False)
            return traj.t, traj.state

        ideal = _cached(hand.model, key, make)
    run = mujoco_plant.run(plant, hand.c, hand.man, x0, params, duration, options, size, progress)
    cmp = mujoco_plant.deviation_from_ideal(run, *ideal, plant.lay) if ideal else None
    summary = mujoco_plant.summarize(run, hand.man, plant.mu, size, cmp, options)
    summary["plant_params"] = changed
    summary["internal_force"] = hand.model.internal_force
    summary["params"] = {q["name"]: float(v) for q, v in zip(hand.man["params"], params)}
    summary["mjcf"] = {"timestep_s": plant.m.opt.timestep, "solref": [float(v) for v in plant.m.pair_solref[0]],
                       "solimp": [float(v) for v in plant.m.pair_solimp[0][:3]], "mu": plant.mu.tolist()}
    return MujocoResult(run, summary, xml, changed)
