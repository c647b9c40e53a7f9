"""The small exact QP of the optimal internal force, in NumPy (the reference the generated C and
CasADi implement the same way).

    minimise |y|^2  subject to  C y >= d        (C: m x k, k <= 5)

Exact by enumeration of active sets: the optimum is y = C_S^T (C_S C_S^T)^-1 d_S for some set S
of at most k linearly independent rows, and every primal-feasible candidate of that form has a
norm >= the optimum's -- so the feasible candidate of least norm is the solution.  A fixed,
deterministic number of small solves; no iteration.  When no candidate is feasible the problem
is infeasible and the result minimises the worst violation max_r (d_r - C_r y): the LP
min t s.t. C y + t >= d, solved the same way over vertices (k + 1 active rows).
"""

from __future__ import annotations

from functools import lru_cache
from itertools import combinations

import numpy as np

TOL = 1e-9


def min_norm_qp(C: np.ndarray, d: np.ndarray, tol: float = TOL) -> tuple[np.ndarray, int]:
    """(y, status): status 0 when feasible, 1 when infeasible (y then minimises the worst
    violation, ties broken by the smaller norm)."""
    C = np.asarray(C, float)
    d = np.asarray(d, float)
    m, k = C.shape
    slack = tol * (1.0 + np.abs(d))
    best, best_n = None, np.inf
    for s in range(k + 1):
        for S in combinations(range(m), s):
            if s == 0:
                y = np.zeros(k)
            else:
                Cs = C[list(S)]
                A = Cs @ Cs.T
                if abs(np.linalg.det(A)) <= 1e-14 * max(1.0, np.max(np.abs(A))) ** s:
                    continue
                y = Cs.T @ np.linalg.solve(A, d[list(S)])
            if np.all(C @ y >= d - slack):
                n = float(y @ y)
                if n < best_n * (1 - 1e-12) - 1e-300:
                    best, best_n = y, n
    if best is not None:
        return best, 0
    best_t, best = np.inf, np.zeros(k)
    ones = np.ones((m, 1))
    Ct = np.hstack([C, ones])
    for S in combinations(range(m), k + 1):
        A = Ct[list(S)]
        if abs(np.linalg.det(A)) <= 1e-14:
            continue
        sol = np.linalg.solve(A, d[list(S)])
        y, t = sol[:k], sol[k]
        if np.all(C @ y + t >= d - slack) and t < best_t - 1e-12 * (1 + abs(t)):
            best_t, best = t, y
    return best, 1


@lru_cache(maxsize=64)
def _solve_cached(k: int, m: int, args: tuple) -> tuple:
    C = np.array(args[: m * k]).reshape(m, k)
    d = np.array(args[m * k:])
    y, status = min_norm_qp(C, d)
    return tuple(y) + (status,)


def qp_component(i, k, m, *args) -> float:
    """Component i of the QP solution (i = -1: the status), for the lambdified model."""
    out = _solve_cached(int(k), int(m), tuple(float(a) for a in args))
    return float(out[int(i)] if int(i) >= 0 else out[-1])
