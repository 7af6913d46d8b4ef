"""Finding 7 of the uploads review: terminal escapes (ESC, BEL, backspace) in a worker id or
an error were written raw to the log and served raw in a run's public ``error``. Control
characters are now visible escapes (``\\x1b``) in every log line and every JSON field."""

from __future__ import annotations

import io
import json
import logging

import pytest

from service.logs import JsonFormatter, TextFormatter
from service.text import shown, shown_value
from tests.security.helpers import claim, submit
from tests.service.helpers import ADMIN, SUBMIT, held

HOSTILE = "boom \x1b[2J\x1b]0;owned\x07 \x08\x08 \x9b31m \u202egnp.exe \x7f end"
RAW = set("\x1b\x07\x08\x9b\u202e\x7f")


@pytest.fixture
def log_lines():
    """What the service's log handler (both formats) writes while the test runs."""
    logger = logging.getLogger("beacon")
    streams = {"text": io.StringIO(), "json": io.StringIO()}
    handlers = []
    for name, formatter in (("text", TextFormatter()), ("json", JsonFormatter())):
        handler = logging.StreamHandler(streams[name])
        handler.setFormatter(formatter)
        logger.addHandler(handler)
        handlers.append(handler)
    level = logger.level
    logger.setLevel(logging.INFO)
    yield streams
    logger.setLevel(level)
    for handler in handlers:
        logger.removeHandler(handler)


def test_a_hostile_error_and_worker_id_are_escaped_in_the_log_and_in_the_run(client, log_lines):
    worker = "w\x1b[31mred\x07"
    submit(client)
    job = claim(client, worker_id=worker)
    res = client.post(f"/api/v1/worker/jobs/{job['job_id']}/fail", headers=held(job),
                      json={"worker_id": worker, "error": HOSTILE, "retryable": False})
    assert res.status_code == 204, res.text
    for headers in (SUBMIT, ADMIN):
        body = client.get(f"/api/v1/runs/{job['run_id']}", headers=headers).text
        run = json.loads(body)
        assert not RAW & set(json.dumps(run, ensure_ascii=False)) and not RAW & set(run["error"]), run["error"]
        assert "\\x1b[2J" in run["error"] and "\\u202e" in run["error"]
    listed = client.get("/api/v1/runs", headers=SUBMIT).json()["items"][0]
    assert not RAW & set(json.dumps(listed, ensure_ascii=False))
    for name, stream in log_lines.items():
        text = stream.getvalue()
        assert "job.failed" in text and "\\x1b" in text, (name, text)
        assert not RAW & set(text), (name, text)
        assert all("\\u001b" not in line for line in text.splitlines()), name  # visible, not JSON's escape


def test_a_request_path_with_escapes_is_escaped_in_the_log(client, log_lines):
    client.get("/api/v1/maps/%1b%5b2J%07", headers=SUBMIT)
    logging.getLogger("beacon.service").warning("path %s", "/api/v1/maps/\x1b[2J\x07")
    for stream in log_lines.values():
        assert not RAW & set(stream.getvalue())


@pytest.mark.parametrize("text, expected", [
    ("a\x1bb", "a\\x1bb"), ("tab\tnew\nline", "tab\tnew\nline"), ("\r", "\\x0d"), ("\x00", "\\x00"),
    ("\u202e", "\\u202e"), ("é ü 中", "é ü 中"), ("\\x1b", "\\x1b"),
])
def test_shown_escapes_control_characters_only(text, expected):
    assert shown(text) == expected


def test_shown_value_reaches_keys_and_deep_values():
    deep = {"k\x1b": [{"v": "\x07"}]}
    for _ in range(5000):
        deep = {"d": deep}
    out = shown_value(deep)
    for _ in range(5000):
        out = out["d"]
    assert out == {"k\\x1b": [{"v": "\\x07"}]}
