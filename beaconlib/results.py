"""The run result contract: what ``run_experiment`` returns (once JSON-cleaned), what a
worker writes to ``result.json`` and sends to the service on completion.

``validate_result(doc)`` parses a result document strictly: no unknown fields, numbers
finite (non-finite values are written as null where a value may be missing), error
metrics non-negative, the history's ``iteration`` column strictly increasing integers
and every other series as long as it, grids of ``len(y) x len(x)`` values, and every
size bounded. Errors are ``pydantic.ValidationError`` naming the field path. Depends on
pydantic only (the service validates results without importing torch)."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from beaconlib.specs import ExperimentSpec

MAX_HISTORY_POINTS = 1_000_000  # per series (history, curve)
MAX_SERIES = 1000  # series per history / curve, metrics and timings per document
MAX_GRID_SIDE = 1000  # error maps and CRLB maps: at most 1000 x 1000 values
MAX_ESTIMATES = 1_000_000  # positions per estimates list
MAX_BEACONS = 10_000  # beacons of a placement (the map's site limit)
MAX_CHANNELS = 256
MAX_ITERATION = 2**62
MAX_INT = 2**53  # integers in metrics: exactly representable as doubles
MAX_NAME = 100  # metric, series, timing and map names (the service stores series names in 100 characters)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Name = Annotated[StrictStr, Field(min_length=1, max_length=MAX_NAME)]
Short = Annotated[StrictStr, Field(max_length=MAX_NAME)]
Message = Annotated[StrictStr, Field(min_length=1, max_length=500)]
NonNegFinite = Annotated[float, Field(ge=0, allow_inf_nan=False)]
_ERROR_METRIC = re.compile(r"(^|_)(rmse|mse|error)(_|$)")


def is_error_metric(name: str) -> bool:
    """rmse, max_error, mean_error, final_mse, validation_rmse_k5, ...: never negative."""
    return bool(_ERROR_METRIC.search(name))


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


def _fail(loc: tuple, message: str, value: Any):
    """A ValidationError at ``loc`` (relative to the field being validated)."""
    raise ValidationError.from_exception_data("ResultDocument", [InitErrorDetails(
        type=PydanticCustomError("invalid_result", message), loc=loc, input=value)])


def _finite_number(value: Any, loc: tuple, allow_none: bool = True) -> float | int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(loc, f"must be a number{' or null' if allow_none else ''}, got {type(value).__name__}", value)
    if isinstance(value, float) and not (value == value and abs(value) != float("inf")):
        _fail(loc, "must be a finite number", value)
    if isinstance(value, int) and abs(value) > MAX_INT:
        _fail(loc, "integer out of range (|x| <= 2**53)", value)
    return value


def _number_list(values: Any, loc: tuple, max_length: int) -> list:
    if not isinstance(values, list):
        _fail(loc, "must be a list of numbers", values)
    if len(values) > max_length:
        _fail(loc, f"at most {max_length:,} values, got {len(values):,}", len(values))
    return [_finite_number(v, (*loc, i)) for i, v in enumerate(values)]


def _check_names(data: dict) -> None:
    if len(data) > MAX_SERIES:
        _fail((), f"at most {MAX_SERIES} entries, got {len(data)}", len(data))
    for key in data:
        if not isinstance(key, str) or not 1 <= len(key) <= MAX_NAME:
            _fail((str(key)[:MAX_NAME],), f"names are 1..{MAX_NAME} characters", key)


class BeaconOut(_Strict):
    x: Finite
    y: Finite
    channel: Annotated[StrictInt, Field(ge=0, lt=MAX_CHANNELS)]


class PlacementOut(_Strict):
    channels: Annotated[StrictInt, Field(ge=1, le=MAX_CHANNELS)]
    beacons: Annotated[list[BeaconOut], Field(max_length=MAX_BEACONS)]

    @model_validator(mode="after")
    def _channels(self):
        for i, b in enumerate(self.beacons):
            if b.channel >= self.channels:
                raise ValueError(f"beacons.{i}.channel must be < channels ({self.channels})")
        return self


class GridOut(_Strict):
    """Values on a regular grid: ``values[iy][ix]`` at (x[ix], y[iy]); null where undefined."""

    x: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID_SIDE)]
    y: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID_SIDE)]
    values: Annotated[list[Annotated[list[NonNegFinite | None], Field(max_length=MAX_GRID_SIDE)]],
                      Field(max_length=MAX_GRID_SIDE)]
    metric: Name

    @model_validator(mode="after")
    def _shape(self):
        if len(self.values) != len(self.y):
            raise ValueError(f"values must have len(y) = {len(self.y)} rows, got {len(self.values)}")
        for i, row in enumerate(self.values):
            if len(row) != len(self.x):
                raise ValueError(f"values.{i} must have len(x) = {len(self.x)} values, got {len(row)}")
        return self


class CrlbMapOut(GridOut):
    c: Annotated[StrictInt, Field(ge=1, le=10_000)]


Point = Annotated[list[Finite], Field(min_length=2, max_length=2)]  # [x, y]


class EstimatesOut(_Strict):
    """network-localization: positions of the unknown sensors (true, estimated), the base
    sensors, and the coarse study's per-unknown answer (inside the region or not)."""

    true: Annotated[list[Point], Field(max_length=MAX_ESTIMATES)] | None = None
    estimated: Annotated[list[Point], Field(max_length=MAX_ESTIMATES)] | None = None
    base: Annotated[list[Point], Field(max_length=MAX_ESTIMATES)] | None = None
    inside_predicted: Annotated[list[StrictBool], Field(max_length=MAX_ESTIMATES)] | None = None


class SignedGridOut(_Strict):
    """A grid of signed values (a fit's mean residual in dB): ``values[iy][ix]``, null where empty."""

    x: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID_SIDE)]
    y: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID_SIDE)]
    values: Annotated[list[Annotated[list[Finite | None], Field(max_length=MAX_GRID_SIDE)]],
                      Field(max_length=MAX_GRID_SIDE)]
    metric: Name

    @model_validator(mode="after")
    def _shape(self):
        return GridOut._shape(self)


class FitParameterOut(_Strict):
    """A fitted parameter and its 95 % interval; ``identifiable`` false (value and interval
    null): the readings cannot tell it (a wall term no reading informs, a transmitter a
    per-transmitter fit left out)."""

    name: Name
    transmitter: Short | None = None
    value: Finite | None
    ci_low: Finite | None
    ci_high: Finite | None
    identifiable: StrictBool = True

    @model_validator(mode="after")
    def _told(self):
        missing = [v is None for v in (self.value, self.ci_low, self.ci_high)]
        if any(missing) and not all(missing) or all(missing) == self.identifiable:
            raise ValueError("an identifiable parameter has a value and an interval, one that is not has none")
        return self


class FloorFitOut(_Strict):
    readings: Annotated[StrictInt, Field(ge=0, le=MAX_INT)]
    rms_db: NonNegFinite
    other_floor_share: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] | None = None


class SurveyFitOut(_Strict):
    """The path-loss fit of a survey run (``beaconlib.survey.fit``)."""

    shared: StrictBool
    loss: Name
    d0: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    readings: Annotated[StrictInt, Field(ge=0, le=MAX_INT)]
    f_scale: NonNegFinite | None = None
    rms_db: NonNegFinite
    sigma_db: NonNegFinite
    rms_db_per_transmitter: Annotated[dict[Name, NonNegFinite | None], Field(max_length=MAX_BEACONS)]
    parameters: Annotated[list[FitParameterOut], Field(max_length=2 * MAX_BEACONS + 2)]
    residual_map: SignedGridOut | None = None
    dropped: Annotated[list[Name], Field(max_length=MAX_BEACONS)] = []
    per_floor: Annotated[dict[Name, FloorFitOut], Field(max_length=200)] | None = None


class TransmitterOut(_Strict):
    id: Name
    x: Finite
    y: Finite


class SurveyPointsOut(_Strict):
    """The test points (true positions, groups) and each method's error at each, in metres."""

    xy: Annotated[list[Point], Field(max_length=MAX_ESTIMATES)]
    group: Annotated[list[Short], Field(max_length=MAX_ESTIMATES)]
    errors: Annotated[dict[Name, Annotated[list[NonNegFinite], Field(max_length=MAX_ESTIMATES)]], Field(max_length=16)]

    @model_validator(mode="after")
    def _lengths(self):
        if len(self.group) != len(self.xy):
            raise ValueError(f"group has {len(self.group)} entries for {len(self.xy)} points")
        for name, errors in self.errors.items():
            if len(errors) != len(self.xy):
                raise ValueError(f"errors.{name} has {len(errors)} values for {len(self.xy)} points")
        return self


class KeepCurveOut(_Strict):
    """A selector's keep-k curve: per k, mean and P75 error on the test points, the spread over
    random draws (m), the subset (ids), CRLB-greedy's mean sqrt(CRLB) (m; null: infinite)."""

    k: Annotated[list[Annotated[StrictInt, Field(ge=1, le=MAX_BEACONS)]], Field(min_length=1, max_length=MAX_BEACONS)]
    mean_error: Annotated[list[NonNegFinite], Field(max_length=MAX_BEACONS)]
    p75_error: Annotated[list[NonNegFinite], Field(max_length=MAX_BEACONS)]
    spread: Annotated[list[NonNegFinite], Field(max_length=MAX_BEACONS)] | None = None
    subsets: Annotated[list[Annotated[list[Name], Field(max_length=MAX_BEACONS)]],
                       Field(max_length=MAX_BEACONS)] | None = None
    crlb: Annotated[list[NonNegFinite | None], Field(max_length=MAX_BEACONS)] | None = None

    @model_validator(mode="after")
    def _lengths(self):
        if any(b <= a for a, b in zip(self.k, self.k[1:], strict=False)):
            raise ValueError("k must be strictly increasing")
        for name in ("mean_error", "p75_error", "spread", "subsets", "crlb"):
            values = getattr(self, name)
            if values is not None and len(values) != len(self.k):
                raise ValueError(f"{name} has {len(values)} entries for {len(self.k)} values of k")
        for i, (k, subset) in enumerate(zip(self.k, self.subsets or [], strict=False)):
            if len(subset) != k or len(set(subset)) != k:
                raise ValueError(f"subsets.{i} must hold {k} distinct transmitters")
        return self


class SurveyKeepOut(_Strict):
    """Which transmitters to keep (``beaconlib.survey.keep``): the scoring method, the
    number of installed transmitters and a curve per selector."""

    method: Name
    transmitters: Annotated[StrictInt, Field(ge=1, le=MAX_BEACONS)]
    curves: Annotated[dict[Name, KeepCurveOut], Field(min_length=1, max_length=3)]


class FoldsOut(_Strict):
    """How a training part was dealt into validation folds (``beaconlib.survey.methods``):
    whole blocks of ``block_m`` metres, positions or groups, ``groups`` of them in ``folds``."""

    by: Literal["block", "point", "group"]
    folds: Annotated[StrictInt, Field(ge=2)]
    block_m: NonNegFinite | None = None
    groups: Annotated[StrictInt, Field(ge=2)]


class ValidationCurveOut(FoldsOut):
    """A hyper-parameter chosen by grouped cross-validation (``beaconlib.survey.methods``):
    the values tried, the held-out score of each (``mean_error_m``: metres; kNN's
    ``floor_miss_rate``: the share put on another floor), the chosen one, and how the
    training part was grouped (by block of ``block_m`` metres, or by point) into folds."""

    parameter: Name
    values: Annotated[list[StrictInt], Field(min_length=1, max_length=1000)]
    score: Literal["mean_error_m", "floor_miss_rate"]
    scores: Annotated[list[NonNegFinite], Field(min_length=1, max_length=1000)]
    chosen: StrictInt

    @model_validator(mode="after")
    def _chosen(self):
        if len(self.values) != len(self.scores):
            raise ValueError(f"scores has {len(self.scores)} entries for {len(self.values)} values")
        if self.chosen not in self.values:
            raise ValueError(f"chosen {self.chosen} is not among the values tried")
        return self


class MethodPickOut(FoldsOut):
    """The method chosen on validation (``beaconlib.survey.run.validated_pick``): each method
    trained on the training part less one validation fold and scored on that fold (``score``:
    its P75 in metres); how the fold was made; each method's validation summary. Test
    errors are in ``SurveyOut.methods``, never used for the pick."""

    parameter: Literal["method"]
    values: Annotated[list[Name], Field(min_length=2, max_length=16)]
    score: Literal["p75_m"]
    scores: Annotated[list[NonNegFinite], Field(min_length=2, max_length=16)]
    chosen: Name
    held_out_samples: Annotated[StrictInt, Field(ge=1)]
    trained_samples: Annotated[StrictInt, Field(ge=1)]
    summaries: Annotated[dict[Name, dict[Name, NonNegFinite | None]], Field(max_length=16)]

    @model_validator(mode="after")
    def _chosen(self):
        if len(self.values) != len(self.scores) or self.chosen not in self.values:
            raise ValueError("the pick's scores must match its methods and the chosen one be among them")
        return self


class SurveyOut(_Strict):
    """A survey run: the dataset's summary, its transmitters, the fit, each method's
    summary (mean, median, rmse, p75, p95 in metres; floor_hit_rate) and the test points."""

    dataset: Annotated[dict[Name, Short | StrictBool | StrictInt | Finite | None], Field(max_length=100)]
    transmitters: Annotated[list[TransmitterOut], Field(max_length=MAX_BEACONS)]
    fit: SurveyFitOut | None = None
    methods: Annotated[dict[Name, dict[Name, NonNegFinite | None]], Field(max_length=16)]
    test_points: SurveyPointsOut
    keep: SurveyKeepOut | None = None
    warnings: Annotated[list[Message], Field(max_length=MAX_BEACONS + 100)] = []
    validation: Annotated[dict[Name, ValidationCurveOut], Field(max_length=16)] = {}
    pick: MethodPickOut | None = None  # the best method, chosen on validation
    # chance (the training part's centre) and the ten-line reference kNN on the same test points
    baselines: Annotated[dict[Name, dict[Name, NonNegFinite | None]], Field(max_length=4)] = {}

    @model_validator(mode="after")
    def _keep_ids(self):
        if self.keep is None:
            return self
        ids = {t.id for t in self.transmitters}
        if self.keep.transmitters != len(ids):
            raise ValueError(f"keep.transmitters is {self.keep.transmitters}, the survey has {len(ids)}")
        for name, curve in self.keep.curves.items():
            if curve.k[-1] > len(ids):
                raise ValueError(f"keep.curves.{name}: k up to {curve.k[-1]} of {len(ids)} transmitters")
            for i, subset in enumerate(curve.subsets or []):
                unknown = sorted(set(subset) - ids)
                if unknown:
                    raise ValueError(f"keep.curves.{name}.subsets.{i}: unknown transmitter(s) {unknown[:5]}")
        return self


Scalar = Short | StrictBool | StrictInt | Annotated[StrictFloat, Field(allow_inf_nan=False)] | None


class EnvironmentOut(_Strict):
    """Versions, device and seed of the run; the worker adds how it ran (e.g. ``threads``,
    ``omp_dynamic``): further entries are short scalars."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False, strict=True)
    __pydantic_extra__: dict[str, Scalar]
    versions: Annotated[dict[Name, Short], Field(max_length=100)]
    device: Short
    seed: Annotated[StrictInt, Field(ge=0, le=2**31 - 1)]
    threads: Annotated[StrictInt, Field(ge=1, le=65_536)] | None = None

    @model_validator(mode="after")
    def _few_extras(self):
        extra = self.__pydantic_extra__ or {}
        if len(extra) > 100 or any(len(k) > MAX_NAME for k in extra):
            raise ValueError(f"at most 100 further entries, names of at most {MAX_NAME} characters")
        return self


def _series_table(value: dict | None, names: set[str], loc: str) -> dict | None:
    """Named number series of equal length (nulls allowed), only ``names``."""
    if value is None:
        return None
    unknown = sorted(set(value) - names)
    if unknown:
        _fail((unknown[0],), f"unknown series; one of {sorted(names)}", unknown[0])
    length = None
    for name, values in value.items():
        values = _number_list(values, (name,), MAX_HISTORY_POINTS)
        if length is not None and len(values) != length:
            _fail((name,), f"{len(values)} values where the others have {length}", len(values))
        length = len(values)
    return value


class DesignOut(_Strict):
    """The placement engine's answer (``placement.kind`` optimized, or a learned run's warm
    start): the objective minimised and its value (map units), the locked beacons (the
    placement's first ``locked``), what each added beacon gains (the objective without it
    less with it), the objective's trace (greedy steps, then swaps: ``phase`` 0 / 1), the
    front (the objective of the greedy layout at each count) and, where asked, the front's
    counts scored by the kNN localizer."""

    objective: Literal["a-optimal", "d-optimal", "p75"]
    value: NonNegFinite
    bound: NonNegFinite
    robust_value: NonNegFinite | None = None
    locked: Annotated[StrictInt, Field(ge=0, le=MAX_BEACONS)]
    gains: Annotated[list[Finite], Field(max_length=MAX_BEACONS)]
    target_met: StrictBool | None = None
    seconds: NonNegFinite
    evaluations: Annotated[StrictInt, Field(ge=0, le=MAX_INT)]
    trace: dict[str, list[Any]]
    front: dict[str, list[Any]]
    scored: dict[str, list[Any]] | None = None

    @field_validator("trace")
    @classmethod
    def _trace(cls, value):
        return _series_table(value, {"step", "beacons", "objective", "expected", "phase"}, "trace")

    @field_validator("front")
    @classmethod
    def _front(cls, value):
        return _series_table(value, {"beacons", "objective"}, "front")

    @field_validator("scored")
    @classmethod
    def _scored(cls, value):
        return _series_table(value, {"beacons", "objective", "rmse", "p75_error", "chance_rmse"}, "scored")


class FailuresOut(_Strict):
    """Each beacon failed in turn (in the placement's order), or each of ``sets`` of ``k``
    beacons failed at once: the localizer's RMSE (trained with every beacon;
    ``evaluation.failure_draws`` draws a point) and the bound, with the RMSE under the same
    draws with none failed."""

    rmse: Annotated[list[NonNegFinite], Field(max_length=MAX_BEACONS)] | None = None
    none_rmse: NonNegFinite | None = None
    bound: Annotated[list[NonNegFinite], Field(max_length=MAX_BEACONS)] | None = None
    # evaluation.failure_k > 1: how many fail at once, and which (indices into the placement)
    k: Annotated[int, Field(ge=2, le=3)] | None = None
    sets: Annotated[list[Annotated[list[Annotated[int, Field(ge=0, le=MAX_BEACONS)]], Field(min_length=2,
                                                                                           max_length=3)]],
                    Field(max_length=MAX_BEACONS)] | None = None


class ResultDocument(BaseModel):
    """What every run writes to ``result.json`` and a worker sends on completion."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    kind: Literal["localization", "beacon-selection", "network-localization", "survey"]
    spec: dict[str, Any] = Field(description="the normalised ExperimentSpec that ran")
    metrics: dict[str, Any] = Field(description="name -> finite number or null; error metrics >= 0; "
                                    "num_beacons an integer in [0, 2**31 - 1]")
    placement: PlacementOut | None = None
    error_map: GridOut | None = None
    crlb_maps: Annotated[dict[Name, CrlbMapOut], Field(max_length=16)] | None = None
    history: dict[str, list[Any]] = Field(description="series of equal length; 'iteration' strictly "
                                          "increasing integers in [0, 2**62]")
    curve: dict[str, list[Any]] | None = Field(None, description="series of equal length")
    estimates: EstimatesOut | None = None
    survey: SurveyOut | None = None
    design: DesignOut | None = None
    failures: FailuresOut | None = None
    timing: Annotated[dict[Name, Annotated[NonNegFinite, Field(strict=True)]], Field(max_length=100)]
    environment: EnvironmentOut

    @field_validator("spec")
    @classmethod
    def _spec(cls, value: dict) -> dict:
        ExperimentSpec.model_validate(value)  # errors carry the path under spec
        return value

    @field_validator("metrics")
    @classmethod
    def _metrics(cls, value: dict) -> dict:
        _check_names(value)
        for name, v in value.items():
            v = _finite_number(v, (name,))
            if name == "num_beacons":
                if v is not None and not (isinstance(v, int) and 0 <= v <= 2**31 - 1):
                    _fail((name,), "must be an integer in [0, 2**31 - 1]", v)
            elif v is not None and v < 0 and is_error_metric(name):
                _fail((name,), "an error metric cannot be negative", v)
        return value

    @field_validator("history", "curve")
    @classmethod
    def _series(cls, value: dict | None) -> dict | None:
        if value is None:
            return None
        _check_names(value)
        length, first = None, None
        out = {}
        for name, values in value.items():
            values = _iterations(values) if name == "iteration" else _number_list(values, (name,), MAX_HISTORY_POINTS)
            if length is not None and len(values) != length:
                _fail((name,), f"{len(values)} values where {first!r} has {length}", len(values))
            length, first = (len(values), name) if length is None else (length, first)
            out[name] = values
        return out

    @model_validator(mode="after")
    def _consistent(self):
        if self.spec.get("kind") != self.kind:
            _fail(("kind",), f"differs from spec.kind {self.spec.get('kind')!r}", self.kind)
        return self


def _iterations(values: Any) -> list[int]:
    """Strictly increasing integers in [0, 2**62]; integral floats (10.0) are integers."""
    loc = ("iteration",)
    if not isinstance(values, list):
        _fail(loc, "must be a list of integers", values)
    if len(values) > MAX_HISTORY_POINTS:
        _fail(loc, f"at most {MAX_HISTORY_POINTS:,} values, got {len(values):,}", len(values))
    out: list[int] = []
    for i, v in enumerate(values):
        if isinstance(v, float) and v.is_integer() and abs(v) <= MAX_ITERATION:
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            _fail((*loc, i), "must be an integer", v)
        if not 0 <= v <= MAX_ITERATION:
            _fail((*loc, i), "must be in [0, 2**62]", v)
        if out and v <= out[-1]:
            _fail((*loc, i), f"must be greater than the iteration before it ({out[-1]})", v)
        out.append(v)
    return out


def clean(value):
    """JSON-safe: non-finite floats become null, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def result_document(result: dict) -> dict:
    """The JSON document of a ``run_experiment`` result: private ``_`` keys dropped, cleaned."""
    return clean({k: v for k, v in result.items() if not k.startswith("_")})


def validate_result(doc: dict) -> ResultDocument:
    """Parse a result document (raises ``pydantic.ValidationError`` with field paths)."""
    return ResultDocument.model_validate(doc)


def result_json_schema() -> dict:
    return ResultDocument.model_json_schema()
