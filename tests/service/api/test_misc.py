from __future__ import annotations

from tests.service.helpers import SUBMIT


def test_health_schema_and_builtin_maps(client):
    assert client.get("/healthz").json()["status"] == "ok"
    assert "properties" in client.get("/api/v1/schemas/experiment").json()
    maps = client.get("/api/v1/maps", headers=SUBMIT).json()
    assert [m["name"] for m in maps["items"]] == ["map1", "map2", "map3"]
    m1 = client.get("/api/v1/maps/map1", headers=SUBMIT).json()
    assert len(m1["walls"]) == 89 and len(m1["sites"]) == 625
