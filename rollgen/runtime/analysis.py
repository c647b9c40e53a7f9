"""Grasp analysis (CHS Section 3, ERRATA E3): rank of G, prehensility decided exactly by a linear
program, force closure, manipulability and force-closure indices, the Ferrari-Canny L1 quality
and cond(J-bar) -- numbers from the generated code's G, J-bar and contact frames."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from .simulate import contact_mu

RANK_TOL = 1e-9
INTERIOR_TOL = 1e-9


def rank_G(G: np.ndarray) -> int:
    """Numerical rank of G (singular values above 1e-9 of the largest)."""
    s = np.linalg.svd(G, compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(1.0, s[0])))


def null_basis(G: np.ndarray) -> np.ndarray:
    """An orthonormal basis of N(G), the internal forces (CHS 3.2)."""
    u, s, vt = np.linalg.svd(G)
    r = int(np.sum(s > RANK_TOL * max(1.0, s[0])))
    return vt[r:].T


def contact_mus(mu, nc: int) -> np.ndarray:
    """The friction coefficient of each of ``nc`` contacts from one value or one per contact."""
    return np.broadcast_to(np.asarray(mu, dtype=float), (nc,))


def prehensility(G: np.ndarray, normals: np.ndarray, mu) -> tuple[bool, float, int | None]:
    """Is N(G) intersect int(FC) nonempty (CHS 3.5)?  Decided exactly by the LP

        maximise s  subject to  f = N z,  (mu_i n_i -+ t_i) . f_i >= s  for every contact,
                                 sum_i n_i . f_i = 1,

    (interior of a planar cone: both edge inequalities strict; the normalisation excludes 0),
    mu_i contact i's friction coefficient (``mu``: one value or one per contact).
    Returns (prehensile, the optimal margin s, the binding contact: the one whose cone limits s
    -- None when prehensile)."""
    nc = len(normals)
    mus = contact_mus(mu, nc)
    N = null_basis(G)
    k = N.shape[1]
    if k == 0:
        return False, float("-inf"), 0
    if np.any(mus <= 0):  # a frictionless cone is a ray: it has no interior in the plane
        return False, 0.0, int(np.argmax(mus <= 0))
    rows, owner = [], []
    norm_row = np.zeros(k)
    for i, (n, mu_i) in enumerate(zip(normals, mus)):
        t = np.array([-n[1], n[0]])
        Ni = N[2 * i:2 * i + 2]
        for a in (mu_i * n - t, mu_i * n + t):
            rows.append(-(a @ Ni))  # -(a.f) + s <= 0
            owner.append(i)
        norm_row += n @ Ni
    A_ub = np.hstack([np.array(rows), np.ones((len(rows), 1))])
    res = linprog(np.r_[np.zeros(k), -1.0], A_ub=A_ub, b_ub=np.zeros(len(rows)),
                  A_eq=np.r_[norm_row, 0.0].reshape(1, -1), b_eq=[1.0],
                  bounds=[(None, None)] * k + [(None, 1.0)], method="highs")
    if not res.success:  # sum n.f = 1 infeasible: no internal force pushes into the object at all
        return False, float("-inf"), 0
    s = float(res.x[-1])
    slack = A_ub @ res.x  # = s - a.f; the binding rows have slack 0
    binding = owner[int(np.argmax(slack))]
    ok = s > INTERIOR_TOL
    return ok, s, (None if ok else binding)


def primitive_wrenches(points: np.ndarray, normals: np.ndarray, mu) -> np.ndarray:
    """(f, (p x f) / lambda) for f = n +- mu_i t at every contact, p relative to the object's
    centre of mass (base orientation), lambda = max |p| (the Ferrari-Canny construction);
    ``mu`` one value or one per contact."""
    lam = max(float(np.max(np.linalg.norm(points, axis=1))), 1e-12)
    W = []
    for p, n, mu_i in zip(points, normals, contact_mus(mu, len(normals))):
        t = np.array([-n[1], n[0]])
        for sgn in (1, -1):
            f = n + sgn * mu_i * t
            W.append([f[0], f[1], (p[0] * f[1] - p[1] * f[0]) / lam])
    return np.array(W)


def epsilon_l1(points: np.ndarray, normals: np.ndarray, mu) -> float:
    """Radius of the largest origin-centred ball inside the convex hull of the primitive
    wrenches; 0 when the origin is not strictly inside (no force closure)."""
    W = primitive_wrenches(points, normals, mu)
    try:
        hull = ConvexHull(W)
    except QhullError:
        return 0.0  # degenerate hull (flat): no interior, no force closure
    # facets: normal . x + offset <= 0 inside; the distance of the origin is -offset
    return float(max(0.0, np.min(-hull.equations[:, 3])))


@dataclass
class GraspReport:
    state: list
    rank_G: int
    prehensile: bool
    prehensility_margin: float
    force_closure: bool
    manipulability_index: float
    force_closure_index: float
    epsilon_l1: float
    cond_jbar: float
    messages: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


def grasp_messages(rank: int, full: int, prehensile: bool, margin: float, binding, mu, nc: int,
                   contact_names: list[str]) -> tuple[list[str], str | None]:
    """Why a grasp is not force closure (ERRATA E3: G onto and prehensile), naming the binding
    contact; (messages, that contact's name or None).  Planar and spatial analyses share it."""
    msgs, who = [], None
    if rank < full:
        msgs.append(f"not force closure: G is not onto (rank {rank} < {full}), so some wrench on the object "
                    "cannot be resisted (ERRATA E3)")
    if not prehensile:
        who = contact_names[binding] if binding is not None and binding < len(contact_names) else "?"
        if np.any(contact_mus(mu, nc) <= 0):
            msgs.append(f"not prehensile: with mu = 0 the friction cones have no interior (contact '{who}')")
        else:
            msgs.append(f"not prehensile: no internal force lies strictly inside every friction cone "
                        f"(best margin {margin:.3g}); the binding cone is contact '{who}'")
    return msgs, who


def analyze(G: np.ndarray, Jbar: np.ndarray, points: np.ndarray, normals: np.ndarray, mu,
            state, contact_names: list[str]) -> GraspReport:
    """All of Section 3 at one configuration; ``mu`` is one friction coefficient or one per
    contact."""
    r = rank_G(G)
    pre, margin, binding = prehensility(G, normals, mu)
    onto = r == 3
    fc = bool(onto and pre)
    sv = np.linalg.svd(G @ np.linalg.inv(Jbar).T, compute_uv=False)
    msgs, _ = grasp_messages(r, 3, pre, margin, binding, mu, len(normals), contact_names)
    return GraspReport(
        state=[float(v) for v in state], rank_G=r, prehensile=bool(pre), prehensility_margin=float(margin),
        force_closure=fc, manipulability_index=float(sv.min()), force_closure_index=float(sv.max()),
        epsilon_l1=float(epsilon_l1(points, normals, mu)) if fc else 0.0,
        cond_jbar=float(np.linalg.cond(Jbar)), messages=msgs)


def analyze_state(c, man: dict, x: np.ndarray, params: np.ndarray) -> GraspReport:
    """Analysis at state x from the compiled functions ``c`` (CFunctions), each contact with its
    finger's friction coefficient (model.json ``fingers[i].mu``, else ``mu``)."""
    nc, nq = man["nc"], man["nq"]
    G = c.grasp_map(x, params).reshape(3, 2 * nc)
    J = c.hand_jacobian(x, params).reshape(2 * nc, nq)
    fr = c.contact_frames(x, params).reshape(nc, 4)
    points = fr[:, :2] - x[0:2]
    return analyze(G, J, points, fr[:, 2:], contact_mu(man), x, [f["name"] for f in man["fingers"]])
