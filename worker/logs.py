"""The worker's log: one line per event (start, claim, progress, finish, hand-back), plain
or JSON lines (``--json``: ``{"time", "level", "logger", "event"}``) for machines."""

from __future__ import annotations

import json
import logging
import time

LEVELS = ("debug", "info", "warning", "error")


class JsonLines(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        line = {"time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
                "level": record.levelname.lower(), "logger": record.name, "event": record.getMessage()}
        if record.exc_info:
            line["exception"] = self.formatException(record.exc_info)
        return json.dumps(line)


def configure(level: str = "info", json_lines: bool = False) -> None:
    """Log ``beacon.*`` records at ``level`` and above to stderr."""
    handler = logging.StreamHandler()
    handler.setFormatter(JsonLines() if json_lines else logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    logging.basicConfig(level=getattr(logging, level.upper()), handlers=[handler], force=True)
    # one line per event of the worker's own, not one per HTTP request (unless debugging)
    logging.getLogger("httpx").setLevel(logging.DEBUG if level == "debug" else logging.WARNING)
