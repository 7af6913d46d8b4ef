"""Floor plans from PNG masks: an image whose dark (or light) pixels are walls, read with
Pillow into the boolean grid of ``beaconlib.sim.occupancy`` and given the same merged
boundary walls (``from_occupancy``).

Each pixel is a square cell of ``scale`` map units (metres per pixel, say). A pixel is
blocked when its grey level (0 black .. 255 white; colours by ITU-R 601 luma, 16-bit greys
taken to 8 bits, transparent pixels over white) is below ``threshold`` with ``blocked="dark"``
(the default), or at least ``threshold`` with ``blocked="light"``. Image rows run down from
the top, so the top row is y = 0 and y points down, as in the SVG drawings and the built-in
maps; ``y_up=True`` puts the bottom row at y = 0 instead (a plot of a grid whose y points
up). Only PNG is read, of at most ``grid_cells`` pixels (``ReadLimits``), checked before the pixels
are decoded.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from beaconlib.errors import BeaconLabError, LimitExceeded
from beaconlib.limits import LOCAL_LIMITS, ReadLimits
from beaconlib.sim.files import read_capped
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.occupancy import from_occupancy

MAX_PNG_BYTES = 20_000_000
BLOCKED = ("dark", "light")


def _png_bytes(source: str | Path | bytes) -> tuple[bytes, str | None]:
    """(contents, file stem or None): bytes are the image itself."""
    if isinstance(source, bytes):
        return source, None
    return read_capped(source, "png", MAX_PNG_BYTES, neither="PNG bytes")


def _grey(image: Image.Image) -> np.ndarray:
    """The image's grey levels in [0, 255] as floats, (rows, columns)."""
    if image.mode in ("I;16", "I;16B", "I;16L", "I"):
        return np.asarray(image, dtype=np.float64) / 257.0
    if image.mode in ("RGBA", "LA", "PA") or (image.mode == "P" and "transparency" in image.info):
        rgba = image.convert("RGBA")
        white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
        image = Image.alpha_composite(white, rgba)
    return np.asarray(image.convert("L"), dtype=np.float64)


def mask_grid(source: str | Path | bytes, blocked: str = "dark", threshold: int = 128,
              y_up: bool = False, limits: ReadLimits = LOCAL_LIMITS) -> np.ndarray:
    """``blocked[iy, ix]`` of a PNG mask (a file's path, or its bytes); see the module."""
    if blocked not in BLOCKED:
        raise BeaconLabError("blocked", f"must be 'dark' or 'light', got {str(blocked)[:40]!r}")
    if isinstance(threshold, bool) or not isinstance(threshold, int) or not 1 <= threshold <= 255:
        raise BeaconLabError("threshold", "must be an integer grey level in [1, 255]")
    data, _ = _png_bytes(source)
    if len(data) > MAX_PNG_BYTES:
        raise BeaconLabError("png", f"larger than {MAX_PNG_BYTES} bytes")
    try:
        image = Image.open(io.BytesIO(data), formats=["PNG"])
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError):
        raise BeaconLabError("png", "not a PNG image (or one past Pillow's decompression-bomb limit)") from None
    with image:
        columns, rows = image.size
        if columns * rows > limits.grid_cells:
            raise LimitExceeded("png", "grid_cells", f"{columns} x {rows} pixels, more than {limits.grid_cells}: "
                                                     "use a coarser mask")
        try:
            image.load()
            grey = _grey(image)
        except (OSError, ValueError, SyntaxError, Image.DecompressionBombError):
            raise BeaconLabError("png", "the PNG's pixels cannot be decoded (truncated or damaged)") from None
    grid = grey < threshold if blocked == "dark" else grey >= threshold
    return grid[::-1] if y_up else grid


def from_png(
    source: str | Path | bytes,
    scale: float,
    name: str | None = None,
    blocked: str = "dark",
    threshold: int = 128,
    y_up: bool = False,
    site_grid: tuple[int, int] = (25, 25),
    limits: ReadLimits = LOCAL_LIMITS,
) -> FloorPlan:
    """A floor plan from a PNG mask (a file's path, or its bytes) with square pixels of
    ``scale`` map units: the walls are the merged boundaries between blocked and free pixels,
    as for an occupancy grid (see the module for ``blocked``, ``threshold`` and ``y_up``);
    ``site_grid`` (nx, ny) candidate sites. The map is columns x rows pixels times ``scale``."""
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
        raise BeaconLabError("scale", "map units per pixel: must be a positive finite number")
    grid = mask_grid(source, blocked=blocked, threshold=threshold, y_up=y_up, limits=limits)
    stem = Path(source).stem if isinstance(source, (str, Path)) else None
    try:
        return from_occupancy(grid, cell=float(scale), name=name or stem or "mask", site_grid=site_grid,
                              limits=limits)
    except BeaconLabError as exc:
        if exc.field == "cell":  # the map's size: the pixel size makes it
            raise BeaconLabError("scale", exc.message) from None
        raise


# a traced picture (a photo, an error map, a screenshot) gives a speckle of tiny walls; a floor
# plan's mask gives long straight ones (measured: a 20 x 20 error-map PNG traced to 646 walls,
# 91 % shorter than 1 % of its size; a generated office's mask to 88 walls, 23 %)
PICTURE_MIN_WALLS = 200
PICTURE_SHORT = 0.01  # of the plan's longer side
PICTURE_SHORT_SHARE = 0.6


def picture_like(plan) -> str | None:
    """Why a traced raster plan looks like a picture rather than a floor plan (at least
    ``PICTURE_MIN_WALLS`` walls, most shorter than 1 % of its size), or None."""
    walls = np.asarray(plan.walls, dtype=np.float64).reshape(-1, 4)
    if len(walls) < PICTURE_MIN_WALLS:
        return None
    lengths = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1])
    share = float(np.mean(lengths < PICTURE_SHORT * max(plan.width, plan.height)))
    if share < PICTURE_SHORT_SHARE:
        return None
    return (f"this looks like a picture, not a floor plan: {share:.0%} of its {len(walls)} traced walls are shorter "
            f"than {PICTURE_SHORT:.0%} of its size (a plan's mask has long straight walls: dark walls on a light "
            "ground, or the other way with blocked=light; a photo or an error map is not a plan)")
