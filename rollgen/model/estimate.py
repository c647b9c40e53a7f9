"""The state estimate's Gauss-Newton step (planar hands), as one symbolic kernel.

``NAME_estimate`` (templates/c/source.c.jinja, docs/interface.md §3.2.1) finds the object pose
X and the contact coordinates xi_o, xi_f from measured joint angles q by damped Gauss-Newton
steps on the contact constraints (CHS 2.6, 2.10).  One step is built here as a straight-line
program over the hand's graph -- the residual, its Jacobian, the weighted normal equations and
their unrolled Cholesky solve share every intermediate (the trigonometry of q, theta and xi
included) -- and emitted as a static kernel, as the internal-force solver's iterations are.

With z = (x, y, theta, xi_o (NC), xi_f (NC)), r(z; q) the residual of the contact constraints,
W and D the weights that measure point rows and positions in hand lengths (1/L, normals and
angles 1):

    minimise |W r(z)|^2 + lambda |D (z - z_p)|^2 + w_X |D_X (X - X_meas)|^2
    step:    (J^T W^2 J + lambda D^2 + w_X D_X^2) dz = -(J^T W^2 r + lambda D^2 (z - z_p)
                                                        + w_X D_X^2 (X - X_meas))

with J = dr/dz (``constraint_jacobian``).  The unknowns are ordered contact by contact, then X:
contact i's rows depend only on X and its own (xi_o,i, xi_f,i), so the matrix is an arrow whose
Cholesky factor has no fill-in.  lambda > 0 makes it positive definite whatever J."""

from __future__ import annotations

import sympy

from .graph import Graph
from .linalg import cholesky_solve

# the kernel's weights input: [1/L, lambda (NAME_ESTIMATE_DAMPING), w_X (NAME_ESTIMATE_POSE_WEIGHT, 0 without a pose)]
WEIGHTS = ("inv_length", "damping", "pose_weight")


def gauss_newton_step(g: Graph, residual: sympy.Matrix, jac: sympy.Matrix, z: list, z_pred: list, pose_meas: list,
                      weights: list) -> tuple[sympy.Matrix, sympy.Expr, sympy.Expr]:
    """One damped Gauss-Newton step of the estimate (see the module's docstring).

    Inputs: the residual r (4 NC: per contact p_o - p_f, then n_o + n_f) and its Jacobian with
    respect to z (4 NC x (3 + 2 NC)), the unknowns z at which both are taken, the prediction z_p,
    the measured pose X_meas (3), and ``weights`` = [1/L, lambda, w_X].
    Outputs: z + dz (3 + 2 NC, z's order), max |D dz| (the step in hand lengths and radians) and
    max |W r| (the residual at z, in hand lengths).
    Example: one contact-free unknown (a row of zeros in J) moves to its prediction in one step."""
    inv_l, lam, w_x = weights
    nz, nr = len(z), residual.rows
    nc = (nz - 3) // 2
    d = [inv_l, inv_l] + [sympy.Integer(1)] * (nz - 2)  # positions in hand lengths, angles and xi as they are
    w = [inv_l if (k % 4) < 2 else sympy.Integer(1) for k in range(nr)]  # point rows, then normal rows
    order = [v for i in range(nc) for v in (3 + i, 3 + nc + i)] + [0, 1, 2]  # contact by contact, then X
    with g.stage("estimate: one damped Gauss-Newton step on the contact constraints (CHS 2.6, 2.10): "
                 "(J^T W^2 J + lambda D^2 + w_X D_X^2) dz = -gradient"):
        wr = [g.let(f"est_wr{k}", w[k] * residual[k]) for k in range(nr)]
        wj = [[g.let(f"est_wj{k}_{c}", w[k] * jac[k, c]) if jac[k, c] != 0 else sympy.Integer(0) for c in range(nz)]
              for k in range(nr)]
        n = len(order)
        H = sympy.zeros(n, n)
        rhs = sympy.zeros(n, 1)
        for a, ca in enumerate(order):
            prior = lam * d[ca] ** 2
            grad = prior * (z[ca] - z_pred[ca])
            if ca < 3:
                prior += w_x * d[ca] ** 2
                grad += w_x * d[ca] ** 2 * (z[ca] - pose_meas[ca])
            rhs[a] = g.let(f"est_g{a}", -(sympy.Add(*[wj[k][ca] * wr[k] for k in range(nr)]) + grad))
            for b_, cb in enumerate(order[: a + 1]):
                e = sympy.Add(*[wj[k][ca] * wj[k][cb] for k in range(nr)]) + (prior if a == b_ else 0)
                H[a, b_] = H[b_, a] = g.let(f"est_H{b_}_{a}", e) if e != 0 else sympy.Integer(0)
        dz_ordered = cholesky_solve(g, H, rhs, "est_L")
        dz = [sympy.Integer(0)] * nz
        for a, ca in enumerate(order):
            dz[ca] = dz_ordered[a]
        z_new = sympy.Matrix([g.let(f"est_z{c}", z[c] + dz[c]) for c in range(nz)])
        step = sympy.Max(*[sympy.Abs(d[c] * dz[c]) for c in range(nz)], evaluate=False)
        rmax = sympy.Max(*[sympy.Abs(e) for e in wr], evaluate=False)
    return z_new, step, rmax
