"""Grasp analysis of spatial hands (CHS Section 3 in R^3, ERRATA E3): rank of G (6 x 3m),
prehensility decided exactly by a second-order cone program (Clarabel), force closure, the
manipulability and force-closure indices, the Ferrari-Canny L1 quality with each friction cone
linearised by k edges, and cond(J-bar) -- numbers from the generated code's G, J-bar and contact
frames.  Numeric only (NumPy, SciPy, Clarabel); the planar counterpart is ``analysis.py``.

Friction cones: |f_t| <= mu_i f_n with f_n = f . n_i, n_i the unit inward normal of contact i
(docs/interface.md §7.5).  Moments are scaled by the hand size lambda (the largest distance of
a contact point from the object's centre of mass) wherever a rank or a ball in wrench space is
measured, so a 5 cm and a 1 m hand are judged alike."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.spatial import ConvexHull, QhullError

from ..layout import Layout
from .analysis import GraspReport, contact_mus, grasp_messages
from .simulate import contact_mu

RANK_TOL = 1e-9
INTERIOR_TOL = 1e-7  # on the SOCP margin; the forces are normalised by sum f_n = 1
DEFAULT_EDGES = 8
EDGE_SERIES = (4, 8, 16, 32)


def hat(r) -> np.ndarray:
    """The cross-product matrix: hat(r) f = r x f."""
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def grasp_matrix(points: np.ndarray) -> np.ndarray:
    """G (6 x 3m) from contact points relative to the centre of mass (base frame): column block i
    is U_i^T = [I ; hat(r_i)], U_i = [I | -hat(r_i)] (force rows, then moments r x f)."""
    return np.hstack([np.vstack([np.eye(3), hat(p)]) for p in np.asarray(points, float)])


def hand_scale(points: np.ndarray) -> float:
    """lambda = max |r_i|, the moment arm that makes (f, (r x f) / lambda) dimensionally uniform."""
    return max(float(np.max(np.linalg.norm(np.asarray(points, float), axis=1))), 1e-12)


def _scaled(G: np.ndarray, scale: float | None) -> np.ndarray:
    if scale is None:
        return G
    return np.vstack([G[:3], G[3:] / scale])


def rank_G(G: np.ndarray, scale: float | None = None) -> int:
    """Numerical rank of G with its moment rows divided by ``scale`` (the hand size; None: as
    given): singular values above 1e-9 of the largest (at least 1e-9)."""
    s = np.linalg.svd(_scaled(G, scale), compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(1.0, s[0])))


def null_basis(G: np.ndarray, scale: float | None = None) -> np.ndarray:
    """An orthonormal basis of N(G), the internal forces (CHS 3.2); scaling the moment rows does
    not change the null space, only the rank decision."""
    Gs = _scaled(G, scale)
    u, s, vt = np.linalg.svd(Gs)
    r = int(np.sum(s > RANK_TOL * max(1.0, s[0])))
    return vt[r:].T


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (t1, t2) with (t1, t2, n) right-handed orthonormal; t1 is built from the
    base axis least aligned with n, so the basis is a deterministic function of n."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    e = np.eye(3)[int(np.argmin(np.abs(n)))]
    t1 = np.cross(e, n)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def cone_margins(f: np.ndarray, normals: np.ndarray, mu) -> np.ndarray:
    """mu_i f_n,i - |f_t,i| of every contact for stacked forces f (3m)."""
    f = np.asarray(f, float).reshape(-1, 3)
    fn = np.einsum("ij,ij->i", f, normals)
    ft = f - fn[:, None] * normals
    return contact_mus(mu, len(normals)) * fn - np.linalg.norm(ft, axis=1)


def prehensility(G: np.ndarray, normals: np.ndarray, mu, scale: float | None = None
                 ) -> tuple[bool, float, int | None, np.ndarray | None]:
    """Is N(G) intersect int(FC) nonempty (CHS 3.5, 3-D cones)?  Decided by the SOCP

        maximise s  subject to  f = N z,  |f_t,i| <= mu_i f_n,i - s  for every contact,
                                 sum_i f_n,i = 1,  s <= 1,

    (the cone of contact i shrunk by s; the normalisation excludes f = 0 and bounds f), solved by
    Clarabel.  The reported margin is recomputed from the solver's f as min_i(mu_i f_n,i - |f_t,i|),
    a certified lower bound on the optimum.  Returns (prehensile, the margin s, the binding
    contact -- the one whose cone constraint carries the largest multiplier, None when
    prehensile --, the internal force f found or None)."""
    import clarabel

    normals = np.asarray(normals, float)
    nc = len(normals)
    mus = contact_mus(mu, nc)
    N = null_basis(G, scale)
    k = N.shape[1]
    if k == 0:
        return False, float("-inf"), 0, None
    nv = k + 1  # z, s
    rows = []
    b = []
    cones = []
    norm_row = np.zeros(k)
    for i, (n, mu_i) in enumerate(zip(normals, mus)):
        Ni = N[3 * i:3 * i + 3]
        t1, t2 = tangent_basis(n)
        # slack = b - A x in the cone {(t, x1, x2): |x| <= t}: t = mu n.f - s, x = (t1.f, t2.f)
        rows += [np.r_[-mu_i * (n @ Ni), 1.0], np.r_[-(t1 @ Ni), 0.0], np.r_[-(t2 @ Ni), 0.0]]
        b += [0.0, 0.0, 0.0]
        cones.append(clarabel.SecondOrderConeT(3))
        norm_row += n @ Ni
    A = np.vstack([np.r_[norm_row, 0.0], *rows, np.r_[np.zeros(k), 1.0]])
    b = np.r_[1.0, b, 1.0]
    cones = [clarabel.ZeroConeT(1), *cones, clarabel.NonnegativeConeT(1)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    settings.tol_infeas_abs = settings.tol_infeas_rel = 1e-10
    q = np.r_[np.zeros(k), -1.0]
    solver = clarabel.DefaultSolver(sparse.csc_matrix((nv, nv)), q, sparse.csc_matrix(A), b, cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    if "Infeasible" in status and "Dual" not in status:  # sum f_n = 1 impossible on N(G)
        return False, float("-inf"), 0, None
    z = np.asarray(sol.x)[:k]
    if not np.all(np.isfinite(z)):
        return False, float("-inf"), 0, None
    f = N @ z
    margins = cone_margins(f, normals, mus)
    s = float(np.min(margins))
    if np.any(mus <= 0):  # a frictionless cone is a ray: no interior
        return False, min(s, 0.0), int(np.argmax(mus <= 0)), f
    ok = s > INTERIOR_TOL
    if ok:
        return True, s, None, f
    duals = np.asarray(sol.z)[1:1 + 3 * nc].reshape(nc, 3)[:, 0]
    binding = int(np.argmax(duals)) if np.all(np.isfinite(duals)) else int(np.argmin(margins))
    return False, s, binding, f


def primitive_wrenches(points: np.ndarray, normals: np.ndarray, mu, edges: int = DEFAULT_EDGES,
                       scale: float | None = None) -> np.ndarray:
    """(f, (r x f) / lambda) for the ``edges`` edges f = n + mu_i (cos a t1 + sin a t2),
    a = 2 pi j / edges, of every contact's cone (the cone linearised from inside; edge sets for
    k and 2k are nested), r relative to the centre of mass, lambda = ``scale`` or max |r|."""
    lam = hand_scale(points) if scale is None else scale
    W = []
    ang = 2 * np.pi * np.arange(edges) / edges
    for p, n, mu_i in zip(np.asarray(points, float), np.asarray(normals, float), contact_mus(mu, len(normals))):
        t1, t2 = tangent_basis(n)
        for a in ang:
            f = n + mu_i * (np.cos(a) * t1 + np.sin(a) * t2)
            W.append(np.r_[f, np.cross(p, f) / lam])
    return np.array(W)


def epsilon_l1(points: np.ndarray, normals: np.ndarray, mu, edges: int = DEFAULT_EDGES,
               scale: float | None = None) -> float:
    """Radius of the largest origin-centred ball inside the convex hull (qhull, 6-D) of the
    primitive wrenches; 0 when the origin is not strictly inside (no force closure)."""
    W = primitive_wrenches(points, normals, mu, edges, scale)
    try:
        hull = ConvexHull(W)
    except QhullError:
        return 0.0  # degenerate hull (flat): no interior, no force closure
    return float(max(0.0, np.min(-hull.equations[:, -1])))


@dataclass
class GraspReport3D(GraspReport):
    """The planar report's fields (``analysis.GraspReport``) and what the cones by k edges add."""

    binding_contact: str | None = None
    edges: int = DEFAULT_EDGES
    epsilon_by_edges: dict = field(default_factory=dict)
    hand_size: float = 0.0


def analyze(G: np.ndarray, Jbar: np.ndarray, points: np.ndarray, normals: np.ndarray, mu, state,
            contact_names: list[str], edges: int = DEFAULT_EDGES, edge_series=()) -> GraspReport3D:
    """All of Section 3 at one spatial configuration; ``mu`` one friction coefficient or one per
    contact; ``edge_series``: also epsilon for these numbers of cone edges."""
    lam = hand_scale(points)
    r = rank_G(G, lam)
    pre, margin, binding, _ = prehensility(G, normals, mu, lam)
    onto = r == 6
    fc = bool(onto and pre)
    sv = np.linalg.svd(G @ np.linalg.inv(Jbar).T, compute_uv=False)
    msgs, who = grasp_messages(r, 6, pre, margin, binding, mu, len(normals), contact_names)
    eps = {int(k): (float(epsilon_l1(points, normals, mu, k, lam)) if fc else 0.0) for k in edge_series}
    return GraspReport3D(
        state=[float(v) for v in state], rank_G=r, prehensile=bool(pre), prehensility_margin=float(margin),
        force_closure=fc, manipulability_index=float(sv.min()), force_closure_index=float(sv.max()),
        epsilon_l1=eps[edges] if edges in eps else (float(epsilon_l1(points, normals, mu, edges, lam)) if fc else 0.0),
        cond_jbar=float(np.linalg.cond(Jbar)), binding_contact=who, edges=int(edges),
        epsilon_by_edges={str(k): v for k, v in eps.items()}, hand_size=lam, messages=msgs)


def evaluate(c, man: dict, x: np.ndarray, params: np.ndarray):
    """(G, J-bar, contact points relative to the centre of mass, inward normals) at state x from
    the compiled functions ``c``, shaped by the hand's layout."""
    lay = Layout.from_manifest(man)
    z = lay.sizes()
    G = np.asarray(c.grasp_map(x, params)).reshape(z["g_rows"], z["g_cols"])
    J = np.asarray(c.hand_jacobian(x, params)).reshape(z["jbar_rows"], lay.nq)
    fr = np.asarray(c.contact_frames(x, params)).reshape(lay.nc, 6)
    points = fr[:, :3] - np.asarray(x)[lay.state["position"]]
    return G, J, points, fr[:, 3:]


def analyze_state(c, man: dict, x: np.ndarray, params: np.ndarray, edges: int = DEFAULT_EDGES,
                  edge_series=()) -> GraspReport3D:
    """Analysis at state x from the compiled functions ``c`` (CFunctions), each contact with its
    finger's friction coefficient (model.json ``fingers[i].mu``, else ``mu``)."""
    G, J, points, normals = evaluate(c, man, x, params)
    return analyze(G, J, points, normals, contact_mu(man), x, [f["name"] for f in man["fingers"]],
                   edges, edge_series)
