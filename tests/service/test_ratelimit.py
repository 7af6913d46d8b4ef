"""Anonymous readers' buckets (service.ratelimit): the bucket itself on a fake clock, then the
app over HTTP: an anonymous reader past its burst is a 429 with Retry-After on the API and a
page on the pages, a picture costs more than a row, a token holder is never limited."""

from __future__ import annotations

from service.ratelimit import MAX_CLIENTS, Buckets
from tests.service.conftest import make_client
from tests.service.helpers import SMOKE, SUBMIT, claim, held, result_doc, submit


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_a_bucket_spends_refills_and_says_how_long_to_wait():
    clock = Clock()
    buckets = Buckets(burst=3, per_second=1.0, clock=clock)
    assert [buckets.spend("a", 1) for _ in range(3)] == [0.0, 0.0, 0.0]
    assert buckets.spend("a", 1) == 1.0  # empty: a second until the next
    assert buckets.spend("b", 1) == 0.0  # another client has its own
    clock.t = 2.0
    assert buckets.spend("a", 2) == 0.0  # two came back
    assert buckets.spend("a", 5) == float("inf")  # more than a full bucket: never
    clock.t = 100.0
    assert buckets.spend("a", 3) == 0.0  # refilled, never past the burst
    assert buckets.spend("a", 1) == 1.0


def test_the_buckets_forget_the_stalest_clients_first():
    buckets = Buckets(burst=1, per_second=0.0)
    for i in range(MAX_CLIENTS + 5):
        buckets.spend(f"c{i}", 1)
    assert len(buckets.items) == MAX_CLIENTS and "c0" not in buckets.items and f"c{MAX_CLIENTS + 4}" in buckets.items


def _run_with_error_map(client) -> int:
    run_id = submit(client, {"spec": SMOKE}).json()["runs"][0]["id"]
    job = claim(client).json()
    result = result_doc(job, {"rmse": 0.1, "max_error": 0.2, "num_beacons": 1},
                        placement={"channels": 8, "beacons": [{"x": 0.1, "y": 0.1, "channel": 0}]},
                        error_map={"x": [0.25, 0.75], "y": [0.2, 0.5], "values": [[0.1, 0.2], [0.3, 0.4]],
                                   "metric": "rmse"})
    done = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                       json={"worker_id": "w1", "result": result})
    assert done.status_code == 204, done.text
    return run_id


def test_an_anonymous_reader_past_its_burst_is_refused_and_a_token_holder_is_not(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path, anonymous_read=True, anonymous_burst=12, anonymous_per_second=0.001,
                     anonymous_drawn_cost=5) as client:
        run_id = _run_with_error_map(client)
        picture = f"/api/v1/runs/{run_id}/error-map?format=png"
        assert client.get(picture).status_code == 200  # 5 of 12
        assert client.get(f"/ui/runs/{run_id}/error-map.png").status_code == 200  # 10 of 12
        assert client.get(picture).status_code == 429  # a third picture does not fit
        assert client.get("/api/v1/runs").status_code == 200  # 11: a row still does
        assert client.get(f"/ui/runs/{run_id}").status_code == 200  # 12
        refused = client.get("/api/v1/runs")
        assert refused.status_code == 429 and int(refused.headers["retry-after"]) >= 1
        assert "anonymous" in refused.json()["detail"]
        page = client.get("/ui/experiments")
        assert page.status_code == 429 and "text/html" in page.headers["content-type"]
        assert "retry-after" in page.headers
        for _ in range(20):  # a token holder reads on
            assert client.get(picture, headers=SUBMIT).status_code == 200
            assert client.get("/api/v1/runs", headers=SUBMIT).status_code == 200


def test_options_that_draw_the_same_picture_share_its_cache_entry(migrated_url, tmp_path):
    """A colour scale's top is drawn to 3 significant digits and a title's white space
    collapsed, so a crawler's 1.0001, 1.0002, ... draws once, not once each."""
    with make_client(migrated_url, tmp_path) as client:
        run_id = _run_with_error_map(client)
        cache = client.app.state.pictures
        for scale in ("1.0001", "1.0002", "1.00049", "1"):
            res = client.get(f"/api/v1/runs/{run_id}/error-map", params={"format": "png", "scale_max": scale},
                             headers=SUBMIT)
            assert res.status_code == 200
        assert len(cache._items) == 1
        for title in ("run 1", "run  1 ", " run\t1"):
            client.get(f"/api/v1/runs/{run_id}/error-map", params={"format": "png", "title": title}, headers=SUBMIT)
        assert len(cache._items) == 2
        client.get(f"/api/v1/runs/{run_id}/error-map", params={"format": "png", "scale_max": "1.01"}, headers=SUBMIT)
        assert len(cache._items) == 3  # a scale that draws differently is its own picture
