"""Experiment specs: the pydantic models shared by the service and the worker.

A spec names a ``kind`` (``localization``, ``beacon-selection``, ``network-localization``,
``survey``: see ``beaconlib.survey_spec``) and its sections. Presets fill every field the
user leaves out, so a validated spec is the normalised, fully explicit form that is stored
and run. Unknown fields are rejected and every error names its field path."""

from __future__ import annotations

import difflib
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, model_validator

from beaconlib.presets import PresetName, resolve
from beaconlib.survey_spec import NO_MAP, PropagationFitSpec, SurveySpec

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Fraction = Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
FilePath = Annotated[str, Field(min_length=1, max_length=1000)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class PropagationSpec(_Strict):
    preset: Literal["standard", "thin-walls", "high-noise"] = "standard"
    p0: PositiveFloat | None = None
    zeta: NonNegFloat | None = None
    beta: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] | None = None
    noise_std: NonNegFloat | None = None
    saturation: PositiveFloat | None = None
    dmin: PositiveFloat | None = None
    fit: PropagationFitSpec | None = Field(None, description="a survey's fitted model sets the constants not given")

    def overrides(self) -> dict[str, float]:
        return {k: v for k, v in self.model_dump(exclude={"preset", "fit"}).items() if v is not None}


class BeaconSpec(_Strict):
    x: Finite
    y: Finite
    channel: Annotated[int, Field(ge=0, le=255)]


class RegularizerSpec(_Strict):
    lambda0: NonNegFloat = 0.2
    eta: Fraction = 0.25
    decay_fraction: PositiveFloat = 0.1
    decay: Literal["smooth", "steps"] = Field(
        "smooth", description="lambda0 eta^(t / (decay_fraction T)) as a smooth curve, or in steps "
        "every decay_fraction T (the reference code: eta every 100,000 of 1e6 iterations)")
    floor: NonNegFloat = 0.0


class PlacementSpec(_Strict):
    kind: Literal["learned", "fixed", "optimized"] = "learned"
    layout: Annotated[str, Field(min_length=1, max_length=100)] | None = Field(
        None, description="fixed: nbp:<name>, grid, perimeter or random")
    beacons: Annotated[list[BeaconSpec], Field(max_length=10_000)] | None = None
    count: Annotated[int, Field(ge=1, le=10_000)] | None = Field(
        None, description="fixed generators: how many; optimized: how many to add (with target: at most); "
        "learned with init 'optimized': the warm start's count (default: budget)")
    # the placement engine (kind "optimized", beaconlib.placement; docs/spec.md)
    objective: Literal["a-optimal", "d-optimal", "p75"] = Field(
        "a-optimal", description="optimized: the bound minimised over the evaluation points: the RMSE bound "
        "sqrt(mean CRLB), the error ellipse's geometric size, or the 75th percentile of the per-point bound")
    target: PositiveFloat | None = Field(
        None, description="optimized: the fewest beacons whose objective (map units) reaches this")
    robust: bool = Field(False, description="optimized: swaps minimise the worst objective with one beacon failed")
    locked: Annotated[list[BeaconSpec], Field(max_length=10_000)] | None = Field(
        None, description="optimized: beacons already mounted; they stay, the engine adds count more")
    locked_run: Annotated[int, Field(ge=1, le=2**63 - 1)] | None = Field(
        None, description="optimized: lock the placement of this stored run (the service writes its beacons "
        "into locked at submit; with locked given too, locked is what runs and this the provenance)")
    ambiguity: bool = Field(True, description="optimized (a-optimal, p75): the swaps also count far "
                            "confusions, readings alike at distant points, which the local bound cannot see")
    swap_passes: Annotated[int, Field(ge=0, le=20)] = 3
    lazy: bool = Field(True, description="optimized: lazy (accelerated) greedy evaluation")
    front: Annotated[list[Annotated[int, Field(ge=1, le=10_000)]], Field(max_length=8)] | None = Field(
        None, description="optimized: beacon counts at which an optimized layout is also scored by the kNN "
        "localizer (the count-against-accuracy front; the objective is traced at every count)")
    init: Literal["random", "optimized"] = Field(
        "random", description="learned: start the beacon layer from random logits or from the optimized layout")
    snap: bool = False
    relaxation: Literal["softmax-anneal", "gumbel-softmax", "straight-through"] = "softmax-anneal"
    budget: Annotated[int, Field(ge=1, le=10_000)] | None = None
    init_std: NonNegFloat = 1e-3
    init_none_bias: Finite = 0.0
    regularizer: RegularizerSpec = RegularizerSpec()

    @model_validator(mode="after")
    def _fixed_needs_layout(self):
        if self.kind == "fixed" and self.layout is None and self.beacons is None:
            raise ValueError("a fixed placement needs 'layout' or 'beacons'")
        engine_only = [name for name in ("target", "locked", "locked_run", "front")
                       if getattr(self, name) is not None and self.kind != "optimized"]
        if self.robust and self.kind != "optimized":
            engine_only.append("robust")
        if engine_only:
            raise ValueError(f"placement.{engine_only[0]} applies to kind 'optimized' only")
        if self.kind == "optimized":
            if self.count is None and self.target is None:
                raise ValueError("an optimized placement needs 'count' (beacons to add) or 'target'")
            if self.layout is not None or self.beacons is not None:
                raise ValueError("an optimized placement chooses its beacons: no 'layout' or 'beacons' "
                                 "(beacons already mounted go in 'locked')")
        if self.init == "optimized" and self.kind != "learned":
            raise ValueError("placement.init applies to kind 'learned' only")
        if self.init == "optimized" and self.count is None and self.budget is None:
            raise ValueError("placement.init 'optimized' needs 'count' or 'budget' (the warm start's beacons)")
        return self


class KnnSpec(_Strict):
    ks: Annotated[list[Annotated[int, Field(ge=1, le=1000)]], Field(min_length=1, max_length=1000)] = [1, 5, 10, 20]
    # the paper's "dense grid": a 0.003 lattice (333 x 233 points on map1) x 8 noisy draws;
    # kNN error falls with the database size (docs/reproduction.md, the kNN study), and a
    # k-d tree searches it in seconds
    fingerprint_step: Annotated[float, Field(gt=0.0005, le=0.5, allow_inf_nan=False)] = 0.003
    fingerprint_draws: Annotated[int, Field(ge=1, le=100)] = 8
    validation_draws: Annotated[int, Field(ge=1, le=100)] = 2


class SvmSpec(_Strict):
    discs_per_side: Annotated[int, Field(ge=1, le=40)] = 10
    radius: PositiveFloat | None = Field(None, description="disc radius; default 1.5 x disc spacing")
    C: PositiveFloat = 10.0
    gamma: PositiveFloat | Literal["scale"] = "scale"
    samples: Annotated[int, Field(ge=10, le=200_000)] = 4000


class RangingSpec(_Strict):
    samples: Annotated[int, Field(ge=10, le=200_000)] = 4000


class InferenceSpec(_Strict):
    kind: Literal["learned", "knn", "kernel-svm", "ranging"] = "learned"
    width: Annotated[int, Field(ge=4, le=8192)] | None = None
    blocks: Annotated[int, Field(ge=1, le=32)] | None = None
    input_transform: Literal["none", "log", "sqrt"] | None = None
    layers: Literal["bias-before-bn", "reference"] | None = Field(
        None, description="learned localizer's FC layers: 'reference' (no bias before BN, a learned "
        "sqrt(2) b after it, uniform +-sqrt(3/n_in) weights: the authors' code) or 'bias-before-bn' "
        "(nn.Linear's bias, which BN cancels; PyTorch's initialisation)")
    knn: KnnSpec = KnnSpec()
    svm: SvmSpec = SvmSpec()
    ranging: RangingSpec = RangingSpec()

    @model_validator(mode="after")
    def _width_groups(self):
        if self.width is not None and self.width % 4:
            raise ValueError("width must be a multiple of 4 (max-out groups of 4)")
        return self


class TrainingSpec(_Strict):
    preset: PresetName = "quick"
    iterations: Annotated[int, Field(ge=1, le=10_000_000)]
    batch_size: Annotated[int, Field(ge=2, le=100_000)]
    lr: PositiveFloat
    momentum: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]
    clip: PositiveFloat
    placement_optimizer: Literal["sgd", "adam"]
    placement_lr: PositiveFloat
    alpha_max: Annotated[float, Field(ge=1, le=1e6, allow_inf_nan=False)]
    alpha_power: PositiveFloat
    hard_fraction: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
    phases: Literal["per-beacon", "per-channel"] = Field(
        description="soft-assignment phases: one per beacon shared across channels (fast), or one per "
        "beacon and channel (the reference code); identical once the assignment is hard")
    lattice_step: Annotated[float, Field(ge=0.001, le=0.1, allow_inf_nan=False)]
    locations: Literal["lattice", "uniform"] = Field(
        "lattice", description="training receivers: the lattice points lattice_step apart (exact "
        "crossings, cheap), or a fixed set of location_count uniform draws (the reference code)")
    location_count: Annotated[int, Field(ge=1000, le=2_000_000)] = 100_000
    phase_draws: Literal["sliced", "continuous"] = Field(
        "sliced", description="phases on 32,768 angles, four per random word (fast), or one float "
        "draw each (the reference code)")
    log_every: Annotated[int, Field(ge=1)]
    snapshot_every: Annotated[int, Field(ge=0)]
    checkpoint_every: Annotated[int, Field(ge=0)]
    bn_recalibration: Annotated[int, Field(ge=0, le=10_000)] = Field(
        description="batches to re-estimate BN statistics before evaluation (0: running averages, as the paper)")
    lr_decay_start: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] | None = Field(
        None, description="fraction of the run after which the localizer's learning rate follows a "
        "cosine to 0 (null: constant, as the paper)")
    device: Literal["auto", "cpu", "cuda"] = "auto"
    compile: bool = Field(False, description="torch.compile the localizer's training forward (a one-off "
                          "compile of tens of seconds; faster steps; falls back to eager if it fails)")


class EvaluationSpec(_Strict):
    preset: PresetName = "quick"
    step: Annotated[float, Field(ge=0.001, le=0.5, allow_inf_nan=False)]
    offset: NonNegFloat
    draws: Annotated[int, Field(ge=1, le=1000)]
    block: Annotated[int, Field(ge=1, le=1000)]
    phase_draws: Literal["sliced", "continuous"] = "sliced"
    failure_draws: Annotated[int, Field(ge=0, le=100)] = Field(
        2, description="draws per point of the error with each beacon failed in turn (0: no failure analysis; "
        "placements of more than 64 beacons are not analysed)")
    failure_k: Annotated[int, Field(ge=1, le=3)] = Field(
        1, description="beacons failed at once in the failure analysis: 1 fails each in turn; 2 or 3 every set of "
        "that many where there are at most 64 sets, else 64 sets drawn with the run's seed (the worst of them "
        "reported as the worst case)")


class SelectionSpec(_Strict):
    """Seed 002: CRLB-based beacon selection."""

    study: Literal["fig3", "floorplan"] = "fig3"
    algorithms: list[Literal["global-crlb", "global-nearest", "local-nearest", "local-crlb"]] = [
        "global-crlb", "global-nearest", "local-nearest", "local-crlb"]
    nodes: Annotated[int, Field(ge=4, le=1000)] = 41
    r_tx: PositiveFloat = 100.0
    trials: Annotated[int, Field(ge=1, le=1_000_000)] = 10_000
    c_min: Annotated[int, Field(ge=3, le=100)] = 3
    c_max: Annotated[int, Field(ge=3, le=100)] | None = Field(
        None, description="largest subset size (default: beacons_in_range)")
    beacons_in_range: Annotated[int, Field(ge=3, le=20)] | None = Field(
        14, description="condition each deployment on this many beacons in range (paper: m_b = 14); "
        "null keeps whatever falls in range")
    tdma: Literal["slot", "cycle"] = Field(
        "slot", description="TDMA model of the local algorithms: 'slot', each beacon decides in its own slot on "
        "every response before it (earlier slots of the same cycle included); 'cycle', a whole cycle decides on "
        "the responses of the earlier cycles")
    bootstrap: Annotated[int, Field(ge=0, le=100_000)] = Field(
        2000, description="fig3: bootstrap resamples of the trials for the 95 % interval of each mean ratio; "
        "0 leaves the intervals out")
    path_loss_exponent: PositiveFloat = 2.3
    sigma_db: PositiveFloat = 3.92
    c: Annotated[int, Field(ge=3, le=100)] = 3
    grid_step: Annotated[float, Field(ge=0.005, le=0.5, allow_inf_nan=False)] = 0.02
    candidates: Annotated[int, Field(ge=3, le=20)] = 12

    @model_validator(mode="after")
    def _c_range(self):
        if self.c_max is not None and self.c_max < self.c_min:
            raise ValueError("c_max must be >= c_min")
        if self.beacons_in_range is not None and self.beacons_in_range >= self.nodes:
            raise ValueError("beacons_in_range must be < nodes")
        if self.c > self.candidates:
            raise ValueError("c must be <= candidates")
        return self


Offset = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]


class NetworkSpec(_Strict):
    """Seed 003: kernel-based network localization (simulation or a real signal matrix)."""

    study: Literal["fine", "coarse"] = "fine"
    field_size: PositiveFloat = 10.0
    base_sensors: Annotated[int, Field(ge=4, le=2000)] = 25
    unknown_per_side: Annotated[int, Field(ge=2, le=100)] = 20
    signal: Literal["gaussian", "polynomial"] = "gaussian"
    sigma: PositiveFloat = 2.0
    tau: NonNegFloat = 0.2
    kernel: Literal["first-tier", "second-tier", "third-tier"] | None = Field(
        None, description="null: the second tier in the fine study (the third leaves sensors unclaimed at n = 25), "
        "the third in the coarse")
    region_radius: PositiveFloat = 2.0
    poly_degree: Annotated[int, Field(ge=1, le=10)] = 2
    discs_per_side: Annotated[int, Field(ge=1, le=40)] = 10
    radius: PositiveFloat | None = None
    C: PositiveFloat = 10.0
    gamma: PositiveFloat | None = Field(None, description="third-tier Gaussian width; default 1/median sq. distance")
    delta: NonNegFloat | None = Field(None, description="first-tier shift (S+S^T)/2 + delta I; null = the "
                                      "smallest that makes the training block PSD")
    intercept: bool | None = Field(None, description="fit an SVM bias (scikit-learn SVC); false: the paper's "
                                   "literal Eq. 2-4, f = sum alpha K, no bias; null: true in the simulated studies "
                                   "(with one the support vectors are the few near the region, n_s << n, as the "
                                   "paper says), false on a measured signal matrix")
    unclaimed: Literal["largest-decision", "grid-centre"] = Field(
        "largest-decision", description="estimate of a sensor no disc claims: the centre of the disc with "
        "the largest decision value, or the centre of the disc grid")
    base_noise: NonNegFloat | None = Field(None, description="std of the base-grid perturbation; null = the "
                                           "paper's: none (coarse), L/(2 sqrt n) (fine)")
    base_grid: Literal["cell-centres", "field-edges"] = Field(
        "cell-centres", description="the base grid: at the centres of its cells, or from edge to edge of the field")
    base_offset: Offset | Annotated[list[Offset], Field(min_length=2, max_length=2)] | None = Field(
        None, description="where in its cell each base sensor sits (cell-centres grid), in spacings, one number or "
        "[x, y]; null = 0.5, the cell centre (seed 003's coarse error depends on it: see docs/reproduction.md)")
    disc_area: Literal["base-box", "field"] = Field(
        "base-box", description="where the disc grid lies: the base sensors' bounding box (Fig. 2) or the "
        "field [0, field_size]^2 (Sec. 3.3)")
    signal_csv: FilePath | None = Field(None, description="real signal matrix (m+n x m+n) CSV")
    base_positions_csv: FilePath | None = Field(None, description="CSV of x,y for the n base sensors")

    @model_validator(mode="after")
    def _defaults(self):
        if self.kernel is None:
            object.__setattr__(self, "kernel", "second-tier" if self.study == "fine" else "third-tier")
        if self.intercept is None:
            object.__setattr__(self, "intercept", self.signal_csv is None)
        return self

    @model_validator(mode="after")
    def _offset(self):
        if self.base_offset is not None and self.base_grid != "cell-centres":
            raise ValueError("base_offset applies to the cell-centres base grid only")
        return self


class ExperimentSpec(_Strict):
    kind: Literal["localization", "beacon-selection", "network-localization", "survey"] = "localization"
    name: Annotated[str, Field(min_length=1, max_length=200)] = "experiment"
    preset: PresetName | None = Field(None, description="default for training/evaluation presets")
    map: Annotated[str, Field(min_length=1, max_length=500)] = "map1"
    channels: Annotated[int, Field(ge=1, le=64)] = 8
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    propagation: PropagationSpec = PropagationSpec()
    placement: PlacementSpec = PlacementSpec()
    inference: InferenceSpec = InferenceSpec()
    # (what ``presets.resolve`` fills in for a spec that leaves them out)
    training: TrainingSpec = Field(default_factory=lambda: TrainingSpec.model_validate(resolve({})["training"]))
    evaluation: EvaluationSpec = Field(default_factory=lambda: EvaluationSpec.model_validate(resolve({})["evaluation"]))
    selection: SelectionSpec = SelectionSpec()
    network: NetworkSpec = NetworkSpec()
    survey: SurveySpec | None = None

    @model_validator(mode="before")
    @classmethod
    def _presets(cls, data):
        """Every section a preset fills, from it (``presets.resolve``)."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        if data.get("kind") == "survey" and "map" not in data:  # a survey's floor plan is optional
            data["map"] = NO_MAP
        return resolve(data)

    @property
    def needs_map(self) -> bool:
        """A localization run and the floor-plan selection study run on a floor plan; a
        survey does when it names one (``map`` other than "none")."""
        if self.kind == "survey":
            return self.map != NO_MAP
        return self.kind == "localization" or (self.kind == "beacon-selection" and self.selection.study == "floorplan")

    @property
    def progress_total(self) -> int:
        """What the ``iteration`` of a run's metrics counts up to; 0 where it counts nothing
        that ends (kNN's ``k``, studies without a loop)."""
        if self.kind == "localization" and self.inference.kind == "learned":
            return self.training.iterations
        if self.kind == "beacon-selection" and self.selection.study == "fig3":
            return self.selection.trials
        if self.kind == "survey" and "sim-to-real" in self.survey.methods:
            return self.training.iterations
        return 0

    @property
    def evaluation_protocol(self) -> str:
        """The error map's protocol as results are compared under it: ``grid 0.01+0.005,
        20 draws, block 20`` (step and offset of the grid, noise draws per point, the block
        of the max-error statistic), with ", continuous phases" where they are."""
        return protocol_label(self.evaluation.model_dump())

    @property
    def method_label(self) -> str:
        """The method as runs are grouped and listed: ``<placement>/<inference>`` for a
        localization (``learned``, ``nbp:beacon9``, ``grid(16)``, ``explicit``, with the
        relaxation and budget where they differ from the default), ``selection:<study>``,
        ``network:<kernel>``."""
        if self.kind == "beacon-selection":
            return f"selection:{self.selection.study}"
        if self.kind == "network-localization":
            return f"network:{self.network.kernel}"
        if self.kind == "survey":
            return f"survey:{self.survey.label}"[:200]
        p = self.placement
        if p.kind == "learned":
            placement = "learned" if p.relaxation == "softmax-anneal" else f"learned[{p.relaxation}]"
            if p.budget:
                placement += f"(k={p.budget})"
        elif p.beacons is not None:
            placement = "explicit"
        elif p.kind == "optimized":
            placement = "optimized" + (f"[{p.objective}]" if p.objective != "a-optimal" else "")
            placement += "-robust" if p.robust else ""
            placement += f"(+{p.count})" if p.count is not None and p.locked else f"({p.count})" if p.count else ""
            placement += f"(<={p.target:g})" if p.target is not None else ""
        else:
            placement = p.layout if p.count is None else f"{p.layout}({p.count})"
        if p.kind == "learned" and p.init == "optimized":
            placement += "[warm]"
        return f"{placement}/{self.inference.kind}"

    @model_validator(mode="after")
    def _consistent(self):
        p, inf = self.placement, self.inference
        if (self.kind == "survey") != (self.survey is not None):
            raise ValueError("a survey spec needs a 'survey' section, and only a survey spec has one")
        if self.kind == "localization":
            if inf.kind != "learned" and p.kind == "learned":
                raise ValueError(f"inference.kind {inf.kind!r} needs placement.kind 'fixed' or 'optimized'")
            for i, b in enumerate(p.locked or []):
                if b.channel >= self.channels:
                    raise ValueError(f"placement.locked.{i}.channel must be < channels ({self.channels})")
            if p.beacons is not None:
                for i, b in enumerate(p.beacons):
                    if b.channel >= self.channels:
                        raise ValueError(f"placement.beacons.{i}.channel must be < channels ({self.channels})")
            if p.budget is not None and p.kind != "learned":
                raise ValueError("placement.budget applies to learned placements only")
        return self


def protocol_label(evaluation: dict) -> str:
    """``ExperimentSpec.evaluation_protocol`` of an ``evaluation`` section as a dict."""
    label = f"grid {evaluation['step']:g}+{evaluation['offset']:g}, {evaluation['draws']} draws, " \
            f"block {evaluation['block']}"
    return label + (", continuous phases" if evaluation.get("phase_draws") == "continuous" else "")


def parse_spec(data: Any) -> ExperimentSpec:
    """Validate a spec dict (raises pydantic.ValidationError with field paths)."""
    return ExperimentSpec.model_validate(data)


def spec_json_schema() -> dict:
    return ExperimentSpec.model_json_schema()


def format_validation_error(exc, model: type[BaseModel] = ExperimentSpec) -> str:
    """Every error on one line, ``field.path: message; other.path: message``; an unknown
    field close to a known one gets "did you mean 'iterations'?"."""
    parts = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        message = err["msg"]
        if err["type"] == "extra_forbidden" and loc:
            near = _closest_field(model, loc)
            if near:
                message += f" (did you mean {'.'.join(map(str, (*loc[:-1], near)))!r}?)"
        parts.append(f"{'.'.join(str(p) for p in loc) or 'spec'}: {message}")
    return "; ".join(parts)


def _closest_field(model: type[BaseModel], loc: tuple) -> str | None:
    """The field of the section at ``loc[:-1]`` whose name is closest to ``loc[-1]``; a name
    that is exactly a field one section down is that (``iterations`` at the top level:
    ``training.iterations``)."""
    section: Any = model
    for key in loc[:-1]:
        section = _section(section, key)
        if section is None:
            return None
    if not _is_model(section):
        return None
    name = str(loc[-1])
    for field in section.model_fields:
        sub = _section(_section(section, field), None)
        if _is_model(sub) and name in sub.model_fields:
            return f"{field}.{name}"
    found = difflib.get_close_matches(name, list(section.model_fields), n=1, cutoff=0.6)
    return found[0] if found else None


def _is_model(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def _section(annotation: Any, key: Any) -> Any:
    """The type one step into ``annotation`` by ``key`` (a field name or a list index),
    through Optional, Annotated and list; None where there is no such step."""
    while True:
        origin = get_origin(annotation)
        if origin is Annotated:
            annotation = get_args(annotation)[0]
        elif origin in (Union, types.UnionType):
            models = [a for a in get_args(annotation) if a is not type(None)]
            if len(models) != 1:
                return None
            annotation = models[0]
        elif origin is list:
            if not isinstance(key, int):
                return None
            annotation, key = get_args(annotation)[0], None
        else:
            break
    if key is None:
        return annotation
    if isinstance(annotation, type) and issubclass(annotation, BaseModel) and key in annotation.model_fields:
        return annotation.model_fields[key].annotation
    return None
