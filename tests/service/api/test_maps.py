from __future__ import annotations

import pytest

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
