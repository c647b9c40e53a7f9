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
from ..layout import Layout
from .quaternion import turned

RESIDUAL_TOL = 1e-12


def hand_size(man: dict, grasp_map: Callable, x: np.ndarray, params: np.ndarray) -> float:
    """The hand's length scale (m): the largest distance |R_o c_o| from the object's centre to a
    contact point at state x -- the moment arms in G's moment rows (CHS 3.1): planar the 1 x 2
    row (-r_y, r_x), spatial the 3 x 3 block hat(r) with |hat(r)|_F = sqrt(2) |r|.  Tolerances,
    limits and random states scale with it, so a 5 cm and a 1 m hand are judged alike."""
    lay = Layout.from_manifest(man)
    z = lay.sizes()
    G = np.asarray(grasp_map(x, params)).reshape(z["g_rows"], z["g_cols"])
    arms = [np.linalg.norm(G[lay.dim:, lay.rows_of(i)]) / np.sqrt(lay.dim - 1) for i in range(lay.nc)]
    return float(max(max(arms), 1e-9))


def block_conds(man: dict, jbar: np.ndarray) -> list[float]:
    """2-norm condition number of each finger's DIM x DIM block of J-bar (flattened row-major)."""
    lay = Layout.from_manifest(man)
    J = np.asarray(jbar).reshape(lay.sizes()["jbar_rows"], lay.nq)
    if not np.all(np.isfinite(J)):
        return [float("inf")] * lay.nc
    return [float(np.linalg.cond(J[lay.rows_of(i), lay.joints_of(i)])) for i in range(lay.nc)]


def initial_twist(man: dict) -> np.ndarray:
    """The spec's initial object velocity: planar (xdot, ydot, thetadot), spatial (v, omega)."""
    ini = man["initial"]
    return np.array(ini["velocity"] + ini.get("omega", []), dtype=float)


def initial_guess(man: dict) -> np.ndarray:
    """The state the spec's starting guesses describe (not yet consistent)."""
    lay = Layout.from_manifest(man)
    x = np.zeros(lay.nstate)
    ini = man["initial"]
    x[lay.state["pose"]] = ini["pose"] if lay.dim == 2 else ini["position"] + ini["quaternion"]
    for i, f in enumerate(man["fingers"]):
        x[lay.xi_of(i, "o")] = f["start"]["xi_o"]
        x[lay.xi_of(i, "f")] = f["start"]["xi_f"]
        x[lay.state["q"].start + lay.joints_of(i).start + np.arange(lay.joints[i])] = f["start"]["q"]
    return x


def _solve_fingers(man: dict, residual: Callable, params: np.ndarray, x: np.ndarray,
                   max_iter: int) -> tuple[int, float] | None:
    """Solve each finger's contact constraints in place in x (Gauss-Newton, minimum-norm steps,
    the held variables fixed); None, or (finger index, residual) of the first that fails."""
    lay = Layout.from_manifest(man)
    nr = 2 * lay.dim
    for i, f in enumerate(man["fingers"]):
        free = [v for name, v in lay.finger_variables(i).items() if name not in f["hold"]]
        rows = slice(nr * i, nr * i + nr)
        r = np.asarray(residual(x, params))[rows]
        for _ in range(max_iter if free else 0):  # everything held: only check
            if not np.all(np.isfinite(r)):
                break
            if np.max(np.abs(r)) <= RESIDUAL_TOL:
                break
            Jr = np.empty((nr, len(free)))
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
            _normalize(lay, x)
            r = np.asarray(residual(x, params))[rows]
        err = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else float("inf")
        if not err <= RESIDUAL_TOL:
            return i, err
    return None


def _normalize(lay: Layout, x: np.ndarray) -> None:
    """A spatial state's quaternion back onto the unit sphere (in place)."""
    if lay.dim == 3:
        q = lay.state["orientation"]
        x[q] /= np.linalg.norm(x[q])


def _rolling_velocities(man: dict, grasp_map: Callable, hand_jacobian: Callable, params, x: np.ndarray,
                        Xdot) -> np.ndarray:
    """Finger rates that roll with the object velocity Xdot (CHS 4.8); J-bar checked."""
    lay = Layout.from_manifest(man)
    z = lay.sizes()
    x[lay.state["twist"]] = Xdot
    G = np.asarray(grasp_map(x, params)).reshape(z["g_rows"], z["g_cols"])
    Jb = np.asarray(hand_jacobian(x, params)).reshape(z["jbar_rows"], lay.nq)
    if not np.all(np.isfinite(Jb)) or np.linalg.cond(Jb) > 1e10:
        raise AssemblyError("the assembled grasp puts a finger at a singularity (J-bar is singular)")
    x[lay.state["qdot"]] = np.linalg.solve(Jb, G.T @ np.asarray(Xdot, float))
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
    Xdot = initial_twist(man) if Xdot is None else np.asarray(Xdot, dtype=float)
    return _rolling_velocities(man, grasp_map, hand_jacobian, params, x, Xdot)


def check_rolling_contact(man: dict, kappa_sum: Callable, x: np.ndarray, params: np.ndarray, where: str) -> None:
    """Rolling contact needs kappa_o + kappa_f > 0 at every contact (ERRATA E2): a fingertip
    flatter than the concave stretch of the object it touches (or a concave fingertip on a
    flatter object) overlaps it next to the contact point.  AssemblyError names the finger."""
    ks = np.asarray(kappa_sum(x, params), float)
    lay = Layout.from_manifest(man)
    for i, k in enumerate(ks):
        if not k > 0:
            f = man["fingers"][i]
            raise AssemblyError(
                f"fingers[{i}] ({f['name']}): {where} kappa_o + kappa_f = {k:.4g} <= 0 at the contact "
                f"(xi_o = {x[lay.xi_of(i, 'o')][0]:.4g}, xi_f = {x[lay.xi_of(i, 'f')][0]:.4g}): "
                "the fingertip is flatter than the object's concavity there, so the two bodies overlap "
                "beside the contact point; rolling contact needs kappa_o + kappa_f > 0")


def check_reachable(man: dict, residual: Callable, grasp_map: Callable, hand_jacobian: Callable,
                    contact_rates: Callable, reference: Callable, params: np.ndarray, x0: np.ndarray,
                    duration: float, cond_limit: float, kappa_sum: Callable | None = None,
                    step: float = 0.01) -> None:
    """Before simulating: can the fingers follow the desired motion while rolling?

    The grasp is assembled with the object at X_d(0) (from x0's configuration) and then moved
    kinematically along the desired motion: the object exactly on X_d(t), the fingers with
    qdot = J-bar^-1 G^T Xdot_d and the contacts with the rolling rates (RK4, ``step`` s, each
    step projected back onto the contact constraints) -- the motion the controller will make once
    it tracks.  AssemblyError names the first time and finger where the contact cannot be kept,
    a finger's J-bar block is past ``cond_limit``, or (with ``kappa_sum``) a contact cannot roll
    (kappa_o + kappa_f <= 0)."""
    from ..errors import SingularError

    lay = Layout.from_manifest(man)
    nq, nc, z = lay.nq, lay.nc, lay.sizes()
    free = {**man, "fingers": [{**f, "hold": []} for f in man["fingers"]]}  # the contacts roll
    names = [f["name"] for f in man["fingers"]]
    x = np.array(x0, dtype=float)
    ks, qs, qd = lay.state["xi"], lay.state["q"], lay.state["qdot"]
    pose, twist = lay.state["pose"], lay.state["twist"]
    pose_d, twist_d = lay.ref["pose_d"], lay.ref["twist_d"]

    def fail(t, what):
        ref = np.asarray(reference(t, params), float)
        where = ", ".join(f"{v:.4g}" for v in ref[pose_d])
        raise AssemblyError(f"the desired motion is not reachable: at t = {t:.4g} s {what} (object at its "
                            f"desired pose ({where})); reduce the motion or "
                            "move the fingers (--no-reach-check skips this check)")

    def project(t):
        failed = _solve_fingers(free, residual, params, x, 30)
        if failed:
            fail(t, f"finger '{names[failed[0]]}' cannot keep contact with the object (contact residual "
                    f"{failed[1]:.3g})")

    def check(t):
        for i, k in enumerate(block_conds(man, hand_jacobian(x, params))):
            if not k <= cond_limit:
                fail(t, f"finger '{names[i]}' is at a singularity (cond(J-bar) {k:.3g} > {cond_limit:.3g})")
        if kappa_sum is not None:
            kk = np.asarray(kappa_sum(x, params), float)
            for i in range(nc):
                if not kk[i] > 0:
                    fail(t, f"finger '{names[i]}' cannot roll there: kappa_o + kappa_f = {kk[i]:.4g} <= 0 (the "
                            "fingertip is flatter than the object's concavity it reaches)")

    def rates(t, y):
        """d/dt of the fingers' q and the contact parameters, the object on X_d(t)."""
        ref = np.asarray(reference(t, params), float)
        s = x.copy()
        s[pose], s[twist] = ref[pose_d], ref[twist_d]
        s[qs], s[ks] = y[:nq], y[nq:]
        G = np.asarray(grasp_map(s, params)).reshape(z["g_rows"], z["g_cols"])
        Jb = np.asarray(hand_jacobian(s, params)).reshape(z["jbar_rows"], nq)
        s[qd] = np.linalg.solve(Jb, G.T @ ref[twist_d])
        return np.concatenate([s[qd], np.asarray(contact_rates(s, params), float)]), s

    def on_reference(t):
        ref = np.asarray(reference(t, params), float)
        x[pose], x[twist] = ref[pose_d], ref[twist_d]
        _normalize(lay, x)

    on_reference(0.0)
    project(0.0)
    n = max(1, int(np.ceil(duration / step)))
    h = duration / n
    for k in range(n + 1):
        t = k * h
        check(t)
        if k == n:
            break
        try:
            y = np.concatenate([x[qs], x[ks]])
            k1, _ = rates(t, y)
            k2, _ = rates(t + h / 2, y + h / 2 * k1)
            k3, _ = rates(t + h / 2, y + h / 2 * k2)
            k4, _ = rates(t + h, y + h * k3)
        except (SingularError, np.linalg.LinAlgError) as exc:
            fail(t, f"the fingers cannot follow it ({exc})")
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        on_reference(t + h)
        x[qs], x[ks] = y[:nq], y[nq:]
        project(t + h)


def random_states(man: dict, residual: Callable, grasp_map: Callable, hand_jacobian: Callable,
                  params: np.ndarray, n: int, seed: int = 0, spread: float = 1.0) -> list[np.ndarray]:
    """``n`` seeded random consistent states near the assembled grasp: the object pose, the
    held variables and the object velocity are drawn at random (positions and speeds in units of
    the hand's size, so a 5 cm and a 1 m hand get alike states), the rest re-assembled."""
    rng = np.random.default_rng(seed)
    lay = Layout.from_manifest(man)
    x0 = assemble(man, residual, grasp_map, hand_jacobian, params)
    size = hand_size(man, grasp_map, x0, params)
    d = lay.dim
    out, tries = [], 0
    while len(out) < n:
        tries += 1
        if tries > 50 * n + 100:
            raise AssemblyError(f"could not assemble {n} random grasps near the initial one ({len(out)} after "
                                f"{tries - 1} tries): the grasp has little room to move")
        guess = x0.copy()
        # positions within 5 % of the hand's size, turns within 0.15 rad (a rotation vector in space)
        dev = spread * rng.uniform(-1, 1, d + (1 if d == 2 else 3)) * np.r_[[0.05 * size] * d, [0.15] * (2 * d - 3)]
        guess[lay.state["position"]] += dev[:d]
        if d == 2:
            guess[lay.state["orientation"]] += dev[d:]
        else:
            guess[lay.state["orientation"]] = turned(guess[lay.state["orientation"]], dev[d:])
        for i, f in enumerate(man["fingers"]):
            idx = lay.finger_variables(i)
            for h in f["hold"]:
                guess[idx[h]] += spread * rng.uniform(-0.1, 0.1)
        v = spread * rng.uniform(-0.5, 0.5, lay.ntwist)
        v[:d] *= size  # speeds in hand sizes per second, angular rates in rad/s
        try:
            out.append(assemble(man, residual, grasp_map, hand_jacobian, params, guess=guess, Xdot=v))
        except AssemblyError:
            continue
    return out

