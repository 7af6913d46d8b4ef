"""How large a kNN fingerprint database may be, checked before any fingerprint is simulated
(numpy-free arithmetic: ``beaconlib.runnable`` calls it at submit, without torch)."""

from __future__ import annotations

from beaconlib.errors import BeaconLabError
from beaconlib.sim.maps import FloorPlan

# ~25M fingerprints x 8 channels is ~1 GB of features, before the search tree
MAX_FINGERPRINTS = 25_000_000
# the validation grid is offset from the training grid (no validation point is a fingerprint)
VALIDATION_STEP_FACTOR = 1.37


def check_database_sizes(plan: FloorPlan, knn) -> None:
    """The kNN training and validation grids, before either is simulated."""
    for step, draws, name in (
        (knn.fingerprint_step, knn.fingerprint_draws, "fingerprint_draws"),
        (knn.fingerprint_step * VALIDATION_STEP_FACTOR, knn.validation_draws, "validation_draws"),
    ):
        count = plan.width * plan.height / step**2 * draws
        if count > MAX_FINGERPRINTS:
            raise BeaconLabError("inference.knn", f"fingerprint_step {knn.fingerprint_step} x {name} {draws} gives "
                                 f"~{count:,.0f} fingerprints on this map; at most {MAX_FINGERPRINTS:,}")
