"""Write a run's Rerun recording (rerun-sdk 0.41, one explicit RecordingStream per run).

Layout: ``map/walls``, ``map/sites``, ``map/bounds`` (static); ``map/beacons``: a learned
placement's snapshots on timeline ``iteration``, a fixed layout once, static (so it shows
on every timeline: a kNN run's only other timeline is ``k``); ``map/channel_legend`` (one
labelled swatch per channel the placement uses, below the plan); ``metrics/<name>`` (scalar
series, sent in bulk with ``send_columns``; ``loss`` and ``mse`` also as
``metrics/log10_<name>``, since a 0.41 TimeSeriesView has no log axis); ``map/error_map``
(the final error map as a coloured image aligned with the floor plan) and ``crlb/<algorithm>``
maps, each with a colour bar and its range under ``legends/<entity>``; study curves
(``curves/<name>`` on timeline ``c`` or ``k``). A survey run adds ``map/transmitters``,
``map/test_points`` (coloured by the best method's error), ``survey/fit_residual`` (the
fit's signed mean residual per cell in dB, a diverging colour bar symmetric about 0) and,
with a keep-k study, ``curves/keep/keep_<selector>`` (mean error in metres against k on
timeline ``k``, ``..._p75`` beside it); its maps are in metres. Coordinates are map units with y flipped
(view y points down), so the floor plan reads as drawn.

The default blueprint is built from what the run logged: the floor plan with the beacons
over the error map and its colour bar (walls, sites and beacons alone before a run has an
error map), one view per other image, one plot per scale (``beacons`` in the hundreds would
flatten ``alpha`` or ``entropy``), nothing for what the run has not, and the time cursor
following the newest data."""

from __future__ import annotations

import math
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from beaconlib import FloorPlan, channel_colour

UNIT = "map units"
LOG10 = ("loss", "mse")  # plotted as log10: they fall by orders of magnitude
# (plot title, series): series of one scale share a plot; any other series gets its own
PLOTS = {"loss": "log10 loss & MSE", "mse": "log10 loss & MSE", "alpha": "temperature alpha",
         "lambda": "regularizer weight lambda", "entropy": "entropy", "beacons": "beacons",
         "validation_rmse": f"kNN validation RMSE ({UNIT}) vs k", "trials_per_c": "trials per c",
         "global-crlb": "CRLB / optimum vs c", "global-nearest": "CRLB / optimum vs c",
         "local-nearest": "CRLB / optimum vs c", "local-crlb": "CRLB / optimum vs c"}
# Tableau 10 order: distinct at a glance, and none is a channel colour's near twin in one plot
SERIES_COLOURS = {"loss": (31, 119, 180), "mse": (255, 127, 14), "alpha": (44, 160, 44),
                  "lambda": (214, 39, 40), "entropy": (148, 103, 189), "beacons": (140, 86, 75),
                  "validation_rmse": (23, 190, 207), "global-crlb": (31, 119, 180),
                  "global-nearest": (255, 127, 14), "local-nearest": (44, 160, 44),
                  "local-crlb": (214, 39, 40), "trials_per_c": (127, 127, 127)}
OTHER_COLOURS = [(227, 119, 194), (188, 189, 34), (23, 190, 207), (140, 86, 75), (148, 103, 189),
                 (127, 127, 127), (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40)]
METRIC_LABELS = {"rmse": "RMSE", "sqrt_crlb": "sqrt(CRLB)", "mean_error": "mean error",
                 "mean_residual_db": "mean residual"}
# a study's statistics of one series: the 95 % interval beside its mean, the median on its own
STATISTICS = {"_ci_low": "", "_ci_high": "", "_median": "median "}
SELECTORS = ("crlb-greedy", "learned", "random")  # a survey's keep-k study, one series each
PLOTS.update({f"keep_{s}": "keep k transmitters: mean error on the test points (m)" for s in SELECTORS})
PLOTS.update({f"keep_{s}_p75": "keep k transmitters: P75 error on the test points (m)" for s in SELECTORS})
SERIES_COLOURS.update({f"keep_{s}": c for s, c in zip(SELECTORS, [(31, 119, 180), (214, 39, 40), (127, 127, 127)],
                                                           strict=True)})
SERIES_COLOURS.update({f"{k}_p75": c for k, c in list(SERIES_COLOURS.items()) if k.startswith("keep_")})
SURVEY_UNIT = "m"
PLOTS.update({"front_bound": f"placement: the bound ({UNIT}) vs beacons",
              "trace_bound": f"placement: the objective ({UNIT}) vs step",
              "trace_expected": f"placement: the objective ({UNIT}) vs step",
              "failed_rmse": f"each beacon failed: error ({UNIT}) vs beacon",
              "failed_bound": f"each beacon failed: error ({UNIT}) vs beacon"})


def _plot_of(name: str) -> tuple[str, str]:
    """(plot title, the series whose colour it takes): ``local-crlb_ci_low`` is drawn in
    local-crlb's colour, in its plot; ``local-crlb_median`` in a plot of medians."""
    for suffix, prefix in STATISTICS.items():
        base = name.removesuffix(suffix)
        if base != name and base in PLOTS:
            return prefix + PLOTS[base], base
    return PLOTS.get(name, name), name
WALL, WALL_ON_MAP, SITE = (40, 40, 40), (255, 255, 255), (110, 110, 110)


def _flip(plan_height: float, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float32).reshape(-1, 2).copy()
    xy[:, 1] = plan_height - xy[:, 1]
    return xy


@dataclass
class Contents:
    """What a recording holds, which is what its blueprint shows."""

    plan: bool = False
    beacons: bool = False
    survey: bool = False  # a survey run's transmitters and test points
    images: list[tuple[str, str]] = field(default_factory=list)  # (entity, view name)
    plots: dict[str, list[str]] = field(default_factory=dict)  # plot title -> series entities
    timeline: str | None = None  # the one the viewer opens on


ERROR_MAP = "/map/error_map"


def blueprint(contents: Contents) -> rrb.Blueprint:
    """Views for what ``contents`` holds only; one time-series plot per scale. The first
    spatial view is the floor plan with the beacons and, once the run has one, the error map
    under them (draw order -10) with its colour bar and the channel legend; any other map
    (CRLB, a fit's residual) has a view of its own. The time cursor follows the newest data,
    so the first view shows the final placement and the whole of every curve."""
    placement = ["/map/beacons", "/map/channel_legend"] if contents.beacons else []
    placement += ["/map/transmitters", "/map/test_points"] if contents.survey else []
    on_map = {"/map/walls": rr.LineStrips2D.from_fields(colors=[WALL_ON_MAP]).visualizer()}
    spatial: list[rrb.View] = []
    images = dict(contents.images)
    if ERROR_MAP in images:
        title = images.pop(ERROR_MAP)  # "Error map: RMSE (map units)"
        spatial.append(rrb.Spatial2DView(
            name=f"Beacons on the {title[:1].lower()}{title[1:]}", origin="/",
            contents=[ERROR_MAP, f"/legends{ERROR_MAP}/**", "/map/walls", "/map/bounds", *placement],
            overrides=on_map))
    elif contents.plan or contents.beacons or contents.survey:
        spatial.append(rrb.Spatial2DView(
            name="Floor plan & placement", origin="/", background=(255, 255, 255),
            contents=["/map/walls", "/map/sites", "/map/bounds", *placement]))
    for entity, name in images.items():
        spatial.append(rrb.Spatial2DView(
            name=name, origin="/", contents=[entity, f"/legends{entity}/**", "/map/walls", "/map/bounds", *placement],
            overrides=on_map))
    plots = [rrb.TimeSeriesView(name=title, origin="/", contents=paths) for title, paths in contents.plots.items()]
    columns: list[rrb.Container] = []
    if spatial:
        columns.append(rrb.Vertical(*spatial) if len(spatial) <= 2 else rrb.Grid(*spatial, grid_columns=2))
    if plots:
        columns.append(rrb.Vertical(*plots) if len(plots) <= 3 else rrb.Grid(*plots, grid_columns=2))
    if not columns:
        columns.append(rrb.Vertical(rrb.TextDocumentView(name="Run", origin="/run")))
    return rrb.Blueprint(
        rrb.Horizontal(*columns) if len(columns) > 1 else columns[0],
        rrb.TimePanel(state="collapsed", timeline=contents.timeline, play_state="following"),
        collapse_panels=True,
    )


class RunRecording:
    """Collects a run's data and writes it to ``path``; ``seconds`` is the time spent logging.
    The blueprint goes out on ``close``, once the recording's contents are known."""

    def __init__(self, path: Path, *, name: str, plan: FloorPlan | None, channels: int):
        started = time.perf_counter()
        self.path = Path(path)
        self.plan = plan
        self.contents = Contents()
        self._colours: dict[str, tuple[int, int, int]] = {}
        self._legend_channels: set[int] = set()
        self.rec = rr.RecordingStream("beacon-lab", recording_id=uuid.uuid4())
        self.rec.save(str(self.path))
        self.rec.log("run", rr.TextDocument(f"# {name}"), static=True)
        colours = [rr.AnnotationInfo(id=c, label=f"channel {c}", color=channel_colour(c))
                   for c in range(channels)]
        self.rec.log("map", rr.AnnotationContext(colours), static=True)
        if plan is not None:
            self._static_map(plan)
        self.seconds = time.perf_counter() - started

    def _static_map(self, plan: FloorPlan) -> None:
        h = plan.height
        strips = [_flip(h, w.reshape(2, 2)) for w in plan.walls]
        self.rec.log("map/walls", rr.LineStrips2D(strips, colors=[WALL], radii=0.003), static=True)
        # a third of the spacing of map1's 25 x 25 grid: visible, not a carpet
        self.rec.log("map/sites", rr.Points2D(_flip(h, plan.sites), colors=[SITE], radii=0.005), static=True)
        box = np.array([[0, 0], [plan.width, 0], [plan.width, h], [0, h], [0, 0]])
        self.rec.log("map/bounds", rr.LineStrips2D([_flip(h, box)], colors=[(0, 0, 0)], radii=0.004), static=True)
        self.contents.plan = True

    def _extent(self, grid: dict | None = None) -> tuple[float, float]:
        """(width, height) of the plan, else of ``grid``'s cells."""
        if self.plan is not None:
            return self.plan.width, self.plan.height
        xs, ys = np.asarray(grid["x"]), np.asarray(grid["y"])
        dx = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
        dy = float(ys[1] - ys[0]) if len(ys) > 1 else 1.0
        return float(xs[-1] + dx / 2), float(ys[-1] + dy / 2)

    def placement(self, iteration: int | None, placement: dict, timeline: str = "iteration") -> None:
        """A placement snapshot at ``iteration`` on ``timeline``; ``iteration=None``: the run's
        one fixed placement, static."""
        started = time.perf_counter()
        beacons = placement.get("beacons") or []
        static = iteration is None
        if not static:
            self.rec.set_time(timeline, sequence=int(iteration))
        if beacons and self.plan is not None:
            xy = _flip(self.plan.height, [[b["x"], b["y"]] for b in beacons])
            ids = [b["channel"] for b in beacons]
            self.rec.log("map/beacons", rr.Points2D(xy, class_ids=ids, radii=0.008,
                                                    labels=[f"ch{c}" for c in ids], show_labels=False),
                         static=static)
            self.contents.beacons = True
            self._channel_legend(sorted(set(ids)))
        elif not static:
            self.rec.log("map/beacons", rr.Clear(recursive=False))
        self.seconds += time.perf_counter() - started

    def _channel_legend(self, channels: list[int]) -> None:
        """Labelled swatches of the channels used so far, in a row below the plan."""
        if set(channels) <= self._legend_channels:
            return
        self._legend_channels |= set(channels)
        used = sorted(self._legend_channels)
        w, h = self._extent()
        step = min(0.08 * w, w / max(len(used), 1))
        xy = [[0.02 * w + i * step, h + 0.04 * w] for i in range(len(used))]
        self.rec.log("map/channel_legend", rr.Points2D(xy, class_ids=used, radii=0.012 * w,
                                                       labels=[f"ch{c}" for c in used], show_labels=True),
                     static=True)

    def _colour(self, name: str) -> tuple[int, int, int]:
        if name not in self._colours:
            taken = set(self._colours.values())
            free = [c for c in OTHER_COLOURS if c not in taken] or OTHER_COLOURS
            self._colours[name] = SERIES_COLOURS.get(_plot_of(name)[1]) or free[0]
        return self._colours[name]

    def _send(self, entity: str, name: str, colour, times: rr.TimeColumn, values: np.ndarray) -> None:
        self.rec.log(entity, rr.SeriesLines(names=name, colors=[colour]), static=True)
        self.rec.send_columns(entity, indexes=[times], columns=rr.Scalars.columns(scalars=values))

    def series(self, history: dict, timeline: str = "iteration", prefix: str = "metrics") -> None:
        """Bulk-send every series of ``history`` (one timeline column + value columns), each
        with its own colour, and plot it with the series of its scale (``PLOTS``)."""
        started = time.perf_counter()
        index = history.get(timeline if timeline in history else "iteration")
        if index:
            times = rr.TimeColumn(timeline, sequence=np.asarray(index, dtype=np.int64))
            for name, values in history.items():
                if name in ("iteration", timeline) or not isinstance(values, list) or len(values) != len(index):
                    continue
                arr = np.asarray(values, dtype=np.float64)
                entity = f"{prefix}/{name}"
                self._send(entity, name, self._colour(name), times, arr)
                if name in LOG10:  # the raw series stays for queries; the plot shows log10
                    entity = f"{prefix}/log10_{name}"
                    with np.errstate(divide="ignore", invalid="ignore"):
                        logged = np.where(arr > 0, np.log10(np.where(arr > 0, arr, 1.0)), np.nan)
                    self._send(entity, f"log10({name})", self._colour(name), times, logged)
                self.contents.plots.setdefault(_plot_of(name)[0], []).append(f"/{entity}")
                self.contents.timeline = self.contents.timeline or timeline
        self.seconds += time.perf_counter() - started

    def image(self, entity: str, grid: dict, colormap: str = "viridis", name: str | None = None, unit: str = UNIT,
              symmetric: bool = False) -> None:
        """A float field on a regular grid as a coloured image placed on the floor plan, in a
        view of its own (``name``) with a colour bar at its right, labelled with its range
        (``symmetric``: a signed field, the range -m..m with m its largest magnitude)."""
        started = time.perf_counter()
        values = np.asarray(grid["values"], dtype=np.float32)
        xs, ys = np.asarray(grid["x"]), np.asarray(grid["y"])
        dx = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
        dy = float(ys[1] - ys[0]) if len(ys) > 1 else 1.0
        width, height = self._extent(grid)
        image = np.where(np.isfinite(values), values, np.nan)[::-1]  # row 0 = top of the map
        top = height - (ys[-1] + dy / 2)
        self.rec.log(entity, rr.Transform3D(translation=[xs[0] - dx / 2, top, 0.0], scale=[dx, dy, 1.0]), static=True)
        finite = image[np.isfinite(image)]
        rng = [float(finite.min()), float(np.quantile(finite, 0.99))] if finite.size else [0.0, 1.0]
        if symmetric:
            top = max(float(np.abs(finite).max()), 1e-9) if finite.size else 1.0
            rng = [-top, top]
        self.rec.log(
            entity,
            rr.DepthImage(
                np.nan_to_num(image, nan=rng[1] if not symmetric else 0.0),
                colormap=colormap,
                depth_range=rng,
                draw_order=-10.0,
            ),
            static=True,
        )
        label = METRIC_LABELS.get(grid.get("metric"), grid.get("metric") or "value")
        self._colour_bar(entity, rng, colormap, f"{label} ({unit})", width, height)
        self.contents.images.append((f"/{entity}", name or f"{label} map ({unit})"))
        self.seconds += time.perf_counter() - started

    def _colour_bar(self, entity: str, rng: list[float], colormap: str, title: str, width: float,
                    height: float) -> None:
        """``legends/<entity>``: the colour ramp (the same colormap and range as the image),
        to the right of the plan, with its top, middle and bottom values."""
        steps, left, bar = 64, 1.04 * width, 0.04 * width
        ramp = np.linspace(rng[1], rng[0], steps, dtype=np.float32)[:, None]  # row 0: the top, the highest
        path = f"legends/{entity}"
        self.rec.log(f"{path}/ramp", rr.Transform3D(translation=[left, 0.0, 0.0], scale=[bar, height / steps, 1.0]),
                     static=True)
        self.rec.log(f"{path}/ramp", rr.DepthImage(ramp, colormap=colormap, depth_range=rng), static=True)
        ticks = [(0.0, f"{'' if rng[0] < 0 else '>= '}{rng[1]:.3g}"), (height / 2, f"{(rng[0] + rng[1]) / 2:.3g}"),
                 (height, f"{rng[0]:.3g}")]
        self.rec.log(f"{path}/ticks", rr.Points2D([[left + bar, y] for y, _ in ticks], radii=0.002 * width,
                                                  colors=[(200, 200, 200)], labels=[t for _, t in ticks],
                                                  show_labels=True), static=True)
        self.rec.log(f"{path}/title", rr.Points2D([[left, -0.04 * width]], radii=0.002 * width,
                                                  colors=[(200, 200, 200)], labels=[title], show_labels=True),
                     static=True)

    def survey(self, survey: dict, grid: dict | None) -> None:
        """A survey run: its transmitters (labelled) and its test points coloured by the best
        method's error (blue: the smallest, red: the largest), on the floor plan."""
        started = time.perf_counter()
        width, height = self._extent(grid) if (self.plan is not None or grid) else (1.0, 1.0)
        best = survey["dataset"].get("best_method")
        tx = survey["transmitters"]
        self.rec.log("map/transmitters", rr.Points2D(_flip(height, [[t["x"], t["y"]] for t in tx]), radii=0.012 * width,
                                                     colors=[(0, 0, 0)], labels=[t["id"] for t in tx]), static=True)
        points = survey["test_points"]
        errors = np.asarray(points["errors"].get(best, []), dtype=np.float64)
        if len(errors) == len(points["xy"]) and len(errors):
            share = (errors - errors.min()) / max(float(errors.max() - errors.min()), 1e-12)
            colours = np.stack([255 * share, 64 + 0 * share, 255 * (1 - share)], 1).astype(np.uint8)
            self.rec.log(
                "map/test_points",
                rr.Points2D(
                    _flip(height, points["xy"]),
                    radii=0.006 * width,
                    colors=colours,
                    labels=[f"{best}: {e:.2f}" for e in errors],
                    show_labels=False,
                ),
                static=True,
            )
        self.contents.survey = True
        residual = (survey.get("fit") or {}).get("residual_map")
        if residual:
            self.image("survey/fit_residual", residual, colormap="cyantoyellow", unit="dB", symmetric=True,
                       name="Fit residual: measured - model (dB)")
        keep = survey.get("keep")
        if keep:
            curves = keep["curves"]
            series = {"k": next(iter(curves.values()))["k"]}
            for selector, curve in curves.items():
                if curve["k"] == series["k"]:
                    series[f"keep_{selector}"], series[f"keep_{selector}_p75"] = curve["mean_error"], curve["p75_error"]
            self.series(series, timeline="k", prefix="curves/keep")
        self.seconds += time.perf_counter() - started

    def result(self, result: dict, snapshots: list[tuple[int, dict]]) -> None:
        if result.get("survey"):
            self.survey(result["survey"], result.get("error_map"))
        learned = (result.get("spec") or {}).get("placement", {}).get("kind") == "learned"
        if learned:
            for iteration, placement in snapshots:
                self.placement(iteration, placement)
            if result.get("placement") and not snapshots:
                self.placement(0, result["placement"])
        elif result.get("placement"):  # a fixed layout: one placement, on every timeline
            self.placement(None, result["placement"])
        self.series(result.get("history") or {})
        if result.get("error_map"):
            label = METRIC_LABELS.get(result["error_map"].get("metric"), "error")
            unit = SURVEY_UNIT if result.get("survey") else UNIT
            self.image("map/error_map", result["error_map"], name=f"Error map: {label} ({unit})", unit=unit)
        for alg, grid in (result.get("crlb_maps") or {}).items():
            self.image(f"crlb/{alg}", grid, colormap="plasma", name=f"sqrt(CRLB) {alg}, c = {grid.get('c')}")
        curve = result.get("curve")
        if curve and curve.get("c"):
            self.series({"c": curve["c"], **{k: v for k, v in curve.items() if k != "c"}}, timeline="c",
                        prefix="curves")
        history = result.get("history") or {}
        if "k" in history:
            self.series({"k": history["k"], "validation_rmse": history["validation_rmse"]}, timeline="k",
                        prefix="curves/knn")
        self.placement_answers(result.get("design"), result.get("failures"))

    def placement_answers(self, design: dict | None, failures: dict | None) -> None:
        """The placement engine's answers as plots: the bound against the beacon count (the
        front, timeline ``beacons``), the objective's trace (timeline ``step``) and each
        beacon failed in turn (timeline ``beacon``, numbered from 1 as the install sheet)."""
        if design:
            front = design.get("front") or {}
            if front.get("beacons"):
                self.series({"beacons": front["beacons"], "front_bound": front["objective"]}, timeline="beacons",
                            prefix="placement/front")
            trace = design.get("trace") or {}
            if trace.get("step"):
                values = {"trace_bound": trace["objective"]}
                if any(v is not None for v in trace.get("expected", [])):
                    values["trace_expected"] = [math.nan if v is None else v for v in trace["expected"]]
                self.series({"step": trace["step"], **values}, timeline="step", prefix="placement/trace")
        if failures:
            count = len(failures.get("rmse") or failures.get("bound") or [])
            values = {f"failed_{k}": failures[k] for k in ("rmse", "bound") if failures.get(k)}
            if count and values:
                self.series({"beacon": list(range(1, count + 1)), **values}, timeline="beacon",
                            prefix="placement/failures")

    def close(self) -> None:
        started = time.perf_counter()
        self.rec.send_blueprint(blueprint(self.contents))
        self.rec.flush()
        self.rec.disconnect()
        self.seconds += time.perf_counter() - started
