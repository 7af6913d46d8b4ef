"""Write a run's Rerun recording (rerun-sdk 0.41, one explicit RecordingStream per run).

Layout: ``map/walls``, ``map/sites``, ``map/bounds`` (static), ``map/beacons`` (placement
snapshots on timeline ``iteration``), ``metrics/<name>`` (scalar series, sent in bulk with
``send_columns``), ``map/error_map`` (the final error map as a coloured image aligned with
the floor plan), ``crlb/<algorithm>`` maps and study curves (``curves/<name>`` on timeline
``c`` or ``k``). Coordinates are map units with y flipped (view y points down), so the floor
plan reads as drawn. A default blueprint shows the floor plan, the error map and the series.
"""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from beaconlib import FloorPlan, channel_colour


def _flip(plan_height: float, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float32).reshape(-1, 2).copy()
    xy[:, 1] = plan_height - xy[:, 1]
    return xy


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="Floor plan & placement", origin="/map", contents=["/map/**"]),
                rrb.Spatial2DView(name="Error map", origin="/map",
                                  contents=["/map/error_map", "/map/walls", "/map/beacons"]),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Training", origin="/metrics"),
                rrb.TimeSeriesView(name="Curves", origin="/curves"),
            ),
        ),
        collapse_panels=True,
    )


class RunRecording:
    """Collects a run's data and writes it to ``path``; ``seconds`` is the time spent logging."""

    def __init__(self, path: Path, *, name: str, plan: FloorPlan | None, channels: int):
        started = time.perf_counter()
        self.path = Path(path)
        self.plan = plan
        self.rec = rr.RecordingStream("beacon-lab", recording_id=uuid.uuid4())
        self.rec.save(str(self.path))
        self.rec.send_blueprint(blueprint())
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
        self.rec.log("map/walls", rr.LineStrips2D(strips, colors=[(40, 40, 40)], radii=0.003), static=True)
        self.rec.log("map/sites", rr.Points2D(_flip(h, plan.sites), colors=[(170, 170, 170)], radii=0.002),
                     static=True)
        box = np.array([[0, 0], [plan.width, 0], [plan.width, h], [0, h], [0, 0]])
        self.rec.log("map/bounds", rr.LineStrips2D([_flip(h, box)], colors=[(0, 0, 0)], radii=0.004), static=True)

    def placement(self, iteration: int, placement: dict, timeline: str = "iteration") -> None:
        started = time.perf_counter()
        beacons = placement.get("beacons") or []
        self.rec.set_time(timeline, sequence=int(iteration))
        if beacons and self.plan is not None:
            xy = _flip(self.plan.height, [[b["x"], b["y"]] for b in beacons])
            ids = [b["channel"] for b in beacons]
            self.rec.log("map/beacons", rr.Points2D(xy, class_ids=ids, radii=0.008,
                                                    labels=[f"ch{c}" for c in ids], show_labels=False))
        else:
            self.rec.log("map/beacons", rr.Clear(recursive=False))
        self.seconds += time.perf_counter() - started

    def series(self, history: dict, timeline: str = "iteration", prefix: str = "metrics") -> None:
        """Bulk-send every series of ``history`` (one timeline column + value columns)."""
        started = time.perf_counter()
        index = history.get(timeline if timeline in history else "iteration")
        if index:
            times = rr.TimeColumn(timeline, sequence=np.asarray(index, dtype=np.int64))
            for name, values in history.items():
                if name in ("iteration", timeline) or not isinstance(values, list) or len(values) != len(index):
                    continue
                arr = np.asarray(values, dtype=np.float64)
                self.rec.log(f"{prefix}/{name}", rr.SeriesLines(names=name), static=True)
                self.rec.send_columns(f"{prefix}/{name}", indexes=[times], columns=rr.Scalars.columns(scalars=arr))
        self.seconds += time.perf_counter() - started

    def image(self, entity: str, grid: dict, colormap: str = "viridis") -> None:
        """A float field on a regular grid as a coloured image placed on the floor plan."""
        started = time.perf_counter()
        values = np.asarray(grid["values"], dtype=np.float32)
        xs, ys = np.asarray(grid["x"]), np.asarray(grid["y"])
        dx = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
        dy = float(ys[1] - ys[0]) if len(ys) > 1 else 1.0
        height = self.plan.height if self.plan is not None else float(ys[-1] + dy / 2)
        image = np.where(np.isfinite(values), values, np.nan)[::-1]  # row 0 = top of the map
        top = height - (ys[-1] + dy / 2)
        self.rec.log(entity, rr.Transform3D(translation=[xs[0] - dx / 2, top, 0.0], scale=[dx, dy, 1.0]), static=True)
        finite = image[np.isfinite(image)]
        rng = [float(finite.min()), float(np.quantile(finite, 0.99))] if finite.size else [0.0, 1.0]
        self.rec.log(entity, rr.DepthImage(np.nan_to_num(image, nan=rng[1]), colormap=colormap, depth_range=rng,
                                           draw_order=-10.0), static=True)
        self.seconds += time.perf_counter() - started

    def result(self, result: dict, snapshots: list[tuple[int, dict]]) -> None:
        for iteration, placement in snapshots:
            self.placement(iteration, placement)
        if result.get("placement") and not snapshots:
            self.placement(0, result["placement"])
        self.series(result.get("history") or {})
        if result.get("error_map"):
            self.image("map/error_map", result["error_map"])
        for alg, grid in (result.get("crlb_maps") or {}).items():
            self.image(f"crlb/{alg}", grid, colormap="plasma")
        curve = result.get("curve")
        if curve and curve.get("c"):
            self.series({"c": curve["c"], **{k: v for k, v in curve.items() if k != "c"}}, timeline="c",
                        prefix="curves")
        history = result.get("history") or {}
        if "k" in history:
            self.series({"k": history["k"], "validation_rmse": history["validation_rmse"]}, timeline="k",
                        prefix="curves/knn")

    def close(self) -> None:
        started = time.perf_counter()
        self.rec.flush()
        self.rec.disconnect()
        self.seconds += time.perf_counter() - started
