"""Kind ``beacon-selection``: the seed-002 Fig. 3 study, and CRLB maps on a floor plan."""

from __future__ import annotations

import time

import numpy as np

from beaconlib import interrupt
from beaconlib.selection.batch import batch_min_crlbs, batch_orders, prefix_crlbs
from beaconlib.selection.crlb import crlb_map, crlb_subsets, pair_terms, rss_constant
from beaconlib.selection.rf_crlb import rf_crlb_map
from beaconlib.selection.rules import selection_orders
from beaconlib.selection.subsets import best_subset
from beaconlib.sim.layouts import fixed_placement
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel

BOOTSTRAP_STREAM = 0xB007  # the bootstrap's random stream: default_rng((seed, BOOTSTRAP_STREAM))
CONFIDENCE = 0.95


# the bound of all beacons under the map's own RF model, beside the log-normal ones
RF_MAP = "rf-model-all-beacons"

def fig3_study(
    *, nodes: int, r_tx: float, trials: int, c_min: int, c_max: int | None, algorithms, a: float,
    seed: int, beacons_in_range: int | None = 14, callback=None, batch: int = 2000, tdma: str = "slot",
    bootstrap: int = 2000, per_trial: bool = False,
) -> dict:
    """M nodes (one unknown + M-1 beacons) in a 3 r_tx square, the unknown in the middle
    sector; per c, the mean CRLB of each algorithm over trials with at least c beacons in
    range, normalised by the mean optimum (global-crlb), with the median of the per-trial
    ratio and a bootstrap interval of the mean (``fig3_curve``). With ``beacons_in_range``
    set, deployments are redrawn until exactly that many beacons are in range (the paper's
    m_b = 14), which keeps the exhaustive optimum tractable. Trials run in batches of
    equal beacon count (``beaconlib.selection.batch``); ``tdma`` is the TDMA model of the
    local algorithms (``rules``). ``per_trial`` adds every trial's CRLBs (``per_trial``:
    the optimum and each algorithm, (trials, len(c)), NaN where c exceeds the beacons in
    range) so that runs can be pooled (``fig3_curve``). Those values are kept for the
    median and the bootstrap either way: 8 * (algorithms + 1) * len(c) bytes a trial
    (480 B by default, 480 MB at the 1,000,000-trial maximum), and the bootstrap copies them
    once more."""
    rng = np.random.default_rng(seed)
    if c_max is None:
        c_max = beacons_in_range if beacons_in_range is not None else 14
    cs = list(range(c_min, c_max + 1))
    values: dict[str, list[np.ndarray]] = {alg: [] for alg in algorithms}
    optima: list[np.ndarray] = []
    in_range: list[int] = []
    done = 0
    while done < trials:
        interrupt.check()
        unknowns, deployments = _deployments(rng, min(batch, trials - done), nodes, r_tx, beacons_in_range)
        for n in sorted(set(len(b) for b in deployments)):
            interrupt.check()
            group = [k for k, b in enumerate(deployments) if len(b) == n]
            in_range += [n] * len(group)
            if n < c_min:
                continue
            unknown, near = unknowns[group], np.stack([deployments[k] for k in group])
            v, w = pair_terms(unknown[:, None], near)
            # the full set needs no order: the last responder is whoever is left
            orders = batch_orders(unknown, near, v, w, r_tx, a, rng, algorithms, limit=min(c_max, n - 1), tdma=tdma)
            prefix = {alg: prefix_crlbs(v, w, order, a) for alg, order in orders.items()}
            optimal = batch_min_crlbs(v, w, [c for c in cs if c <= n], a)
            opt = np.full((len(group), len(cs)), np.nan)
            per_alg = {alg: np.full((len(group), len(cs)), np.nan) for alg in algorithms}
            for j, c in enumerate(cs):
                if c > n:
                    break
                opt[:, j] = optimal[c]
                for alg in algorithms:
                    per_alg[alg][:, j] = optimal[c] if alg == "global-crlb" else prefix[alg][:, c - 1]
            optima.append(opt)
            for alg in algorithms:
                values[alg].append(per_alg[alg])
        done += len(deployments)
        if callback:
            callback("metrics", done, {"trials_done": float(done)})
    empty = np.empty((0, len(cs)))
    optimum = np.concatenate(optima) if optima else empty
    stacked = {alg: np.concatenate(values[alg]) if optima else empty for alg in algorithms}
    boot_rng = np.random.default_rng((seed, BOOTSTRAP_STREAM))
    curve = fig3_curve(cs, optimum, stacked, resamples=bootstrap, rng=boot_rng)
    out = {"curve": curve, "mean_beacons_in_range": float(np.mean(in_range))}
    if per_trial:
        out["per_trial"] = {"c": cs, "optimum": optimum, **{f"crlb_{alg}": x for alg, x in stacked.items()}}
    return out


def bootstrap_ratios(optimum: np.ndarray, values: dict[str, np.ndarray], resamples: int,
                     rng: np.random.Generator) -> np.ndarray:
    """(resamples, algorithms, c): the Fig. 3 ratio, sum of an algorithm's CRLBs over sum
    of the optimum's, for trials resampled with replacement (the same resample for every
    algorithm and c, so that differences between algorithms are paired). ``optimum`` and
    each of ``values`` are (trials, c), NaN where a trial has no subset of that size."""
    trials, k = optimum.shape
    algs = list(values)
    table = np.concatenate([np.nan_to_num(optimum, nan=0.0)]
                           + [np.nan_to_num(values[alg], nan=0.0) for alg in algs], axis=1)  # (trials, (A+1) k)
    out = np.empty((resamples, len(algs), k))
    step = max(1, min(resamples, 4_000_000 // max(trials, 1)))
    for s in range(0, resamples, step):
        interrupt.check()
        b = min(step, resamples - s)
        draws = rng.integers(0, trials, size=(b, trials)) + trials * np.arange(b)[:, None]
        counts = np.bincount(draws.ravel(), minlength=b * trials).reshape(b, trials).astype(np.float64)
        sums = (counts @ table).reshape(b, len(algs) + 1, k)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[s : s + b] = sums[:, 1:] / sums[:, :1]
    return out


def fig3_curve(cs, optimum: np.ndarray, values: dict[str, np.ndarray], *, resamples: int = 2000,
               rng: np.random.Generator | None = None, replicates: np.ndarray | None = None) -> dict:
    """The Fig. 3 curve from per-trial CRLBs (``fig3_study``'s ``per_trial``), per c with
    at least one trial: ``<alg>`` the mean CRLB over the mean optimum (the paper's
    normalisation), ``<alg>_median`` the median of the per-trial ratio CRLB / optimum,
    ``<alg>_ci_low`` / ``_ci_high`` the 95 % percentile-bootstrap interval of the mean
    ratio (``bootstrap_ratios``; left out with ``resamples`` 0), and ``trials_per_c``.
    ``replicates`` (from ``bootstrap_ratios``) replaces the resampling."""
    valid = (~np.isnan(optimum)).sum(0) > 0
    curve: dict[str, list] = {"c": [int(c) for c, ok in zip(cs, valid, strict=True) if ok]}
    opt_sum = np.nansum(optimum, 0)
    for alg, x in values.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            curve[alg] = [float(v) for v in (np.nansum(x, 0) / opt_sum)[valid]]
    for alg, x in values.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = x[:, valid] / optimum[:, valid]
        curve[f"{alg}_median"] = [float(np.nanmedian(r)) if (~np.isnan(r)).any() else float("nan")
                                  for r in ratio.T]
    if replicates is None and resamples > 0 and len(optimum):
        rng = np.random.default_rng(0) if rng is None else rng
        replicates = bootstrap_ratios(optimum, values, resamples, rng)
    if replicates is not None:
        tail = 100 * (1 - CONFIDENCE) / 2
        low, high = np.percentile(replicates, [tail, 100 - tail], axis=0)  # (A, k) each
        for i, alg in enumerate(values):
            curve[f"{alg}_ci_low"] = [float(v) for v in low[i][valid]]
            curve[f"{alg}_ci_high"] = [float(v) for v in high[i][valid]]
    curve["trials_per_c"] = [int(t) for t in (~np.isnan(optimum)).sum(0)[valid]]
    return curve


def _deployments(rng, count: int, nodes: int, r_tx: float, beacons_in_range: int | None):
    """``count`` deployments: unknowns (count, 2) and each one's beacons in range. Drawn in
    vectorised rounds; with ``beacons_in_range`` only deployments with exactly that many
    in range are kept (rejection sampling, as redrawing one at a time)."""
    unknowns, near = [], []
    while len(near) < count:
        interrupt.check()
        draw = max(64, 2 * (count - len(near)))
        beacons = rng.uniform(0, 3 * r_tx, size=(draw, nodes - 1, 2))
        unknown = rng.uniform(r_tx, 2 * r_tx, size=(draw, 2))
        inside = np.linalg.norm(beacons - unknown[:, None], axis=-1) <= r_tx
        for k in range(draw):
            if beacons_in_range is None or inside[k].sum() == beacons_in_range:
                unknowns.append(unknown[k])
                near.append(beacons[k][inside[k]])
                if len(near) == count:
                    break
    return np.array(unknowns), near


def floorplan_study(plan: FloorPlan, placement, *, algorithms, c: int, candidates: int,
                    grid_step: float, r_tx: float, a: float, seed: int, tdma: str = "slot",
                    rf: RFModel | None = None) -> dict:
    """sqrt(CRLB) over the map with all beacons, and with each algorithm's c beacons chosen
    among the ``candidates`` nearest (the beacons "in range" of each grid point), under
    log-normal shadowing (seed 002's model, which walls do not change); with ``rf``, also
    the bound of all beacons under the map's own RF model, walls crossed (``rf_crlb``)."""
    rng = np.random.default_rng(seed)
    xs = np.arange(grid_step / 2, plan.width, grid_step)
    ys = np.arange(grid_step / 2, plan.height, grid_step)
    beacons = placement.positions
    full = crlb_map(beacons, xs, ys, a)
    maps = {alg: np.empty((len(ys), len(xs))) for alg in algorithms}
    k = min(candidates, len(beacons))
    c = min(c, k)
    for iy, y in enumerate(ys):
        for ix, x in enumerate(xs):
            interrupt.check()
            unknown = np.array([x, y])
            d = np.linalg.norm(beacons - unknown, axis=1)
            near = beacons[np.argsort(d)[:k]]
            near = near + 1e-9 * (np.linalg.norm(near - unknown, axis=1) == 0)[:, None]
            v, w = pair_terms(unknown, near)
            orders = selection_orders(unknown, near, r_tx, a, rng, algorithms, limit=c, tdma=tdma)
            for alg in algorithms:
                if alg == "global-crlb":
                    value = best_subset(v, w, c, a)[1]
                else:
                    value = crlb_subsets(v, w, orders[alg][:c][None], a)[0]
                maps[alg][iy, ix] = np.sqrt(value)
    rf_map = None if rf is None else rf_crlb_map(plan, beacons, rf, xs, ys)
    return {"xs": xs, "ys": ys, "full": full, "maps": maps, "rf": rf_map}


def _finite_mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("inf")


def run_selection(spec, plan: FloorPlan | None, *, callback=None, resume=None, device=None) -> dict:
    """A ``beacon-selection`` spec (numpy: ``resume`` and ``device`` do not apply)."""
    sel = spec.selection
    a = rss_constant(sel.path_loss_exponent, sel.sigma_db)
    algorithms = list(dict.fromkeys(sel.algorithms))
    started = time.perf_counter()
    if sel.study == "fig3":
        out = fig3_study(
            nodes=sel.nodes, r_tx=sel.r_tx, trials=sel.trials, c_min=sel.c_min, c_max=sel.c_max,
            algorithms=algorithms, a=a, seed=spec.seed, beacons_in_range=sel.beacons_in_range,
            callback=callback, tdma=sel.tdma, bootstrap=sel.bootstrap,
        )
        curve = out["curve"]
        metrics = {"mean_beacons_in_range": out["mean_beacons_in_range"], "trials": sel.trials}
        for alg in algorithms:
            if curve[alg]:
                metrics[f"{alg}_mean_ratio"] = float(np.mean(curve[alg]))
        return {"metrics": metrics, "curve": curve, "placement": None, "error_map": None,
                "history": {}, "timing": {"study_seconds": time.perf_counter() - started}}
    placement = fixed_placement(spec, plan)
    r_tx = min(sel.r_tx, float(np.hypot(plan.width, plan.height)))
    out = floorplan_study(plan, placement, algorithms=algorithms, c=sel.c, candidates=sel.candidates,
                          grid_step=sel.grid_step, r_tx=r_tx, a=a, seed=spec.seed, tdma=sel.tdma,
                          rf=RFModel.from_spec(spec))
    metrics = {"mean_sqrt_crlb_all": _finite_mean(out["full"]), "num_beacons": len(placement),
               "mean_sqrt_crlb_rf_model": _finite_mean(out["rf"])}
    for alg, m in out["maps"].items():
        metrics[f"mean_sqrt_crlb_{alg}"] = _finite_mean(m)
    grid = {"x": out["xs"].tolist(), "y": out["ys"].tolist()}
    return {
        "metrics": metrics,
        "placement": placement.to_dict(),
        "error_map": {**grid, "values": out["full"].tolist(), "metric": "sqrt_crlb"},
        "crlb_maps": {**{alg: {**grid, "values": m.tolist(), "metric": "sqrt_crlb", "c": sel.c}
                         for alg, m in out["maps"].items()},
                      RF_MAP: {**grid, "values": out["rf"].tolist(), "metric": "sqrt_crlb", "c": len(placement)}},
        "history": {},
        "timing": {"study_seconds": time.perf_counter() - started},
    }
