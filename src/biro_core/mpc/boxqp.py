"""A dense convex QP with box constraints, min ½xᵀHx + gᵀx, lb ≤ x ≤ ub, by a primal active set.

The condensed tracking problem has only bounds on the forces, and N ≤ ~100 unknowns: one solve
of the free block per iteration is a few tens of µs. Each iteration adds the bound that blocks the
Newton step or releases the bound with the most wrong-signed multiplier (the textbook primal method,
finite and monotone). Before it, a few rounds guess the whole active set at once, and the last
step's active set warm-starts both, so most steps need one or two solves.
"""

from __future__ import annotations

import numpy as np

FAST_ROUNDS = 6


class QpFailure(RuntimeError):
    """The QP gave no solution within its iterations (the caller falls back)."""


def solve_box_qp(
    h: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray, active0: np.ndarray | None = None,
    max_iter: int | None = None, tol: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray]:
    """(x, active) where active is −1 at the lower bound, +1 at the upper, 0 free. `active0` warm-starts."""
    n = g.size
    act = np.zeros(n, dtype=np.int8) if active0 is None else active0.copy()
    for _ in range(FAST_ROUNDS):  # a guess of the whole active set at once: fix every violated bound,
        x = _free_solution(h, g, lb, ub, act)  # release every wrong-signed one; exact when it settles
        low, high = (act == 0) & (x < lb), (act == 0) & (x > ub)
        grad = h @ x + g
        wrong = ((act < 0) & (grad < -tol)) | ((act > 0) & (grad > tol))
        if not (low.any() or high.any() or wrong.any()):
            return x, act
        act[low], act[high], act[wrong] = -1, 1, 0
    x = _free_solution(h, g, lb, ub, act)
    # then the textbook method from that guess; start feasible: clip, and fix at the bound what the clip moved
    act[(act == 0) & (x <= lb)], act[(act == 0) & (x >= ub)] = -1, 1
    x = np.clip(x, lb, ub)
    for _ in range(max_iter or 3 * n + 10):
        target = _free_solution(h, g, lb, ub, act)
        step = target - x
        free = act == 0
        alpha, block = 1.0, -1
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(free & (step < -tol), (lb - x) / step, np.where(free & (step > tol), (ub - x) / step,
                                                                            np.inf))
        if ratio.size and np.min(ratio) < 1.0:
            block = int(np.argmin(ratio))
            alpha = max(0.0, float(ratio[block]))
        x = x + alpha * step
        if block >= 0:
            act[block] = -1 if step[block] < 0 else 1
            x[block] = lb[block] if act[block] < 0 else ub[block]
            continue
        grad = h @ x + g  # at a bound the multiplier is ±grad: release the most wrong-signed one
        wrong = np.where(act < 0, -grad, np.where(act > 0, grad, 0.0))
        i = int(np.argmax(wrong))
        if wrong[i] <= tol * (1.0 + np.abs(grad).max()):
            return x, act
        act[i] = 0
    raise QpFailure(f"box QP: no solution in {max_iter or 3 * n + 10} iterations")


def _free_solution(h: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray, act: np.ndarray) -> np.ndarray:
    """The minimiser with the active bounds fixed and the rest free (unconstrained in them)."""
    x = np.where(act < 0, lb, np.where(act > 0, ub, 0.0))
    free = act == 0
    if free.any():
        fixed = ~free
        rhs = -g[free]
        if fixed.any():
            rhs = rhs - h[np.ix_(free, fixed)] @ x[fixed]
        x[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)  # SPD; LAPACK without scipy's per-call checks
    return x
