"""What the API's routes and the pages both take from a request: ids in paths (digits alone),
page offsets, free-text filters, and an upload's slot among the process's readers."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Path, Query, Request
from pydantic import BeforeValidator

from beaconlib import protocol
from service.errors import Busy
from service.models import MAX_ID

API_PREFIX = protocol.API_BASE  # where the REST API's routers are mounted (service.app)

def upload_slot(request: Request) -> Iterator[None]:
    """One of the process's ``max_concurrent_uploads`` slots for an upload's read, held until
    the route returns; none free is a 503 (``Busy``) at once."""
    slots = request.app.state.upload_slots
    if not slots.acquire(blocking=False):
        raise Busy(f"{request.app.state.settings.max_concurrent_uploads} uploads are being read; retry shortly")
    try:
        yield
    finally:
        slots.release()


def _digits(value):
    """An id in a path is its digits alone: ``1.0``, ``+1`` or ``1e0`` name no run (lax
    integer parsing would take them for run 1)."""
    if isinstance(value, str) and not value.isascii() or isinstance(value, str) and not value.isdigit():
        raise ValueError("an id is a positive whole number written in digits alone")
    return value


DbId = Annotated[int, BeforeValidator(_digits), Path(ge=1, le=MAX_ID)]
# a page offset the databases can bind (SQLite integers are 64-bit; nobody pages that far)
Offset = Annotated[int, Query(ge=0, le=10_000_000)]
# free-text filters: a name or label is at most 200 characters in every column
Text = Annotated[str | None, Query(max_length=200)]
MAX_LISTED = 500  # rows one listing returns at most (its limit parameter)
ListLimit = Annotated[int, Query(ge=1, le=MAX_LISTED)]
MAX_CHANNELS = 64  # a spec's channels (beaconlib's ExperimentSpec.channels), as a filter
ChannelFilter = Annotated[int | None, Query(ge=1, le=MAX_CHANNELS)]
