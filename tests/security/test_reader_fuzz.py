"""Findings 3 and 4 of the uploads review, as a property: whatever bytes an upload carries
(random ones, or a valid file of the format mutated: bytes flipped, cut, repeated, hostile
tokens put in), the service answers 201, 409, 413 or 422, never a 500, for every format
(NBP, SVG, DXF, .occ, PNG, the JSON map, the CSV pair, the tetam archive)."""

from __future__ import annotations

import gzip
import io
import json
import tarfile

import ezdxf
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from tests.service.helpers import SUBMIT

ANSWERS = {201, 409, 413, 422}
TOKENS = [b"nan", b"NaN", b"inf", b"-Infinity", b"1e400", b"1e-320", b"1e308", b"-0", b"[" * 200, b"]", b",", b"\n",
          b"\r", b"\x00", b"\xff\xfe", b"\x1b[2J", b"::", b"<use href='#a' id='a'/>", b"<g>" * 100,
          b"transform='matrix(nan,0,0,1,0,0)'", b"0\nLWPOLYLINE\n", b"10\n", b"\"", b"{", b"}", b"99999999999999999999"]


def nbp() -> bytes:
    return b"1000 700\n5 5\n0 0 1000 0\n0 0 0 700\n300 100 300 600\n"


def svg() -> bytes:
    return (b'<svg xmlns="http://www.w3.org/2000/svg" width="100" height="80"><defs><line id="a" x1="1" y1="1" '
            b'x2="20" y2="1"/></defs><g transform="translate(5,5)"><use href="#a"/><path d="M 0 0 L 50 0 '
            b'Q 60 10 50 20 Z"/></g><rect x="10" y="10" width="30" height="20"/></svg>')


def dxf() -> bytes:
    doc = ezdxf.new("R2010")
    doc.modelspace().add_line((0, 0), (10, 0))
    doc.modelspace().add_lwpolyline([(0, 0), (5, 5, 0, 0, 0.5), (10, 0)], close=True)
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue().encode()


def occ() -> bytes:
    return b"[[0, 0], [2, 1]]::1\n" + b"".join(f"[{x}, {y}]::{(x + y) % 2}\n".encode() for y in range(2)
                                                for x in range(3))


def png() -> bytes:
    buffer = io.BytesIO()
    grid = np.full((12, 16), 255, dtype=np.uint8)
    grid[3:6, 4:9] = 0
    Image.fromarray(grid).save(buffer, format="PNG")
    return buffer.getvalue()


MAPS = {"nbp": nbp, "svg": svg, "dxf": dxf, "occ": occ, "png": png}
POINTS = b"x,y,group,a,b\n1,1,g1,-60,-70\n2,2,g2,,-65\n3,1,g1,100,-80\n"
TRANSMITTERS = b"id,x,y\na,0,0\nb,5,5\n"
TETAM = {"cnf/tetam.dev": b'Dongles:{"r1": [[1.0, 1.0, 1.0], 0, "s1"], "r2": [[9.0, 1.0, 1.0], 0, "s2"]}\n',
         "hst/set_1/s1_1.0_2.0_1.0.mbd": b"100.0,r1,b,-60\n100.5,r2,b,-70\n102.0,r1,b,-61\n",
         "trk/t.mbd": b"0,r1,b,-60,1,1,1\n0.5,r2,b,-61,2,2,1\n"}
JSON_MAP = json.dumps({"name": "j", "width": 10, "height": 10, "walls": [[0, 0, 1, 1], [2, 2, 3, 3]],
                       "sites": {"nx": 2, "ny": 2}}).encode()


@st.composite
def mutated(draw, valid: bytes) -> bytes:
    """``valid`` after a few edits: a byte changed, a slice cut or repeated, a token put in."""
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 4))):
        at = draw(st.integers(0, len(data)))
        kind = draw(st.sampled_from(["flip", "cut", "repeat", "token", "truncate"]))
        if kind == "flip" and data:
            data[min(at, len(data) - 1)] = draw(st.integers(0, 255))
        elif kind == "cut":
            del data[at:at + draw(st.integers(1, 20))]
        elif kind == "repeat":
            data[at:at] = data[at:at + draw(st.integers(1, 40))] * draw(st.integers(1, 50))
        elif kind == "token":
            data[at:at] = draw(st.sampled_from(TOKENS))
        else:
            data = data[:at]
    return bytes(data)


def files(valid: bytes):
    return st.one_of(st.binary(max_size=2_000), mutated(valid))


FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large])


def answered(res) -> None:
    assert res.status_code in ANSWERS, (res.status_code, res.text[:500])


@pytest.mark.parametrize("fmt", sorted(MAPS))
def test_a_map_file_of_any_bytes_is_never_a_500(client, fmt):
    options = {"scale": 0.1} if fmt == "png" else {}

    @FUZZ
    @given(data=files(MAPS[fmt]()))
    def upload(data):
        answered(client.post("/api/v1/maps/upload", params={"name": f"m-{fmt}", "format": fmt, **options},
                             files={"file": ("f", data)}, headers=SUBMIT))

    upload()


def test_a_json_map_body_of_any_bytes_is_never_a_500(client):
    @FUZZ
    @given(data=files(JSON_MAP))
    def create(data):
        answered(client.post("/api/v1/maps", content=data, headers={**SUBMIT, "Content-Type": "application/json"}))

    create()


def test_a_csv_pair_of_any_bytes_is_never_a_500(client):
    @FUZZ
    @given(points=files(POINTS), transmitters=files(TRANSMITTERS))
    def upload(points, transmitters):
        answered(client.post("/api/v1/datasets", params={"name": "c"}, headers=SUBMIT,
                             files={"points": ("p.csv", points), "transmitters": ("t.csv", transmitters)}))

    upload()


def _pack(members: dict[str, bytes], gz: bool) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz" if gz else "w") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


@st.composite
def archives(draw) -> bytes:
    """A tetam archive whose files are mutated (a fingerprint file gzipped or not), or the
    packed archive's own bytes mutated, or random bytes."""
    members = {name: draw(st.one_of(st.just(data), mutated(data))) for name, data in TETAM.items()}
    if draw(st.booleans()):
        members = {(k + ".gz" if k.startswith("hst") else k): (gzip.compress(v, mtime=0) if k.startswith("hst") else v)
                   for k, v in members.items()}
    packed = _pack(members, gz=draw(st.booleans()))
    return draw(st.sampled_from([packed, packed, draw(mutated(packed)), draw(st.binary(max_size=2_000))]))


def test_a_tetam_archive_of_any_bytes_is_never_a_500(client):
    @FUZZ
    @given(data=archives())
    def upload(data):
        answered(client.post("/api/v1/datasets", params={"name": "t", "format": "tetam"}, headers=SUBMIT,
                             files={"archive": ("t.tar.gz", data)}))

    upload()
