"""Shared fixtures: each shipped hand is derived once per test session."""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from rollgen import pipeline

ROOT = Path(__file__).resolve().parent.parent
SPECS = {"two_finger_ellipse": ROOT / "specs" / "two_finger_ellipse.yaml",
         "three_finger_rail": ROOT / "specs" / "three_finger_rail.yaml"}
SPATIAL_SPECS = {"three_finger_ball": ROOT / "specs" / "three_finger_ball.yaml",
                 "three_finger_ellipsoid": ROOT / "specs" / "three_finger_ellipsoid.yaml"}


class Hand:
    """A derived hand with its Python model and random consistent states."""

    def __init__(self, name: str):
        self.name = name
        self.path = SPECS[name]
        self.model = pipeline.model_for(str(self.path))
        self.pm = pipeline.python_for(self.model)
        self.params = self.pm.params
        self.x0 = pipeline.assembled_state(self.model)
        self._states = None
        m = self.model
        self.nq, self.nc = m.nq, m.nc

    @property
    def states(self) -> list[np.ndarray]:
        if self._states is None:
            self._states = pipeline.random_states_for(self.model, 20, seed=1)
        return self._states

    def split(self, x):
        nq, nc = self.nq, self.nc
        return dict(X=x[0:3], Xdot=x[3:6], q=x[6:6 + nq], qdot=x[6 + nq:6 + 2 * nq],
                    xi_o=x[6 + 2 * nq:6 + 2 * nq + nc], xi_f=x[6 + 2 * nq + nc:])

    def velocity(self, x):
        """d(state)/dt for the kinematic part: Xdot, qdot and the contact rates (accelerations 0)."""
        v = np.zeros_like(x)
        nq = self.nq
        v[0:3] = x[3:6]
        v[6:6 + nq] = x[6 + nq:6 + 2 * nq]
        v[6 + 2 * nq:] = self.pm.contact_rates(x, self.params)
        return v


_hands: dict[str, Hand] = {}


@pytest.fixture(scope="session", params=list(SPECS))
def hand(request) -> Hand:
    if request.param not in _hands:
        _hands[request.param] = Hand(request.param)
    return _hands[request.param]


def warm_start_along_the_motion(model, real: str = "double") -> tuple[float, float, int]:
    """The spec's closed-loop run at 1 ms (the C harness, NAME_control), then NAME_control_warm
    of the ``real`` build at every recorded step with one warm array carried from step to step,
    as a control loop would, against that build's NAME_control: (the largest |tau_warm - tau|
    over the run, relative to the run's largest |tau|; the fraction of steps whose warm start was
    used: warm[NWARM - 1] = 2; the steps)."""
    from rollgen.runtime.assemble import assemble
    from rollgen.runtime.simulate import simulate

    path, c, man = pipeline.compiled(model)
    params = np.array([p["default"] for p in man["params"]])
    x0 = assemble(man, c.constraint_residual, c.grasp_map, c.hand_jacobian, params)
    traj, summary = simulate(path, man, x0, params, 1e-3, model.spec.duration)
    assert summary["status"] == 0, summary["status_meaning"]
    if real != "double":
        _, c, _ = pipeline.compiled(model, real, harness=False)
    warm = np.zeros(man["warm_size"], dtype=c.dtype)
    diff, scale, used = 0.0, 0.0, 0
    for x, ref in zip(traj.state, traj.ref):
        status, (tau,) = c.call_warm("control", warm, x, ref, params)
        assert status == 0, status
        used += warm[-1] == 2
        tau0 = c.control(x, ref, params)
        diff, scale = max(diff, float(np.max(np.abs(tau - tau0)))), max(scale, float(np.max(np.abs(tau0))))
    return diff / scale, used / len(traj.state), len(traj.state)


def check_warm_start_along_the_motion(name: str, model) -> None:
    """``warm_start_along_the_motion`` in double and float: the torques within 1e-9 (double) and
    1e-4 (float: its certificate holds to POLISH_KKT = 1e-5 of the force scale) of the run's
    largest, and the warm start used at >= 95 % of the steps."""
    for real, tol in (("double", 1e-9), ("float", 1e-4)):
        diff, used, steps = warm_start_along_the_motion(model, real)
        print(f"{name}, {real}: {steps} steps, warm start used at {100 * used:.2f} %, torques within {diff:.1e}")
        assert diff <= tol and used >= 0.95, (real, diff, used)


def spec_variant(name: str, replace: dict[str, str]) -> str:
    """The text of a shipped spec with some lines replaced (for variant and bad-input tests)."""
    text = SPECS[name].read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


# ---------------------------------------------------------------------------------------------
# The xdist workers of one session share what they derive.  The first worker that needs a model
# of a spec file (pipeline.model_for), its programs or its C derives it and leaves it in the
# session's own base temporary folder, <basetemp>/rollgen-derived/, under a file lock; a worker
# that needs it too waits on the lock and loads it.  pytest makes a new base folder for every
# run, so nothing is shared across runs; without xdist nothing is patched.  Compiled libraries
# need nothing here: runtime.build caches them by the hash of their sources, for every process.

_SHARED_KEY = ("tests.conftest", "shared key")  # model.cache entry: the model's name in the folder


class _SharedFolder:
    def __init__(self, root: Path):
        self.root = root

    def get(self, name: str, make, dump, load):
        from filelock import FileLock

        path = self.root / name
        with FileLock(str(path) + ".lock"):
            if path.exists():
                return load(path)
            value = make()
            tmp = path.with_name(path.name + f".tmp{os.getpid()}")
            try:
                dump(value, tmp)
            except (RecursionError, pickle.PicklingError, TypeError):  # not shareable: each worker derives it
                tmp.unlink(missing_ok=True)
            else:
                os.replace(tmp, path)
            return value


def _pickle_dump(value, path: Path) -> None:
    with open(path, "wb") as f:
        pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)


def _pickle_load(path: Path):
    with open(path, "rb") as f:
        return pickle.load(f)


def _share_derivations(root: Path):
    shared = _SharedFolder(root)
    derive, programs_for, c_files = pipeline._model.__wrapped__, pipeline.programs_for, pipeline.c_files

    def model_dump(model, path):
        clone = copy.copy(model)
        clone.cache = {}
        _pickle_dump(clone, path)

    @functools.lru_cache(maxsize=16)
    def _model(text, source, internal_force):
        key = hashlib.sha256(json.dumps([text, source, internal_force]).encode()).hexdigest()[:24]
        model = shared.get(f"model-{key}.pickle", lambda: derive(text, source, internal_force), model_dump,
                           _pickle_load)
        model.cache[_SHARED_KEY] = key
        return model

    def shared_programs_for(model):
        key = model.cache.get(_SHARED_KEY)
        if key is not None and "programs" not in model.cache:
            model.cache["programs"] = shared.get(f"programs-{key}.pickle", lambda: programs_for(model),
                                                 _pickle_dump, _pickle_load)
        return programs_for(model)

    def shared_c_files(model, real="double"):
        key = model.cache.get(_SHARED_KEY)
        if key is not None and ("c", real) not in model.cache:
            model.cache[("c", real)] = shared.get(
                f"c-{key}-{real}.json", lambda: c_files(model, real),
                lambda v, p: p.write_text(json.dumps(v)), lambda p: json.loads(p.read_text()))
        return c_files(model, real)

    originals = pipeline._model, pipeline.programs_for, pipeline.c_files
    pipeline._model, pipeline.programs_for, pipeline.c_files = _model, shared_programs_for, shared_c_files
    return originals


@pytest.fixture(scope="session", autouse=True)
def _shared_between_workers(tmp_path_factory):
    """Under xdist: derivations shared by the workers of this session (above)."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    root = tmp_path_factory.getbasetemp().parent / "rollgen-derived"  # <session>/popen-gwN -> <session>
    root.mkdir(exist_ok=True)
    originals = _share_derivations(root)
    yield
    pipeline._model, pipeline.programs_for, pipeline.c_files = originals


# ---------------------------------------------------------------------------------------------
# Scheduling under xdist (`-n 2`, the README's command): whole test modules per worker (`--dist
# loadscope`: a module's fixtures -- derived hands, compiled C, the memo's reproduction -- are
# set up on one worker only), the slowest modules first, so that the last module to start is a
# short one (`--no-loadscope-reorder` keeps this order instead of xdist's tests-per-module one).
# An explicit --dist wins; without -n nothing changes.

# Modules by their time on one worker (`pytest -n 2 --durations=0`, summed per module), slowest
# first; the modules not listed follow in collection order.
SLOW_MODULES = [
    "test_internal_force.py", "test_c_emit.py", "test_misra.py", "test_trust.py",
    "test_firmware.py", "test_spec_errors.py", "test_planar_extensions.py", "test_mujoco.py",
    "test_spatial_quality.py", "test_sampled.py", "test_spatial_socp.py", "test_spatial_hand.py",
    "test_simulate.py", "test_c_flags.py", "test_analysis3d.py", "test_spatial_spec.py",
    "test_analysis.py", "test_spatial_runtime.py", "test_plot3d.py", "test_casadi.py",
    "test_spatial_dynamics.py", "test_build_integration.py",
]


def pytest_cmdline_main(config):
    # known_args_namespace: the command line as given (xdist has already turned -n's "no" into "load")
    if config.getoption("numprocesses", None) and getattr(config.known_args_namespace, "dist", "no") == "no":
        config.option.dist = "loadscope"
        config.option.loadscopereorder = False


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # a plain run keeps pytest's order
        return
    rank = {name: k for k, name in enumerate(SLOW_MODULES)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0].rsplit("/", 1)[-1], len(rank)))
