"""Errors raised by beaconlib, each refusal with the offending value's place as data.

    ValueError
     ├── BeaconLabError        invalid input: ``loc`` is the value's path, ``field`` its
     │    │                    dotted view ("placement.count"), ``message`` the reason
     │    └── LimitExceeded    more than a ``ReadLimits`` bound allows (``limit``: its name)
     └── nbp.group.NotExact    the batched localizer would not reproduce these members
    Exception
     └── Cancelled             a run was asked to stop (``state``: where to resume from)

A caller that places the error in its own document (the service's 422 ``loc``) prepends
its prefix to ``loc``; nothing needs to split ``field`` again."""

from __future__ import annotations

from collections.abc import Sequence

Loc = tuple[str | int, ...]


class BeaconLabError(ValueError):
    """Invalid input at ``loc``, the path of the offending value (``("placement",
    "count")``; ``()`` for the input as a whole). ``field`` is its dotted view: a dotted
    string given as the place is split into ``loc``, and ``field`` gives it back."""

    def __init__(self, field: str | Sequence[str | int], message: str):
        if isinstance(field, str):
            self.loc: Loc = tuple(field.split(".")) if field else ()
        else:
            self.loc = tuple(field)
        self.message = message
        super().__init__(f"{self.field}: {message}" if self.field else message)

    @property
    def field(self) -> str:
        """The place as one dotted string ("placement.count"; "" for the input as a whole)."""
        return ".".join(str(part) for part in self.loc)


class Cancelled(Exception):
    """A run was asked to stop (a callback or ``beaconlib.interrupt``); ``state`` is the
    last training state to resume from, if any."""

    def __init__(self, state: dict | None = None):
        super().__init__("cancelled")
        self.state = state


class LimitExceeded(BeaconLabError):
    """An input that would cost more than a ``ReadLimits`` bound allows (``limit``: the
    bound's name), refused before the work is done."""

    def __init__(self, field: str | Sequence[str | int], limit: str, message: str):
        self.limit = limit
        super().__init__(field, f"{message} (limit {limit})")
