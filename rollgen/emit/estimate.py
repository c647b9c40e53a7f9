"""NAME_estimate (planar hands): its settings and its worst-case cost.

The function is written in C in templates/c/source.c.jinja around one symbolic kernel,
``NAME_estimate_step`` (model/estimate.py: the residual of the contact constraints (CHS 2.6,
2.10), its Jacobian, the weighted normal equations and their unrolled Cholesky solve as one
straight-line program): damped Gauss-Newton steps from a prediction by the rolling rates, two
passes (Euler, then trapezoidal prediction), then Xdot by least squares on Jbar qdot = G^T Xdot
(CHS 3.1, 3.8).  This module holds what the C header, the C source and model.json say about it."""

from __future__ import annotations

SETTINGS = {  # emitted as overridable macros NAME_ESTIMATE_<KEY>, per precision
    "ITERATIONS": {"double": 6, "float": 6},  # damped Gauss-Newton steps per pass at most
    # a step below this (positions in hand lengths) has converged: Gauss-Newton converges quadratically
    # here (the constraints can be met), so the error after a step of size s is of order s^2 (1e-10, 1e-6)
    "TOL": {"double": 1e-5, "float": 1e-3},
    # the prediction's weight against the constraints' (points and positions in hand lengths): it
    # fixes what the constraints leave free and filters measurement noise (14-bit encoders: a
    # tenth of the pose error of a weight of 1e-10), at a bias of O(dt^3) from exact encoders
    "DAMPING": {"double": 1.0, "float": 1.0},
    "POSE_WEIGHT": {"double": 1.0, "float": 1.0},  # a measured object pose's weight (a camera: coarser than encoders)
    "RESIDUAL": {"double": 1e-2, "float": 1e-2},  # the constraints' residual at the estimate, in hand lengths, at most (soft contacts penetrate)
}
PASSES = 2  # Euler prediction, then trapezoidal


def step_program(model):
    """The straight-line program of the step kernel (built once per model)."""
    from .program import build_graph_program

    key = "estimate_step_program"
    if key not in model.cache:
        model.cache[key] = build_graph_program(model.graph, model.kernels["estimate_step"])
    return model.cache[key]


def worst_ops(ops: dict[str, int], step_ops: int, nc: int, nq: int, real: str = "double") -> int:
    """Operations of one NAME_estimate call when every step is taken: per step the kernel
    (``step_ops``); per pass G, J-bar and the least-squares Xdot; the contact rates twice.
    ``ops``: the operation counts of the generated functions (model.json)."""
    lsq = 2 * (2 * nc) * nq + 2 * 3 * 2 * nc + 2 * 9 * 2 * nc + 30
    per_pass = SETTINGS["ITERATIONS"][real] * step_ops + ops["grasp_map"] + ops["hand_jacobian"] + lsq
    return PASSES * per_pass + 2 * ops["contact_rates"]
