"""The service's event log: one line per event (the service started or stopped, a job claimed,
completed, failed, cancelled, released or requeued, artifact files collected), as text or as
JSON lines, on standard error, control characters written as visible escapes (``service.text``).

Events go to the ``beacon.service`` logger (``log``) through ``event``; one that a database
write makes true is logged only once that write is committed (``on_commit``), so the log never
tells of a claim or a completion the database rolled back. Nothing logged carries a bearer
token, a lease token or the digest of either, nor a database password.

``configure_logging`` is for the ``beacon-service`` command to call, in each server process
(uvicorn starts its worker processes afresh: they inherit no handler). Without it the events,
at INFO, stay below the WARNING that Python's logging shows by default."""

from __future__ import annotations

import json as jsonlib
import logging
import math
import os
import sys
from datetime import UTC, datetime

from sqlalchemy import event as sqlalchemy_event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from service.settings import Settings
from service.text import shown, shown_value

log = logging.getLogger("beacon.service")

LEVELS = {"critical": logging.CRITICAL, "error": logging.ERROR, "warning": logging.WARNING,
          "info": logging.INFO, "debug": logging.DEBUG, "trace": logging.DEBUG}  # uvicorn's names
_PENDING = "beacon.events"  # Session.info key: events waiting for the transaction's commit


# -- configuration ---------------------------------------------------------------------------

def configure_logging(level: str = "info", json: bool = False) -> None:
    """Log the ``beacon`` loggers (the service's ``beacon.service``) to standard error, one
    line per record, at ``level`` (critical, error, warning, info, debug; uvicorn's trace is
    debug). ``json``: each line a JSON object with ``time``, ``level``, ``event`` and the
    event's fields; else ``time LEVEL event key=value ...``. Calling it again replaces the
    handler it installed (records still propagate, so a root handler sees them too)."""
    try:
        number = LEVELS[level.lower()]
    except KeyError:
        raise ValueError(f"unknown log level {level!r}; levels are {', '.join(LEVELS)}") from None
    logger = logging.getLogger("beacon")
    for handler in [h for h in logger.handlers if getattr(h, "beacon_events", False)]:
        logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.beacon_events = True
    handler.setFormatter(JsonFormatter() if json else TextFormatter())
    logger.addHandler(handler)
    logger.setLevel(number)


def _fields(record: logging.LogRecord) -> tuple[str, dict]:
    """(event, fields) of a record: an ``event`` call's, or ``message`` with the text."""
    name = getattr(record, "event", None)
    if name is not None:
        return name, dict(getattr(record, "fields", {}))
    return "message", {"message": record.getMessage(), "logger": record.name}


def _time(record: logging.LogRecord) -> str:
    return datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, event, the event's fields (and ``exception``,
    its traceback as one string, when there is one)."""

    def format(self, record: logging.LogRecord) -> str:
        name, fields = _fields(record)
        line = {"time": _time(record), "level": record.levelname.lower(), "event": name, **fields}
        if record.exc_info:
            line["exception"] = self.formatException(record.exc_info)
        # control characters as visible escapes (service.text), not JSON's \u001b, which a
        # reader of the decoded line (jq -r) would get raw
        return jsonlib.dumps(shown_value(line), default=lambda v: shown(str(v)), ensure_ascii=False)


class TextFormatter(logging.Formatter):
    """``2025-01-01T12:00:00.000Z INFO job.claimed job_id=3 run_id=3 worker_id=w1``: a value
    with spaces, quotes or line breaks is written as a JSON string, so a line is one event."""

    def format(self, record: logging.LogRecord) -> str:
        name, fields = _fields(record)
        if record.exc_info:
            fields["exception"] = self.formatException(record.exc_info)
        pairs = "".join(f" {key}={_text(value)}" for key, value in fields.items())
        return f"{_time(record)} {record.levelname} {name}{pairs}"


def _text(value) -> str:
    text = "null" if value is None else str(value).lower() if isinstance(value, bool) else shown(str(value))
    if text == "" or any(c.isspace() or c in "\"=" for c in text):
        return jsonlib.dumps(text, ensure_ascii=False)
    return text


# -- events ----------------------------------------------------------------------------------

def message(name: str, fields: dict) -> str:
    """The text of an event as a record's message (what ``caplog.messages`` shows)."""
    return name + "".join(f" {key}={_text(value)}" for key, value in fields.items())


def event(name: str, level: int = logging.INFO, **fields) -> None:
    """Log one event now: ``name`` (``job.claimed``) and its fields (plain values)."""
    if log.isEnabledFor(level):
        log.log(level, "%s", message(name, fields), extra={"event": name, "fields": fields})


def on_commit(session: Session, name: str, level: int = logging.INFO, **fields) -> None:
    """Log the event once ``session``'s transaction commits; dropped if it rolls back."""
    if log.isEnabledFor(level):
        session.info.setdefault(_PENDING, []).append((name, level, fields))


@sqlalchemy_event.listens_for(Session, "after_commit")
def _emit_pending(session: Session) -> None:
    for name, level, fields in session.info.pop(_PENDING, ()):
        event(name, level, **fields)


@sqlalchemy_event.listens_for(Session, "after_rollback")
def _drop_pending(session: Session) -> None:
    session.info.pop(_PENDING, None)


def database_location(url: str) -> dict:
    """Where the database is, for the start line: its kind (sqlite, postgresql), host, port and
    name; never the user's password or the URL's query (which may carry one)."""
    parsed = make_url(url)
    where = {"database": parsed.get_backend_name(), "database_host": parsed.host, "database_port": parsed.port,
             "database_name": parsed.database}  # SQLite: the file, as database_name
    return {key: value for key, value in where.items() if value is not None}


def service_started(settings: Settings) -> None:
    """The start line: the address from ``settings`` (``host``, ``port``: the command passes
    the ones it serves on), where the database is, how many tokens (never one of them)."""
    event("service.started", address=f"{settings.host}:{settings.port}", pid=os.getpid(),
          **database_location(settings.database_url), artifact_dir=str(settings.artifact_dir),
          tokens=len(settings.tokens), anonymous_read=settings.anonymous_read,
          lease_seconds=_number(settings.lease_seconds))


def _number(value: float):
    return int(value) if math.isfinite(value) and value == int(value) else value
