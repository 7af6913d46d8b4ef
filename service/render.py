"""PNG pictures of an error map with the floor plan's walls and the beacons (Pillow).

Beside the map: a colour bar with the metric and its unit (map units: the coordinates of
the floor plan; the built-in maps are 1 wide, so there a map unit is the map's width), a
channel legend (one swatch per channel the placement uses, coloured as the beacons) and,
under the map, a length scale bar. A survey run (``survey_png``) is drawn as its test
points coloured by the best method's error in metres, with the walls and the transmitters;
a survey dataset (``survey_picture``) as its points, coloured so when a run scored them.

The whole picture's longer side is at most ``pixels`` whatever the map's aspect ratio (a
0.001 x 1 map once asked for an 800 x 800,000 image), and a run's picture is drawn once: it
is cached by the run and the time it finished."""

from __future__ import annotations

import io
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from beaconlib import channel_colour

MAX_PIXELS = 800
UNIT = "map units"
MARGIN = 8  # around the map, the panel and the strip
PANEL = 136  # right of the map: colour bar (with ticks) and channel legend
STRIP = 30  # under the map: the length scale bar
MIN_HEIGHT = 200  # room for the colour bar and the legend under a very flat map
TITLE = 40  # the two title lines above the colour bar and the legend
TITLE_LINE = 20  # above the whole picture, when it has a title
BAR_WIDTH = 16
LEGEND_OFFSET = 72  # the legend's left edge, from the panel's
SWATCH, ROW, LEGEND_COLUMNS, LEGEND_COLUMN = 10, 14, 2, 32
BACKGROUND, INK, FRAME = (255, 255, 255), (30, 30, 30), (120, 120, 120)
METRIC_LABELS = {"rmse": "RMSE", "sqrt_crlb": "sqrt(CRLB)", "mean_error": "mean error"}


class RenderError(ValueError):
    """A stored error map or placement that cannot be drawn."""


def _viridis_like(t: np.ndarray) -> np.ndarray:
    """A perceptually ordered dark-blue -> green -> yellow ramp (no matplotlib needed)."""
    stops = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
    x = np.clip(t, 0, 1) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[..., None]
    return (stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)


def image_size(width: float, height: float, pixels: int = MAX_PIXELS) -> tuple[int, int]:
    """(w, h) in pixels: the longer side ``pixels``, the other in proportion, at least 1."""
    return _fit(width, height, pixels, pixels)


def _fit(width: float, height: float, box_w: int, box_h: int) -> tuple[int, int]:
    """The largest (w, h) of the map's aspect ratio inside box_w x box_h, each at least 1."""
    if not (math.isfinite(width) and math.isfinite(height) and width > 0 and height > 0):
        raise RenderError("the map's size is not a positive finite number")
    if width / height >= box_w / box_h:
        return box_w, max(1, min(box_h, round(box_w * (height / width))))
    return max(1, min(box_w, round(box_h * (width / height)))), box_h


Box = tuple[int, int, int, int]  # left, top, right, bottom (right and bottom exclusive)


@dataclass(frozen=True)
class Layout:
    """Where each part of the picture goes, in pixels of the whole picture."""

    size: tuple[int, int]
    map: Box
    bar: Box  # the colour ramp alone (top: the highest value)
    legend: Box  # the channel swatches and their numbers
    scale: Box  # the strip with the length scale bar


def layout(width: float, height: float, pixels: int = MAX_PIXELS) -> Layout:
    if pixels < MIN_HEIGHT:
        raise ValueError(f"pictures are at least {MIN_HEIGHT} pixels on their longer side")
    w, h = _fit(width, height, pixels - 2 * MARGIN - PANEL, pixels - 2 * MARGIN - STRIP)
    size = (MARGIN + w + MARGIN + PANEL, max(MARGIN + h + STRIP + MARGIN, MIN_HEIGHT))
    panel = MARGIN + w + MARGIN
    bottom = size[1] - MARGIN - STRIP
    return Layout(size=size, map=(MARGIN, MARGIN, MARGIN + w, MARGIN + h),
                  bar=(panel, MARGIN + TITLE, panel + BAR_WIDTH, bottom),
                  legend=(panel + LEGEND_OFFSET, MARGIN + TITLE, size[0] - MARGIN, bottom),
                  scale=(MARGIN, MARGIN + h + 4, size[0] - MARGIN, size[1] - MARGIN // 2))


def nice_length(limit: float) -> float:
    """The largest 1, 2 or 5 x 10^k not above ``limit`` (> 0)."""
    exponent = math.floor(math.log10(limit))
    for mantissa in (5, 2, 1):
        value = mantissa * 10.0 ** exponent
        if value <= limit:
            return value
    return 10.0 ** (exponent - 1) * 5  # pragma: no cover (rounding at the decade)


def _label(value: float) -> str:
    return f"{value:.3g}"


def _colour_bar(image: Image.Image, draw: ImageDraw.ImageDraw, lay: Layout, hi: float, metric: str, font,
                unit: str = UNIT) -> None:
    left, top, right, bottom = lay.bar
    ramp = _viridis_like(np.linspace(1.0, 0.0, bottom - top))  # row 0: the top, the highest value
    image.paste(Image.fromarray(np.repeat(ramp[:, None, :], right - left, axis=1)), (left, top))
    draw.rectangle([left - 1, top - 1, right, bottom], outline=FRAME)
    draw.text((left, MARGIN), METRIC_LABELS.get(metric, metric), fill=INK, font=font)
    draw.text((left, MARGIN + TITLE // 2), f"({unit})", fill=INK, font=font)
    # the top colour also holds the top 1 % and the points that could not be measured
    for y, text in ((top, f">= {_label(hi)}"), ((top + bottom) // 2, _label(hi / 2)), (bottom - 1, "0")):
        draw.line([(right, y), (right + 3, y)], fill=INK)
        box = draw.textbbox((0, 0), text, font=font)
        draw.text((right + 5, min(max(y - (box[3] + box[1]) // 2, top - 4), bottom - box[3])), text,
                  fill=INK, font=font)


def _legend(draw: ImageDraw.ImageDraw, lay: Layout, channels: list[int], font) -> None:
    left, top, right, bottom = lay.legend
    draw.text((left, MARGIN), "channels", fill=INK, font=font)
    if not channels:
        draw.text((left, top), "none", fill=INK, font=font)
        return
    rows = max(1, (bottom - top) // ROW)
    capacity = LEGEND_COLUMNS * rows  # column by column; what does not fit is counted
    shown = channels if len(channels) <= capacity else channels[:capacity - 1]
    for i, channel in enumerate(shown):
        x, y = left + (i // rows) * LEGEND_COLUMN, top + (i % rows) * ROW
        draw.rectangle([x, y, x + SWATCH - 1, y + SWATCH - 1], fill=channel_colour(channel), outline=INK)
        draw.text((x + SWATCH + 3, y - 1), str(channel), fill=INK, font=font)
    if len(shown) < len(channels):
        i = len(shown)
        draw.text((left + (i // rows) * LEGEND_COLUMN, top + (i % rows) * ROW - 1),
                  f"+{len(channels) - len(shown)}", fill=INK, font=font)


def _scale_bar(draw: ImageDraw.ImageDraw, lay: Layout, px_per_unit: float, font, units: str = UNIT) -> None:
    left, top, right, _ = lay.scale
    longest = min(200.0, (right - left) * 0.5)  # the other half holds the label
    limit = longest / px_per_unit if math.isfinite(px_per_unit) and px_per_unit > 0 else math.nan
    if not (math.isfinite(limit) and limit > 0):
        return
    length = nice_length(limit)
    px = max(1, round(length * px_per_unit))
    y = top + 8
    draw.rectangle([left, y - 1, left + px - 1, y + 1], fill=INK)
    for x in (left, left + px - 1):
        draw.line([(x, y - 5), (x, y + 5)], fill=INK)
    unit = units[:-1] if length == 1 and units.endswith("s") else units
    draw.text((left + px + 6, y - 6), f"{length:.6g} {unit}", fill=INK, font=font)


def _grid(error_map: dict) -> np.ndarray:
    try:
        values = np.array(error_map["values"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise RenderError("the stored error map is not a grid of numbers") from None
    if values.ndim != 2 or values.size == 0:
        raise RenderError("the stored error map is not a 2-D grid")
    return values


def error_map_top(error_map: dict) -> float:
    """The value the colour bar tops out at: the map's 99th percentile (1 without one)."""
    values = _grid(error_map)
    finite = values[np.isfinite(values)]
    hi = float(np.quantile(finite, 0.99)) if finite.size else 1.0
    return hi if hi > 0 else 1.0


def error_map_png(error_map: dict, width: float, height: float, walls: list, placement: dict | None,
                  pixels: int = MAX_PIXELS, hi: float | None = None, title: str | None = None) -> bytes:
    """``hi``: the colour bar's top, shared by the pictures of a comparison (default: this
    map's own, ``error_map_top``); ``title``: a line above the picture."""
    values = _grid(error_map)
    metric = str(error_map.get("metric") or "rmse")
    hi = error_map_top(error_map) if hi is None or not (math.isfinite(hi) and hi > 0) else float(hi)
    norm = np.where(np.isfinite(values), values / hi, 1.0)
    lay = layout(width, height, pixels)
    ox, oy, right, bottom = lay.map
    w_px, h_px = right - ox, bottom - oy
    sx, sy = w_px / width, h_px / height
    image = Image.new("RGB", lay.size, BACKGROUND)
    image.paste(Image.fromarray(_viridis_like(norm[::-1])).resize((w_px, h_px), Image.NEAREST), (ox, oy))
    draw = ImageDraw.Draw(image)
    draw.rectangle([ox - 1, oy - 1, right, bottom], outline=FRAME)
    beacons = (placement or {}).get("beacons", [])
    try:
        for x1, y1, x2, y2 in walls:
            draw.line([(ox + x1 * sx, oy + h_px - y1 * sy), (ox + x2 * sx, oy + h_px - y2 * sy)],
                      fill=(255, 255, 255), width=2)
        for b in beacons:
            x, y = ox + b["x"] * sx, oy + h_px - b["y"] * sy
            draw.ellipse([x - 4, y - 4, x + 4, y + 4], fill=channel_colour(b["channel"]), outline=(0, 0, 0))
        channels = sorted({int(b["channel"]) for b in beacons})
    except (KeyError, TypeError, ValueError, OverflowError):
        raise RenderError("the stored walls or placement cannot be drawn") from None
    font = ImageFont.load_default()
    _colour_bar(image, draw, lay, hi, metric, font)
    _legend(draw, lay, channels, font)
    _scale_bar(draw, lay, sx, font)
    if title:
        image = _titled(image, title, font)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


def _titled(image: Image.Image, title: str, font) -> Image.Image:
    """``image`` under a line holding ``title`` (cut to the picture's width)."""
    titled = Image.new("RGB", (image.width, image.height + TITLE_LINE), BACKGROUND)
    titled.paste(image, (0, TITLE_LINE))
    draw = ImageDraw.Draw(titled)
    text = " ".join(title.split())
    if draw.textlength(text, font=font) > image.width - 2 * MARGIN:
        while text and draw.textlength(text + "...", font=font) > image.width - 2 * MARGIN:
            text = text[:-1]
        text += "..."
    draw.text((MARGIN, (TITLE_LINE - 10) // 2), text, fill=INK, font=font)
    return titled


def survey_png(width: float, height: float, walls: list, survey: dict, pixels: int = MAX_PIXELS) -> bytes:
    """A survey run (map in metres): its test points coloured by the best method's error
    (the ramp up to its 99th percentile, the colour bar in metres), the walls and the
    transmitters (black squares), with a length scale bar in metres."""
    best, points, errors, transmitters = survey_errors(survey)
    return survey_picture(width, height, walls, transmitters, points, errors=errors, method=best, pixels=pixels)


def survey_errors(survey: dict) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """(best method, test points (N, 2), their errors (N,), transmitters (T, 2)) of a survey
    result's ``survey`` section."""
    try:
        best = str(survey["dataset"]["best_method"])
        points = np.array(survey["test_points"]["xy"], dtype=float).reshape(-1, 2)
        errors = np.array(survey["test_points"]["errors"][best], dtype=float).reshape(-1)
        transmitters = np.array([[t["x"], t["y"]] for t in survey["transmitters"]], dtype=float).reshape(-1, 2)
    except (KeyError, TypeError, ValueError):
        raise RenderError("the stored survey has no test points and errors to draw") from None
    if len(points) != len(errors):
        raise RenderError("the stored survey's test points and errors do not match")
    return best, points, errors, transmitters


POINT = (150, 150, 150)  # a survey point without an error to colour it by


def survey_picture(width: float, height: float, walls: list, transmitters: np.ndarray, points: np.ndarray, *,
                   errors: np.ndarray | None = None, method: str | None = None, others: np.ndarray | None = None,
                   title: str | None = None, pixels: int = MAX_PIXELS) -> bytes:
    """A survey on its plan (metres): ``points`` coloured by ``errors`` (``method``'s, the
    ramp up to their 99th percentile, the colour bar in metres) or, without errors, grey;
    ``others`` (the points not scored, e.g. the training points) small and grey beneath;
    the walls; the transmitters as black squares; a legend of the markers, a length scale
    bar in metres and ``title`` above."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    transmitters = np.asarray(transmitters, dtype=float).reshape(-1, 2)
    others = np.zeros((0, 2)) if others is None else np.asarray(others, dtype=float).reshape(-1, 2)
    if not all(np.isfinite(a).all() for a in (points, transmitters, others)):
        raise RenderError("the survey's points or transmitters are not finite numbers")
    if errors is not None:
        errors = np.asarray(errors, dtype=float).reshape(-1)
        if len(errors) != len(points):
            raise RenderError("the survey's points and errors do not match")
    lay = layout(width, height, pixels)
    ox, oy, right, bottom = lay.map
    h_px = bottom - oy
    sx, sy = (right - ox) / width, h_px / height
    image = Image.new("RGB", lay.size, BACKGROUND)
    draw = ImageDraw.Draw(image)
    draw.rectangle([ox - 1, oy - 1, right, bottom], outline=FRAME)
    try:
        for x1, y1, x2, y2 in walls:
            draw.line([(ox + x1 * sx, oy + h_px - y1 * sy), (ox + x2 * sx, oy + h_px - y2 * sy)], fill=FRAME, width=2)
    except (TypeError, ValueError, OverflowError):
        raise RenderError("the stored walls cannot be drawn") from None
    for x, y in others:
        x, y = ox + x * sx, oy + h_px - y * sy
        draw.ellipse([x - 1.5, y - 1.5, x + 1.5, y + 1.5], fill=POINT)
    if errors is not None:
        finite = errors[np.isfinite(errors)]
        hi = float(np.quantile(finite, 0.99)) if finite.size else 1.0
        hi = hi if hi > 0 else 1.0
        colours = [tuple(int(c) for c in rgb) for rgb in _viridis_like(np.where(np.isfinite(errors), errors / hi, 1.0))]
        order = np.argsort(errors, kind="stable")  # the largest errors on top
    else:
        colours, order = [POINT] * len(points), range(len(points))
    for i in order:
        x, y = ox + points[i, 0] * sx, oy + h_px - points[i, 1] * sy
        draw.ellipse([x - 3, y - 3, x + 3, y + 3], fill=colours[i])
    for x, y in transmitters:
        x, y = ox + x * sx, oy + h_px - y * sy
        draw.rectangle([x - 4, y - 4, x + 4, y + 4], fill=INK, outline=BACKGROUND)
    font = ImageFont.load_default()
    left, top, _, _ = lay.legend
    if errors is not None:
        _colour_bar(image, draw, lay, hi, "error", font, unit="m")
    else:  # where the colour bar would be
        bar_left = lay.bar[0]
        for i, line in enumerate(("no errors:", "no finished", "survey run")):
            draw.text((bar_left, MARGIN + i * 12), line, fill=INK, font=font)
    draw.text((left, MARGIN), "markers", fill=INK, font=font)
    draw.rectangle([left, top, left + SWATCH - 1, top + SWATCH - 1], fill=INK)
    draw.text((left + SWATCH + 3, top - 1), "Tx", fill=INK, font=font)
    swatch = tuple(int(c) for c in _viridis_like(np.array(0.5))) if errors is not None else POINT
    draw.ellipse([left, top + ROW, left + SWATCH - 1, top + ROW + SWATCH - 1], fill=swatch)
    draw.text((left + SWATCH + 3, top + ROW - 1), "test" if errors is not None else "point", fill=INK, font=font)
    if len(others):
        draw.ellipse([left + 2, top + 2 * ROW + 2, left + SWATCH - 3, top + 2 * ROW + SWATCH - 3], fill=POINT)
        draw.text((left + SWATCH + 3, top + 2 * ROW - 1), "other", fill=INK, font=font)
    _scale_bar(draw, lay, sx, font, units="m")
    if method is not None:
        strip_left, strip_top, strip_right, _ = lay.scale
        draw.text((strip_left + (strip_right - strip_left) // 2, strip_top + 2), f"error of {method[:40]}", fill=INK,
                  font=font)
    if title:
        image = _titled(image, title, font)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


class PngCache:
    """The last ``size`` pictures, by key; thread-safe (sync endpoints share a thread pool)."""

    def __init__(self, size: int = 64):
        self.size, self._items, self._lock = size, OrderedDict(), threading.Lock()

    def get(self, key):
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        return None

    def put(self, key, png: bytes) -> None:
        with self._lock:
            self._items[key] = png
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)


def install_sheet_png(width: float, height: float, walls: list, placement: dict, design: dict | None = None,
                      pixels: int = MAX_PIXELS, title: str | None = None) -> bytes:
    """The install sheet as a picture: the plan's walls (dark on white), each beacon a
    numbered marker coloured by its channel (a ring for the ones already mounted), the
    channel legend, a length scale bar and a title line (the count, and what is new)."""
    lay = layout(width, height, pixels)
    ox, oy, right, bottom = lay.map
    w_px, h_px = right - ox, bottom - oy
    sx, sy = w_px / width, h_px / height
    image = Image.new("RGB", lay.size, BACKGROUND)
    draw = ImageDraw.Draw(image)
    draw.rectangle([ox - 1, oy - 1, right, bottom], outline=FRAME)
    font = ImageFont.load_default()
    beacons = placement.get("beacons") or []
    locked = int((design or {}).get("locked", 0))
    try:
        for x1, y1, x2, y2 in walls:
            draw.line([(ox + x1 * sx, oy + h_px - y1 * sy), (ox + x2 * sx, oy + h_px - y2 * sy)], fill=INK, width=2)
        for i, b in enumerate(beacons):
            x, y = ox + b["x"] * sx, oy + h_px - b["y"] * sy
            colour = channel_colour(b["channel"])
            if i < locked:
                draw.ellipse([x - 7, y - 7, x + 7, y + 7], fill=BACKGROUND, outline=colour, width=3)
            else:
                draw.ellipse([x - 7, y - 7, x + 7, y + 7], fill=colour, outline=INK)
            label = str(i + 1)
            box = draw.textbbox((0, 0), label, font=font)
            draw.text((x + 8, y - 8 - (box[3] - box[1]) // 2), label, fill=INK, font=font)
        channels = sorted({int(b["channel"]) for b in beacons})
    except (KeyError, TypeError, ValueError, OverflowError):
        raise RenderError("the stored walls or placement cannot be drawn") from None
    _legend(draw, lay, channels, font)
    _scale_bar(draw, lay, sx, font)
    added = len(beacons) - locked
    heading = title or (f"install sheet: {len(beacons)} beacons" +
                        (f" ({locked} mounted, rings; {added} new)" if locked else ""))
    image = _titled(image, heading, font)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


THUMBNAIL_PIXELS = 240


def plan_thumbnail_png(width: float, height: float, walls: list, pixels: int = THUMBNAIL_PIXELS) -> bytes:
    """A small picture of a floor plan (its walls, dark on white, in a frame) for a listing of
    maps: its size is the picture's, whatever the number of walls (a page of 25 maps of
    10,000 walls each embedded every wall: 20 MB of HTML)."""
    w_px, h_px = image_size(width, height, pixels)
    image = Image.new("RGB", (w_px + 2, h_px + 2), BACKGROUND)
    draw = ImageDraw.Draw(image)
    draw.rectangle([0, 0, w_px + 1, h_px + 1], outline=FRAME)
    sx, sy = w_px / width, h_px / height
    try:
        for x1, y1, x2, y2 in walls:
            draw.line([(1 + x1 * sx, 1 + h_px - y1 * sy), (1 + x2 * sx, 1 + h_px - y2 * sy)], fill=INK, width=1)
    except (TypeError, ValueError, OverflowError):
        raise RenderError("the stored walls cannot be drawn") from None
    out = io.BytesIO()
    image.save(out, format="PNG", optimize=False)
    return out.getvalue()
