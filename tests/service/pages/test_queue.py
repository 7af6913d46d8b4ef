"""The Queue page over HTTP (the real app, SQLite and PostgreSQL): the queued and running
jobs counted, the running ones with the worker holding each."""

from __future__ import annotations

import re

from tests.service.helpers import SMOKE, claim, sign_in_form, submit


def counts(html: str) -> dict[str, int]:
    return {s: int(n) for s, n in re.findall(r'data-count="(\w+)">(\d+)<', html)}


def test_the_queue_counts_its_queued_and_running_jobs(client):
    assert submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1, 2]}}).status_code == 201
    assert sign_in_form(client, "sub-token", follow_redirects=False).status_code == 303
    assert counts(client.get("/ui/queue").text) == {"queued": 3, "running": 0}
    job = claim(client, worker="bench-worker").json()
    page = client.get("/ui/queue").text
    assert counts(page) == {"queued": 2, "running": 1}
    assert f'href="/ui/runs/{job["run_id"]}"' in page and "bench-worker" in page
