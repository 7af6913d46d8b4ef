"""The ``survey`` section of an experiment spec (kind ``survey``): which dataset, how it is
read and split, the model fit, and the localization methods scored on its test points.
Kept apart from ``beaconlib.specs`` (which imports it) to keep that module readable;
pydantic only.

- ``dataset``: a path (local runs: a folder with ``points.csv`` + ``transmitters.csv``, or
  a tetam root) or a stored dataset's id (the service's; a run needs the dataset passed in);
- ``format``: ``auto`` (a folder with ``cnf/tetam.dev`` is tetam, else the CSV pair), ``csv``
  or ``tetam``; ``window``: the tetam windows and track period in seconds (default 1);
- ``max_per_point``: keep at most this many samples per (group, position), evenly spread
  (a tetam fingerprint set has ~1,800 one-second windows per surveyed point);
- ``split``: ``{by: group, train: [...], test: [...]}`` or ``{by: random, test_fraction,
  seed}`` (seed null: the spec's seed);
- ``methods``: any of ``knn``, ``weighted-knn``, ``kernel-svm``, ``ranging``, ``mlp``,
  ``sim-to-real`` (trains with the spec's ``training`` and ``inference``), ``gp-fingerprint``
  (Gaussian-process signal maps and a likelihood over position, ``beaconlib.survey.gp``) and
  ``ensemble`` (the mean of the other listed methods' estimates: two or more);
- ``validation``: how k and the method are chosen (``beaconlib.survey.methods.validation_folds``):
  ``{by: auto|block|point|group, folds, block}``: the scheme the split asks (``auto``, the
  default), whole spatial blocks, positions or recordings out;
- ``fit``: ``shared`` (one P0, n, W) or per transmitter (P0_t, n_t, one W), the loss, its
  scale and d0 (``beaconlib.survey.fit``); ``missing_dbm``: "not heard" in a fingerprint;
- ``keep``: which k of the installed transmitters to keep (``beaconlib.survey.keep``): for
  k = k_min .. k_max (null: all), subsets by ``selectors`` scored by ``method`` on the test
  points; off (null) unless given."""

from __future__ import annotations

from typing import Annotated, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, StrictInt, field_validator, model_validator

from beaconlib.errors import BeaconLabError

Method = Literal["knn", "weighted-knn", "kernel-svm", "ranging", "mlp", "sim-to-real", "gp-fingerprint", "ensemble"]
METHODS = get_args(Method)
DEFAULT_METHODS = ["knn", "weighted-knn", "kernel-svm", "ranging", "mlp", "gp-fingerprint", "ensemble"]
NO_MAP = "none"  # a survey spec's map when it has no floor plan (no walls in the fit)

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
GroupName = Annotated[str, Field(min_length=1, max_length=200)]
Groups = Annotated[list[GroupName], Field(min_length=1, max_length=10_000)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class SurveySplitSpec(_Strict):
    by: Literal["group", "random"] = "group"
    train: Groups | None = None
    test: Groups | None = None
    test_fraction: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 0.3
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] | None = None

    @model_validator(mode="after")
    def _groups(self):
        if self.by == "group":
            if not self.train or not self.test:
                raise ValueError("a split by group needs 'train' and 'test' groups")
            both = sorted(set(self.train) & set(self.test))
            if both:
                raise ValueError(f"group(s) {both} in both train and test")
        elif self.train is not None or self.test is not None:
            raise ValueError("a random split takes test_fraction and seed, not train / test groups")
        return self


class SurveyFitSpec(_Strict):
    shared: bool = True
    loss: Literal["huber", "linear"] = "huber"
    f_scale: PositiveFloat | None = Field(None, description="Huber scale in dB; null: 1.345 x the robust "
                                          "sigma of a least-squares start")
    d0: PositiveFloat = Field(1.0, description="metres: distances below count as d0")


class SurveyKnnSpec(_Strict):
    ks: Annotated[list[Annotated[int, Field(ge=1, le=1000)]], Field(min_length=1, max_length=100)] = [
        1, 2, 3, 5, 8, 12, 20, 30]


class SurveyValidationSpec(_Strict):
    """How the hyper-parameters (kNN's k) and the method are chosen: grouped cross-validation
    over the training part, whole spatial blocks, surveyed positions or recordings (groups)
    held out together. ``auto`` matches what the split asks (``resolve_validation``): positions
    out for a random split (its test points interleave with the training points), a group out
    for a split by group when the training part has two or more (the test is another
    recording), else positions out (the same building at another time)."""

    by: Literal["auto", "block", "point", "group"] = "auto"
    folds: Annotated[int, Field(ge=2, le=50)] = 5
    block: PositiveFloat | None = Field(None, description="metres; null: a quarter of the training extent's "
                                        "longer side")


class SurveySvmSpec(_Strict):
    discs_per_side: Annotated[int, Field(ge=2, le=40)] = 10
    radius: PositiveFloat | None = Field(None, description="metres; default 1.5 x disc spacing")
    C: PositiveFloat = 10.0
    gamma: PositiveFloat | Literal["scale"] = "scale"
    samples: Annotated[int, Field(ge=10, le=50_000)] = 4000


class SurveyMlpSpec(_Strict):
    hidden: Annotated[list[Annotated[int, Field(ge=1, le=4096)]], Field(min_length=1, max_length=8)] = [64, 64]
    iterations: Annotated[int, Field(ge=1, le=10_000)] = 500


KeepSelector = Literal["crlb-greedy", "learned", "random"]
KeepMethod = Literal["knn", "weighted-knn", "kernel-svm", "ranging", "mlp"]


class SurveyKeepSpec(_Strict):
    k_min: Annotated[int, Field(ge=1, le=10_000)] = 3
    k_max: Annotated[int, Field(ge=1, le=10_000)] | None = Field(None, description="null: every transmitter")
    selectors: Annotated[list[KeepSelector], Field(min_length=1, max_length=3)] = Field(
        default_factory=lambda: ["crlb-greedy", "learned", "random"])
    draws: Annotated[int, Field(ge=1, le=1000)] = Field(20, description="random subsets per k")
    method: KeepMethod = Field("weighted-knn", description="scores each subset on the test points")
    learned_iterations: Annotated[int, Field(ge=1, le=100_000)] = Field(
        300, description="training iterations of the learned selection, per k (a smoke-sized localizer)")
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] | None = Field(None, description="random draws; null: the spec's")

    @model_validator(mode="after")
    def _checks(self):
        if len(set(self.selectors)) != len(self.selectors):
            raise ValueError("selectors are listed once each")
        if self.k_max is not None and self.k_max < self.k_min:
            raise ValueError(f"k_max ({self.k_max}) is below k_min ({self.k_min})")
        return self


class SurveySpec(_Strict):
    dataset: Annotated[StrictInt, Field(ge=1)] | Annotated[str, Field(min_length=1, max_length=1000)]
    format: Literal["auto", "csv", "tetam"] = "auto"
    window: PositiveFloat | None = Field(None, description="tetam: seconds per window (default 1)")
    max_per_point: Annotated[int, Field(ge=1, le=1_000_000)] | None = None
    split: SurveySplitSpec
    methods: Annotated[list[Method], Field(min_length=1, max_length=len(METHODS))] = Field(
        default_factory=lambda: list(DEFAULT_METHODS))
    fit: SurveyFitSpec = SurveyFitSpec()
    missing_dbm: Annotated[float, Field(ge=-200, le=0, allow_inf_nan=False)] = -110.0
    knn: SurveyKnnSpec = SurveyKnnSpec()
    validation: SurveyValidationSpec = SurveyValidationSpec()
    svm: SurveySvmSpec = SurveySvmSpec()
    mlp: SurveyMlpSpec = SurveyMlpSpec()
    keep: SurveyKeepSpec | None = None

    @field_validator("methods")
    @classmethod
    def _methods(cls, methods):
        """Refused at ``survey.methods``: a method listed twice, or an ensemble of fewer than two."""
        if len(set(methods)) != len(methods):
            raise ValueError("methods are listed once each")
        if "ensemble" in methods and len(methods) < 3:
            raise ValueError("ensemble averages the other methods' estimates: list two or more beside it")
        return methods

    @model_validator(mode="after")
    def _checks(self):
        if len(set(self.methods)) != len(self.methods):
            raise ValueError("methods are listed once each")
        if self.window is not None and self.format == "csv":
            raise ValueError("window applies to the tetam layout only")
        return self

    @property
    def label(self) -> str:
        split = self.split
        if split.by == "random":
            return f"random {split.test_fraction:g}"
        return f"{'+'.join(split.train)}->{'+'.join(split.test)}"


class PropagationFitSpec(_Strict):
    """``propagation.fit`` of a localization spec: the shared path-loss fit of a survey
    drives the simulator (``beaconlib.survey.simulate``). The map must be the survey's, in
    metres; explicit ``propagation`` constants beside it win over the fitted ones."""

    dataset: Annotated[StrictInt, Field(ge=1)] | Annotated[str, Field(min_length=1, max_length=1000)]
    format: Literal["auto", "csv", "tetam"] = "auto"
    window: PositiveFloat | None = None
    groups: Groups | None = Field(None, description="the groups fitted; null: every group")
    loss: Literal["huber", "linear"] = "huber"
    d0: PositiveFloat = 1.0


def dataset_ref(spec: dict) -> int | str | None:
    """The survey dataset a (normalised, JSON) spec names: a survey's ``survey.dataset`` or a
    localization spec's ``propagation.fit.dataset`` (an id in the service, a path locally);
    None when it names none."""
    if not isinstance(spec, dict):
        return None
    if spec.get("kind") == "survey":
        return (spec.get("survey") or {}).get("dataset")
    if spec.get("kind", "localization") == "localization":
        return ((spec.get("propagation") or {}).get("fit") or {}).get("dataset")
    return None


def keep_range(k_min: int, k_max: int | None, count: int) -> tuple[int, int]:
    """(k_min, k_max) of ``survey.keep`` against the ``count`` installed transmitters (k_max
    None: all). Here, not in ``beaconlib.survey.keep``, so that the service checks a stored
    dataset's count at submit without importing torch."""
    if k_min < 1:
        raise BeaconLabError("survey.keep.k_min", f"must be at least 1, got {k_min}")
    if k_min > count:
        raise BeaconLabError("survey.keep.k_min", f"{k_min} exceeds the survey's {count} transmitters")
    top = count if k_max is None else k_max
    if top > count:
        raise BeaconLabError("survey.keep.k_max", f"{top} exceeds the survey's {count} transmitters")
    if top < k_min:
        raise BeaconLabError("survey.keep.k_max", f"{top} is below k_min ({k_min})")
    return k_min, top
