"""The request parameters of service.params, through the app over HTTP (both databases): an
id in a path is ASCII digits alone within the ids' range, a page's offset and limit are
bounded, and each refusal is a 422 naming the parameter; a well-formed id of nothing is a 404."""

from __future__ import annotations

from urllib.parse import quote

from service.models import MAX_ID
from service.params import MAX_LISTED
from tests.service.helpers import SMOKE, SUBMIT, submit

NOT_IDS = ["1.0", "+1", "1e0", "\uff10", "\uff11", "²", "-1", "0", " 1", "0x1", "1_0", str(MAX_ID + 1), "9" * 5000]


def locs(res) -> list[list]:
    assert res.status_code == 422, (res.status_code, res.text[:300])
    return [entry["loc"] for entry in res.json()["detail"]]


def test_a_path_id_that_is_not_digits_in_range_is_a_422_naming_it(client):
    run_id = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
    assert run_id == 1  # every refused form below is some way of writing 1 (or near it)
    for raw in NOT_IDS:
        encoded = quote(raw, safe="")
        assert locs(client.get(f"/api/v1/runs/{encoded}", headers=SUBMIT)) == [["path", "run_id"]], raw
        assert locs(client.get(f"/api/v1/experiments/{encoded}", headers=SUBMIT)) == [["path", "experiment_id"]], raw
    assert client.get("/api/v1/runs/1", headers=SUBMIT).status_code == 200


def test_a_valid_id_of_nothing_is_a_404(client):
    for path in ("/api/v1/runs/", "/api/v1/experiments/"):
        for ident in (1, 42, MAX_ID):
            assert client.get(f"{path}{ident}", headers=SUBMIT).status_code == 404, (path, ident)


def test_an_offset_or_limit_out_of_bounds_is_a_422_naming_it(client):
    for route in ("/api/v1/runs", "/api/v1/experiments"):
        assert locs(client.get(f"{route}?offset=10000001", headers=SUBMIT)) == [["query", "offset"]]
        assert locs(client.get(f"{route}?offset=-1", headers=SUBMIT)) == [["query", "offset"]]
        assert locs(client.get(f"{route}?offset=1.5", headers=SUBMIT)) == [["query", "offset"]]
        assert locs(client.get(f"{route}?limit={MAX_LISTED + 1}", headers=SUBMIT)) == [["query", "limit"]]
        assert locs(client.get(f"{route}?limit=0", headers=SUBMIT)) == [["query", "limit"]]
        both = client.get(f"{route}?offset=10000001&limit={MAX_LISTED + 1}", headers=SUBMIT)
        assert sorted(locs(both)) == [["query", "limit"], ["query", "offset"]]
        edge = client.get(f"{route}?offset=10000000&limit={MAX_LISTED}", headers=SUBMIT)  # the bounds themselves
        assert edge.status_code == 200 and edge.json()["items"] == []
