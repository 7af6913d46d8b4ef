"""PNG pictures of an error map with the floor plan's walls and the beacons (Pillow)."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, ImageDraw

from beaconlib.layouts import CHANNEL_COLOURS


def _viridis_like(t: np.ndarray) -> np.ndarray:
    """A perceptually ordered dark-blue -> green -> yellow ramp (no matplotlib needed)."""
    stops = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
    x = np.clip(t, 0, 1) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[..., None]
    return (stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)


def error_map_png(error_map: dict, width: float, height: float, walls: list, placement: dict | None,
                  pixels: int = 800) -> bytes:
    values = np.array(error_map["values"], dtype=float)
    finite = values[np.isfinite(values)]
    hi = float(np.quantile(finite, 0.99)) if finite.size else 1.0
    norm = np.where(np.isfinite(values), values / max(hi, 1e-12), 1.0)
    scale = pixels / width
    h_px = int(round(height * scale))
    image = Image.fromarray(_viridis_like(norm[::-1])).resize((pixels, h_px), Image.NEAREST)
    draw = ImageDraw.Draw(image)
    for x1, y1, x2, y2 in walls:
        draw.line([(x1 * scale, h_px - y1 * scale), (x2 * scale, h_px - y2 * scale)], fill=(255, 255, 255), width=2)
    for b in (placement or {}).get("beacons", []):
        x, y = b["x"] * scale, h_px - b["y"] * scale
        colour = CHANNEL_COLOURS[b["channel"] % len(CHANNEL_COLOURS)]
        draw.ellipse([x - 4, y - 4, x + 4, y + 4], fill=colour, outline=(0, 0, 0))
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()
