"""Finding 8 of the uploads review (its part in map bodies and JSON encodings): walls
``[[true, 0, 1, 1]]`` were stored as numbers (lax pydantic made ``true`` 1.0), and a UTF-16
JSON body was accepted (``json.loads`` of bytes detects UTF-16 and UTF-32)."""

from __future__ import annotations

import json

import pytest

from tests.service.helpers import SUBMIT

MAP = {"name": "m", "width": 10, "height": 10, "walls": [[0, 0, 1, 1]], "sites": {"nx": 2, "ny": 2}}


@pytest.mark.parametrize("field, value, loc", [
    ("walls", [[True, 0, 1, 1]], ["body", "walls", 0, 0]),
    ("walls", [["1", 0, 1, 1]], ["body", "walls", 0, 0]),
    ("width", True, ["body", "width"]),
    ("sites", {"nx": True, "ny": 2}, ["body", "sites"]),
])
def test_a_map_body_takes_numbers_only(client, field, value, loc):
    res = client.post("/api/v1/maps", json={**MAP, field: value}, headers=SUBMIT)
    assert res.status_code == 422, res.text
    assert res.json()["detail"][0]["loc"][:len(loc)] == loc, res.text
    assert client.get("/api/v1/maps/m", headers=SUBMIT).status_code == 404


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-32"])
def test_a_json_body_that_is_not_utf8_is_a_422(client, encoding):
    res = client.post("/api/v1/maps", content=json.dumps(MAP).encode(encoding),
                      headers={**SUBMIT, "Content-Type": "application/json"})
    assert res.status_code == 422, res.text
    assert res.json()["detail"][0]["loc"] == ["body"]
    assert client.get("/api/v1/maps/m", headers=SUBMIT).status_code == 404


def test_a_utf8_body_with_or_without_a_byte_order_mark_is_read(client):
    for name, prefix in (("a", b""), ("b", b"\xef\xbb\xbf")):
        res = client.post("/api/v1/maps", content=prefix + json.dumps({**MAP, "name": name}).encode(),
                          headers={**SUBMIT, "Content-Type": "application/json"})
        assert res.status_code == 201, res.text
