"""Whether a validated spec can run on a floor plan: ``check_runnable(spec, plan)``.

The one place for every check that depends on the spec and the map alone: the service
calls it at submit, ``run_experiment`` calls it before it starts, so a spec the service
accepts is one the worker runs. Cheap (milliseconds, no torch, no file reads) and every
refusal is a ``BeaconLabError`` naming the spec field to change. What it checks:

- placement: ``placement.layout`` names (``nbp:<name>``, grid, perimeter, random); an NBP
  layout's channel count against ``channels``; generators need a ``count`` (random: no
  more than the map's sites); explicit beacons are not empty and lie on the map; the
  learned ``budget`` fits the map's sites; ranging needs one beacon per channel;
- sizes: the kNN fingerprint database (``MAX_FINGERPRINTS``), the precomputed lattice
  tables of training, evaluation and the fingerprint/sample simulations
  (``MAX_TABLE_BYTES``), the result's error maps (``MAX_GRID_SIDE`` per side, at least one
  point) and training history (``MAX_HISTORY_POINTS``) and snapshots;
- the Fig. 3 study: deployments with exactly ``beacons_in_range`` beacons must not be
  too rare to draw, and without it the exhaustive optimum must fit in memory;
- maps: a localization run and the floor-plan selection study need one; with
  ``plan=None`` only a built-in map name resolves (a name or path is for the caller to load);
- network: simulated base sensors on a square grid, the coarse study's region holding some
  but not all base sensors, ``base_positions_csv`` given with ``signal_csv``.
Not covered: the contents of CSV files and device availability (``training.device``:
"cuda"), which only the machine that runs the spec can see."""

from __future__ import annotations

import math

import numpy as np

from beaconlib.baselines.ranging import check_one_beacon_per_channel
from beaconlib.baselines.sizes import VALIDATION_STEP_FACTOR, check_database_sizes
from beaconlib.errors import BeaconLabError
from beaconlib.network.sensors import base_positions, in_region, region_centre
from beaconlib.results import MAX_GRID_SIDE, MAX_HISTORY_POINTS
from beaconlib.sim.layouts import GENERATORS, Placement, fixed_placement, handcrafted_layouts
from beaconlib.sim.maps import BUILTIN_MAPS, FloorPlan, lattice_shape, load_map
from beaconlib.specs import ExperimentSpec

# precomputed (points x beacons) tables: int16 counts while built, int8 counts, float32
# amplitudes (~9 bytes an entry)
MAX_TABLE_BYTES = 16 * 2**30
LATTICE_BYTES_PER_ENTRY = 9
SAMPLE_BYTES_PER_ENTRY = 14  # exact crossings (int16) + float64 and float32 amplitudes
MAX_SNAPSHOTS = 100_000
# the Fig. 3 study: a beacon is in range with probability pi / 9 (the unknown's range disc
# lies inside the 3 r_tx square); deployments with exactly ``beacons_in_range`` are kept
IN_RANGE_PROBABILITY = math.pi / 9
MAX_DEPLOYMENT_DRAWS = 100_000_000  # trials / P(exactly beacons_in_range in range)
MAX_SUBSET_BYTES = 2 * 2**30  # one size's table of subsets in the exhaustive optimum


def check_runnable(spec: ExperimentSpec, plan: FloorPlan | None = None) -> None:
    """Raise ``BeaconLabError(field, message)`` if ``spec`` cannot run on ``plan``.

    ``plan`` is the floor plan the run will use (the service's stored map; for local runs
    ``load_map(spec.map)``); None resolves a built-in ``spec.map`` and refuses other names
    for kinds that need a map."""
    _check_layout_name(spec)
    if spec.kind == "localization":
        _check_localization(spec, _plan(spec, plan))
    elif spec.kind == "beacon-selection":
        if spec.selection.study == "floorplan":
            _check_floorplan(spec, _plan(spec, plan))
        else:
            _check_fig3(spec)
    elif spec.kind == "network-localization":
        _check_network(spec)


# -- pieces ---------------------------------------------------------------------------------
def _plan(spec: ExperimentSpec, plan: FloorPlan | None) -> FloorPlan:
    if plan is not None:
        return plan
    if spec.map in BUILTIN_MAPS:
        return load_map(spec.map)
    raise BeaconLabError("map", f"this {spec.kind} spec needs a floor plan: {spec.map!r} is not a built-in map "
                         f"({', '.join(BUILTIN_MAPS)}); resolve it and pass the plan")


def _check_layout_name(spec: ExperimentSpec) -> None:
    layout = spec.placement.layout
    if layout is None or layout in GENERATORS:
        return
    if layout.startswith("nbp:"):
        layouts = handcrafted_layouts()
        if layout[4:] not in layouts:
            raise BeaconLabError("placement.layout", f"unknown NBP layout {layout[4:]!r}; one of "
                                 f"{', '.join(sorted(layouts, key=lambda k: (len(k), k)))}")
        return
    raise BeaconLabError("placement.layout", f"unknown layout {layout!r}: use nbp:<name>, {', '.join(GENERATORS)}")


def _placement(spec: ExperimentSpec, plan: FloorPlan) -> Placement:
    """The fixed placement as far as it can fail, without the (costlier) snap to sites."""
    p = spec.placement
    if p.beacons is None and p.layout == "random" and p.count is not None and p.count > plan.num_sites:
        raise BeaconLabError("placement.count", f"a random layout draws distinct sites: at most the map's "
                             f"{plan.num_sites}, got {p.count}")
    placement = fixed_placement(spec, plan, snap=False)
    if spec.inference.kind == "ranging" and spec.kind == "localization":
        check_one_beacon_per_channel(fixed_placement(spec, plan) if p.snap else placement)
    return placement


def _grid(field: str, plan: FloorPlan, step: float, offset: float | None = None) -> int:
    """Points of the lattice at ``step`` (``field`` names the setting); refuses empty ones."""
    nx, ny = lattice_shape(plan.width, plan.height, step, offset)
    if nx < 1 or ny < 1:
        raise BeaconLabError(field, f"the {plan.width:g} x {plan.height:g} map holds no point of this grid")
    return nx * ny


def _error_map(plan: FloorPlan, evaluation) -> int:
    """Points of the evaluation grid, which is the result's error map."""
    nx, ny = lattice_shape(plan.width, plan.height, evaluation.step, evaluation.offset)
    if nx < 1 or ny < 1:
        raise BeaconLabError("evaluation.offset", f"{evaluation.offset:g} leaves no evaluation point on the "
                             f"{plan.width:g} x {plan.height:g} map")
    if max(nx, ny) > MAX_GRID_SIDE:
        raise BeaconLabError("evaluation.step", f"gives a {nx} x {ny} error map on this map; at most "
                             f"{MAX_GRID_SIDE} a side")
    return nx * ny


def _table(field: str, entries: float, bytes_per_entry: int, what: str) -> None:
    size = entries * bytes_per_entry
    if size > MAX_TABLE_BYTES:
        raise BeaconLabError(field, f"needs ~{size / 2**30:,.1f} GiB of {what} on this map; "
                             f"at most {MAX_TABLE_BYTES / 2**30:g} GiB")


def _check_optimized(spec: ExperimentSpec, plan: FloorPlan) -> int:
    """An optimized placement's counts against the map's sites; returns the most beacons it
    can hold (locked and added)."""
    p = spec.placement
    if p.locked_run is not None and p.locked is None:
        raise BeaconLabError("placement.locked_run", "a run's placement is locked by the service at submit; "
                             "a local run takes the beacons themselves in placement.locked")
    if p.count is not None and p.count > plan.num_sites:
        raise BeaconLabError("placement.count", f"at most the map's {plan.num_sites} candidate sites, got {p.count}")
    for i, count in enumerate(p.front or []):
        if count > plan.num_sites:
            raise BeaconLabError(f"placement.front.{i}", f"at most the map's {plan.num_sites} candidate sites, "
                                 f"got {count}")
    for i, b in enumerate(p.locked or []):
        if not (0 <= b.x <= plan.width and 0 <= b.y <= plan.height):
            raise BeaconLabError(f"placement.locked.{i}", f"beacon ({b.x:g}, {b.y:g}) lies outside the "
                                 f"{plan.width:g} x {plan.height:g} map")
    if spec.inference.kind == "ranging":
        raise BeaconLabError("inference.kind", "ranging needs one beacon per channel, which an optimized "
                             "placement does not promise; use knn or kernel-svm")
    return len(p.locked or []) + (p.count if p.count is not None else plan.num_sites)


def _check_localization(spec: ExperimentSpec, plan: FloorPlan) -> None:
    p, inf, t, e = spec.placement, spec.inference, spec.training, spec.evaluation
    if p.kind == "fixed":
        beacons = len(_placement(spec, plan))
    elif p.kind == "optimized":
        beacons = _check_optimized(spec, plan)
    else:
        if p.budget is not None and p.budget > plan.num_sites:
            raise BeaconLabError("placement.budget", f"at most the map's {plan.num_sites} sites, got {p.budget}")
        beacons = plan.num_sites if p.budget is None else p.budget
    # evaluation: the error map and its crossing table (the per-block maxima, float64 points x
    # ceil(draws / block), stay under 8 GB within the error map's and draws' bounds)
    points = _error_map(plan, e)
    _table("evaluation.step", points * beacons, LATTICE_BYTES_PER_ENTRY, "evaluation tables")
    if inf.kind == "learned":
        sites = plan.num_sites if p.kind == "learned" else beacons
        if t.locations == "uniform":
            _table(
                "training.location_count", t.location_count * sites, SAMPLE_BYTES_PER_ENTRY, "training location tables"
            )
        else:
            lattice = _grid("training.lattice_step", plan, t.lattice_step)
            _table("training.lattice_step", lattice * sites, LATTICE_BYTES_PER_ENTRY, "training lattice tables")
        logged = -(-t.iterations // t.log_every)
        if logged > MAX_HISTORY_POINTS:
            raise BeaconLabError("training.log_every", f"{t.iterations:,} iterations log {logged:,} history points; "
                                 f"at most {MAX_HISTORY_POINTS:,}")
        if t.snapshot_every and -(-t.iterations // t.snapshot_every) > MAX_SNAPSHOTS:
            raise BeaconLabError("training.snapshot_every", f"at most {MAX_SNAPSHOTS:,} placement snapshots a run")
    elif inf.kind == "knn":
        check_database_sizes(plan, inf.knn)
        for step in (inf.knn.fingerprint_step, inf.knn.fingerprint_step * VALIDATION_STEP_FACTOR):
            grid = _grid("inference.knn.fingerprint_step", plan, step)
            _table("inference.knn.fingerprint_step", grid * beacons, LATTICE_BYTES_PER_ENTRY, "fingerprint tables")
    else:
        samples = inf.svm.samples if inf.kind == "kernel-svm" else inf.ranging.samples
        section = "svm" if inf.kind == "kernel-svm" else "ranging"
        _table(f"inference.{section}.samples", samples * beacons, SAMPLE_BYTES_PER_ENTRY, "training samples")


def _check_floorplan(spec: ExperimentSpec, plan: FloorPlan) -> None:
    _placement(spec, plan)
    step = spec.selection.grid_step
    xs = len(np.arange(step / 2, plan.width, step))
    ys = len(np.arange(step / 2, plan.height, step))
    if xs < 1 or ys < 1:
        raise BeaconLabError("selection.grid_step", f"the {plan.width:g} x {plan.height:g} map holds no grid point")
    if max(xs, ys) > MAX_GRID_SIDE:
        raise BeaconLabError("selection.grid_step", f"gives {xs} x {ys} CRLB maps on this map; "
                             f"at most {MAX_GRID_SIDE} a side")


def _check_fig3(spec: ExperimentSpec) -> None:
    sel = spec.selection
    others, p = sel.nodes - 1, IN_RANGE_PROBABILITY
    if sel.beacons_in_range is not None:
        m = sel.beacons_in_range
        log_pm = (math.lgamma(others + 1) - math.lgamma(m + 1) - math.lgamma(others - m + 1)
                  + m * math.log(p) + (others - m) * math.log1p(-p))
        draws = sel.trials * math.exp(-log_pm) if -log_pm < 700 else math.inf
        if draws > MAX_DEPLOYMENT_DRAWS:
            raise BeaconLabError(
                "selection.beacons_in_range",
                f"with {sel.nodes} nodes about {others * p:.0f} "
                f"beacons are in range; exactly {m} happens once in ~{math.exp(min(-log_pm, 700)):.2g} "
                f"deployments: ~{draws:.2g} draws for {sel.trials:,} trials (at most "
                f"{MAX_DEPLOYMENT_DRAWS:.0e})",
            )
        return
    # whatever falls in range: the exhaustive optimum lists every subset of each size
    n = round(others * p)
    c_max = sel.c_max if sel.c_max is not None else 14
    sizes = range(sel.c_min, min(c_max, n) + 1)
    if n > 16 and sizes and max(math.comb(n, c) * c for c in sizes) * 8 > MAX_SUBSET_BYTES:
        raise BeaconLabError("selection.beacons_in_range", f"with {sel.nodes} nodes about {n} beacons are in range: "
                             f"the exhaustive optimum over subsets of up to {c_max} would not fit in memory; "
                             "set beacons_in_range, fewer nodes or a smaller c_max")


def _check_network(spec: ExperimentSpec) -> None:
    net = spec.network
    if net.signal_csv is not None:
        if net.base_positions_csv is None:
            raise BeaconLabError("network.base_positions_csv", "needed with signal_csv")
        return  # the rest depends on the files' contents
    side = int(round(math.sqrt(net.base_sensors)))
    if side * side != net.base_sensors:
        raise BeaconLabError("network.base_sensors", "must be a perfect square (grid layout)")
    if net.study == "coarse":
        base = base_positions("coarse", net.base_sensors, net.field_size, np.random.default_rng(spec.seed),
                              net.base_noise, net.base_grid, net.base_offset)
        labels = in_region(base, region_centre(net.field_size), net.region_radius)
        if labels.all() or not labels.any():
            raise BeaconLabError("network.region_radius", "the region holds all or none of the base sensors")
