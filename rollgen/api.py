"""rollgen's public Python API: what the command line does, as functions (``import rollgen``).

    import rollgen
    spec = rollgen.load("specs/two_finger_ellipse.yaml")
    hand = rollgen.derive(spec)                        # model, compiled C, assembled grasp
    folder = rollgen.generate(spec, "generated")       # NAME.h, NAME.c, CMakeLists.txt, model.json, ...
    traj, summary = rollgen.simulate(hand, duration=2.0)
    run = rollgen.simulate(hand, duration=2.0, plant="mujoco")   # a MuJoCoResult
    report = rollgen.analyze(hand)                     # rank of G, prehensility, force closure, ...
    tau = hand.c.control(hand.x0, hand.c.reference(0.0, hand.params), hand.params)

Errors a user can cause raise ``rollgen.RollgenError`` (a ``SpecError`` naming the field for a
malformed spec).  Everything else in the package is internal and may change."""

from __future__ import annotations

from pathlib import Path

from .errors import RollgenError


def load(path, **overrides):
    """The validated spec of a YAML file; ``overrides`` replace runtime parameters' defaults
    (``load(path, grasp_force=1.5)``).  Returns a ``HandSpec`` (planar) or ``SpatialHandSpec``."""
    from .spec.load import load_spec

    return load_spec(path, overrides or None)


def _spec_path(spec) -> str:
    source = spec if isinstance(spec, (str, Path)) else getattr(spec, "source", "")
    if not source or not Path(source).exists():
        raise RollgenError("derive/simulate need a spec read from a file (rollgen.load(path))")
    return str(source)


def derive(spec, internal_force: str | None = None, progress=None):
    """The hand through the pipeline: the symbolic model, its compiled double C (``hand.c``:
    every generated function callable with NumPy arrays, e.g. ``hand.c.control(x, ref, p)``),
    model.json (``hand.man``), the default runtime parameters (``hand.params``) and the
    assembled initial grasp (``hand.x0``).  ``internal_force``: none | heuristic | optimal
    (default: the spec's).  Cached per spec within the process."""
    from .pipeline import prepare

    return prepare(_spec_path(spec), internal_force=internal_force, progress=progress)


def with_prefix(spec, prefix: str):
    """The spec under another name: the generated files, symbols and macros use ``prefix``
    (``generate --prefix``), so that two builds of one hand (double and float) link together."""
    import dataclasses
    import re

    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,62}", prefix or ""):
        raise RollgenError(f"--prefix {prefix!r}: must be a C identifier (letters, digits, _; not starting "
                           "with a digit)")
    return dataclasses.replace(spec, name=prefix)


def generate(spec, out="generated", real: str = "double", backends=("c", "casadi"),
             internal_force: str | None = None, replace: bool = False, prefix: str | None = None,
             progress=None, listing: bool = False):
    """Write ``out/NAME/`` as ``rollgen generate`` does: atomically, never over files rollgen did
    not write, and refused before the derivation when the folder holds another build (unless
    ``replace``).  ``prefix`` renames the build (``with_prefix``).  Returns the folder (with
    ``listing``: the folder and the names of the files written)."""
    from .emit.writer import check_target, write_folder
    from .pipeline import BACKENDS, generated_files, model_for

    bad = [b for b in backends if b not in BACKENDS]
    if bad or not backends:
        raise RollgenError(f"--backend: unknown backend {', '.join(bad) or '(none)'} (choose from {', '.join(BACKENDS)})")
    spec_obj = load(spec) if isinstance(spec, (str, Path)) else spec
    if prefix:
        spec_obj = with_prefix(spec_obj, prefix)
    target = Path(out) / spec_obj.name
    build = {"real": real, "internal_force": internal_force or spec_obj.internal_force,
             "backends": ",".join(sorted(backends))}
    check_target(target, "-o", "generate", build, replace)
    model = model_for(spec_obj, progress, internal_force)
    files = generated_files(model, real, tuple(backends))
    write_folder(target, files, "-o", "generate", build, replace)
    return (target, list(files)) if listing else target


def simulate(hand, duration: float | None = None, dt: float = 1e-3, params=None, plant: str = "ideal",
             **loop_options):
    """The closed loop of a derived hand.

    ``plant="ideal"``: rollgen's own model, rolling enforced (RK4 at ``dt``); without options the
    control law runs continuously, returns (Trajectory, summary dict) as ``rollgen simulate``.
    With any of ``runtime.sampled.LoopOptions``' fields (control_rate, delay, torque_limit,
    estimate, encoder_bits, pose_noise) or ``plant_params=["object.mass=+20%", ...]`` the loop is
    sampled as firmware runs it (docs/interface.md §9), one sample per period, same return.
    ``plant="mujoco"``: MuJoCo's contact physics (``pip install 'rollgen[mujoco]'``), always
    sampled, the same options; returns a ``pipeline.MujocoResult`` (run, summary, the MJCF)."""
    import numpy as np

    from .pipeline import run_closed_loop, run_on_mujoco, run_sampled
    from .runtime.sampled import LoopOptions
    from .runtime.simulate import Limits

    p = hand.params if params is None else np.asarray(params, float)
    T = hand.spec.duration if duration is None else float(duration)
    items = loop_options.pop("plant_params", None)
    try:
        options = LoopOptions(**loop_options)
    except TypeError as exc:
        raise RollgenError(f"simulate: {exc}") from None
    if plant == "ideal":
        if not loop_options and not items:
            return run_closed_loop(hand, p, hand.x0, T, dt, Limits())
        return run_sampled(hand, p, hand.x0, T, dt, options, items)
    if plant == "mujoco":
        return run_on_mujoco(hand, p, hand.x0, T, options, items)
    raise RollgenError(f"plant must be 'ideal' or 'mujoco', not {plant!r}")


def analyze(hand, state=None, params=None, edges: bool = True):
    """The grasp analysis of ``rollgen analyze`` (memo Section 3) at ``state`` (default the
    assembled grasp): a report with ``as_dict()`` (rank of G, prehensility, force closure, the
    manipulability and force-closure indices, Ferrari-Canny epsilon, cond(J-bar)); for a spatial
    hand with ``edges`` also epsilon as the cone's edges grow."""
    import numpy as np

    x = hand.x0 if state is None else np.asarray(state, float)
    p = hand.params if params is None else np.asarray(params, float)
    if hand.man.get("space", 2) == 3:
        from .runtime.analysis3d import EDGE_SERIES, analyze_state

        return analyze_state(hand.c, hand.man, x, p, edge_series=EDGE_SERIES if edges else ())
    from .runtime.analysis import analyze_state

    return analyze_state(hand.c, hand.man, x, p)
