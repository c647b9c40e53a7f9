"""NAME_estimate (planar hands): its settings and its worst-case cost.

The function itself is written in C in templates/c/source.c.jinja: damped Gauss-Newton steps on
the generated ``NAME_constraint_residual`` and ``NAME_constraint_jacobian`` (CHS 2.6, 2.10) from a
prediction by the rolling rates, two passes (Euler, then trapezoidal prediction), then Xdot by
least squares on Jbar qdot = G^T Xdot (CHS 3.1, 3.8).  This module holds what the C header, the
C source and model.json say about it."""

from __future__ import annotations

SETTINGS = {  # emitted as overridable macros NAME_ESTIMATE_<KEY>, per precision
    "ITERATIONS": {"double": 6, "float": 6},  # damped Gauss-Newton steps per pass at most
    "TOL": {"double": 1e-10, "float": 1e-5},  # a step below this (positions in hand lengths) has converged
    # the prediction's weight against the constraints' (points and positions in hand lengths): it
    # fixes what the constraints leave free and filters measurement noise (14-bit encoders: a
    # tenth of the pose error of a weight of 1e-10), at a bias of O(dt^3) from exact encoders
    "DAMPING": {"double": 1.0, "float": 1.0},
    "POSE_WEIGHT": {"double": 1.0, "float": 1.0},  # a measured object pose's weight (a camera: coarser than encoders)
    "RESIDUAL": {"double": 1e-2, "float": 1e-2},  # the constraints' residual at the estimate, in hand lengths, at most (soft contacts penetrate)
}
PASSES = 2  # Euler prediction, then trapezoidal


def worst_ops(ops: dict[str, int], nc: int, nq: int, real: str = "double") -> int:
    """Operations of one NAME_estimate call when every step is taken: per step the residual, its
    Jacobian, the weighted normal equations (NZ (NZ + 1) / 2 entries of NR products) and the
    Cholesky solve; per pass G, J-bar, the least-squares Xdot and the contact rates.  ``ops``:
    the operation counts of the generated functions (model.json)."""
    nz, nr = 3 + 2 * nc, 4 * nc
    normal = 3 * nr * (nz * (nz + 1) // 2 + nz)
    cholesky = nz ** 3 // 3 + 2 * nz * nz
    step = ops["constraint_residual"] + ops["constraint_jacobian"] + normal + cholesky
    lsq = 2 * (2 * nc) * nq + 2 * 3 * 2 * nc + 2 * 9 * 2 * nc + 30
    per_pass = SETTINGS["ITERATIONS"][real] * step + ops["grasp_map"] + ops["hand_jacobian"] + lsq
    return PASSES * per_pass + 2 * ops["contact_rates"] + ops["constraint_residual"] + 2 * nr
