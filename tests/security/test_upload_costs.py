"""Findings 2-4 of the uploads review, over HTTP on both databases:

2. readers had no cost bounds (a quadratic duplicate check, windows allocated over a time
   span, ``<use>`` trees expanded, DXF entities and SVG path data read without a count):
   each such file is now a 413 whose ``ctx.limit`` names the bound, refused before the work;
   with the bound raised, the work is linear (a span of 1e13 s is read, not allocated);
3. nine inputs gave a 500: each is a 422 (or a 413 naming a bound);
4. files stored but unreadable (NaN or Infinity receiver positions, a track at x = 1e308,
   a CSV column named twice): each is a 422 and nothing is stored."""

from __future__ import annotations

import gzip
import io
import json
import tarfile

import pytest

from beaconlib import ReadLimits
from tests.service.conftest import make_client
from tests.service.helpers import SUBMIT

RECEIVERS = {"r1": [[1.0, 1.0, 1.0], 0, "s1"], "r2": [[9.0, 1.0, 1.0], 0, "s2"]}


def tetam(receivers=None, fingerprints=None, track: str | None = None) -> bytes:
    """A tetam archive (tar.gz): ``cnf/tetam.dev``, fingerprint files under ``hst/set_1``
    (name -> lines), and a track ``trk/t.mbd`` when given."""
    files = {"cnf/tetam.dev": ("Dongles:" + json.dumps(receivers or RECEIVERS) + "\n").encode()}
    for name, text in (fingerprints or {"s1_1.0_2.0_1.0.mbd.gz": "100.0,r1,b,-60\n101.5,r2,b,-70\n"}).items():
        files[f"hst/set_1/{name}"] = gzip.compress(text.encode(), mtime=0)
    if track is not None:
        files["trk/t.mbd"] = track.encode()
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for name, data in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


def post_archive(client, data: bytes, name="t"):
    return client.post("/api/v1/datasets", params={"name": name, "format": "tetam"},
                       files={"archive": ("t.tar.gz", data)}, headers=SUBMIT)


def post_csv(client, points: bytes, transmitters: bytes, name="c"):
    return client.post("/api/v1/datasets", params={"name": name},
                       files={"points": ("p.csv", points), "transmitters": ("t.csv", transmitters)}, headers=SUBMIT)


def post_map(client, fmt: str, data: bytes, name="m", **options):
    return client.post("/api/v1/maps/upload", params={"name": name, "format": fmt, **options},
                       files={"file": (f"m.{fmt}", data)}, headers=SUBMIT)


def refused(res, status: int, limit: str | None = None) -> dict:
    assert res.status_code == status, res.text
    [error] = res.json()["detail"]
    assert error["loc"][0] == "body", error
    if limit is not None:
        assert error["ctx"] == {"limit": limit}, error
    return error


def nothing_stored(client) -> bool:
    return (client.get("/api/v1/datasets", headers=SUBMIT).json()["total"] == 0
            and client.get("/api/v1/maps/m", headers=SUBMIT).status_code == 404)


def use_tree(levels: int) -> bytes:
    """940 bytes that expand to 2**levels lines: each level uses the one below twice."""
    defs = ['<line id="l0" x1="0" y1="0" x2="10" y2="10" stroke="black"/>']
    defs += [f'<g id="l{i}"><use href="#l{i - 1}"/><use href="#l{i - 1}" x="1"/></g>' for i in range(1, levels + 1)]
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="1000" height="1000"><defs>{"".join(defs)}</defs>'
            f'<use href="#l{levels}"/></svg>').encode()


def dxf(entities: str) -> bytes:
    return f"0\nSECTION\n2\nENTITIES\n{entities}0\nENDSEC\n0\nEOF\n".encode()


def dxf_lines(count: int) -> bytes:
    return dxf("".join(f"0\nLINE\n8\n0\n10\n{i % 100}\n20\n0\n11\n{i % 100}\n21\n5\n" for i in range(count)))


def lwpolyline(vertices: int) -> bytes:
    points = "".join(f"10\n{i % 100}\n20\n{i % 7}\n" for i in range(vertices))
    return dxf(f"0\nLWPOLYLINE\n8\n0\n90\n{vertices}\n70\n0\n{points}")


# -- finding 2: every reader's cost is bounded, and named ---------------------------------------

@pytest.mark.parametrize("transmitters, points, limit", [
    (40_000, 1, "survey_transmitters"),  # 480 kB of ids: 104 s of `ident in ids` before
    (2_000, 2_100, "survey_cells"),  # 2,000 transmitters x 2,100 rows
    (1, 300_000, "survey_points"),  # short rows
])
def test_a_survey_past_a_bound_is_a_413_naming_it(client, transmitters, points, limit):
    ids = [f"t{i}" for i in range(transmitters)]
    tx = ("id,x,y\n" + "".join(f"{t},0,0\n" for t in ids)).encode()
    row = "1,1," + ",".join(["-60"] + [""] * (transmitters - 1)) + "\n"
    pts = ("x,y," + ",".join(ids) + "\n" + row * points).encode() if transmitters <= 2_000 else b"x,y\n1,1\n"
    refused(post_csv(client, pts, tx), 413, limit)
    assert nothing_stored(client)


def test_transmitter_ids_are_checked_for_repeats_with_a_set(migrated_url, tmp_path):
    """40,000 ids, the bound raised: read (linearly) and stored."""
    ids = [f"t{i}" for i in range(40_000)]
    tx = ("id,x,y\n" + "".join(f"{t},0,0\n" for t in ids)).encode()
    with make_client(migrated_url, tmp_path, limits=ReadLimits(survey_transmitters=40_000)) as client:
        res = post_csv(client, b"x,y,t7\n1,1,-60\n", tx)
        assert res.status_code == 201, res.text
        assert res.json()["transmitters"] == 40_000


@pytest.mark.parametrize("gap, limit", [(5e7, "tetam_span_seconds"), (1e13, "tetam_span_seconds")])
def test_readings_far_apart_are_a_413_naming_the_span(client, gap, limit):
    archive = tetam(fingerprints={"s1_1.0_2.0_1.0.mbd.gz": f"100,r1,b,-60\n{100 + gap},r2,b,-70\n"})
    refused(post_archive(client, archive), 413, limit)
    assert nothing_stored(client)


def test_windows_are_as_many_as_the_readings_however_far_apart(migrated_url, tmp_path):
    """With the span bound raised, 1e13 s between two readings is two windows (it was a
    146 TiB allocation and a 500)."""
    archive = tetam(fingerprints={"s1_1.0_2.0_1.0.mbd.gz": "100,r1,b,-60\n10000000000100,r2,b,-70\n"},
                    track="0,r1,b,-60,1,1,1\n5e7,r2,b,-61,2,2,1\n")
    with make_client(migrated_url, tmp_path, limits=ReadLimits(tetam_span_seconds=1e14)) as client:
        res = post_archive(client, archive)
        assert res.status_code == 201, res.text
        assert res.json()["points"] == 4


def test_an_archive_of_many_files_is_a_413_naming_the_bound(client):
    prints = {f"s1_{i}.0_2.0_1.0.mbd.gz": "100,r1,b,-60\n" for i in range(ReadLimits().archive_members)}
    refused(post_archive(client, tetam(fingerprints=prints)), 413, "archive_members")


def test_readings_past_the_bound_are_a_413(migrated_url, tmp_path):
    archive = tetam(fingerprints={"s1_1.0_2.0_1.0.mbd.gz": "".join(f"{100 + i},r1,b,-60\n" for i in range(50))})
    with make_client(migrated_url, tmp_path, limits=ReadLimits(tetam_readings=49)) as client:
        refused(post_archive(client, archive), 413, "tetam_readings")


@pytest.mark.parametrize("fmt, data, limit", [
    ("svg", use_tree(13), "svg_elements"),  # 8,192 lines from 940 bytes: 47.8 s before
    ("svg", (b'<svg width="1000" height="1000"><path d="M 0 0 ' + b"L 1 1 L 2 2 " * 60_000
             + b'"/></svg>'), "svg_vertices"),
    ("svg", (b'<svg width="10" height="10">' + b"<g>" * 100 + b'<line x1="0" y1="0" x2="1" y2="1"/>'
             + b"</g>" * 100 + b"</svg>"), "svg_depth"),
    ("dxf", dxf_lines(40_000), "dxf_entities"),
    ("dxf", lwpolyline(40_000), "dxf_vertices"),
    ("occ", b"[[0, 0], [2000, 2000]]::1\n[0, 0]::1\n", "grid_cells"),
])
def test_a_drawing_past_a_bound_is_a_413_naming_it(client, fmt, data, limit):
    refused(post_map(client, fmt, data), 413, limit)
    assert nothing_stored(client)


# -- finding 3: the nine 500s -----------------------------------------------------------------

SVG = (
    '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="10" height="10">{}</svg>'
)


@pytest.mark.parametrize("fmt, data, status", [
    ("svg", SVG.format('<line transform="matrix(nan,0,0,1,0,0)" x1="0" y1="0" x2="5" y2="5"/>'), 422),
    ("svg", SVG.format('<g id="a"><line x1="0" y1="0" x2="5" y2="5"/><use href="#a"/></g>'), 422),
    ("svg", SVG.format('<use id="a" xlink:href="#b"/><use id="b" xlink:href="#a"/>'), 422),
    ("svg", SVG.format("<g>" * 20_000 + '<line x1="0" y1="0" x2="5" y2="5"/>' + "</g>" * 20_000), 413),
    ("occ", "[[0, 0], [1e300, 1e300]]::1e-300\n[0, 0]::1\n", 413),
    ("occ", "[[0, 0], [1, 1]]::1e-320\n[0, 0]::1\n", 413),
    ("occ", "[[0, 0], [1, 0]]::1\n" + "[" * 100_000 + "\n[1, 0]::1\n", 422),
    ("occ", "[" * 100_000 + "::1\n", 422),
])
def test_the_inputs_that_gave_a_500_are_refused(client, fmt, data, status):
    refused(post_map(client, fmt, data.encode()), status)
    assert nothing_stored(client)


# -- finding 4: stored but unreadable ------------------------------------------------------------

@pytest.mark.parametrize("archive, needle", [
    (tetam(receivers={"r1": [[float("nan"), 1.0, 1.0], 0, "s1"], "r2": [[9.0, 1.0, 1.0], 0, "s2"]}), "finite"),
    (tetam(receivers={"r1": [[1.0, float("inf"), 1.0], 0, "s1"], "r2": [[9.0, 1.0, 1.0], 0, "s2"]}), "finite"),
    (tetam(track="0,r1,b,-60,1e308,1,1\n0.5,r2,b,-61,1e308,1,1\n"), "magnitude"),
    (tetam(fingerprints={"s1_1.0_2.0_1.0.mbd.gz": "100,r1,b,-60\n"}, track="0,r1,b,-60,nan,1,1\n"), "finite"),
])
def test_an_archive_with_positions_no_reader_can_use_is_a_422(client, archive, needle):
    error = refused(post_archive(client, archive), 422)
    assert needle in error["msg"], error
    assert nothing_stored(client)


@pytest.mark.parametrize("points, transmitters, field", [
    (b"x,y,a,a\n1,1,-60,-70\n", b"id,x,y\na,0,0\n", "points"),
    (b"x,y,x,a\n1,1,2,-60\n", b"id,x,y\na,0,0\n", "points"),
    (b"x,y,a\n1,1,-60\n", b"id,x,y,x\na,0,0,5\n", "transmitters"),
    (b"x,y,a\n1e308,1,-60\n", b"id,x,y\na,0,0\n", "points"),
    (b"x,y,a\n1,1,-60\n", b"id,x,y\na,-1e300,0\n", "transmitters"),
])
def test_a_csv_pair_with_a_repeated_column_or_an_unusable_number_is_a_422(client, points, transmitters, field):
    error = refused(post_csv(client, points, transmitters), 422)
    assert error["loc"] == ["body", field], error
    assert nothing_stored(client)
