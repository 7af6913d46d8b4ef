"""Errors raised by beaconlib with the offending field named."""


class BeaconLabError(ValueError):
    """Invalid input; ``field`` is the dotted path of the offending value."""

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)


class Cancelled(Exception):
    """A run was asked to stop (a callback or ``beaconlib.interrupt``); ``state`` is the
    last training state to resume from, if any."""

    def __init__(self, state: dict | None = None):
        super().__init__("cancelled")
        self.state = state


class LimitExceeded(BeaconLabError):
    """An input that would cost more than a ``ReadLimits`` bound allows (``limit``: the
    bound's name), refused before the work is done."""

    def __init__(self, field: str, limit: str, message: str):
        self.limit = limit
        super().__init__(field, f"{message} (limit {limit})")
