"""Localization methods on real survey points, trained on the training part and asked for
the test points' positions: kNN and weighted kNN fingerprinting, seed 003's kernel-SVM
discs on fingerprints, two-step ranging with the fitted path-loss model, and an MLP. Each
returns an (N, 2) estimate per test point; ``beaconlib.survey.metrics`` scores them.
(Sim-to-real, the seed-000 localizer trained on the fitted simulator, is ``sim_to_real``.)

Missing readings: a fingerprint (kNN, SVM, MLP) reads a transmitter not heard as
``missing_dbm`` (-110 dBm by default: the weakest reading the tetam receivers report, so
"not heard" is "as weak as it gets"); ranging leaves it out of the position fit.

Validation: k (kNN) is chosen by grouped cross-validation over the training part
(``validation_folds``): whole spatial blocks (``by: block``, squares of ``block`` metres,
default a quarter of the training extent's longer side) or whole surveyed positions
(``by: point``) are held out together, ``folds`` folds (5), blocks assigned to folds at
random from the spec's seed. A random part of the windows would always pick k = 1 (the
point's own other windows), and holding out single positions still leaves their
neighbours 1 m away, recorded the same day, in the training folds: validation then
favours a small k that the test points, recorded another day, do not. The curve (mean
error per k over every held-out sample) and the chosen k are reported; the model is then
refitted on the whole training set."""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.compose import TransformedTargetRegressor
from sklearn.exceptions import ConvergenceWarning
from sklearn.neighbors import KNeighborsClassifier, KNeighborsRegressor, NearestNeighbors
from sklearn.neural_network import MLPRegressor
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from beaconlib import interrupt
from beaconlib.errors import BeaconLabError
from beaconlib.network.discs import DiscLocalizer
from beaconlib.sim.maps import FloorPlan
from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import PathLossFit, floors_crossed, wall_counts

MISSING_DBM = -110.0
DEFAULT_KS = (1, 2, 3, 5, 8, 12, 20, 30)
VALIDATION_FOLDS = 5
BLOCKS_PER_SIDE = 4  # default block: the training extent's longer side / 4
MIN_RANGES = 3  # heard transmitters a position fit needs; fewer: the centroid of those heard


def fingerprints(survey: Survey, missing_dbm: float = MISSING_DBM) -> np.ndarray:
    """(N, T) dBm with "not heard" as ``missing_dbm``."""
    return np.where(np.isfinite(survey.rssi), survey.rssi, missing_dbm)


def validation_groups(xy: np.ndarray, by: str = "block", block: float | None = None,
                      labels: np.ndarray | None = None) -> tuple[np.ndarray, float | None]:
    """(a group id per sample, the block side in metres or None): its spatial block (squares
    of ``block`` metres from the extent's corner; None: the longer side / ``BLOCKS_PER_SIDE``),
    its distinct position (``by: point``) or its recording (``by: group``: ``labels``)."""
    if by == "group":
        if labels is None:
            raise BeaconLabError("survey.validation.by", "by: group needs the samples' groups")
        return np.unique(np.asarray(labels).astype(str), return_inverse=True)[1].reshape(-1), None
    if by == "point":
        return np.unique(np.round(xy, 6), axis=0, return_inverse=True)[1].reshape(-1), None
    lo = xy.min(0)
    side = float(block) if block is not None else max(float(np.ptp(xy, axis=0).max()) / BLOCKS_PER_SIDE, 1e-6)
    cells = np.floor((xy - lo) / side).astype(np.int64)
    return np.unique(cells, axis=0, return_inverse=True)[1].reshape(-1), side


def resolve_validation(validation: dict, split_by: str, train: Survey) -> dict:
    """The validation scheme ``validation`` names, with ``by: auto`` resolved against the
    split (``SurveyValidationSpec``): ``point`` for a random split (its test positions
    interleave with the training ones, so a block scheme would measure extrapolation to an
    unseen part of the building instead), ``group`` for a split by group when the training
    part holds two or more groups (the test is another recording: one is held out as the
    test will be), else ``point``; an explicit ``group`` on a part with one group holds
    positions out instead."""
    validation = dict(validation)
    groups = len(set(np.asarray(train.group).astype(str)))
    if validation.get("by", "auto") == "auto":
        validation["by"] = "group" if split_by == "group" and groups >= 2 else "point"
    elif validation["by"] == "group" and groups < 2:  # one group left: hold positions out instead
        validation["by"] = "point"
    return validation


def validation_folds(xy: np.ndarray, seed: int, *, by: str = "block", folds: int = VALIDATION_FOLDS,
                     block: float | None = None, labels: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """(the fold of each sample, {"by", "folds", "block_m", "groups"}): ``validation_groups``
    dealt to ``folds`` folds in a random order (at most one fold per group)."""
    if by == "auto":
        raise BeaconLabError("survey.validation.by", "auto is resolved against the split first (resolve_validation)")
    groups, side = validation_groups(xy, by, block, labels)
    count = int(groups.max()) + 1 if len(groups) else 0
    if count < 2:
        raise BeaconLabError("survey.validation", f"the training part has {count} {by}(s): cross-validation needs "
                             "two or more (a smaller validation.block, or by: point)")
    folds = min(folds, count)
    order = np.random.default_rng(seed).permutation(count)
    fold_of_group = np.empty(count, dtype=np.int64)
    fold_of_group[order] = np.arange(count) % folds
    return fold_of_group[groups], {"by": by, "folds": folds, "block_m": side, "groups": count}


def neighbour_means(distance: np.ndarray, positions: np.ndarray, k: int, weighted: bool) -> np.ndarray:
    """The (weighted) mean of the first ``k`` neighbours' positions (N, kmax, 2), as
    ``KNeighborsRegressor`` gives it: weights 1 / distance, a neighbour at distance 0 taking
    all the weight (shared among those at 0)."""
    d, p = distance[:, :k], positions[:, :k]
    if not weighted:
        return p.mean(1)
    with np.errstate(divide="ignore"):
        w = 1.0 / d
    exact = d == 0
    w = np.where(exact.any(1, keepdims=True), exact.astype(np.float64), w)
    return (w[..., None] * p).sum(1) / w.sum(1, keepdims=True)


def knn(train: Survey, test: Survey, *, weighted: bool = False, ks=DEFAULT_KS, seed: int = 0,
        missing_dbm: float = MISSING_DBM, validation: dict | None = None) -> tuple[np.ndarray, dict]:
    """kNN fingerprinting (``weighted``: neighbours weighted by 1 / fingerprint distance);
    returns (estimates, {"best_k", "validation_mean_error_k<k>"..., "validation": {...}}).
    k by grouped cross-validation (``validation_folds``; ``validation``: its ``by``,
    ``folds``, ``block``), one neighbour query per fold for the largest k."""
    X, y = fingerprints(train, missing_dbm), train.xy
    fold, how = validation_folds(y, seed, labels=train.group, **(validation or {}))
    smallest = min(int((fold != f).sum()) for f in range(how["folds"]))
    usable = sorted(k for k in set(ks) if k <= smallest)
    if not usable:
        raise BeaconLabError("survey.knn.ks", f"every k exceeds the {smallest} training samples of a fold")
    total = {k: 0.0 for k in usable}
    for f in range(how["folds"]):
        interrupt.check()
        held = fold == f
        search = NearestNeighbors(n_neighbors=usable[-1]).fit(X[~held])
        distance, index = search.kneighbors(X[held])
        neighbours = y[~held][index]
        for k in usable:
            total[k] += float(
                np.linalg.norm(neighbour_means(distance, neighbours, k, weighted) - y[held], axis=1).sum()
            )
    table = {k: v / len(y) for k, v in total.items()}
    best = min(table, key=table.get)
    model = KNeighborsRegressor(n_neighbors=min(best, len(X)), weights="distance" if weighted else "uniform").fit(X, y)
    curve = {"parameter": "k", "values": usable, "score": "mean_error_m", "scores": [table[k] for k in usable],
             "chosen": best, **how}
    extras = {"best_k": best, **{f"validation_mean_error_k{k}": v for k, v in table.items()}, "validation": curve}
    return model.predict(fingerprints(test, missing_dbm)), extras


def floor_classifier(train: Survey, test: Survey, *, ks=DEFAULT_KS, seed: int = 0, missing_dbm: float = MISSING_DBM,
                     validation: dict | None = None) -> tuple[np.ndarray, dict]:
    """(the floor of each test sample, the validation curve): the fingerprint methods'
    floor classifier, a majority vote of the k nearest training fingerprints (scikit-learn's
    ``KNeighborsClassifier``), k by the same grouped cross-validation as kNN's, scored by
    the share of held-out samples put on another floor (``floor_miss_rate``)."""
    X, floor = fingerprints(train, missing_dbm), np.asarray(train.floor, dtype=np.float64)
    fold, how = validation_folds(train.xy, seed, labels=train.group, **(validation or {}))
    smallest = min(int((fold != f).sum()) for f in range(how["folds"]))
    usable = sorted(k for k in set(ks) if k <= smallest)
    if not usable:
        raise BeaconLabError("survey.knn.ks", f"every k exceeds the {smallest} training samples of a fold")
    missed = {k: 0 for k in usable}
    for f in range(how["folds"]):
        interrupt.check()
        held = fold == f
        index = NearestNeighbors(n_neighbors=usable[-1]).fit(X[~held]).kneighbors(X[held])[1]
        votes = floor[~held][index]
        for k in usable:
            missed[k] += int((_majority(votes[:, :k]) != floor[held]).sum())
    table = {k: v / len(floor) for k, v in missed.items()}
    best = min(table, key=table.get)
    model = KNeighborsClassifier(n_neighbors=min(best, len(X))).fit(X, floor)
    curve = {"parameter": "k", "values": usable, "score": "floor_miss_rate", "scores": [table[k] for k in usable],
             "chosen": best, **how}
    return model.predict(fingerprints(test, missing_dbm)), curve


def _majority(votes: np.ndarray) -> np.ndarray:
    """Each row's most frequent value (ties: the smallest, as ``KNeighborsClassifier``)."""
    values = np.unique(votes)
    counts = (votes[..., None] == values).sum(1)
    return values[counts.argmax(1)]


def subsample(count: int, limit: int, seed: int) -> np.ndarray:
    """Indices of at most ``limit`` of ``count`` samples, drawn without replacement."""
    if count <= limit:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, limit, replace=False))


REFERENCE_K, REFERENCE_MISSING_DBM = 10, -105.0


def reference_knn(train: Survey, test: Survey) -> np.ndarray:
    """The ten-line reference every survey run is measured against (issue 36): scikit-learn's
    distance-weighted ``KNeighborsRegressor`` with k = 10 on the fingerprints, "not heard" as
    -105 dBm; nothing chosen, nothing tuned."""
    k = min(REFERENCE_K, len(train))
    model = KNeighborsRegressor(n_neighbors=k, weights="distance").fit(fingerprints(train, REFERENCE_MISSING_DBM),
                                                                      train.xy)
    return model.predict(fingerprints(test, REFERENCE_MISSING_DBM))


def kernel_svm(train: Survey, test: Survey, *, discs_per_side: int = 10, radius: float | None = None, C: float = 10.0,
               gamma: float | str = "scale", samples: int = 4000, seed: int = 0,
               missing_dbm: float = MISSING_DBM) -> tuple[np.ndarray, dict]:
    """Seed 003's disc classifiers (``beaconlib.network.discs.DiscLocalizer``, RBF kernel on
    the fingerprints, with an intercept as the simulated baseline) on at most ``samples``
    training samples drawn at random."""
    keep = subsample(len(train), samples, seed)
    model = DiscLocalizer(discs_per_side=discs_per_side, radius=radius, C=C, kernel="rbf", gamma=gamma)
    model.fit(fingerprints(train, missing_dbm)[keep], train.xy[keep])
    return model.predict(fingerprints(test, missing_dbm)), {"discs": len(model.centres_), "disc_radius": model.radius_,
                                                           "training_samples": len(keep)}


def mlp(train: Survey, test: Survey, *, hidden: tuple[int, ...] = (64, 64), iterations: int = 500, seed: int = 0,
        missing_dbm: float = MISSING_DBM) -> tuple[np.ndarray, dict]:
    """scikit-learn's ``MLPRegressor`` (ReLU, Adam, early stopping on 10 % of the training
    samples) from standardised fingerprints to standardised positions."""
    net = MLPRegressor(hidden_layer_sizes=hidden, max_iter=iterations, early_stopping=True, random_state=seed)
    model = TransformedTargetRegressor(make_pipeline(StandardScaler(), net), transformer=StandardScaler())
    with warnings.catch_warnings():  # early stopping or max_iter ends the fit; the epochs are reported
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(fingerprints(train, missing_dbm), train.xy)
    return model.predict(fingerprints(test, missing_dbm)), {"mlp_epochs": int(model.regressor_[-1].n_iter_)}


def ranges(fit: PathLossFit, dbm: np.ndarray, walls: np.ndarray | None = None,
           floor: np.ndarray | None = None) -> np.ndarray:
    """(N, T) distances in metres that invert the fit:
    10^((P0_t - RSS - W walls - F floors) / (10 n_t)) (NaN where not heard; ``walls`` None:
    none counted; ``floor``: each point's (estimated) floor, None: no floor counted)."""
    loss = fit.p0_dbm[None] - dbm
    if walls is not None and fit.wall_db is not None:
        loss = loss - fit.wall_db * walls
    crossed = floors_crossed(floor, fit.transmitter_floor)
    if crossed is not None and fit.floor_db is not None:
        loss = loss - fit.floor_db * crossed
    with np.errstate(invalid="ignore", over="ignore"):
        return 10 ** (loss / (10 * np.maximum(fit.n[None], 0.1)))


def multilaterate_masked(anchors: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                         iterations: int = 40) -> np.ndarray:
    """Batched Levenberg-Marquardt for argmin_p sum_t [(|p - z_t| - d_t) / d_t]^2 over the
    finite d_t (relative range errors: a dB error scales the range), inside [lo, hi];
    rows with fewer than ``MIN_RANGES`` ranges get the centroid of the anchors they have
    (all anchors when none)."""
    mask = np.isfinite(d)
    d = np.where(mask, np.maximum(d, 1e-3), 1.0)
    w = np.where(mask, 1.0 / d, 0.0)
    counts = mask.sum(1, keepdims=True)
    centroid = np.where(counts > 0, (mask[..., None] * anchors[None]).sum(1) / np.maximum(counts, 1), anchors.mean(0))
    p, damping = centroid.copy(), np.full(len(d), 1e-2)

    def cost(q):
        return ((w * (np.linalg.norm(q[:, None] - anchors[None], axis=-1) - d)) ** 2).sum(1)

    current = cost(p)
    for _ in range(iterations):
        interrupt.check()
        diff = p[:, None, :] - anchors[None]
        dist = np.maximum(np.linalg.norm(diff, axis=-1), 1e-9)
        r = w * (dist - d)
        J = w[..., None] * diff / dist[..., None]
        A = np.einsum("nti,ntj->nij", J, J) + damping[:, None, None] * np.eye(2)
        step = np.linalg.solve(A, -np.einsum("nti,nt->ni", J, r)[..., None])[..., 0]
        candidate = np.clip(p + step, lo, hi)
        new = cost(candidate)
        better = new < current
        p = np.where(better[:, None], candidate, p)
        current = np.where(better, new, current)
        damping = np.where(better, damping * 0.3, damping * 10)
    return np.where(counts >= MIN_RANGES, p, centroid)


def on_plan(fit: PathLossFit, d: np.ndarray, height) -> np.ndarray:
    """3-D ranges (a fit with heights) to distances on the plan, for a receiver at
    ``height`` (a number, or one per point); unchanged without heights."""
    if height is None or fit.transmitter_z is None:
        return d
    h = np.asarray(height, dtype=np.float64).reshape(-1, 1)
    return np.sqrt(np.maximum(d**2 - (h - fit.transmitter_z[None]) ** 2, 0.0))


def ranging(fit: PathLossFit, test: Survey, plan: FloorPlan | None, bounds: tuple[np.ndarray, np.ndarray],
            height=None, floor: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Two-step ranging: each heard reading -> a distance by inverting the fit, then the
    position by least squares. The walls between a point and a transmitter are unknown
    before the position is: the first pass counts none, the second counts those from the
    first estimate to each transmitter. A fit with heights gives 3-D ranges, taken to the
    plan for a receiver at ``height`` (the training points' median height, or per point
    that of its estimated floor); with ``floor`` (each point's estimated floor) the fit's
    floor term is taken off before inverting."""
    lo, hi = bounds
    first = multilaterate_masked(fit.transmitter_xy, on_plan(fit, ranges(fit, test.rssi, None, floor), height), lo, hi)
    if fit.wall_db is None or plan is None:
        return first, {"ranging_passes": 1}
    walls = wall_counts(plan, first, fit.transmitter_xy)
    second = on_plan(fit, ranges(fit, test.rssi, walls, floor), height)
    return multilaterate_masked(fit.transmitter_xy, second, lo, hi), {"ranging_passes": 2}
