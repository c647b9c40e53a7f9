"""Grasp assembly: a consistent initial state from the spec's pose and starting guesses.

Solves the contact constraints (CHS 2.6, 2.10) -- contact points coincide, normals opposite --
for each finger's joints and contact parameters, holding the object pose and the variables the
spec lists in ``hold``.  Gauss-Newton with minimum-norm steps, so an under-determined finger
(e.g. a free fingertip rotation) moves as little as possible from its guesses.  The velocities
follow from the rolling constraint Jbar qdot = G^T Xdot (CHS 4.8)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import AssemblyError

RESIDUAL_TOL = 1e-12


def _layout(man: dict):
    nq, nc = man["nq"], man["nc"]
    q0 = 6
    xo0, xf0 = 6 + 2 * nq, 6 + 2 * nq + nc
    k, rows = 0, []
    for i, f in enumerate(man["fingers"]):
        n = len(f["joints"])
        idx = {"xi_o": xo0 + i, "xi_f": xf0 + i, **{f"q{j + 1}": q0 + k + j for j in range(n)}}
        rows.append(idx)
        k += n
    return rows


def initial_guess(man: dict) -> np.ndarray:
    """The state the spec's starting guesses describe (not yet consistent)."""
    x = np.zeros(man["nstate"])
    x[0:3] = man["initial"]["pose"]
    for f, idx in zip(man["fingers"], _layout(man)):
        x[idx["xi_o"]] = f["start"]["xi_o"]
        x[idx["xi_f"]] = f["start"]["xi_f"]
        for j, v in enumerate(f["start"]["q"]):
            x[idx[f"q{j + 1}"]] = v
    return x


def _solve_fingers(man: dict, residual: Callable, params: np.ndarray, x: np.ndarray,
                   max_iter: int) -> tuple[int, float] | None:
    """Solve each finger's contact constraints in place in x (Gauss-Newton, minimum-norm steps,
    the held variables fixed); None, or (finger index, residual) of the first that fails."""
    for i, (f, idx) in enumerate(zip(man["fingers"], _layout(man))):
        free = [v for name, v in idx.items() if name not in f["hold"]]
        rows = slice(4 * i, 4 * i + 4)
        r = np.asarray(residual(x, params))[rows]
        for _ in range(max_iter):
            if not np.all(np.isfinite(r)):
                break
            if np.max(np.abs(r)) <= RESIDUAL_TOL:
                break
            Jr = np.empty((4, len(free)))
            for c, v in enumerate(free):
                h = 1e-7 * max(1.0, abs(x[v]))
                xp, xm = x.copy(), x.copy()
                xp[v] += h
                xm[v] -= h
                Jr[:, c] = (np.asarray(residual(xp, params))[rows] - np.asarray(residual(xm, params))[rows]) / (2 * h)
            step = np.linalg.lstsq(Jr, -r, rcond=None)[0]
            # damp steps that would jump across the curve (Newton from a far guess)
            scale = min(1.0, 0.5 / max(1e-300, np.max(np.abs(step))))
            x[free] += scale * step
            r = np.asarray(residual(x, params))[rows]
        err = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else float("inf")
        if not err <= RESIDUAL_TOL:
            return i, err
    return None


def _rolling_velocities(man: dict, grasp_map: Callable, hand_jacobian: Callable, params, x: np.ndarray,
                        Xdot) -> np.ndarray:
    """Finger rates that roll with the object velocity Xdot (CHS 4.8); J-bar checked."""
    nc, nq = man["nc"], man["nq"]
    x[3:6] = Xdot
    G = np.asarray(grasp_map(x, params)).reshape(3, 2 * nc)
    Jb = np.asarray(hand_jacobian(x, params)).reshape(2 * nc, nq)
    if not np.all(np.isfinite(Jb)) or np.linalg.cond(Jb) > 1e10:
        raise AssemblyError("the assembled grasp puts a finger at a singularity (J-bar is singular)")
    x[6 + nq : 6 + 2 * nq] = np.linalg.solve(Jb, G.T @ np.asarray(Xdot, float))
    return x


def assemble(man: dict, residual: Callable, grasp_map: Callable, hand_jacobian: Callable,
             params: np.ndarray, guess: np.ndarray | None = None, Xdot=None,
             max_iter: int = 60) -> np.ndarray:
    """A state on the grasp manifold with residual <= 1e-12, or AssemblyError naming the finger.

    ``residual(state, params)`` gives 4 values per contact; ``grasp_map`` and ``hand_jacobian``
    give G and Jbar (flattened row-major).  ``guess`` replaces the spec's starting state and
    ``Xdot`` its initial object velocity."""
    x = initial_guess(man) if guess is None else np.array(guess, dtype=float)
    failed = _solve_fingers(man, residual, params, x, max_iter)
    if failed:
        i, err = failed
        f = man["fingers"][i]
        raise AssemblyError(
            f"fingers[{i}] ({f['name']}): cannot assemble the initial grasp: contact residual "
            f"{err:.3g} after {max_iter} Newton steps from start {f['start']} "
            f"(holding {f['hold'] or 'nothing'}); the fingertip cannot touch the object there "
            "-- move the object pose or the starting guesses")
    Xdot = np.asarray(man["initial"]["velocity"] if Xdot is None else Xdot, dtype=float)
    return _rolling_velocities(man, grasp_map, hand_jacobian, params, x, Xdot)


def check_rolling_contact(man: dict, kappa_sum: Callable, x: np.ndarray, params: np.ndarray, where: str) -> None:
    """Rolling contact needs kappa_o + kappa_f > 0 at every contact (ERRATA E2): a fingertip
    flatter than the concave stretch of the object it touches (or a concave fingertip on a
    flatter object) overlaps it next to the contact point.  AssemblyError names the finger."""
    ks = np.asarray(kappa_sum(x, params), float)
    for i, k in enumerate(ks):
        if not k > 0:
            f = man["fingers"][i]
            raise AssemblyError(
                f"fingers[{i}] ({f['name']}): {where} kappa_o + kappa_f = {k:.4g} <= 0 at the contact "
                f"(xi_o = {x[6 + 2 * man['nq'] + i]:.4g}, xi_f = {x[6 + 2 * man['nq'] + man['nc'] + i]:.4g}): "
                "the fingertip is flatter than the object's concavity there, so the two bodies overlap "
                "beside the contact point; rolling contact needs kappa_o + kappa_f > 0")


def check_reachable(man: dict, residual: Callable, grasp_map: Callable, hand_jacobian: Callable,
                    reference: Callable, params: np.ndarray, x0: np.ndarray, duration: float,
                    cond_limit: float, samples: int = 100, kappa_sum: Callable | None = None) -> None:
    """Before simulating: can the fingers follow the desired motion at all?  At ``samples``
    times over [0, duration] the grasp is assembled with the object at its desired pose
    X_d(t) (continuing from the previous time) and the finger rates that roll with Xdot_d(t)
    are solved; AssemblyError names the first time and finger where no grasp exists, a
    finger's J-bar block is past ``cond_limit`` or (with ``kappa_sum``) a contact cannot roll."""
    nq, nc = man["nq"], man["nc"]
    x = np.array(x0, dtype=float)
    names = [f["name"] for f in man["fingers"]]
    for t in np.linspace(0.0, duration, samples + 1):
        ref = np.asarray(reference(t, params), float)
        x[0:3] = ref[0:3]
        failed = _solve_fingers(man, residual, params, x, 30)
        if failed:
            i, err = failed
            raise AssemblyError(
                f"the desired motion is not reachable: at t = {t:.4g} s finger '{names[i]}' cannot keep "
                f"contact with the object at its desired pose (x, y, theta) = ({ref[0]:.4g}, {ref[1]:.4g}, "
                f"{ref[2]:.4g}) (contact residual {err:.3g}); reduce the motion or move the fingers")
        if kappa_sum is not None:
            check_rolling_contact(man, kappa_sum, x, params,
                                  f"the desired motion is not reachable: at t = {t:.4g} s")
        Jb = np.asarray(hand_jacobian(x, params)).reshape(2 * nc, nq)
        conds = [np.linalg.cond(Jb[2 * i:2 * i + 2, 2 * i:2 * i + 2]) if np.all(np.isfinite(Jb)) else np.inf
                 for i in range(nc)]
        worst = int(np.argmax(conds))
        if not conds[worst] <= cond_limit:
            raise AssemblyError(
                f"the desired motion is not reachable: at t = {t:.4g} s finger '{names[worst]}' is at a "
                f"singularity (cond(J-bar) {conds[worst]:.3g} > {cond_limit:.3g}) with the object at "
                f"({ref[0]:.4g}, {ref[1]:.4g}, {ref[2]:.4g})")


def random_states(man: dict, residual: Callable, grasp_map: Callable, hand_jacobian: Callable,
                  params: np.ndarray, n: int, seed: int = 0, spread: float = 1.0) -> list[np.ndarray]:
    """``n`` seeded random consistent states near the assembled grasp: the object pose, the
    held variables and the object velocity are drawn at random (positions and speeds in units of
    the hand's size, so a 5 cm and a 1 m hand get alike states), the rest re-assembled."""
    rng = np.random.default_rng(seed)
    x0 = assemble(man, residual, grasp_map, hand_jacobian, params)
    # lengths scale with the hand: the moment arms |R_o c_o| of the contacts are G's third row
    G = np.asarray(grasp_map(x0, params)).reshape(3, 2 * man["nc"])
    size = float(np.max(np.hypot(G[2, 0::2], G[2, 1::2])))
    L = np.array([size, size, 1.0])
    out = []
    while len(out) < n:
        guess = x0.copy()
        guess[0:3] += spread * rng.uniform([-0.05, -0.05, -0.15], [0.05, 0.05, 0.15]) * L
        for f, idx in zip(man["fingers"], _layout(man)):
            for h in f["hold"]:
                guess[idx[h]] += spread * rng.uniform(-0.1, 0.1)
        try:
            out.append(assemble(man, residual, grasp_map, hand_jacobian, params, guess=guess,
                                Xdot=spread * rng.uniform(-0.5, 0.5, 3) * L))
        except AssemblyError:
            continue
    return out
