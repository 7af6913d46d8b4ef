"""Per-client token buckets for anonymous readers (where ``anonymous_read`` is on): a reader
without a token or a session may spend ``anonymous_burst`` requests at once and gets
``anonymous_per_second`` back each second; what is drawn or built on request (a picture, a
recording) costs ``anonymous_drawn_cost``. A request past the bucket is a 429 with
``Retry-After``, before any work. Signed-in sessions and token holders are not limited
(their tokens are the operator's to hand out). One bucket per client address per server
process (``app.state.anonymous_limit``), at most ``MAX_CLIENTS`` of them: the stalest go first.

It is called from the two places that let an anonymous reader in: the API's read
dependency (``service.auth.require``) and the pages' ``reader``."""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict

from fastapi import Request

from service.errors import TooManyRequests

MAX_CLIENTS = 10_000
DRAWN_SUFFIXES = (".png", ".rrd")


class Buckets:
    def __init__(self, burst: int, per_second: float, clock=time.monotonic):
        self.burst, self.per_second, self.clock = burst, per_second, clock
        self.items: OrderedDict[str, tuple[float, float]] = OrderedDict()  # client -> (tokens, when)
        self.lock = threading.Lock()

    @property
    def on(self) -> bool:
        return self.burst > 0

    def spend(self, client: str, cost: int) -> float:
        """Take ``cost`` from the client's bucket: 0.0 if it was there, else the seconds
        until it will be (nothing is taken then)."""
        with self.lock:
            moment = self.clock()
            tokens, when = self.items.pop(client, (float(self.burst), moment))
            tokens = min(float(self.burst), tokens + (moment - when) * self.per_second)
            wait = 0.0
            if tokens >= cost:
                tokens -= cost
            elif self.per_second > 0 and cost <= self.burst:
                wait = (cost - tokens) / self.per_second
            else:
                wait = math.inf
            self.items[client] = (tokens, moment)
            while len(self.items) > MAX_CLIENTS:
                self.items.popitem(last=False)
            return wait


def cost_of(request: Request, drawn_cost: int) -> int:
    """A picture or a recording (drawn or built on request) costs more than a page or a row."""
    path = request.url.path
    if path.endswith(DRAWN_SUFFIXES) or request.query_params.get("format") == "png":
        return drawn_cost
    return 1


def limit_anonymous(request: Request) -> None:
    """Spend this anonymous request from its client's bucket; raises ``TooManyRequests``."""
    buckets: Buckets | None = getattr(request.app.state, "anonymous_limit", None)
    if buckets is None or not buckets.on:
        return
    client = request.client.host if request.client else "unknown"
    wait = buckets.spend(client, cost_of(request, request.app.state.settings.anonymous_drawn_cost))
    if wait > 0:
        raise TooManyRequests("too many requests from this address for an anonymous reader: wait, or sign in "
                              "with a token (BEACON_ANONYMOUS_BURST / BEACON_ANONYMOUS_PER_SECOND set the limit)",
                              retry_after=max(1, math.ceil(min(wait, 3600))))
