"""Fine-grained localization by disc classification (seed 003, Fig. 2).

k x k discs of radius R cover the bounding box of the training positions; one SVM per disc
(scikit-learn ``SVC``, RBF or precomputed kernel) says whether a point lies in it, and the
estimate is the centroid of the centres of the discs that claim the point. A point no disc
claims falls back to the centre of the disc with the largest decision value."""

from __future__ import annotations

import numpy as np
from sklearn.svm import SVC

from beaconlib import interrupt


def disc_centres(positions: np.ndarray, per_side: int) -> np.ndarray:
    lo, hi = positions.min(0), positions.max(0)
    xs = np.linspace(lo[0], hi[0], per_side)
    ys = np.linspace(lo[1], hi[1], per_side)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], 1)


class DiscLocalizer:
    """``fit(X, positions)`` / ``predict(X)``; with ``kernel="precomputed"`` X is the
    kernel matrix (train x train for fit, test x train for predict)."""

    def __init__(
        self, discs_per_side: int = 10, radius: float | None = None, C: float = 10.0,
        kernel: str = "rbf", gamma: float | str = "scale",
    ):
        self.discs_per_side = discs_per_side
        self.radius = radius
        self.C = C
        self.kernel = kernel
        self.gamma = gamma

    def fit(self, X: np.ndarray, positions: np.ndarray) -> DiscLocalizer:
        positions = np.asarray(positions, dtype=np.float64)
        self.centres_ = disc_centres(positions, self.discs_per_side)
        extent = positions.max(0) - positions.min(0)
        spacing = float(extent.max()) / max(self.discs_per_side - 1, 1)
        self.radius_ = self.radius if self.radius is not None else 1.5 * spacing
        self.models_ = []
        for centre in self.centres_:
            interrupt.check()
            inside = np.hypot(*(positions - centre).T) <= self.radius_
            if inside.all() or not inside.any():
                self.models_.append(bool(inside.all()))  # constant answer
                continue
            model = SVC(C=self.C, kernel=self.kernel, gamma=self.gamma)
            model.fit(X, inside.astype(int))
            self.models_.append(model)
        return self

    def decision(self, X: np.ndarray) -> np.ndarray:
        """(N, k^2) decision values, positive = inside the disc."""
        out = np.empty((len(X), len(self.models_)))
        for j, model in enumerate(self.models_):
            interrupt.check()
            if isinstance(model, bool):
                out[:, j] = 1.0 if model else -1.0
            else:
                out[:, j] = model.decision_function(X)
        return out

    def predict(self, X: np.ndarray) -> np.ndarray:
        decision = self.decision(X)
        claims = decision > 0
        counts = claims.sum(1, keepdims=True)
        centroid = claims @ self.centres_ / np.maximum(counts, 1)
        fallback = self.centres_[decision.argmax(1)]
        return np.where(counts > 0, centroid, fallback)
