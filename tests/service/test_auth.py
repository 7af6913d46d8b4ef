from __future__ import annotations

from tests.service.helpers import ADMIN, SMOKE, SUBMIT, WORKER, claim


def test_auth_scopes(client):
    assert client.post("/api/v1/experiments", json={"spec": SMOKE}).status_code == 401
    assert (
        client.post("/api/v1/experiments", json={"spec": SMOKE}, headers={"Authorization": "Bearer nope"}).status_code
        == 401
    )
    assert client.post("/api/v1/experiments", json={"spec": SMOKE}, headers=WORKER).status_code == 403
    assert claim(client).status_code in (200, 204)
    assert client.post("/api/v1/worker/claim", json={"worker_id": "x"}, headers=SUBMIT).status_code == 403
    assert client.post("/api/v1/worker/claim", json={"worker_id": "x"}, headers=ADMIN).status_code in (200, 204)
    assert client.get("/api/v1/runs").status_code == 401
