"""Which of the installed transmitters to keep: for k = k_min .. k_max, a subset of k chosen
by each selector, scored on the REAL test points by a localization method that sees only
the subset's columns (weighted kNN by default). One curve per selector: k -> mean error,
P75 (metres) and the subset chosen.

Selectors:
- ``crlb-greedy``: seed 002's CRLB (``beaconlib.selection.crlb``) under the fitted model,
  transmitters at their positions: F = sum_i a_i h_i u_i u_i^T / d_i^2 with
  a_i = (10 n_i / (sigma_i ln 10))^2, n_i the fit's path-loss exponent, sigma_i the fit's
  residual RMS of transmitter i in dB (so a noisy transmitter tells less), h_i the share of
  the training samples at that position that heard it (not heard: no information) and no
  information within d0 (the fitted model is flat there). The greedy starts from the best
  pair (one transmitter gives no finite bound) and adds the transmitter that most lowers
  the mean CRLB over the distinct training positions (positions with an infinite bound
  counted first); a subset of size k is the first k of that order.
- ``learned``: seed 000's beacon layer (``beaconlib.nbp.BeaconLayer``) over the installed
  transmitters as the candidate sites, each free to take its own channel, trained with a
  smoke-sized localizer (the ``smoke`` preset's) for ``learned_iterations`` on the fitted
  simulator (``rf_model`` of a shared fit, on the unit-scaled plan as sim-to-real uses it),
  with the spec's relaxation and regulariser; then ``budget`` k keeps the k sites of largest
  beacon mass (the layer's own rule). The layer trains without the budget, one seed per k,
  all of them as one group: trained with it (a straight-through top-k forward), a short run
  keeps whichever k it started with or drifts to the weakest transmitters (on the tests'
  planted survey it kept the useless cluster at 300 and at 1,500 iterations). The simulator
  has one noise level for all, so this selector sees geometry and walls, not which
  transmitter is noisy in the building.
- ``random``: ``draws`` subsets drawn uniformly (every subset when there are no more than
  ``draws``); the curve is the mean over draws, ``spread`` the standard deviation of their
  mean errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch

from beaconlib import interrupt
from beaconlib.errors import BeaconLabError, Cancelled
from beaconlib.nbp.beacon_layer import BeaconLayer
from beaconlib.nbp.group import GroupTrainer, NotExact
from beaconlib.nbp.localizer import Localizer
from beaconlib.nbp.training import TrainConfig, Trainer, resolve_device
from beaconlib.presets import preset_values
from beaconlib.selection.crlb import crlb_subsets, pair_terms
from beaconlib.selection.subsets import combinations
from beaconlib.sim.maps import FloorPlan
from beaconlib.specs import ExperimentSpec
from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import PathLossFit, fit_path_loss, rf_model
from beaconlib.survey.methods import kernel_svm, knn, mlp, ranging, resolve_validation
from beaconlib.survey.metrics import point_errors, summary
from beaconlib.survey.sim_to_real import frame, scaled_model
from beaconlib.survey_spec import keep_range

SELECTORS = ("crlb-greedy", "learned", "random")
MAX_LEARNED_TRANSMITTERS = 64  # one channel each (the localizer's inputs)


def restrict(survey: Survey, columns) -> Survey:
    """The survey with only the transmitters at ``columns`` (indices, in that order)."""
    c = np.asarray(columns, dtype=np.int64)
    z, floor = survey.transmitter_z, survey.transmitter_floor
    return Survey(
        [survey.transmitters[i] for i in c],
        survey.transmitter_xy[c],
        None if z is None else z[c],
        None if floor is None else floor[c],
        survey.xy,
        survey.z,
        survey.floor,
        survey.group,
        survey.rssi[:, c],
        survey.dropped,
    )


def restrict_fit(fit: PathLossFit, columns) -> PathLossFit:
    c = np.asarray(columns, dtype=np.int64)
    return replace(fit, transmitters=[fit.transmitters[i] for i in c], transmitter_xy=fit.transmitter_xy[c],
                   transmitter_z=None if fit.transmitter_z is None else fit.transmitter_z[c],
                   p0_dbm=fit.p0_dbm[c], n=fit.n[c])


# -- scoring -------------------------------------------------------------------------------
def score(
    columns,
    train: Survey,
    test: Survey,
    fit: PathLossFit,
    *,
    method: str = "weighted-knn",
    seed: int = 0,
    missing_dbm: float = -110.0,
    plan: FloorPlan | None = None,
    bounds=None,
    options: dict | None = None,
) -> np.ndarray:
    """(N,) errors in metres on ``test`` of ``method`` trained on ``train``, both restricted
    to ``columns``; the method sees ``test``'s readings only (``Survey.unplaced``)."""
    options = options or {}
    tr, te = restrict(train, columns), restrict(test.unplaced(), columns)
    if method in ("knn", "weighted-knn"):
        estimates = knn(tr, te, weighted=method == "weighted-knn", ks=options.get("ks", (1, 2, 3, 5, 8, 12, 20, 30)),
                        seed=seed, missing_dbm=missing_dbm, validation=options.get("validation"))[0]
    elif method == "kernel-svm":
        estimates = kernel_svm(tr, te, seed=seed, missing_dbm=missing_dbm, **options.get("svm", {}))[0]
    elif method == "mlp":
        estimates = mlp(tr, te, seed=seed, missing_dbm=missing_dbm, **options.get("mlp", {}))[0]
    elif method == "ranging":
        estimates = ranging(restrict_fit(fit, columns), te, plan, bounds, options.get("height"))[0]
    else:
        raise BeaconLabError("survey.keep.method", f"unknown method {method!r}")
    return point_errors(estimates, test.xy)


# -- CRLB-greedy ---------------------------------------------------------------------------
def information_terms(fit: PathLossFit, train: Survey) -> tuple[np.ndarray, np.ndarray]:
    """Seed 002's pair terms scaled by each transmitter's information (see the module):
    v (T, P), w (T, T, P) over the P distinct training positions, for ``crlb_subsets`` with a = 1."""
    positions, inverse = np.unique(np.round(train.xy, 6), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    heard = np.zeros((len(positions), len(fit.transmitters)))
    np.add.at(heard, inverse, np.isfinite(train.rssi).astype(np.float64))
    heard /= np.bincount(inverse, minlength=len(positions))[:, None]
    sigma = np.array([fit.rms_db_per_transmitter.get(t) or np.inf for t in fit.transmitters])
    a = (10 * np.maximum(fit.n, 0.0) / (np.maximum(sigma, 1e-3) * math.log(10))) ** 2
    a = np.where(np.isfinite(a), a, 0.0)  # a transmitter the fit left out tells nothing
    distance = np.linalg.norm(positions[:, None] - fit.transmitter_xy[None], axis=-1)
    weight = np.where(distance >= fit.d0, a[None] * heard, 0.0)  # (P, T)
    pair = weight[:, :, None] * weight[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        v, w = pair_terms(positions[:, None, :], fit.transmitter_xy)
        v = np.where(weight > 0, v * weight, 0.0)
        w = np.where(pair > 0, w * pair, 0.0)
    return v.T, w.transpose(1, 2, 0)


def _best(bounds: np.ndarray) -> int:
    """The row of ``bounds`` (S, P) with the fewest positions of infinite bound, then the
    smallest mean over the finite ones."""
    finite = np.isfinite(bounds)
    mean = np.where(finite, bounds, 0.0).sum(1) / np.maximum(finite.sum(1), 1)
    return int(np.lexsort((mean, (~finite).sum(1)))[0])


def crlb_greedy(fit: PathLossFit, train: Survey, k_max: int) -> tuple[list[int], list[float | None]]:
    """The greedy order (first ``k_max`` transmitters) and, per prefix size 1..k_max, the
    mean sqrt(CRLB) over the training positions in metres (None where infinite somewhere)."""
    v, w = information_terms(fit, train)
    count = v.shape[0]
    if count == 1:
        return [0], [None]
    pairs = combinations(count, 2)
    first = pairs[_best(crlb_subsets(v, w, pairs, 1.0))]
    order = [int(first[0]), int(first[1])]
    bounds: list[float | None] = [None, _bound(v, w, order)]
    while len(order) < min(k_max, count):
        interrupt.check()
        rest = np.array([t for t in range(count) if t not in order], dtype=np.int64)
        candidates = np.concatenate([np.repeat([order], len(rest), 0), rest[:, None]], 1)
        order.append(int(rest[_best(crlb_subsets(v, w, candidates, 1.0))]))
        bounds.append(_bound(v, w, order))
    return order[:k_max], bounds[:k_max]


def _bound(v: np.ndarray, w: np.ndarray, subset: list[int]) -> float | None:
    value = crlb_subsets(v, w, np.array([subset], dtype=np.int64), 1.0)[0]
    return float(np.sqrt(value).mean()) if np.isfinite(value).all() else None


# -- learned selection ---------------------------------------------------------------------
def learned_subsets(spec: ExperimentSpec, fit: PathLossFit, train: Survey, plan: FloorPlan | None, ks,
                    iterations: int, device: str | None = None) -> dict[int, list[int]]:
    """Per k of ``ks``, the k transmitters seed 000's beacon layer keeps under budget k after
    ``iterations`` on the fitted simulator (see the module); ``fit`` must be shared. The
    budgets below the transmitter count train as one group (``beaconlib.nbp.GroupTrainer``:
    each member's numbers are those it gets alone)."""
    count = len(fit.transmitters)
    if count > MAX_LEARNED_TRANSMITTERS:
        raise BeaconLabError("survey.keep.selectors", f"the learned selection puts each transmitter on its own "
                             f"channel: at most {MAX_LEARNED_TRANSMITTERS}, the survey has {count}")
    out = {k: list(range(count)) for k in ks if k >= count}
    budgets = [k for k in ks if k < count]
    if not budgets:
        return out
    unit, origin, s = frame(train, plan)
    sites = np.clip((fit.transmitter_xy - origin) / s, 0.0, [unit.width, unit.height])
    candidates = FloorPlan(name="survey-transmitters", width=unit.width, height=unit.height, walls=unit.walls,
                           sites=sites)
    short = spec.training.model_copy(update={"iterations": iterations, "compile": False, "snapshot_every": 0,
                                             "checkpoint_every": 0, "log_every": max(1, iterations)})
    config = TrainConfig.from_spec(spec.model_copy(update={"training": short}))
    dev = resolve_device(device or spec.training.device)
    rf = scaled_model(rf_model(fit), s)
    shape, p = preset_values("smoke", "inference"), spec.placement
    trainers = []
    for k in budgets:
        torch.manual_seed(spec.seed + k)
        localizer = Localizer(count, width=shape["width"], blocks=shape["blocks"],
                              input_transform=shape["input_transform"], layers=shape["layers"])
        # trained without the budget (see the module), which picks the k after training
        layer = BeaconLayer(count, count, relaxation=p.relaxation, budget=None, init_std=p.init_std,
                            init_none_bias=p.init_none_bias, generator=torch.Generator().manual_seed(spec.seed + k))
        trainers.append(Trainer(candidates, rf, localizer, config, beacon_layer=layer, seed=spec.seed + k,
                                device=dev))
    try:
        outcomes = GroupTrainer(trainers).run([None] * len(trainers))
    except NotExact:  # shapes the batched localizer would not reproduce: each alone
        outcomes = [trainer.run() for trainer in trainers]
    for outcome in outcomes:
        if isinstance(outcome, Exception):
            raise outcome
        if outcome is not True:
            raise Cancelled(None)
    for k, trainer in zip(budgets, trainers, strict=True):
        trainer.layer.budget = k  # the layer's own budget rule: the k sites of largest beacon mass
        out[k] = sorted(int(i) for i in trainer.layer.beacon_sites().cpu().numpy())
    return out


# -- the study -----------------------------------------------------------------------------
def _curve(ks, errors: list[list[np.ndarray]], subsets, transmitters: list[str], extra: dict) -> dict:
    means = [[float(e.mean()) for e in per_k] for per_k in errors]
    p75s = [[summary(e)["p75"] for e in per_k] for per_k in errors]
    out = {"k": list(ks), "mean_error": [float(np.mean(m)) for m in means],
           "p75_error": [float(np.mean(p)) for p in p75s],
           "spread": [float(np.std(m)) for m in means] if any(len(m) > 1 for m in means) else None,
           "subsets": None if subsets is None else [[transmitters[i] for i in sub] for sub in subsets]}
    return {**out, **extra}


def keep_study(spec: ExperimentSpec, fit: PathLossFit, train: Survey, test: Survey, plan: FloorPlan | None, *,
               bounds=None, device: str | None = None) -> dict:
    """The ``survey.keep`` study of ``spec``: {"method", "transmitters", "curves": {selector:
    {"k", "mean_error", "p75_error", "spread", "subsets", "crlb"?}}} (see the module)."""
    keep, s = spec.survey.keep, spec.survey
    count = len(fit.transmitters)
    k_min, k_max = keep_range(keep.k_min, keep.k_max, count)
    ks = list(range(k_min, k_max + 1))
    seed = spec.seed if keep.seed is None else keep.seed
    validation = resolve_validation(s.validation.model_dump(), s.split.by, train)
    options = {
        "ks": s.knn.ks,
        "validation": validation,
        "svm": {
            "discs_per_side": s.svm.discs_per_side,
            "radius": s.svm.radius,
            "C": s.svm.C,
            "gamma": s.svm.gamma,
            "samples": s.svm.samples,
        },
        "mlp": {"hidden": tuple(s.mlp.hidden), "iterations": s.mlp.iterations},
        "height": float(np.median(train.z)) if train.z is not None else None,
    }

    def scored(columns) -> np.ndarray:
        interrupt.check()
        return score(columns, train, test, fit, method=keep.method, seed=spec.seed, missing_dbm=s.missing_dbm,
                     plan=plan, bounds=bounds, options=options)

    curves = {}
    for selector in keep.selectors:
        if selector == "crlb-greedy":
            order, crlb = crlb_greedy(fit, train, k_max)
            subsets = [sorted(order[:k]) for k in ks]
            curves[selector] = _curve(ks, [[scored(sub)] for sub in subsets], subsets, fit.transmitters,
                                      {"crlb": [crlb[k - 1] for k in ks]})
        elif selector == "learned":
            shared = fit if fit.shared else fit_path_loss(train, plan, shared=True, loss=s.fit.loss,
                                                          f_scale=s.fit.f_scale, d0=s.fit.d0)
            chosen = learned_subsets(spec, shared, train, plan, ks, keep.learned_iterations, device)
            subsets = [chosen[k] for k in ks]
            curves[selector] = _curve(ks, [[scored(sub)] for sub in subsets], subsets, fit.transmitters, {})
        else:
            rng = np.random.default_rng(seed)
            draws = []
            for k in ks:
                if math.comb(count, k) <= keep.draws:
                    chosen = combinations(count, k)
                else:
                    chosen = [np.sort(rng.choice(count, k, replace=False)) for _ in range(keep.draws)]
                draws.append([scored(sub) for sub in chosen])
            curves[selector] = _curve(ks, draws, None, fit.transmitters, {})
    return {"method": keep.method, "transmitters": count, "curves": curves}
