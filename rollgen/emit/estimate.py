"""NAME_estimate (planar hands): its settings and its worst-case cost.

The function is written in C in templates/c/source.c.jinja around two symbolic kernels
(model/estimate.py), which share the trigonometry of the joint angles and of the iterate:
``NAME_estimate_predict`` (once per call: the Euler prediction by the rolling rates at the
previous estimate, Xdot and the rates there with the measured q and qdot, the trapezoidal
prediction) and ``NAME_estimate_step`` (per damped Gauss-Newton step: the residual of the contact
constraints (CHS 2.6, 2.10), its Jacobian, the weighted normal equations and their unrolled
Cholesky solve, then Xdot by least squares on Jbar qdot = G^T Xdot (CHS 3.1, 3.8) at the new
iterate).  This module holds what the C header, the C source and model.json say about it."""

from __future__ import annotations

SETTINGS = {  # emitted as overridable macros NAME_ESTIMATE_<KEY>, per precision
    "ITERATIONS": {"double": 6, "float": 6},  # damped Gauss-Newton steps at most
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
KERNELS = ("estimate_predict", "estimate_step")


def kernel_programs(model) -> dict:
    """{kernel name: straight-line program} of the estimate's kernels (built once per model)."""
    from .program import build_graph_program

    key = "estimate_programs"
    if key not in model.cache:
        model.cache[key] = {k: build_graph_program(model.graph, model.kernels[k]) for k in KERNELS}
    return model.cache[key]


def worst_ops(model, real: str = "double") -> int:
    """Operations of one NAME_estimate call when every step is taken: the prediction kernel once,
    the step kernel NAME_ESTIMATE_ITERATIONS times (each kernel's operations after CSE; the
    sincos calls count as one operation each)."""
    ops = {k: p.ops for k, p in kernel_programs(model).items()}
    return ops["estimate_predict"] + SETTINGS["ITERATIONS"][real] * ops["estimate_step"]
