"""The queue: runs per state, who holds what."""

from __future__ import annotations

from datetime import timedelta

from fastapi import Request
from fastapi.responses import HTMLResponse

from service import queries
from service.artifacts import trusted
from service.clock import aware
from service.pages.common import _db, render, router
from service.pages.session import (
    reader,
)


@router.get("/queue", response_class=HTMLResponse)
def queue_page(request: Request):
    viewer = reader(request)
    lease = timedelta(seconds=request.app.state.settings.lease_seconds)
    with _db(request) as session:
        counts = queries.jobs.counts(session)
        running = [{"job": j.id, "run": rid, "experiment": eid, "name": name, "map": map_name,
                    "progress": j.progress, "worker": j.lease_owner if trusted(viewer.scopes) else None,
                    "heartbeat": aware(j.lease_expires_at) - lease if j.lease_expires_at else None,
                    "started": j.started_at, "attempts": j.attempts}
                   for j, rid, eid, name, map_name in queries.jobs.running(session)]
        queued = [{"job": j.id, "run": rid, "experiment": eid, "name": name, "priority": j.priority}
                  for j, rid, eid, name in queries.jobs.next_queued(session)]
    return render(request, viewer, "queue.html", counts=counts, running=running, queued=queued, live=True)
