from __future__ import annotations

import io
from pathlib import Path

import ezdxf
import numpy as np
import pytest
from PIL import Image

from beaconlib import from_dxf, from_occupancy, from_png, from_svg, load_map, read_occ
from tests.service.helpers import SUBMIT


def test_map_create_validate_upload_delete(client):
    body = {"name": "lab", "width": 2.0, "height": 1.0, "walls": [[0, 0.5, 1.5, 0.5]], "sites": {"nx": 4, "ny": 2}}
    created = client.post("/api/v1/maps", json=body, headers=SUBMIT)
    assert created.status_code == 201 and created.json()["num_sites"] == 8
    assert client.post("/api/v1/maps", json=body, headers=SUBMIT).status_code == 409
    bad = client.post("/api/v1/maps", json={**body, "name": "bad", "walls": [[0, 0, 5, 0]]}, headers=SUBMIT)
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "walls", "0"]
    text = "1000 700\n5 5\n0 0 1000 0\n"
    up = client.post("/api/v1/maps/upload?name=nbp-up", files={"file": ("m.txt", text)}, headers=SUBMIT)
    assert up.status_code == 201 and up.json()["width"] == 1.0
    badtxt = client.post("/api/v1/maps/upload?name=nbp-bad", files={"file": ("m.txt", "1000 700\n5 5\n0 0 x 0\n")},
                         headers=SUBMIT)
    assert badtxt.status_code == 422 and badtxt.json()["detail"][0]["loc"][:3] == ["body", "file", "line_3"]
    assert client.delete("/api/v1/maps/map1", headers=SUBMIT).status_code == 409
    assert client.delete("/api/v1/maps/lab", headers=SUBMIT).status_code == 204
    assert client.get("/api/v1/maps/lab", headers=SUBMIT).status_code == 404


@pytest.mark.parametrize("ref", ["%C2%B2", str(2**70)])
def test_a_map_reference_that_is_no_id_is_a_404(client, ref):
    res = client.get(f"/api/v1/maps/{ref}", headers=SUBMIT)  # found by schemathesis: "²" was a 500
    assert res.status_code == 404


# --- uploads in each format: the stored map is the library reader's ---------------------------

DATA = Path(__file__).resolve().parents[2] / "data"


def dxf_of_map1() -> bytes:
    doc = ezdxf.new("R2010")
    doc.layers.add("walls")
    doc.layers.add("furniture")
    for x1, y1, x2, y2 in load_map("map1").walls:
        doc.modelspace().add_line((x1, y1), (x2, y2), dxfattribs={"layer": "walls"})
    doc.modelspace().add_line((-5, -5), (9, 9), dxfattribs={"layer": "furniture"})
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue().encode()


def png_of(blocked: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.where(blocked, 0, 255).astype(np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def upload(client, name: str, fmt: str, data: bytes, **options):
    query = "&".join(f"{k}={v}" for k, vs in options.items() for v in (vs if isinstance(vs, list) else [vs]))
    return client.post(f"/api/v1/maps/upload?name={name}&format={fmt}&{query}", files={"file": ("f", data)},
                       headers=SUBMIT)


def formats():
    occ = read_occ(DATA / "tetam" / "tetam_0.2.occ")
    svg = (DATA / "nbp" / "map1.svg").read_bytes()
    return {
        "svg": (svg, {}, from_svg(svg.decode(), name="up")),
        "dxf": (dxf_of_map1(), {"layers": "walls"}, from_dxf(dxf_of_map1(), name="up", layers=["walls"])),
        "occ": ((DATA / "tetam" / "tetam_0.2.occ").read_bytes(), {"nx": 10, "ny": 8},
                from_occupancy(occ, name="up", site_grid=(10, 8))),
        "png": (png_of(occ.blocked), {"scale": 0.2}, from_png(png_of(occ.blocked), 0.2, name="up")),
    }


@pytest.mark.parametrize("fmt", ["svg", "dxf", "occ", "png"])
def test_each_format_uploads_to_the_library_readers_map(client, fmt):
    data, options, expected = formats()[fmt]
    res = upload(client, "up", fmt, data, **options)
    assert res.status_code == 201, res.text
    stored = client.get("/api/v1/maps/up", headers=SUBMIT).json()
    assert np.allclose(stored["walls"], expected.walls) and len(stored["walls"]) == len(expected.walls) > 0
    assert np.allclose(stored["sites"], expected.sites)
    assert (stored["width"], stored["height"]) == pytest.approx((expected.width, expected.height))


def test_the_dxf_layers_and_the_drawing_scale_are_options(client):
    res = upload(client, "map1-dxf", "dxf", dxf_of_map1(), layers=["walls", "WALLS"], scale=2)
    assert res.status_code == 201
    assert res.json()["width"] == pytest.approx(2.0) and len(res.json()["walls"]) == len(load_map("map1").walls)
    every = upload(client, "all-layers", "dxf", dxf_of_map1(), bounds="-5,-5,9,9")
    assert every.status_code == 201 and len(every.json()["walls"]) == len(load_map("map1").walls) + 1


def test_png_and_occ_read_the_blocked_value_they_are_told(client):
    blocked = np.zeros((4, 6), dtype=bool)
    blocked[1:3, 1:4] = True
    dark = upload(client, "dark", "png", png_of(blocked), scale=0.5)
    light = upload(client, "light", "png", png_of(~blocked), scale=0.5, blocked="light", threshold=100)
    assert dark.status_code == light.status_code == 201
    assert dark.json()["walls"] == light.json()["walls"] and len(dark.json()["walls"]) == 4
    text = "[[0, 0], [1, 0]]::1\n[0, 0]::1\n[1, 0]::0\n"
    ones = upload(client, "occ1", "occ", text.encode()).json()["walls"]
    zeros = upload(client, "occ0", "occ", text.encode(), blocked_value=0).json()["walls"]
    assert min(x for w in ones for x in w[::2]) == 0 and min(x for w in zeros for x in w[::2]) == 1


@pytest.mark.parametrize("fmt, data, options, loc", [
    ("svg", b"<svg <", {}, ["body", "file"]),
    ("svg", b"/etc/passwd", {}, ["body", "file"]),  # never read as a path
    ("svg", b'<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"><line id="w" x1="0" y1="0" '
            b'x2="20" y2="0"/></svg>', {}, ["body", "file", "line_'w'"]),
    ("dxf", b"not a drawing at all", {}, ["body", "file"]),
    ("dxf", "map1", {"layers": "doors"}, ["query", "layers"]),
    ("dxf", "map1", {"layers": "0"}, ["query", "layers"]),
    ("dxf", "map1", {"bounds": "0,0,1"}, ["query", "bounds"]),
    ("dxf", "map1", {"bounds": "0,0,0.5,0.5", "layers": "walls"}, ["body", "file", "LINE_"]),
    ("occ", b"nonsense\n", {}, ["body", "file", "line_1"]),
    ("occ", b"tests/data/tetam/tetam_0.2.occ", {}, ["body", "file"]),  # never read as a path
    ("png", b"GIF89a", {"scale": 1}, ["body", "file"]),
    ("png", "dots", {}, ["query", "scale"]),
    ("png", "dots", {"scale": 1e7}, ["query", "scale"]),
    ("png", "dots", {"scale": 1, "blocked": "black"}, ["query", "blocked"]),
    ("png", "dots", {"scale": 1, "nx": 200, "ny": 200}, ["query", "nx"]),
    ("png", "dots", {"scale": 1, "layers": "walls"}, ["query", "layers"]),
    ("nbp", b"1000 700\n5 5\n", {"scale": 1}, ["query", "scale"]),
    ("occ", b"[[0, 0], [1, 0]]::1\n[0, 0]::1\n[1, 0]::0\n", {"blocked_value": 2}, ["query", "blocked_value"]),
])
def test_a_refused_file_or_option_is_a_422_naming_it_and_stores_nothing(client, fmt, data, options, loc):
    dots = np.zeros((120, 120), dtype=bool)
    dots[::2, ::2] = True
    files = {"map1": dxf_of_map1(), "dots": png_of(dots)}
    before = client.get("/api/v1/maps", headers=SUBMIT).json()["total"]
    res = upload(client, "refused", fmt, files.get(data, data), **options)
    assert res.status_code == 422, res.text
    got = res.json()["detail"][0]["loc"]
    assert got[:len(loc) - 1] == loc[:-1] and str(got[len(loc) - 1]).startswith(loc[-1])
    assert client.get("/api/v1/maps", headers=SUBMIT).json()["total"] == before
    assert client.get("/api/v1/maps/refused", headers=SUBMIT).status_code == 404


def test_a_mask_past_the_walls_limit_is_a_413_naming_it_and_stores_nothing(client):
    dots = np.zeros((120, 120), dtype=bool)
    dots[::2, ::2] = True  # 3,600 blocked pixels: 14,400 walls
    res = upload(client, "refused", "png", png_of(dots), scale=1)
    [error] = res.json()["detail"]
    assert res.status_code == 413 and error["loc"] == ["body", "file", "walls"] and error["ctx"] == {"limit": "walls"}
    assert client.get("/api/v1/maps/refused", headers=SUBMIT).status_code == 404


def test_an_oversize_drawing_is_a_413(client):
    res = upload(client, "big", "svg", b"<svg>" + b" " * (8 * 1024 * 1024))
    assert res.status_code == 413
    assert client.get("/api/v1/maps/big", headers=SUBMIT).status_code == 404
