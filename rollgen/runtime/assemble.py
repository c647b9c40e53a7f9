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


def assemble(man: dict, residual: Callable, grasp_map: Callable, hand_jacobian: Callable,
             params: np.ndarray, guess: np.ndarray | None = None, Xdot=None,
             max_iter: int = 60) -> np.ndarray:
    """A state on the grasp manifold with residual <= 1e-12, or AssemblyError naming the finger.

    ``residual(state, params)`` gives 4 values per contact; ``grasp_map`` and ``hand_jacobian``
    give G and Jbar (flattened row-major).  ``guess`` replaces the spec's starting state and
    ``Xdot`` its initial object velocity."""
    x = initial_guess(man) if guess is None else np.array(guess, dtype=float)
    nc, nq = man["nc"], man["nq"]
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
            raise AssemblyError(
                f"fingers[{i}] ({f['name']}): cannot assemble the initial grasp: contact residual "
                f"{err:.3g} after {max_iter} Newton steps from start {f['start']} "
                f"(holding {f['hold'] or 'nothing'}); the fingertip cannot touch the object there "
                "-- move the object pose or the starting guesses")
    # velocities: finger rates that roll with the object's initial velocity (CHS 4.8)
    Xdot = np.asarray(man["initial"]["velocity"] if Xdot is None else Xdot, dtype=float)
    x[3:6] = Xdot
    G = np.asarray(grasp_map(x, params)).reshape(3, 2 * nc)
    Jb = np.asarray(hand_jacobian(x, params)).reshape(2 * nc, nq)
    if np.linalg.cond(Jb) > 1e10:
        raise AssemblyError("the assembled grasp puts a finger at a singularity (J-bar is singular)")
    x[6 + nq : 6 + 2 * nq] = np.linalg.solve(Jb, G.T @ Xdot)
    return x


def random_states(man: dict, residual: Callable, grasp_map: Callable, hand_jacobian: Callable,
                  params: np.ndarray, n: int, seed: int = 0, spread: float = 1.0) -> list[np.ndarray]:
    """``n`` seeded random consistent states near the assembled grasp: the object pose, the
    held variables and the object velocity are drawn at random, the rest re-assembled."""
    rng = np.random.default_rng(seed)
    x0 = assemble(man, residual, grasp_map, hand_jacobian, params)
    out = []
    while len(out) < n:
        guess = x0.copy()
        guess[0:3] += spread * rng.uniform([-0.05, -0.05, -0.15], [0.05, 0.05, 0.15])
        for f, idx in zip(man["fingers"], _layout(man)):
            for h in f["hold"]:
                guess[idx[h]] += spread * rng.uniform(-0.1, 0.1)
        try:
            out.append(assemble(man, residual, grasp_map, hand_jacobian, params, guess=guess,
                                Xdot=spread * rng.uniform(-0.5, 0.5, 3)))
        except AssemblyError:
            continue
    return out
