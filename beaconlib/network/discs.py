"""Fine-grained localization by disc classification (seed 003, Fig. 2).

k x k discs of radius R cover the bounding box of the training positions (Fig. 2; ``area``
gives another rectangle, e.g. the whole field as in Sec. 3.3's analysis); one SVM per disc
says whether a point lies in it, and the estimate is the centroid of the centres of the
discs that claim the point (decision value > 0). The paper's formula leaves a point that no
disc claims undefined; here it gets the centre of the disc with the largest decision value
(``unclaimed="largest-decision"``) or the centre of the disc grid (``"grid-centre"``).

The SVM: with ``intercept=False`` the paper's f(x) = sum_i alpha_i y_i K(x_i, x), no bias,
from the box-constrained dual (``beaconlib.network.svm``), all discs solved together; with
``intercept=True`` scikit-learn's ``SVC`` (which always fits a bias). ``kernel`` is
"precomputed" (X is the kernel matrix: train x train for fit, test x train for predict) or
"rbf" (X are feature vectors; ``gamma`` as SVC's, "scale", "auto" or a number)."""

from __future__ import annotations

import numpy as np
from sklearn.metrics.pairwise import rbf_kernel
from sklearn.svm import SVC

from beaconlib import interrupt
from beaconlib.network.svm import solve_no_bias

UNCLAIMED = ("largest-decision", "grid-centre")


def disc_centres(positions: np.ndarray, per_side: int, area: tuple | None = None) -> np.ndarray:
    """A per_side x per_side grid of centres over ``area`` ((lo, hi) corners), by default
    the bounding box of ``positions`` (Fig. 2, step (1))."""
    lo, hi = (positions.min(0), positions.max(0)) if area is None else (np.asarray(area[0]), np.asarray(area[1]))
    xs = np.linspace(lo[0], hi[0], per_side)
    ys = np.linspace(lo[1], hi[1], per_side)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], 1)


def _rbf_gamma(X: np.ndarray, gamma: float | str) -> float:
    """SVC's meaning of ``gamma``."""
    if gamma == "scale":
        var = float(X.var())
        return 1.0 / (X.shape[1] * var) if var > 0 else 1.0
    if gamma == "auto":
        return 1.0 / X.shape[1]
    return float(gamma)


class DiscLocalizer:
    """``fit(X, positions)`` / ``predict(X)``; with ``kernel="precomputed"`` X is the
    kernel matrix (train x train for fit, test x train for predict)."""

    def __init__(
        self, discs_per_side: int = 10, radius: float | None = None, C: float = 10.0,
        kernel: str = "rbf", gamma: float | str = "scale", intercept: bool = True,
        unclaimed: str = "largest-decision", tol: float = 1e-9, area: tuple | None = None,
    ):
        if unclaimed not in UNCLAIMED:
            raise ValueError(f"unclaimed must be one of {UNCLAIMED}, got {unclaimed!r}")
        self.discs_per_side = discs_per_side
        self.radius = radius
        self.C = C
        self.kernel = kernel
        self.gamma = gamma
        self.intercept = intercept
        self.unclaimed = unclaimed
        self.tol = tol
        self.area = area

    def _train_kernel(self, X: np.ndarray) -> np.ndarray:
        if self.kernel == "precomputed":
            return np.asarray(X, dtype=np.float64)
        if self.kernel != "rbf":
            raise ValueError(f"kernel must be 'precomputed' or 'rbf' without an intercept, got {self.kernel!r}")
        self.X_ = np.asarray(X, dtype=np.float64)
        self.gamma_ = _rbf_gamma(self.X_, self.gamma)
        return rbf_kernel(self.X_, gamma=self.gamma_)

    def _test_kernel(self, X: np.ndarray) -> np.ndarray:
        if self.kernel == "precomputed":
            return np.asarray(X, dtype=np.float64)
        return rbf_kernel(np.asarray(X, dtype=np.float64), self.X_, gamma=self.gamma_)

    def fit(self, X: np.ndarray, positions: np.ndarray) -> DiscLocalizer:
        positions = np.asarray(positions, dtype=np.float64)
        self.centres_ = disc_centres(positions, self.discs_per_side, self.area)
        lo, hi = self.centres_.min(0), self.centres_.max(0)
        spacing = float((hi - lo).max()) / max(self.discs_per_side - 1, 1)
        self.radius_ = self.radius if self.radius is not None else 1.5 * spacing
        self.grid_centre_ = (lo + hi) / 2
        inside = np.hypot(*(positions[:, None, :] - self.centres_[None]).transpose(2, 0, 1)) <= self.radius_
        constant = inside.all(0) | ~inside.any(0)  # a disc holding all or none: a constant answer
        self.models_: list = []
        if self.intercept:
            for j in range(len(self.centres_)):
                interrupt.check()
                if constant[j]:
                    self.models_.append(bool(inside[:, j].all()))
                    continue
                model = SVC(C=self.C, kernel=self.kernel, gamma=self.gamma)
                model.fit(X, inside[:, j].astype(int))
                self.models_.append(model)
            return self
        K = self._train_kernel(X)
        self.trained_ = np.flatnonzero(~constant)
        self.constant_ = {int(j): bool(inside[:, j].all()) for j in np.flatnonzero(constant)}
        Y = np.where(inside[:, self.trained_], 1.0, -1.0)
        result = solve_no_bias(K, Y, self.C, tol=self.tol)
        self.coef_ = result.coef  # (n, trained discs): f = K(x, train) @ coef, no bias
        self.alpha_ = result.alpha
        self.solver_ = {"sweeps": result.sweeps, "max_violation": result.max_violation,
                        "converged": result.converged}
        self.models_ = [self.constant_.get(j, "svm") for j in range(len(self.centres_))]
        return self

    def decision(self, X: np.ndarray) -> np.ndarray:
        """(N, k^2) decision values, positive = inside the disc."""
        out = np.empty((len(X), len(self.models_)))
        if not self.intercept:
            out[:, self.trained_] = self._test_kernel(X) @ self.coef_
            for j, value in self.constant_.items():
                out[:, j] = 1.0 if value else -1.0
            return out
        for j, model in enumerate(self.models_):
            interrupt.check()
            if isinstance(model, bool):
                out[:, j] = 1.0 if model else -1.0
            else:
                out[:, j] = model.decision_function(X)
        return out

    def estimate(self, decision: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(estimates (N, 2), number of discs claiming each point) from decision values."""
        claims = decision > 0
        counts = claims.sum(1)
        centroid = claims @ self.centres_ / np.maximum(counts, 1)[:, None]
        if self.unclaimed == "largest-decision":
            fallback = self.centres_[decision.argmax(1)]
        else:
            fallback = np.broadcast_to(self.grid_centre_, centroid.shape)
        return np.where(counts[:, None] > 0, centroid, fallback), counts

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.estimate(self.decision(X))[0]
