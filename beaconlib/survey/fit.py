"""The log-distance path-loss model with per-wall attenuation, fitted to a survey:

    RSS_dBm = P0 - 10 n log10(max(d, d0)) - W * walls(point, transmitter) - F * floors

``d`` in metres (3-D where the survey gives both the points' and the transmitters' heights,
else on the plan), ``walls`` the plan's walls the segment point -> transmitter crosses
(``beaconlib.sim.geometry.count_crossings``; without a plan there is no W), ``floors`` the
floors between the point's and the transmitter's (|floor - floor_t|, where both are known;
else there is no F): Seidel & Rappaport's (1992) floor attenuation factor, one F per floor
crossed (their FAF grows less than linearly beyond a floor or two: a building of many
floors needs more than this one term). ``shared``: one (P0, n, W, F) for every
transmitter; otherwise P0_t and n_t per transmitter and one W and one F. Every heard
reading of the training part is one residual; readings not heard are left out.

What the readings cannot tell is said, not guessed: a W (or F) that no reading informs (no
reading crosses a wall, or every one crosses the same number, which the intercept already
absorbs) is left out of the model and reported as not identifiable (value and interval
null), and a transmitter heard fewer than 3 times cannot have its own P0_t and n_t: a
per-transmitter fit leaves it out (its parameters null, NaN in ``p0_dbm`` / ``n``, so
ranging never uses it) and says so in ``warnings``, as does a transmitter never heard and
a floor of points with no transmitter on it.

The fit: the model is linear in its parameters, so ordinary least squares gives the start;
``scipy.optimize.least_squares(loss="huber", f_scale=c)`` then gives the robust solution,
with ``c = 1.345 s`` (``s`` = 1.4826 x the median absolute deviation of the start's
residuals: Huber's 95 %-efficiency tuning) unless ``f_scale`` is given. ``loss="linear"``
is plain least squares.

Confidence intervals (95 %): Huber's asymptotic covariance of an M-estimator (Huber 1981,
Sec. 7.6), from the Jacobian J at the solution and the Huber psi of the residuals r,

    cov = K^2 [sum psi(r)^2 / (m - p)] / [mean psi'(r)]^2 (J^T J)^-1,
    K = 1 + (p / m) var(psi') / mean(psi')^2,

(m readings, p parameters; for plain least squares psi(r) = r and this is s^2 (J^T J)^-1),
and value +- t_{0.975, m-p} sqrt(cov_ii). They assume independent readings: windows of one
surveyed point share its shadowing, so on real surveys the intervals are optimistic.
``sigma_db``, the robust noise sigma, is 1.4826 x the MAD of the solution's residuals."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import stats
from scipy.optimize import least_squares

from beaconlib.errors import BeaconLabError
from beaconlib.sim.geometry import count_crossings, crossing_eps
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel
from beaconlib.survey.dataset import Survey

HUBER_TUNING = 1.345  # x the robust sigma: 95 % efficiency at Gaussian noise
MAD_TO_SIGMA = 1.4826
RESIDUAL_MAP_CELLS = 24  # cells along the map's longer side
LOSSES = ("huber", "linear")


@dataclass(frozen=True)
class Readings:
    """Every heard reading: its point, transmitter, log10 distance, walls and floors
    crossed (None: floors not known), dBm."""

    point: np.ndarray  # (m,) point index
    transmitter: np.ndarray  # (m,) transmitter index
    log_d: np.ndarray  # (m,) log10(max(d, d0))
    walls: np.ndarray  # (m,) walls crossed
    dbm: np.ndarray  # (m,)
    floors: np.ndarray | None = None  # (m,) floors crossed

    def take(self, mask: np.ndarray) -> Readings:
        return Readings(self.point[mask], self.transmitter[mask], self.log_d[mask], self.walls[mask], self.dbm[mask],
                        None if self.floors is None else self.floors[mask])


def distances(survey: Survey, xy: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
    """(N, T) point -> transmitter distances: 3-D where both heights are known."""
    d = xy[:, None, :] - survey.transmitter_xy[None]
    sq = (d**2).sum(-1)
    if z is not None and survey.transmitter_z is not None:
        sq = sq + (z[:, None] - survey.transmitter_z[None]) ** 2
    return np.sqrt(sq)


def wall_counts(plan: FloorPlan | None, xy: np.ndarray, transmitter_xy: np.ndarray) -> np.ndarray:
    """(N, T) walls of ``plan`` crossed by each point -> transmitter segment (0 without one)."""
    if plan is None or len(plan.walls) == 0 or len(xy) == 0:
        return np.zeros((len(xy), len(transmitter_xy)))
    counts = count_crossings(np.asarray(xy, dtype=np.float64), np.asarray(transmitter_xy, dtype=np.float64),
                             plan.walls, crossing_eps(plan))
    return counts.numpy().astype(np.float64)


def floors_crossed(point_floor: np.ndarray | None, transmitter_floor: np.ndarray | None) -> np.ndarray | None:
    """(N, T) |floor - floor_t|, None unless both are known."""
    if point_floor is None or transmitter_floor is None:
        return None
    return np.abs(np.asarray(point_floor, dtype=np.float64)[:, None] - np.asarray(transmitter_floor)[None])


def readings(survey: Survey, plan: FloorPlan | None, d0: float) -> Readings:
    heard = np.isfinite(survey.rssi)
    point, transmitter = np.nonzero(heard)
    d = np.maximum(distances(survey, survey.xy, survey.z), d0)
    walls = wall_counts(plan, survey.xy, survey.transmitter_xy)
    floors = floors_crossed(survey.floor, survey.transmitter_floor)
    return Readings(point, transmitter, np.log10(d[heard]), walls[heard], survey.rssi[heard],
                    None if floors is None else floors[heard])


def _design(r: Readings, fitted: list[int], shared: bool) -> tuple[np.ndarray, list[tuple[str, int | None]]]:
    """The (m, p) design matrix of P0 and n (model = X @ theta) and each column's
    (parameter, transmitter): per transmitter, columns for the ``fitted`` ones only."""
    m = len(r.dbm)
    if shared:
        columns = [np.ones(m), -10 * r.log_d]
        names: list[tuple[str, int | None]] = [("p0_dbm", None), ("n", None)]
    else:
        onehot = (r.transmitter[:, None] == np.asarray(fitted)[None]).astype(np.float64)
        columns = [*onehot.T, *(-10 * r.log_d[:, None] * onehot).T]
        names = [("p0_dbm", t) for t in fitted] + [("n", t) for t in fitted]
    return np.stack(columns, 1), names


def identifiable(X: np.ndarray, column: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether ``column`` adds to the span of ``X``'s columns (relative residual > ``tol``):
    a term whose column the others already give (all zero: no reading crosses a wall;
    constant: every one crosses the same number, the intercept's) is not identifiable."""
    norm = float(np.linalg.norm(column))
    if norm == 0.0:
        return False
    rest = column - X @ np.linalg.lstsq(X, column, rcond=None)[0]
    return float(np.linalg.norm(rest)) > tol * norm


def robust_sigma(residuals: np.ndarray) -> float:
    if residuals.size == 0:
        return 0.0
    return float(MAD_TO_SIGMA * np.median(np.abs(residuals - np.median(residuals))))


def huber_covariance(J: np.ndarray, residuals: np.ndarray, c: float | None) -> np.ndarray:
    """Huber's asymptotic covariance of the estimate (see the module); ``c=None``: least squares."""
    m, p = J.shape
    if c is None:
        psi, dpsi = residuals, np.ones(m)
    else:
        psi, dpsi = np.clip(residuals, -c, c), (np.abs(residuals) <= c).astype(np.float64)
    mean_d = max(float(dpsi.mean()), 1e-12)
    k = 1.0 + (p / m) * float(dpsi.var()) / mean_d**2
    scale = k**2 * float((psi**2).sum()) / max(m - p, 1) / mean_d**2
    return scale * np.linalg.pinv(J.T @ J)


@dataclass(frozen=True, eq=False)
class PathLossFit:
    """A fitted model; ``parameters``: (name, transmitter id or None, value, ci_low, ci_high)."""

    transmitters: list[str]
    transmitter_xy: np.ndarray
    transmitter_z: np.ndarray | None
    shared: bool
    loss: str
    d0: float
    p0_dbm: np.ndarray  # (T,) at 1 m
    n: np.ndarray  # (T,)
    wall_db: float | None  # None: no plan, or no reading tells W (``unidentified``)
    parameters: list[tuple[str, str | None, float | None, float | None, float | None]]
    rms_db: float
    rms_db_per_transmitter: dict[str, float | None]
    sigma_db: float
    median_dbm: float  # of the training readings (the noise mapping's reference)
    readings: int
    f_scale: float | None
    plan: FloorPlan | None = field(default=None, repr=False)
    residual_map: dict | None = None
    floor_db: float | None = None  # None: floors not known, or not identifiable
    transmitter_floor: np.ndarray | None = None
    unidentified: tuple[str, ...] = ()  # terms the readings cannot tell (wall_db, floor_db)
    dropped: tuple[str, ...] = ()  # transmitters a per-transmitter fit left out
    warnings: tuple[str, ...] = ()
    per_floor: dict | None = None  # floor -> {readings, rms_db, other_floor_share}

    def predict_dbm(self, xy: np.ndarray, z: np.ndarray | None = None, floor: np.ndarray | None = None) -> np.ndarray:
        """(N, T) predicted RSS in dBm at ``xy`` (N, 2) (heights ``z`` and ``floor`` as in
        the fit, optional: without a floor no floor is counted)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        d = xy[:, None, :] - self.transmitter_xy[None]
        sq = (d**2).sum(-1)
        if z is not None and self.transmitter_z is not None:
            sq = sq + (np.asarray(z)[:, None] - self.transmitter_z[None]) ** 2
        log_d = np.log10(np.maximum(np.sqrt(sq), self.d0))
        out = self.p0_dbm[None] - 10 * self.n[None] * log_d
        if self.wall_db is not None:
            out = out - self.wall_db * wall_counts(self.plan, xy, self.transmitter_xy)
        crossed = floors_crossed(floor, self.transmitter_floor)
        if self.floor_db is not None and crossed is not None:
            out = out - self.floor_db * crossed
        return out

    def to_dict(self) -> dict:
        return {
            "shared": self.shared, "loss": self.loss, "d0": self.d0, "readings": self.readings,
            "f_scale": self.f_scale, "rms_db": self.rms_db, "sigma_db": self.sigma_db,
            "rms_db_per_transmitter": dict(self.rms_db_per_transmitter),
            "parameters": [{"name": n, "transmitter": t, "value": v, "ci_low": lo, "ci_high": hi,
                            "identifiable": v is not None} for n, t, v, lo, hi in self.parameters],
            "residual_map": self.residual_map,
            "dropped": list(self.dropped), "per_floor": self.per_floor,
        }


MIN_READINGS = 3  # a transmitter's own P0_t and n_t need this many readings


def _warnings(survey: Survey, heard: np.ndarray) -> list[str]:
    out = [f"transmitter {survey.transmitters[t]!r} is never heard in the training part" for t in
           np.flatnonzero(heard == 0)]
    if survey.floor is not None and survey.transmitter_floor is not None:
        empty = sorted(set(np.unique(survey.floor).tolist()) - set(np.unique(survey.transmitter_floor).tolist()))
        out += [f"floor {f:g} has training points but no transmitter: every reading there crosses a floor"
                for f in empty]
    return out


def _per_floor(survey: Survey, r: Readings, residuals: np.ndarray) -> dict | None:
    """floor -> {readings, rms_db, other_floor_share} of the training points on each floor."""
    if survey.floor is None:
        return None
    floor = np.asarray(survey.floor, dtype=np.float64)[r.point]
    out = {}
    for f in np.unique(floor):
        mine = floor == f
        out[f"{f:g}"] = {"readings": int(mine.sum()), "rms_db": float(np.sqrt((residuals[mine] ** 2).mean())),
                         "other_floor_share": None if r.floors is None else float((r.floors[mine] > 0).mean())}
    return out


def fit_path_loss(
    survey: Survey,
    plan: FloorPlan | None = None,
    *,
    shared: bool = True,
    loss: str = "huber",
    f_scale: float | None = None,
    d0: float = 1.0,
    residual_cells: int = RESIDUAL_MAP_CELLS,
) -> PathLossFit:
    """Fit the model to every heard reading of ``survey`` (see the module)."""
    if loss not in LOSSES:
        raise BeaconLabError("fit.loss", f"must be one of {LOSSES}, got {loss!r}")
    if not d0 > 0:
        raise BeaconLabError("fit.d0", f"must be positive, got {d0}")
    count = len(survey.transmitters)
    r = readings(survey, plan, d0)
    heard = np.bincount(r.transmitter, minlength=count)
    warnings = _warnings(survey, heard)
    fitted = list(range(count)) if shared else [int(t) for t in np.flatnonzero(heard >= MIN_READINGS)]
    dropped = [] if shared else [t for t in range(count) if heard[t] < MIN_READINGS]
    if dropped:
        r = r.take(np.isin(r.transmitter, fitted))
        warnings += [f"transmitter {survey.transmitters[t]!r} has {int(heard[t])} reading(s): left out of the "
                     f"per-transmitter fit (its own P0 and n need {MIN_READINGS} or more)" for t in dropped]
    if not fitted:
        raise BeaconLabError("fit.shared", f"no transmitter has {MIN_READINGS} or more readings; a per-transmitter "
                             "fit needs some (use shared: true)")
    X, names = _design(r, fitted, shared)
    terms, unidentified = [], []
    for term, present in (("wall_db", plan is not None), ("floor_db", r.floors is not None)):
        if not present:
            continue
        column = -(r.walls if term == "wall_db" else r.floors)
        if len(r.dbm) and identifiable(X, column):
            terms.append(term)
            X = np.column_stack([X, column])
        else:
            unidentified.append(term)
            warnings.append(f"{term} is not identifiable: " + (
                "no reading crosses a wall" if term == "wall_db" and not r.walls.any() else
                "no reading crosses a floor" if term == "floor_db" and not r.floors.any() else
                "the readings cross the same number everywhere (the intercept takes it)"))
    names += [(term, None) for term in terms]
    if len(r.dbm) <= X.shape[1]:
        raise BeaconLabError("survey", f"{len(r.dbm)} heard readings cannot fit {X.shape[1]} parameters")
    start = np.linalg.lstsq(X, r.dbm, rcond=None)[0]
    if loss == "huber":
        scale = f_scale if f_scale is not None else HUBER_TUNING * max(robust_sigma(r.dbm - X @ start), 1e-6)
        solution = least_squares(lambda theta: X @ theta - r.dbm, start, jac=lambda theta: X, loss="huber",
                                 f_scale=scale, method="trf", x_scale="jac")
        theta = solution.x
    else:
        scale, theta = None, start
    residuals = r.dbm - X @ theta
    cov = huber_covariance(X, residuals, scale)
    half = stats.t.ppf(0.975, max(len(r.dbm) - X.shape[1], 1)) * np.sqrt(np.clip(np.diag(cov), 0, None))
    values = dict(zip(names, zip(theta, half, strict=True), strict=True))
    ids = survey.transmitters

    def entry(name: str, t: int | None):
        if (name, t) not in values:
            return (name, None if t is None else ids[t], None, None, None)
        v, h = values[(name, t)]
        return (name, None if t is None else ids[t], float(v), float(v - h), float(v + h))

    if shared:
        parameters = [entry("p0_dbm", None), entry("n", None)]
        p0 = np.full(count, theta[0])
        n = np.full(count, theta[1])
    else:
        parameters = [entry("p0_dbm", t) for t in range(count)] + [entry("n", t) for t in range(count)]
        p0 = np.array([values[("p0_dbm", t)][0] if ("p0_dbm", t) in values else np.nan for t in range(count)])
        n = np.array([values[("n", t)][0] if ("n", t) in values else np.nan for t in range(count)])
    optional = [term for term, present in (("wall_db", plan is not None), ("floor_db", r.floors is not None))
                if present]
    parameters += [entry(term, None) for term in optional]
    per_tx = {}
    for t, ident in enumerate(ids):
        mine = residuals[r.transmitter == t]
        per_tx[ident] = float(np.sqrt((mine**2).mean())) if mine.size else None
    fit = PathLossFit(
        transmitters=list(ids), transmitter_xy=survey.transmitter_xy,
        transmitter_z=survey.transmitter_z if survey.z is not None else None, shared=shared, loss=loss, d0=float(d0),
        p0_dbm=np.asarray(p0, dtype=np.float64), n=np.asarray(n, dtype=np.float64),
        wall_db=float(values[("wall_db", None)][0]) if "wall_db" in terms else None, parameters=parameters,
        rms_db=float(np.sqrt((residuals**2).mean())), rms_db_per_transmitter=per_tx,
        sigma_db=robust_sigma(residuals), median_dbm=float(np.median(r.dbm)), readings=len(r.dbm),
        f_scale=None if scale is None else float(scale), plan=plan,
        floor_db=float(values[("floor_db", None)][0]) if "floor_db" in terms else None,
        transmitter_floor=survey.transmitter_floor if r.floors is not None else None,
        unidentified=tuple(unidentified), dropped=tuple(ids[t] for t in dropped), warnings=tuple(warnings),
        per_floor=_per_floor(survey, r, residuals),
    )
    grid = residual_map(survey.xy[r.point], residuals, map_extent(survey, plan), residual_cells)
    return replace(fit, residual_map=grid)


BOX_MARGIN = 1.0  # metres around the survey's extent


def survey_box(survey: Survey, plan: FloorPlan | None, margin: float = BOX_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): the area a method may place a point in and sim-to-real trains over. The box
    of ``survey``'s points (the TRAINING part: a method never reads the test positions) and
    its transmitters, ``margin`` metres wider; with a plan, widened to the plan's walls and
    clipped to the plan, so a building drawn far from the plan's origin is not framed with
    the empty square between the origin and it."""
    both = np.vstack([survey.xy, survey.transmitter_xy])
    lo, hi = both.min(0) - margin, both.max(0) + margin
    if plan is not None:
        if len(plan.walls):
            ends = plan.walls.reshape(-1, 2)
            lo, hi = np.minimum(lo, ends.min(0)), np.maximum(hi, ends.max(0))
        lo, hi = np.maximum(lo, 0.0), np.minimum(hi, [plan.width, plan.height])
    return lo.astype(np.float64), hi.astype(np.float64)


def map_extent(survey: Survey, plan: FloorPlan | None) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1): the plan, else the box of the survey's points and transmitters."""
    if plan is not None:
        return 0.0, 0.0, float(plan.width), float(plan.height)
    both = np.vstack([survey.xy, survey.transmitter_xy])
    return (*both.min(0).tolist(), *both.max(0).tolist())


def residual_map(xy: np.ndarray, residuals: np.ndarray, extent: tuple[float, float, float, float],
                 cells: int = RESIDUAL_MAP_CELLS) -> dict:
    """The mean residual (measured - model, dB; signed) of the readings in each cell of a
    grid over ``extent`` (x0, y0, x1, y1), ``cells`` along its longer side; None where a
    cell has no reading. ``{"x", "y", "values", "metric"}``, values[iy][ix] at the cell
    centres (x[ix], y[iy])."""
    x0, y0, x1, y1 = extent
    step = max(x1 - x0, y1 - y0, 1e-9) / cells
    nx, ny = max(1, int(np.ceil((x1 - x0) / step))), max(1, int(np.ceil((y1 - y0) / step)))
    ix = np.clip(((xy[:, 0] - x0) / step).astype(np.int64), 0, nx - 1)
    iy = np.clip(((xy[:, 1] - y0) / step).astype(np.int64), 0, ny - 1)
    total, seen = np.zeros((ny, nx)), np.zeros((ny, nx))
    np.add.at(total, (iy, ix), residuals)
    np.add.at(seen, (iy, ix), 1)
    values = [[float(total[j, i] / seen[j, i]) if seen[j, i] else None for i in range(nx)] for j in range(ny)]
    return {"x": (x0 + step * (np.arange(nx) + 0.5)).tolist(), "y": (y0 + step * (np.arange(ny) + 0.5)).tolist(),
            "values": values, "metric": "mean_residual_db"}


def rf_model(fit: PathLossFit, ref_dbm: float | None = None, saturation: float = 1.0) -> RFModel:
    """The seed-000 ``RFModel`` of a shared fit, on the map in metres.

    Units: model power = 10^((dBm - ref_dbm) / 10), so the model's
    ``P = p0 max(d, dmin)^-zeta beta^walls`` is the fit's dBm exactly with
    ``p0 = 10^((P0 - ref_dbm) / 10)`` (P0: the dBm at 1 m), ``zeta = n``,
    ``beta = 10^(-W / 10)`` (1 without walls) and ``dmin = d0``. ``ref_dbm`` defaults to the
    strongest the model gives, P0 - 10 n log10(d0) (the dBm at d0), which is then power 1 =
    ``saturation``. Noise: the model adds Gaussian noise of std s to the field's two
    components, which at power P spreads the reading by about 20 s / (ln 10 sqrt(P)) dB; s
    is set so that this equals the fit's sigma_db at the median training reading. (Real
    shadowing is log-normal: the simulator's dB spread is smaller for strong readings and
    larger for weak ones.) A per-transmitter fit has no single model: refused. The floor
    term F is the model's ``floor_db`` (0 where the fit has none), which acts where the
    receivers and transmitters carry floors (``RFModel.amplitudes_from``; sim-to-real
    trains one floor at a time with it); a one-floor use of the model counts no floors."""
    if not fit.shared:
        raise BeaconLabError("fit.shared", "the RF model has one p0, zeta and beta: it needs a shared fit")
    p0, n = float(fit.p0_dbm[0]), float(fit.n[0])
    ref = p0 - 10 * n * np.log10(fit.d0) if ref_dbm is None else float(ref_dbm)
    median_power = 10 ** ((fit.median_dbm - ref) / 10)
    noise = fit.sigma_db * np.log(10) / 20 * np.sqrt(median_power)
    beta = 1.0 if fit.wall_db is None else float(min(10 ** (-fit.wall_db / 10), 1.0))
    return RFModel("standard", p0=float(10 ** ((p0 - ref) / 10)), zeta=max(n, 0.0), beta=beta,
                   noise_std=float(noise), saturation=saturation, dmin=fit.d0,
                   floor_db=max(fit.floor_db or 0.0, 0.0))


def model_power(dbm: np.ndarray, ref_dbm: float, saturation: float = 1.0) -> np.ndarray:
    """Real readings in the RF model's power units (see ``rf_model``): not heard (NaN) -> 0."""
    with np.errstate(invalid="ignore"):
        power = np.minimum(10 ** ((np.asarray(dbm, dtype=np.float64) - ref_dbm) / 10), saturation)
    return np.where(np.isfinite(dbm), power, 0.0)


def reference_dbm(fit: PathLossFit) -> float:
    """The ``ref_dbm`` that ``rf_model(fit)`` uses by default."""
    return float(fit.p0_dbm[0] - 10 * fit.n[0] * np.log10(fit.d0))
