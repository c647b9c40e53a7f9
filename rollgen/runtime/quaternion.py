"""Unit quaternions Q = (w, x, y, z) (Hamilton, scalar first; docs/interface.md §7.1) for the
runtime: numbers only, no SymPy.  ``rate`` takes any scalars with + and * (NumPy or CasADi), so
the C-free simulation paths and the checks share one formula."""

from __future__ import annotations

import numpy as np


def rate(Q, w) -> list:
    """Q_dot = 1/2 (0, omega) * Q for the base-frame angular velocity omega (4 entries, of the
    scalar type of the inputs).  Example: Q = (1, 0, 0, 0), omega = (0, 0, 2): (0, 0, 0, 1)."""
    return [0.5 * (-w[0] * Q[1] - w[1] * Q[2] - w[2] * Q[3]),
            0.5 * (w[0] * Q[0] + w[1] * Q[3] - w[2] * Q[2]),
            0.5 * (-w[0] * Q[3] + w[1] * Q[0] + w[2] * Q[1]),
            0.5 * (w[0] * Q[2] - w[1] * Q[1] + w[2] * Q[0])]


def rotation(Q) -> np.ndarray:
    """R(Q) (body to base coordinates), Q normalised first.
    Example: Q = (cos a/2, 0, 0, sin a/2) gives Rz(a)."""
    w, x, y, z = np.asarray(Q, float) / np.linalg.norm(Q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def turned(Q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """exp(r) * Q: Q turned by the base-frame rotation vector r (unit quaternions)."""
    a = float(np.linalg.norm(r))
    w, v = np.cos(a / 2), (np.sin(a / 2) / a * r if a > 0 else np.zeros(3))
    q0, qv = Q[0], Q[1:]
    return np.concatenate([[w * q0 - v @ qv], w * qv + q0 * v + np.cross(v, qv)])


def error_angle(Q_d: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in [0, pi]) of R_d R^T for rows of unit quaternions:
    2 atan2(|vec(Q_d Q*)|, |w(Q_d Q*)|), the same for -Q or -Q_d.  Example: Q = (1, 0, 0, 0),
    Q_d = (cos 0.05, sin 0.05, 0, 0) gives 0.1."""
    Q_d, Q = np.atleast_2d(Q_d), np.atleast_2d(Q)
    w = np.sum(Q_d * Q, axis=1)  # scalar part of Q_d * conj(Q)
    v = (Q[:, :1] * Q_d[:, 1:] - Q_d[:, :1] * Q[:, 1:] - np.cross(Q_d[:, 1:], Q[:, 1:]))
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))
