"""An experiment's runs in one Rerun recording (rerun-sdk 0.41), built on request from what the
service stores: each run under its own entity path ``runs/<id>/...``, so one plot per metric
overlays every run's curve and the floor plans sit side by side.

- ``runs/<id>/metrics/<name>``: the run's series on timeline ``iteration`` (``loss`` and
  ``mse`` as ``log10_<name>``: a 0.41 time-series view has no log axis, as in the run
  recordings the worker writes);
- ``runs/<id>/map/walls``, ``.../beacons`` (the final placement, coloured by channel through
  the annotation context at ``runs``), ``.../error_map`` (the error map under them, one colour
  range for every run, its colour bar beside the first plan under ``legend``).

The blueprint: the metric plots in a column, the plans in a grid beside them, the time panel
on ``iteration``. Coordinates are map units with y flipped (the view's y points down)."""

from __future__ import annotations

import uuid

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from beaconlib import channel_colour

PLOTS = {"loss": "log10 loss", "mse": "log10 MSE", "lambda": "regulariser weight lambda",
         "alpha": "temperature alpha", "beacons": "beacons"}
LOG10 = ("loss", "mse")
MAX_PLANS = 12  # plans drawn side by side; every run's curves are plotted whatever their number
WALL, BOUNDS = (255, 255, 255), (0, 0, 0)
COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def _flip(height: float, xy) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float32).reshape(-1, 2).copy()
    xy[:, 1] = height - xy[:, 1]
    return xy


def _label(run) -> str:
    point = ", ".join(f"{k}={v}" for k, v in (run["point"] or {}).items())
    return f"run {run['id']}" + (f" ({point})" if point else "")


def experiment_recording(name: str, runs: list[dict]) -> bytes:
    """The .rrd bytes. ``runs``: dicts with ``id``, ``point``, ``history`` ({name: {iteration,
    value}}), ``placement``, ``error_map`` and ``plan`` ({width, height, walls}) or None."""
    rec = rr.RecordingStream("beacon-lab", recording_id=uuid.uuid4())
    stream = rec.binary_stream()
    rec.log("experiment", rr.TextDocument(f"# {name}\n\n{len(runs)} runs"), static=True)
    channels = sorted({int(b["channel"]) for r in runs for b in (r["placement"] or {}).get("beacons", [])})
    rec.log("runs", rr.AnnotationContext([rr.AnnotationInfo(id=c, label=f"channel {c}", color=channel_colour(c))
                                          for c in channels]), static=True)
    plots: dict[str, list[str]] = {}
    for i, run in enumerate(runs):
        colour = COLOURS[i % len(COLOURS)]
        for metric, series in (run["history"] or {}).items():
            if metric not in PLOTS or not series.get("iteration"):
                continue
            values = np.asarray(series["value"], dtype=np.float64)
            entity = f"runs/{run['id']}/metrics/{metric}"
            if metric in LOG10:
                with np.errstate(divide="ignore", invalid="ignore"):
                    values = np.where(values > 0, np.log10(np.where(values > 0, values, 1.0)), np.nan)
                entity = f"runs/{run['id']}/metrics/log10_{metric}"
            rec.log(entity, rr.SeriesLines(names=_label(run), colors=[colour]), static=True)
            rec.send_columns(entity, indexes=[rr.TimeColumn("iteration", sequence=np.asarray(series["iteration"],
                                                                                            dtype=np.int64))],
                             columns=rr.Scalars.columns(scalars=values))
            plots.setdefault(metric, []).append(f"/{entity}")
    drawn = [r for r in runs if r["plan"] is not None][:MAX_PLANS]
    top = _shared_top(drawn)
    for k, run in enumerate(drawn):
        _plan(rec, run, top, legend=k == 0)
    rec.send_blueprint(_blueprint(plots, drawn))
    rec.flush()
    data = stream.read()
    rec.disconnect()
    return data


def _shared_top(runs: list[dict]) -> float:
    """One colour range for every run's error map: the largest 99th percentile."""
    tops = []
    for run in runs:
        values = np.asarray((run["error_map"] or {}).get("values") or [], dtype=np.float64)
        finite = values[np.isfinite(values)] if values.ndim == 2 else np.array([])
        if finite.size:
            tops.append(float(np.quantile(finite, 0.99)))
    return max(tops) if tops and max(tops) > 0 else 1.0


def _plan(rec: rr.RecordingStream, run: dict, top: float, legend: bool) -> None:
    plan, base = run["plan"], f"runs/{run['id']}/map"
    w, h = float(plan["width"]), float(plan["height"])
    strips = [_flip(h, np.asarray(wall, dtype=np.float32).reshape(2, 2)) for wall in plan["walls"] or []]
    rec.log(f"{base}/walls", rr.LineStrips2D(strips, colors=[WALL], radii=0.003 * max(w, h)), static=True)
    box = [[0, 0], [w, 0], [w, h], [0, h], [0, 0]]
    rec.log(f"{base}/bounds", rr.LineStrips2D([_flip(h, box)], colors=[BOUNDS], radii=0.004 * max(w, h)), static=True)
    beacons = (run["placement"] or {}).get("beacons") or []
    if beacons:
        xy = _flip(h, [[b["x"], b["y"]] for b in beacons])
        rec.log(f"{base}/beacons", rr.Points2D(xy, class_ids=[int(b["channel"]) for b in beacons],
                                              radii=0.012 * max(w, h)), static=True)
    grid = run["error_map"]
    if grid and grid.get("values"):
        values = np.asarray(grid["values"], dtype=np.float32)
        xs, ys = np.asarray(grid["x"]), np.asarray(grid["y"])
        dx = float(xs[1] - xs[0]) if len(xs) > 1 else w
        dy = float(ys[1] - ys[0]) if len(ys) > 1 else h
        image = np.nan_to_num(values[::-1], nan=top)
        rec.log(f"{base}/error_map", rr.Transform3D(translation=[xs[0] - dx / 2, h - (ys[-1] + dy / 2), 0.0],
                                                    scale=[dx, dy, 1.0]), static=True)
        rec.log(f"{base}/error_map", rr.DepthImage(image, colormap="viridis", depth_range=[0.0, top],
                                                   draw_order=-10.0), static=True)
        if legend:
            _colour_bar(rec, f"{base}/legend", top, w, h)


def _colour_bar(rec: rr.RecordingStream, path: str, top: float, w: float, h: float) -> None:
    steps, left, bar = 64, 1.04 * w, 0.05 * w
    ramp = np.linspace(top, 0.0, steps, dtype=np.float32)[:, None]
    rec.log(f"{path}/ramp", rr.Transform3D(translation=[left, 0.0, 0.0], scale=[bar, h / steps, 1.0]), static=True)
    rec.log(f"{path}/ramp", rr.DepthImage(ramp, colormap="viridis", depth_range=[0.0, top]), static=True)
    ticks = [(0.0, f">= {top:.3g}"), (h / 2, f"{top / 2:.3g}"), (h, "0")]
    rec.log(f"{path}/ticks", rr.Points2D([[left + bar, y] for y, _ in ticks], radii=0.002 * w, colors=[(200, 200, 200)],
                                         labels=[t for _, t in ticks], show_labels=True), static=True)
    rec.log(f"{path}/title", rr.Points2D([[left, -0.05 * w]], radii=0.002 * w, colors=[(200, 200, 200)],
                                         labels=["RMSE (map units), one scale for all runs"], show_labels=True),
            static=True)


def _blueprint(plots: dict[str, list[str]], drawn: list[dict]) -> rrb.Blueprint:
    views: list[rrb.View] = [rrb.TimeSeriesView(name=PLOTS[m], origin="/", contents=paths)
                             for m, paths in plots.items()]
    plans = [rrb.Spatial2DView(name=_label(r), origin=f"/runs/{r['id']}/map",
                               contents=[f"/runs/{r['id']}/map/**"]) for r in drawn]
    columns: list[rrb.Container] = []
    if views:
        columns.append(rrb.Vertical(*views))
    if plans:
        columns.append(rrb.Grid(*plans, grid_columns=min(3, len(plans))))
    if not columns:
        columns.append(rrb.Vertical(rrb.TextDocumentView(name="Experiment", origin="/experiment")))
    return rrb.Blueprint(rrb.Horizontal(*columns) if len(columns) > 1 else columns[0],
                         rrb.TimePanel(state="collapsed", timeline="iteration"), collapse_panels=True)
