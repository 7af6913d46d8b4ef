"""Errors raised by beaconlib with the offending field named."""


class BeaconLabError(ValueError):
    """Invalid input; ``field`` is the dotted path of the offending value."""

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)
