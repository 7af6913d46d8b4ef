"""PNG pictures of an error map with the floor plan's walls and the beacons (Pillow).

The picture's longer side is ``pixels`` whatever the map's aspect ratio (a 0.001 x 1 map
once asked for an 800 x 800,000 image), and a run's picture is drawn once: it is cached by
the run and the time it finished."""

from __future__ import annotations

import io
import math
import threading
from collections import OrderedDict

import numpy as np
from PIL import Image, ImageDraw

from beaconlib import channel_colour

MAX_PIXELS = 800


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
    if not (math.isfinite(width) and math.isfinite(height) and width > 0 and height > 0):
        raise RenderError("the map's size is not a positive finite number")
    if width >= height:
        return pixels, max(1, min(pixels, round(pixels * height / width)))
    return max(1, min(pixels, round(pixels * width / height))), pixels


def error_map_png(error_map: dict, width: float, height: float, walls: list, placement: dict | None,
                  pixels: int = MAX_PIXELS) -> bytes:
    try:
        values = np.array(error_map["values"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise RenderError("the stored error map is not a grid of numbers") from None
    if values.ndim != 2 or values.size == 0:
        raise RenderError("the stored error map is not a 2-D grid")
    finite = values[np.isfinite(values)]
    hi = float(np.quantile(finite, 0.99)) if finite.size else 1.0
    norm = np.where(np.isfinite(values), values / max(hi, 1e-12), 1.0)
    w_px, h_px = image_size(width, height, pixels)
    sx, sy = w_px / width, h_px / height
    image = Image.fromarray(_viridis_like(norm[::-1])).resize((w_px, h_px), Image.NEAREST)
    draw = ImageDraw.Draw(image)
    try:
        for x1, y1, x2, y2 in walls:
            draw.line([(x1 * sx, h_px - y1 * sy), (x2 * sx, h_px - y2 * sy)], fill=(255, 255, 255), width=2)
        for b in (placement or {}).get("beacons", []):
            x, y = b["x"] * sx, h_px - b["y"] * sy
            colour = channel_colour(b["channel"])
            draw.ellipse([x - 4, y - 4, x + 4, y + 4], fill=colour, outline=(0, 0, 0))
    except (KeyError, TypeError, ValueError, OverflowError):
        raise RenderError("the stored walls or placement cannot be drawn") from None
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
