"""The served PNG of an error map: the map with walls and beacons, a colour bar (the ramp,
its metric and unit), a channel legend, a length scale bar; within the pixel cap whatever
the map's shape. Checked on the decoded pixels of a real run's error map."""

from io import BytesIO

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from beaconlib import CHANNEL_COLOURS, channel_colour, from_dict, parse_spec, run_experiment
from service.render import INK, MAX_PIXELS, _viridis_like, error_map_png, layout

TINY = {"name": "tiny", "width": 1.0, "height": 0.5, "walls": [[0.5, 0.0, 0.5, 0.3], [0.0, 0.25, 0.3, 0.25]],
        "sites": {"nx": 6, "ny": 3}}


@pytest.fixture(scope="module")
def knn_result():
    """A real kNN run (a 6-beacon grid on three channels) on a small plan: seconds."""
    plan = from_dict(TINY)
    spec = parse_spec({"preset": "smoke", "channels": 3, "placement": {"kind": "fixed", "layout": "grid", "count": 6},
                       "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.05}}})
    return plan, run_experiment(spec, plan=plan)


def picture(result, plan, **kwargs) -> np.ndarray:
    png = error_map_png(result["error_map"], plan.width, plan.height, plan.walls.tolist(), result["placement"],
                        **kwargs)
    return np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)


def crop(pixels: np.ndarray, box) -> np.ndarray:
    left, top, right, bottom = box
    return pixels[top:bottom, left:right]


def test_the_colour_bar_is_the_ramp_from_the_highest_value_down(knn_result):
    plan, result = knn_result
    bar = crop(picture(result, plan), layout(plan.width, plan.height).bar)
    assert bar.shape[0] >= 100 and bar.shape[1] >= 10
    assert (bar == bar[:, :1]).all()  # each row one colour
    ramp = _viridis_like(np.linspace(0, 1, 1001)).astype(int)
    distance = np.abs(bar[:, 0, None, :] - ramp[None]).sum(-1)  # (rows, 1001)
    t = distance.argmin(1) / 1000
    assert distance.min(1).max() <= 3  # every row is a colour of the ramp
    assert (np.diff(t) <= 0).all()  # monotonic: top the highest value, bottom zero
    assert t[0] > 0.98 and t[-1] < 0.02


def test_the_legend_has_a_swatch_of_each_channel_used_and_no_other(knn_result):
    plan, result = knn_result
    used = {b["channel"] for b in result["placement"]["beacons"]}
    assert used == {0, 1, 2}
    legend = crop(picture(result, plan), layout(plan.width, plan.height).legend)
    for channel in range(len(CHANNEL_COLOURS)):
        count = int((legend == channel_colour(channel)).all(-1).sum())
        if channel in used:
            assert count >= 8 * 8, f"channel {channel}: {count} swatch pixels"
        else:
            assert count == 0, f"channel {channel} is not used but has {count} pixels in the legend"


def test_the_scale_bar_is_a_round_length_in_map_units(knn_result):
    plan, result = knn_result
    lay = layout(plan.width, plan.height)
    strip = (crop(picture(result, plan), lay.scale) == INK).all(-1)
    longest = 0
    for row in strip:  # the longest horizontal run of ink: the bar (text runs are short)
        run = 0
        for ink in row:
            run = run + 1 if ink else 0
            longest = max(longest, run)
    px_per_unit = (lay.map[2] - lay.map[0]) / plan.width
    length = longest / px_per_unit
    mantissa = length / 10 ** np.floor(np.log10(length))
    assert longest >= 40
    assert min(abs(mantissa - m) for m in (1, 2, 5)) * longest / mantissa <= 1.0  # within a pixel


@pytest.mark.parametrize("width,height", [(1e-300, 1e6), (0.001, 1.0), (0.2, 20.0), (1.0, 0.7), (1.0, 1.0),
                                          (20.0, 0.2), (1e6, 1e-300), (1e6, 1.0)])
def test_the_picture_stays_within_the_pixel_cap_for_any_shape(width, height):
    cells = [[0.1, 0.2, None], [0.3, 0.05, 0.4]]
    beacons = [{"x": width * f, "y": height * f, "channel": c} for c, f in enumerate((0.2, 0.5, 0.8))]
    png = error_map_png({"x": [0, 1, 2], "y": [0, 1], "values": cells, "metric": "rmse"}, width, height,
                        [[0, 0, width, height]], {"beacons": beacons})
    image = Image.open(BytesIO(png))
    lay = layout(width, height)
    assert image.size == lay.size and max(image.size) == MAX_PIXELS and min(image.size) >= 1
    pixels = np.asarray(image.convert("RGB")).astype(int)
    for box in (lay.map, lay.bar, lay.legend, lay.scale):
        assert 0 <= box[0] < box[2] <= image.size[0] and 0 <= box[1] < box[3] <= image.size[1]
    assert lay.map[2] <= lay.bar[0] and lay.map[3] <= lay.scale[1]  # nothing drawn over the map
    assert lay.bar[3] - lay.bar[1] >= 100
    for c in range(3):
        assert (crop(pixels, lay.legend) == channel_colour(c)).all(-1).sum() >= 64


def test_many_channels_fit_the_legend():
    beacons = [{"x": 0.01 * i, "y": 0.5, "channel": i} for i in range(64)]
    png = error_map_png({"values": [[0.1, 0.2]], "metric": "sqrt_crlb"}, 1.0, 0.7, [], {"beacons": beacons})
    assert max(Image.open(BytesIO(png)).size) == MAX_PIXELS


def test_a_shared_scale_top_recolours_the_map_and_a_title_adds_a_line_above(knn_result):
    """A comparison's pictures share ``hi``: the same error is the same colour in each.
    With twice the run's own top, the map's pixels lie lower on the ramp."""
    plan, result = knn_result
    own, shared = picture(result, plan), picture(result, plan, hi=2 * float(np.quantile(
        np.array(result["error_map"]["values"], float), 0.99)))
    box = layout(plan.width, plan.height).map
    ramp = _viridis_like(np.linspace(0, 1, 1001)).astype(int)

    tree = cKDTree(ramp)  # the nearest ramp colour of each pixel (L1), without a pixels x ramp array

    def mean_t(pixels):
        area = crop(pixels, box).reshape(-1, 3)
        distance, nearest = tree.query(area, p=1)
        near = distance <= 3  # map pixels (not walls or beacons)
        return (nearest[near] / 1000).mean()

    assert mean_t(shared) < 0.7 * mean_t(own)
    titled = picture(result, plan, title="run 7 grid(6)/knn RMSE 0.1234")
    assert titled.shape[0] > own.shape[0] and titled.shape[1] == own.shape[1]
    band = titled[: titled.shape[0] - own.shape[0]]
    assert (band.sum(-1) < 3 * 128).sum() > 50  # the title's text: dark pixels on white
    assert (titled[titled.shape[0] - own.shape[0]:] == own).all()  # the picture itself unchanged below it
