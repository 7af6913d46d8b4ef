"""Cooperative interruption of long computations.

``with stop_when(predicate): ...`` installs ``predicate`` for the current thread (and
asyncio task: a ``ContextVar``); every long loop in beaconlib calls ``check()``, which
raises ``Cancelled()`` once the predicate returns True. Predicates are polled at most
every ``interval`` seconds of monotonic time, so ``check()`` costs a context-variable read
and a clock read when one is set, and only the read when none is. Nested ``stop_when``
blocks all apply (any predicate stops the computation) and leaving a block restores the
one around it. A stop, once a predicate asked for it, holds until its block is left.

Loops that can hand back a resumable state (training) poll ``stop_requested()`` instead
and raise ``Cancelled(state)`` themselves."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

from beaconlib.errors import Cancelled

DEFAULT_INTERVAL = 0.05  # seconds between two calls of a predicate


@dataclass
class _Stopper:
    predicate: Callable[[], bool]
    interval: float
    parent: _Stopper | None
    next_poll: float = 0.0  # monotonic time of the next call of ``predicate``
    stopped: bool = False  # once True, stays True (no second call needed)

    def requested(self, now: float) -> bool:
        if self.stopped:
            return True
        if now >= self.next_poll:
            self.next_poll = now + self.interval
            self.stopped = bool(self.predicate())
        return self.stopped


_current: ContextVar[_Stopper | None] = ContextVar("beaconlib_stop_when", default=None)


@contextmanager
def stop_when(predicate: Callable[[], bool], *, interval: float = DEFAULT_INTERVAL) -> Iterator[None]:
    """Within the block, ``check()`` raises ``Cancelled()`` once ``predicate()`` is True."""
    if not callable(predicate):
        raise TypeError("stop_when needs a callable predicate")
    if not interval >= 0:
        raise ValueError("interval must be >= 0")
    token = _current.set(_Stopper(predicate, float(interval), _current.get()))
    try:
        yield
    finally:
        _current.reset(token)


def stop_requested() -> bool:
    """True once a predicate of an enclosing ``stop_when`` returned True (rate-limited)."""
    stopper = _current.get()
    if stopper is None:
        return False
    now = time.monotonic()
    while stopper is not None:
        if stopper.requested(now):
            return True
        stopper = stopper.parent
    return False


def check() -> None:
    """Raise ``Cancelled()`` (no state) if a stop was requested; cheap otherwise."""
    if _current.get() is not None and stop_requested():
        raise Cancelled()
