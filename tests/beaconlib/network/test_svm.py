from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from beaconlib.network.svm import dual_objective, projected_gradient, solve_box_dual


def _problem(seed: int, n: int = 30, gamma: float = 0.5):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 5, (n, 2))
    K = np.exp(-gamma * ((x[:, None] - x[None]) ** 2).sum(-1))
    y = np.where(np.hypot(*(x - 2.5).T) < 1.5, 1.0, -1.0)
    return K, y


def _reference(K, y, C):
    """The same box-constrained dual by a general-purpose bounded optimiser."""
    Q = K * np.outer(y, y)
    res = minimize(lambda a: 0.5 * a @ Q @ a - a.sum(), np.zeros(len(y)), jac=lambda a: Q @ a - 1.0,
                   bounds=[(0.0, C)] * len(y), method="L-BFGS-B",
                   options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 50_000, "maxfun": 50_000})
    return res.x


@pytest.mark.parametrize(("seed", "C"), [(0, 10.0), (1, 1.0), (2, 0.05), (3, 1e3)])
def test_solver_matches_a_reference_optimiser(seed, C):
    K, y = _problem(seed)
    result = solve_box_dual(K, y, C)
    alpha = result.alpha[:, 0]
    ref = _reference(K, y, C)
    assert result.converged and result.max_violation < 1e-8
    assert alpha.min() >= 0 and alpha.max() <= C
    # the reference is no better, and (K is positive definite: one optimum) the same point
    assert dual_objective(K, y, alpha) <= dual_objective(K, y, ref) + 1e-10
    assert np.allclose(alpha, ref, atol=1e-5 * max(C, 1.0))
    # optimality: no feasible descent direction
    grad = y * (K @ (alpha * y)) - 1.0
    assert np.abs(projected_gradient(grad, alpha, C)).max() < 1e-8


def test_problems_solved_together_equal_problems_solved_one_by_one():
    K, y = _problem(4)
    rng = np.random.default_rng(5)
    Y = np.column_stack([y, -y, np.where(rng.random(len(y)) < 0.3, 1.0, -1.0)])
    together = solve_box_dual(K, Y, 10.0)
    for j in range(Y.shape[1]):
        alone = solve_box_dual(K, Y[:, j], 10.0)
        assert np.allclose(together.alpha[:, j], alone.alpha[:, 0], atol=1e-9)
    assert np.array_equal(together.coef, together.alpha * Y)


def test_no_equality_constraint():
    """With no bias there is no sum(alpha y) = 0: a problem whose optimum breaks it."""
    K, y = _problem(6)
    alpha = solve_box_dual(K, y, 10.0).alpha[:, 0]
    assert abs(alpha @ y) > 1e-3


def test_positive_semidefinite_kernel_with_zero_rows():
    """A PSD kernel with a zero row (K_ii = 0): that coefficient goes to C (its objective
    is linear, decreasing), the others are solved as without the row."""
    K, y = _problem(7, n=12)
    Kz = np.zeros((13, 13))
    Kz[:12, :12] = K
    yz = np.append(y, 1.0)
    alpha = solve_box_dual(Kz, yz, 3.0).alpha[:, 0]
    assert alpha[12] == 3.0
    assert np.allclose(alpha[:12], solve_box_dual(K, y, 3.0).alpha[:, 0], atol=1e-9)


def test_rank_deficient_kernel_reaches_the_reference_objective():
    """A low-rank (second-tier-like) kernel: the optimum need not be unique, its value is."""
    rng = np.random.default_rng(8)
    F = rng.normal(size=(40, 5))
    K = F @ F.T
    y = np.where(F[:, 0] + 0.3 * rng.normal(size=40) > 0, 1.0, -1.0)
    result = solve_box_dual(K, y, 10.0)
    ref = _reference(K, y, 10.0)
    assert result.converged
    assert dual_objective(K, y, result.alpha[:, 0]) <= dual_objective(K, y, ref) + 1e-8
