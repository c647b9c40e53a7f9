"""rollgen: symbolic models and generated controllers for multifingered hands with rolling
contact, after Cole, Hauser & Sastry (1987).

The public API (documented in ``rollgen.api``): ``load``, ``derive``, ``generate``,
``simulate``, ``analyze``, ``casadi_functions`` and the error class ``RollgenError``."""

__version__ = "0.1.0"

from .api import analyze, derive, generate, load, simulate  # noqa: E402  (lightweight: imports on call)
from .errors import RollgenError, SpecError  # noqa: E402

__all__ = ["load", "derive", "generate", "simulate", "analyze", "casadi_functions", "RollgenError", "SpecError",
           "__version__"]


def casadi_functions(spec_or_dir) -> dict:
    """The casadi.Functions of a hand, by function name ("control", "grasp_map", ...).

    ``spec_or_dir`` is a generated folder (``generated/NAME`` with its ``.casadi`` files, loaded
    with ``casadi.Function.load``) or a spec file (derived in memory)."""
    from pathlib import Path

    p = Path(spec_or_dir)
    if p.is_dir():
        import json

        import casadi

        from .errors import RollgenError

        man_path = p / "model.json"
        if not man_path.exists():
            raise RollgenError(f"{p}: no model.json here (not a folder written by rollgen generate)")
        man = json.loads(man_path.read_text())
        if not man.get("casadi"):
            raise RollgenError(f"{p}: generated without the casadi backend (use --backend c,casadi)")
        prefix = f"{man['name']}_"
        return {f[len(prefix):-len(".casadi")]: casadi.Function.load(str(p / f)) for f in man["casadi"]["files"]}
    from . import pipeline

    return dict(pipeline.casadi_for(pipeline.model_for(str(p))))
