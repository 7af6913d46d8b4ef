"""How ``beacon-service serve`` runs uvicorn: a header deadline on every connection, and
the options that let ``--workers N`` come up on a loaded host.

uvicorn times out idle keep-alive connections (``timeout_keep_alive``) but not a request
whose line and headers never finish: a client that opens a connection and sends nothing, or
sends ``GET / HTTP/1.1\\r\\n`` and stops, holds a connection and its buffers for ever.
``HeaderDeadline`` (uvicorn's h11 protocol, the one this install uses) closes such a
connection once ``header_timeout_seconds`` pass without a whole request head; bodies have
their own deadlines (``service.edge.BodyDeadline``)."""

from __future__ import annotations

import asyncio

from uvicorn.protocols.http.h11_impl import H11Protocol

from service.settings import Settings, get_settings


class HeaderDeadline(H11Protocol):
    """H11Protocol, and a connection waiting for a request's head is closed after
    ``header_timeout_seconds`` (``get_settings()``; the class is named to uvicorn by
    reference, so each server process reads its own settings)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.header_timeout = get_settings().header_timeout_seconds
        self.header_timer: asyncio.TimerHandle | None = None
        self.waiting_after = None  # the cycle a new request's head is awaited after (None: the first)

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._arm()

    def _arm(self) -> None:
        self._disarm()
        self.waiting_after = self.cycle
        self.header_timer = self.loop.call_later(self.header_timeout, self._expired)

    def _disarm(self) -> None:
        if self.header_timer is not None:
            self.header_timer.cancel()
            self.header_timer = None

    def _between_requests(self) -> bool:
        return self.cycle is None or self.cycle.response_complete

    def data_received(self, data: bytes) -> None:
        if self.header_timer is None and self._between_requests():
            self._arm()  # bytes of a next request: its head must be whole in time
        super().data_received(data)
        if self.header_timer is not None and self.cycle is not self.waiting_after:
            self._disarm()  # the head is in: a request cycle began

    def _expired(self) -> None:
        self.header_timer = None
        if self.cycle is self.waiting_after and self._between_requests() and not self.transport.is_closing():
            self.transport.close()

    def connection_lost(self, exc) -> None:
        self._disarm()
        super().connection_lost(exc)


def uvicorn_options(settings: Settings) -> dict:
    """uvicorn.run's options besides the app, host, port and workers."""
    return {"http": HeaderDeadline, "timeout_keep_alive": settings.keep_alive_seconds,
            "timeout_worker_healthcheck": settings.worker_start_seconds, "log_level": "warning"}
