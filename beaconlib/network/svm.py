"""The SVM of seed 003 without an intercept: the box-constrained dual (Eq. (4)).

The paper's discriminant is f(x) = sum_i alpha_i K(x_i, x) (Eq. (2), (3)): no bias term, so
the dual of the hinge-loss SVM has no equality constraint sum_i alpha_i y_i = 0. Eq. (4),
max_{0 <= alpha <= c} 2 sum alpha - sum alpha_i alpha_j y_i y_j K_ij, is (halved) the
problem solved here,

    min_a  1/2 a^T Q a - 1^T a   subject to  0 <= a <= C,   Q = (y y^T) * K,

and f(x) = sum_i a_i y_i K(x_i, x). scikit-learn's ``SVC`` always fits an intercept (it
solves the dual with the equality constraint), hence this solver.

Method: exact coordinate descent (each step minimises the objective along one coordinate
and clips to the box, as in LIBLINEAR's dual solver; it converges for PSD K), with an
active-set polish: once the set of coefficients at a bound settles, the free coefficients
solve Q_FF a_F = 1 - Q_FB a_B exactly, and the result is kept when it is feasible and
satisfies the optimality conditions. Many problems with the same kernel (one per disc)
are solved together, vectorised over the problems.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.svm import SVC

from beaconlib import interrupt

__all__ = ["BoxDualResult", "dual_objective", "projected_gradient", "solve_box_dual", "solve_mirrored", "solve_no_bias"]


@dataclass
class BoxDualResult:
    alpha: np.ndarray  # (n, D) dual coefficients, 0 <= alpha <= C
    coef: np.ndarray  # (n, D) alpha * y: f(x) = K(x, train) @ coef
    sweeps: int
    max_violation: float  # largest projected-gradient entry left (0 at the optimum)
    converged: bool


def dual_objective(K: np.ndarray, y: np.ndarray, alpha: np.ndarray) -> float:
    """1/2 a^T Q a - 1^T a for one problem (y and alpha vectors)."""
    b = alpha * y
    return float(0.5 * b @ K @ b - alpha.sum())


def projected_gradient(grad: np.ndarray, alpha: np.ndarray, C: float) -> np.ndarray:
    """The gradient with the components that point out of the box zeroed."""
    pg = grad.copy()
    pg[(alpha <= 0) & (grad > 0)] = 0.0
    pg[(alpha >= C) & (grad < 0)] = 0.0
    return pg


def _gradient(K: np.ndarray, Y: np.ndarray, coef: np.ndarray) -> np.ndarray:
    return Y * (K @ coef) - 1.0


def _polish(K: np.ndarray, y: np.ndarray, alpha: np.ndarray, C: float, tol: float) -> np.ndarray | None:
    """Solve for the free coefficients with the bounded ones fixed; the polished alpha if
    it is feasible and optimal to ``tol``, else None."""
    free = (alpha > 0) & (alpha < C)
    if not free.any():
        return None
    upper = alpha >= C
    Q = K * np.outer(y, y)
    rhs = 1.0 - Q[np.ix_(free, upper)] @ np.full(int(upper.sum()), C)
    try:
        a_free = np.linalg.solve(Q[np.ix_(free, free)], rhs)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(a_free)) or a_free.min() < 0 or a_free.max() > C:
        return None
    out = np.where(upper, C, 0.0)
    out[free] = a_free
    grad = Q @ out - 1.0
    if np.abs(projected_gradient(grad, out, C)).max() > tol:
        return None
    return out


def solve_box_dual(
    K: np.ndarray, Y: np.ndarray, C: float, *, tol: float = 1e-9, max_sweeps: int = 20_000,
    polish_every: int = 10, alpha0: np.ndarray | None = None,
) -> BoxDualResult:
    """Solve the no-bias SVM dual for each column of ``Y`` (n x D, entries +-1) with the
    same (n x n) kernel ``K`` by coordinate descent (from ``alpha0``, default 0). ``tol``
    bounds the projected gradient at the end, relative to max(1, max K_ii * C) (the scale
    of the gradient)."""
    K = np.asarray(K, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    n, D = Y.shape
    if K.shape != (n, n):
        raise ValueError(f"kernel {K.shape} does not match {n} labels")
    diag = np.diag(K).copy()
    scale = max(1.0, float(np.abs(diag).max()) * C)
    tol_abs = tol * scale
    alpha = np.zeros((n, D)) if alpha0 is None else np.clip(np.asarray(alpha0, dtype=np.float64).reshape(n, D), 0, C)
    f = K @ (alpha * Y)  # K @ coef, kept up to date
    active = np.ones(D, dtype=bool)  # problems still being solved
    violation = np.full(D, np.inf)
    sweeps = 0
    while active.any() and sweeps < max_sweeps:
        interrupt.check()
        cols = np.flatnonzero(active)
        a, fy, yy = alpha[:, cols], f[:, cols], Y[:, cols]
        for i in range(n):
            g = yy[i] * fy[i] - 1.0
            if diag[i] > 0:
                new = np.clip(a[i] - g / diag[i], 0.0, C)
            else:  # a zero (or, for a non-PSD K, negative) curvature: go to the bound downhill
                new = np.where(g < 0, C, np.where(g > 0, 0.0, a[i]))
            step = (new - a[i]) * yy[i]
            if np.any(step):
                fy += np.outer(K[:, i], step)
                a[i] = new
        sweeps += 1
        coef = a * yy
        fy = K @ coef  # refresh: no drift from the rank-one updates
        pg = projected_gradient(yy * fy - 1.0, a, C)
        viol = np.abs(pg).max(0)
        if sweeps % polish_every == 0:
            for j in np.flatnonzero(viol > tol_abs):
                polished = _polish(K, yy[:, j], a[:, j], C, tol_abs)
                if polished is not None:
                    a[:, j] = polished
                    fy[:, j] = K @ (polished * yy[:, j])
                    viol[j] = np.abs(projected_gradient(yy[:, j] * fy[:, j] - 1.0, polished, C)).max()
        alpha[:, cols], f[:, cols] = a, fy
        violation[cols] = viol
        active[cols] = viol > tol_abs
    coef = alpha * Y
    final = np.abs(projected_gradient(_gradient(K, Y, coef), alpha, C)).max(0) if n else np.zeros(D)
    return BoxDualResult(alpha=alpha, coef=coef, sweeps=sweeps, max_violation=float(final.max(initial=0.0)),
                         converged=bool((final <= tol_abs).all()))


def solve_mirrored(K: np.ndarray, y: np.ndarray, C: float, *, tol: float = 1e-8):
    """The same no-bias dual through libsvm (scikit-learn's SVC), exactly: SVC on the
    mirrored set {(x_i, y_i)} + {(-x_i, -y_i)} (kernel [[K, -K], [-K, K]]) with C/2.
    Its dual, in a = (a, a'), has Q' = [[Q, Q], [Q, Q]], so it depends on a + a' = alpha
    alone, with box [0, C]; the equality constraint sum (a - a') y = 0 always holds at
    a = a' = alpha / 2, so it constrains nothing. Hence alpha = a + a' solves the no-bias
    dual, and the SVC's own intercept (0 is among its optimal values, by symmetry) is
    dropped. Returns (alpha, coef)."""
    n = len(y)
    Km = np.block([[K, -K], [-K, K]])
    ym = np.concatenate([y, -y])
    svm = SVC(C=C / 2, kernel="precomputed", tol=tol, shrinking=True).fit(Km, (ym > 0).astype(int))
    a = np.zeros(2 * n)
    # dual_coef_ = y_k a_k, in the label order of classes_ (0 -> -1, 1 -> +1)
    a[svm.support_] = np.abs(svm.dual_coef_[0])
    alpha = a[:n] + a[n:]
    return alpha, alpha * y


def solve_no_bias(K: np.ndarray, Y: np.ndarray, C: float, *, tol: float = 1e-9, cd_sweeps: int = 50) -> BoxDualResult:
    """The no-bias dual for each column of ``Y``: coordinate descent (exact, fast for the
    small, well-conditioned problems of the paper) for up to ``cd_sweeps`` sweeps; a problem
    not solved by then goes to libsvm on the mirrored set (``solve_mirrored``) and is
    finished by coordinate descent from libsvm's answer. ``max_violation`` says how close
    to optimal the result is, whichever way it came."""
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    result = solve_box_dual(K, Y, C, tol=tol, max_sweeps=cd_sweeps)
    if result.converged:
        return result
    alpha = result.alpha.copy()
    grad = Y * (K @ (alpha * Y)) - 1.0
    scale = max(1.0, float(np.abs(np.diag(K)).max()) * C)
    left = np.flatnonzero(np.abs(projected_gradient(grad, alpha, C)).max(0) > tol * scale)
    start = np.column_stack([solve_mirrored(K, Y[:, j], C)[0] for j in left])
    finish = solve_box_dual(K, Y[:, left], C, tol=tol, max_sweeps=cd_sweeps, alpha0=start)
    alpha[:, left] = finish.alpha
    coef = alpha * Y
    final = np.abs(projected_gradient(Y * (K @ coef) - 1.0, alpha, C)).max(0)
    return BoxDualResult(alpha=alpha, coef=coef, sweeps=result.sweeps + finish.sweeps,
                         max_violation=float(final.max()), converged=bool((final <= tol * scale).all()))
