"""model.json: the plain-data description of a generated hand (docs/interface.md §4).

Everything the runtime needs to drive the generated code without SymPy: sizes, the state / ref /
params layout, function signatures with sizes and operation counts, status codes, the finger
layout and starting guesses for assembling a grasp, the spec's sha256 and rollgen's version."""

from __future__ import annotations

import json

from .. import __version__
from ..model.hand import SINGULAR_COND_JBAR, HandModel, status_codes
from . import estimate
from .program import Program


def manifest(model: HandModel, programs: dict[str, Program], real: str = "double",
             singular_tol: float | None = None, casadi_files: list[str] | None = None) -> dict:
    from ..model import conic

    spec = model.spec
    functions = {}
    shape = conic.graph_shape(model.graph)
    for name, prog in programs.items():
        fn = prog.fn
        ins = []
        for arg, syms, doc in fn.inputs:
            ins.append({"name": arg, "size": len(syms) if isinstance(syms, list) else 1, "doc": doc})
        outs = [{"name": arg, "size": m.rows * m.cols, "shape": [m.rows, m.cols], "doc": doc}
                for arg, m, doc in fn.outputs]
        functions[name] = {"symbol": f"{spec.name}_{name}", "inputs": ins, "outputs": outs,
                           "ops": prog.ops, "doc": fn.doc, "warm": prog.solves == 1}
    if model.layout.dim == 2 and "constraint_jacobian" in programs:  # the template's NAME_estimate
        n, nq = len(model.state), spec.nq
        functions["estimate"] = {
            "symbol": f"{spec.name}_estimate",
            "inputs": [{"name": "q", "size": nq, "doc": "measured joint positions"},
                       {"name": "qdot", "size": nq, "doc": "measured joint rates"},
                       {"name": "pose", "size": 3, "optional": True, "doc": "a measured object pose, or NULL"},
                       {"name": "prev", "size": n, "doc": "the previous state estimate"},
                       {"name": "dt", "size": 1, "scalar": True, "doc": "time since prev (s)"},
                       {"name": "params", "size": len(model.params), "doc": "runtime parameters"}],
            "outputs": [{"name": "state", "size": n, "shape": [n, 1], "doc": "the state estimate"}],
            "ops": estimate.worst_ops(model, real),
            "doc": "the state from measured joint angles and rates (damped Gauss-Newton)"}
    return {
        "name": spec.name,
        "description": spec.description,
        "rollgen_version": __version__,
        "spec_sha256": spec.sha256,
        "real": real,
        "space": getattr(spec, "space", 2),
        "nq": spec.nq,
        "nc": spec.nc,
        "nstate": len(model.state),
        "nref": len(model.ref),
        "nparam": len(model.params),
        "state": [s.name for s in model.state],
        "layout": model.layout.to_json(),
        "ref": [s.name for s in model.ref],
        "params": [{"name": p.name, "default": p.default} for p in spec.params],
        "mu": spec.numeric(spec.mu),
        "internal_force": model.internal_force,
        "duration": spec.duration,
        "initial": initial_state_of(spec),
        "fingers": [finger_entry(spec, f) for f in spec.fingers],
        "functions": functions,
        "warm_size": shape.polish_size if shape is not None else 0,  # NAME_NWARM (0: no solver)
        "status": {k: {"code": c, "meaning": m} for k, (c, m) in status_codes(model.layout.dim).items()},
        "singular_tol": singular_tol,
        "singular_cond_jbar": SINGULAR_COND_JBAR,
        "casadi": _casadi_info(casadi_files),
    }


def finger_entry(spec, f) -> dict:
    """A finger's model.json entry: name, joint kinds, start guesses, held variables, and its
    own friction coefficient ``mu`` when the spec gives one (else the contact has the top-level
    ``mu``; runtime.simulate.contact_mu reads it so)."""
    entry = {"name": f.name, "joints": [j.kind for j in f.joints], "start": f.start, "hold": list(f.hold)}
    if getattr(f, "mu", None) is not None:
        entry["mu"] = spec.numeric(f.mu)
    return entry


def initial_state_of(spec) -> dict:
    """The spec's initial object pose and velocity: planar {pose (x, y, theta), velocity (3)};
    spatial {position (3), quaternion (w, x, y, z), velocity v (3), omega (3), base frame}."""
    if getattr(spec, "space", 2) == 3:
        return {"position": list(spec.initial_position), "quaternion": list(spec.initial_quaternion),
                "velocity": list(spec.initial_velocity), "omega": list(spec.initial_angular_velocity)}
    return {"pose": list(spec.initial_pose), "velocity": list(spec.initial_velocity)}


def _casadi_info(files):
    if not files:
        return None
    import casadi

    return {"version": casadi.__version__, "files": sorted(files)}


def dumps(doc: dict) -> str:
    return json.dumps(doc, indent=2, sort_keys=False) + "\n"
