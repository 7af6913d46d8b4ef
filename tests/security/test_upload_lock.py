"""Finding 1 of the uploads review: a dataset upload looked its name up before reading the
files, and a SQLite session holds ``BEGIN IMMEDIATE``'s write lock from its first statement,
so the lock was held for the whole parse: every other request (``/healthz``, a held job's
heartbeat, ``GET /runs``) waited 30 s and got a 500 "database is locked".

Here the real reader is paused mid-parse (it waits on an event the test sets), and the
other requests must all answer, quickly, while it is paused; on both databases."""

from __future__ import annotations

import threading
import time

import pytest

from service import map_files, survey_files
from tests.security.helpers import claim, held, submit
from tests.service.helpers import SUBMIT

POINTS = b"x,y,b1\n1,1,-60\n2,2,-70\n"
TRANSMITTERS = b"id,x,y\nb1,0,0\n"
WAIT = 10.0  # seconds a request may take before the test gives up (SQLite's lock wait is 30)


def paused(monkeypatch, module, name: str) -> tuple[threading.Event, threading.Event]:
    """(entered, release): ``module.name`` (a reader) runs only once ``release`` is set."""
    entered, release, real = threading.Event(), threading.Event(), getattr(module, name)

    def reader(*args, **kwargs):
        entered.set()
        assert release.wait(60)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, reader)
    return entered, release


def others(client, job) -> list[tuple[str, int, float]]:
    """(request, status, seconds) of the requests other callers make meanwhile."""
    calls = [
        ("healthz", lambda: client.get("/healthz")),
        ("heartbeat", lambda: client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat",
                                          json={"worker_id": "w", "progress": 0.5}, headers=held(job))),
        ("runs", lambda: client.get("/api/v1/runs", headers=SUBMIT)),
        ("heartbeat", lambda: client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat",
                                          json={"worker_id": "w", "progress": 0.6}, headers=held(job))),
    ]
    out = []
    for label, call in calls:
        start = time.monotonic()
        status = call().status_code
        out.append((label, status, time.monotonic() - start))
    return out


def beside(client, job, upload, entered, release) -> tuple[list, object]:
    """Start ``upload``, run ``others`` once its reader is paused, then let it finish."""
    answer = {}
    uploader = threading.Thread(target=lambda: answer.setdefault("res", upload()))
    uploader.start()
    try:
        assert entered.wait(WAIT), "the upload never reached its reader"
        seen = []
        meanwhile = threading.Thread(target=lambda: seen.extend(others(client, job)))
        meanwhile.start()
        meanwhile.join(WAIT)
        assert not meanwhile.is_alive(), f"requests beside a paused upload did not finish in {WAIT} s: {seen}"
    finally:
        release.set()
        uploader.join(60)
    return seen, answer["res"]


def test_a_dataset_upload_holds_no_lock_while_its_files_are_read(client, monkeypatch):
    submit(client)
    job = claim(client, worker_id="w")
    entered, release = paused(monkeypatch, survey_files, "read_survey")
    seen, res = beside(client, job, lambda: client.post(
        "/api/v1/datasets", params={"name": "slow"}, headers=SUBMIT,
        files={"points": ("p.csv", POINTS), "transmitters": ("t.csv", TRANSMITTERS)}), entered, release)
    assert [status for _, status, _ in seen] == [200, 200, 200, 200], seen
    assert max(seconds for *_, seconds in seen) < 5.0, seen
    assert res.status_code == 201, res.text
    assert client.get("/api/v1/datasets/slow", headers=SUBMIT).json()["points"] == 2


@pytest.mark.parametrize("taken", [False, True])
def test_a_map_upload_holds_no_lock_while_its_file_is_read(client, monkeypatch, taken):
    submit(client)
    job = claim(client, worker_id="w")
    if taken:  # a name already taken is still refused, once the file is read
        assert client.post("/api/v1/maps/upload", params={"name": "slow"}, headers=SUBMIT,
                           files={"file": ("m.txt", b"1000 1000\n2 2\n")}).status_code == 201
    entered, release = paused(monkeypatch, map_files, "parse_nbp")
    seen, res = beside(client, job, lambda: client.post(
        "/api/v1/maps/upload", params={"name": "slow"}, headers=SUBMIT,
        files={"file": ("m.txt", b"1000 1000\n2 2\n0 0 1000 1000\n")}), entered, release)
    assert [status for _, status, _ in seen] == [200, 200, 200, 200], seen
    assert max(seconds for *_, seconds in seen) < 5.0, seen
    assert res.status_code == (409 if taken else 201), res.text


def test_an_upload_past_the_concurrent_ones_is_a_503_and_heartbeats_go_on(migrated_url, tmp_path, monkeypatch):
    """Each upload being read holds a thread and the GIL: past BEACON_MAX_CONCURRENT_UPLOADS
    one is refused at once (503, Retry-After), not queued behind the others."""
    from tests.service.conftest import make_client

    with make_client(migrated_url, tmp_path, max_concurrent_uploads=1) as client:
        submit(client)
        job = claim(client, worker_id="w")
        entered, release = paused(monkeypatch, survey_files, "read_survey")

        def post(name):
            return client.post("/api/v1/datasets", params={"name": name}, headers=SUBMIT,
                               files={"points": ("p.csv", POINTS), "transmitters": ("t.csv", TRANSMITTERS)})

        answer = {}
        first = threading.Thread(target=lambda: answer.setdefault("first", post("first")))
        first.start()
        try:
            assert entered.wait(WAIT)
            second = post("second")
            assert second.status_code == 503 and second.headers["Retry-After"], second.text
            assert [status for _, status, _ in others(client, job)] == [200, 200, 200, 200]
        finally:
            release.set()
            first.join(60)
        assert answer["first"].status_code == 201, answer["first"].text
        assert post("third").status_code == 201  # the slot was given back
