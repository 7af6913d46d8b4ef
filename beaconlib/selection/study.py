"""Kind ``beacon-selection``: the seed-002 Fig. 3 study, and CRLB maps on a floor plan."""

from __future__ import annotations

import time

import numpy as np

from beaconlib import interrupt
from beaconlib.selection.batch import batch_min_crlbs, batch_orders, prefix_crlbs
from beaconlib.selection.crlb import crlb_map, crlb_subsets, pair_terms, rss_constant
from beaconlib.selection.rules import selection_orders
from beaconlib.selection.subsets import best_subset
from beaconlib.sim.layouts import fixed_placement
from beaconlib.sim.maps import FloorPlan


def fig3_study(
    *, nodes: int, r_tx: float, trials: int, c_min: int, c_max: int | None, algorithms, a: float,
    seed: int, beacons_in_range: int | None = 14, callback=None, batch: int = 2000,
) -> dict:
    """M nodes (one unknown + M-1 beacons) in a 3 r_tx square, the unknown in the middle
    sector; per c, the mean CRLB of each algorithm over trials with at least c beacons in
    range, normalised by the mean optimum (global-crlb). With ``beacons_in_range`` set,
    deployments are redrawn until exactly that many beacons are in range (the paper's
    m_b = 14), which keeps the exhaustive optimum tractable. Trials run in batches of
    equal beacon count (``beaconlib.selection.batch``)."""
    rng = np.random.default_rng(seed)
    if c_max is None:
        c_max = beacons_in_range if beacons_in_range is not None else 14
    cs = list(range(c_min, c_max + 1))
    sums = {alg: np.zeros(len(cs)) for alg in algorithms}
    optimum = np.zeros(len(cs))
    counts = np.zeros(len(cs), dtype=np.int64)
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
            orders = batch_orders(unknown, near, v, w, r_tx, a, rng, algorithms, limit=min(c_max, n - 1))
            prefix = {alg: prefix_crlbs(v, w, order, a) for alg, order in orders.items()}
            optimal = batch_min_crlbs(v, w, [c for c in cs if c <= n], a)
            for j, c in enumerate(cs):
                if c > n:
                    break
                optimum[j] += optimal[c].sum()
                counts[j] += len(group)
                for alg in algorithms:
                    best = optimal[c] if alg == "global-crlb" else prefix[alg][:, c - 1]
                    sums[alg][j] += best.sum()
        done += len(deployments)
        if callback:
            callback("metrics", done, {"trials_done": float(done)})
    valid = counts > 0
    curve = {"c": [c for c, ok in zip(cs, valid, strict=True) if ok]}
    for alg in algorithms:
        curve[alg] = [float(s / o) for s, o, ok in zip(sums[alg], optimum, valid, strict=True) if ok]
    curve["trials_per_c"] = [int(n) for n in counts[valid]]
    return {"curve": curve, "mean_beacons_in_range": float(np.mean(in_range))}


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
                    grid_step: float, r_tx: float, a: float, seed: int) -> dict:
    """sqrt(CRLB) over the map with all beacons, and with each algorithm's c beacons chosen
    among the ``candidates`` nearest (the beacons "in range" of each grid point)."""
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
            orders = selection_orders(unknown, near, r_tx, a, rng, algorithms, limit=c)
            for alg in algorithms:
                if alg == "global-crlb":
                    value = best_subset(v, w, c, a)[1]
                else:
                    value = crlb_subsets(v, w, orders[alg][:c][None], a)[0]
                maps[alg][iy, ix] = np.sqrt(value)
    return {"xs": xs, "ys": ys, "full": full, "maps": maps}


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
            callback=callback,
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
                          grid_step=sel.grid_step, r_tx=r_tx, a=a, seed=spec.seed)
    metrics = {"mean_sqrt_crlb_all": _finite_mean(out["full"]), "num_beacons": len(placement)}
    for alg, m in out["maps"].items():
        metrics[f"mean_sqrt_crlb_{alg}"] = _finite_mean(m)
    grid = {"x": out["xs"].tolist(), "y": out["ys"].tolist()}
    return {
        "metrics": metrics,
        "placement": placement.to_dict(),
        "error_map": {**grid, "values": out["full"].tolist(), "metric": "sqrt_crlb"},
        "crlb_maps": {alg: {**grid, "values": m.tolist(), "metric": "sqrt_crlb", "c": sel.c}
                      for alg, m in out["maps"].items()},
        "history": {},
        "timing": {"study_seconds": time.perf_counter() - started},
    }
